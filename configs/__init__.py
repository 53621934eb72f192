"""The YAML configs shipped with ncbf-gym, installed as the package data of ``ncbf_gym.configs``.

Besides this file the folder holds only the YAML files; their loaders and checks are in
:mod:`ncbf_gym.experiments.config` (``config_path("benchmark.yaml")``), the filter presets in
:mod:`ncbf_gym.filter.presets`. This file has no code: it makes the folder a regular package,
which an editable install (``pip install -e .``) needs to map it onto ``ncbf_gym.configs``
(setuptools' editable finder does not map a folder without ``__init__.py``).
"""
