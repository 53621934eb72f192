"""ncbf-gym bench: every figure is measured, the ratios come from the same run."""

from __future__ import annotations

import json
import math

import pytest

from ncbf_gym import ConfigError
from ncbf_gym.bench import GOALS, BenchConfig, paired_ratio, run_bench, write_bench
from ncbf_gym.cli import main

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


def test_every_figure_is_a_median_within_its_range(result):
    assert set(result["backends"]) == {"analytic", "proxsuite", "daqp", "proxqp"}
    for b in result["backends"].values():
        for key in ("certify_s", "solver_s"):
            fig = b[key]
            assert 0.0 < fig["min"] <= fig["median"] <= fig["max"] < 1.0
    assert result["backends"]["analytic"]["max_abs_error_N"] == 0.0  # it is the reference
    assert result["backends"]["daqp"]["max_abs_error_N"] < 1e-3
    expected = {"scalar", "sync", "sync+filter", "vector[1]", "vector+filter[64]"}
    assert expected <= set(result["envs"])
    assert "scalar+filter[proxsuite]" in result["envs"]
    for e in result["envs"].values():
        rate = e["env_steps_per_s"]
        assert 0.0 < rate["min"] <= rate["median"] <= rate["max"]
        assert rate["median"] == pytest.approx(1.0 / e["step_s"]["median"])
    assert set(result["ppo"]) >= {"ppo", "ppo+filter", "ppo[vector]", "ppo[vector]+filter"}


def test_ratios_are_computed_from_this_run(result):
    envs = result["envs"]
    r = result["ratios"]
    assert set(GOALS) <= set(r)
    # The paired ratios: the median of the per-turn ratios of the samples.
    filtered, plain = envs["scalar+filter[analytic]"]["samples_s"], envs["scalar"]["samples_s"]
    assert len(filtered) == len(plain) == TINY.repeats
    want = sorted(a / b for a, b in zip(filtered, plain, strict=True))
    assert r["scalar_filter_overhead"] == pytest.approx(sum(want) / 2)  # median of 2
    assert r["vector_filter_overhead"] == pytest.approx(
        paired_ratio(envs["vector+filter[64]"], envs["vector[64]"])
    )
    assert r["ppo_filter_ratio"] == pytest.approx(
        paired_ratio(result["ppo"]["ppo[vector]"], result["ppo"]["ppo[vector]+filter"])
    )
    assert r["vector_vs_sync"] == pytest.approx(
        paired_ratio(envs["sync+filter"], envs["vector+filter[64]"])
    )
    assert r["scalar_solver_overhead"] == pytest.approx(
        paired_ratio(envs["scalar+solver"], envs["scalar"])
    )
    for e in envs.values():
        assert e["step_s"]["min"] == min(e["samples_s"]) and e["step_s"]["max"] == max(
            e["samples_s"]
        )
    for name, goal in result["goals"].items():
        assert goal["verdict"] in {"met", "missed"}, name
        assert math.isfinite(r[name])


def test_report_files(result, tmp_path):
    paths = write_bench(result, tmp_path)
    assert json.loads(paths["json"].read_text())["ratios"] == result["ratios"]
    text = paths["markdown"].read_text()
    assert "| analytic |" in text and "## Goals" in text and "vector+filter[64]" in text


def test_bad_config_and_backend_names(tmp_path):
    with pytest.raises(ConfigError, match=r"BenchConfig.repeats=0"):
        BenchConfig(repeats=0)
    with pytest.raises(ConfigError, match=r"unknown backend\(s\) \['nope'\]"):
        run_bench(TINY, backends=["nope"])
    assert main(["bench", "--backends", "nope", "--out", str(tmp_path)]) == 2


def test_the_solver_only_floor_drives_the_filtered_trajectory():
    """``scalar+solver`` does the filter's work (the same actions reach the env) minus
    the wrapper's record, so that it is a floor of the filtered step."""
    import numpy as np

    from ncbf_gym.bench import SolverOnly
    from ncbf_gym.envs.acc import ACCEnv
    from ncbf_gym.wrappers import SafetyFilterWrapper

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
