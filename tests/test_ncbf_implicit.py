"""The implicit NCBF row (``barrier="ncbf_implicit"``, the default), against references.

* Its bound ``a_imp`` is the largest input of the input range at which the paper's row
  holds at the end of the period: the next state by scipy's DOP853 (rtol = atol = 1e-12,
  :func:`reference.ego_motion`), the row's ``Theta``, ``Lf Theta``, ``Lg Theta`` there by
  torch autograd of eq. (7) (:func:`reference.lie`), the root by bisection on that
  independent row; the two ends (the row met at full throttle; not even at full braking)
  by the reference's signs.
* Near rest behind a stopped lead, with a full-throttle reference, the explicit row
  (``"ncbf"``) alternates between the input limits every period, and the implicit row
  settles into a creep without reversal (docs/design.md, "The implicit NCBF row": the
  binding loop's slope is ``1 - lambda dt`` explicit, ``1 / (1 + lambda dt)`` implicit,
  with ``lambda dt = (dTheta/dz) / |dTheta/dv| dt``, which the test also evaluates by
  autograd at the states of the loop: ``> 2`` there, where the explicit loop is unstable).
"""

from __future__ import annotations

import numpy as np
import pytest
import reference as ref
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from ncbf_gym import ACCParams, SafetyFilter
from ncbf_gym.core.barriers.implicit import holds, lie, max_accel, row_at_next, surely_holds
from ncbf_gym.core.barriers.sampled import FLOOR
from ncbf_gym.core.model import model_of
from ncbf_gym.dynamics import step

P = ACCParams()
M_ = model_of(P)
U_LO, U_HI = P.u_min, P.u_max


def reference_row(u: float, v: float, z: float, w: float) -> float:
    """The paper's row ``Lf + Lg u + K Theta`` [1/s] at the state reached by holding
    ``u`` [N] for ``dt`` from ``(v, z)`` behind a lead at ``w`` (held), independently."""
    dist, v1 = ref.ego_motion(v, u, P, [P.dt])
    z1 = z + w * P.dt - dist[0]
    h, lf, lg = ref.lie(ref.ncbf_value, v1[0], z1, w, P)
    return float(lf + lg * u + P.K * h)


def reference_bound(v: float, z: float, w: float) -> float | None:
    """The largest ``u`` [N] of the input range where :func:`reference_row` holds (the
    root by bisection to 1e-7 N), ``U_HI`` if it holds there, ``None`` if not at
    ``U_LO``."""
    if reference_row(U_HI, v, z, w) >= 0.0:
        return U_HI
    if reference_row(U_LO, v, z, w) < 0.0:
        return None
    lo, hi = U_LO, U_HI
    while hi - lo > 1e-7:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reference_row(mid, v, z, w) >= 0.0 else (lo, mid)
    return lo


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    v=st.floats(0.5, 30.0),
    z=st.floats(9.0, 60.0),
    w=st.floats(0.0, 30.0),
)
def test_the_bound_is_the_largest_input_meeting_the_row_at_the_next_sample(v, z, w):
    if z <= P.a0:  # below a0: the paper's explicit row, a lower bound on u
        h, lf, lg = ref.lie(ref.ncbf_value, v, z, w, P)
        got = lie(v, z, w, M_, np.array([P.K, P.dt, 0.0, 0.0]))
        assert got[2] >= 0.0
        np.testing.assert_allclose(got, (h, lf + P.K * h, lg), rtol=1e-10, atol=1e-15)
        return
    a_imp = max_accel(v, z, w, M_, P.K, P.dt)
    expected = reference_bound(v, z, w)
    if expected is None:  # not met even at full braking: extrapolated below it
        assert FLOOR <= a_imp < U_LO / P.M
    elif expected == U_HI:
        assert a_imp == pytest.approx(U_HI / P.M, abs=1e-12)
    else:  # the DOP853 row is exact to ~1e-12 1/s; dG/du ~ 1e-7 1/(N s)
        assert a_imp * P.M == pytest.approx(expected, abs=1e-3), (v, z, w)


