"""Property-based tests of the safety filter (hypothesis) against the independent reference
of ``tests/reference.py`` (the QP written out from its definition and solved by brute
force), over states, lead speeds, nominal inputs (extremes included) and every barrier x
guard x clf x backend combination.

Properties, for every certified input:

* it is finite and within the input limits ``[-cd M g, ca M g]``, always;
* ``feasible`` is the reference's verdict (except within ``BAND`` of the boundary, where
  round-off decides; a numeric backend's point may be accepted within its verification
  tolerance of an empty interval);
* where the QP is feasible: every row (input, speed, barrier, guard, CLF), evaluated by
  the reference, holds at the input and slack to ``ROW_TOL`` (analytic) or
  ``VERIFY_TOL`` (a numeric backend); the input is the reference optimum (to
  ``A_TOL``; a numeric backend's to ``OPTIMALITY_TOL``), no point of a fine grid of the
  reference's feasible interval costs less, and ``active`` names a row that is tight
  there (or ``none``/``clf`` where no bound moved the input);
* where it is infeasible: ``fallback``, status ``infeasible`` (or a reported failure) and
  the input is the reference fallback, built from the documented description;
* the barrier and guard values are the reference's, the slack covers the CLF row;
* the batched and the scalar filters agree bit for bit, and so do ACCVectorEnv +
  VectorSafetyFilterWrapper and SafetyFilterWrapper(ACCEnv).
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
import qpsolvers
import reference as ref
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ncbf_gym import ACCEnv, ACCParams
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.wrappers import SafetyFilterWrapper, VectorSafetyFilterWrapper

P = ACCParams()
CONFIGS = list(
    itertools.product(["ncbf", "hocbf", "headway", "none"], ["braking", None], [False, True])
)
NUMERIC = ["proxsuite", *sorted(qpsolvers.available_solvers)]
"""The filter's numeric backends: proxsuite and every installed qpsolvers solver."""
SLOW_BACKENDS = {"qpax"}
"""Backends whose property test runs with the slow tests (qpax compiles a JAX program
per batch shape: about a minute for its 25 examples)."""
BACKENDS = [
    pytest.param(name, marks=pytest.mark.slow) if name in SLOW_BACKENDS else name
    for name in ["analytic", *NUMERIC]
]
ROW_TOL = 1e-9
"""Tolerance of the analytic input on a row [m/s^2] (the clamp is exact; u = a M rounds)."""
A_TOL = 1e-11
"""Largest distance of the analytic input from the reference optimum or fallback [m/s^2]
(1.65e-8 N); the two differ by round-off (measured below 1e-13)."""
BAND = 1e-9
"""States whose reference margin is within this of 0 [m/s^2] may get either verdict."""
VERIFY_TOL = 1e-6
"""The filter's documented check of a numeric backend's point: 1e-6 m/s^2 on a row
(1.65e-3 N at the paper's mass) and 1e-6 m^2/s^3 on the CLF row."""
OPTIMALITY_TOL = 5e-6
"""The documented largest distance of an accepted numeric input from the exact optimum
[m/s^2] (8.25e-3 N)."""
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


def _config(barrier, guard, clf) -> ref.Config:
    return ref.Config(barrier=barrier, guard=guard == "braking", clf=clf, params=P)


