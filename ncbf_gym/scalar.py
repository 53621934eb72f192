"""The lean scalar path of the analytic filter: one state, plain Python floats.

A safety filter in front of one environment certifies one state per step; numpy's
per-call overhead on 1-element arrays costs far more than the few dozen flops of the
exact solution. :func:`solve` does what :func:`ncbf_gym.barriers` +
:func:`ncbf_gym.qp.assemble` + :func:`ncbf_gym.qp.solve_analytic` do for a batch, with the
same operations in the same order, so that its results equal the batched path's bit for
bit (``tests/test_scalar.py``). The NCBF's ``exp`` is numpy's here too: ``math.exp``
differs from it by one ulp on about 5% of arguments.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ncbf_gym.params import ACCParams

__all__ = ["ScalarConfig", "ScalarSolution", "solve"]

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


class ScalarSolution(NamedTuple):
    """One certified input: the fields of :class:`~ncbf_gym.filter.FilterResult`."""

    u: float
    feasible: bool
    slack: float
    barrier: float
    guard: float
    active: str


def _resistance(v: float, p: ACCParams) -> float:
    sign = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    return p.r0 * sign + p.r1 * v + p.r2 * v * v


def _barrier(cfg: ScalarConfig, v: float, z: float, vl: float, fv: float, fz: float):
    """``(h, Lf h, Lg h)`` of the chosen barrier, as :mod:`ncbf_gym.barriers` computes it."""
    p = cfg.params
    if cfg.barrier == "ncbf":
        d1, d2 = p.d
        theta = z - p.a0
        vd, zd = v + d1, z + d2
        norm = math.sqrt(vd * vd + zd * zd)
        den = norm + p.r
        den2 = den * den
        e = float(np.exp(theta / den - p.Delta))
        d_dz = e * (den - theta * zd / norm) / den2
        d_dv = -e * theta * vd / (norm * den2)
        return e - 1.0, d_dv * fv + d_dz * fz, d_dv / p.M
    if cfg.barrier == "hocbf":
        psi1 = (vl - v) + cfg.hocbf_p1 * (z - p.a0)
        return psi1, -fv + cfg.hocbf_p1 * fz, -1.0 / p.M
    if cfg.barrier == "headway":
        brake = p.cd * p.g
        dv = vl - v
        h = z - cfg.headway_time * v - dv * dv / (2.0 * brake)
        dh_dv = -cfg.headway_time + dv / brake
        return h, dh_dv * fv + fz, dh_dv / p.M
    return None


def _guard(v: float, z: float, vl: float, fv: float, fz: float, p: ACCParams):
    """``(h_b, Lf h_b, Lg h_b)`` of the robust braking guard (lead braking at ``cd g``)."""
    brake = p.cd * p.g
    closing = v > vl
    h = z - p.a0 - (v * v - vl * vl if closing else 0.0) / (2.0 * brake)
    dh_dv = -v / brake if closing else 0.0
    dh_dvl = vl / brake if closing else 0.0
    return h, dh_dv * fv + fz - dh_dvl * brake, dh_dv / p.M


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


def solve(cfg: ScalarConfig, v: float, z: float, vl: float, u_ref: float) -> ScalarSolution:
    """Certify one reference input ``u_ref`` [N] at the state ``(v, z, vl)`` [m/s, m, m/s].

    The arguments must be finite floats with ``v, vl >= 0`` (the caller checks). The result
    and the fallback of an infeasible QP are those of :func:`ncbf_gym.qp.solve_analytic`.
    """
    p = cfg.params
    M = p.M
    fr = _resistance(v, p)
    fv = -fr / M
    fz = vl - v
    rows = []
    lie = _barrier(cfg, v, z, vl, fv, fz)
    if lie is not None:
        rows.append(("barrier", lie[2] * M, lie[1] + cfg.barrier_gain * lie[0]))
    guard = _guard(v, z, vl, fv, fz, p)
    if cfg.guard:
        rows.append(("guard", guard[2] * M, guard[1] + cfg.guard_gain * guard[0]))
    const_ok = all(c != 0.0 or b >= 0.0 for _, c, b in rows)

    a_ref = u_ref / M
    in_lo, in_hi = -p.cd * p.g, p.ca * p.g
    fr_a = fr / M
    sp_lo, sp_hi = fr_a - (v - p.vmin), fr_a + (p.vmax - v)
    if cfg.clf:
        err = v - p.vT
        w = 2.0 * err / M * M
        e = 2.0 * err * (-fr / M) + p.chi3 * (err * err)
        pw = p.p * w
        a_star = (a_ref - pw * e) / (1.0 + pw * w) if w * a_ref + e > 0 else a_ref
    else:
        a_star = a_ref

    # Input and speed rows first, then the safety rows (the batched order of labels).
    lo, lo_lab = (sp_lo, "speed") if sp_lo > in_lo else (in_lo, "input")
    hi, hi_lab = (sp_hi, "speed") if sp_hi < in_hi else (in_hi, "input")
    lo, hi, lo_lab, hi_lab = _interval(lo, hi, lo_lab, hi_lab, rows)
    feasible = lo <= hi and const_ok
    if feasible:
        a, active = _clamp(a_star, a_ref, lo, hi, lo_lab, hi_lab)
    else:
        lo2, hi2, lo2_lab, hi2_lab = _interval(in_lo, in_hi, "input", "input", rows)
        if lo2 <= hi2:
            a, active = _clamp(a_star, a_ref, lo2, hi2, lo2_lab, hi2_lab)
        else:
            lo3, hi3, _, _ = _interval(-_INF, _INF, "none", "none", rows)
            target = (hi3 if hi3 < in_lo else lo3) if lo3 <= hi3 else hi3
            a, active = min(max(target, in_lo), in_hi), "input"
    slack = max(0.0, w * a + e) if cfg.clf else 0.0
    a = min(max(a, in_lo), in_hi)
    u = u_ref if a == a_ref else a * M
    barrier = lie[0] if lie is not None else z - p.a0
    return ScalarSolution(u, feasible, slack, barrier, guard[0], active)