def test_the_three_cases_occur_in_the_test_box():
    """The property above is not vacuous: each case occurs (states picked by hand)."""
    assert reference_bound(10.0, 40.0, 15.0) == U_HI  # far behind: met at full throttle
    assert reference_bound(25.0, 10.5, 0.0) is None  # fast, close to a stopped lead
    root = reference_bound(5.0, 12.0, 5.0)
    assert root is not None and U_LO < root < U_HI


def test_the_row_is_computed_only_where_it_can_bind():
    """The default filter solves the QP without the implicit row first and keeps that
    solution ``u_free`` where the row holds at it (docs/design.md, "The row computed only
    where it can bind"). Against the independent row of :func:`reference_row`:
    ``u_free`` is the guard preset's input (the same QP without the barrier); where the
    reference row holds at ``u_free`` the filter returns ``u_free`` itself, and elsewhere
    (a feasible QP, the row not relaxed) ``min(u_free, u*)`` with ``u*`` the reference
    bound. Both cases occur (states near the lead's speed; references at full throttle or
    uniform)."""
    rng = np.random.default_rng(7)
    default, free = SafetyFilter(params=P), SafetyFilter.from_preset("guard", params=P)
    kept = bound = 0
    for _ in range(120):
        v, z = rng.uniform(0.5, 20.0), rng.uniform(10.0, 40.0)
        w = max(0.0, v + rng.uniform(-3.0, 3.0))  # a lead near the ego's speed
        u_ref = U_HI if rng.random() < 0.5 else rng.uniform(U_LO, U_HI)
        got, u_free = default.certify(v, z, w, u_ref), free.certify(v, z, w, u_ref).u
        margin = reference_row(u_free, v, z, w)
        if z > P.a0 and margin > 1e-9 and got.feasible:  # holds at the solution without it
            assert got.u == u_free, (v, z, w, u_ref)
            kept += 1
        elif z > P.a0 and margin < -1e-9 and got.feasible and got.relaxation == 0.0:
            expected = reference_bound(v, z, w)
            assert got.u == pytest.approx(min(u_free, expected), abs=1e-3), (v, z, w, u_ref)
            bound += 1
    assert kept >= 40 and bound >= 8, (kept, bound)


@njit
def _sure_and_exact(v, z, w, u, m, k, out):
    """Per state: surely_holds, the exact row G(x1(u), u) (the exact flow) and holds' ok."""
    for i in range(v.size):
        out[0, i] = surely_holds(v[i], z[i], w[i], m, k[0], k[1], u[i])
        out[1, i] = row_at_next(u[i], v[i], z[i], w[i], m, k[0], k[1])
        out[2, i] = holds(v[i], z[i], w[i], m, k, u[i])[1]


def _reference_row_of(p: ACCParams, u: float, v: float, z: float, w: float) -> float:
    """:func:`reference_row` for the parameters ``p`` (DOP853 flow, autograd row)."""
    dist, v1 = ref.ego_motion(v, u, p, [p.dt])
    h, lf, lg = ref.lie(ref.ncbf_value, v1[0], z + w * p.dt - dist[0], w, p)
    return float(lf + lg * u + p.K * h)


