"""The README's two set-up commands are the ones .ci/run runs, verbatim."""

import re
from pathlib import Path

import numpy as np
import pytest

import ncbf_gym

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
    res, p = namespace["res"], namespace["p"]
    # Two normal projections, one per bound, not the max-brake fallback of a state
    # outside the safe set.
    assert res.feasible.all() and not res.fallback.any() and not res.relaxed.any()
    assert res.intervened.all() and list(res.active) == ["barrier", "guard"]
    assert (res.u > 0).all() and (res.u < p.u_max - 100.0).all()
    # The closed form against a numeric QP solver on the same states.
    reference = ncbf_gym.SafetyFilter(
        barrier="ncbf", guard="sampled", lead_decel=3.924, solver="daqp"
    ).certify(np.array([15.0, 20.0]), np.array([20.0, 40.0]), 13.89, u_ref=np.full(2, p.u_max))
    np.testing.assert_allclose(res.u, reference.u, rtol=0, atol=1e-6)
    np.testing.assert_allclose(res.u, [4102.7, 5138.5], rtol=0, atol=0.05)  # the README's
    assert (namespace["z"] >= p.a0).all()
