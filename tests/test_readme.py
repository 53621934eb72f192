"""The README's two set-up commands are the ones .ci/run runs, verbatim."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _setup_commands():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Setup", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_readme_has_exactly_two_setup_commands_and_ci_runs_both_verbatim():
    if not (ROOT / ".ci" / "run").exists():
        pytest.skip("not a source checkout")
    commands = _setup_commands()
    assert len(commands) == 2
    main_job, tests = commands
    assert "ncbf-gym benchmark" in main_job and "pytest" in tests
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert main_job in ci and tests in ci


def test_readme_example_runs():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Example", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    res = namespace["res"]
    assert res.intervened.all() and (namespace["z"] > 0).all()
