"""Every metric of ncbf_gym.experiments.metrics on hand-made trajectories with answers
worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ncbf_gym import ACCParams, InputError
from ncbf_gym.experiments.metrics import (
    METRICS,
    Trajectory,
    collision,
    episode_metrics,
    mean_abs_jerk,
    min_gap,
    min_ttc,
    reference_speed,
    speed_rmse,
    steps_below,
)

PARAMS = ACCParams()  # a0 = 10 m, vT = 24 m/s, dt = 0.1 s


def test_collision_looks_only_after_the_start():
    assert collision([5.0, 3.0, 0.0]) is True  # touching (z = 0) is a collision
    assert collision([5.0, 3.0, -0.5]) is True
    assert collision([5.0, 3.0, 0.1]) is False
    assert collision([0.0, 3.0]) is False  # z_0 is the start, not a step


def test_steps_below_a0_counts_steps_after_the_start():
    z = [9.0, 12.0, 9.99, 10.0, 4.0, 11.0]  # z_0 = 9 is not a step; 9.99 and 4 are
    assert steps_below(z, 10.0) == 2
    assert steps_below([20.0, 15.0], 10.0) == 0


def test_min_gap_includes_the_start():
    assert min_gap([8.0, 12.0, 9.5]) == 8.0
    assert min_gap([30.0, 12.0, 9.5]) == 9.5


def test_min_ttc_hand_computed():
    z = [100.0, 50.0, 30.0, 40.0]
    v = [20.0, 20.0, 15.0, 10.0]
    v_lead = [10.0, 10.0, 10.0, 10.0]
    # closing states: 100/10 = 10 s, 50/10 = 5 s, 30/5 = 6 s; the last is not closing
    assert min_ttc(z, v, v_lead) == pytest.approx(5.0)


def test_min_ttc_never_closing_is_inf_and_a_collision_is_zero():
    assert min_ttc([50.0, 60.0], [10.0, 10.0], [12.0, 12.0]) == math.inf
    assert min_ttc([5.0, -1.0], [20.0, 20.0], [0.0, 0.0]) == 0.0


def test_speed_rmse_to_vT_and_to_the_slower_lead():
    v = [0.0, 20.0, 24.0, 28.0]  # v_0 is not scored
    assert speed_rmse(v, 24.0) == pytest.approx(math.sqrt((16 + 0 + 16) / 3))
    v_lead = [30.0, 30.0, 14.0, 14.0]
    ref = reference_speed(v_lead, 24.0)
    np.testing.assert_array_equal(ref, [24.0, 24.0, 14.0, 14.0])
    assert speed_rmse(v, ref) == pytest.approx(math.sqrt((16 + 100 + 196) / 3))
    assert speed_rmse([5.0], 24.0) == 0.0


def test_mean_abs_jerk_hand_computed():
    dt = 0.1
    v = [10.0, 10.1, 10.3, 10.4]  # a = 1, 2, 1 m/s^2; jerk = +10, -10 m/s^3
    assert mean_abs_jerk(v, dt) == pytest.approx(10.0)
    assert mean_abs_jerk([10.0, 10.5, 11.0, 11.5], dt) == pytest.approx(0.0, abs=1e-9)
    assert mean_abs_jerk([10.0, 11.0], dt) == 0.0  # fewer than two accelerations


def _filtered_traj() -> Trajectory:
    return Trajectory(
        v=[20.0, 21.0, 22.0, 22.0],
        z=[15.0, 12.0, 9.0, 8.0],
        v_lead=[15.0, 15.0, 15.0, 15.0],
        u=[100.0, -200.0, -300.0],
        u_nominal=[100.0, 500.0, 700.0],
        intervened=[False, True, True],
        feasible=[True, True, False],
        fallback=[False, False, True],
        relaxed=[False, True, False],
        reward=[0.5, 0.25, 0.25],
        cost=[0.0, 1.0, 1.0],
        solve_time=[1e-5, 2e-5, 3e-5],
    )


def test_episode_metrics_filter_counts_hand_computed():
    m = episode_metrics(_filtered_traj(), PARAMS)
    assert list(m)[: len(METRICS)] == list(METRICS)
    assert m["reward"] == pytest.approx(1.0)
    assert m["cost"] == 2.0 and m["steps_below_a0"] == 2  # z = 9 and 8 < a0 = 10
    assert m["collision"] is False
    assert m["min_gap"] == 8.0
    # closing speeds 5, 6, 7, 7 m/s at gaps 15, 12, 9, 8 m: min(3, 2, 9/7, 8/7) = 8/7 s
    assert m["min_ttc"] == pytest.approx(8.0 / 7.0)
    assert m["interventions"] == 2
    assert m["intervention_rate"] == pytest.approx(2 / 3)
    assert m["mean_correction"] == pytest.approx((0 + 700 + 1000) / 3)
    assert m["infeasible_steps"] == 1 and m["fallback_steps"] == 1 and m["relaxed_steps"] == 1
    assert m["mean_solve_time"] == pytest.approx(2e-5)
    assert m["rmse_vT"] == pytest.approx(math.sqrt((9 + 4 + 4) / 3))
    assert m["rmse_ref"] == pytest.approx(math.sqrt((36 + 49 + 49) / 3))  # lead 15 < vT
    # a = 10, 10, 0 m/s^2 -> jerk 0, -100 m/s^3
    assert m["mean_abs_jerk"] == pytest.approx(50.0)


def test_unfiltered_trajectory_has_no_interventions():
    traj = Trajectory.unfiltered(
        v=[10.0, 11.0, 12.0], z=[20.0, 9.0, -1.0], v_lead=[0.0, 0.0, 0.0], u=[1.0, 2.0]
    )
    m = episode_metrics(traj, PARAMS)
    assert m["collision"] is True and m["min_ttc"] == 0.0
    assert m["interventions"] == 0 and m["mean_correction"] == 0.0
    assert m["relaxed_steps"] == 0 and m["fallback_steps"] == 0
    assert m["cost"] == 2.0 == m["steps_below_a0"]


def test_trajectory_rejects_mismatched_lengths():
    with pytest.raises(InputError, match="N \\+ 1"):
        Trajectory.unfiltered(v=[1.0, 2.0], z=[1.0, 2.0, 3.0], v_lead=[0.0, 0.0], u=[0.0])
    with pytest.raises(InputError, match="one value per step"):
        Trajectory.unfiltered(v=[1.0, 2.0], z=[1.0, 2.0], v_lead=[0.0, 0.0], u=[0.0, 1.0])
