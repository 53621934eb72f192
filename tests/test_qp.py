"""The filter's QP against numeric QP solvers called directly and against brute force.

The QP is written out in ``tests/reference.py`` from its definition (scaled units, the
rows of the filter's docstring, the barrier's Lie triple by torch autograd) and handed to
daqp, quadprog and proxsuite through qpsolvers, which never see the package's code; and
the analytic input is checked against a brute-force minimisation over a fine grid.
"""

import warnings

import numpy as np
import pytest
import qpsolvers
import reference as ref
from helpers import random_states

from ncbf_gym import SafetyFilter

BAND = 1e-6
"""Boundary band [m/s^2]: states whose feasible interval is empty or non-empty by less
than this (the reference's margin) may get either verdict from a numeric solver;
elsewhere verdicts must agree."""
REL_TOL = 1e-9
"""Relative agreement of the analytic input with an active-set solver: |u - u_solver| <=
1e-9 max(1 N, |u_solver|) + ABS_TOL_N[solver] (the README's goal against daqp is 1e-9)."""
ABS_TOL_N = {"quadprog": 0.0, "daqp": 1e-7}
"""What the solver itself adds [N]: on these states daqp's inputs are up to 2.8e-8 N from
the brute-force reference's (quadprog's 3.4e-11 N, the analytic filter's 3.6e-12 N)."""
OPTIMALITY_TOL_N = 5e-6 * 1650.0
"""The filter's documented largest distance of an accepted numeric input from the exact
optimum: 5e-6 m/s^2, 8.25e-3 N at the paper's mass."""

CONFIGS = [(b, clf) for b in ("ncbf", "hocbf", "headway", "none") for clf in (False, True)]


def _solve_directly(sol: ref.Solution, solver: str) -> np.ndarray:
    """The input [N] of ``solver`` on each state's QP, NaN where it finds no point."""
    u = np.full(sol.a.size, np.nan)
    for i in range(sol.a.size):
        problem = ref.matrices(sol, i)
        if problem is None:  # a constant safety row fails: no point exists
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            x = qpsolvers.solve_qp(*problem, solver=solver)
        if x is not None:
            u[i] = x[0] * sol.M
    return u


def _states(barrier, clf, guard, n, seed):
    cfg = ref.Config(barrier=barrier, guard=guard == "braking", clf=clf)
    v, z, vl, u = random_states(n, seed)
    return cfg, (v, z, vl, u), ref.solve(cfg, v, z, vl, u)


def _agree(res, sol, u_ref_solver, tol_newton=None, solver="quadprog"):
    """The filter's result ``res`` against a solver's inputs: verdicts outside the band,
    inputs where both found a point. Returns the largest input error [N]."""
    found = ~np.isnan(u_ref_solver)
    clear = np.abs(sol.margin) > BAND
    np.testing.assert_array_equal(res.feasible[clear], found[clear])
    np.testing.assert_array_equal(sol.feasible[clear], found[clear])  # the reference too
    both = res.feasible & found
    err = np.abs(res.u[both] - u_ref_solver[both])
    if tol_newton is None:  # relative agreement, the README's goal
        tol = REL_TOL * np.maximum(1.0, np.abs(u_ref_solver[both])) + ABS_TOL_N[solver]
        assert np.all(err <= tol), err.max()
    else:
        assert err.max() <= tol_newton, err.max()
    return err.max()


def _both_verdicts(sol, barrier, guard):
    if barrier != "none" or guard:  # both verdicts occur, so the comparison is not vacuous
        n = sol.a.size
        assert sol.feasible.sum() > 0.3 * n and (~sol.feasible).sum() > 0.02 * n


@pytest.mark.parametrize("guard", [None, "braking"])
@pytest.mark.parametrize(("barrier", "clf"), CONFIGS)
@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_analytic_agrees_with_active_set_solvers(solver, barrier, clf, guard):
    cfg, states, sol = _states(barrier, clf, guard, n=4_000, seed=CONFIGS.index((barrier, clf)))
    res = cfg.filter().certify(*states)
    _agree(res, sol, _solve_directly(sol, solver), solver=solver)
    _both_verdicts(sol, barrier, guard)


@pytest.mark.parametrize(("barrier", "clf"), CONFIGS)
@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_numeric_backends_through_the_filter_agree_with_quadprog(solver, barrier, clf):
    """The filter's numeric path (its own matrices, the verification) on 1,000 states:
    no failure is reported and the inputs are the directly solved ones."""
    cfg, states, sol = _states(barrier, clf, "braking", n=1_000, seed=20 + len(barrier))
    res = cfg.filter(solver).certify(*states)
    status = res.status.astype(str)
    assert not np.any(np.char.startswith(status, "failed")), set(status.tolist())
    _agree(res, sol, _solve_directly(sol, "quadprog"), tol_newton=OPTIMALITY_TOL_N)
    _both_verdicts(sol, barrier, "braking")


