"""Lead-vehicle profiles: physical limits, exact distances, seeding, pickling, bad input."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from ncbf_gym import ACCParams, ConfigError, InputError
from ncbf_gym.lead import (
    LEAD_MAX_ACCEL,
    LEAD_MAX_DECEL,
    LEAD_PROFILES,
    BrakeLead,
    CallableLead,
    ConstantLead,
    LeadProfile,
    PiecewiseLead,
    RandomLead,
    SineLead,
    StopAndGoLead,
    make_lead,
)

PARAMS = ACCParams()
DT = PARAMS.dt
T_END = 120.0  # [s] long enough for several stop-and-go cycles and random segments


def _speeds(profile: LeadProfile, dt: float = 0.01, t_end: float = T_END) -> np.ndarray:
    return np.array([profile.speed(k * dt) for k in range(round(t_end / dt) + 1)])


def _linear_speed(t: float) -> float:
    return 5.0 + 0.5 * t


@pytest.mark.parametrize("name", LEAD_PROFILES)
def test_builtin_profiles_respect_the_physical_limits(name):
    profile = make_lead(name, PARAMS)
    profile.reset(np.random.default_rng(3))
    assert profile.name == name
    v = _speeds(profile)
    h = 0.01  # [s]
    acc = np.diff(v) / h  # [m/s^2] a finite difference is exact on linear pieces
    assert np.all(np.isfinite(v))
    assert v.min() >= 0.0
    assert v.max() <= profile.max_speed + 1e-9
    assert profile.max_speed <= PARAMS.vmax
    assert acc.min() >= -profile.max_decel - 1e-6
    assert acc.min() >= -LEAD_MAX_DECEL
    assert acc.max() <= LEAD_MAX_ACCEL + 1e-6
    assert profile.speed(0.0) == pytest.approx(PARAMS.vf)


@pytest.mark.parametrize("name", LEAD_PROFILES)
def test_distance_is_the_exact_integral_of_the_speed(name):
    """Per step, and summed over 120 s: no drift between the lead's speed and the gap."""
    profile = make_lead(name, PARAMS)
    profile.reset(np.random.default_rng(4))
    n = round(T_END / DT)
    total = 0.0
    for k in range(n):
        t = k * DT
        d = profile.distance(t, DT)
        # Simpson's rule on 20 sub-intervals: exact for the piecewise-linear speeds except
        # at a kink, to ~1e-4 m there; the sine to ~1e-12 m.
        s = np.linspace(t, t + DT, 21)
        w = np.ones(21)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        ref = DT / 60.0 * float(np.dot(w, [profile.speed(x) for x in s]))
        assert d == pytest.approx(ref, abs=2e-4)
        assert d >= 0.0
        total += d
    if isinstance(profile, PiecewiseLead):
        assert total == pytest.approx(profile._position(n * DT), abs=1e-8)


def test_constant_distance_is_v_dt_bit_for_bit():
    """What dynamics.step assumes without lead_distance, so the paper's numbers match."""
    profile = make_lead("constant", PARAMS)
    for k in (0, 1, 17, 299, 10_000):
        assert profile.distance(k * DT, DT) == PARAMS.vf * DT
        assert profile.speed(k * DT) == PARAMS.vf


def test_named_profiles_scale_with_the_ego_capability():
    cap = PARAMS.cd * PARAMS.g  # [m/s^2]
    limits = {name: make_lead(name, PARAMS).max_decel for name in LEAD_PROFILES}
    assert limits["constant"] == 0.0
    assert limits["brake"] == pytest.approx(0.9 * cap)
    assert limits["stop_and_go"] == pytest.approx(0.5 * cap)
    assert limits["random"] == pytest.approx(0.75 * cap)
    assert limits["sine"] < cap
    assert limits["emergency_brake"] == pytest.approx(2.0 * cap)  # beyond capability
    weaker = ACCParams(cd=0.2)
    assert make_lead("brake", weaker).max_decel == pytest.approx(0.9 * 0.2 * PARAMS.g)


