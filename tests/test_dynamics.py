"""The exact zero-order-hold flow against a tight adaptive integrator and a quadrature of
the stop, and the stop at v = 0."""

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from ncbf_gym import ACCParams, InputError
from ncbf_gym.dynamics import drift, input_gain, resistance, step


def test_resistance_and_vector_fields(params):
    v = np.array([0.0, 1.0, 20.0])
    fr = [0.0, 0.1 + 5 + 0.25, 0.1 + 100 + 100]  # r0 sgn(v) + r1 v + r2 v^2 [N], by hand
    np.testing.assert_allclose(resistance(v, params), fr)
    fv, fz = drift(v, 50.0, 13.89, params)
    np.testing.assert_allclose(fv, -np.array(fr) / 1650.0)
    np.testing.assert_allclose(fz, 13.89 - v)
    assert input_gain(params) == (1 / 1650.0, 0.0)


def _reference(v0, z0, v_lead, u, params, dt):
    def rhs(_t, y):
        v = y[0]  # Fr(v) of eq. (26), written out
        fr = params.r0 * np.sign(v) + params.r1 * v + params.r2 * v * v
        return [(u - fr) / params.M, v_lead - v]

    sol = solve_ivp(rhs, (0.0, dt), [v0, z0], method="DOP853", rtol=1e-13, atol=1e-13)
    return sol.y[0, -1], sol.y[1, -1]


def test_exact_flow_against_dop853_is_below_1e9(params):
    rng = np.random.default_rng(0)
    n = 300
    v = rng.uniform(2.0, 55.0, n)  # far enough from 0 that no step brakes to a halt
    z = rng.uniform(0.0, 150.0, n)
    vl = rng.uniform(0.0, 40.0, n)
    u = rng.uniform(params.u_min, params.u_max, n)
    # Around the sign change of the Riccati discriminant, u = r0 - r1^2/(4 r2) (-24.9 N),
    # where the closed form turns from tanh to tan, and around u = r0 (no drive).
    u_flip = params.r0 - params.r1**2 / (4 * params.r2)
    u[:40] = u_flip + np.concatenate([np.linspace(-1e-6, 1e-6, 20), np.linspace(-1, 1, 20)])
    u[40:50] = params.r0 + np.linspace(-1e-3, 1e-3, 10)
    u[50:52] = (params.u_min, params.u_max)
    v1, z1, dist = step(v, z, vl, u, params)
    ref = np.array([_reference(*args, params, params.dt) for args in zip(v, z, vl, u, strict=True)])
    assert np.max(np.abs(v1 - ref[:, 0])) < 1e-10  # [m/s]
    assert np.max(np.abs(z1 - ref[:, 1])) < 1e-9  # [m]
    np.testing.assert_allclose(z1, z + vl * params.dt - dist)


def _reference_halt(v0, z0, v_lead, u, params, dt):
    """DOP853 up to the exact time the ego stops (an event at v = 0), then at rest."""

    def rhs(_t, y):
        v = y[0]
        fr = params.r0 * np.sign(v) + params.r1 * v + params.r2 * v * v
        return [(u - fr) / params.M, v_lead - v]

    def stops(_t, y):
        return y[0]

    stops.terminal, stops.direction = True, -1
    sol = solve_ivp(rhs, (0.0, dt), [v0, z0], method="DOP853", rtol=1e-13, atol=1e-13, events=stops)
    assert sol.status == 1, "the reference did not stop within the period"
    t_stop, z_stop = sol.t_events[0][0], sol.y_events[0][0][1]
    return z_stop + v_lead * (dt - t_stop)


def _halting_steps(params, n=200):
    """Steps that brake to a halt inside the period: v0 in [0.001, 0.37] m/s at 95-100 %
    of maximum braking (a stop within 0.1 s); the gap of step() and of the reference."""
    rng = np.random.default_rng(3)
    v = rng.uniform(0.001, 0.37, n)
    u = rng.uniform(params.u_min, 0.95 * params.u_min, n)
    vl = rng.uniform(0.0, 5.0, n)
    v1, z1, _ = step(v, 50.0, vl, u, params)
    states = zip(v, [50.0] * n, vl, u, strict=True)
    ref = np.array([_reference_halt(*s, params, params.dt) for s in states])
    return v1, z1, ref


def test_braking_to_a_halt_against_dop853_with_a_stop_event(params):
    """The closed-form stop time and distance agree with the integrator's stop event
    (measured: about 1e-12 m)."""
    v1, z1, ref = _halting_steps(params)
    assert np.all(v1 == 0.0)  # at rest, never reversing
    assert np.max(np.abs(z1 - ref)) < 1e-9  # [m]


@pytest.mark.parametrize("r2", [0.25, 0.0])
def test_stopping_distance_against_a_quadrature(r2):
    """Braking to rest inside the period: the distance is ``int_0^v0 M w / (Fr(w) - u) dw``
    (the speed as the variable of integration), by adaptive quadrature."""
    p = ACCParams(r2=r2)
    for v0 in (0.01, 0.1, 0.3, 0.39):
        for u in (p.u_min, 0.7 * p.u_min, 0.99 * p.u_min):

            def integrand(w, u=u):
                return p.M * w / (p.r0 + p.r1 * w + p.r2 * w * w - u)

            ref, _ = quad(integrand, 0.0, v0, epsabs=1e-15, epsrel=1e-13)
            v1, _, dist = step(v0, 50.0, 0.0, u, p)
            if v1 == 0.0:
                assert abs(dist - ref) < 1e-12, (v0, u)


