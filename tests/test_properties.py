"""Property-based tests of the safety filter (hypothesis) over states, lead speeds, nominal
inputs (extremes included) and every barrier x guard x clf x backend combination.

Properties, for every certified input:

* it is finite and within the input limits ``[-cd M g, ca M g]``, always;
* where the QP is feasible it satisfies every row (input, speed, barrier, guard, CLF) to
  ``ROW_TOL`` (analytic) or :data:`ncbf_gym.qp.VERIFY_TOL` (a numeric backend), and it is
  optimal: no input of the feasible interval has a lower cost (analytic), and a numeric
  backend's input is within :data:`ncbf_gym.qp.OPTIMALITY_TOL` of the exact one;
* where the QP is infeasible ``feasible`` is False, ``status`` is ``infeasible`` and the
  input is the documented fallback (docs/design.md, "Fallback when the interval is empty");
* the batched and the scalar filters agree bit for bit, and so do ACCVectorEnv +
  VectorSafetyFilterWrapper and SafetyFilterWrapper(ACCEnv).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ncbf_gym import ACCEnv, ACCParams, SafetyFilter, barriers
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.qp import OPTIMALITY_TOL, VERIFY_TOL, assemble, backend_names
from ncbf_gym.wrappers import SafetyFilterWrapper, VectorSafetyFilterWrapper

P = ACCParams()
CONFIGS = list(
    itertools.product(["ncbf", "hocbf", "headway", "none"], ["braking", None], [False, True])
)
BACKENDS = backend_names()  # analytic, proxsuite and every installed qpsolvers solver
ROW_TOL = 1e-9
"""Tolerance of the analytic input on a row [m/s^2] (the clamp is exact; u = a M rounds)."""
EXAMPLES = {"analytic": 300}
"""Hypothesis examples per backend (numeric backends solve each state one by one)."""
NUMERIC_EXAMPLES = 25

# ---------------------------------------------------------------------- strategies
U_LIMITS = [P.u_min, P.u_max]
speeds = st.one_of(
    st.sampled_from([0.0, 1e-12, 0.1, P.vf, P.vT, P.vmax, 151.2, 300.0]),
    st.floats(0.0, 80.0, allow_nan=False, allow_infinity=False),
)
gaps = st.one_of(
    st.sampled_from([-50.0, -1e-9, 0.0, 1e-9, P.a0 - 1e-9, P.a0, P.a0 + 1e-9, 1000.0, 1e5]),
    st.floats(-20.0, 300.0, allow_nan=False, allow_infinity=False),
)
lead_speeds = st.one_of(st.sampled_from([0.0, P.vf, P.vmax]), st.floats(0.0, 55.0, allow_nan=False))
inputs = st.one_of(
    st.sampled_from([*U_LIMITS, 0.0, -1e12, 1e12, 2 * P.u_min, 2 * P.u_max]),
    st.floats(-1e7, 1e7, allow_nan=False, allow_infinity=False),
)
states = st.tuples(speeds, gaps, lead_speeds, inputs)
batches = st.lists(states, min_size=1, max_size=8)

EXTREMES = list(
    itertools.product(
        [0.0, P.vf, 40.0, 151.2],  # v [m/s]
        [-5.0, P.a0, 30.0, 1000.0],  # z [m]
        [0.0, 30.0],  # v_lead [m/s]
        [P.u_min, 0.0, P.u_max, 1e9],  # u_ref [N]
    )
)
"""A fixed grid of extreme states for the every-combination test (128 states)."""
EXTREMES_NUMERIC = list(
    itertools.product([0.0, 151.2], [-5.0, P.a0, 1000.0], [0.0, 30.0], [P.u_min, 1e9])
)
"""The smaller grid for numeric backends (24 states: proxsuite may take 0.1 s on one)."""


# ---------------------------------------------------------------------- the check
def _qp(flt: SafetyFilter, v, z, vl, u):
    rows = []
    lie = flt.barrier_lie(v, z, vl)
    if lie is not None:
        rows.append(("barrier", lie, flt.barrier_gain()))
    if flt.guard == "braking":
        rows.append(("guard", barriers.braking_guard(v, z, vl, flt.params), flt.guard_gain))
    clf = barriers.clf(v, flt.params) if flt.clf else None
    return assemble(v, u, rows, clf, flt.params)


def _cost(qp, i, a):
    """The QP's cost of input ``a`` [m/s^2] with the optimal slack."""
    delta = np.maximum(0.0, qp.clf[0][i] * a + qp.clf[1][i]) if qp.clf is not None else 0.0
    return (a - qp.a_ref[i]) ** 2 + qp.p * delta**2


