"""The hard part of the default filter (input limits + upper speed row + sampled guard) is
feasible on the whole safe set of the declared lead, and that safe set is viable.

The safe set is built here from the hand-written braking-distance formula of
``reference.sampled_loss``, independent of the package; its viability is checked by
integrating the ego under maximum braking with scipy's DOP853 against the lead braking at
its declared deceleration until it stops.
"""

from __future__ import annotations

import numpy as np
import pytest
import reference as ref
from scipy.integrate import solve_ivp

from ncbf_gym import barriers
from ncbf_gym.core.barriers import sampled
from ncbf_gym.core.model import model_of
from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments.feasibility import feasibility_map, hard_verdict
from ncbf_gym.filter import SafetyFilter
from ncbf_gym.params import ACCParams

P = ACCParams()
B = P.cd * P.g  # the ego's maximum braking [m/s^2]
DECLARED = [None, 2.5 * B, 0.5 * B]  # default lead_decel (cd g), 2.5 cd g, 0.5 cd g
N_AXIS = 40  # speeds per axis; 40 x 40 x 75 offsets = 120,000 states
OFFSETS = np.concatenate(
    [[0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3], np.geomspace(1e-2, 200.0, 69)]
)  # [m] above the boundary h_b = 0
INTEGRATION_TOL = 1e-9  # [m]: what the brute-force minimum gap may be off by


def hand_loss(v, w, beta):
    """``L(v, w)`` [m] of the braking-distance set for a lead braking at ``beta``."""
    return ref.sampled_loss(v, w, beta, P)


def safe_grid(beta):
    """120,000 states ``(v, z, w, offset)`` of the safe set: every speed pair of a 40 x 40
    grid on [0, 40]^2 m/s (the diagonal v = w included), at the gaps ``a0 + L + offset``.
    Where ``a0 + L`` rounds below the boundary it is moved up to the next float, so that
    ``z - a0 - L >= 0`` holds in floating point at every state."""
    axis = np.linspace(0.0, 40.0, N_AXIS)
    v, w, off = (a.ravel() for a in np.meshgrid(axis, axis, OFFSETS, indexing="ij"))
    loss = hand_loss(v, w, beta)
    z = P.a0 + loss + off
    below = (z - P.a0) - loss < 0.0
    z[below] = np.nextafter(z[below], np.inf)
    return v, z, w, off


@pytest.mark.parametrize("lead_decel", DECLARED, ids=["cd_g", "2.5_cd_g", "0.5_cd_g"])
def test_hard_part_is_feasible_on_120000_states_of_the_safe_set(lead_decel):
    beta = B if lead_decel is None else lead_decel
    v, z, w, off = safe_grid(beta)
    assert v.size == 120_000
    h = (z - P.a0) - hand_loss(v, w, beta)
    assert np.all(h >= 0.0)
    on_boundary = h == 0.0
    assert on_boundary.sum() >= 1_000  # the boundary itself is in the sample
    assert np.sum((h > 0) & (h <= 1e-6)) >= 1_000  # and states within 1e-6 m of it
    assert z.max() > 200.0 and np.all(z >= P.a0)
    # The package's h_b is the same function of the state.
    guard = barriers.sampled_guard(v, z, w, P, lead_decel=lead_decel)
    np.testing.assert_allclose(guard.h, h, rtol=0, atol=1e-12)
    # The hard part admits an input at every state, so the default filter is feasible too.
    assert hard_verdict(v, z, w, P, lead_decel=lead_decel).all()
    default = SafetyFilter("ncbf", guard="sampled", params=P, lead_decel=lead_decel)
    assert default.problem(v, z, w, np.zeros_like(v)).feasible.all()
    # h is the gap braking at cd g leaves above a0 (test below), so the closed-form bound
    # admits maximum braking exactly where h clears the guard's margin; the kernel lifts
    # the bound to -cd g on the rest of the safe set, the strip 0 <= h < GAP_MARGIN.
    model, dt, target = model_of(P), P.dt, P.a0 + sampled.GAP_MARGIN
    natural = np.array(
        [sampled.max_accel(*x, model, beta, dt, target) for x in zip(v, z, w, strict=True)]
    )
    clear = np.abs(h - sampled.GAP_MARGIN) > 1e-9
    assert np.array_equal((natural >= -B)[clear], (h >= sampled.GAP_MARGIN)[clear])
    assert np.sum(h < sampled.GAP_MARGIN) >= 1_000
    # Just outside the safe set no input is admissible: the verdict is not always True.
    edge = off == 0.0
    for below in (1e-9, 1e-6, 1e-3, 1.0):
        outside = hard_verdict(v[edge], z[edge] - below, w[edge], P, lead_decel=lead_decel)
        assert not outside.any(), below


def test_hard_verdict_rejects_a_bad_lead_decel():
    with pytest.raises(ConfigError, match="lead_decel"):
        hard_verdict(10.0, 30.0, 10.0, P, lead_decel=-1.0)
    with pytest.raises(ConfigError, match="lead_decel"):
        feasibility_map(P, n_v=3, n_z=3, lead_decel=0.0)


