"""The strict priority of the filter below the sampled guard, against brute force.

With ``guard="sampled"`` the filter solves a lexicographic problem over the scaled input
``a = u/M`` [m/s^2] (``ncbf_gym.core.qp.relax``): the hard set is the input limits, the
upper speed row ``a <= Fr(v)/M + (vmax - v)`` and the guard ``a <= a_max``; among it the
inputs that violate the barrier row ``c a + b >= 0`` least; among those the ones that
violate the lower speed row ``a >= Fr(v)/M - (v - vmin)`` least; among those the
minimiser of the cost ``(a - a_ref)^2`` (``+ p delta^2`` with the CLF).

The reference enumerates that definition over a grid of ``a`` (step 1e-5 m/s^2 over the
input limits), then again over a window of step 1e-9 m/s^2 around the coarse answer,
with the hard set's upper end found by bisection on the hard rows (:func:`brute_force`).
The rows come from the definitions: the barrier's and the CLF's Lie derivatives by
torch autograd (``tests/reference.py``), the resistance written out; only ``a_max`` is
the package's (``ncbf_gym.barriers.sampled_guard``, checked against its own brute force
in ``tests/test_sampled_guard.py``).

The numeric backends (proxsuite and daqp) must give the analytic input on the same
states, relaxed and infeasible ones included, without a failed status.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
import reference as ref

from ncbf_gym import ACCParams, SafetyFilter
from ncbf_gym.barriers import sampled_guard
from ncbf_gym.filter.backends import OPTIMALITY_TOL

logger = logging.getLogger(__name__)
P = ACCParams()
B = P.cd * P.g
"""The ego's braking limit [m/s^2] (the lower input limit on ``a``)."""
A_HI = P.ca * P.g
COARSE = round((A_HI + B) / 1e-5) + 1
"""Points of the coarse grid over the input limits (step 1e-5 m/s^2)."""
WINDOW = 3e-5
"""Half-width of the fine window around the coarse answer [m/s^2] (step 1e-9)."""
A_TOL = 1e-8
"""Tolerance of the filter's input against the brute force [m/s^2]: the fine window's
step (1e-9) and round-off."""
RELAX_TOL = 1e-6
"""Tolerance of ``relaxation`` against the brute-force least violation [barrier/s]."""
BAND = 1e-9
"""Where the least violation is within this of 0 [barrier/s] round-off may decide
``relaxed``; the test counts such states and checks the flag elsewhere."""


