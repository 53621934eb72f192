"""``ncbf-gym conservatism``: the gap each filter keeps behind the paper's constant lead."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

from ncbf_gym.cli import main
from ncbf_gym.core.barriers.sampled import GAP_MARGIN
from ncbf_gym.envs.acc import ACCEnv
from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments import conservatism
from ncbf_gym.experiments.conservatism import FILTER_NAMES, run_conservatism, settle_step
from ncbf_gym.wrappers import wrap_filter

SMALL = ["--v0s", "20", "25", "--steps", "1500"]
"""A small grid: from these starts every filter settles within 1,300 steps."""


def test_the_command_writes_the_report_the_table_and_the_plot(tmp_path, capsys):
    out = tmp_path / "cons"
    assert main(["-q", "conservatism", "--out", str(out), *SMALL]) == 0
    for name in ("conservatism.json", "conservatism.md", "conservatism.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    summary = json.loads((out / "conservatism.json").read_text())
    assert list(summary["filters"]) == list(FILTER_NAMES)
    assert "none" not in summary["filters"]
    for name, f in summary["filters"].items():
        assert [r["v0"] for r in f["runs"]] == [20.0, 25.0]
        assert f["settled_runs"] == 2, name  # 1500 steps suffice from these starts
        assert f["collisions"] == 0 and f["min_gap"] > 0
        assert f["steady_gap_max"] >= f["steady_gap_min"] > summary["setting"]["a0"] - 1e-9
    for name in ("ncbf", "ncbf_braking", "guard"):  # the guarded filters never go below a0
        assert summary["filters"][name]["below_a0"] == 0
    assert summary["sample_margin"] == pytest.approx(13.89 * 0.1, abs=1e-12)
    table = (out / "conservatism.md").read_text()
    assert "ncbf-gym conservatism --v0s 20 25 --steps 1500" in table
    assert table.count("\n| ") >= 2 * (len(FILTER_NAMES) + 1)
    stdout = capsys.readouterr().out
    assert "guard: min gap" in stdout and str(out / "conservatism.png") in stdout


def _guard_worst_case_min_gap(z, v, a, params, points=200_001):
    """Smallest gap [m] when the ego, at speed ``v`` with gap ``z``, holds the acceleration
    ``a`` for one period and then brakes at ``cd g`` to a stop, while the lead, also at ``v``,
    brakes at ``cd g`` from now to a stop: plain kinematics on a fine time grid, plus the
    instants where a phase ends."""
    brake, dt = params.cd * params.g, params.dt
    v1 = v + a * dt  # [m/s] the ego's speed at the end of the held period
    t_ego = dt + v1 / brake  # [s] the ego stops
    t_lead = v / brake  # [s] the lead stops
    t = np.union1d(np.linspace(0.0, t_ego, points), [dt, t_lead, t_ego])
    tau = np.clip(t - dt, 0.0, None)
    ego = np.where(
        t <= dt,
        v * t + 0.5 * a * t * t,
        v * dt + 0.5 * a * dt * dt + v1 * tau - 0.5 * brake * tau * tau,
    )
    tl = np.minimum(t, t_lead)
    lead = v * tl - 0.5 * brake * tl * tl
    return float(np.min(z + lead - ego))


def test_the_guard_alone_settles_where_its_bound_holds_the_speed(params):
    # Steady following at v = v_lead under full throttle: the QP applies the guard's bound,
    # u = M a_max, and the speed holds only if u = Fr(v). So the steady gap is the z at
    # which the largest acceleration kept safe by the worst case (hold one period, then
    # brake at cd g, against the lead braking at cd g) is Fr(v)/M, with the guard's margin.
    w = params.vf
    resistance = params.r0 + params.r1 * w + params.r2 * w * w  # [N]
    a = resistance / params.M  # [m/s^2]
    target = params.a0 + GAP_MARGIN
    lo, hi = params.a0, params.a0 + 10.0
    assert _guard_worst_case_min_gap(lo, w, a, params) < target
    assert _guard_worst_case_min_gap(hi, w, a, params) > target
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _guard_worst_case_min_gap(mid, w, a, params) < target:
            lo = mid
        else:
            hi = mid
    z_bisect = 0.5 * (lo + hi)
    # The same by hand: both brake at cd g after the period, so the gap shrinks until the
    # ego stops by w dt + a dt^2/2 + ((w + a dt)^2 - w^2)/(2 cd g).
    brake, dt = params.cd * params.g, params.dt
    z_hand = target + w * dt + 0.5 * a * dt * dt + ((w + a * dt) ** 2 - w * w) / (2 * brake)
    assert z_bisect == pytest.approx(z_hand, abs=1e-8)

    result = run_conservatism([0.0, 25.0], 1500, filters=["guard"], params=params)
    f = result.summary["filters"]["guard"]
    assert f["settled_runs"] == 2
    for run in f["runs"]:
        assert run["steady_gap"] == pytest.approx(z_bisect, abs=1e-6)
    assert f["below_a0"] == 0 and f["collisions"] == 0
    # a0 plus about one sample period at the lead's speed
    assert f["steady_gap_max"] - result.summary["a0_plus_sample_margin"] == pytest.approx(
        0.0256, abs=5e-4
    )


def test_the_gaps_are_those_of_the_scalar_wrapper(params):
    result = run_conservatism([25.0], 400, filters=["ncbf"], params=params)
    env = wrap_filter(gym.wrappers.TimeLimit(ACCEnv(lead="constant"), 400), "ncbf")
    env.reset(seed=0, options={"v0": 25.0, "z0": params.z0})
    gaps = [env.unwrapped.acc_state[1]]
    for _ in range(400):
        env.step(np.ones(1, dtype=np.float32))
        gaps.append(env.unwrapped.acc_state[1])
    np.testing.assert_array_equal(result.gaps["ncbf"][:, 0], gaps)


def test_the_papers_ncbf_collision_from_rest_is_reported(params):
    result = run_conservatism([0.0], 300, filters=["ncbf_paper"], params=params)
    f = result.summary["filters"]["ncbf_paper"]
    run = f["runs"][0]
    assert f["collisions"] == 1 and f["collided_v0s"] == [0.0]
    assert run["collided"] and run["steady_gap"] is None and run["settle_step"] is None
    k = run["collision_step"]
    z = result.gaps["ncbf_paper"][:, 0]
    assert z[k] <= 0 < z[k - 1] and np.isnan(z[k + 1 :]).all()
    assert f["min_gap"] == z[k] and run["below_a0"] == int(np.sum(z[1 : k + 1] < params.a0))
    assert "collided" in conservatism.conservatism_markdown(result.summary, "cmd")


def test_settle_step_is_the_first_step_settled_to_the_end():
    w = 13.89
    z = np.array([20.0, 15.0, 12.0, 12.0, 12.0 + 2e-9, 12.0 + 2e-9, 12.0 + 2e-9])
    v = np.array([25.0, 20.0, w, w, w, w, w])
    assert settle_step(z, v, np.full(7, w)) == 5  # step 4 moved by 2e-9 m
    assert settle_step(z[:5], v[:5], np.full(5, w)) is None  # its last step is not settled
    v_off = v.copy()
    v_off[6] = w + 1e-8
    assert settle_step(z, v_off, np.full(7, w)) is None
    assert settle_step(np.full(4, 12.0), np.full(4, w), np.full(4, w)) == 1
    assert settle_step([12.0], [w], [w]) is None
    assert settle_step([12.0, math.nan], [w, math.nan], [w, w]) is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"v0s": []}, "v0s is empty"),
        ({"v0s": [40.0]}, r"v0=40.0 is invalid: expected a speed in \[0, 30\]"),
        ({"v0s": [-1.0]}, "v0=-1.0 is invalid"),
        ({"v0s": [math.nan]}, "v0=nan is invalid"),
        ({"v0s": [True]}, "v0=True is invalid"),
        ({"v0s": "25"}, "v0s='25' is invalid"),
        ({"v0s": 25.0}, "v0s=25.0 is invalid"),
        ({"steps": 0}, r"steps=0 is invalid: expected an integer in \[1, "),
        ({"steps": 1.5}, "steps=1.5 is invalid"),
        ({"steps": True}, "steps=True is invalid"),
        ({"z0": 0.0}, r"z0=0.0 is invalid: expected a gap in \(0, 1000\] m"),
        ({"filters": ["none"]}, "unknown filter 'none'; valid choices are"),
        ({"filters": ["bogus"]}, "unknown filter 'bogus'"),
        ({"filters": []}, "filters=\\[\\] is invalid"),
        ({"filters": "guard"}, "filters='guard' is invalid"),
    ],
)
def test_bad_arguments_raise_a_config_error_naming_them(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        run_conservatism(**{"v0s": [25.0], "steps": 10, **kwargs})


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--steps", "0"], "argument --steps: 0 is invalid"),
        (["--v0s", "x"], "argument --v0s: invalid float value"),
        (["--v0s", "31"], "v0=31.0 is invalid"),
    ],
)
def test_bad_command_line_arguments_exit_2_with_one_line(tmp_path, capsys, argv, message):
    assert main(["conservatism", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("ncbf-gym conservatism: error:")


def test_ctrl_c_says_it_was_interrupted(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(conservatism, "run_conservatism", interrupted)
    assert main(["-q", "conservatism", "--out", str(tmp_path / "o")]) == 130
    captured = capsys.readouterr()
    expected = f"ncbf-gym conservatism: interrupted; nothing written to {tmp_path / 'o'}"
    assert captured.err.strip() == expected and captured.out == ""
    assert not (tmp_path / "o").exists()  # the folder it created is gone
