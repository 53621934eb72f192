"""SafetyFilter: results, fault handling of numeric backends, bad input, and safety counts."""

import math
import warnings

import numpy as np
import pytest
from helpers import random_states

from ncbf_gym import ConfigError, InputError, NCBFError, SafetyFilter, SolverError, barriers
from ncbf_gym.dynamics import step
from ncbf_gym.experiments import feasibility
from ncbf_gym.experiments.reproduce import filter_check
from ncbf_gym.filter import INTERVENTION_TOL
from ncbf_gym.filter.backends import QPBackend


def test_scalar_in_scalar_out_and_fields(params):
    res = SafetyFilter().certify(20.0, 100.0, 13.89, 1000.0)
    assert isinstance(res.u, float) and isinstance(res.feasible, bool)
    assert isinstance(res.active, str) and isinstance(res.status, str)
    assert res.u == 1000.0 and not res.intervened and res.active == "none"
    assert res.status == "optimal" and res.slack == 0.0 and not res.fallback


def test_safe_reference_passes_untouched_and_unsafe_one_is_corrected(params):
    f = SafetyFilter()
    v, z, vl, u = random_states(5000, seed=3)
    res = f.certify(v, z, vl, u)
    assert np.all(np.isfinite(res.u))
    assert np.all((res.u >= params.u_min) & (res.u <= params.u_max))
    np.testing.assert_array_equal(res.intervened, np.abs(res.u - u) > INTERVENTION_TOL)
    untouched = ~res.intervened
    np.testing.assert_array_equal(res.u[untouched], u[untouched])
    assert set(res.active[untouched].tolist()) == {"none"}
    assert res.intervened.sum() > 500 and untouched.sum() > 500
    assert set(res.active.tolist()) <= {"barrier", "guard", "input", "speed", "none"}


def test_infeasible_fallback_brakes_at_the_input_limit(params):
    # 30 m/s, 12 m behind a stopped car: no input can satisfy the barrier rows.
    res = SafetyFilter().certify(30.0, 12.0, 0.0, params.u_max)
    assert not res.feasible and res.fallback and res.status == "infeasible"
    assert res.u == pytest.approx(params.u_min)
    assert res.active == "input"


def test_paper_controller_is_the_qp_with_clf_and_no_guard(params):
    f = SafetyFilter.paper()
    assert (f.barrier, f.guard, f.clf) == ("ncbf", None, True)
    res = f.certify(10.0, 100.0, 13.89, f.reference(10.0))
    assert res.feasible and res.slack > 0 and res.u == pytest.approx(params.u_max)


# ---------------------------------------------------------------------- backend faults
class FakeBackend(QPBackend):
    name = "fake"

    def __init__(self, mode):
        self.mode = mode

    def solve(self, P, q, G, h):
        if self.mode == "raise":
            raise RuntimeError("boom")
        if self.mode == "none":
            return None, "solved"
        if self.mode == "nan":
            return np.array([np.nan, 0.0]), "solved"
        if self.mode == "violate":
            return np.array([1e3, 0.0]), "solved"  # 1000 m/s^2: far outside every row
        if self.mode == "shape":
            return np.array([0.0]), "solved"
        if self.mode == "status":
            return np.array([0.0, 0.0]), "max_iter_reached"
        if self.mode == "infeasible":
            return None, "infeasible"
        raise AssertionError(self.mode)


@pytest.mark.parametrize(
    ("mode", "reason"),
    [
        ("raise", "raised: RuntimeError: boom"),
        ("none", "instead of a point"),
        ("nan", "non-finite point"),
        ("violate", "violating a constraint"),
        ("shape", "instead of a point of shape"),
        ("status", "status 'max_iter_reached'"),
        ("infeasible", "reported infeasible a QP"),
    ],
)
def test_faulty_backend_is_caught_and_the_exact_solution_used(params, mode, reason):
    v, z, vl, u = random_states(50, seed=5)
    exact = SafetyFilter().certify(v, z, vl, u)
    res = SafetyFilter(solver=FakeBackend(mode)).certify(v, z, vl, u)
    feasible = exact.feasible
    status = res.status[feasible].astype(str)
    assert all(s.startswith("failed: ") and reason in s for s in status), set(status.tolist())
    np.testing.assert_array_equal(res.u, exact.u)  # the faulty point is never applied
    with pytest.raises(SolverError, match=reason.split(":")[0]):
        SafetyFilter(solver=FakeBackend(mode), on_failure="raise").certify(
            v[feasible], z[feasible], vl[feasible], u[feasible]
        )


