"""The safety filter: ``SafetyFilter.certify(v, z, v_lead, u_ref) -> FilterResult``.

It projects any reference input onto the inputs that satisfy the chosen barrier (and the
braking guard), the speed limits and the input limits, by solving the paper's QP
(eq. 36) each call. ``barrier="ncbf", guard=None, clf=True`` with ``u_ref = Fr(v)`` is
exactly the paper's controller (:meth:`SafetyFilter.paper`).

Every numeric backend's answer is checked against the exact analytic solution, which is
always computed. The backend has failed when it raises (on any QP, feasible or not),
returns nothing, a point of the wrong shape or a non-finite point, returns a point that
violates a row by more than :data:`ncbf_gym.filter.backends.VERIFY_TOL`, returns a
feasible point whose input differs from the exact optimum by more than
:data:`ncbf_gym.filter.backends.OPTIMALITY_TOL` (a suboptimal answer is a wrong action
too), reports a status other than solved on a feasible QP, or calls a feasible QP
infeasible. Policy: with ``on_failure="analytic"``
(the default) the exact analytic solution, or on an infeasible QP its documented
fallback, is applied instead and ``status`` says ``"failed: <reason>"`` (the wrappers
pass it on in the record's :data:`~ncbf_gym.filter.record.SOLVER_STATUS` and count it in
:data:`~ncbf_gym.filter.record.EPISODE_SOLVER_FAILURES`); with ``on_failure="raise"`` a
``SolverError`` is raised. A failing point is never applied. A backend that reports a
non-solved status (without raising) on a QP that is infeasible agrees with the exact
verdict: ``status`` is ``"infeasible"`` and the fallback is applied.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ncbf_gym._compiled import entry_point
from ncbf_gym._validate import broadcast, choice, finite_array, nonnegative_array
from ncbf_gym.actions import ForceMap
from ncbf_gym.core import qp as kernel
from ncbf_gym.core.barriers import BARRIERS, GUARDS, get_barrier, get_guard
from ncbf_gym.core.barriers.sampled import SAMPLED
from ncbf_gym.core.model import THREADS_FROM, model_of, valid_states
from ncbf_gym.dynamics import resistance
from ncbf_gym.errors import ConfigError, SolverError
from ncbf_gym.filter.backends import (
    OPTIMALITY_TOL,
    VERIFY_TOL,
    Problem,
    QPBackend,
    make_backend,
    timed_solve,
)
from ncbf_gym.filter.batch import Certified, action_rule_of, certify_actions, pack_rule
from ncbf_gym.filter.presets import UNSET, preset_arguments
from ncbf_gym.params import ACCParams

__all__ = ["SafetyFilter", "FilterResult", "INTERVENTION_TOL", "ScalarSolution"]

INTERVENTION_TOL = 1e-2
"""A correction ``|u - u_ref|`` above this counts as an intervention [N]."""
ON_FAILURE = ("analytic", "raise")
_FLOATS = frozenset({float, int, np.float64})
"""Argument types of the scalar path (any other type takes the batched path)."""
_IDENTITY_MAP = (-math.inf, math.inf, 0.0, 0.0, 1.0, INTERVENTION_TOL)
"""The box, force map and intervention tolerance of :func:`~ncbf_gym.filter.batch.
action_rule_of` that make it ``certify`` of one force: no box, ``u_nominal = 0 + (u_ref -
0) 1 = u_ref``."""
_LABELS = np.array(kernel.LABELS, dtype=object)
_NAMES = kernel.LABELS  # the same names, as a tuple of str (one state)
_VALID = entry_point(valid_states, *(np.zeros(1),) * 4)
""":func:`~ncbf_gym.core.model.valid_states` on flat float64 arrays, without dispatch."""
_STATUS = np.array(["infeasible", "optimal"], dtype=object)

ScalarSolution = tuple[float, bool, float, float, float, str, float]
"""One certified input, ``(u, feasible, slack, barrier, guard, active, relaxation)``: those
fields of :class:`FilterResult`, as a plain tuple."""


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
        guard: Value of the guard ``h_b`` [m] for the declared ``lead_decel`` (computed
            even when the guard is off).
        active: Binding constraint: ``barrier``, ``guard``, ``input``, ``speed``, ``clf``
            (only the CLF moved the input) or ``none``.
        status: ``optimal`` (analytic), ``solved`` (numeric backend, verified),
            ``infeasible`` (fallback applied) or ``failed: <reason>``.
        fallback: Whether the infeasible-QP fallback was applied.
        solve_time: Wall time of the solve per state [s].
        relaxed: Whether the barrier row was relaxed: below an always-feasible guard the
            barrier is soft, and where the hard part leaves no input that meets it the
            closest admissible input is applied.
        relaxation: How much the applied input misses the barrier row by [unit of the
            barrier per s] (0 when it is met).
        active_code: From the exact batched solver, ``active`` as the kernel's integer
            codes (``active == ncbf_gym.core.qp.LABELS[active_code]``), which consumers
            store without a Python loop; ``None`` where not computed (a numeric backend,
            the one-state path).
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
    relaxed: np.ndarray | bool = False
    relaxation: np.ndarray | float = 0.0
    active_code: np.ndarray | None = None

    @classmethod
    def _of(
        cls,
        u,
        feasible,
        slack,
        barrier,
        guard,
        active,
        u_ref,
        solve_time,
        relaxation,
        status=None,
        fallback=None,
        active_code=None,
    ):
        """The result of flat arrays; ``status`` and ``fallback`` default to the analytic
        ones of ``feasible``."""
        correction = u - u_ref
        return cls(
            u=u,
            u_ref=u_ref,
            feasible=feasible,
            intervened=np.abs(correction) > INTERVENTION_TOL,
            correction=correction,
            slack=slack,
            barrier=barrier,
            guard=guard,
            active=active,
            status=_STATUS[feasible * 1] if status is None else status,
            fallback=~feasible if fallback is None else fallback,
            solve_time=solve_time,
            relaxed=relaxation > 0.0,
            relaxation=relaxation,
            active_code=active_code,
        )

    def _scalar(self) -> FilterResult:
        values = {}
        for name, value in vars(self).items():
            item = np.asarray(value).reshape(()).item()
            values[name] = item
        return FilterResult(**values)


def _real(name: str, value: object, what: str = "a finite value > 0") -> float:
    real = isinstance(value, (int, float, np.integer, np.floating))
    if isinstance(value, bool) or not (real and np.isfinite(value) and value > 0):
        raise ConfigError(f"{name}={value!r} is invalid: expected {what}")
    return float(value)


class SafetyFilter:
    """Certify reference inputs of the ACC model with the paper's CBF-CLF-QP.

    Args:
        barrier: A registered barrier: ``"ncbf_implicit"`` (default: the paper's NCBF
            row at the end of the sample), ``"ncbf"`` (the paper's row at the sample),
            ``"hocbf"``, ``"headway"`` or ``"none"`` (:mod:`ncbf_gym.core.barriers`).
        guard: ``"sampled"`` (default: the sampled-data braking guard for the declared
            lead, always feasible on its safe set; the barrier row becomes soft below it),
            ``"braking"`` (the continuous-time braking-distance guard) or ``None``.
        clf: Add the relaxed CLF row (eq. 28); off by default, so that a safe reference
            passes untouched.
        solver: ``"analytic"`` (exact, compiled), ``"proxsuite"``, any qpsolvers name,
            or a :class:`~ncbf_gym.filter.backends.QPBackend` instance.
        params: ``ACCParams``, a dict of overrides, or ``None`` for the paper's values.
        hocbf_gains: HOCBF gains ``(p1, p2)`` [1/s].
        headway_time: Headway CBF time ``T_h`` [s].
        headway_gain: Class-K gain of the headway CBF row [1/s].
        guard_gain: Class-K gain of the ``"braking"`` guard's row [1/s].
        lead_decel: The lead's worst-case deceleration the guard is safe against
            [m/s^2], > 0; default ``cd g``.
        barrier_options: Options of the barrier by name, for a registered barrier of
            one's own (``Barrier.options``); the named arguments above set the built-in
            barriers' options.
        on_failure: ``"analytic"`` or ``"raise"``: what a numeric backend's failure does.
        speed_rows: Keep the speed rows (eq. 29); ``False`` drops them, for analysis of
            the safety rows alone (:func:`ncbf_gym.experiments.feasibility.exact_verdict`).

    Raises:
        ConfigError: On an unknown name or an invalid gain or option.
    """

    def __init__(
        self,
        barrier: str = "ncbf_implicit",
        guard: str | None = "sampled",
        clf: bool = False,
        solver: str | QPBackend = "analytic",
        params: ACCParams | dict | None = None,
        *,
        lead_decel: float | None = None,
        hocbf_gains: tuple[float, float] = (0.5, 0.5),
        headway_time: float = 1.8,
        headway_gain: float = 1.0,
        guard_gain: float = 1.0,
        barrier_options: Mapping[str, float] | None = None,
        on_failure: str = "analytic",
        speed_rows: bool = True,
    ) -> None:
        self.barrier = choice("barrier", barrier, tuple(BARRIERS))
        self.guard = choice("guard", guard, (*GUARDS, None))
        if not isinstance(clf, (bool, np.bool_)):
            raise ConfigError(f"clf={clf!r} is invalid: expected True or False")
        self.clf = bool(clf)
        if not isinstance(speed_rows, (bool, np.bool_)):
            raise ConfigError(f"speed_rows={speed_rows!r} is invalid: expected True or False")
        self.speed_rows = bool(speed_rows)
        self.on_failure = choice("on_failure", on_failure, ON_FAILURE)
        self.params = ACCParams.coerce(params)
        if not (isinstance(hocbf_gains, (tuple, list)) and len(hocbf_gains) == 2):
            raise ConfigError(f"hocbf_gains={hocbf_gains!r} is invalid: expected (p1, p2) [1/s]")
        self.hocbf_gains = (
            _real("hocbf_gains[0]", hocbf_gains[0]),
            _real("hocbf_gains[1]", hocbf_gains[1]),
        )
        self.headway_time = _real("headway_time", headway_time)
        self.headway_gain = _real("headway_gain", headway_gain)
        self.guard_gain = _real("guard_gain", guard_gain)
        p = self.params
        self.lead_decel = (
            p.cd * p.g
            if lead_decel is None
            else _real("lead_decel", lead_decel, "the lead's worst-case deceleration, > 0 [m/s^2]")
        )
        if barrier_options is not None and not isinstance(barrier_options, Mapping):
            raise ConfigError(
                f"barrier_options={barrier_options!r} is invalid: expected a dict of options"
            )
        named = {
            "hocbf": {"p1": self.hocbf_gains[0], "p2": self.hocbf_gains[1]},
            "headway": {"time_headway": self.headway_time, "gain": self.headway_gain},
        }
        self.barrier_options = {**named.get(self.barrier, {}), **(barrier_options or {})}
        self.solver = solver if isinstance(solver, str) else getattr(solver, "name", "custom")
        self.backend = make_backend(solver)
        self._bind()

    def _bind(self) -> None:
        """The kernel's arguments for this filter, and its compiled scalar solver."""
        p = self.params
        bar = get_barrier(self.barrier)
        guard = SAMPLED if self.guard is None else get_guard(self.guard)
        kb, gain_b = bar.configure(p, self.barrier_options)
        own = {"gain": self.guard_gain, "lead_decel": self.lead_decel}
        kg, gain_g = guard.configure(p, {k: v for k, v in own.items() if k in guard.options})
        self._gain = gain_b if bar.row else 0.0
        soft = self.guard is not None and guard.always_feasible
        spec = kernel.Spec(
            gain_b, gain_g, bar.row, self.guard is not None, self.clf, self.speed_rows, soft
        )
        self._kernels = kernel.kernels(bar.lie, guard.lie, bar.holds)
        self._args = (kb, kg, spec, model_of(p))
        # One state: the rule of one action (batch.action_rule_of) with the identity map
        # (no box, u = a), whose compiled code the scalar wrapper's rule shares (the
        # same argument types): one compile per process for both.
        self._rule_args = (pack_rule(*_IDENTITY_MAP, *self._args),)
        rule = action_rule_of(self._kernels.solve)
        self._rule_one = entry_point(rule, *self._rule_args, 0.0, 1.0, 1.0, 1.0)
        # Entry points made when first used: the batch loops' by `threads`, rows_solver's
        # under "rows", action_solver's by box, compiled_solver's under "one".
        self._batch = {}

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> SafetyFilter:
        """The filter of the preset ``name`` (:data:`ncbf_gym.filter.presets.FILTERS`).

        Args:
            name: A preset other than ``none`` (``ncbf_paper``, ``ncbf``, ``ncbf_braking``,
                ``guard``, ``hocbf``, ``headway``).
            **overrides: Further :class:`SafetyFilter` arguments; an explicit ``barrier``
                or ``guard`` replaces the preset's (``from_preset("ncbf_paper", guard="sampled")``
                is the paper's explicit row below the sampled guard).

        Raises:
            ConfigError: An unknown preset (the message lists them), ``none`` (no filter)
                or a bad argument.
        """
        barrier = overrides.pop("barrier", None)
        guard = overrides.pop("guard", UNSET)
        return cls(**preset_arguments(name, barrier, guard), **overrides)

    @classmethod
    def paper(
        cls, barrier: str = "ncbf", solver: str | QPBackend = "analytic", params=None
    ) -> SafetyFilter:
        """The paper's controller: the barrier, the CLF, no guard (certify ``u_ref = Fr(v)``)."""
        return cls(barrier=barrier, guard=None, clf=True, solver=solver, params=params)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for compiled in ("_rule_one", "_rule_args", "_args", "_kernels", "_batch"):
            del state[compiled]  # rebuilt on unpickling
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    def __repr__(self) -> str:
        return (
            f"SafetyFilter(barrier={self.barrier!r}, guard={self.guard!r}, clf={self.clf}, "
            f"solver={self.solver!r}, lead_decel={self.lead_decel!r})"
        )

    # ------------------------------------------------------------------ pieces
    def barrier_gain(self) -> float:
        """Class-K gain of the barrier row [1/s] (0.0 for ``barrier="none"``: no row)."""
        return self._gain

    def reference(self, v) -> np.ndarray:
        """The paper's reference input ``u_ref = Fr(v)`` [N] (eq. 35)."""
        return resistance(v, self.params)

    def scalar_solver(self) -> Callable[[float, float, float, float], ScalarSolution] | None:
        """The compiled exact solver of one state, or ``None`` with a numeric backend.

        ``solve(v, z, v_lead, u_ref)`` takes finite floats with ``v, v_lead >= 0`` (the
        caller must check them; the solver does not) and returns the tuple ``(u,
        feasible, slack, barrier, guard, active, relaxation)`` (:data:`ScalarSolution`): the same
        numbers as :meth:`certify` on those floats, whose ``status`` is ``"optimal"``
        where ``feasible``, else ``"infeasible"`` with the fallback applied.
        """
        if self.backend is not None:
            return None
        solve, args = self.compiled_solver()
        return _scalar_solver(solve, args)

    def compiled_solver(self) -> tuple[Any, tuple] | None:
        """The compiled exact solver of one state and its bound arguments, or ``None`` with
        a numeric backend: the leanest call, for a caller that steps one state at a time.

        ``solve, args = f.compiled_solver()``; ``solve(*args, v, z, v_lead, u_ref)`` takes
        finite floats with ``v, v_lead >= 0`` (unchecked, as for :meth:`scalar_solver`) and
        returns ``(u, feasible, slack, barrier, guard, code, relaxation)``: the tuple of
        :meth:`scalar_solver` with the binding row as its code (an ``int``, the index of
        its name in :data:`~ncbf_gym.filter.record.ACTIVE_NAMES`).
        """
        if self.backend is not None:
            return None
        if "one" not in self._batch:
            self._batch["one"] = entry_point(self._kernels.solve, *self._args, 1.0, 1.0, 1.0, 1.0)
        return self._batch["one"], self._args

    def action_solver(self, force_map: ForceMap) -> tuple[Any, tuple] | None:
        """The compiled rule of one action of the box of ``force_map``, and its bound
        arguments, or ``None`` with a numeric backend: what
        :class:`~ncbf_gym.wrappers.SafetyFilterWrapper` does to an action, in one call.

        ``rule, args = f.action_solver(force_map)``; ``rule(*args, a, v, z, v_lead)`` takes
        a finite action [-] and floats with ``v, v_lead >= 0`` (unchecked) and returns
        ``(clipped, a_box, u_nominal, u_safe, action_safe, correction, intervened,
        feasible, slack, barrier, guard, code, relaxation)``
        (:func:`ncbf_gym.filter.batch.action_rule_of`): the action clipped to the box, its
        force certified as :meth:`certify` does, the safe force mapped back (the clipped
        action itself where the force is unchanged), the same numbers as the vector
        wrapper's :meth:`certify_actions`.
        """
        if self.backend is not None:
            return None
        key = ("action", force_map.low, force_map.high, force_map.consts)
        if key not in self._batch:
            box = (force_map.low, force_map.high, *force_map.consts, INTERVENTION_TOL)
            args = (pack_rule(*box, *self._args),)
            rule = action_rule_of(self._kernels.solve)
            self._batch[key] = (entry_point(rule, *args, 0.0, 1.0, 1.0, 1.0), args)
        return self._batch[key]

    def rows_solver(self) -> tuple[Any, tuple] | None:
        """The compiled exact solution of one QP from its rows, and its bound arguments, or
        ``None`` with a numeric backend: the analytic solver alone, given the rows that
        the numeric backends receive (the barrier's, the guard's and the CLF's computed
        beforehand, by :meth:`problem`).

        ``solve, args = f.rows_solver()``; ``solve(rows, *args, u_ref)`` takes the rows of
        one QP (:meth:`~ncbf_gym.filter.backends.Problem.kernel_rows`, a float64 array of
        13) and its reference input [N], and returns the tuple of
        :meth:`compiled_solver` for that QP: on the rows of :meth:`problem` the same
        input, feasibility, slack and code as :meth:`certify` (with the soft barrier those
        rows are already relaxed, so the relaxation it reports is 0).
        """
        if self.backend is not None:
            return None
        if "rows" not in self._batch:
            spec, m = self._args[2:]
            rows = np.zeros(len(kernel.ROW_FIELDS))
            self._batch["rows"] = entry_point(kernel.solve_rows_array, rows, spec, m, 1.0)
        return self._batch["rows"], self._args[2:]

    def certify_actions(
        self,
        actions: np.ndarray,
        resets: np.ndarray,
        force_map: ForceMap,
        states: tuple[np.ndarray, np.ndarray, np.ndarray],
        status_codes: tuple[int, int],
    ) -> Certified | None:
        """Certify the actions of a batch of environments in one compiled pass
        (:func:`ncbf_gym.filter.batch.certify_actions`; the analytic solver only).

        Args:
            actions: ``(n,)`` float64 actions, finite where ``resets`` is False.
            resets: ``(n,)`` bool: environments whose action is ignored.
            force_map: The map of the action box onto forces.
            states: ``(v, z, v_lead)`` [m/s, m, m/s], flat float64 arrays of ``n``.
            status_codes: The record's codes of a feasible and of an infeasible QP.

        Returns:
            The record's arrays, or ``None`` when a state is not valid (``certify`` says
            which).

        Raises:
            ConfigError: The filter has a numeric backend.
        """
        if self.backend is not None:
            raise ConfigError("certify_actions needs the analytic solver (solver='analytic')")
        consts = (INTERVENTION_TOL, *status_codes)
        box = (force_map.low, force_map.high)
        return certify_actions(
            self._kernels.solve, self._args, actions, resets, box, force_map.consts, states, consts
        )

    def problem(self, v, z, v_lead, u_ref) -> Problem:
        """The QPs of the states: the rows the numeric backends receive (scaled units).

        Arguments as :meth:`certify` (arrays or floats, checked the same way).
        """
        v, z, v_lead, u_ref, shape = self._arrays(v, z, v_lead, u_ref)
        out = np.empty((len(kernel.ROW_FIELDS) + 6, v.size))
        self._kernels.rows_many(*self._args, v, z, v_lead, u_ref, out)
        return Problem.from_kernel(out, self._args[2], self.params.p, shape)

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
            return self._certify_one(v, z, v_lead, u_ref)
        v, z, v_lead, u_ref, shape = self._arrays(v, z, v_lead, u_ref)
        if self.backend is None:
            result = self._certify_exact(v, z, v_lead, u_ref)
        else:
            result = self._certify_numeric(v, z, v_lead, u_ref)
        if shape == ():
            return result._scalar()
        if shape != v.shape:
            for name, value in vars(result).items():
                setattr(result, name, value.reshape(shape))
        return result

    @staticmethod
    def _arrays(v, z, v_lead, u_ref):
        """Checked, broadcast, flat float64 arrays of the arguments, and their shape.

        Raises:
            InputError: Naming the argument that is not finite, a negative speed, or
                shapes that do not broadcast.
        """
        try:
            arrays = [np.asarray(x, dtype=np.float64) for x in (v, z, v_lead, u_ref)]
        except (TypeError, ValueError):
            arrays = None
        shape = arrays[0].shape if arrays is not None else None
        if arrays is not None and all(a.shape == shape for a in arrays):
            flat = [
                a.reshape(-1) if a.flags.c_contiguous and a.flags.writeable else a.flatten()
                for a in arrays
            ]
            if _VALID(*flat):  # the common case: one shape, valid
                return (*flat, shape)
        arrays = [  # these name what is wrong
            nonnegative_array("v", v),
            finite_array("z", z),
            nonnegative_array("v_lead", v_lead),
            finite_array("u_ref", u_ref),
        ]
        arrays = broadcast(v=arrays[0], z=arrays[1], v_lead=arrays[2], u_ref=arrays[3])
        shape = arrays[0].shape
        flat = [
            a.reshape(-1) if a.flags.c_contiguous and a.flags.writeable else a.flatten()
            for a in arrays
        ]
        return (*flat, shape)

    def _certify_one(self, v: float, z: float, v_lead: float, u_ref: float) -> FilterResult:
        """One state with the exact solver; the arguments are Python or numpy floats or
        ints (the compiled entry point takes each as a float64)."""
        t0 = time.perf_counter()
        out = self._rule_one(*self._rule_args, u_ref, v, z, v_lead)
        solve_time = time.perf_counter() - t0
        u = out[3]
        correction, intervened, feasible, slack, barrier, guard, code, relaxation = out[5:]
        return FilterResult(  # positional, in the order of the fields (twice as fast)
            u,
            float(u_ref),
            feasible,
            intervened,
            correction,
            slack,
            barrier,
            guard,
            _NAMES[code],
            "optimal" if feasible else "infeasible",
            not feasible,
            solve_time,
            relaxation > 0.0,
            relaxation,
        )

    def _solve_exact(self, v, z, v_lead, u_ref):
        """The kernel's exact solutions of flat arrays: ``(u, feasible, slack, barrier,
        guard, code, relaxation)``."""
        n = v.size
        out_f = np.empty((6, n))
        out_code = np.empty(n, dtype=np.int64)
        threads = n >= THREADS_FROM
        solve = self._batch.get(threads)
        if solve is None:  # compiled on the first batch of its kind
            k = self._kernels
            loop = k.solve_many_threads if threads else k.solve_many
            solve = entry_point(loop, *self._args, v, z, v_lead, u_ref, out_f, out_code)
            self._batch[threads] = solve
        solve(*self._args, v, z, v_lead, u_ref, out_f, out_code)
        return out_f[0], out_f[1] != 0.0, out_f[2], out_f[3], out_f[4], out_code, out_f[5]

    def _certify_exact(self, v, z, v_lead, u_ref) -> FilterResult:
        t0 = time.perf_counter()
        u, feasible, slack, barrier, guard, code, relax = self._solve_exact(v, z, v_lead, u_ref)
        solve_time = np.full(v.shape, (time.perf_counter() - t0) / max(v.size, 1))
        return FilterResult._of(
            u,
            feasible,
            slack,
            barrier,
            guard,
            _LABELS[code],
            u_ref,
            solve_time,
            relax,
            active_code=code,
        )

    def _certify_numeric(self, v, z, v_lead, u_ref) -> FilterResult:
        """Each QP solved by the numeric backend, verified against the exact solution
        (always computed), with the failure policy of the module docstring."""
        u_x, feasible, slack_x, barrier, guard, code, relax = self._solve_exact(v, z, v_lead, u_ref)
        qp = self.problem(v, z, v_lead, u_ref)
        M = self.params.M
        exact_a = np.where(u_x == u_ref, qp.a_ref, u_x / M)
        a = exact_a.copy()
        delta = slack_x.copy()
        active = _LABELS[code]
        fallback = ~feasible
        feasible = feasible.copy()
        status = np.empty(v.shape, dtype=object)
        solve_time = np.zeros(v.shape)
        for i in range(v.size):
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
                    gap = abs(float(x[0]) - float(exact_a[i]))
                    if not viol <= VERIFY_TOL:
                        reason = f"returned a point violating a constraint by {viol:.3g}"
                    elif feasible[i] and not gap <= OPTIMALITY_TOL:
                        reason = (
                            f"returned a suboptimal point: a = {float(x[0]):.9g} m/s^2, the "
                            f"exact optimum is {float(exact_a[i]):.9g} m/s^2"
                        )
            elif feasible[i]:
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
            feasible[i] = True
            fallback[i] = False
            a[i] = x[0]
            delta[i] = x[1] if qp.clf is not None else 0.0
            if x[0] < qp.a_star[i] - VERIFY_TOL and abs(x[0] - qp.hi[i]) <= VERIFY_TOL:
                active[i] = qp.hi_label[i]
            elif x[0] > qp.a_star[i] + VERIFY_TOL and abs(x[0] - qp.lo[i]) <= VERIFY_TOL:
                active[i] = qp.lo_label[i]
            else:
                active[i] = "clf" if qp.a_star[i] != qp.a_ref[i] else "none"
        # A verified point may lie up to VERIFY_TOL outside the input limits; after the
        # clip the slack must still cover the CLF row at the input actually applied.
        a = np.clip(a, qp.input_lo, qp.input_hi)
        if qp.clf is not None:
            delta = np.maximum(delta, qp.clf[0] * a + qp.clf[1])
        u = np.where(a == qp.a_ref, u_ref, a * M)
        return FilterResult._of(
            u, feasible, delta, barrier, guard, active, u_ref, solve_time, relax, status, fallback
        )


def _scalar_solver(
    solve: Any, args: tuple
) -> Callable[[float, float, float, float], ScalarSolution]:
    """The entry point ``solve`` of the kernel for one state
    (:func:`~ncbf_gym.core.compiled.entry_point`), its arguments ``args`` bound."""
    kb, kg, spec, m = args
    labels = kernel.LABELS

    def solve_one(v: float, z: float, v_lead: float, u_ref: float) -> ScalarSolution:
        u, feasible, slack, h_b, h_g, code, relaxation = solve(kb, kg, spec, m, v, z, v_lead, u_ref)
        return u, feasible, slack, h_b, h_g, labels[code], relaxation

    return solve_one