def test_brake_event_shape():
    lead = BrakeLead(speed=20.0, t_brake=5.0, decel=4.0, v_low=0.0, hold=3.0, accel=2.0)
    assert lead.speed(4.9) == 20.0
    assert lead.speed(7.5) == pytest.approx(10.0)
    assert lead.speed(10.0) == 0.0  # stops at 5 + 20/4 = 10 s
    assert lead.speed(12.9) == 0.0
    assert lead.speed(14.0) == pytest.approx(2.0)
    assert lead.speed(100.0) == pytest.approx(20.0)
    stay = BrakeLead(speed=20.0, t_brake=1.0, decel=4.0, hold=math.inf)
    assert stay.speed(1000.0) == 0.0
    partial = BrakeLead(speed=20.0, t_brake=0.0, decel=5.0, v_low=10.0, hold=1.0, accel=1.0)
    assert partial.speed(2.0) == pytest.approx(10.0)
    assert partial.speed(3.0) == pytest.approx(10.0)


def test_stop_and_go_repeats():
    lead = StopAndGoLead(speed=10.0, cruise=2.0, decel=2.0, stop=1.0, accel=1.0)
    cycle = 2.0 + 5.0 + 1.0 + 10.0  # [s]
    for t in (0.5, 3.0, 7.5, 12.0):
        assert lead.speed(t + 3 * cycle) == pytest.approx(lead.speed(t), abs=1e-9)
    assert lead.speed(7.5) == 0.0


def test_sine_is_exact():
    lead = SineLead(mean=10.0, amplitude=2.0, period=10.0, phase=0.3)
    w = 2 * math.pi / 10.0
    t, dt = 3.3, 0.1
    exact = 10.0 * dt + 2.0 / w * (math.cos(w * t + 0.3) - math.cos(w * (t + dt) + 0.3))
    assert lead.distance(t, dt) == pytest.approx(exact, rel=1e-14)
    assert lead.max_decel == pytest.approx(2.0 * w)
    flat = SineLead(mean=13.89, amplitude=0.0)
    assert flat.distance(7.0, DT) == 13.89 * DT


def test_random_profile_is_seeded_by_the_rng():
    a, b = make_lead("random", PARAMS), make_lead("random", PARAMS)
    a.reset(np.random.default_rng(7))
    b.reset(np.random.default_rng(7))
    np.testing.assert_array_equal(_speeds(a, 0.1), _speeds(b, 0.1))
    b.reset(np.random.default_rng(8))
    assert not np.array_equal(_speeds(a, 0.1), _speeds(b, 0.1))
    # Reset with the same generator state replays the episode.
    a.reset(np.random.default_rng(7))
    np.testing.assert_array_equal(_speeds(a, 0.1), _speeds(make_lead_seeded(7), 0.1))


def make_lead_seeded(seed: int) -> LeadProfile:
    lead = make_lead("random", PARAMS)
    lead.reset(np.random.default_rng(seed))
    return lead


@pytest.mark.parametrize("name", LEAD_PROFILES)
def test_profiles_pickle_mid_episode(name):
    lead = make_lead(name, PARAMS)
    lead.reset(np.random.default_rng(1))
    before = [lead.speed(k * DT) for k in range(200)]
    clone = pickle.loads(pickle.dumps(lead))
    after = [lead.speed(k * DT) for k in range(200, 600)]
    assert [clone.speed(k * DT) for k in range(200, 600)] == after
    assert clone.speed(0.0) == before[0]