def test_backend_that_agrees_on_infeasibility_is_not_a_failure(params):
    res = SafetyFilter(solver=FakeBackend("infeasible")).certify(30.0, 12.0, 0.0, params.u_max)
    assert res.status == "infeasible" and res.fallback and res.u == pytest.approx(params.u_min)


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"barrier": "cbf"},
            r"unknown barrier 'cbf'; valid choices are \['headway', 'hocbf', 'ncbf'",
        ),
        (
            {"guard": "brake"},
            r"unknown guard 'brake'; valid choices are \['braking', 'sampled', None\]",
        ),
        ({"solver": "gurobi_typo"}, r"unknown solver 'gurobi_typo'; valid choices"),
        ({"clf": "yes"}, r"clf='yes' is invalid"),
        ({"params": {"M": -1.0}}, r"ACCParams.M=-1.0"),
        ({"hocbf_gains": (0.5,)}, r"hocbf_gains=\(0.5,\) is invalid"),
        ({"guard_gain": float("nan")}, r"guard_gain=nan is invalid"),
        ({"on_failure": "ignore"}, r"unknown on_failure 'ignore'"),
    ],
)
def test_bad_configuration(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        SafetyFilter(**kwargs)


def test_solver_that_qpsolvers_knows_but_is_not_installed_says_what_to_install():
    import qpsolvers

    from ncbf_gym import SolverUnavailableError

    known = {n[: -len("_solve_qp")] for n in dir(qpsolvers.solvers) if n.endswith("_solve_qp")}
    missing = sorted(known - set(qpsolvers.available_solvers))
    if not missing:
        pytest.skip("every qpsolvers backend is installed")
    with pytest.raises(SolverUnavailableError, match="pip install"):
        SafetyFilter(solver=missing[0])


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((float("nan"), 50.0, 10.0, 0.0), "v must be finite"),
        ((10.0, float("inf"), 10.0, 0.0), "z must be finite"),
        ((10.0, 50.0, 10.0, float("nan")), "u_ref must be finite"),
        ((-1.0, 50.0, 10.0, 0.0), r"v must be >= 0"),
        ((10.0, 50.0, -3.0, 0.0), r"v_lead must be >= 0"),
        ((np.ones(3), np.ones(2), 10.0, 0.0), r"shapes do not broadcast"),
        (("fast", 50.0, 10.0, 0.0), "not a real number"),
    ],
)
def test_bad_input_raises_a_clear_error(args, match):
    with pytest.raises(InputError, match=match) as info:
        SafetyFilter().certify(*args)
    assert isinstance(info.value, NCBFError)


