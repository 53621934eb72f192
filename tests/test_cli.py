"""The ``ncbf-gym`` command line, called in-process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ncbf_gym import __version__
from ncbf_gym.cli import main


def test_reproduce_writes_everything(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {
        "trajectories.csv",
        "summary.json",
        "config.yaml",
        "fig4_states.png",
        "fig5_input_barrier.png",
        "fig6_clf.png",
        "fig7a_input_theta.png",
        "fig7b_gap_speed.png",
    } <= names
    summary = json.loads((out / "summary.json").read_text())
    assert summary["overall"]["gap_never_below_a0"] is True
    stdout = capsys.readouterr().out
    assert "steady gap" in stdout and str(out) in stdout
    assert "filter check (full throttle, guard=sampled)" in stdout  # the default guard's row


def test_feasibility_writes_map_grid_and_summary(tmp_path, capsys):
    out = tmp_path / "feas"
    assert main(["-q", "feasibility", "--out", str(out), "--n-v", "81", "--n-z", "61"]) == 0
    for name in ("feasibility_map.png", "grid.npz", "summary.json", "config.yaml"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    counts = summary["theorem2_vs_exact_input"]
    assert counts["theta_positive"]["disagree"] == 0
    assert summary["grid"]["points"] == 81 * 61
    hard = summary["hard_part_sampled_guard"]
    assert hard["infeasible_inside"] == 0 and hard["inside_safe_set"] > 0
    assert hard["inside_safe_set"] + hard["outside_safe_set"] == 81 * 61
    with np.load(out / "grid.npz") as grid:
        assert grid["Theta"].shape == (61, 81)
        assert grid["theorem2"].dtype == bool
        assert int(np.sum(grid["hard_part"])) == hard["inside_safe_set"]
    stdout = capsys.readouterr().out
    assert "agree" in stdout
    assert f"infeasible at 0 of {hard['inside_safe_set']} points with h_b >= 0" in stdout


def test_feasibility_takes_a_declared_lead_decel(tmp_path, capsys):
    out = tmp_path / "feas"
    argv = ["-q", "feasibility", "--out", str(out), "--n-v", "21", "--n-z", "21"]
    assert main([*argv, "--lead-decel", "9.81"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["hard_part_sampled_guard"]["lead_decel"] == 9.81
    assert "lead_decel=9.81 m/s^2" in capsys.readouterr().out
    assert main([*argv, "--overwrite", "--lead-decel", "-1"]) == 2
    err = capsys.readouterr().err
    assert "lead_decel=-1.0" in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["frobnicate"],
        ["reproduce", "--bogus"],
        ["feasibility", "--n-v", "x"],
        ["feasibility", "--n-v", "1"],
    ],
)
def test_bad_arguments_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err


def test_ncbf_error_exits_2_with_a_message(tmp_path, capsys):
    assert main(["feasibility", "--out", str(tmp_path), "--n-v", "100000"]) == 2
    err = capsys.readouterr().err
    assert "n_v=100000" in err and "Traceback" not in err


def test_out_that_is_a_file_exits_2(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x")
    assert main(["reproduce", "--out", str(target)]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_version(capsys):
    assert main(["--version"]) == 0
    assert __version__ in capsys.readouterr().out