def _expected_fallback(qp, i) -> float:
    """docs/design.md, "Fallback when the interval is empty": drop the speed rows; if the
    safety rows and the input limits still leave an interval, clamp into it; else the
    input nearest what the safety rows ask for, within the input limits [m/s^2]."""
    a_star = qp.unconstrained()[i]
    lo2, hi2, *_ = qp.interval(speed=False)
    if lo2[i] <= hi2[i]:
        return float(min(max(a_star, lo2[i]), hi2[i]))
    lo3, hi3, *_ = qp.interval(speed=False, inputs=False)
    target = (hi3[i] if hi3[i] < qp.input_lo[i] else lo3[i]) if lo3[i] <= hi3[i] else hi3[i]
    return float(min(max(target, qp.input_lo[i]), qp.input_hi[i]))


def check_filter(flt: SafetyFilter, exact: SafetyFilter, rows: list[tuple]) -> None:
    """Every property of the module docstring for the states ``rows``."""
    v, z, vl, u = (np.array(c, dtype=np.float64) for c in zip(*rows, strict=True))
    res = flt.certify(v, z, vl, u)
    ref = exact.certify(v, z, vl, u)
    numeric = flt.backend is not None
    assert np.all(np.isfinite(res.u)), res.u
    assert np.all((res.u >= P.u_min) & (res.u <= P.u_max)), res.u
    for field in ("slack", "barrier", "guard", "correction"):
        assert np.all(np.isfinite(getattr(res, field))), field
    qp = _qp(exact, v, z, vl, u)
    lo, hi, _, _, const_ok = qp.interval()
    exact_feasible = (lo <= hi) & const_ok
    np.testing.assert_array_equal(ref.feasible, exact_feasible)
    a = res.u / P.M
    status = res.status.astype(str)
    assert not any(s.startswith("failed") for s in status if not numeric), status
    for i in range(v.size):
        tol = VERIFY_TOL if numeric else ROW_TOL
        if res.feasible[i]:
            assert status[i] in ("optimal", "solved") or status[i].startswith("failed")
            assert not res.fallback[i]
            viol = qp.violation(np.array(a[i]), np.array(res.slack[i]))
            assert float(np.ravel(viol)[i]) <= tol, (rows[i], float(np.ravel(viol)[i]))
            if exact_feasible[i]:
                # The exact input is optimal: nothing in the interval costs less (a grid) ...
                grid = np.linspace(lo[i], hi[i], 2001)
                best = float(np.min(_cost(qp, i, grid)))
                exact_cost = float(_cost(qp, i, ref.u[i] / P.M))
                assert exact_cost <= best + 1e-9 * max(1.0, best), (rows[i], exact_cost, best)
                # ... and the filter's input is it (a numeric backend's within its tolerance).
                gap = abs(a[i] - ref.u[i] / P.M)
                assert gap <= (OPTIMALITY_TOL if numeric else 0.0), (rows[i], gap)
            else:  # a numeric point inside the verification band of an empty interval
                assert numeric and lo[i] - hi[i] <= 2 * VERIFY_TOL, rows[i]
        else:
            assert not exact_feasible[i], rows[i]  # a false "infeasible" is never reported
            assert res.fallback[i]
            assert status[i] == "infeasible" or status[i].startswith("failed"), status[i]
            assert a[i] == pytest.approx(_expected_fallback(qp, i), abs=1e-12), rows[i]
            assert res.u[i] == ref.u[i]  # the fallback is the analytic one, whoever solves


@pytest.fixture(scope="module")
def filters():
    cache = {}

    def get(barrier, guard, clf, solver):
        key = (barrier, guard, clf, solver)
        if key not in cache:
            cache[key] = SafetyFilter(barrier, guard, clf, solver=solver, params=P)
        return cache[key]

    return get


