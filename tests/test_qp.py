"""The exact analytic backend against daqp, quadprog and proxsuite on random states."""

import numpy as np
import pytest
from helpers import random_states

from ncbf_gym import SafetyFilter
from ncbf_gym.qp import VERIFY_TOL

BAND = 1e-6
"""Boundary band [m/s^2]: states whose feasible interval is empty or non-empty by less
than this may get either verdict from a numeric solver; elsewhere verdicts must agree."""

CONFIGS = [(b, clf) for b in ("ncbf", "hocbf", "headway", "none") for clf in (False, True)]


def _interval_margin(flt, v, z, vl, u):
    """``hi - lo`` of the exact interval (negative: infeasible), [m/s^2]."""
    from ncbf_gym import barriers
    from ncbf_gym.qp import assemble

    rows = []
    lie = flt.barrier_lie(v, z, vl)
    if lie is not None:
        rows.append(("barrier", lie, flt.barrier_gain()))
    if flt.guard:
        rows.append(("guard", barriers.braking_guard(v, z, vl, flt.params), flt.guard_gain))
    qp = assemble(v, u, rows, barriers.clf(v, flt.params) if flt.clf else None, flt.params)
    lo, hi, _, _, const_ok = qp.interval()
    return np.where(const_ok, hi - lo, -np.inf)


def _compare(barrier, clf, guard, solver, n, seed, tol_newton=None):
    v, z, vl, u = random_states(n, seed)
    exact = SafetyFilter(barrier, guard, clf).certify(v, z, vl, u)
    numeric = SafetyFilter(barrier, guard, clf, solver=solver).certify(v, z, vl, u)
    status = numeric.status.astype(str)
    assert not np.any(np.char.startswith(status, "failed")), set(status.tolist())
    margin = _interval_margin(SafetyFilter(barrier, guard, clf), v, z, vl, u)
    clear = np.abs(margin) > BAND
    np.testing.assert_array_equal(exact.feasible[clear], numeric.feasible[clear])
    both = exact.feasible & numeric.feasible
    err = np.abs(exact.u[both] - numeric.u[both])
    if tol_newton is None:  # relative agreement
        assert np.all(err <= 1e-6 * np.maximum(1.0, np.abs(exact.u[both]))), err.max()
    else:
        assert err.max() <= tol_newton
    # Both verdicts occur, so the comparison is not vacuous.
    if barrier != "none" or guard:
        assert exact.feasible.sum() > 0.3 * n and (~exact.feasible).sum() > 0.02 * n
    return err.max()


@pytest.mark.parametrize("guard", [None, "braking"])
@pytest.mark.parametrize(("barrier", "clf"), CONFIGS)
@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_analytic_agrees_with_active_set_solvers(solver, barrier, clf, guard):
    _compare(barrier, clf, guard, solver, n=10_000, seed=CONFIGS.index((barrier, clf)))


@pytest.mark.slow
@pytest.mark.parametrize(("barrier", "clf"), CONFIGS)
def test_proxsuite_agrees_to_a_millinewton(barrier, clf):
    _compare(barrier, clf, "braking", "proxsuite", n=2_000, seed=7, tol_newton=1e-3)


def test_analytic_solution_satisfies_every_row_and_is_optimal(params):
    """Against a brute-force minimisation of the same cost over a fine grid of a."""
    from ncbf_gym import barriers
    from ncbf_gym.qp import assemble, solve_analytic

    v, z, vl, u = random_states(300, seed=11)
    rows = [
        ("barrier", barriers.ncbf(v, z, vl, params), params.K),
        ("guard", barriers.braking_guard(v, z, vl, params), 1.0),
    ]
    qp = assemble(v, u, rows, barriers.clf(v, params), params)
    sol = solve_analytic(qp)
    feasible = sol.feasible
    assert np.all(qp.violation(sol.a, sol.delta)[feasible] <= 1e-12)
    lo, hi, *_ = qp.interval()
    grid = np.linspace(0, 1, 20_001)
    for i in np.nonzero(feasible)[0][:100]:
        a = lo[i] + (hi[i] - lo[i]) * grid
        w, e = qp.clf[0][i], qp.clf[1][i]
        cost = (a - qp.a_ref[i]) ** 2 + params.p * np.maximum(0, w * a + e) ** 2
        best = cost.min()
        mine = (sol.a[i] - qp.a_ref[i]) ** 2 + params.p * sol.delta[i] ** 2
        assert mine <= best + 1e-9 * max(1.0, best)
    assert np.all(sol.a >= qp.input_lo) and np.all(sol.a <= qp.input_hi)
    assert VERIFY_TOL * params.M < 2e-3  # the check of a backend's point, in newtons