@pytest.mark.parametrize(
    "p",
    [P, ACCParams(K=1.0), ACCParams(d=(0.01, 0.0), Delta=0.3), ACCParams(M=3000.0, r2=0.6)],
    ids=["paper", "K=1", "d2=0", "heavy"],
)
def test_the_row_without_the_flow_says_holds_only_where_the_row_holds(p):
    """``surely_holds`` (docs/design.md, "The row without the flow") is a sufficient
    condition: on 60,000 states and inputs of the state box (uniform, and close behind a
    lead near the ego's speed), wherever it says the row holds, the row at the next state
    by the exact flow holds, and so does the independent row (DOP853 flow, autograd
    derivatives) at the 25 such states where the row is smallest. ``holds`` gives the
    exact flow's verdict everywhere (the condition only spares the flow). It decides most
    states (not vacuous) and leaves some to the flow."""
    rng = np.random.default_rng(3)
    n = 30_000
    v = np.concatenate([rng.uniform(0.0, 40.0, n), rng.uniform(0.0, 30.0, n)])
    z = np.concatenate([rng.uniform(p.a0, 200.0, n), p.a0 + rng.uniform(0.0, 40.0, n)])
    w = np.concatenate([rng.uniform(0.0, 40.0, n), np.maximum(0.0, v[n:] + rng.uniform(-5, 5, n))])
    u = rng.uniform(p.u_min, p.u_max, 2 * n)
    out = np.empty((3, 2 * n))
    _sure_and_exact(v, z, w, u, model_of(p), np.array([p.K, p.dt, 0.0, 0.0]), out)
    sure, g, ok = out[0] != 0.0, out[1], out[2] != 0.0
    assert not np.any(sure & (g < 0.0)), np.flatnonzero(sure & (g < 0.0))[:5]
    np.testing.assert_array_equal(ok, (g >= 0.0) & (z > p.a0))
    assert 0.3 < sure.mean() and (~sure & (g >= 0.0)).sum() > 100, (sure.mean(), (g >= 0).mean())
    for i in np.flatnonzero(sure)[np.argsort(g[sure])[:25]]:
        assert _reference_row_of(p, u[i], v[i], z[i], w[i]) >= 0.0, (v[i], z[i], w[i], u[i])


def closed_loop(barrier: str, steps: int = 40, z0: float = 11.7):
    """Full throttle asked from rest ``z0`` [m] behind a stopped lead, through
    ``barrier`` soft below the sampled guard; returns speeds [m/s] and forces [N]."""
    flt = SafetyFilter(barrier, guard="sampled", params=P)
    v, z, vs, us = 0.0, z0, [0.0], []
    for _ in range(steps):
        u = flt.certify(v, z, 0.0, U_HI).u
        v, z, _ = step(v, z, 0.0, u, P)
        vs.append(v)
        us.append(u)
    return np.array(vs), np.array(us)


def test_the_explicit_row_chatters_at_rest_behind_a_stopped_lead():
    v, u = closed_loop("ncbf")
    lam_dt = [P.dt * dz / abs(dv) for _, dv, dz in (_grad(s, 11.7) for s in (0.0, v.max()))]
    assert min(lam_dt) > 2.0, lam_dt  # the explicit loop's slope 1 - lambda dt < -1
    at_limits = np.isclose(u, U_HI) | np.isclose(u, U_LO)
    sign_flips = np.sum(np.diff(np.sign(u)) != 0)
    assert at_limits[:30].all() and sign_flips >= 30, (at_limits, sign_flips)


def test_the_implicit_row_settles_at_rest_behind_a_stopped_lead():
    v, u = closed_loop("ncbf_implicit")
    jerk = np.abs(np.diff(u / P.M)) / P.dt
    assert np.all(v >= 0.0)
    # after the first period the binding row holds the ego to a slow creep, no reversal
    assert np.sum(np.diff(np.sign(np.diff(v[2:]))) != 0) == 0, v
    assert np.mean(jerk[3:]) < 1.0, np.mean(jerk[3:])


def _grad(v: float, z: float) -> tuple[float, float, float]:
    """``(Theta, dTheta/dv [s/m], dTheta/dz [1/m])`` of eq. (7) by torch autograd."""
    tv = torch.tensor(v, dtype=torch.float64, requires_grad=True)
    tz = torch.tensor(z, dtype=torch.float64, requires_grad=True)
    h = ref.ncbf_value(tv, tz, None, P)
    dv, dz = torch.autograd.grad(h, (tv, tz))
    return float(h.detach()), float(dv), float(dz)
