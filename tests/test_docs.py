"""The documentation site (``docs/``, Sphinx; ``.ci/run`` builds it with ``-W``).

* Every name of ``ncbf_gym.__all__`` is in the built API reference (its ``objects.inv``),
  under the module that defines it, and every public module has its page.
* A tutorial snippet that raises fails a ``-W`` build, naming the snippet.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import ncbf_gym

pytest.importorskip("sphinx")
from sphinx.util.inventory import InventoryFile

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _build(src: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", *extra,
         str(src), str(out)],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip


def _expected(name: str) -> str:
    """Where the reference should document ``ncbf_gym.<name>``: a class or function under
    the module that defines it, anything else under ``ncbf_gym``."""
    obj = getattr(ncbf_gym, name)
    if inspect.isclass(obj) or inspect.isroutine(obj):
        return f"{obj.__module__}.{name}"
    return f"ncbf_gym.{name}"


def test_every_public_name_is_in_the_api_reference(tmp_path):
    out = tmp_path / "html"
    done = _build(ROOT / "docs", out, "-D", "ncbf_run_snippets=0")  # snippets: CI's build
    assert done.returncode == 0, done.stderr[-3000:]
    with (out / "objects.inv").open("rb") as f:
        inventory = InventoryFile.load(f, "", lambda base, uri: uri)
    python = {name for kind, items in inventory.items() if kind.startswith("py:") for name in items}
    missing = [name for name in ncbf_gym.__all__ if _expected(name) not in python]
    assert missing == [], missing
    modules = {"ncbf_gym", "ncbf_gym.agents"}
    for package in (ncbf_gym, importlib.import_module("ncbf_gym.agents")):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                modules.add(info.name)
    assert sorted(modules - set(inventory["py:module"])) == []


def test_a_failing_snippet_fails_the_build(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "conf.py").write_text(
        f"import sys\nsys.path.insert(0, {str(ROOT / 'docs' / '_ext')!r})\n"
        "extensions = ['myst_parser', 'ncbf_docs']\n"
        "ncbf_reference = False\n"  # only the directive: no generated pages, no checks
    )
    (src / "index.md").write_text(
        "# t\n\n```{ncbf-run}\nx = 1\nprint('ran', x)\n```\n\n"
        "```{ncbf-run}\nraise ValueError('boom')\n```\n"
    )
    done = _build(src, tmp_path / "out")
    assert done.returncode != 0
    assert "the snippet failed" in done.stderr and "ValueError: boom" in done.stderr
    (src / "index.md").write_text("# t\n\n```{ncbf-run}\nx = 1\nprint('ran', x)\n```\n")
    done = _build(src, tmp_path / "out2")
    assert done.returncode == 0, done.stderr
    assert "ran 1" in (tmp_path / "out2" / "index.html").read_text()
