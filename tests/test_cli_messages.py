"""Messages of the command line and the envs: the --quick grid's names, the v0 bound,
each path written printed once."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import ncbf_gym  # noqa: F401  (registers the ids)
from ncbf_gym.cli import main
from ncbf_gym.envs.task import top_speed
from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.experiments.benchmark import load_benchmark_config
from ncbf_gym.params import ACCParams

ROOT = Path(__file__).resolve().parents[1]


def test_quick_names_the_quick_grid_for_a_scenario_it_leaves_out(tmp_path, capsys):
    quick = load_benchmark_config(quick=True)
    full = load_benchmark_config()
    assert "sine" in full.scenarios and "sine" not in quick.scenarios
    out = tmp_path / "q"
    assert main(["benchmark", "--quick", "--scenarios", "sine", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "ncbf-gym benchmark: error: --scenarios sine is not in the --quick grid, whose "
        f"scenarios are {list(quick.scenarios)}; run it without --quick (e.g. ncbf-gym "
        "benchmark --scenarios sine --seeds 2) or add it to quick.scenarios of a config"
    )
    assert not out.exists()


def test_v0_message_gives_the_enforced_range_and_what_it_is():
    p = ACCParams()
    v_top = max(top_speed(p), p.vmax)
    assert v_top == pytest.approx(151.2, abs=0.05) and p.vmax == 55.0
    env = gym.make("ncbf_gym/ACC-v0")
    with pytest.raises(InputError, match=r"v0=-3 is invalid") as info:
        env.reset(options={"v0": -3})
    text = str(info.value)
    assert f"[0, {v_top:.4g}] m/s" in text and "top speed under full traction" in text
    assert "vmax = 55 m/s bounds the lead's speed" in text
    env.reset(options={"v0": v_top})  # the bound itself is valid
    with pytest.raises(ConfigError, match=r"v0=200 is invalid: expected a speed in \[0, 151.2\]"):
        gym.make("ncbf_gym/ACC-v0", v0=200)


def test_each_path_written_is_printed_once(tmp_path):
    out = tmp_path / "feas"
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    argv = ["feasibility", "--n-v", "5", "--n-z", "5", "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "ncbf_gym.cli", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    written = sorted(p for p in out.iterdir() if p.name != ".ncbf-gym-run.json")  # manifest
    assert {p.name for p in written} == {
        "feasibility_map.png",
        "grid.npz",
        "summary.json",
        "config.yaml",
    }
    both = proc.stdout + proc.stderr
    for path in written:
        assert both.count(str(path)) == 1, path
        assert f"  wrote {path}" in proc.stdout.splitlines()