# ---------------------------------------------------------------------- viability
def braking_run(resistance: bool):
    """The ego from 40 m/s under ``u = -cd M g`` until it stops, by DOP853: a dense
    ``(v, x)`` of time and the stop time [s]. The ODE is autonomous, so the run from any
    ``v0 <= 40`` m/s is this one from the time it passes ``v0``."""
    share = 1.0 if resistance else 0.0

    def rhs(_t, y):
        return [-B - share * float(ref.resistance(y[0], P)) / P.M, y[0]]

    def stop(_t, y):
        return y[0]

    stop.terminal = True
    sol = solve_ivp(
        rhs, (0.0, 60.0), [40.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-13,
        dense_output=True, events=stop,
    )  # fmt: skip
    t_stop = sol.t_events[0][0]

    def state(t):
        y = sol.sol(np.clip(t, 0.0, t_stop).ravel()).reshape(2, *np.shape(t))
        return np.maximum(y[0], 0.0), y[1]

    return state, t_stop


def min_gap(v0, z0, w0, beta, run, n_grid=400, rounds=80):
    """The smallest gap [m] over all time while the ego brakes at the limit from
    ``(v0, z0)`` and the lead brakes at ``beta`` from ``w0`` until it stops: on a time grid
    over the whole motion, refined by golden section around the grid's minimum."""
    state, t_stop = run
    lo, hi = np.zeros_like(v0), np.full_like(v0, t_stop)
    for _ in range(64):  # the time at which the 40 m/s run passes v0
        mid = 0.5 * (lo + hi)
        faster = state(mid)[0] > v0
        lo, hi = np.where(faster, mid, lo), np.where(faster, hi, mid)
    start = np.where(v0 == 0.0, t_stop, 0.5 * (lo + hi))
    x0 = state(start)[1]
    lead_stop = w0 / beta

    def gap(t):  # t of shape (n,) or (n, k)
        col = (slice(None),) + (None,) * (np.ndim(t) - 1)
        tl = np.minimum(t, lead_stop[col])
        lead = w0[col] * tl - 0.5 * beta * tl**2
        return z0[col] + lead - (state(start[col] + t)[1] - x0[col])

    horizon = np.maximum(t_stop - start, lead_stop)  # after it neither car moves
    s = np.linspace(0.0, 1.0, n_grid)
    grid = gap(horizon[:, None] * s)
    k = np.argmin(grid, axis=1)
    a = horizon * s[np.maximum(k - 1, 0)]
    b = horizon * s[np.minimum(k + 1, n_grid - 1)]
    phi = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(rounds):
        c, d = b - phi * (b - a), a + phi * (b - a)
        left = gap(c) < gap(d)
        a, b = np.where(left, a, c), np.where(left, d, b)
    return np.minimum(grid.min(axis=1), gap(0.5 * (a + b)))


@pytest.fixture(scope="module")
def runs():
    return {"resistance": braking_run(True), "no_resistance": braking_run(False)}


@pytest.mark.parametrize("lead_decel", DECLARED, ids=["cd_g", "2.5_cd_g", "0.5_cd_g"])
def test_max_braking_keeps_the_gap_above_a0_on_the_safe_set(lead_decel, runs):
    """2,000 states of the 120,000 (half on the boundary or within 1e-3 m of it): the ego
    braking at the limit keeps ``z >= a0`` against the declared lead, so the safe set is
    viable and its feasibility is not vacuous. Without the resistance (the ego braking at
    exactly ``cd g``) the smallest gap is ``a0 + offset``: ``L`` is the exact worst loss."""
    beta = B if lead_decel is None else lead_decel
    v, z, w, off = safe_grid(beta)
    rng = np.random.default_rng(7)
    near = np.flatnonzero(off <= 1e-3)
    pick = np.concatenate([rng.choice(near, 1_000, replace=False), rng.choice(v.size, 1_000)])
    v, z, w, off = v[pick], z[pick], w[pick], off[pick]
    assert np.sum(off == 0.0) > 100 and np.sum(v > w) > 500 and np.sum(v < w) > 500
    with_resistance = min_gap(v, z, w, beta, runs["resistance"])
    assert np.all(with_resistance >= P.a0 - INTEGRATION_TOL), np.min(with_resistance - P.a0)
    exact_brake = min_gap(v, z, w, beta, runs["no_resistance"])
    h = (z - P.a0) - hand_loss(v, w, beta)
    np.testing.assert_allclose(exact_brake - P.a0, h, rtol=0, atol=INTEGRATION_TOL)
    # And the brute force sees a violation: 0.1 m below the boundary the gap ends below a0.
    edge = off == 0.0
    moved = min_gap(v[edge], z[edge] - 0.1, w[edge], beta, runs["no_resistance"])
    np.testing.assert_allclose(moved - P.a0, h[edge] - 0.1, rtol=0, atol=INTEGRATION_TOL)
