"""The per-step QP of the paper (eq. 36) in scaled units, and its exact solution.

Decision ``x = (a, delta)``: ``a = u / M`` [m/s^2] and the CLF slack ``delta``
[m^2/s^3]; cost ``(a - a_ref)^2 + p delta^2``. In these units the problem is well
conditioned (in newtons ``P = diag(2/M^2, 2p)`` is not; docs/design.md, "Scaled units
and conditioning").
Rows, all linear in ``a``:

* input limits ``-cd g <= a <= ca g``;
* speed limits ``Fr/M - (v - vmin) <= a <= Fr/M + (vmax - v)``;
* each safety row (the barrier, the guard) ``c a + b >= 0`` with ``c = M Lg h`` and
  ``b = Lf h + gain h``;
* the CLF row ``w a + e <= delta`` with ``w = M Lg V`` and ``e = Lf V + chi3 V``.

With ``delta* = max(0, w a + e)`` eliminated the cost is a convex function of ``a``
alone, so the optimum is the clamp of its unconstrained minimiser ``a*`` onto the
interval the rows leave (:func:`solve`). When that interval is empty the documented
fallback applies: the input limits are never broken and the safety rows outrank the
speed rows (:func:`fallback`).

Row codes (:data:`LABELS`) name the binding row of each solution (``active``): a bound
set by several rows keeps the first in the order input, speed, barrier, guard.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

from numba import njit, prange

from ncbf_gym.core import clf
from ncbf_gym.core.model import resistance

__all__ = [
    "LABELS",
    "NONE",
    "INPUT",
    "SPEED",
    "BARRIER",
    "GUARD",
    "CLF",
    "Spec",
    "SPEC_SIZE",
    "spec_of",
    "ROW_FIELDS",
    "rows",
    "interval",
    "relax",
    "unconstrained",
    "fallback",
    "solve_rows",
    "solve_rows_array",
    "problem_rows",
    "Kernels",
    "kernels",
]

NONE = 0
"""Code of a solution that no row moved (the reference itself, or the CLF's minimiser)."""
INPUT = 1
"""Code of a solution on an input limit (``-cd g`` or ``ca g``)."""
SPEED = 2
"""Code of a solution on a speed row."""
BARRIER = 3
"""Code of a solution on the barrier's row."""
GUARD = 4
"""Code of a solution on the guard's row."""
CLF = 5
"""Code of a solution that only the CLF moved off the reference."""
LABELS = ("none", "input", "speed", "barrier", "guard", "clf")
"""``LABELS[code]``: the name of a binding row (``clf``: only the CLF moved the input)."""

_INF = math.inf


class Spec(NamedTuple):
    """What a filter chose, beside its barrier and guard functions.

    Attributes:
        barrier_gain: Class-K gain of the barrier row [1/s].
        guard_gain: Class-K gain of the guard row [1/s].
        use_barrier: Whether the barrier adds a row.
        use_guard: Whether the guard adds a row.
        use_clf: Whether the relaxed CLF row is on.
        use_speed: Whether the speed rows are on (off only for feasibility analysis).
        soft_barrier: Strict priority (:func:`relax`): the input limits, the upper speed
            row and the guard are hard; the barrier row, then the lower speed row, are
            met where the hard part allows and else relaxed by the least amount. Set when
            the guard is always feasible on its safe set.
    """

    barrier_gain: float
    guard_gain: float
    use_barrier: bool
    use_guard: bool
    use_clf: bool
    use_speed: bool = True
    soft_barrier: bool = False


SPEC_SIZE = len(Spec._fields)
"""The number of fields of :class:`Spec`."""


@njit(cache=True, inline="always")
def spec_of(values):
    """The :class:`Spec` of ``tuple(float(x) for x in spec)`` (its gains, then its flags as
    0.0 or 1.0), in compiled code."""
    g_b, g_g, barrier, guard, use_clf, speed, soft = values
    return Spec(g_b, g_g, barrier != 0.0, guard != 0.0, use_clf != 0.0, speed != 0.0, soft != 0.0)


ROW_FIELDS = (
    "a_ref",
    "input_lo",
    "input_hi",
    "speed_lo",
    "speed_hi",
    "barrier_c",
    "barrier_b",
    "guard_c",
    "guard_b",
    "clf_w",
    "clf_e",
    "barrier",
    "guard",
)
"""The fields of :func:`rows`, in order (the first rows of the ``rows_many`` output of
:func:`kernels`)."""


@njit(cache=True)
def rows(spec, m, v, z, v_lead, u_ref, barrier, guard):
    """The rows of the QP at one state, in scaled units (the fields of :data:`ROW_FIELDS`).

    Args:
        spec: The filter's :class:`Spec`.
        m: Kernel constants (:class:`~ncbf_gym.core.model.Model`).
        v: Speed [m/s]; ``z`` gap [m]; ``v_lead`` lead speed [m/s].
        u_ref: Reference input [N].
        barrier: ``(h, Lf h, Lg h)`` of the barrier at the state (a barrier's ``lie``).
        guard: ``(h, Lf h, Lg h)`` of the guard at the state.

    Returns:
        ``(a_ref, input_lo, input_hi, speed_lo, speed_hi, barrier_c, barrier_b, guard_c,
        guard_b, clf_w, clf_e, barrier, guard)``: accelerations in m/s^2, the safety rows'
        ``c`` [unit of h per s per (m/s^2)] and ``b`` [unit of h per s], the CLF's ``w`` [m/s] and
        ``e`` [m^2/s^3] (0 without the CLF), and the two functions' values.
    """
    fr_a = resistance(v, m) / m.M
    hb, lf_b, lg_b = barrier
    hg, lf_g, lg_g = guard
    w = 0.0
    e = 0.0
    if spec.use_clf:
        big_v, lf_v, lg_v = clf.lie(v, z, v_lead, m, None)
        w = lg_v * m.M
        e = lf_v + m.chi3 * big_v
    return (
        u_ref / m.M,
        -m.cd * m.g,
        m.ca * m.g,
        fr_a - (v - m.vmin),
        fr_a + (m.vmax - v),
        lg_b * m.M,
        lf_b + spec.barrier_gain * hb,
        lg_g * m.M,
        lf_g + spec.guard_gain * hg,
        w,
        e,
        hb,
        hg,
    )


@njit(cache=True)
def _narrow(lo, hi, lo_code, hi_code, c, b, code):
    """Narrow ``[lo, hi]`` by the row ``c a + b >= 0``; returns also whether a row with
    ``c == 0`` holds. A bound equal to the current one keeps the earlier row's code."""
    if c > 0.0:
        bound = -b / c
        if bound > lo:
            return bound, hi, code, hi_code, True
    elif c < 0.0:
        bound = -b / c
        if bound < hi:
            return lo, bound, lo_code, code, True
    elif b < 0.0:
        return lo, hi, lo_code, hi_code, False
    return lo, hi, lo_code, hi_code, True


@njit(cache=True)
def _safety(lo, hi, lo_code, hi_code, r, spec, with_barrier=True):
    """:func:`_narrow` by the barrier row (unless ``with_barrier`` is false), then the
    guard row, of the rows ``r``."""
    ok_b = True
    ok_g = True
    if spec.use_barrier and with_barrier:
        lo, hi, lo_code, hi_code, ok_b = _narrow(lo, hi, lo_code, hi_code, r[5], r[6], BARRIER)
    if spec.use_guard:
        lo, hi, lo_code, hi_code, ok_g = _narrow(lo, hi, lo_code, hi_code, r[7], r[8], GUARD)
    return lo, hi, lo_code, hi_code, ok_b and ok_g


@njit(cache=True)
def interval(r, spec):
    """The interval ``[lo, hi]`` of ``a`` [m/s^2] that the rows ``r`` leave.

    Returns:
        ``(lo, hi, lo_code, hi_code, rows_ok)``: the bounds, the codes of the rows that
        set them, and whether every safety row with ``c == 0`` holds. The QP is
        feasible iff ``lo <= hi and rows_ok``.
    """
    lo, lo_code = (r[3], SPEED) if spec.use_speed and r[3] > r[1] else (r[1], INPUT)
    hi, hi_code = (r[4], SPEED) if spec.use_speed and r[4] < r[2] else (r[2], INPUT)
    return _safety(lo, hi, lo_code, hi_code, r, spec)


@njit(cache=True)
def relax(r, spec):
    """The rows ``r`` with the soft rows relaxed by the least amount the hard part needs.

    The hard part is the input limits, the upper speed row and the guard. Where it leaves
    an interval ``[lo, hi]``, the barrier row ``c a + b >= 0`` is kept if some ``a`` in it
    meets the row; otherwise it is replaced by the bound of the interval's end nearest to
    it (``a >= hi`` when ``c > 0``, ``a <= lo`` when ``c < 0``, nothing when ``c = 0``),
    which is the admissible input closest to meeting it. Then the lower speed row is
    lowered to the interval left, if it lies above it. Where the hard part is infeasible
    the rows are returned as they are (the :func:`fallback` applies).

    Returns:
        ``(rows, relaxation)``: the rows (the fields of :data:`ROW_FIELDS`) and how much the
        barrier row is violated by the best admissible input [unit of h per s], 0 when met.
    """
    lo = r[1]
    hi = min(r[2], r[4]) if spec.use_speed else r[2]
    ok = True
    if spec.use_guard:
        lo, hi, _, _, ok = _narrow(lo, hi, INPUT, INPUT, r[7], r[8], GUARD)
    if lo > hi or not ok:
        return r, 0.0
    c, b = r[5], r[6]
    relaxation = 0.0
    if spec.use_barrier:
        best = c * (hi if c > 0.0 else lo) + b
        if best < 0.0:
            relaxation = -best
            if c > 0.0:
                c, b = 1.0, -hi
            elif c < 0.0:
                c, b = -1.0, lo
            else:
                b = 0.0
        lo, hi, _, _, _ = _narrow(lo, hi, INPUT, INPUT, c, b, BARRIER)
    speed_lo = min(r[3], hi) if spec.use_speed else r[3]
    out = (r[0], r[1], r[2], speed_lo, r[4], c, b, r[7], r[8], r[9], r[10], r[11], r[12])
    return out, relaxation


@njit(cache=True)
def unconstrained(r, spec, m) -> float:
    """The minimiser ``a*`` [m/s^2] of the cost over ``a`` with ``delta* = max(0, w a + e)``:
    ``a_ref`` where the CLF row is slack there, else ``(a_ref - p w e) / (1 + p w^2)``."""
    a_ref, w, e = r[0], r[9], r[10]
    if spec.use_clf and w * a_ref + e > 0:
        pw = m.p * w
        return (a_ref - pw * e) / (1.0 + pw * w)
    return a_ref


@njit(cache=True)
def _clamp(a_star, a_ref, lo, hi, lo_code, hi_code):
    """``a*`` clamped onto ``[lo, hi]``, with the code of the binding row."""
    if a_star < lo:
        return lo, lo_code
    if a_star > hi:
        return hi, hi_code
    return a_star, (CLF if a_star != a_ref else NONE)


@njit(cache=True)
def fallback(r, spec, a_star):
    """The input of an infeasible QP and its code (docs/design.md, "Fallback when the
    interval is empty").

    First the speed rows are dropped: if the safety rows and the input limits still leave
    an interval, ``a*`` clamped onto it is used. Otherwise the input is the one nearest to
    what the safety rows ask for, within the input limits: maximum braking when they ask
    for more braking than physics allows (code ``INPUT``). A safety row without ``a`` in
    it (``c == 0``) that fails cannot be helped by any input and is left out. With
    ``spec.soft_barrier`` the barrier row is soft and left out too: only the guard counts.
    """
    in_lo, in_hi = r[1], r[2]
    hard = not spec.soft_barrier
    lo, hi, lo_code, hi_code, _ = _safety(in_lo, in_hi, INPUT, INPUT, r, spec, hard)
    if lo <= hi:
        return _clamp(a_star, r[0], lo, hi, lo_code, hi_code)
    lo, hi, _, _, _ = _safety(-_INF, _INF, NONE, NONE, r, spec, hard)
    target = (hi if hi < in_lo else lo) if lo <= hi else hi
    return min(max(target, in_lo), in_hi), INPUT


@njit(cache=True)
def solve_rows(r, spec, m, u_ref):
    """The exact solution of the QP of the rows ``r`` (of :func:`rows` at ``u_ref`` [N]).

    With ``spec.soft_barrier`` the rows are first :func:`relax`-ed: the QP is then
    feasible wherever its hard part is.

    Returns:
        ``(u, feasible, slack, barrier, guard, code, relaxation)``: the safe input [N]
        (``u_ref`` itself where the solution leaves it), whether the QP was feasible (else
        the :func:`fallback` was applied), the CLF slack [m^2/s^3], the barrier's and the
        guard's values, the :data:`LABELS` code of the binding row, and the barrier row's
        relaxation [unit of h per s] (0 unless ``soft_barrier``).
    """
    relaxation = 0.0
    if spec.soft_barrier:
        r, relaxation = relax(r, spec)
    a_star = unconstrained(r, spec, m)
    lo, hi, lo_code, hi_code, rows_ok = interval(r, spec)
    feasible = lo <= hi and rows_ok
    if feasible:
        a, code = _clamp(a_star, r[0], lo, hi, lo_code, hi_code)
    else:
        a, code = fallback(r, spec, a_star)
    slack = max(0.0, r[9] * a + r[10]) if spec.use_clf else 0.0
    a = min(max(a, r[1]), r[2])
    u = u_ref if a == r[0] else a * m.M
    return u, feasible, slack, r[11], r[12], code, relaxation


@njit(cache=True)
def solve_rows_array(r, spec, m, u_ref):
    """:func:`solve_rows` of the rows held in the float64 array ``r`` (the fields of
    :data:`ROW_FIELDS`, in order): the leanest call from Python, whose array argument
    costs less to pass than a tuple of 13 floats."""
    rows = (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11], r[12])
    return solve_rows(rows, spec, m, u_ref)


