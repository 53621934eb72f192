"""ncbf-gym bench: every figure is measured, the ratios come from the same run."""

from __future__ import annotations

import json
import math
import statistics

import numpy as np
import pytest

from ncbf_gym import ConfigError
from ncbf_gym.cli import main
from ncbf_gym.envs.acc import ACCEnv
from ncbf_gym.experiments.bench import (
    GOALS,
    BenchConfig,
    SolverOnly,
    _per_call_sampler,
    _verdicts,
    median_interval,
    paired_interval,
    paired_quartiles,
    run_bench,
    write_bench,
)
from ncbf_gym.wrappers import SafetyFilterWrapper

TINY = BenchConfig(
    repeats=2,
    states=20,
    env_steps=60,
    vector_sizes=(1, 64),
    vector_env_steps=640,
    sync_envs=4,
    ppo_timesteps=128,
)


@pytest.fixture(scope="module")
def result():
    return run_bench(TINY, backends=["proxsuite", "daqp", "proxqp"])


README_GOALS = {
    "certify_one_state_s": ("<=", 2e-6),
    "analytic_vs_proxqp": (">=", 100.0),
    "analytic_rel_error_vs_daqp": ("<=", 1e-9),
    "vector_filter_rate": (">=", 4e6),
    "ppo_filter_ratio": (">=", 0.97),
    "ppo_filter_ratio_single_env": (">=", 0.97),
    "warm_start_s": ("<=", 2.0),
}
"""The goals and bounds of the README's *Speed* table."""


def _paired(num: dict, den: dict) -> float:
    """The README's goal ratio: the median over the turns of num/den of the two samples
    taken in the same turn (stdlib median, not the package's)."""
    pairs = zip(num["samples_s"], den["samples_s"], strict=True)
    return statistics.median(a / b for a, b in pairs)


def test_every_figure_summarises_its_samples(result):
    assert set(result["backends"]) == {"analytic", "proxsuite", "daqp", "proxqp"}
    for name, b in result["backends"].items():
        for key in ("certify_s", "solver_s"):
            fig = b[key]
            assert 0.0 < fig["min"] and fig["max"] < 1.0, (name, key, fig)  # [s] per call
            assert len(fig["samples_s"]) == TINY.repeats
            assert fig["median"] == pytest.approx(statistics.median(fig["samples_s"]))
        assert b["states"] == TINY.states and 0 <= b["failures"] <= b["states"]
    # The analytic solver alone from the rows the backends receive: certify's inputs (the
    # row computed only where it binds, within its root's 1e-9 m/s^2); and from the state.
    analytic = result["backends"]["analytic"]
    assert analytic["rows_max_abs_error_N"] <= 1e-9 * 1650.0
    fig = analytic["solver_with_rows_s"]
    assert 0.0 < fig["min"] and fig["max"] < 1.0, fig  # [s] per call
    # daqp's inputs against the analytic filter's, on the bench's states
    assert result["backends"]["daqp"]["max_abs_error_N"] < 1e-3
    assert result["backends"]["daqp"]["failures"] == 0
    expected = {"scalar", "sync", "sync+filter", "vector[1]", "vector+filter[64]"}
    assert expected <= set(result["envs"])
    assert "scalar+filter[proxsuite]" in result["envs"]
    for name, e in result["envs"].items():
        samples = e["samples_s"]
        assert len(samples) == TINY.repeats and all(0.0 < x < 1.0 for x in samples), name
        step, rate = e["step_s"], e["env_steps_per_s"]
        assert step["median"] == pytest.approx(statistics.median(samples)), name
        assert (step["min"], step["max"]) == (min(samples), max(samples)), name
        # env-steps/s is the inverse of seconds per env-step (the slowest sample: min rate)
        assert rate["median"] == pytest.approx(1.0 / statistics.median(samples)), name
        assert rate["min"] == pytest.approx(1.0 / max(samples)), name
        assert rate["max"] == pytest.approx(1.0 / min(samples)), name
    assert set(result["ppo"]) >= {"ppo", "ppo+filter", "ppo[vector]", "ppo[vector]+filter"}


