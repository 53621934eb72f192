"""The analytic filter's paths: scalar floats, small and large batches and every shape agree
bit for bit, and a large batch equals the independent reference of tests/reference.py."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import reference as ref

from ncbf_gym import ACCParams, SafetyFilter
from ncbf_gym.actions import ForceMap
from ncbf_gym.filter import record

PARAMS = ACCParams()
A_TOL = 1e-11
"""Largest distance of the filter's input from the reference's [m/s^2] (1.65e-8 N)."""
CONFIGS = list(
    itertools.product(["ncbf", "hocbf", "headway", "none"], ["braking", None], [False, True])
)
FIELDS = (
    "u",
    "feasible",
    "intervened",
    "correction",
    "slack",
    "barrier",
    "guard",
    "active",
    "status",
    "fallback",
)


def _states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.0, 60.0, n)
    z = rng.uniform(-5.0, 200.0, n)
    vl = rng.uniform(0.0, 55.0, n)
    u = rng.uniform(-2.0 * PARAMS.u_max, 2.0 * PARAMS.u_max, n)
    # Edge cases: at rest, at the lead's speed, at a0, the input limits exactly.
    v[:8] = [0.0, 0.0, 13.89, 24.0, 55.0, 0.0, 30.0, 13.89]
    vl[:8] = [0.0, 13.89, 13.89, 0.0, 55.0, 0.0, 30.0, 0.0]
    z[:8] = [PARAMS.a0, 100.0, PARAMS.a0, 0.0, 1.0, 0.5, 1000.0, 10.5]
    u[:8] = [PARAMS.u_min, PARAMS.u_max, 0.0, 0.0, PARAMS.u_max, PARAMS.u_min, 1.0, -1.0]
    return np.stack([v, z, vl, u], axis=1)


@pytest.mark.parametrize(("barrier", "guard", "clf"), CONFIGS)
def test_scalar_path_equals_the_batched_path(barrier, guard, clf):
    flt = SafetyFilter(barrier=barrier, guard=guard, clf=clf, params=PARAMS)
    states = _states(3000, seed=CONFIGS.index((barrier, guard, clf)))
    batch = flt.certify(*states.T)
    n_infeasible = 0
    for i, (v, z, vl, u) in enumerate(states):
        one = flt.certify(float(v), float(z), float(vl), float(u))
        assert type(one.u) is float and type(one.feasible) is bool and type(one.active) is str
        n_infeasible += not one.feasible
        for name in FIELDS:
            expected = np.asarray(getattr(batch, name))[i]
            got = getattr(one, name)
            assert got == expected, (name, i, got, expected)  # bit for bit
    if barrier != "none" or guard is not None:
        assert n_infeasible > 0  # the sample reaches the fallback


@pytest.mark.parametrize(("barrier", "guard", "clf"), CONFIGS)
def test_batched_path_equals_the_reference_solution(barrier, guard, clf):
    """A large batch against the independent brute-force reference (tests/reference.py):
    the verdict, the input (optimum or documented fallback), the slack and the values."""
    cfg = ref.Config(barrier=barrier, guard=guard == "braking", clf=clf, params=PARAMS)
    states = _states(4000, seed=100 + CONFIGS.index((barrier, guard, clf)))
    v, z, vl, u = (np.ascontiguousarray(c) for c in states.T)
    res = cfg.filter().certify(v, z, vl, u)
    sol = ref.solve(cfg, v, z, vl, u)
    clear = np.abs(sol.margin) > 1e-9  # [m/s^2] elsewhere round-off decides the verdict
    assert clear.sum() > 0.99 * clear.size
    np.testing.assert_array_equal(res.feasible[clear], sol.feasible[clear])
    same = res.feasible == sol.feasible
    np.testing.assert_allclose(res.u[same], sol.u[same], rtol=0, atol=A_TOL * PARAMS.M)
    np.testing.assert_allclose(res.slack[same], sol.delta[same], rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(res.barrier, sol.qp.barrier_value, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.guard, sol.qp.guard_value, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(res.fallback, ~res.feasible)
    np.testing.assert_array_equal(res.u_ref, u)
    np.testing.assert_array_equal(res.correction, res.u - u)
    np.testing.assert_array_equal(res.intervened, np.abs(res.u - u) > 1e-2)
    np.testing.assert_array_equal(res.status, np.where(res.feasible, "optimal", "infeasible"))
    if barrier != "none" or guard is not None:
        assert not sol.feasible.all() and sol.feasible.any()


def test_filter_pickles_and_keeps_its_lean_path():
    import pickle

    flt = SafetyFilter(barrier="headway", guard="braking", clf=True, params=PARAMS)
    clone = pickle.loads(pickle.dumps(flt))
    for args in [(20.0, 30.0, 10.0, 5000.0), (0.0, 5.0, 0.0, -100.0), (40.0, 12.0, 0.0, 0.0)]:
        a, b = clone.certify(*args), flt.certify(*args)
        assert (a.u, a.active, a.feasible) == (b.u, b.active, b.feasible)


@pytest.mark.parametrize(("barrier", "guard", "clf"), CONFIGS)
def test_small_batches_equal_the_large_batch_and_the_reference(barrier, guard, clf):
    """Batches of 1, 2, 7 and 24 states equal the same states inside one batch of 200,
    bit for bit (small and large batches may take different paths), and the reference."""
    cfg = ref.Config(barrier=barrier, guard=guard == "braking", clf=clf, params=PARAMS)
    flt = cfg.filter()
    states = _states(200, seed=300 + CONFIGS.index((barrier, guard, clf)))
    whole = flt.certify(*(np.ascontiguousarray(c) for c in states.T))
    sol = ref.solve(cfg, *states.T)
    same = whole.feasible == sol.feasible
    assert same.mean() > 0.99
    np.testing.assert_allclose(whole.u[same], sol.u[same], rtol=0, atol=A_TOL * PARAMS.M)
    for size in (1, 2, 7, 24):
        for start in range(0, 200 - size, 37):
            part = slice(start, start + size)
            v, z, vl, u = (np.ascontiguousarray(c) for c in states[part].T)
            small = flt.certify(v, z, vl, u)
            for name in (*FIELDS, "u_ref"):
                got, want = getattr(small, name), getattr(whole, name)[part]
                assert got.dtype == want.dtype and got.shape == (size,), name
                np.testing.assert_array_equal(got, want, err_msg=name)
    two_d = flt.certify(states[:6, 0].reshape(2, 3), 50.0, 10.0, 0.0)
    assert two_d.u.shape == (2, 3) and two_d.active.shape == (2, 3)
    flat = flt.certify(states[:6, 0], 50.0, 10.0, 0.0)
    np.testing.assert_array_equal(two_d.u.ravel(), flat.u)


@pytest.mark.parametrize("shape", [(0,), (), (1,), (2, 3), (5, 7)])
def test_the_lean_array_paths_keep_the_shape_and_the_types(shape):
    """Empty, 0-d, one state, a small 2-D batch and a larger one keep their shape."""
    flt = SafetyFilter(params=PARAMS)
    rng = np.random.default_rng(7)
    v, z, vl, u = (
        rng.uniform(0.0, 30.0, shape),
        rng.uniform(1.0, 150.0, shape),
        rng.uniform(0.0, 30.0, shape),
        rng.uniform(PARAMS.u_min, PARAMS.u_max, shape),
    )
    res = flt.certify(v, z, vl, u)
    if shape == ():
        assert type(res.u) is float and type(res.active) is str  # 0-d in, floats out
        one = flt.certify(float(v), float(z), float(vl), float(u))
        assert all(getattr(res, k) == getattr(one, k) for k in FIELDS)
        return
    # Element by element the floats of the scalar path, bit for bit.
    kinds = {"feasible": "b", "intervened": "b", "fallback": "b", "active": "OU", "status": "OU"}
    for name in (*FIELDS, "u_ref"):
        got = getattr(res, name)
        assert got.shape == shape, name
        assert got.dtype.kind in kinds.get(name, "f"), (name, got.dtype)
    for idx in np.ndindex(shape):
        one = flt.certify(float(v[idx]), float(z[idx]), float(vl[idx]), float(u[idx]))
        for name in FIELDS:
            assert getattr(res, name)[idx] == getattr(one, name), (name, idx)


@pytest.mark.parametrize("barrier", ["ncbf_implicit", "ncbf", "hocbf"])
def test_compiled_solver_gives_certify_numbers_with_codes(barrier):
    """``compiled_solver()`` (the wrappers' lean call) returns what ``certify`` gives on the
    same floats, the binding row as the index of its name; ``None`` for a numeric
    backend, whose solves go through certify."""
    flt = SafetyFilter(barrier=barrier, guard="sampled", clf=True)
    solve, args = flt.compiled_solver()
    for v, z, vl, u in _states(200, 7):
        v, vl = max(v, 0.0), max(vl, 0.0)
        res = flt.certify(float(v), float(z), float(vl), float(u))
        u_safe, feasible, slack, barrier_value, guard_value, code, relax = solve(
            *args, float(v), float(z), float(vl), float(u)
        )
        assert (u_safe, feasible, slack, barrier_value, guard_value) == (
            res.u,
            res.feasible,
            res.slack,
            res.barrier,
            res.guard,
        )
        assert record.ACTIVE_NAMES[code] == res.active
        assert relax == res.relaxation
    assert SafetyFilter(solver="daqp").compiled_solver() is None


@pytest.mark.parametrize("box", [(-1.0, 1.0), (-2.0, 0.5)])
def test_action_solver_is_the_box_the_force_map_and_certify_written_out(box):
    """``action_solver(force_map)`` (the scalar wrapper's step, the vector wrapper's loop
    body) against its rules written out here: the action clipped to the box, the force
    of the linear map of the box onto ``[u_min, u_max]``, ``certify`` of that force (the
    same numbers), and the safe force mapped back and clipped."""
    lo, hi = box
    flt = SafetyFilter(guard="sampled", clf=True)
    rule, args = flt.action_solver(ForceMap.of(PARAMS, lo, hi))
    rng = np.random.default_rng(11)
    seen = set()
    for v, z, vl, _ in _states(400, 12):
        v, vl = max(v, 0.0), max(vl, 0.0)
        a = float(rng.uniform(lo - 1.0, hi + 1.0))
        out = rule(*args, a, float(v), float(z), float(vl))
        clipped, a_box, u_nom, u, a_safe, corr, intervened = out[:7]
        feasible, slack, barrier_value, guard_value, code, relax = out[7:]
        assert clipped == (a < lo or a > hi)
        assert a_box == min(max(a, lo), hi)
        frac = (a_box - lo) / (hi - lo)  # 0 at the box's low end, 1 at its high end
        assert u_nom == pytest.approx(PARAMS.u_min + frac * (PARAMS.u_max - PARAMS.u_min), abs=1e-9)
        res = flt.certify(float(v), float(z), float(vl), u_nom)
        assert (u, feasible, slack, barrier_value, guard_value, relax) == (
            res.u, res.feasible, res.slack, res.barrier, res.guard, res.relaxation,
        )  # fmt: skip
        assert record.ACTIVE_NAMES[code] == res.active
        assert corr == u - u_nom and intervened == (abs(u - u_nom) > 1e-2)
        back = lo + (u - PARAMS.u_min) / (PARAMS.u_max - PARAMS.u_min) * (hi - lo)
        assert a_safe == (a_box if u == u_nom else pytest.approx(min(max(back, lo), hi), abs=1e-12))
        seen.add((clipped, intervened))
    assert seen == {(False, False), (False, True), (True, False), (True, True)}
    assert SafetyFilter(solver="daqp").action_solver(ForceMap.of(PARAMS)) is None
