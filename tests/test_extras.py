"""Each optional package a command needs, simulated missing: the command ends with exit
code 2 and one line naming the extra to install, without a traceback.

Every case runs ``ncbf-gym`` in a fresh interpreter in which ``sys.modules[name] = None``
makes ``import name`` raise ``ImportError``, as on an install without that extra."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from ncbf_gym.errors import EXTRAS, MissingExtraError, require_extra

ROOT = Path(__file__).resolve().parents[1]

_RUNNER = """
import sys
for name in sys.argv[1].split(","):
    sys.modules[name] = None
from ncbf_gym.cli import main
sys.exit(main(sys.argv[2:]))
"""


def run_without(missing: str, *argv: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg", SDL_VIDEODRIVER="dummy")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return subprocess.run(
        [sys.executable, "-c", _RUNNER, missing, *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


def pyproject_extras() -> dict[str, str]:
    """The extras of pyproject.toml, read as text: extra -> its line."""
    lines = (ROOT / "pyproject.toml").read_text().split("[project.optional-dependencies]")[1]
    out = {}
    for line in lines.split("\n[")[0].strip().splitlines():
        name, _, rest = line.partition("=")
        out[name.strip()] = rest
    return out


def test_every_optional_module_maps_to_an_extra_that_lists_its_package():
    extras = pyproject_extras()
    for module, extra in EXTRAS.items():
        package = {"highway_env": "highway-env", "stable_baselines3": "stable-baselines3"}.get(
            module, module
        )
        if module == "pygame":  # highway-env brings pygame-ce
            package = "highway-env"
        assert package in extras[extra], (module, extra)


CASES = [
    # (missing modules, argv, extra, the module named in the message)
    ("highway_env", ["record", "--steps", "3"], "highway", "highway-env"),
    ("pygame", ["record", "--steps", "3"], "highway", "pygame"),
    ("imageio", ["record", "--env", "ncbf_gym/ACC-v0", "--steps", "3"], "highway", "imageio"),
    ("stable_baselines3", ["train", "--timesteps", "64"], "rl", "stable-baselines3"),
    ("torch", ["train", "--timesteps", "64"], "rl", "torch"),
    ("tensorboard", ["train", "--timesteps", "64"], "rl", "tensorboard"),
    ("ray", ["train", "--timesteps", "64", "--backend", "ray"], "ray", "Ray"),
    ("stable_baselines3", ["benchmark", "--quick"], "rl", "stable-baselines3"),
    ("torch", ["benchmark", "--quick"], "rl", "torch"),
    ("ray", ["benchmark", "--quick", "--backend", "ray"], "ray", "Ray"),
    ("osqp", ["bench", "--quick", "--no-ppo", "--backends", "osqp"], "solvers", "'osqp'"),
    (
        "clarabel",
        ["bench", "--quick", "--no-ppo", "--backends", "clarabel"],
        "solvers",
        "'clarabel'",
    ),
    ("gymnax", ["bench", "--quick", "--peers"], "peers", "gymnax"),
    ("cbfpy", ["bench", "--quick", "--peers"], "peers", "cbfpy"),
]


def _cases() -> list[Any]:
    """:data:`CASES`, the first of each (command, extra) in the quick suite and the others
    (the same message path, another missing module) with the slow tests."""
    seen: set[tuple[str, str]] = set()
    out = []
    for case in CASES:
        key = (case[1][0], case[2])
        out.append(case if key not in seen else pytest.param(*case, marks=pytest.mark.slow))
        seen.add(key)
    return out


@pytest.mark.parametrize(("missing", "argv", "extra", "named"), _cases())
def test_a_missing_extra_is_one_line_naming_it(tmp_path, missing, argv, extra, named):
    out = tmp_path / ("episode.gif" if argv[0] == "record" else "out")
    proc = run_without(missing, "-q", *argv, "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"ncbf-gym {argv[0]}: error: ")
    assert f'pip install "ncbf-gym[{extra}]"' in lines[0]
    assert named in lines[0] and "not installed" in lines[0]
    if argv[0] in ("record", "train") or "--peers" in argv:  # checked first: nothing written
        assert not out.exists() or not any(out.iterdir())


def test_the_commands_of_the_core_install_run_without_any_extra(tmp_path):
    missing = ",".join(sorted(EXTRAS))
    proc = run_without(missing, "--help")
    assert proc.returncode == 0, proc.stderr
    assert "conservatism" in proc.stdout
    out = tmp_path / "cons"
    proc = run_without(
        missing, "-q", "conservatism", "--v0s", "20", "--steps", "5", "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "conservatism.json").is_file()


def test_require_extra_names_the_feature_the_package_and_the_extra(monkeypatch):
    require_extra("x", "torch")  # installed here: no error
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(MissingExtraError) as info:
        require_extra("the thing", "stable_baselines3", "torch", hint="or not")
    assert str(info.value) == (
        'the thing needs torch, which is not installed: pip install "ncbf-gym[rl]" (or not)'
    )
    assert isinstance(info.value, ImportError) and info.value.name == "torch"
    assert info.value.extra == "rl"