def test_make_lead_accepts_mappings_instances_and_callables():
    lead = make_lead({"name": "brake", "decel": 7.0, "t_brake": 2.0}, PARAMS)
    assert isinstance(lead, BrakeLead) and lead.decel == 7.0 and lead.t_brake == 2.0
    assert lead.v0 == PARAMS.vf
    own = ConstantLead(speed=5.0)
    copied = make_lead(own, PARAMS)
    assert copied is not own and copied.speed(3.0) == 5.0
    fn = make_lead(_linear_speed, PARAMS)
    assert isinstance(fn, CallableLead)
    assert fn.speed(2.0) == 6.0
    assert fn.distance(2.0, 1.0) == pytest.approx(6.25)  # trapezoid is exact on a line
    assert pickle.loads(pickle.dumps(fn)).speed(4.0) == 7.0
    seeded = RandomLead(seed=3)
    assert seeded.speed(50.0) == RandomLead(seed=3).speed(50.0)


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(ConfigError) as err:
        make_lead("tailgate", PARAMS)
    for name in LEAD_PROFILES:
        assert name in str(err.value)
    with pytest.raises(ConfigError, match="decel"):
        make_lead({"name": "brake", "deceleration": 3.0}, PARAMS)
    with pytest.raises(ConfigError, match="'name'"):
        make_lead({"decel": 3.0}, PARAMS)
    with pytest.raises(ConfigError):
        make_lead(42, PARAMS)


@pytest.mark.parametrize(
    "build",
    [
        lambda: BrakeLead(decel=0.0),
        lambda: BrakeLead(decel=LEAD_MAX_DECEL * 1.01),
        lambda: BrakeLead(decel=float("nan")),
        lambda: BrakeLead(speed=-1.0),
        lambda: BrakeLead(speed=10.0, v_low=11.0),
        lambda: StopAndGoLead(accel=LEAD_MAX_ACCEL + 1.0),
        lambda: StopAndGoLead(speed=10.0, cruise=0.0, stop=0.0, v_low=10.0),
        lambda: SineLead(mean=5.0, amplitude=6.0),
        lambda: SineLead(amplitude=10.0, period=1.0),
        lambda: SineLead(period=0.0),
        lambda: RandomLead(max_duration=1.0, min_duration=2.0),
        lambda: RandomLead(p_cruise=1.5),
        lambda: PiecewiseLead(10.0, [(1.0, -20.0)]),
        lambda: PiecewiseLead(10.0, [(1.0,)]),
        lambda: ConstantLead(speed="fast"),
        lambda: CallableLead(3.0),
    ],
)
def test_bad_parameters_are_config_errors(build):
    with pytest.raises(ConfigError):
        build()


@pytest.mark.parametrize("value", [float("nan"), -1.0, float("inf"), "x"])
def test_callable_returning_a_bad_speed_is_an_input_error(value):
    lead = CallableLead(lambda t: value)
    with pytest.raises(InputError, match="t=0"):
        lead.speed(0.0)


def test_piecewise_holds_at_rest_and_at_the_cap():
    lead = PiecewiseLead(4.0, [(10.0, -2.0), (3.0, 0.0), (100.0, 1.0)], v_max=6.0)
    assert lead.speed(2.0) == 0.0
    assert lead.speed(9.0) == 0.0
    assert lead.speed(14.0) == pytest.approx(1.0)
    assert lead.speed(100.0) == 6.0
    assert lead.max_speed == 6.0
    # The distance while stopped is 0 and the braking distance is v^2 / (2 a) = 4 m.
    assert lead.distance(0.0, 10.0) == pytest.approx(4.0)
    assert lead.distance(3.0, 5.0) == 0.0


@pytest.mark.parametrize("name", LEAD_PROFILES)
def test_table_equals_stepping_bit_for_bit(name):
    params = ACCParams()
    for seed in range(3):
        batched, stepped = make_lead(name, params), make_lead(name, params)
        batched.reset(np.random.default_rng(seed))
        stepped.reset(np.random.default_rng(seed))
        speeds, dists = batched.table(700, params.dt)
        assert speeds.shape == (701,) and dists.shape == (700,)
        for k in range(700):
            assert speeds[k] == stepped.speed(k * params.dt)
            assert dists[k] == stepped.distance(k * params.dt, params.dt)
        assert speeds[700] == stepped.speed(700 * params.dt)


def test_table_of_a_callable_lead():
    lead = make_lead(lambda t: 10.0 + 0.1 * t)
    speeds, dists = lead.table(10, 0.1)
    np.testing.assert_allclose(speeds, 10.0 + 0.01 * np.arange(11), rtol=0, atol=1e-12)
    np.testing.assert_allclose(dists, 0.1 * (10.0 + 0.01 * np.arange(10) + 0.005), atol=1e-12)
