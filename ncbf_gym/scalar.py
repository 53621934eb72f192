"""The lean paths of the analytic filter: one state in plain floats, or a batch.

:func:`ncbf_gym.barriers` + :func:`ncbf_gym.qp.assemble` + :func:`ncbf_gym.qp.solve_analytic`
are the reference: general, and shared with the numeric backends that they check. They
pay for that generality (row objects, stacked intervals, string labels at every stage).
The filter's hot paths do the same arithmetic leaner:

* :func:`make_solver` -- one state in plain Python floats: a filter in front of one environment
  certifies one state per step, and numpy's per-call overhead on 1-element arrays costs
  far more than the few dozen flops of the exact solution;
* :func:`solve_batch` -- a batch, with the bounds narrowed in place and the binding row
  kept as a small integer code until the end.

Both use the same operations in the same order as the reference, so their results equal
it bit for bit (``tests/test_scalar.py``). The NCBF's ``exp`` is numpy's in both:
``math.exp`` differs from it by one ulp on about 5% of arguments.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import NamedTuple

import numpy as np

from ncbf_gym.params import ACCParams

__all__ = [
    "ScalarConfig",
    "ScalarSolution",
    "BatchSolution",
    "make_solver",
    "solve_batch",
    "stack",
]

_INF = math.inf


class ScalarConfig(NamedTuple):
    """What :func:`solve` needs of a :class:`~ncbf_gym.filter.SafetyFilter`.

    Attributes:
        barrier: ``"ncbf"``, ``"hocbf"``, ``"headway"`` or ``"none"``.
        guard: Whether the braking-guard row is on.
        clf: Whether the CLF row is on.
        barrier_gain: Class-K gain of the barrier row [1/s].
        guard_gain: Class-K gain of the guard row [1/s].
        hocbf_p1: HOCBF gain ``p1`` [1/s].
        headway_time: Headway time ``T_h`` [s].
        params: Model parameters.
    """

    barrier: str
    guard: bool
    clf: bool
    barrier_gain: float
    guard_gain: float
    hocbf_p1: float
    headway_time: float
    params: ACCParams


ScalarSolution = tuple[float, bool, float, float, float, str]
"""One certified input, ``(u, feasible, slack, barrier, guard, active)``: those fields of
:class:`~ncbf_gym.filter.FilterResult`, as a plain tuple (a ``NamedTuple`` would cost
the solver a fifth of its time to build)."""


def _interval(lo, hi, lo_lab, hi_lab, rows):
    """Narrow ``[lo, hi]`` by the rows ``c a + b >= 0``; the first row that sets a bound
    keeps its label on ties (``numpy.argmax`` semantics)."""
    for label, c, b in rows:
        if c > 0.0:
            bound = -b / c
            if bound > lo:
                lo, lo_lab = bound, label
        elif c < 0.0:
            bound = -b / c
            if bound < hi:
                hi, hi_lab = bound, label
    return lo, hi, lo_lab, hi_lab


def _clamp(a_star: float, a_ref: float, lo: float, hi: float, lo_lab: str, hi_lab: str):
    a = min(max(a_star, lo), hi)
    if a_star < lo:
        return a, lo_lab
    if a_star > hi:
        return a, hi_lab
    return a, ("clf" if a_star != a_ref else "none")


def _infeasible(rows, a_star, a_ref, in_lo, in_hi):
    """The fallback of an empty feasible interval (:func:`ncbf_gym.qp.solve_analytic`):
    the input limits and the safety rows alone, else the rows' closest bound, clipped."""
    lo2, hi2, lo2_lab, hi2_lab = _interval(in_lo, in_hi, "input", "input", rows)
    if lo2 <= hi2:
        return _clamp(a_star, a_ref, lo2, hi2, lo2_lab, hi2_lab)
    lo3, hi3, _, _ = _interval(-_INF, _INF, "none", "none", rows)
    target = (hi3 if hi3 < in_lo else lo3) if lo3 <= hi3 else hi3
    return min(max(target, in_lo), in_hi), "input"