def test_ratios_are_computed_from_this_run(result):
    envs, ppo, backends = result["envs"], result["ppo"], result["backends"]
    r = result["ratios"]
    assert set(GOALS) <= set(r)
    # Each goal's ratio from its definition in the README, on this run's samples.
    expected = {
        "scalar_filter_overhead": _paired(envs["scalar+filter[analytic]"], envs["scalar"]),
        "scalar_solver_overhead": _paired(envs["scalar+solver"], envs["scalar"]),
        "vector_filter_overhead": _paired(envs["vector+filter[64]"], envs["vector[64]"]),
        "vector_vs_sync": _paired(envs["sync+filter"], envs["vector+filter[64]"]),
        # env-steps/s with the filter / without = seconds without / seconds with
        "ppo_filter_ratio": _paired(ppo["ppo[vector]"], ppo["ppo[vector]+filter"]),
        # the backends' figures are taken in turns too
        "analytic_vs_proxqp": _paired(
            backends["proxqp"]["solver_s"], backends["analytic"]["solver_s"]
        ),
        "certify_proxqp_vs_analytic": _paired(
            backends["proxqp"]["certify_s"], backends["analytic"]["certify_s"]
        ),
        "analytic_rel_error_vs_daqp": backends["daqp"]["max_rel_error"],
        "ppo_filter_ratio_single_env": _paired(ppo["ppo"], ppo["ppo+filter"]),
        "certify_one_state_s": backends["analytic"]["certify_s"]["median"],
        # the largest N of the run: 64 here
        "vector_filter_rate": 1.0 / statistics.median(envs["vector+filter[64]"]["samples_s"]),
        "warm_start_s": result["startup"]["warm_s"],
        "cold_start_s": result["startup"]["cold_s"],
    }
    assert 0.0 < r["warm_start_s"] < 60.0 and 0.0 < r["cold_start_s"] < 600.0
    for name, value in expected.items():
        assert r[name] == pytest.approx(value, rel=1e-12), name
    assert set(result["goals"]) == set(README_GOALS)
    for name, goal in result["goals"].items():
        op, bound = README_GOALS[name]
        met = r[name] <= bound if op == "<=" else r[name] >= bound
        assert goal["verdict"] == ("met" if met else "missed"), name
        assert goal["interval"] is None  # one PPO turn, two backend turns: no 95 % interval
        assert (goal["op"], goal["bound"]) == (op, bound) and math.isfinite(r[name])


def test_the_ppo_spread_is_the_quartiles_of_the_per_turn_ratios(result):
    ppo = result["ppo"]
    for num, den in (("ppo", "ppo+filter"), ("ppo[vector]", "ppo[vector]+filter")):
        turns = [a / b for a, b in zip(ppo[num]["samples_s"], ppo[den]["samples_s"], strict=True)]
        if len(turns) >= 2:  # stdlib quartiles, "inclusive": numpy's linear interpolation
            q1, _, q3 = statistics.quantiles(turns, n=4, method="inclusive")
        else:
            q1 = q3 = turns[0]
        assert paired_quartiles(ppo[num], ppo[den]) == pytest.approx((q1, q3), rel=1e-12)
    two = {"samples_s": [1.0, 2.0, 3.0, 4.0, 5.0]}, {"samples_s": [1.0, 1.0, 1.0, 1.0, 1.0]}
    assert paired_quartiles(*two) == (2.0, 4.0)  # by hand


@pytest.mark.parametrize("n", [6, 7, 11, 24, 48, 101])
def test_the_median_interval_is_scipys_sign_test_interval(n):
    # scipy's quantile_test inverts the binomial sign test: its interval of the median at
    # 95 % is the reference; below 6 samples no pair of order statistics reaches 95 %.
    stats = pytest.importorskip("scipy.stats")
    x = np.random.default_rng(n).normal(size=n)
    ci = stats.quantile_test(x, q=0.0, p=0.5).confidence_interval(0.95)
    assert median_interval(x.tolist()) == (ci.low, ci.high)
    assert median_interval(x[:5].tolist()) is None
    sorted_x = np.sort(x)
    if n == 24:  # by hand: 2 P(B <= 6) = 0.0227 <= 0.05 < 2 P(B <= 7) = 0.0639
        assert median_interval(x.tolist()) == (sorted_x[6], sorted_x[17])


