"""The numeric QP backends of the filter and the problem they receive.

The QP and its exact solution are the kernel's (:mod:`ncbf_gym.core.qp`; docs/design.md,
"Rows and cost"): decision ``x = (a, delta)`` with ``a = u / M`` [m/s^2] and the CLF slack
``delta`` [m^2/s^3], cost ``(a - a_ref)^2 + p delta^2``, i.e. ``P = diag(2, 2p)``,
``q = (-2 a_ref, 0)``. :class:`Problem` holds the kernel's rows of a batch of states and
gives each state's dense matrices (:meth:`Problem.matrices`), the form every numeric
backend takes, and the check of a backend's point (:meth:`Problem.violation_at`).
:class:`ProxsuiteBackend` and :class:`QpsolversBackend` solve the same QP numerically,
one problem at a time, as the general path and the cross-check of the exact solution.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

from ncbf_gym.core import qp as kernel
from ncbf_gym.errors import EXTRAS, ConfigError, SolverUnavailableError

__all__ = [
    "Problem",
    "QPBackend",
    "ProxsuiteBackend",
    "QpsolversBackend",
    "make_backend",
    "backend_names",
    "measured_backend_names",
    "UNMEASURED",
    "timed_solve",
    "VERIFY_TOL",
    "OPTIMALITY_TOL",
]

VERIFY_TOL = 1e-6
"""Tolerance of the check of a backend's point: [m/s^2] on ``a`` (1.65e-3 N at the paper's
mass) and [m^2/s^3] on the CLF row."""

OPTIMALITY_TOL = 5e-6
"""Largest distance of a backend's input from the exact optimum that is accepted
[m/s^2] (8.25e-3 N at the paper's mass, below the filter's 1e-2 N intervention
threshold). The cost is strongly convex in ``a``, so the optimum is unique."""

_INF = np.inf


@dataclasses.dataclass(frozen=True)
class Problem:
    """The QPs of a batch of states, as the kernel's rows (scaled units).

    Built by :meth:`ncbf_gym.filter.SafetyFilter.problem`. Every array has the batch's
    shape.

    Attributes:
        a_ref: Reference acceleration ``u_ref / M`` [m/s^2].
        input_lo, input_hi: Input limits on ``a`` [m/s^2].
        speed_lo, speed_hi: The speed rows as bounds on ``a`` [m/s^2].
        rows: ``(label, c, b)`` of each safety row ``c a + b >= 0`` that is on
            (``"barrier"``, ``"guard"``).
        clf: ``(w, e)`` of the CLF row ``w a + e <= delta``, or ``None`` when it is off.
        p: Slack weight [-].
        barrier, guard: The barrier's and the guard's values.
        a_star: The unconstrained minimiser over ``a`` [m/s^2].
        lo, hi: The interval of ``a`` all rows leave [m/s^2] (empty: infeasible).
        lo_label, hi_label: The rows that set ``lo`` and ``hi`` (object arrays).
        rows_ok: Whether every safety row with ``c == 0`` holds.
    """

    a_ref: np.ndarray
    input_lo: np.ndarray
    input_hi: np.ndarray
    speed_lo: np.ndarray
    speed_hi: np.ndarray
    rows: tuple[tuple[str, np.ndarray, np.ndarray], ...]
    clf: tuple[np.ndarray, np.ndarray] | None
    p: float
    barrier: np.ndarray
    guard: np.ndarray
    a_star: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lo_label: np.ndarray
    hi_label: np.ndarray
    rows_ok: np.ndarray

    @classmethod
    def from_kernel(cls, out: np.ndarray, spec: kernel.Spec, p: float, shape) -> Problem:
        """The problem of the output ``out`` of :func:`ncbf_gym.core.qp.rows_many`."""
        col = {name: out[j].reshape(shape) for j, name in enumerate(kernel.ROW_FIELDS)}
        labels = np.array(kernel.LABELS, dtype=object)
        rows = []
        if spec.use_barrier:
            rows.append(("barrier", col["barrier_c"], col["barrier_b"]))
        if spec.use_guard:
            rows.append(("guard", col["guard_c"], col["guard_b"]))
        n = len(kernel.ROW_FIELDS)
        return cls(
            a_ref=col["a_ref"],
            input_lo=col["input_lo"],
            input_hi=col["input_hi"],
            speed_lo=col["speed_lo"],
            speed_hi=col["speed_hi"],
            rows=tuple(rows),
            clf=(col["clf_w"], col["clf_e"]) if spec.use_clf else None,
            p=p,
            barrier=col["barrier"],
            guard=col["guard"],
            a_star=out[n].reshape(shape),
            lo=out[n + 1].reshape(shape),
            hi=out[n + 2].reshape(shape),
            lo_label=labels[out[n + 3].astype(np.int64)].reshape(shape),
            hi_label=labels[out[n + 4].astype(np.int64)].reshape(shape),
            rows_ok=out[n + 5].reshape(shape) != 0.0,
        )

    @property
    def shape(self) -> tuple[int, ...]:
        return self.a_ref.shape

    @property
    def feasible(self) -> np.ndarray:
        """Whether each QP has a feasible point (decided exactly)."""
        return (self.lo <= self.hi) & self.rows_ok

    @property
    def n_rows(self) -> int:
        return 4 + len(self.rows) + (self.clf is not None)

    def violation_at(self, i: int | tuple, a: float, delta: float) -> float:
        """The largest violation of any row of QP ``i`` by the point ``(a, delta)`` (0 when
        it satisfies all): bounds on ``a`` in m/s^2, the CLF row in m^2/s^3."""
        if not self.rows_ok[i]:
            return float("inf")
        viol = max(self.lo[i] - a, a - self.hi[i], 0.0)
        if self.clf is not None:
            w, e = self.clf
            viol = max(viol, w[i] * a + e[i] - delta)
        return float(viol)

    def kernel_rows(self, i: int | tuple = ()) -> np.ndarray:
        """The rows of QP ``i`` as the kernel holds them: a float64 array of the fields of
        :data:`~ncbf_gym.core.qp.ROW_FIELDS`, in order (a row that is off is ``0 a + 0``),
        what :meth:`ncbf_gym.filter.SafetyFilter.rows_solver` takes."""
        safety = {label: (c[i], b[i]) for label, c, b in self.rows}
        w, e = (self.clf[0][i], self.clf[1][i]) if self.clf is not None else (0.0, 0.0)
        return np.array(
            [
                self.a_ref[i],
                self.input_lo[i],
                self.input_hi[i],
                self.speed_lo[i],
                self.speed_hi[i],
                *safety.get("barrier", (0.0, 0.0)),
                *safety.get("guard", (0.0, 0.0)),
                w,
                e,
                self.barrier[i],
                self.guard[i],
            ],
            dtype=np.float64,
        )

    def matrices(
        self, i: int | tuple = ()
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Dense ``(P, q, G, h)`` of QP ``i``: minimise ``x'Px/2 + q'x`` s.t. ``Gx <= h``.

        Safety and CLF rows are normalised to unit length (same feasible set, better
        conditioned for iterative solvers).
        """
        G = [[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]
        h = [self.input_hi[i], -self.input_lo[i], self.speed_hi[i], -self.speed_lo[i]]
        for _, c_all, b_all in self.rows:
            c, b = float(c_all[i]), float(b_all[i])
            n = abs(c) if c != 0 else 1.0
            G.append([-c / n, 0.0])
            h.append(b / n)
        if self.clf is not None:
            w, e = float(self.clf[0][i]), float(self.clf[1][i])
            n = float(np.hypot(w, 1.0))
            G.append([w / n, -1.0 / n])
            h.append(-e / n)
        P = np.diag([2.0, 2.0 * self.p])
        q = np.array([-2.0 * float(self.a_ref[i]), 0.0])
        return P, q, np.array(G, dtype=np.float64), np.array(h, dtype=np.float64)


# ---------------------------------------------------------------------- numeric backends
class QPBackend:
    """A numeric QP solver for one dense problem ``min x'Px/2 + q'x s.t. Gx <= h``.

    Subclasses implement :meth:`solve`, returning ``(x or None, status)`` where status is
    ``"solved"``, ``"infeasible"`` or the solver's own word for anything else. They must
    not raise for a solver's failure; the filter verifies every point anyway.
    """

    name = "backend"

    def solve(
        self, P: np.ndarray, q: np.ndarray, G: np.ndarray, h: np.ndarray
    ) -> tuple[np.ndarray | None, str]:
        raise NotImplementedError


class ProxsuiteBackend(QPBackend):
    """ProxQP's dense solver through proxsuite, one object kept and updated per call.

    Settings measured on this QP (docs/design.md, "proxsuite settings"): ``eps_abs = 1e-9`` and
    ``eps_rel = 1e-12`` on the residuals and on the duality gap (the duality-gap check
    on). A warm solve (the kept object, updated in place) that does not report "solved"
    is re-solved cold (a fresh object), since a warm object can stay stuck after a large
    jump in state. At its default infeasibility threshold (1e-4) ProxQP calls some
    feasible problems with a CLF slack of ~10^3 m^2/s^3 infeasible, while a tight
    threshold makes truly infeasible problems run to the iteration limit; so an
    "infeasible" verdict is checked by one more cold solve with thresholds of 1e-12 and
    at most ``verify_iter`` iterations, which either finds the solution or confirms it.

    Args:
        eps_abs: Absolute tolerance on the primal and dual residuals and the duality gap.
        eps_rel: Relative tolerance on the same.
        verify_iter: Iteration limit of the solve that checks an "infeasible" verdict.
    """

    name = "proxsuite"

    def __init__(self, eps_abs: float = 1e-9, eps_rel: float = 1e-12, verify_iter: int = 100):
        try:
            import proxsuite
        except ImportError as exc:  # pragma: no cover - proxsuite is a core dependency
            raise SolverUnavailableError(
                "solver 'proxsuite' needs the proxsuite package: pip install proxsuite"
            ) from exc
        self._proxqp = proxsuite.proxqp
        self.eps_abs = float(eps_abs)
        self.eps_rel = float(eps_rel)
        self.verify_iter = int(verify_iter)
        self._qp = None
        self._n_in = -1
        self.cold_restarts = 0

    def _new(self, n_in: int, strict: bool = False):
        qp = self._proxqp.dense.QP(2, 0, n_in)
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = self.eps_rel
        s.check_duality_gap = True
        s.eps_duality_gap_abs = self.eps_abs
        s.eps_duality_gap_rel = self.eps_rel
        s.max_iter = 10_000
        s.verbose = False
        if strict:
            s.eps_primal_inf = 1e-12
            s.eps_dual_inf = 1e-12
            s.max_iter = self.verify_iter
        return qp

    def _run(self, qp, P, q, G, h, init: bool) -> tuple[np.ndarray | None, str]:
        lo = np.full(h.shape, -1e20)
        if init:
            qp.init(P, q, None, None, G, lo, h)
        else:
            qp.update(H=P, g=q, C=G, l=lo, u=h)
        qp.solve()
        status = qp.results.info.status
        out = self._proxqp.QPSolverOutput
        if status == out.PROXQP_SOLVED:
            return np.array(qp.results.x, dtype=np.float64), "solved"
        if status == out.PROXQP_PRIMAL_INFEASIBLE:
            return None, "infeasible"
        return None, str(status).rsplit(".", 1)[-1].lower()

    def solve(self, P, q, G, h):
        n_in = G.shape[0]
        if self._qp is not None and self._n_in == n_in:
            x, status = self._run(self._qp, P, q, G, h, init=False)
            if status == "solved":
                return x, status
            self.cold_restarts += 1
        self._qp, self._n_in = self._new(n_in), n_in
        x, status = self._run(self._qp, P, q, G, h, init=True)
        if status != "infeasible":
            return x, status
        x, strict_status = self._run(self._new(n_in, strict=True), P, q, G, h, init=True)
        return (x, strict_status) if strict_status == "solved" else (None, "infeasible")


class QpsolversBackend(QPBackend):
    """Any solver that qpsolvers knows (daqp, quadprog, proxqp, osqp, clarabel, ...).

    Args:
        solver: The qpsolvers name.
        **options: Passed to the solver through ``qpsolvers.solve_problem``.

    Raises:
        ConfigError: ``solver`` is not a name qpsolvers knows.
        SolverUnavailableError: It is a qpsolvers name but not installed.
    """

    def __init__(self, solver: str, **options) -> None:
        import qpsolvers

        self._qpsolvers = qpsolvers
        known = sorted(
            n[: -len("_solve_qp")] for n in dir(qpsolvers.solvers) if n.endswith("_solve_qp")
        )
        if solver not in known:
            raise ConfigError(
                f"unknown solver {solver!r}; valid choices are ['analytic', 'proxsuite'] or a "
                f"qpsolvers name: {known}"
            )
        if solver not in qpsolvers.available_solvers:
            extra = f' or pip install "ncbf-gym[{EXTRAS[solver]}]"' if solver in EXTRAS else ""
            raise SolverUnavailableError(
                f"solver {solver!r} is not installed (installed qpsolvers backends: "
                f"{sorted(qpsolvers.available_solvers)}); install it with: "
                f"pip install 'qpsolvers[{solver}]'{extra}"
            )
        self.name = solver
        self.options = options

    def solve(self, P, q, G, h):
        problem = self._qpsolvers.Problem(P, q, G, h)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solution = self._qpsolvers.solve_problem(problem, solver=self.name, **self.options)
        if not solution.found or solution.x is None:
            return None, "infeasible" if solution.found is False else "not found"
        return np.asarray(solution.x, dtype=np.float64), "solved"


def backend_names() -> list[str]:
    """Every solver name the filter accepts on this installation."""
    import qpsolvers

    return ["analytic", "proxsuite", *sorted(qpsolvers.available_solvers)]


UNMEASURED = {
    "qpax": "a JAX solver (the peers extra brings it): its XLA compile segfaulted in a "
    "process holding numba's kernels",
}
"""Solvers the filter accepts but the speed bench and the solver table leave out, with
the reason (they are still valid ``solver=`` names)."""


def measured_backend_names() -> list[str]:
    """:func:`backend_names` without :data:`UNMEASURED`: what ``ncbf-gym bench`` and the
    solver table measure."""
    return [n for n in backend_names() if n not in UNMEASURED]


def make_backend(solver: str | QPBackend) -> QPBackend | None:
    """A backend for a solver name (``None`` for ``"analytic"``), or a given instance."""
    if isinstance(solver, QPBackend):
        return solver
    if not isinstance(solver, str):
        raise ConfigError(
            f"solver={solver!r} is invalid: expected a name ({backend_names()}) or a QPBackend"
        )
    if solver == "analytic":
        return None
    if solver == "proxsuite":
        return ProxsuiteBackend()
    return QpsolversBackend(solver)


def timed_solve(backend: QPBackend, P, q, G, h) -> tuple[np.ndarray | None, str, float]:
    """Call ``backend.solve`` and never raise: an exception becomes status ``"raised: ..."``.

    Returns:
        ``(x, status, seconds)``.
    """
    t0 = time.perf_counter()
    try:
        x, status = backend.solve(P, q, G, h)
    except Exception as exc:  # a backend failure is data, not a crash
        x, status = None, f"raised: {type(exc).__name__}: {exc}"
    return x, str(status), time.perf_counter() - t0