@pytest.mark.slow
@pytest.mark.parametrize(("barrier", "clf"), CONFIGS)
def test_proxsuite_agrees_to_a_millinewton(barrier, clf):
    cfg, states, sol = _states(barrier, clf, "braking", n=2_000, seed=7)
    res = cfg.filter("proxsuite").certify(*states)
    status = res.status.astype(str)
    assert not np.any(np.char.startswith(status, "failed")), set(status.tolist())
    _agree(res, sol, _solve_directly(sol, "quadprog"), tol_newton=1e-3)


@pytest.mark.parametrize(
    "flt",
    [SafetyFilter(clf=True), SafetyFilter(barrier="ncbf", guard=None, clf=True)],
    ids=["default", "paper"],
)
def test_the_rows_solver_solves_the_qp_the_backends_receive(flt):
    """``SafetyFilter.rows_solver`` on the rows of ``SafetyFilter.problem`` (what the bench
    times as the analytic solver alone) against quadprog on the same QP's matrices: the
    verdicts agree outside the boundary band, and the inputs within REL_TOL where both
    find a point; the inputs are certify's."""
    v, z, v_lead, u_ref = random_states(1_000, seed=11)
    solve, args = flt.rows_solver()
    problem = flt.problem(v, z, v_lead, u_ref)
    out = [solve(problem.kernel_rows(i), *args, float(u_ref[i])) for i in range(v.size)]
    u = np.array([o[0] for o in out])
    feasible = np.array([o[1] for o in out])
    u_qp = np.full(v.size, np.nan)
    for i in range(v.size):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            x = qpsolvers.solve_qp(*problem.matrices(i), solver="quadprog")
        if x is not None:
            u_qp[i] = x[0] * flt.params.M
    clear = np.abs(problem.hi - problem.lo) > BAND
    found = ~np.isnan(u_qp)
    np.testing.assert_array_equal(feasible[clear], found[clear])
    both = feasible & found
    assert both.sum() > 300 and (~feasible).sum() > 20  # neither comparison is vacuous
    tol = REL_TOL * np.maximum(1.0, np.abs(u_qp[both]))
    assert np.all(np.abs(u[both] - u_qp[both]) <= tol), np.abs(u[both] - u_qp[both]).max()
    res = flt.certify(v, z, v_lead, u_ref)
    np.testing.assert_array_equal(feasible, res.feasible)
    # certify computes the barrier's row only where it can bind: equal within its root's
    # tolerance (1e-9 m/s^2) elsewhere
    assert np.abs(u - res.u).max() <= 1e-9 * flt.params.M


def test_analytic_solution_satisfies_every_row_and_is_optimal(params):
    """Against a brute-force minimisation of the cost over a fine grid of the feasible
    interval (20,001 points), with every row evaluated at the certified input."""
    cfg = ref.Config(barrier="ncbf", guard=True, clf=True, params=params)
    v, z, vl, u = random_states(300, seed=11)
    res = cfg.filter().certify(v, z, vl, u)
    sol = ref.solve(cfg, v, z, vl, u)
    feasible = sol.feasible
    np.testing.assert_array_equal(res.feasible, feasible)
    a = res.u / params.M
    assert np.all(ref.max_violation(sol, a, res.slack)[feasible] <= 1e-12)
    grid = np.linspace(0, 1, 20_001)
    checked = 0
    for i in np.nonzero(feasible)[0][:100]:
        points = sol.lo[i] + (sol.hi[i] - sol.lo[i]) * grid
        best = ref.cost(sol.qp, points[None, :], idx=[i]).min()
        mine = ref.cost(sol.qp, a[i : i + 1], idx=[i])[0]
        assert mine <= best + 1e-9 * max(1.0, best), (i, mine, best)
        # and it is the grid's minimiser to within the grid spacing
        k = np.argmin(ref.cost(sol.qp, points[None, :], idx=[i])[0])
        assert abs(a[i] - points[k]) <= 2 * (sol.hi[i] - sol.lo[i]) / 20_000 + 1e-12
        checked += 1
    assert checked == 100
    assert np.all(res.u >= -params.cd * params.M * params.g)
    assert np.all(res.u <= params.ca * params.M * params.g)
