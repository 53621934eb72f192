"""The RK4 zero-order hold against a tight adaptive integrator, and the stop at v = 0."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ncbf_gym import InputError
from ncbf_gym.dynamics import drift, input_gain, resistance, step


def test_resistance_and_vector_fields(params):
    v = np.array([0.0, 1.0, 20.0])
    np.testing.assert_allclose(resistance(v, params), [0.0, 0.1 + 5 + 0.25, 0.1 + 100 + 100])
    fv, fz = drift(v, 50.0, 13.89, params)
    np.testing.assert_allclose(fv, -resistance(v, params) / params.M)
    np.testing.assert_allclose(fz, 13.89 - v)
    assert input_gain(params) == (1 / params.M, 0.0)


def _reference(v0, z0, v_lead, u, params, dt):
    def rhs(_t, y):
        v = y[0]
        return [(u - resistance(v, params)) / params.M, v_lead - v]

    sol = solve_ivp(rhs, (0.0, dt), [v0, z0], method="DOP853", rtol=1e-13, atol=1e-13)
    return sol.y[0, -1], sol.y[1, -1]


def test_rk4_error_against_dop853_is_below_1e9(params):
    rng = np.random.default_rng(0)
    n = 200
    v = rng.uniform(2.0, 40.0, n)  # far enough from 0 that no step brakes to a halt
    z = rng.uniform(0.0, 150.0, n)
    vl = rng.uniform(0.0, 40.0, n)
    u = rng.uniform(params.u_min, params.u_max, n)
    v1, z1, dist = step(v, z, vl, u, params)
    ref = np.array([_reference(*args, params, params.dt) for args in zip(v, z, vl, u, strict=True)])
    assert np.max(np.abs(v1 - ref[:, 0])) < 1e-10  # [m/s]
    assert np.max(np.abs(z1 - ref[:, 1])) < 1e-9  # [m]
    np.testing.assert_allclose(z1, z + vl * params.dt - dist)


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
    v, _, _ = step(0.0, 10.0, 0.0, 1000.0, params, substeps=1, dt=1e-3)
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


@pytest.mark.parametrize(
    ("kwargs", "match"), [({"dt": -0.1}, "dt="), ({"substeps": 0}, "substeps=")]
)
def test_bad_integration_settings(params, kwargs, match):
    with pytest.raises(InputError, match=match):
        step(10.0, 50.0, 10.0, 0.0, params, **kwargs)


def test_scalar_path_equals_the_batched_path_bit_for_bit(params):
    rng = np.random.default_rng(7)
    n = 4000
    v = rng.uniform(0.0, 60.0, n)
    v[:400] = rng.uniform(0.0, 0.5, 400)  # near rest: stops inside a substep, pulling away
    v[:50] = 0.0
    z = rng.uniform(-5.0, 200.0, n)
    vl = rng.uniform(0.0, 55.0, n)
    u = rng.uniform(params.u_min * 1.5, params.u_max * 1.5, n)
    u[:50:2] = params.r0 * rng.uniform(0.0, 2.0, 25)  # around static friction
    lead = np.where(rng.random(n) < 0.5, np.nan, rng.uniform(0.0, 5.5, n))
    for substeps in (1, 10):
        with_lead = ~np.isnan(lead)
        bv, bz, bd = step(
            v,
            z,
            vl,
            u,
            params,
            substeps=substeps,
            lead_distance=np.where(with_lead, lead, vl * params.dt),
        )
        stopped = 0
        for i in range(n):
            kw = {"lead_distance": float(lead[i])} if with_lead[i] else {}
            sv, sz, sd = step(
                float(v[i]), float(z[i]), float(vl[i]), float(u[i]), params, substeps=substeps, **kw
            )
            assert type(sv) is float and type(sz) is float
            assert (sv, sz, sd) == (bv[i], bz[i], bd[i]), i
            stopped += sv == 0.0
        assert stopped > 50  # the sample covers braking to a halt and staying at rest