def test_a_paired_interval_holds_the_median_and_decides_the_verdict():
    num = {"samples_s": [1.0, 1.1, 0.9, 1.05, 0.95, 1.0, 1.02, 0.98, 1.2, 0.8]}
    den = {"samples_s": [1.0] * 10}
    # n = 10: 2 P(B <= 1) = 22/1024 <= 0.05 < 2 P(B <= 2) = 112/1024, so j = 2: the 2nd
    # and the 9th of the sorted ratios 0.8, 0.9, ..., 1.1, 1.2
    assert paired_interval(num, den) == (0.9, 1.1)
    ratios = dict.fromkeys(GOALS)
    ratios.update(ppo_filter_ratio=0.975, ppo_filter_ratio_single_env=0.96)
    intervals = {"ppo_filter_ratio": (0.96, 0.99), "ppo_filter_ratio_single_env": (0.95, 0.969)}
    verdicts = _verdicts(ratios, intervals)
    assert verdicts["ppo_filter_ratio"] == "undecided"  # the interval holds 0.97
    assert verdicts["ppo_filter_ratio_single_env"] == "missed"  # all of it below
    ratios["certify_one_state_s"] = 1.5e-6  # no interval: by the figure alone
    assert _verdicts(ratios, {"ppo_filter_ratio": (0.971, 0.99)}) == {
        **dict.fromkeys(GOALS, "not measured"),
        "ppo_filter_ratio": "met",
        "ppo_filter_ratio_single_env": "missed",
        "certify_one_state_s": "met",
    }


def test_a_per_call_sample_lasts_20_ms_of_warm_passes():
    """A pass of 400 calls of 1 us (0.4 ms) sets 50 timed passes, taken after an untimed
    one; the sample is their mean."""
    calls = []

    def one_pass() -> float:
        calls.append(1)
        return 1e-6 * (1.0 + len(calls) % 2)  # 1 or 2 us, alternately

    sample = _per_call_sampler(one_pass, 400)
    assert len(calls) == 2  # warm-up (2 us), then the pass that sets the count: 1 us -> 50
    value = sample()
    assert len(calls) == 2 + 1 + 50  # untimed, then 50 passes of 1 and 2 us by turns
    assert value == pytest.approx(1.5e-6)


def test_report_files(result, tmp_path):
    paths = write_bench(result, tmp_path)
    assert json.loads(paths["json"].read_text())["ratios"] == result["ratios"]
    text = paths["markdown"].read_text()
    assert "| analytic |" in text and "## Goals" in text and "vector+filter[64]" in text
    q1, q3 = paired_quartiles(result["ppo"]["ppo"], result["ppo"]["ppo+filter"])
    assert f"first to third quartile: one env {q1:.3f}-{q3:.3f}; 16 envs" in text


def test_bad_config_and_backend_names(tmp_path):
    with pytest.raises(ConfigError, match=r"BenchConfig.repeats=0"):
        BenchConfig(repeats=0)
    with pytest.raises(ConfigError, match=r"unknown backend\(s\) \['nope'\]"):
        run_bench(TINY, backends=["nope"])
    assert main(["bench", "--backends", "nope", "--out", str(tmp_path)]) == 2


def test_the_solver_only_floor_drives_the_filtered_trajectory():
    """``scalar+solver`` does the filter's work (the same actions reach the env) minus
    the wrapper's record, so that it is a floor of the filtered step."""

    floor, wrapped = SolverOnly(), SafetyFilterWrapper(ACCEnv())
    floor.reset(seed=3)
    wrapped.reset(seed=3)
    actions = np.random.default_rng(3).uniform(-1.0, 1.0, (400, 1)).astype(np.float32)
    corrected = 0
    for a in actions:
        obs_f, r_f, *_ = floor.step(a)
        obs_w, r_w, _, _, info = wrapped.step(a)
        assert np.array_equal(obs_f, obs_w) and r_f == r_w
        corrected += info["safety/intervened"]
    assert corrected > 0  # the comparison covers corrected actions
