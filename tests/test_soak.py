"""A small soak (2 x 10^4 filtered env-steps): NCBF + braking guard has no collision and
no violation within the ego's braking capability, and reports what happens beyond it;
``ncbf-gym bench --soak N`` writes soak.json and soak.md."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ncbf_gym import ACCParams, ConfigError
from ncbf_gym.cli import main
from ncbf_gym.experiments.soak import LEAD_KINDS, POLICIES, random_lead, run_soak, soak_markdown

P = ACCParams()


def _hardest_braking(lead, t_end: float = 30.0, h: float = 0.01) -> float:
    """The hardest braking of a lead over ``t_end`` seconds, measured from its speeds: the
    largest drop of ``v_lead`` over ``h`` seconds divided by ``h`` [m/s^2]."""
    lead.reset(np.random.default_rng(1))
    v = np.array([lead.speed(k * h) for k in range(round(t_end / h) + 1)])
    return float(-np.diff(v).min()) / h


def test_random_leads_respect_the_capability():
    rng = np.random.default_rng(0)
    brake = P.cd * P.g  # [m/s^2]
    within = [random_lead(rng, P, "within") for _ in range(300)]
    beyond = [random_lead(rng, P, "beyond") for _ in range(300)]
    assert all(lead.max_decel <= brake + 1e-12 for lead in within)
    assert {type(lead).__name__ for lead in within} >= {"RandomLead", "BrakeLead", "SineLead"}
    assert all(lead.max_decel > brake for lead in beyond)
    assert all(0.0 <= lead.speed(0.0) <= P.vmax for lead in within + beyond)
    # What the leads do, measured over a 30 s episode (the first 60 of each kind): within
    # capability none brakes harder than cd g; beyond it most do (52 of 60 here, the rest
    # of the random ones do not happen to draw a hard segment in 30 s), and no lead
    # brakes harder than its max_decel says.
    hard_within = [_hardest_braking(lead) for lead in within[:60]]
    hard_beyond = [_hardest_braking(lead) for lead in beyond[:60]]
    assert max(hard_within) <= brake + 1e-9, max(hard_within)
    assert sum(d > brake for d in hard_beyond) >= 45
    for lead, d in zip(within[:60] + beyond[:60], hard_within + hard_beyond, strict=True):
        assert d <= lead.max_decel + 1e-6, (lead, d)


@pytest.fixture(scope="module")
def small():
    return run_soak(20_000, num_envs=100, episode_steps=200, seed=1)


def test_guarded_ncbf_is_safe_within_capability(small):
    assert small["env_steps"] >= 20_000 and small["episodes"] == 100
    assert (small["collisions"], small["violations"], small["violating_episodes"]) == (0, 0, 0)
    assert small["min_gap"] >= P.a0
    assert small["fallbacks"] == small["infeasible"] and small["solver_faults"] == 0
    assert small["interventions"] > 1000  # the filter did work: the test is not vacuous
    assert sum(c["episodes"] for c in small["by_lead"].values()) == 100
    assert set(small["by_lead"]) == set(LEAD_KINDS) and set(small["by_policy"]) == set(POLICIES)


def test_beyond_capability_and_unguarded_are_reported_not_hidden():
    beyond = run_soak(20_000, capability="beyond", num_envs=100, episode_steps=200, seed=1)
    paper = run_soak(20_000, guard=None, num_envs=100, episode_steps=200, seed=1)
    for res in (beyond, paper):
        assert res["violations"] > 0 and res["violating_episodes"] > 0
        assert res["collisions"] <= res["violating_episodes"]
        assert res["min_gap"] < P.a0
    assert paper["collisions"] > 0  # the paper's NCBF alone lets random policies collide


@pytest.mark.slow
def test_cli_soak_writes_json_and_markdown(tmp_path, capsys):
    argv = ["-q", "bench", "--soak", "3000", "--soak-envs", "20", "--out", str(tmp_path)]
    assert main(argv) == 0
    results = json.loads((tmp_path / "soak.json").read_text())
    assert [r["capability"] for r in results] == ["within", "beyond", "within"]
    assert [r["filter"]["guard"] for r in results] == ["braking", "braking", None]
    assert results[0]["collisions"] == results[0]["violations"] == 0
    md = (tmp_path / "soak.md").read_text()
    assert md.startswith("# ncbf-gym soak") and "beyond capability" in md
    assert "soak within capability, guard=braking" in capsys.readouterr().out


def test_between_samples_follows_the_held_input_inside_the_step():
    from ncbf_gym import ACCParams
    from ncbf_gym.dynamics import step
    from ncbf_gym.experiments.soak import between_samples

    p = ACCParams()
    v, z, vl = np.array([25.0, 13.89]), np.array([40.0, 30.0]), np.array([13.89, 13.89])
    u = np.array([p.u_max, float(p.r0 + p.r1 * 13.89 + p.r2 * 13.89**2)])  # thrust; hold
    low = between_samples(v, z, vl, vl, u, p, points=20)
    _, z1, _ = step(v, z, vl, u, p)
    # Closing at full thrust: the gap falls monotonically, so its interior minimum is at
    # t = 19/20 dt, just above the sample at the end of the step.
    assert z1[0] < low["z"][0] < z[0]
    assert low["z"][0] - z1[0] == pytest.approx((z[0] - z1[0]) / 20, rel=0.05)
    # At the lead's speed with u = Fr(v) nothing moves.
    assert low["z"][1] == pytest.approx(30.0, abs=1e-9)
    assert np.all(np.isfinite(low["theta"])) and np.all(np.isfinite(low["guard"]))


def test_soak_reports_the_sampled_data_check():
    res = run_soak(2000, num_envs=16, episode_steps=150, seed=1, fine_rounds=1)
    sd = res["sampled_data"]
    assert sd["env_steps"] == res["env_steps"] > 0
    assert sd["min_z"] >= res["min_gap"] - 1.0  # between samples, near the sampled gaps
    # The sampled values cover the states before and after each step, so they include
    # every post-step sample the soak reports.
    assert sd["min_theta_at_samples"] <= res["min_barrier"]
    assert sd["min_guard_at_samples"] <= res["min_guard"]
    assert "Between the samples" in soak_markdown([res])
    with pytest.raises(ConfigError, match="fine_rounds=-1"):
        run_soak(10, fine_rounds=-1)
