"""Closed-form Lie derivatives against torch autograd of independent definitions."""

import numpy as np
import pytest
from reference import resistance  # Fr(v) written out from eq. (26), not the package's

from ncbf_gym import barriers

torch = pytest.importorskip("torch")

N_STATES = 10_000


def _states(seed=0):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.01, 40.0, N_STATES)
    z = rng.uniform(-5.0, 150.0, N_STATES)
    vl = rng.uniform(0.0, 40.0, N_STATES)
    keep = np.abs(v - vl) > 1e-3  # away from the guard's kink at v = v_lead
    return v[keep], z[keep], vl[keep]


def _autograd_lie(h_of, v, z, vl, params):
    """(h, Lf h, Lg h) with the gradient of h(v, z, v_lead) taken by autograd."""
    tv = torch.tensor(v, dtype=torch.float64, requires_grad=True)
    tz = torch.tensor(z, dtype=torch.float64, requires_grad=True)
    tl = torch.tensor(vl, dtype=torch.float64)
    h = h_of(tv, tz, tl)
    grads = torch.autograd.grad(h.sum(), (tv, tz), allow_unused=True)
    dv, dz = (np.zeros_like(v) if g is None else g.numpy() for g in grads)
    fv = -resistance(v, params) / params.M
    fz = vl - v
    return h.detach().numpy(), dv * fv + dz * fz, dv / params.M


def _check(ours, ref):
    for a, b in zip(ours, ref, strict=True):
        scale = np.max(np.abs(b))
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-12 * scale)


def test_ncbf_matches_autograd(params):
    v, z, vl = _states(0)
    d1, d2 = params.d

    def h(tv, tz, _tl):
        norm = torch.sqrt((tv + d1) ** 2 + (tz + d2) ** 2)
        return torch.exp((tz - params.a0) / (norm + params.r) - params.Delta) - 1

    _check(barriers.ncbf(v, z, vl, params), _autograd_lie(h, v, z, vl, params))


def test_ncbf_inner_set_is_theta_ge_delta_norm(params):
    v, z, vl = _states(1)
    big_theta = barriers.ncbf(v, z, vl, params).h
    norm = np.hypot(v + params.d[0], z + params.d[1])
    inner = (z - params.a0) >= params.Delta * (norm + params.r)
    np.testing.assert_array_equal(big_theta >= 0, inner)
    assert np.all(z[big_theta >= 0] > params.a0)


def test_ncbf_has_relative_degree_one_where_theta_nonzero(params):
    v, z, vl = _states(2)
    lie = barriers.ncbf(v, z, vl, params)
    theta = z - params.a0
    assert np.all(lie.Lg[theta > 1e-9] < 0)
    assert np.all(lie.Lg[theta < -1e-9] > 0)


def test_hocbf_matches_autograd(params):
    v, z, vl = _states(3)
    p1, p2 = barriers.HOCBF_GAINS
    _check(
        barriers.hocbf(v, z, vl, params),
        _autograd_lie(lambda tv, tz, tl: (tl - tv) + p1 * (tz - params.a0), v, z, vl, params),
    )
    # The row is exactly u <= Fr + M((p1 + p2)(vL - v) + p1 p2 (z - a0)).
    lie = barriers.hocbf(v, z, vl, params)
    u_bound = -(lie.Lf + p2 * lie.h) / lie.Lg
    expected = resistance(v, params) + params.M * ((p1 + p2) * (vl - v) + p1 * p2 * (z - params.a0))
    np.testing.assert_allclose(u_bound, expected, rtol=1e-9, atol=1e-6)


def test_headway_matches_autograd(params):
    v, z, vl = _states(4)
    brake = params.cd * params.g

    def h(tv, tz, tl):
        return tz - barriers.HEADWAY_TIME * tv - (tl - tv) ** 2 / (2 * brake)

    _check(barriers.headway(v, z, vl, params), _autograd_lie(h, v, z, vl, params))


def test_braking_guard_matches_autograd(params):
    v, z, vl = _states(5)
    brake = params.cd * params.g

    def h(tv, tz, tl):
        return tz - params.a0 - torch.clamp(tv**2 - tl**2, min=0.0) / (2 * brake)

    nominal = barriers.braking_guard(v, z, vl, params, lead_decel=0.0)
    _check(nominal, _autograd_lie(h, v, z, vl, params))
    # The robust drift adds dh/dv_lead * (-cd g), dh/dv_lead by autograd too.
    tl = torch.tensor(vl, dtype=torch.float64, requires_grad=True)
    hb = h(torch.tensor(v), torch.tensor(z), tl)
    (dvl,) = torch.autograd.grad(hb.sum(), (tl,))
    robust = barriers.braking_guard(v, z, vl, params)
    expected = nominal.Lf + dvl.numpy() * (-brake)
    np.testing.assert_allclose(robust.Lf, expected, rtol=1e-6, atol=1e-12 * np.abs(expected).max())


def test_braking_guard_is_satisfiable_by_maximum_braking(params):
    v, z, vl = _states(6)
    lie = barriers.braking_guard(v, z, vl, params)
    hdot_at_max_brake = lie.Lf + lie.Lg * params.u_min
    assert np.all(hdot_at_max_brake[v > vl] >= 0)


def test_clf_matches_autograd(params):
    v, z, vl = _states(7)
    _check(
        barriers.clf(v, params),
        _autograd_lie(lambda tv, _tz, _tl: (tv - params.vT) ** 2, v, z, vl, params),
    )