def test_braking_to_a_halt_stops_at_zero_and_stays(params):
    v, z = np.array([0.5]), np.array([20.0])
    for _ in range(20):
        v, z, _ = step(v, z, 0.0, params.u_min, params)
        assert v[0] >= 0.0
    assert v[0] == 0.0
    # Distance to stop from 0.5 m/s at about cd g: v^2 / (2 a) = 0.0319 m.
    assert 20.0 - z[0] == pytest.approx(0.5**2 / (2 * (0.4 * 9.81)), rel=1e-2)
    # Holding still under a traction force below the Coulomb friction.
    v2, z2, _ = step(np.array([0.0]), np.array([5.0]), 0.0, 0.05, params)
    assert v2[0] == 0.0 and z2[0] == 5.0


def test_pulling_away_from_rest_feels_coulomb_friction(params):
    v, _, _ = step(0.0, 10.0, 0.0, 1000.0, params, dt=1e-3)
    # (u - r0)/M, not u/M: the 0.1 N friction is a 1e-4 relative effect, the viscous 1e-6.
    assert v == pytest.approx((1000.0 - params.r0) / params.M * 1e-3, rel=1e-5)
    assert abs(v - 1000.0 / params.M * 1e-3) > 5e-8


def test_lead_distance_overrides_constant_lead(params):
    _, z_const, d = step(10.0, 50.0, 10.0, 0.0, params)
    _, z_given, _ = step(10.0, 50.0, 10.0, 0.0, params, lead_distance=0.5)
    assert z_given == pytest.approx(50.0 + 0.5 - d)
    assert z_const == pytest.approx(50.0 + 1.0 - d)


def test_batched_equals_elementwise(params):
    rng = np.random.default_rng(1)
    v = rng.uniform(0, 30, 16)
    u = rng.uniform(params.u_min, params.u_max, 16)
    batched = step(v, 40.0, 13.89, u, params)
    for i in range(16):
        single = step(v[i], 40.0, 13.89, u[i], params)
        for b, s in zip(batched, single, strict=True):
            assert b[i] == s


@pytest.mark.parametrize("dt", [-0.1, 0.0, float("nan")])
def test_bad_period(params, dt):
    with pytest.raises(InputError, match="dt="):
        step(10.0, 50.0, 10.0, 0.0, params, dt=dt)


def test_scalar_path_equals_the_batched_path_bit_for_bit(params):
    rng = np.random.default_rng(7)
    n = 4000
    v = rng.uniform(0.0, 60.0, n)
    v[:400] = rng.uniform(0.0, 0.5, 400)  # near rest: stops inside the period, pulling away
    v[:50] = 0.0
    z = rng.uniform(-5.0, 200.0, n)
    vl = rng.uniform(0.0, 55.0, n)
    u = rng.uniform(params.u_min * 1.5, params.u_max * 1.5, n)
    u[:50:2] = params.r0 * rng.uniform(0.0, 2.0, 25)  # around static friction
    lead = np.where(rng.random(n) < 0.5, np.nan, rng.uniform(0.0, 5.5, n))
    for dt in (0.01, 0.1):
        with_lead = ~np.isnan(lead)
        bv, bz, bd = step(
            v,
            z,
            vl,
            u,
            params,
            dt=dt,
            lead_distance=np.where(with_lead, lead, vl * dt),
        )
        stopped = 0
        for i in range(n):
            kw = {"lead_distance": float(lead[i])} if with_lead[i] else {}
            sv, sz, sd = step(
                float(v[i]), float(z[i]), float(vl[i]), float(u[i]), params, dt=dt, **kw
            )
            assert type(sv) is float and type(sz) is float
            assert (sv, sz, sd) == (bv[i], bz[i], bd[i]), i
            stopped += sv == 0.0
        assert stopped > 20  # the sample covers braking to a halt and staying at rest


def test_a_car_the_braking_bound_keeps_moving_does_not_stop_within_the_period(params):
    """The flow skips the stop time where ``v0 + dt (a - (2 s0 + k v0) v0) >= 1e-9 v0``
    (``core/flow.py``): on braking inputs near that bound, DOP853 with a stop event (the
    reference of the halting tests) finds no stop within the period wherever it holds,
    and the flow's speed stays positive and matches the integrator's."""
    rng = np.random.default_rng(5)
    dt, m_ = params.dt, params.M
    s0, k = 0.5 * params.r1 / m_, params.r2 / m_
    v0 = rng.uniform(0.05, 3.0, 400)
    a_min = -v0 / dt * rng.uniform(0.9, 1.1, 400)  # the bound's acceleration near -v0/dt
    a = a_min + (2.0 * s0 + k * v0) * v0
    u = np.maximum(a * m_ + params.r0, params.u_min)
    skipped = 0
    for v, force in zip(v0, u, strict=True):
        acc = (force - params.r0) / m_
        if v + dt * (acc - (2.0 * s0 + k * v) * v) < 1e-9 * v:
            continue
        skipped += 1

        def rhs(_t, y, force=force):
            return [(force - (params.r0 + params.r1 * y[0] + params.r2 * y[0] ** 2)) / m_, 0.0]

        def stops(_t, y):
            return y[0]

        stops.terminal, stops.direction = True, -1
        sol = solve_ivp(
            rhs, (0.0, dt), [v, 0.0], method="DOP853", rtol=1e-13, atol=1e-13, events=stops
        )
        assert sol.status == 0 and sol.t_events[0].size == 0, (v, force)
        v1, _, _ = step(v, 50.0, 0.0, force, params)
        assert v1 > 0.0 and abs(v1 - sol.y[0, -1]) < 1e-10, (v, force, v1, sol.y[0, -1])
    assert 100 < skipped < 400, skipped  # both sides of the bound occur