@njit(cache=True)
def problem_rows(r, spec, m, out, i) -> None:
    """The rows ``r`` (:func:`relax`-ed with ``spec.soft_barrier``) into ``out[:13, i]``,
    then ``a*`` of :func:`unconstrained` and ``lo, hi, lo_code, hi_code, rows_ok`` of
    :func:`interval` into ``out[13:19, i]``: the problem the numeric backends receive."""
    if spec.soft_barrier:
        r = relax(r, spec)[0]
    for j in range(len(ROW_FIELDS)):
        out[j, i] = r[j]
    lo, hi, lo_code, hi_code, rows_ok = interval(r, spec)
    out[13, i] = unconstrained(r, spec, m)
    out[14, i] = lo
    out[15, i] = hi
    out[16, i] = lo_code
    out[17, i] = hi_code
    out[18, i] = rows_ok


class Kernels(NamedTuple):
    """The compiled paths of one (barrier, guard) pair; every call takes
    ``(kb, kg, spec, m, ...)``: the barrier's and the guard's option vectors, the
    :class:`Spec` and the :class:`~ncbf_gym.core.model.Model`.

    Attributes:
        solve: ``solve(kb, kg, spec, m, v, z, v_lead, u_ref)`` -> :func:`solve_rows`'s
            tuple, for one state of floats.
        solve_many: ``solve_many(kb, kg, spec, m, v, z, v_lead, u_ref, out_f, out_code)``
            over flat arrays, one thread: ``out_f`` (``(6, n)``) gets ``u, feasible,
            slack, barrier, guard, relaxation`` by row, ``out_code`` (``n`` int64) the
            codes.
        solve_many_threads: The same on numba's threads.
        rows_many: ``rows_many(kb, kg, spec, m, v, z, v_lead, u_ref, out)``: the
            :func:`problem_rows` of each state into ``out`` (``(19, n)``).
    """

    solve: Any
    solve_many: Any
    solve_many_threads: Any
    rows_many: Any


