"""The per-step QP of the paper (eq. 36), assembled in scaled units, and its backends.

Scaling: the decision is ``x = (a, delta)`` with ``a = u / M`` [m/s^2] and the CLF slack
``delta`` [m^2/s^3]. The paper's cost ``((u - u_ref)/M)^2 + p delta^2`` becomes
``(a - a_ref)^2 + p delta^2``, i.e. ``P = diag(2, 2p)``, ``q = (-2 a_ref, 0)``, which is
well conditioned (in newtons ``P = diag(2/M^2, 2p)`` is not; DESIGN.md section 2).

Rows, each a bound on ``a`` except the CLF row:

* ``input``: ``-cd g <= a <= ca g`` (eq. 31);
* ``speed``: ``Fr/M - (v - vmin) <= a <= Fr/M + (vmax - v)`` (eq. 29);
* a barrier row ``c a + b >= 0`` with ``c = M Lg h`` and ``b = Lf h + gain h`` (eq. 30);
* the relaxed CLF ``w a + e <= delta``, ``w = M Lg V``, ``e = Lf V + chi3 V`` (eq. 28).

Because ``delta`` is free and appears only in the CLF row, the feasible set in ``a`` is an
interval ``[lo, hi]`` (empty means infeasible, decided exactly), ``delta* = max(0, w a + e)``,
and the minimiser is a clamp: :func:`solve_analytic` is the exact solution, batched.
:class:`ProxsuiteBackend` and :class:`QpsolversBackend` solve the same QP numerically, one
problem at a time, as the general path and the cross-check; their points are verified by
:meth:`ScaledQP.violation` before anyone uses them.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ncbf_gym.barriers import Lie
from ncbf_gym.dynamics import resistance
from ncbf_gym.errors import ConfigError, SolverUnavailableError
from ncbf_gym.params import ACCParams

__all__ = [
    "Row",
    "ScaledQP",
    "AnalyticSolution",
    "assemble",
    "solve_analytic",
    "QPBackend",
    "ProxsuiteBackend",
    "QpsolversBackend",
    "make_backend",
    "backend_names",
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


@dataclass(frozen=True)
class Row:
    """One relative-degree-1 safety row ``c a + b >= 0`` (batched arrays).

    Attributes:
        label: ``"barrier"`` or ``"guard"``: what ``FilterResult.active`` reports.
        c: Coefficient of ``a`` [unit of h per s per m/s^2].
        b: ``Lf h + gain h`` [unit of h per s].
    """

    label: str
    c: np.ndarray
    b: np.ndarray

    @classmethod
    def from_lie(cls, label: str, lie: Lie, gain: float, params: ACCParams) -> Row:
        """Row of the condition ``Lf h + Lg h u + gain h >= 0`` in scaled units."""
        return cls(label, lie.Lg * params.M, lie.Lf + gain * lie.h)


@dataclass
class ScaledQP:
    """A batch of ACC QPs in scaled units (decision ``(a, delta)``).

    Attributes:
        a_ref: Reference acceleration ``u_ref / M`` [m/s^2].
        input_lo, input_hi: Input limits on ``a`` [m/s^2].
        speed_lo, speed_hi: Speed-limit rows as bounds on ``a`` [m/s^2].
        rows: Safety rows (barrier, guard).
        clf: ``(w, e)`` of the CLF row, or ``None`` when the CLF is off.
        p: Slack weight.
    """

    a_ref: np.ndarray
    input_lo: np.ndarray
    input_hi: np.ndarray
    speed_lo: np.ndarray
    speed_hi: np.ndarray
    rows: list[Row]
    clf: tuple[np.ndarray, np.ndarray] | None
    p: float
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.a_ref.shape

    # ------------------------------------------------------------------ intervals
    def interval(
        self, speed: bool = True, safety: bool = True, inputs: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Exact feasible interval of ``a`` over the chosen groups of rows.

        Returns:
            ``(lo, hi, lo_label, hi_label, const_ok)``: bounds [m/s^2], the label of the
            row that sets each bound (object arrays), and whether every safety row without
            ``a`` in it (``c == 0``) holds.
        """
        key = (speed, safety, inputs)
        if key in self._cache:
            return self._cache[key]
        los, his, labels = [], [], []
        if inputs:
            los.append(self.input_lo)
            his.append(self.input_hi)
            labels.append("input")
        if speed:
            los.append(self.speed_lo)
            his.append(self.speed_hi)
            labels.append("speed")
        const_ok = np.ones(self.shape, dtype=bool)
        if safety:
            for row in self.rows:
                pos, neg = row.c > 0, row.c < 0
                with np.errstate(divide="ignore", invalid="ignore"):
                    bound = -row.b / row.c
                los.append(np.where(pos, bound, -_INF))
                his.append(np.where(neg, bound, _INF))
                labels.append(row.label)
                const_ok &= (row.c != 0) | (row.b >= 0)
        if not los:
            inf = np.full(self.shape, _INF)
            none = np.full(self.shape, "none", dtype=object)
            out = (-inf, inf, none, none, const_ok)
        else:
            lo_stack, hi_stack = np.stack(los), np.stack(his)
            names = np.array(labels, dtype=object)
            i_lo, i_hi = np.argmax(lo_stack, axis=0), np.argmin(hi_stack, axis=0)
            out = (
                np.take_along_axis(lo_stack, i_lo[None], 0)[0],
                np.take_along_axis(hi_stack, i_hi[None], 0)[0],
                names[i_lo],
                names[i_hi],
                const_ok,
            )
        self._cache[key] = out
        return out

    def unconstrained(self) -> np.ndarray:
        """Minimiser of the cost over ``a`` with ``delta* = max(0, w a + e)`` [m/s^2]."""
        if self.clf is None:
            return self.a_ref
        w, e = self.clf
        pulled = (self.a_ref - self.p * w * e) / (1.0 + self.p * w * w)
        return np.where(w * self.a_ref + e > 0, pulled, self.a_ref)

    def slack(self, a: np.ndarray) -> np.ndarray:
        """Optimal slack ``delta* = max(0, w a + e)`` for given ``a`` [m^2/s^3]."""
        if self.clf is None:
            return np.zeros_like(a)
        w, e = self.clf
        return np.maximum(0.0, w * a + e)

    def violation(self, a: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Largest violation of any row by the point ``(a, delta)`` (0 when it satisfies all).

        Bounds on ``a`` are measured in m/s^2, the CLF row in m^2/s^3.
        """
        lo, hi, _, _, const_ok = self.interval()
        viol = np.maximum(np.maximum(lo - a, a - hi), 0.0)
        viol = np.where(const_ok, viol, _INF)
        if self.clf is not None:
            w, e = self.clf
            viol = np.maximum(viol, w * a + e - delta)
        return viol

    def violation_at(self, i: int | tuple, a: float, delta: float) -> float:
        """:meth:`violation` of one point for element ``i`` of the batch."""
        lo, hi, _, _, const_ok = self.interval()
        if not const_ok[i]:
            return float("inf")
        viol = max(lo[i] - a, a - hi[i], 0.0)
        if self.clf is not None:
            w, e = self.clf
            viol = max(viol, w[i] * a + e[i] - delta)
        return float(viol)

    # ------------------------------------------------------------------ matrices
    def matrices(
        self, i: int | tuple = ()
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Dense ``(P, q, G, h)`` of element ``i``: minimise ``x'Px/2 + q'x`` s.t. ``Gx <= h``.

        Safety and CLF rows are normalised to unit length (same feasible set, better
        conditioned for iterative solvers).
        """
        G = [[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]
        h = [
            self.input_hi[i],
            -self.input_lo[i],
            self.speed_hi[i],
            -self.speed_lo[i],
        ]
        for row in self.rows:
            c, b = float(row.c[i]), float(row.b[i])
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

    @property
    def n_rows(self) -> int:
        return 4 + len(self.rows) + (self.clf is not None)


def assemble(
    v: np.ndarray,
    u_ref: np.ndarray,
    rows: list[tuple[str, Lie, float]],
    clf: Lie | None,
    params: ACCParams,
) -> ScaledQP:
    """Assemble eq. (36) in scaled units for a batch of states.

    Args:
        v: Ego speed [m/s] (for the speed rows).
        u_ref: Reference input [N] (the paper: ``Fr(v)``; the filter: the policy's action).
        rows: ``(label, Lie, gain)`` of each safety row, e.g. ``("barrier", ncbf(...), K)``.
        clf: The CLF's ``Lie`` triple, or ``None`` for no CLF row.
        params: Model parameters.
    """
    v = np.asarray(v, dtype=np.float64)
    shape = v.shape
    fr_a = resistance(v, params) / params.M
    clf_we = None
    if clf is not None:
        clf_we = (clf.Lg * params.M, clf.Lf + params.chi3 * clf.h)
    return ScaledQP(
        a_ref=np.asarray(u_ref, dtype=np.float64) / params.M,
        input_lo=np.full(shape, -params.cd * params.g),
        input_hi=np.full(shape, params.ca * params.g),
        speed_lo=fr_a - (v - params.vmin),
        speed_hi=fr_a + (params.vmax - v),
        rows=[Row.from_lie(label, lie, gain, params) for label, lie, gain in rows],
        clf=clf_we,
        p=params.p,
    )


@dataclass
class AnalyticSolution:
    """Exact solution of a batch of scaled QPs, with the documented fallback.

    Attributes:
        a: Acceleration to apply [m/s^2] (always within the input limits).
        delta: CLF slack [m^2/s^3].
        feasible: Whether the QP had a feasible point.
        fallback: Whether the fallback of an infeasible QP was applied.
        active: Binding constraint: ``barrier``, ``guard``, ``input``, ``speed``, ``clf``
            (the CLF moved the input, no bound binds) or ``none``.
    """

    a: np.ndarray
    delta: np.ndarray
    feasible: np.ndarray
    fallback: np.ndarray
    active: np.ndarray


def _clamp_active(
    a_star: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    lo_lab: np.ndarray,
    hi_lab: np.ndarray,
    a_ref: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    a = np.minimum(np.maximum(a_star, lo), hi)
    active = np.where(a_star != a_ref, "clf", "none").astype(object)
    active = np.where(a_star > hi, hi_lab, active)
    active = np.where(a_star < lo, lo_lab, active)
    return a, active


def solve_analytic(qp: ScaledQP) -> AnalyticSolution:
    """Exact interval-and-clamp solution of every QP in the batch.

    Fallback when the interval is empty (DESIGN.md section 2): the input limits are never
    broken and the safety rows outrank the speed rows. First the speed rows are dropped;
    if the safety rows and the input limits still leave an interval, its clamp is used.
    Otherwise the input is the one nearest to what the safety rows ask for, within the
    input limits: maximum braking when they ask for more braking than physics allows. A
    safety row without ``a`` in it (``c == 0``) that fails cannot be helped by any input
    and is left out of the fallback.
    """
    a_star = qp.unconstrained()
    lo, hi, lo_lab, hi_lab, const_ok = qp.interval()
    feasible = (lo <= hi) & const_ok
    a, active = _clamp_active(a_star, lo, hi, lo_lab, hi_lab, qp.a_ref)
    if not np.all(feasible):
        bad = ~feasible
        # Step 1: drop the speed rows.
        lo2, hi2, lo2_lab, hi2_lab, _ = qp.interval(speed=False)
        a2, act2 = _clamp_active(a_star, lo2, hi2, lo2_lab, hi2_lab, qp.a_ref)
        ok2 = lo2 <= hi2
        # Step 2: the safety rows alone, then the nearest input within the input limits.
        lo3, hi3, _, _, _ = qp.interval(speed=False, inputs=False)
        target = np.where(lo3 <= hi3, np.where(hi3 < qp.input_lo, hi3, lo3), hi3)
        a3 = np.clip(target, qp.input_lo, qp.input_hi)
        a = np.where(bad, np.where(ok2, a2, a3), a)
        active = np.where(bad, np.where(ok2, act2, "input"), active)
    return AnalyticSolution(
        a=a,
        delta=qp.slack(a),
        feasible=feasible,
        fallback=~feasible,
        active=active,
    )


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

    Settings measured on this QP (DESIGN.md section 2): ``eps_abs = 1e-9`` and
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
            raise SolverUnavailableError(
                f"solver {solver!r} is not installed (installed qpsolvers backends: "
                f"{sorted(qpsolvers.available_solvers)}); install it with: "
                f"pip install 'qpsolvers[{solver}]'"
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
