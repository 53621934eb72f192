"""The lean scalar path of the analytic filter equals the batched path."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ncbf_gym import ACCParams, SafetyFilter

PARAMS = ACCParams()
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
def test_lean_batched_path_equals_the_reference_path(barrier, guard, clf):
    flt = SafetyFilter(barrier=barrier, guard=guard, clf=clf, params=PARAMS)
    states = _states(20000, seed=100 + CONFIGS.index((barrier, guard, clf)))
    v, z, vl, u = (np.ascontiguousarray(c) for c in states.T)
    lean = flt.certify(v, z, vl, u)
    ref = flt._certify_reference(v, z, vl, u)
    for name in (*FIELDS, "u_ref"):
        got, want = getattr(lean, name), getattr(ref, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)  # bit for bit
    if barrier != "none" or guard is not None:
        assert not lean.feasible.all() and lean.feasible.any()


def test_filter_pickles_and_keeps_its_lean_path():
    import pickle

    flt = SafetyFilter(barrier="headway", guard="braking", clf=True, params=PARAMS)
    clone = pickle.loads(pickle.dumps(flt))
    for args in [(20.0, 30.0, 10.0, 5000.0), (0.0, 5.0, 0.0, -100.0), (40.0, 12.0, 0.0, 0.0)]:
        a, b = clone.certify(*args), flt.certify(*args)
        assert (a.u, a.active, a.feasible) == (b.u, b.active, b.feasible)


@pytest.mark.parametrize(("barrier", "guard", "clf"), CONFIGS)
def test_small_batches_take_the_scalar_loop_and_equal_the_reference(barrier, guard, clf):
    flt = SafetyFilter(barrier=barrier, guard=guard, clf=clf, params=PARAMS)
    states = _states(200, seed=300 + CONFIGS.index((barrier, guard, clf)))
    for size in (1, 2, 7, 24):
        for start in range(0, 200 - size, 37):
            v, z, vl, u = (np.ascontiguousarray(c) for c in states[start : start + size].T)
            lean = flt.certify(v, z, vl, u)
            ref = flt._certify_reference(v, z, vl, u)
            for name in (*FIELDS, "u_ref"):
                got, want = getattr(lean, name), getattr(ref, name)
                assert got.dtype == want.dtype and got.shape == want.shape, name
                np.testing.assert_array_equal(got, want, err_msg=name)
    two_d = flt.certify(states[:6, 0].reshape(2, 3), 50.0, 10.0, 0.0)
    assert two_d.u.shape == (2, 3) and two_d.active.shape == (2, 3)


@pytest.mark.parametrize("shape", [(0,), (), (1,), (2, 3), (5, 7)])
def test_the_lean_array_paths_keep_the_shape_and_the_types(shape):
    """Empty, 0-d, one state, a small 2-D batch (the scalar loop), a larger one (batched)."""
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
        return
    ref = flt._certify_reference(*(np.atleast_1d(a) for a in (v, z, vl, u)))
    for name in (*FIELDS, "u_ref"):
        got, want = getattr(res, name), getattr(ref, name)
        assert got.shape == shape and got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)