def states(n: int, seed: int, beta: float):
    """``n`` states ``(v, z, v_lead, u_ref)`` with every case of the priority: on the
    declared safe set (gaps just above its boundary, where the barrier row is relaxed
    behind slower leads), anywhere (some outside it: the hard part infeasible), and crawls
    (``v`` in [0, 0.01] m/s, where the lower speed row asks for ``a`` near 0)."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.0, 40.0, n)
    v[: n // 8] = rng.uniform(0.0, 0.01, n // 8)
    v[n // 8 : n // 8 + 3] = 0.0
    w = rng.uniform(0.0, 40.0, n)
    loss = ref.braking_loss(v, w, B, beta)
    kind = rng.uniform(size=n)
    z = np.where(
        kind < 0.4,
        P.a0 + loss + rng.exponential(2.0, n),
        np.where(kind < 0.8, rng.uniform(P.a0 - 2.0, 150.0, n), P.a0 + loss),
    )
    u_ref = rng.uniform(1.5 * P.u_min, 1.5 * P.u_max, n)
    u_ref[::7] = P.u_max
    u_ref[1::7] = P.u_min
    return v, z, w, u_ref


def rows_of(barrier: str, clf: bool, v, z, w, u_ref, beta):
    """The rows of the priority problem from their definitions (batched)."""
    cfg = ref.Config(barrier=barrier, params=P)
    (h, lf, lg), gain = cfg.barrier_lie(v, z, w)
    fr_a = ref.resistance(v, P) / P.M
    out = {
        "a_ref": u_ref / P.M,
        "speed_hi": fr_a + (P.vmax - v),
        "speed_lo": fr_a - (v - P.vmin),
        "a_max": sampled_guard(v, z, w, P, lead_decel=beta).a_max,
        "c": lg * P.M,  # [barrier/s per m/s^2]
        "b": lf + gain * h,  # [barrier/s]
    }
    if clf:
        big_v, lf_v, lg_v = ref.lie(ref.clf_value, v, z, w, P)
        out["w"], out["e"] = lg_v * P.M, lf_v + P.chi3 * big_v
    return out


def brute_force(r: dict, i: int):
    """``(a, least barrier violation, least lower-speed violation)`` of state ``i`` by
    enumeration, or ``None`` where no point of the grid is in the hard set."""
    a_ref, c, b = r["a_ref"][i], r["c"][i], r["b"][i]
    speed_lo, speed_hi, a_max = r["speed_lo"][i], r["speed_hi"][i], r["a_max"][i]

    def hard(a):
        return (a >= -B) & (a <= A_HI) & (a <= speed_hi) & (a <= a_max)

    objectives = [
        lambda a: np.maximum(0.0, -(c * a + b)),
        lambda a: np.maximum(0.0, speed_lo - a),
    ]
    if "w" in r:  # d/da of (a - a_ref)^2 + p max(0, w a + e)^2
        wc, ec = r["w"][i], r["e"][i]

        def slope(a):
            return 2.0 * (a - a_ref) + 2.0 * P.p * wc * np.maximum(0.0, wc * a + ec)
    else:

        def slope(a):
            return 2.0 * (a - a_ref)

    coarse = np.linspace(-B, A_HI, COARSE)
    inside = hard(coarse)
    if not inside.any():
        return None
    last = int(np.nonzero(inside)[0][-1])
    end = coarse[last]
    if last + 1 < COARSE:  # the hard set's upper end, by bisection on the hard rows
        out = coarse[last + 1]
        for _ in range(200):
            mid = end + 0.5 * (out - end)
            if mid in (end, out):
                break
            end, out = (mid, out) if hard(mid) else (end, mid)
    a1, _ = ref.lexicographic(coarse[inside], objectives, slope)
    cand = np.concatenate([np.linspace(a1 - WINDOW, a1 + WINDOW, 60001), [-B, end]])
    cand = cand[hard(cand)]
    a, minima = ref.lexicographic(cand, objectives, slope)
    return a, minima[0], minima[1]


CASES = [("ncbf", False, 1.0, 100), ("ncbf", True, 0.5, 100), ("ncbf", False, 2.5, 40)]
SLOW_CASES = [
    (barrier, clf, k, 200)
    for barrier in ("ncbf", "hocbf", "headway")
    for clf in (False, True)
    for k in (0.5, 1.0, 2.5)
]


def check_priority(barrier: str, clf: bool, k: float, n: int, seed: int):
    """The filter against :func:`brute_force` on :func:`states`; returns the worst errors
    and the counts of each case."""
    beta = k * B
    v, z, w, u_ref = states(n, seed, beta)
    flt = SafetyFilter(barrier, guard="sampled", clf=clf, lead_decel=beta, params=P)
    res = flt.certify(v, z, w, u_ref)
    r = rows_of(barrier, clf, v, z, w, u_ref, beta)
    a = res.u / P.M
    worst = {"a": 0.0, "relaxation": 0.0}
    counts = {"infeasible": 0, "relaxed": 0, "speed_relaxed": 0, "band": 0}
    for i in range(n):
        state = (v[i], z[i], w[i], u_ref[i])
        bf = brute_force(r, i)
        if bf is None:  # the hard part is empty: the documented max-brake fallback
            counts["infeasible"] += 1
            assert not res.feasible[i] and res.fallback[i], state
            assert res.u[i] == P.u_min, state
            continue
        a_bf, viol_barrier, viol_speed = bf
        assert res.feasible[i] and not res.fallback[i], state
        worst["a"] = max(worst["a"], float(abs(a[i] - a_bf)))
        assert abs(a[i] - a_bf) <= A_TOL, (state, a[i], a_bf)
        worst["relaxation"] = max(worst["relaxation"], float(abs(res.relaxation[i] - viol_barrier)))
        assert res.relaxation[i] == pytest.approx(viol_barrier, abs=RELAX_TOL), state
        if viol_barrier <= BAND:
            counts["band"] += int(viol_barrier > 0.0)
            assert res.relaxation[i] <= BAND, state
        else:
            assert res.relaxed[i], state
        if viol_barrier == 0.0:
            assert not res.relaxed[i], state
        counts["relaxed"] += bool(res.relaxed[i])
        counts["speed_relaxed"] += int(viol_speed > BAND)
    return worst, counts


@pytest.mark.parametrize(("barrier", "clf", "k", "n"), CASES)
def test_priority_is_the_brute_force_lexicographic_optimum(barrier, clf, k, n):
    worst, counts = check_priority(barrier, clf, k, n, seed=11)
    logger.info(
        "%s clf=%s lead_decel=%g cd g: worst |a - a_bf| %.3g m/s^2, |relaxation - least "
        "violation| %.3g; %s",
        barrier,
        clf,
        k,
        worst["a"],
        worst["relaxation"],
        counts,
    )
    # The states cover every case of the priority.
    assert counts["infeasible"] >= 3 and counts["relaxed"] >= 2, counts
    assert counts["speed_relaxed"] >= 1, counts


@pytest.mark.slow
@pytest.mark.parametrize(("barrier", "clf", "k", "n"), SLOW_CASES)
def test_priority_is_the_brute_force_lexicographic_optimum_many(barrier, clf, k, n):
    worst, counts = check_priority(barrier, clf, k, n, seed=12)
    logger.info(
        "%s clf=%s lead_decel=%g cd g: worst |a - a_bf| %.3g m/s^2, |relaxation - least "
        "violation| %.3g; %s",
        barrier,
        clf,
        k,
        worst["a"],
        worst["relaxation"],
        counts,
    )


# ---------------------------------------------------------------------- numeric backends
BACKENDS = ["proxsuite", "daqp"]
"""Numeric backends that must solve the soft-mode QPs: proxsuite (the filter's own) and
one qpsolvers backend."""


def _backend_batch(clf: bool):
    """300 states with relaxed, infeasible and lower-speed-relaxed ones, and the analytic
    filter's result there."""
    v, z, w, u_ref = states(300, seed=21, beta=0.5 * B)
    exact = SafetyFilter("ncbf", guard="sampled", clf=clf, lead_decel=0.5 * B).certify(
        v, z, w, u_ref
    )
    return (v, z, w, u_ref), exact


@pytest.mark.parametrize("clf", [False, True])
@pytest.mark.parametrize("solver", BACKENDS)
def test_numeric_backends_give_the_analytic_input_in_soft_mode(solver, clf):
    args, exact = _backend_batch(clf)
    flt = SafetyFilter("ncbf", guard="sampled", clf=clf, solver=solver, lead_decel=0.5 * B)
    res = flt.certify(*args)
    status = res.status.astype(str)
    assert exact.relaxed.sum() >= 10 and (~exact.feasible).sum() >= 5  # both cases occur
    assert not [s for s in status if s.startswith("failed")], sorted(set(status))
    np.testing.assert_array_equal(status == "infeasible", ~exact.feasible)
    np.testing.assert_array_equal(status == "solved", exact.feasible)
    gap = np.abs(res.u - exact.u) / P.M
    logger.info("%s clf=%s: worst |a - a_exact| = %.3g m/s^2", solver, clf, np.max(gap))
    assert np.max(gap) <= OPTIMALITY_TOL, np.max(gap)
    np.testing.assert_array_equal(res.relaxed, exact.relaxed)
    np.testing.assert_array_equal(res.relaxation, exact.relaxation)


@pytest.mark.xfail(
    strict=True,
    reason="quadprog reports QPs with the CLF infeasible whose interval is the one point "
    "a = -cd g (the guard's bound clamped to -cd g on the safe set's boundary, or the "
    "barrier row relaxed to it): the opposite rows a <= -cd g and -a <= cd g, which its "
    "dual active-set method does not hold active together",
)
def test_quadprog_solves_the_one_point_qps_with_the_clf():
    (v, z, w, u_ref), exact = _backend_batch(True)
    exact_filter = SafetyFilter("ncbf", guard="sampled", clf=True, lead_decel=0.5 * B)
    qp = exact_filter.problem(v, z, w, u_ref)
    one = exact.feasible & (qp.lo == qp.hi)
    assert one.sum() >= 10 and np.all(qp.lo[one] == -B)
    flt = SafetyFilter("ncbf", guard="sampled", clf=True, solver="quadprog", lead_decel=0.5 * B)
    status = flt.certify(v[one], z[one], w[one], u_ref[one]).status.astype(str)
    assert not [s for s in status if s.startswith("failed")], sorted(set(status))
