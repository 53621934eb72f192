"""The paper's Section V experiment: measured numbers, the CSV, the files."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import yaml

from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments.reproduce import (
    COLUMNS,
    STEPS,
    V0S,
    run_experiment,
    simulate,
    write_results,
)
from ncbf_gym.params import ACCParams

P = ACCParams()


@pytest.fixture(scope="module")
def experiment():
    return run_experiment(P)


@pytest.fixture(scope="module")
def written(experiment, tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    return out, write_results(experiment, out)


def test_shapes_and_no_nan(experiment):
    assert set(experiment.runs) == {"ncbf", "hocbf"}
    for run in experiment.runs.values():
        assert run.t.shape == (STEPS + 1,)
        assert run.t[0] == 0.0 and run.t[-1] == pytest.approx(30.0)
        for name in ("v", "z", "u", "Theta", "h", "V", "delta"):
            arr = getattr(run, name)
            assert arr.shape == (STEPS + 1, len(V0S)), name
            assert np.all(np.isfinite(arr)), name
        assert np.array_equal(run.v[0], np.array(V0S))
        assert np.all(run.z[0] == P.z0)


def test_safe_and_converged(experiment):
    for name, run in experiment.runs.items():
        assert run.z.min() >= P.a0, name  # the gap never goes below a0
        assert np.all(np.abs(run.v[-1] - P.vf) < 0.05), name  # at the lead's speed at 30 s
        assert run.feasible.all(), name  # no infeasible QP along the way
        assert np.all(np.abs(run.u) <= P.u_max + 1e-9), name


def test_ncbf_numbers_match_the_reference(experiment):
    run = experiment.runs["ncbf"]
    assert np.all(run.Theta >= 0.0)  # Theta stays nonnegative throughout
    assert np.array_equal(run.h, run.Theta)
    # Reference implementation: v = 13.91-13.93 m/s, gap 11.75-11.84 m, min Theta 0.005-0.010.
    assert np.all((run.v[-1] > 13.91) & (run.v[-1] < 13.93))
    assert np.all((run.z[-1] > 11.75) & (run.z[-1] < 11.85))
    assert np.all((run.Theta.min(axis=0) > 0.005) & (run.Theta.min(axis=0) < 0.0105))


def test_hocbf_numbers_match_the_reference(experiment):
    run = experiment.runs["hocbf"]
    np.testing.assert_allclose(run.z[-1], 10.0, atol=0.01)
    # psi1 >= 0 is the HOCBF's own invariant set; the NCBF's Theta goes negative here.
    assert run.h.min() >= 0.0
    assert run.Theta.min() < 0.0


def test_measured_steady_gaps_ncbf_larger_than_hocbf(experiment):
    """The paper says the NCBF ends closer to z = a0; the measured fact is the opposite."""
    ncbf, hocbf = experiment.runs["ncbf"].z[-1], experiment.runs["hocbf"].z[-1]
    assert np.all(ncbf > hocbf)
    assert ncbf.min() - hocbf.max() > 1.5  # [m]: 11.75-11.84 m against 10.00 m
    overall = experiment.summary()["overall"]
    assert overall["ncbf_ends_closer_to_boundary"] is False
    assert overall["steady_gap_ncbf_minus_hocbf"] > 1.5
    assert overall["gap_never_below_a0"] is True
    assert overall["infeasible_steps"] == 0


def test_files_written(written):
    out, paths = written
    for name in (
        "trajectories",
        "summary",
        "config",
        "fig4_states",
        "fig5_input_barrier",
        "fig6_clf",
        "fig7a_input_theta",
        "fig7b_gap_speed",
    ):
        assert paths[name].is_file() and paths[name].stat().st_size > 0, name
        assert paths[name].parent == out
    for path in paths.values():
        if path.suffix == ".png":
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert path.stat().st_size < 1_000_000


def test_csv_columns_rows_and_no_nan(written):
    _, paths = written
    with paths["trajectories"].open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = list(reader)
    assert tuple(header) == COLUMNS
    assert {"barrier", "v0", "t", "v", "z", "u", "Theta", "V", "delta", "h"} <= set(header)
    assert len(rows) == 2 * len(V0S) * (STEPS + 1)
    per_run = {}
    for row in rows:
        assert row[0] in ("ncbf", "hocbf")
        values = [float(x) for x in row[1:]]
        assert all(math.isfinite(x) for x in values), row
        per_run[(row[0], values[0])] = per_run.get((row[0], values[0]), 0) + 1
    assert set(per_run.values()) == {STEPS + 1}


def test_summary_and_config(written, experiment):
    _, paths = written
    summary = json.loads(paths["summary"].read_text())
    assert len(summary["runs"]) == 2 * len(V0S)
    for row in summary["runs"]:
        assert {"final_v", "final_z", "min_z", "min_Theta", "infeasible_steps"} <= set(row)
    gaps = summary["overall"]["steady_gap"]
    assert gaps["ncbf"]["min"] > gaps["hocbf"]["max"]
    config = yaml.safe_load(paths["config"].read_text())
    assert ACCParams.from_dict(config["params"]) == P
    assert config["experiment"]["v0s"] == list(V0S)
    assert config["experiment"]["steps"] == STEPS


def test_bad_settings_raise():
    with pytest.raises(ConfigError, match="barrier"):
        simulate("cbf")
    with pytest.raises(ConfigError, match="steps"):
        simulate("ncbf", steps=0)
    with pytest.raises(ConfigError, match="v0s"):
        simulate("ncbf", v0s=[-1.0])
    with pytest.raises(ConfigError, match="barrier_names"):
        run_experiment(barrier_names=["ncbf", "ncbf"])


def test_short_run_is_consistent_with_the_long_one(experiment):
    short = simulate("ncbf", V0S[:2], params=P, steps=10)
    np.testing.assert_array_equal(short.z, experiment.runs["ncbf"].z[:11, :2])