def make_solver(cfg: ScalarConfig) -> Callable[[float, float, float, float], ScalarSolution]:
    """The scalar solver of ``cfg``: ``solve(v, z, vl, u_ref) -> ScalarSolution``.

    It certifies one reference input ``u_ref`` [N] at the state ``(v, z, vl)``
    [m/s, m, m/s]; the arguments must be finite floats with ``v, vl >= 0`` (the caller
    checks). The result and the fallback of an infeasible QP are those of
    :func:`ncbf_gym.qp.solve_analytic`. The parameters are bound once, as closure
    constants, and the two safety rows (barrier, guard) are narrowed inline, so that a
    call is a few dozen float operations with no inner calls (the rare infeasible QP
    takes the general helpers).
    """
    p = cfg.params
    M, r0, r1, r2, a0 = p.M, p.r0, p.r1, p.r2, p.a0
    brake = p.cd * p.g  # [m/s^2] as barriers.py computes it
    two_brake = 2.0 * brake
    in_lo, in_hi = -p.cd * p.g, p.ca * p.g
    vmin, vmax, vT, chi3, pp = p.vmin, p.vmax, p.vT, p.chi3, p.p
    d1, d2 = p.d
    r_off, margin = p.r, p.Delta
    hocbf_lg = -1.0 / p.M
    p1, t_h = cfg.hocbf_p1, cfg.headway_time
    k_barrier, k_guard = cfg.barrier_gain, cfg.guard_gain
    kind = cfg.barrier
    ncbf, hocbf, headway = kind == "ncbf", kind == "hocbf", kind == "headway"
    use_barrier, use_guard, use_clf = kind != "none", cfg.guard, cfg.clf
    exp, sqrt = np.exp, math.sqrt

    def solve(v: float, z: float, vl: float, u_ref: float) -> ScalarSolution:
        fr = (r0 if v > 0.0 else (-r0 if v < 0.0 else 0.0)) + r1 * v + r2 * v * v
        fv = -fr / M
        fz = vl - v
        # The barrier row c1 a + b1 >= 0, as ncbf_gym.barriers and the reference compute it.
        if ncbf:
            theta = z - a0
            vd, zd = v + d1, z + d2
            norm = sqrt(vd * vd + zd * zd)
            den = norm + r_off
            den2 = den * den
            e = float(exp(theta / den - margin))
            d_dz = e * (den - theta * zd / norm) / den2
            d_dv = -e * theta * vd / (norm * den2)
            barrier = e - 1.0
            c1, b1 = d_dv / M * M, d_dv * fv + d_dz * fz + k_barrier * barrier
        elif hocbf:
            barrier = (vl - v) + p1 * (z - a0)
            c1, b1 = hocbf_lg * M, -fv + p1 * fz + k_barrier * barrier
        elif headway:
            dv = vl - v
            barrier = z - t_h * v - dv * dv / two_brake
            dh = -t_h + dv / brake
            c1, b1 = dh / M * M, dh * fv + fz + k_barrier * barrier
        else:
            barrier = z - a0
        if v > vl:
            guard = z - a0 - (v * v - vl * vl) / two_brake
            dh_dv = -v / brake
            g_lf = dh_dv * fv + fz - vl / brake * brake
        else:
            guard = z - a0 - 0.0 / two_brake
            dh_dv = 0.0
            g_lf = dh_dv * fv + fz - 0.0 * brake

        a_ref = u_ref / M
        fr_a = fr / M
        sp_lo, sp_hi = fr_a - (v - vmin), fr_a + (vmax - v)
        if use_clf:
            err = v - vT
            w = 2.0 * err / M * M
            e_clf = 2.0 * err * (-fr / M) + chi3 * (err * err)
            pw = pp * w
            a_star = (a_ref - pw * e_clf) / (1.0 + pw * w) if w * a_ref + e_clf > 0 else a_ref
        else:
            a_star = a_ref

        # Input and speed rows first, then the safety rows (the batched order of labels);
        # the first row that sets a bound keeps its label on ties (numpy.argmax semantics).
        lo, lo_lab = (sp_lo, "speed") if sp_lo > in_lo else (in_lo, "input")
        hi, hi_lab = (sp_hi, "speed") if sp_hi < in_hi else (in_hi, "input")
        const_ok = True
        if use_barrier:
            if c1 > 0.0:
                bound = -b1 / c1
                if bound > lo:
                    lo, lo_lab = bound, "barrier"
            elif c1 < 0.0:
                bound = -b1 / c1
                if bound < hi:
                    hi, hi_lab = bound, "barrier"
            elif b1 < 0.0:
                const_ok = False
        if use_guard:
            c2, b2 = dh_dv / M * M, g_lf + k_guard * guard
            if c2 > 0.0:
                bound = -b2 / c2
                if bound > lo:
                    lo, lo_lab = bound, "guard"
            elif c2 < 0.0:
                bound = -b2 / c2
                if bound < hi:
                    hi, hi_lab = bound, "guard"
            elif b2 < 0.0:
                const_ok = False
        feasible = lo <= hi and const_ok
        if feasible:
            if a_star < lo:
                a, active = lo, lo_lab
            elif a_star > hi:
                a, active = hi, hi_lab
            else:
                a, active = a_star, ("clf" if a_star != a_ref else "none")
        else:
            rows = []
            if use_barrier:
                rows.append(("barrier", c1, b1))
            if use_guard:
                rows.append(("guard", c2, b2))
            a, active = _infeasible(rows, a_star, a_ref, in_lo, in_hi)
        slack = max(0.0, w * a + e_clf) if use_clf else 0.0
        if a < in_lo:  # min(max(a, in_lo), in_hi), without the calls
            a = in_lo
        elif a > in_hi:
            a = in_hi
        u = u_ref if a == a_ref else a * M
        return u, feasible, slack, barrier, guard, active

    return solve


