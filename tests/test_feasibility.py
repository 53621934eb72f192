"""Theorem 2 / Y(zeta) of the paper against the exact interval test of the QP."""

from __future__ import annotations

import numpy as np
import pytest

from ncbf_gym import barriers
from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.feasibility import (
    exact_verdict,
    feasibility_map,
    theorem2,
    y_function,
)
from ncbf_gym.params import ACCParams

P = ACCParams()
ROUND_OFF = 1e-12  # [1/s]: margins this close to 0 may fall either way


@pytest.fixture(scope="module")
def fmap():
    return feasibility_map(P)


def random_states(n: int, seed: int, theta_positive: bool = True):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.0, 40.0, n)  # [m/s]
    lo = P.a0 if theta_positive else 0.0
    z = rng.uniform(lo, 150.0, n)  # [m]
    z = np.where(z == P.a0, P.a0 + 1e-3, z) if theta_positive else z
    v_lead = rng.uniform(0.0, 40.0, n)  # [m/s]
    return v, z, v_lead


def test_theorem2_is_the_ncbf_row_at_maximum_braking():
    v, z, v_lead = random_states(20_000, seed=1, theta_positive=False)
    res = theorem2(v, z, v_lead, P)
    lie = barriers.ncbf(v, z, v_lead, P)
    expected = lie.Lf + lie.Lg * P.u_min + P.K * lie.h
    np.testing.assert_allclose(res.margin, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.rhs, P.K * lie.h, rtol=1e-12, atol=0)


def test_theorem2_agrees_with_exact_interval_on_random_states_theta_positive():
    v, z, v_lead = random_states(20_000, seed=2)
    assert np.all(z > P.a0)
    res = theorem2(v, z, v_lead, P)
    exact = exact_verdict(v, z, v_lead, P)
    assert res.defined.all() and res.exact.all()
    disagree = res.holds != exact
    # Equal by algebra; a disagreement may only sit on the boundary, within round-off.
    assert np.all(np.abs(res.margin[disagree]) < ROUND_OFF), res.margin[disagree]
    assert disagree.sum() == 0  # measured: none on this sample
    # Both verdicts occur, so the agreement is not trivial.
    assert 1_000 < exact.sum() < exact.size - 1_000


def test_theorem2_agrees_with_exact_on_the_grid_for_theta_positive(fmap):
    counts = fmap.summary()["theorem2_vs_exact_input"]["theta_positive"]
    assert counts["points"] > 100_000
    assert counts["disagree"] == 0
    assert counts["agree"] == counts["points"]
    assert 0 < counts["exact_true"] < counts["points"]


def test_theorem2_for_theta_negative_is_sufficient_not_necessary(fmap):
    """Where theta < 0 the row bounds u from below; Theorem 2 tests it at u_min."""
    counts = fmap.summary()["theorem2_vs_exact_input"]["theta_negative"]
    assert counts["theorem2_true_exact_false"] == 0  # sufficient
    assert counts["theorem2_false_exact_true"] > 0  # not necessary (714 on the default grid)
    theta = fmap.theta
    neg = fmap.theorem2_defined & (theta < 0)
    assert np.all(fmap.exact_input[neg & fmap.theorem2])
    # With the sign of theta respected (u_max there) it is exact wherever it is defined.
    defined = fmap.theorem2_defined
    assert np.array_equal(fmap.theorem2_sign_aware[defined], fmap.exact_input[defined])


def test_theorem2_is_undefined_at_theta_zero_without_nan():
    v = np.linspace(0.0, 40.0, 11)
    res = theorem2(v, np.full_like(v, P.a0), P.vf, P)
    assert not res.defined.any()
    assert not res.holds.any() and not res.sign_aware.any()
    assert np.all(np.isfinite(res.lhs)) and np.all(np.isfinite(res.margin))
    # The value there is the limit of the formula as theta -> 0.
    near = theorem2(v, np.full_like(v, P.a0 + 1e-7), P.vf, P)
    np.testing.assert_allclose(res.lhs, near.lhs, rtol=1e-5, atol=1e-9)


def test_grid_marks_theta_zero_row_undefined(fmap):
    row = np.isclose(fmap.z, P.a0)
    assert row.sum() == 1  # z = a0 is a grid line of the default grid
    assert not fmap.theorem2_defined[row].any()
    assert fmap.theorem2_defined[~row].all()
    counts = fmap.summary()["theorem2_vs_exact_input"]
    assert counts["undefined_theta_zero"] == len(fmap.v)


def test_y_function_is_theorem2_divided_by_theta_where_positive():
    v, z, v_lead = random_states(20_000, seed=3)
    t2 = theorem2(v, z, v_lead, P)
    y = y_function(v, z, v_lead, P)
    big = barriers.ncbf(v, z, v_lead, P).h
    assert np.array_equal(y.defined, big != 0)
    assert np.all(np.isfinite(y.y[y.defined]))
    np.testing.assert_allclose(big * (big + 1.0) * y.y, t2.lhs, rtol=1e-9, atol=1e-12)
    # (Theta + 1) Y <= K is Theorem 2 where Theta > 0.
    assert np.array_equal(y.applies, big > 0)
    assert np.array_equal(y.holds[y.applies], t2.holds[y.applies])
    assert not y.holds[~y.applies].any()


def test_map_verdict_relations(fmap):
    # Adding rows can only shrink the feasible set.
    assert not np.any(fmap.paper_qp & ~fmap.exact_input)
    assert not np.any(fmap.guarded_qp & ~fmap.paper_qp)
    s = fmap.summary()
    assert s["grid"]["points"] == fmap.Theta.size
    assert s["sign_aware_theorem2_vs_exact_input"]["disagree"] == 0
    # The paper's NCBF is not feasible everywhere inside its own safe set Theta >= 0.
    assert s["inside_Theta_nonnegative"]["exact_input_infeasible"] > 0
    assert (
        s["y_function"]["points_where_(Theta+1)*Y>K"]
        == (s["inside_Theta_nonnegative"]["exact_input_infeasible"])
    )
    arrays = fmap.arrays()
    assert arrays["Theta"].shape == (len(fmap.z), len(fmap.v))


def test_map_and_functions_reject_bad_input():
    with pytest.raises(InputError, match="v"):
        theorem2(-1.0, 20.0)
    with pytest.raises(InputError, match="z"):
        y_function(10.0, np.nan)
    with pytest.raises(ConfigError, match="n_v"):
        feasibility_map(n_v=1)
    with pytest.raises(ConfigError, match="v_min"):
        feasibility_map(v_range=(-1.0, 10.0))
    with pytest.raises(ConfigError, match="z_max"):
        feasibility_map(z_range=(10.0, 5.0))
    with pytest.raises(ConfigError, match="v_lead"):
        feasibility_map(v_lead=-3.0)
