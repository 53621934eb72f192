"""ncbf-gym bench --peers: every peer figure comes from a tiny run, the goal ratios from its
samples, the cbfpy input difference is computed (and checked against an independent solve
of cbfpy's own QP); without the extra, one line says what to install."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import statistics

import numpy as np
import pytest
from qpsolvers import solve_qp

import ncbf_gym.errors as errors
from ncbf_gym.cli import EXIT_USAGE, main
from ncbf_gym.experiments import bench
from ncbf_gym.experiments.bench import GOALS, BenchConfig
from ncbf_gym.experiments.peers import (
    PEER_GOALS,
    PeersConfig,
    _cbfpy_controller,
    compare_headway,
    headway_like_cbfpy,
    merge_peers,
    peers_markdown,
    run_peers,
    run_peers_bench,
    write_peers_bench,
)

MISSING = [m for m in ("jax", "gymnax", "cbfpy", "elastiqp") if importlib.util.find_spec(m) is None]
needs_peers = pytest.mark.skipif(
    bool(MISSING),
    reason=f'the peers extra is not installed (missing {MISSING}): pip install -e ".[peers]"',
)

TINY_BENCH = BenchConfig(
    repeats=2,
    states=10,
    env_steps=40,
    vector_sizes=(1, 64),
    vector_env_steps=640,
    sync_envs=4,
    ppo_timesteps=0,
)


def _tiny_peers():
    return PeersConfig(
        repeats=2,
        vector_sizes=(64,),
        vector_env_steps=192,
        states=12,
        batch_states=256,
        gym_steps=60,
        memory_envs=2048,
    )


@pytest.fixture(scope="module")
def result():
    """The peers of a tiny run, merged into a stand-in bench result."""
    if MISSING:
        pytest.skip(f"the peers extra is not installed (missing {MISSING})")
    stand_in = {"ratios": {"vector_filter_rate": 1.0}, "goals": {}, "seconds": 1.0}
    return merge_peers(stand_in, run_peers(_tiny_peers()))


def _paired(num: dict, den: dict) -> float:
    """Median over the turns of num / den of the samples of one turn (stdlib median)."""
    return statistics.median(a / b for a, b in zip(num["samples_s"], den["samples_s"], strict=True))


@needs_peers
def test_every_vector_pair_is_measured_from_its_samples(result):
    vec = result["peers"]["vector"]
    keys = {
        f"{kind}[{n}]"
        for n in (64,)
        for kind in (
            "vector+filter",
            "gymnax Pendulum-v1",
            "gymnax MountainCarContinuous-v0",
        )
    }
    assert set(vec) == keys
    for key, fig in vec.items():
        assert len(fig["samples_s"]) == 2
        assert fig["step_s"]["median"] == pytest.approx(statistics.median(fig["samples_s"]))
        assert 0.0 < fig["step_s"]["min"] <= fig["step_s"]["max"] < 1e-2, key  # [s]/env-step
        assert fig["env_steps_per_s"]["median"] == pytest.approx(1 / fig["step_s"]["median"])
    r = result["ratios"]
    for n in (16384, 262144):  # the goals' sizes, not measured here
        assert r[f"peers_vector_vs_gymnax_pendulum_{n}"] is None
        assert result["goals"][f"peers_vector_vs_gymnax_pendulum_{n}"]["verdict"] == "not measured"
    assert r["vector_vs_gymnax[Pendulum-v1][64]"] == pytest.approx(
        _paired(vec["gymnax Pendulum-v1[64]"], vec["vector+filter[64]"])
    )
    assert r["vector_vs_gymnax[MountainCarContinuous-v0][64]"] == pytest.approx(
        _paired(vec["gymnax MountainCarContinuous-v0[64]"], vec["vector+filter[64]"])
    )


@needs_peers
def test_cbfpy_pairs_and_exactness_are_measured(result):
    cb = result["peers"]["cbfpy"]
    figs = cb["figures"]
    assert set(figs) == {
        "certify[one state]",
        "cbfpy jit[one state]",
        "certify[batch]",
        "cbfpy jit(vmap)[batch]",
        "headway+CLF[one state]",
        "headway+CLF[batch]",
    }
    for key, fig in figs.items():
        assert 0.0 < fig["call_s"]["min"] <= fig["call_s"]["max"] < 1e-2, key
    r = result["ratios"]
    assert r["peers_certify_vs_cbfpy_jit"] == pytest.approx(
        _paired(figs["cbfpy jit[one state]"], figs["certify[one state]"])
    )
    assert r["cbfpy_vmap_vs_headway_batch"] == pytest.approx(
        _paired(figs["cbfpy jit(vmap)[batch]"], figs["headway+CLF[batch]"])
    )
    assert "cbfpy jit / ours on one state" in peers_markdown(result["peers"])
    err = cb["rel_error_vs_daqp"]
    assert err["one_state"] < 1e-9 and err["batch"] < 1e-9
    assert r["peers_rel_error_vs_daqp"] == max(err["one_state"], err["batch"])


@needs_peers
def test_gym_make_pair_and_memory_are_measured(result):
    gm = result["peers"]["gym_make"]
    assert set(gm) == {"gym.make(ACC-NCBF-v0)", "gym.make(Pendulum-v1)"}
    for fig in gm.values():  # the same wrappers around both
        assert fig["wrappers"].startswith("<TimeLimit<OrderEnforcing<PassiveEnvChecker<")
    assert result["ratios"]["peers_gym_make_vs_pendulum"] == pytest.approx(
        _paired(gm["gym.make(ACC-NCBF-v0)"], gm["gym.make(Pendulum-v1)"])
    )
    mem = result["peers"]["memory"]
    assert mem["num_envs"] == 2048
    # At least the env's float64 state arrays; well above the bare interpreter.
    assert mem["before_bytes"] > 10 * 2**20
    assert mem["peak_bytes"] >= max(mem["rss_bytes"], mem["before_bytes"])
    assert result["ratios"]["peers_memory_262144_gib"] is None  # N = 2048 here
    assert result["ratios"]["peers_memory_gib"] == mem["peak_bytes"] / 2**30


@needs_peers
def test_goal_rows_and_verdicts_come_from_the_figures(result):
    assert result["ratios"]["vector_filter_rate"] == 1.0  # the bench's own are kept
    assert result["seconds"] == pytest.approx(1.0 + result["peers"]["seconds"])
    for name, (op, bound, meaning) in PEER_GOALS.items():
        goal = result["goals"][name]
        assert (goal["op"], goal["bound"], goal["meaning"]) == (op, bound, meaning)
        value = result["ratios"][name]
        if value is None:
            assert goal["verdict"] == "not measured"
        else:
            ok = value <= bound if op == "<=" else value >= bound
            assert goal["verdict"] == ("met" if ok else "missed")
    text = peers_markdown(result["peers"])
    for name in ("jax", "gymnax", "cbfpy", "numpy", "gymnasium"):
        assert f"{name} {result['peers']['versions'][name]}" in text
    h = result["peers"]["cbfpy"]["headway"]
    assert f"{h['above_1e-6_N']} of {h['states']}" in text and "Why they differ" in text


@pytest.mark.slow
@needs_peers
def test_peers_bench_writes_one_report_with_machine_versions_and_goals(tmp_path):
    """The whole run (``bench`` and the peers, the goal sizes included) in one report."""
    cfg = dataclasses.replace(_tiny_peers(), vector_sizes=(16384,), vector_env_steps=3 * 16384)
    result = run_peers_bench(TINY_BENCH, cfg, backends=["daqp"])
    paths = write_peers_bench(result, tmp_path)
    text = paths["markdown"].read_text()
    data = json.loads(paths["json"].read_text())
    assert result["machine"]["platform"] in text and "## Peers" in text
    assert data["peers"]["versions"]["gymnax"] == result["peers"]["versions"]["gymnax"]
    vec = result["peers"]["vector"]
    assert result["ratios"]["peers_vector_vs_gymnax_pendulum_16384"] == pytest.approx(
        _paired(vec["gymnax Pendulum-v1[16384]"], vec["vector+filter[16384]"])
    )
    for name, (_, _, meaning) in {**GOALS, **PEER_GOALS}.items():
        assert f"| {meaning} |" in text
        assert data["goals"][name]["verdict"] in ("met", "missed", "not measured")


@needs_peers
def test_headway_difference_is_computed_against_cbfpy_and_an_independent_solve():
    """The reported |du| is the max over the states of |ours - cbfpy| with both computed
    here state by state; and where our QP is feasible ours equals daqp's solution of
    cbfpy's own (hard-constrained) QP matrices: the parameter mapping is right."""
    import jax

    controller, config = _cbfpy_controller()
    states = bench._states(40, seed=5)
    report = compare_headway(controller, config, states)
    flt = headway_like_cbfpy(config)
    ours, theirs, hard, feasible = [], [], [], []
    with jax.enable_x64(True):
        for v, z, v_lead, _ in states:
            zs = jax.numpy.array([v, v_lead, z])
            zd = jax.numpy.array([24.0, 0.0, 0.0])
            theirs.append(float(controller.controller(zs, zd)[0]))
            P, q, _, _, G, h = (np.array(a, dtype=float) for a in controller.qp_data(zs, zd))
            x = solve_qp(P, q, G, h, solver="daqp")
            hard.append(np.nan if x is None else x[0])
            res = flt.certify(float(v), float(z), float(v_lead), float(flt.reference(v)))
            ours.append(res.u)
            feasible.append(res.feasible)
    ours, theirs, hard, feasible = map(np.asarray, (ours, theirs, hard, feasible))
    diff = np.abs(ours - theirs)
    assert report["feasible"] == feasible.sum() and 0 < feasible.sum() < len(states)
    assert report["max_abs_diff_N_feasible"] == pytest.approx(diff[feasible].max(), abs=1e-9)
    assert report["max_abs_diff_N_infeasible"] == pytest.approx(diff[~feasible].max(), abs=1e-9)
    # cbfpy's hard QP, solved by daqp, is feasible exactly where ours is, and agrees.
    assert np.array_equal(np.isfinite(hard), feasible)
    np.testing.assert_allclose(ours[feasible], hard[feasible], rtol=1e-7, atol=1e-6)


def test_missing_extra_says_in_one_line_what_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(errors, "_installed", lambda module: module != "gymnax")
    out = tmp_path / "bench"
    assert main(["bench", "--peers", "--quick", "--out", str(out)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "gymnax" in err and 'pip install "ncbf-gym[peers]"' in err
    assert not out.exists()  # refused before anything was written


def test_peers_refuses_the_other_bench_modes(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--peers", "--soak", "10", "--out", str(out)]) == EXIT_USAGE
    assert "--peers applies to the speed run" in capsys.readouterr().err


@pytest.mark.parametrize(
    "change",
    [{"repeats": 0}, {"vector_sizes": ()}, {"vector_sizes": (0,)}, {"memory_envs": True}],
)
def test_bad_peers_config_names_the_value(change):
    with pytest.raises(errors.ConfigError, match=next(iter(change))):
        PeersConfig(**change)