# ---------------------------------------------------------------------- batched
_LABELS = np.array(["none", "input", "speed", "barrier", "guard", "clf"], dtype=object)
_NONE, _INPUT, _SPEED, _BARRIER, _GUARD, _CLF = range(6)
STATUS = np.array(["infeasible", "optimal"], dtype=object)
"""``STATUS[feasible * 1]``: the analytic status of each state (object array)."""


class BatchSolution(NamedTuple):
    """Certified inputs of a batch: the array fields of :class:`~ncbf_gym.filter.FilterResult`."""

    u: np.ndarray
    feasible: np.ndarray
    slack: np.ndarray
    barrier: np.ndarray
    guard: np.ndarray
    active: np.ndarray
    status: np.ndarray


def stack(solutions: Iterable[ScalarSolution], shape: tuple[int, ...]) -> BatchSolution:
    """The scalar solver's results for the states of a batch of ``shape`` (one or more
    states, in C order), as one :class:`BatchSolution`."""
    u, feasible, slack, barrier, guard, active = zip(*solutions, strict=True)
    cols = [
        np.array(u),
        np.array(feasible),
        np.array(slack),
        np.array(barrier),
        np.array(guard),
        np.array(active, dtype=object),
    ]
    if len(shape) != 1:
        cols = [c.reshape(shape) for c in cols]
    return BatchSolution(*cols, STATUS[cols[1] * 1])


def _narrow(lo, hi, lo_code, hi_code, rows):
    """:func:`_interval` on arrays: ties keep the earlier row (``numpy.argmax`` semantics)."""
    for code, c, b in rows:
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -b / c
        up = (c > 0.0) & (bound > lo)
        down = (c < 0.0) & (bound < hi)
        lo, lo_code = np.where(up, bound, lo), np.where(up, code, lo_code)
        hi, hi_code = np.where(down, bound, hi), np.where(down, code, hi_code)
    return lo, hi, lo_code, hi_code


def _clamp_batch(a_star, a_ref, lo, hi, lo_code, hi_code):
    a = np.minimum(np.maximum(a_star, lo), hi)
    code = np.where(a_star != a_ref, _CLF, _NONE)
    code = np.where(a_star > hi, hi_code, code)
    return a, np.where(a_star < lo, lo_code, code)


