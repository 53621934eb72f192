"""The safety filter: ``SafetyFilter.certify(v, z, v_lead, u_ref) -> FilterResult``.

It projects any reference input onto the inputs that satisfy the chosen barrier (and the
braking guard), the speed limits and the input limits, by solving the paper's QP
(eq. 36) each call. ``barrier="ncbf", guard=None, clf=True`` with ``u_ref = Fr(v)`` is
exactly the paper's controller (:meth:`SafetyFilter.paper`).

Every numeric backend's answer is checked against the exact analytic solution, which is
always computed. The backend has failed when it raises (on any QP, feasible or not),
returns nothing, a point of the wrong shape or a non-finite point, returns a point that
violates a row by more than :data:`ncbf_gym.qp.VERIFY_TOL`, returns a feasible point
whose input differs from the exact optimum by more than :data:`ncbf_gym.qp.OPTIMALITY_TOL`
(a suboptimal answer is a wrong action too), reports a status other than solved on a
feasible QP, or calls a feasible QP infeasible. Policy: with ``on_failure="analytic"``
(the default) the exact analytic solution, or on an infeasible QP its documented
fallback, is applied instead and ``status`` says ``"failed: <reason>"`` (the wrappers
pass it on in ``info["safety/solver_status"]`` and count it in
``info["safety/episode_solver_failures"]``); with ``on_failure="raise"`` a
``SolverError`` is raised. A failing point is never applied. A backend that reports a
non-solved status (without raising) on a QP that is infeasible agrees with the exact
verdict: ``status`` is ``"infeasible"`` and the fallback is applied.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ncbf_gym import barriers, scalar
from ncbf_gym._validate import broadcast, choice, finite_array, nonnegative_array
from ncbf_gym.dynamics import resistance
from ncbf_gym.errors import ConfigError, SolverError
from ncbf_gym.params import ACCParams
from ncbf_gym.qp import (
    OPTIMALITY_TOL,
    VERIFY_TOL,
    QPBackend,
    assemble,
    make_backend,
    solve_analytic,
    timed_solve,
)

__all__ = ["SafetyFilter", "FilterResult", "BARRIERS", "GUARDS", "INTERVENTION_TOL"]

BARRIERS = ("ncbf", "hocbf", "headway", "none")
"""Valid ``barrier`` names."""
GUARDS = ("braking", None)
"""Valid ``guard`` values."""
INTERVENTION_TOL = 1e-2
"""A correction ``|u - u_ref|`` above this counts as an intervention [N]."""
ON_FAILURE = ("analytic", "raise")
_SCALAR_LOOP = 24
"""Up to this many states, a loop of the lean scalar solver beats one batched call."""
_FLOATS = frozenset({float, int, np.float64})
"""Argument types of the lean scalar path (any other type takes the batched path)."""


@dataclass
class FilterResult:
    """What the filter decided, per state (floats for scalar input, arrays otherwise).

    Attributes:
        u: Safe input [N], always within ``[-cd M g, ca M g]`` and finite.
        u_ref: The reference input that was certified [N].
        feasible: Whether the QP had a feasible point.
        intervened: ``|u - u_ref| > INTERVENTION_TOL``.
        correction: ``u - u_ref`` [N].
        slack: CLF slack ``delta`` [m^2/s^3] (0 without the CLF).
        barrier: Value of the barrier function (``Theta``, ``psi1`` or the headway ``h``);
            ``z - a0`` [m] for ``barrier="none"``.
        guard: Value of the braking guard ``h_b`` [m] (computed even when it is off).
        active: Binding constraint: ``barrier``, ``guard``, ``input``, ``speed``, ``clf``
            (only the CLF moved the input) or ``none``.
        status: ``optimal`` (analytic), ``solved`` (numeric backend, verified),
            ``infeasible`` (fallback applied) or ``failed: <reason>``.
        fallback: Whether the infeasible-QP fallback was applied.
        solve_time: Wall time of the solve per state [s].
    """

    u: np.ndarray | float
    u_ref: np.ndarray | float
    feasible: np.ndarray | bool
    intervened: np.ndarray | bool
    correction: np.ndarray | float
    slack: np.ndarray | float
    barrier: np.ndarray | float
    guard: np.ndarray | float
    active: np.ndarray | str
    status: np.ndarray | str
    fallback: np.ndarray | bool
    solve_time: np.ndarray | float

    @classmethod
    def of(
        cls, sol: scalar.BatchSolution, u_ref: np.ndarray, solve_time: np.ndarray
    ) -> FilterResult:
        """The result of the analytic solution ``sol`` of the reference inputs ``u_ref`` [N]
        (solve times [s] per state)."""
        correction = sol.u - u_ref
        return cls(
            u=sol.u,
            u_ref=u_ref,
            feasible=sol.feasible,
            intervened=np.abs(correction) > INTERVENTION_TOL,
            correction=correction,
            slack=sol.slack,
            barrier=sol.barrier,
            guard=sol.guard,
            active=sol.active,
            status=sol.status,
            fallback=~sol.feasible,
            solve_time=solve_time,
        )

    def _scalar(self) -> FilterResult:
        values = {}
        for name, value in vars(self).items():
            item = np.asarray(value).reshape(()).item()
            values[name] = item
        return FilterResult(**values)


class SafetyFilter:
    """Certify reference inputs of the ACC model with the paper's CBF-CLF-QP.

    Args:
        barrier: ``"ncbf"`` (the paper), ``"hocbf"``, ``"headway"`` or ``"none"``.
        guard: ``"braking"`` (the braking-distance guard, default) or ``None``.
        clf: Add the relaxed CLF row (eq. 28); off by default, so that a safe reference
            passes untouched.
        solver: ``"analytic"`` (exact, batched), ``"proxsuite"``, any qpsolvers name, or a
            :class:`~ncbf_gym.qp.QPBackend` instance.
        params: ``ACCParams``, a dict of overrides, or ``None`` for the paper's values.
        hocbf_gains: HOCBF gains ``(p1, p2)`` [1/s].
        headway_time: Headway CBF time ``T_h`` [s].
        headway_gain: Class-K gain of the headway CBF row [1/s].
        guard_gain: Class-K gain of the guard row [1/s].
        on_failure: ``"analytic"`` or ``"raise"``: what a numeric backend's failure does.

    Raises:
        ConfigError: On an unknown name or an invalid gain.
    """

    def __init__(
        self,
        barrier: str = "ncbf",
        guard: str | None = "braking",
        clf: bool = False,
        solver: str | QPBackend = "analytic",
        params: ACCParams | dict | None = None,
        *,
        hocbf_gains: tuple[float, float] = barriers.HOCBF_GAINS,
        headway_time: float = barriers.HEADWAY_TIME,
        headway_gain: float = barriers.HEADWAY_GAIN,
        guard_gain: float = barriers.GUARD_GAIN,
        on_failure: str = "analytic",
    ) -> None:
        self.barrier = choice("barrier", barrier, BARRIERS)
        self.guard = choice("guard", guard, GUARDS)
        if not isinstance(clf, (bool, np.bool_)):
            raise ConfigError(f"clf={clf!r} is invalid: expected True or False")
        self.clf = bool(clf)
        self.on_failure = choice("on_failure", on_failure, ON_FAILURE)
        self.params = ACCParams.coerce(params)
        if not (isinstance(hocbf_gains, (tuple, list)) and len(hocbf_gains) == 2):
            raise ConfigError(f"hocbf_gains={hocbf_gains!r} is invalid: expected (p1, p2) [1/s]")
        gains = {
            "hocbf_gains[0]": hocbf_gains[0],
            "hocbf_gains[1]": hocbf_gains[1],
            "headway_time": headway_time,
            "headway_gain": headway_gain,
            "guard_gain": guard_gain,
        }
        for name, value in gains.items():
            real = isinstance(value, (int, float, np.integer, np.floating))
            if isinstance(value, bool) or not (real and np.isfinite(value) and value > 0):
                raise ConfigError(f"{name}={value!r} is invalid: expected a finite value > 0")
        self.hocbf_gains = (float(hocbf_gains[0]), float(hocbf_gains[1]))
        self.headway_time = float(headway_time)
        self.headway_gain = float(headway_gain)
        self.guard_gain = float(guard_gain)
        self.solver = solver if isinstance(solver, str) else getattr(solver, "name", "custom")
        self.backend = make_backend(solver)
        self._scalar_config = scalar.ScalarConfig(
            barrier=self.barrier,
            guard=self.guard == "braking",
            clf=self.clf,
            barrier_gain=self.barrier_gain(),
            guard_gain=self.guard_gain,
            hocbf_p1=self.hocbf_gains[0],
            headway_time=self.headway_time,
            params=self.params,
        )
        self._scalar_solve = scalar.make_solver(self._scalar_config)

    @classmethod
    def paper(
        cls, barrier: str = "ncbf", solver: str | QPBackend = "analytic", params=None
    ) -> SafetyFilter:
        """The paper's controller: the barrier, the CLF, no guard (certify ``u_ref = Fr(v)``)."""
        return cls(barrier=barrier, guard=None, clf=True, solver=solver, params=params)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["_scalar_solve"]  # a closure: rebuilt on unpickling
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._scalar_solve = scalar.make_solver(self._scalar_config)

    def __repr__(self) -> str:
        return (
            f"SafetyFilter(barrier={self.barrier!r}, guard={self.guard!r}, clf={self.clf}, "
            f"solver={self.solver!r})"
        )

    # ------------------------------------------------------------------ pieces
    def barrier_lie(self, v, z, v_lead) -> barriers.Lie | None:
        """The chosen barrier's ``Lie`` triple, or ``None`` for ``barrier="none"``."""
        p = self.params
        if self.barrier == "ncbf":
            return barriers.ncbf(v, z, v_lead, p)
        if self.barrier == "hocbf":
            return barriers.hocbf(v, z, v_lead, p, self.hocbf_gains)
        if self.barrier == "headway":
            return barriers.headway(v, z, v_lead, p, self.headway_time)
        return None

    def barrier_gain(self) -> float:
        """Class-K gain of the barrier row [1/s] (0.0 for ``barrier="none"``: no row)."""
        gains = {
            "ncbf": self.params.K,
            "hocbf": self.hocbf_gains[1],
            "headway": self.headway_gain,
            "none": 0.0,
        }
        return gains[self.barrier]

    def reference(self, v) -> np.ndarray:
        """The paper's reference input ``u_ref = Fr(v)`` [N] (eq. 35)."""
        return resistance(v, self.params)

    def scalar_solver(self) -> Callable[[float, float, float, float], scalar.ScalarSolution] | None:
        """The lean exact solver of one state, or ``None`` with a numeric backend.

        ``solve(v, z, v_lead, u_ref)`` takes finite floats with ``v, v_lead >= 0`` (the
        caller must check them; the solver does not) and returns the tuple ``(u,
        feasible, slack, barrier, guard, active)``
        (:data:`~ncbf_gym.scalar.ScalarSolution`): the same numbers as :meth:`certify`
        on those floats, whose ``status`` is ``"optimal"`` where ``feasible``, else
        ``"infeasible"`` with the fallback applied. A wrapper certifying one state per
        step calls it to skip the checks and the :class:`FilterResult`.
        """
        return self._scalar_solve if self.backend is None else None

    # ------------------------------------------------------------------ certify
    def certify(self, v, z, v_lead, u_ref) -> FilterResult:
        """Project reference inputs onto the safe, input-limited set.

        Args:
            v: Ego speed(s) [m/s], >= 0.
            z: Gap(s) [m].
            v_lead: Lead speed(s) [m/s], >= 0.
            u_ref: Reference input(s) [N].

        Returns:
            A :class:`FilterResult` with floats if every argument is a scalar, else arrays
            of the broadcast shape.

        Raises:
            InputError: On a NaN, infinite or negative speed, a NaN or infinite gap or
                input, or shapes that do not broadcast.
            SolverError: A numeric backend failed and ``on_failure="raise"``.
        """
        if (
            self.backend is None
            and type(v) in _FLOATS
            and type(z) in _FLOATS
            and type(v_lead) in _FLOATS
            and type(u_ref) in _FLOATS
            and v >= 0.0
            and v_lead >= 0.0
            and math.isfinite(v + z + v_lead + u_ref)
        ):
            return self._certify_scalar(float(v), float(z), float(v_lead), float(u_ref))
        if (
            type(v) is np.ndarray
            and type(z) is np.ndarray
            and type(v_lead) is np.ndarray
            and type(u_ref) is np.ndarray
            and v.dtype == z.dtype == v_lead.dtype == u_ref.dtype == np.float64
            and v.ndim >= 1
            and v.size > 0
            and v.shape == z.shape == v_lead.shape == u_ref.shape
            and np.isfinite(np.concatenate((v, z, v_lead, u_ref), axis=None)).all()
            and np.minimum(v, v_lead).min() >= 0.0
        ):  # the lean path of float64 arrays of one shape, valid (a vector env's states)
            return self._certify(v, z, v_lead, u_ref)
        arrays = {
            "v": nonnegative_array("v", v),
            "z": finite_array("z", z),
            "v_lead": nonnegative_array("v_lead", v_lead),
            "u_ref": finite_array("u_ref", u_ref),
        }
        scalar = all(a.ndim == 0 for a in arrays.values())
        v, z, v_lead, u_ref = (np.atleast_1d(a) for a in broadcast(**arrays))
        result = self._certify(v, z, v_lead, u_ref)
        return result._scalar() if scalar else result

    def _certify_scalar(self, v: float, z: float, v_lead: float, u_ref: float) -> FilterResult:
        """The lean path of one state with the analytic backend (:mod:`ncbf_gym.scalar`)."""
        t0 = time.perf_counter()
        u, feasible, slack, barrier, guard, active = self._scalar_solve(v, z, v_lead, u_ref)
        solve_time = time.perf_counter() - t0
        correction = u - u_ref
        return FilterResult(
            u=u,
            u_ref=u_ref,
            feasible=feasible,
            intervened=abs(correction) > INTERVENTION_TOL,
            correction=correction,
            slack=slack,
            barrier=barrier,
            guard=guard,
            active=active,
            status="optimal" if feasible else "infeasible",
            fallback=not feasible,
            solve_time=solve_time,
        )

    def _certify(self, v, z, v_lead, u_ref) -> FilterResult:
        if self.backend is not None:
            return self._certify_reference(v, z, v_lead, u_ref)
        t0 = time.perf_counter()
        if 0 < v.size <= _SCALAR_LOOP:  # a few states: the lean scalar solver per state
            sols = map(
                self._scalar_solve,
                v.ravel().tolist(),
                z.ravel().tolist(),
                v_lead.ravel().tolist(),
                u_ref.ravel().tolist(),
            )
            sol = scalar.stack(sols, v.shape)
        else:
            sol = scalar.solve_batch(self._scalar_config, v, z, v_lead, u_ref)
        solve_time = np.full(v.shape, (time.perf_counter() - t0) / max(v.size, 1))
        return FilterResult.of(sol, u_ref, solve_time)

    def _certify_reference(self, v, z, v_lead, u_ref) -> FilterResult:
        """The general path: the QP of :func:`ncbf_gym.qp.assemble`, solved exactly, and
        by the numeric backend if there is one (the lean paths must equal it)."""
        p = self.params
        t0 = time.perf_counter()
        rows = []
        lie = self.barrier_lie(v, z, v_lead)
        if lie is not None:
            rows.append(("barrier", lie, self.barrier_gain()))
        guard = barriers.braking_guard(v, z, v_lead, p)
        if self.guard == "braking":
            rows.append(("guard", guard, self.guard_gain))
        clf = barriers.clf(v, p) if self.clf else None
        qp = assemble(v, u_ref, rows, clf, p)
        exact = solve_analytic(qp)
        a, delta, active = exact.a, exact.delta, exact.active
        feasible, fallback = exact.feasible, exact.fallback
        status = np.where(feasible, "optimal", "infeasible").astype(object)
        solve_time = np.full(v.shape, (time.perf_counter() - t0) / max(v.size, 1))
        if self.backend is not None:
            a, delta, active, feasible, fallback, status, solve_time = self._numeric(qp, exact)
        a = np.clip(a, qp.input_lo, qp.input_hi)
        if self.backend is not None:
            # A verified point may lie up to VERIFY_TOL outside the input limits; after the
            # clip the slack must still cover the CLF row at the input actually applied.
            delta = np.maximum(delta, qp.slack(a))
        u = np.where(a == qp.a_ref, u_ref, a * p.M)
        correction = u - u_ref
        return FilterResult(
            u=u,
            u_ref=u_ref,
            feasible=feasible,
            intervened=np.abs(correction) > INTERVENTION_TOL,
            correction=correction,
            slack=delta,
            barrier=lie.h if lie is not None else z - p.a0,
            guard=guard.h,
            active=active,
            status=status,
            fallback=fallback,
            solve_time=solve_time,
        )

    def _numeric(self, qp, exact):
        """Solve each QP with the numeric backend, verify, and apply the failure policy."""
        shape = qp.shape
        a = exact.a.copy()
        delta = exact.delta.copy()
        active = exact.active.copy()
        feasible = exact.feasible.copy()
        fallback = exact.fallback.copy()
        status = np.empty(shape, dtype=object)
        solve_time = np.zeros(shape)
        lo, hi, lo_lab, hi_lab, _ = qp.interval()
        a_star = qp.unconstrained()
        for i in np.ndindex(shape):
            x, word, seconds = timed_solve(self.backend, *qp.matrices(i))
            solve_time[i] = seconds
            reason = None
            if word.startswith("raised"):
                reason = word  # a backend that raises is a fault, feasible QP or not
            elif word == "solved":
                if x is None or np.shape(x) != (2,):
                    reason = f"returned {x!r} instead of a point of shape (2,)"
                elif not np.all(np.isfinite(x)):
                    reason = f"returned a non-finite point {np.asarray(x).tolist()}"
                else:
                    viol = qp.violation_at(i, float(x[0]), float(x[1]))
                    gap = abs(float(x[0]) - float(exact.a[i]))
                    if not viol <= VERIFY_TOL:
                        reason = f"returned a point violating a constraint by {viol:.3g}"
                    elif exact.feasible[i] and not gap <= OPTIMALITY_TOL:
                        reason = (
                            f"returned a suboptimal point: a = {float(x[0]):.9g} m/s^2, the "
                            f"exact optimum is {float(exact.a[i]):.9g} m/s^2"
                        )
            elif exact.feasible[i]:
                reason = (
                    "reported infeasible a QP whose feasible interval is not empty"
                    if word == "infeasible"
                    else f"status {word!r}"
                )
            else:
                word = "infeasible"  # no point from the backend, and none exists
            if reason is not None:
                if self.on_failure == "raise":
                    raise SolverError(
                        f"backend {self.backend.name!r} failed at index {i}: {reason}"
                    )
                status[i] = f"failed: {reason}"
                continue
            if word == "infeasible":
                status[i] = "infeasible"
                continue
            status[i] = "solved"
            a[i] = x[0]
            delta[i] = x[1] if qp.clf is not None else 0.0
            feasible[i] = True
            fallback[i] = False
            if x[0] < a_star[i] - VERIFY_TOL and abs(x[0] - hi[i]) <= VERIFY_TOL:
                active[i] = hi_lab[i]
            elif x[0] > a_star[i] + VERIFY_TOL and abs(x[0] - lo[i]) <= VERIFY_TOL:
                active[i] = lo_lab[i]
            else:
                active[i] = "clf" if a_star[i] != qp.a_ref[i] else "none"
        return a, delta, active, feasible, fallback, status, solve_time
