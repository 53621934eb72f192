"""ncbf-gym benchmark: the --quick grid end to end, determinism (same seed -> same CSV, in
any process and order), the report's numbers against the rows, and bad configs."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from ncbf_gym import ConfigError
from ncbf_gym.cli import main
from ncbf_gym.experiments.benchmark import (
    EPISODE_COLUMNS,
    TIMING_COLUMNS,
    BenchmarkConfig,
    load_benchmark_config,
    run_benchmark,
    run_cell,
)
from ncbf_gym.experiments.config import config_path
from ncbf_gym.experiments.presets import FILTERS

SHIPPED = yaml.safe_load(config_path("benchmark.yaml").read_text())


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _small(**changes) -> BenchmarkConfig:
    """Two agents (one stochastic, one PPO), two filters, two scenarios (one random lead)."""
    config = load_benchmark_config().select(
        agents=["random", "ppo_ncbf"],
        filters=["none", "ncbf"],
        scenarios=["brake", "random"],
        seeds=2,
    )
    return config.replace(max_steps=120, **changes)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick")
    code = main(["-q", "benchmark", "--quick", "--out", str(out)])
    return code, out


@pytest.mark.slow
def test_quick_grid_writes_every_file(quick_run, capsys):
    code, out = quick_run
    assert code == 0
    config = load_benchmark_config(quick=True)
    names = {p.name for p in out.iterdir()}
    expected = {"episodes.csv", "timing.csv", "summary.md", "summary.json", "config.yaml"}
    expected |= {f"traces_{s}.png" for s in config.scenarios} | {"safety_performance.png"}
    assert expected <= names
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    rows = _read_csv(out / "episodes.csv")
    assert list(rows[0]) == list(EPISODE_COLUMNS)
    assert list(_read_csv(out / "timing.csv")[0]) == list(TIMING_COLUMNS)
    # every (agent, filter, scenario, seed) exactly once, in grid order
    keys = [(r["agent"], r["filter"], r["scenario"], int(r["seed"])) for r in rows]
    assert keys == [(c.agent, c.filter, c.scenario, s) for c, s in config.tasks()]
    assert set(config.agents) == set(SHIPPED["agents"]) and set(config.filters) == set(FILTERS)
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["benchmark"]["seeds"] == list(config.seeds)
    assert resolved["params"]["a0"] == 10.0


@pytest.mark.slow
def test_quick_grid_summary_agrees_with_the_rows(quick_run):
    _, out = quick_run
    rows = _read_csv(out / "episodes.csv")
    summary = json.loads((out / "summary.json").read_text())
    for f, per in summary["collisions"].items():
        for s, counts in per.items():
            mine = [r for r in rows if r["filter"] == f and r["scenario"] == s]
            assert counts["episodes"] == len(mine)
            assert counts["collided"] == sum(r["collision"] == "True" for r in mine)
    for r in rows:
        # the env's cost is the number of steps below a0; a collision is a gap <= 0
        assert float(r["cost"]) == int(r["steps_below_a0"])
        assert (r["collision"] == "True") == (float(r["min_gap"]) <= 0.0)
        if r["filter"] == "none":
            assert int(r["interventions"]) == 0 and int(r["infeasible_steps"]) == 0
    md = (out / "summary.md").read_text()
    assert "| filter | paper | brake | emergency_brake (*) |" in md
    assert "reward" in md and "cost" in md


@pytest.mark.slow
def test_guarded_ncbf_is_collision_free_within_capability(quick_run):
    _, out = quick_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenarios"]["paper"]["within_capability"] is True
    assert summary["scenarios"]["emergency_brake"]["within_capability"] is False
    assert summary["checks"]["ncbf_guard_collision_free_within_capability"] is True
    rows = _read_csv(out / "episodes.csv")
    guarded = [r for r in rows if r["filter"] == "ncbf" and r["scenario"] != "emergency_brake"]
    assert guarded and all(r["collision"] == "False" for r in guarded)
    # and the table does show failures elsewhere: full throttle without a filter crashes
    crashes = [r for r in rows if r["agent"] == "full_throttle" and r["filter"] == "none"]
    assert all(r["collision"] == "True" for r in crashes)


@pytest.mark.slow
def test_same_seed_gives_identical_csv_in_any_process(tmp_path):
    config = _small()
    a = run_benchmark(config, tmp_path / "a", plots=False)
    b = run_benchmark(config, tmp_path / "b", plots=False)
    c = run_benchmark(config.replace(workers=2), tmp_path / "c", plots=False)
    text = (tmp_path / "a" / "episodes.csv").read_text()
    assert text == (tmp_path / "b" / "episodes.csv").read_text()
    assert text == (tmp_path / "c" / "episodes.csv").read_text()
    assert len(a.rows) == len(b.rows) == len(c.rows) == 2 * 2 * 2 * 2
    # a different seed is a different episode (random agent, random lead, v0)
    rows = _read_csv(tmp_path / "a" / "episodes.csv")
    seed0 = [r["v0"] for r in rows if r["seed"] == "0"]
    seed1 = [r["v0"] for r in rows if r["seed"] == "1"]
    assert seed0 != seed1


def test_run_cell_is_a_pure_function_of_cell_and_seed():
    config = _small()
    cell = config.cells()[-1]  # ppo_ncbf, ncbf, random lead
    first = run_cell(cell, 7)
    run_cell(config.cells()[0], 7)  # another cell in between changes nothing
    again = run_cell(cell, 7)
    assert first.rows == again.rows
    assert first.traces == again.traces
    assert len(first.traces[0]["z"]) == first.rows[0]["steps"] + 1


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"bogus": 1}, r"unknown key\(s\) \['bogus'\]"),
        ({"filters": ["none", "cbf"]}, r"unknown filter 'cbf'; valid choices are \['none'"),
        ({"agents": {"x": {"name": "pid"}}}, r"unknown agent.*'pid'.*valid choices.*'idm'"),
        ({"scenarios": {"x": {"lead": "crash"}}}, r"unknown lead profile.*'crash'.*'brake'"),
        ({"scenarios": {"x": {"lead": "brake", "speed": 3}}}, r"unknown key.*'speed'"),
        ({"seeds": "five"}, r"seeds='five' is invalid"),
        ({"seeds": 0}, r"seeds=0 is out of range"),
        ({"max_steps": 2.5}, r"max_steps=2.5 is invalid"),
        ({"workers": 0}, r"workers=0 is out of range"),
        ({"params": {"a0": -1.0}}, r"a0"),
        ({"params": {"mass": 1.0}}, r"unknown key\(s\) \['mass'\]"),
        ({"agents": {"p": {"name": "ppo", "model": "nope"}}}, r"PPO model 'nope'.*not found"),
        ({"quick": {"scenarios": ["paper", "moon"]}}, r"unknown scenario 'moon'"),
    ],
)
def test_bad_config_is_rejected_before_any_work(tmp_path, change, match):
    data = {**SHIPPED, **change}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=match):
        load_benchmark_config(path)
    out = tmp_path / "out"
    assert main(["-q", "benchmark", "--config", str(path), "--out", str(out)]) == 2
    assert not (out / "episodes.csv").exists()


@pytest.mark.parametrize(
    ("flag", "name", "listed"),
    [("--agents", "pid", "'idm'"), ("--filters", "cbf", "'ncbf'"), ("--scenarios", "x", "'paper'")],
)
def test_bad_names_on_the_command_line(tmp_path, capsys, flag, name, listed):
    assert main(["benchmark", "--quick", flag, name, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert name in err and listed in err
    assert not (tmp_path / "episodes.csv").exists()