# ---------------------------------------------------------------------- the check
def check_filter(cfg: ref.Config, solver: str, rows: list[tuple], flt=None) -> ref.Solution:
    """Every property of the module docstring for the states ``rows``."""
    flt = flt or cfg.filter(solver)
    v, z, vl, u = (np.array(c, dtype=np.float64) for c in zip(*rows, strict=True))
    res = flt.certify(v, z, vl, u)
    sol = ref.solve(cfg, v, z, vl, u)
    qp = sol.qp
    numeric = solver != "analytic"
    assert np.all(np.isfinite(res.u)), res.u
    assert np.all((res.u >= P.u_min) & (res.u <= P.u_max)), res.u
    for field in ("slack", "barrier", "guard", "correction"):
        assert np.all(np.isfinite(getattr(res, field))), field
    # The values of the functions, and the definitions of the derived fields.
    np.testing.assert_allclose(res.barrier, qp.barrier_value, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.guard, qp.guard_value, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(res.correction, res.u - u)
    np.testing.assert_array_equal(res.intervened, np.abs(res.u - u) > 1e-2)
    np.testing.assert_array_equal(res.fallback, ~res.feasible)
    a = res.u / P.M
    status = res.status.astype(str)
    assert not any(s.startswith("failed") for s in status if not numeric), status
    clear = np.abs(sol.margin) > BAND
    viol = ref.max_violation(sol, a, res.slack)
    free = ref.free_minimiser(qp)
    tight = ref.tight_rows(sol, a, tol=1e-9)
    for i in range(v.size):
        state = rows[i]
        failed = status[i].startswith("failed")  # the exact solution applied instead
        accepted = numeric and not failed  # the backend's own point was applied
        if clear[i]:
            assert res.feasible[i] == sol.feasible[i], (state, sol.margin[i])
        if res.feasible[i] != sol.feasible[i]:
            # Within BAND of an empty (or one-point) interval round-off decides, and a
            # backend's point is accepted within its verification tolerance.
            band = 2 * VERIFY_TOL if accepted else BAND
            assert abs(sol.margin[i]) <= band, (state, sol.margin[i])
            if res.feasible[i]:
                assert viol[i] <= (VERIFY_TOL if accepted else BAND), (state, viol[i])
            continue
        if res.feasible[i]:
            assert status[i] in (("solved",) if numeric else ("optimal",)) or failed, status[i]
            tol = VERIFY_TOL if accepted else ROW_TOL
            assert viol[i] <= tol, (state, viol[i])
            # The reference optimum, and nothing of a fine grid of the interval costs less.
            gap = abs(a[i] - sol.a[i])
            assert gap <= (OPTIMALITY_TOL if accepted else A_TOL), (state, gap)
            grid = np.linspace(sol.lo[i], sol.hi[i], 4001)
            best = float(np.min(ref.cost(qp, grid[None, :], idx=[i])))
            mine = float(ref.cost(qp, np.array([a[i]]), idx=[i])[0])
            slack = 1e-6 if accepted else 1e-12
            assert mine <= best + slack * max(1.0, best), (state, mine, best)
            if not numeric:
                _check_active(res.active[i], sol, i, a[i], free[i], tight[i])
                w_e = None if qp.clf is None else (qp.clf[0][i], qp.clf[1][i])
                expected = 0.0 if w_e is None else max(0.0, w_e[0] * a[i] + w_e[1])
                assert res.slack[i] == pytest.approx(expected, rel=1e-12, abs=1e-9), state
        else:
            assert status[i] == "infeasible" or failed, status[i]
            assert abs(a[i] - sol.a[i]) <= A_TOL, (state, a[i], sol.a[i], sol.fallback_step[i])
            assert viol[i] > 0.0 or not clear[i], state  # an infeasible QP has no such point
            if qp.clf is not None:  # the slack covers the CLF row at the applied input
                assert qp.clf[0][i] * a[i] + qp.clf[1][i] - res.slack[i] <= 1e-9, state
    return sol


def _check_active(active, sol, i, a, free, tight) -> None:
    """``active`` names the binding row: a row tight at ``a`` where a bound moved the input
    away from the free minimiser; else ``clf`` where the CLF row pulls the reference
    (``w a_ref + e > 0``), ``none`` where it does not."""
    qp = sol.qp
    if abs(a - free) > 1e-9 * max(1.0, abs(free)):
        assert active in tight, (active, tight, a, free)
        return
    # Moved by no more than round-off (e.g. a subnormal reference clamped onto a bound at
    # 0): "none" or the row it touched.
    if qp.clf is None:
        assert active == "none" or active in tight, (active, tight)
        return
    w, e = qp.clf[0][i], qp.clf[1][i]
    pull = w * qp.a_ref[i] + e
    if abs(pull) > 1e-12 * (abs(w * qp.a_ref[i]) + abs(e)) + 1e-12:
        assert active == ("clf" if pull > 0 else "none") or active in tight, (active, pull)
    else:  # the CLF row exactly at the reference: round-off decides
        assert active in ("clf", "none") or active in tight, active


@pytest.fixture(scope="module")
def filters():
    cache = {}

    def get(barrier, guard, clf, solver):
        key = (barrier, guard, clf, solver)
        if key not in cache:
            cache[key] = _config(barrier, guard, clf).filter(solver)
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
        check_filter(_config(*config), solver, rows, flt=filters(*config, solver))

    run()


def _extremes(filters, barrier, guard, clf, solver):
    grid = EXTREMES if solver == "analytic" else EXTREMES_NUMERIC
    sol = check_filter(
        _config(barrier, guard, clf), solver, grid, flt=filters(barrier, guard, clf, solver)
    )
    if barrier != "none" or guard is not None:
        assert sol.feasible.any() and not sol.feasible.all()  # both verdicts are exercised
    else:
        assert sol.feasible[np.array([s[0] for s in grid]) <= P.vmax].all()


@pytest.mark.parametrize(("barrier", "guard", "clf"), CONFIGS)
def test_every_combination_on_extreme_states(filters, barrier, guard, clf):
    """Every barrier x guard x clf on a fixed grid of extreme states (analytic)."""
    _extremes(filters, barrier, guard, clf, "analytic")


@pytest.mark.slow
@pytest.mark.parametrize("solver", NUMERIC)
@pytest.mark.parametrize(("barrier", "guard", "clf"), CONFIGS)
def test_every_combination_on_extreme_states_numeric(filters, barrier, guard, clf, solver):
    """Every barrier x guard x clf x numeric backend on the smaller grid of extremes."""
    _extremes(filters, barrier, guard, clf, solver)


SUBNORMAL = (2.2250738585e-313, -50.0, 0.0, -6474.6)
"""A speed below 1e-307 m/s closing on a stopped lead (found by hypothesis): the guard
row's coefficient -v / (cd g) is subnormal and ``-b / c`` overflows to inf."""


@pytest.mark.parametrize(("solver", "n"), [("analytic", 25), ("daqp", 1)])
def test_a_subnormal_speed_gives_no_warning(solver, n):
    flt = _config("ncbf", "braking", False).filter(solver)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = flt.certify(*(np.full(n, x) for x in SUBNORMAL))
    assert np.all(res.u == flt.certify(*SUBNORMAL).u)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(config=st.sampled_from(CONFIGS), rows=batches, pad=st.integers(0, 40))
def test_batched_and_scalar_filters_agree_bit_for_bit(filters, config, rows, pad):
    """The states certified one by one as floats, and as one batch padded with ``pad``
    further states (so that small and large batches are both covered)."""
    flt = filters(*config, "analytic")
    extra = [(20.0 + k, 30.0 + 3 * k, 13.89, 1000.0 * k) for k in range(pad)]
    arrays = (np.array(c, dtype=np.float64) for c in zip(*rows, *extra, strict=True))
    batch = flt.certify(*arrays)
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