@pytest.mark.parametrize("solver", BACKENDS)
def test_filter_properties(filters, solver):
    """Hypothesis over states and configs; each example is a batch of 1-8 states."""

    @settings(
        max_examples=EXAMPLES.get(solver, NUMERIC_EXAMPLES),
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow],
    )
    @given(config=st.sampled_from(CONFIGS), rows=batches)
    def run(config, rows):
        check_filter(filters(*config, solver), filters(*config, "analytic"), rows)

    run()


@pytest.mark.parametrize("solver", BACKENDS)
@pytest.mark.parametrize(("barrier", "guard", "clf"), CONFIGS)
def test_every_combination_on_extreme_states(filters, barrier, guard, clf, solver):
    """Every barrier x guard x clf x backend on a fixed grid of extreme states."""
    flt = filters(barrier, guard, clf, solver)
    grid = EXTREMES if solver == "analytic" else EXTREMES_NUMERIC
    check_filter(flt, filters(barrier, guard, clf, "analytic"), grid)
    res = flt.certify(*(np.array(c) for c in zip(*grid, strict=True)))
    if barrier != "none" or guard is not None:
        assert res.feasible.any() and not res.feasible.all()  # both verdicts are exercised


@settings(max_examples=300, deadline=None, derandomize=True)
@given(config=st.sampled_from(CONFIGS), rows=batches)
def test_batched_and_scalar_filters_agree_bit_for_bit(filters, config, rows):
    flt = filters(*config, "analytic")
    batch = flt.certify(*(np.array(c, dtype=np.float64) for c in zip(*rows, strict=True)))
    for i, (v, z, vl, u) in enumerate(rows):
        one = flt.certify(float(v), float(z), float(vl), float(u))
        for name in ("u", "feasible", "slack", "barrier", "guard", "active", "status"):
            assert getattr(one, name) == np.asarray(getattr(batch, name))[i], (name, rows[i])


# ---------------------------------------------------------------------- vector vs scalar env
actions = st.one_of(
    st.sampled_from([-1.0, 0.0, 1.0, -5.0, 5.0]), st.floats(-1.5, 1.5, allow_nan=False)
)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    v0=st.one_of(st.sampled_from([0.0, 30.0, 55.0]), st.floats(0.0, 55.0)),
    z0=st.one_of(st.sampled_from([P.a0, 10.5, 1000.0]), st.floats(1.0, 300.0)),
    lead=st.sampled_from(["constant", "brake", "emergency_brake", "stop_and_go", "sine"]),
    config=st.sampled_from(CONFIGS),
    plan=st.lists(st.lists(actions, min_size=3, max_size=3), min_size=1, max_size=60),
)
def test_vector_wrapper_equals_scalar_wrapper(v0, z0, lead, config, plan):
    barrier, guard, clf = config
    n = 3
    venv = VectorSafetyFilterWrapper(
        ACCVectorEnv(n, v0=v0, z0=z0, lead=lead), barrier=barrier, guard=guard, clf=clf
    )
    envs = [
        SafetyFilterWrapper(ACCEnv(v0=v0, z0=z0, lead=lead), barrier=barrier, guard=guard, clf=clf)
        for _ in range(n)
    ]
    obs, _ = venv.reset(seed=4)
    singles = [env.reset(seed=4 + i)[0] for i, env in enumerate(envs)]
    np.testing.assert_array_equal(obs, np.stack(singles))
    done = np.zeros(n, dtype=bool)
    for step in plan:
        acts = np.array(step, dtype=np.float32).reshape(n, 1)
        obs, reward, term, _, info = venv.step(acts)
        for i, env in enumerate(envs):
            if done[i]:
                continue  # the vector env autoresets; the scalar one is not stepped again
            o, r, t, _, inf = env.step(acts[i])
            np.testing.assert_array_equal(obs[i], o)
            assert reward[i] == r and term[i] == t
            for key in ("safety/u_safe", "safety/feasible", "safety/active", "safety/guard"):
                assert info[key][i] == inf[key], key
            assert P.u_min <= inf["safety/u_safe"] <= P.u_max
            done[i] = t