def solve_batch(
    cfg: ScalarConfig, v: np.ndarray, z: np.ndarray, vl: np.ndarray, u_ref: np.ndarray
) -> BatchSolution:
    """Certify a batch of reference inputs ``u_ref`` [N] at the states ``(v, z, vl)``.

    The arguments must be float64 arrays of one shape, finite, with ``v, vl >= 0`` (the
    caller checks). The results are those of :func:`ncbf_gym.qp.solve_analytic`.
    """
    p = cfg.params
    M = p.M
    fr = p.r0 * np.sign(v) + p.r1 * v + p.r2 * v * v
    fv = -fr / M
    fz = vl - v
    rows = []
    barrier = None
    if cfg.barrier == "ncbf":
        d1, d2 = p.d
        theta = z - p.a0
        vd, zd = v + d1, z + d2
        norm = np.sqrt(vd * vd + zd * zd)
        den = norm + p.r
        den2 = den * den
        e = np.exp(theta / den - p.Delta)
        d_dz = e * (den - theta * zd / norm) / den2
        d_dv = -e * theta * vd / (norm * den2)
        barrier = e - 1.0
        lf, lg = d_dv * fv + d_dz * fz, d_dv / M
    elif cfg.barrier == "hocbf":
        barrier = (vl - v) + cfg.hocbf_p1 * (z - p.a0)
        lf, lg = -fv + cfg.hocbf_p1 * fz, np.full(v.shape, -1.0 / p.M)
    elif cfg.barrier == "headway":
        brake = p.cd * p.g
        dv = vl - v
        barrier = z - cfg.headway_time * v - dv * dv / (2.0 * brake)
        dh_dv = -cfg.headway_time + dv / brake
        lf, lg = dh_dv * fv + fz, dh_dv / p.M
    if barrier is not None:
        rows.append((_BARRIER, lg * M, lf + cfg.barrier_gain * barrier))
    brake = p.cd * p.g
    closing = v > vl
    guard = z - p.a0 - np.where(closing, v * v - vl * vl, 0.0) / (2.0 * brake)
    if cfg.guard:
        dh_dv = np.where(closing, -v / brake, 0.0)
        dh_dvl = np.where(closing, vl / brake, 0.0)
        g_lf = dh_dv * fv + fz - dh_dvl * brake
        rows.append((_GUARD, dh_dv / M * M, g_lf + cfg.guard_gain * guard))
    const_ok = np.ones(v.shape, dtype=bool)
    for _, c, b in rows:
        const_ok &= (c != 0.0) | (b >= 0.0)

    a_ref = u_ref / M
    in_lo, in_hi = -p.cd * p.g, p.ca * p.g
    fr_a = fr / M
    sp_lo, sp_hi = fr_a - (v - p.vmin), fr_a + (p.vmax - v)
    if cfg.clf:
        err = v - p.vT
        w = 2.0 * err / M * M
        e_clf = 2.0 * err * (-fr / M) + p.chi3 * (err * err)
        pw = p.p * w
        a_star = np.where(w * a_ref + e_clf > 0, (a_ref - pw * e_clf) / (1.0 + pw * w), a_ref)
    else:
        a_star = a_ref

    above = sp_lo > in_lo
    below = sp_hi < in_hi
    lo, lo_code = np.where(above, sp_lo, in_lo), np.where(above, _SPEED, _INPUT)
    hi, hi_code = np.where(below, sp_hi, in_hi), np.where(below, _SPEED, _INPUT)
    lo, hi, lo_code, hi_code = _narrow(lo, hi, lo_code, hi_code, rows)
    feasible = (lo <= hi) & const_ok
    a, code = _clamp_batch(a_star, a_ref, lo, hi, lo_code, hi_code)
    if not feasible.all():
        # The fallback, on the infeasible states only (elementwise: the same numbers).
        bad = ~feasible  # a mask: any batch shape
        sub = [(row_code, c[bad], b[bad]) for row_code, c, b in rows]
        a_star_bad, a_ref_bad = a_star[bad], a_ref[bad]
        m = a_ref_bad.size
        full = np.full(m, in_lo), np.full(m, in_hi)
        lo2, hi2, lo2_code, hi2_code = _narrow(*full, _INPUT, _INPUT, sub)
        a2, code2 = _clamp_batch(a_star_bad, a_ref_bad, lo2, hi2, lo2_code, hi2_code)
        ok2 = lo2 <= hi2
        inf = np.full(m, _INF)
        lo3, hi3, _, _ = _narrow(-inf, inf, _NONE, _NONE, sub)
        target = np.where(lo3 <= hi3, np.where(hi3 < in_lo, hi3, lo3), hi3)
        a3 = np.minimum(np.maximum(target, in_lo), in_hi)
        a[bad] = np.where(ok2, a2, a3)
        code[bad] = np.where(ok2, code2, _INPUT)
    slack = np.maximum(0.0, w * a + e_clf) if cfg.clf else np.zeros(v.shape)
    a = np.minimum(np.maximum(a, in_lo), in_hi)
    u = np.where(a == a_ref, u_ref, a * M)
    if barrier is None:
        barrier = z - p.a0
    return BatchSolution(u, feasible, slack, barrier, guard, _LABELS[code], STATUS[feasible * 1])