_VACUOUS = (0.0, 0.0, 0.0)
"""A barrier row ``0 a + 0 >= 0`` that every input meets (``h = 0``)."""


@functools.cache
def kernels(barrier_lie: Any, guard_lie: Any, barrier_holds: Any = None) -> Kernels:
    """The compiled paths of the barrier and guard whose ``lie`` functions are given.

    Every formula is in the cached kernels above and in the two ``lie`` functions; these
    are the thin loops that call them, specialised to the pair (numba's cache cannot
    keep functions that take other compiled functions as arguments, so they are compiled
    once per process and pair, in a fraction of a second).

    With the barrier's ``holds`` (:class:`~ncbf_gym.core.barriers.base.Barrier`), ``solve``
    first solves the QP without the barrier row and keeps that solution where the row
    holds at it and bounds the input from above; only elsewhere is the row (``lie``)
    computed. Where the row holds at the solution without it, that solution is also the
    solution with it (docs/design.md, "The row computed only where it can bind").
    """

    @njit(inline="always")
    def with_row(kb, kg, spec, m, v, z, v_lead, u_ref, grd):
        bar = barrier_lie(v, z, v_lead, m, kb)
        return solve_rows(rows(spec, m, v, z, v_lead, u_ref, bar, grd), spec, m, u_ref)

    if barrier_holds is None:

        @njit(inline="always")
        def solve(kb, kg, spec, m, v, z, v_lead, u_ref):
            grd = guard_lie(v, z, v_lead, m, kg)
            return with_row(kb, kg, spec, m, v, z, v_lead, u_ref, grd)

    else:

        @njit(inline="always")
        def solve(kb, kg, spec, m, v, z, v_lead, u_ref):
            grd = guard_lie(v, z, v_lead, m, kg)
            free = solve_rows(rows(spec, m, v, z, v_lead, u_ref, _VACUOUS, grd), spec, m, u_ref)
            if free[1]:
                h, ok = barrier_holds(v, z, v_lead, m, kb, free[0])
                if ok:
                    return free[0], free[1], free[2], h, free[4], free[5], free[6]
            return with_row(kb, kg, spec, m, v, z, v_lead, u_ref, grd)

    @njit(inline="always")
    def solve_into(kb, kg, spec, m, v, z, v_lead, u_ref, out_f, out_code, i):
        res = solve(kb, kg, spec, m, v[i], z[i], v_lead[i], u_ref[i])
        out_f[0, i], out_f[1, i], out_f[2, i], out_f[3, i], out_f[4, i] = res[:5]
        out_code[i] = res[5]
        out_f[5, i] = res[6]

    @njit
    def solve_many(kb, kg, spec, m, v, z, v_lead, u_ref, out_f, out_code):
        for i in range(v.size):
            solve_into(kb, kg, spec, m, v, z, v_lead, u_ref, out_f, out_code, i)

    @njit(parallel=True)
    def solve_many_threads(kb, kg, spec, m, v, z, v_lead, u_ref, out_f, out_code):
        for i in prange(v.size):
            solve_into(kb, kg, spec, m, v, z, v_lead, u_ref, out_f, out_code, i)

    @njit
    def rows_many(kb, kg, spec, m, v, z, v_lead, u_ref, out):
        for i in range(v.size):
            bar = barrier_lie(v[i], z[i], v_lead[i], m, kb)
            grd = guard_lie(v[i], z[i], v_lead[i], m, kg)
            r = rows(spec, m, v[i], z[i], v_lead[i], u_ref[i], bar, grd)
            problem_rows(r, spec, m, out, i)

    return Kernels(solve, solve_many, solve_many_threads, rows_many)