@pytest.mark.parametrize("n", [1, 3])
def test_scalars_broadcast_against_arrays_give_the_states_written_out(n, params):
    """Scalars next to an array of ``n`` states (broadcast: stride-0 views, contiguous when
    ``n = 1``) give what the same states written out as full arrays give, with no warning
    (numpy warns when the flags of a ``np.broadcast_arrays`` view are read)."""
    v = np.linspace(8.0, 14.0, n)
    full = {"z": np.full(n, 30.0), "v_lead": np.full(n, 13.0), "u": np.full(n, 2000.0)}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mixed = SafetyFilter().certify(v, 30.0, 13.0, 2000.0)
        mixed_guard = barriers.sampled_guard(v, 30.0, 13.0, params)
        mixed_step = step(v, 30.0, 13.0, 2000.0, params)
        mixed_theorem = feasibility.theorem2(v, 30.0, 13.0, params)
    written = SafetyFilter().certify(v, full["z"], full["v_lead"], full["u"])
    np.testing.assert_array_equal(mixed.u, written.u)
    np.testing.assert_array_equal(
        mixed_guard.h, barriers.sampled_guard(v, full["z"], full["v_lead"], params).h
    )
    written_step = step(v, full["z"], full["v_lead"], full["u"], params)
    for a, b in zip(mixed_step, written_step, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(
        mixed_theorem.holds, feasibility.theorem2(v, full["z"], full["v_lead"], params).holds
    )


# ---------------------------------------------------------------------- safety counts
def _collision_fraction(params, guard, n_starts: int = 3001):
    """The episode of ``filter_check`` (30 s of full throttle through the NCBF filter behind
    a lead at constant vf, z(0) = z0) from a fine grid of v(0) in [0, 30] m/s, written out
    with the public API: the fractions of starts that collide (z <= 0) and that go below
    a0, and the starts that collide."""
    flt = SafetyFilter("ncbf", guard=guard, params=params)
    v0 = np.linspace(0.0, 30.0, n_starts)
    v, z = v0.copy(), np.full(n_starts, params.z0)
    lead, throttle = np.full(n_starts, params.vf), np.full(n_starts, params.u_max)
    collided = np.zeros(n_starts, dtype=bool)
    below = np.zeros(n_starts, dtype=bool)
    for _ in range(300):  # 30 s of 0.1 s steps
        u = flt.certify(v, z, lead, throttle).u
        v, z, _ = step(v, z, params.vf, u, params)
        collided |= z <= 0.0
        below |= z < params.a0
    return collided.mean(), below.mean(), v0[collided]


def _relaxed_steps(params, guard, n_starts: int = 301) -> int:
    """The relaxed steps of ``filter_check``'s episode from a grid of v(0) in [0, 30] m/s."""
    flt = SafetyFilter("ncbf", guard=guard, params=params)
    v, z = np.linspace(0.0, 30.0, n_starts), np.full(n_starts, params.z0)
    relaxed = 0
    for _ in range(300):
        res = flt.certify(v, z, np.full(n_starts, params.vf), np.full(n_starts, params.u_max))
        relaxed += int(np.sum(res.relaxed))
        v, z, _ = step(v, z, params.vf, res.u, params)
    return relaxed


def test_paper_ncbf_alone_is_not_a_safe_filter_but_either_guard_is(params):
    """Full throttle through the paper's NCBF alone collides from a set of starting
    speeds: on a fine grid of v(0) (3,001 starts in [0, 30] m/s) from 16.4 % of them,
    v(0) <= 1.26 m/s and v(0) >= 26.36 m/s. ``filter_check``'s 400 starts drawn uniformly
    are then Binomial(400, p) collisions: its count (76 with seed 0, as the README
    reports) and the 64 of 400 that an independent implementation found with its own
    draws must both lie within 4 standard deviations (4 x 7.4) of 400 p = 65.6. With the
    braking guard or the sampled-data guard (the default): no collision, no step below a0,
    no infeasible QP, from any start; the NCBF row is never relaxed behind this constant
    lead (the reference loop counts the relaxed steps of the grid's starts itself)."""
    p, below, starts = _collision_fraction(params, guard=None)
    assert 0.15 < p < 0.18 and below == p  # every start that goes below a0 collides
    assert starts.min() == 0.0 and starts.max() == 30.0  # both ends of the speed range
    mean, sigma = 400 * p, math.sqrt(400 * p * (1.0 - p))
    check = filter_check(params, episodes=400, seed=0)
    paper, guarded = check["guard=None"], check["guard=braking"]
    assert abs(paper["collisions"] - mean) <= 4 * sigma, (paper["collisions"], mean, sigma)
    assert abs(64 - mean) <= 4 * sigma  # the independent implementation's count
    assert paper["violations"] == paper["collisions"] and paper["infeasible_steps"] > 0
    assert (guarded["collisions"], guarded["violations"], guarded["infeasible_steps"]) == (0, 0, 0)
    assert _collision_fraction(params, guard="braking")[:2] == (0.0, 0.0)
    sampled = check["guard=sampled"]
    counts = ("collisions", "violations", "infeasible_steps", "fallback_steps", "relaxed_steps")
    assert tuple(sampled[k] for k in counts) == (0, 0, 0, 0, 0)
    assert _collision_fraction(params, guard="sampled")[:2] == (0.0, 0.0)
    assert _relaxed_steps(params, guard="sampled") == 0
