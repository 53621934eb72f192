"""The sampled-data braking guard: exact for a declared lead and the zero-order hold.

Declaration: the lead brakes at most at ``beta = lead_decel`` [m/s^2] (and cannot
reverse); the ego can brake at ``B = cd g`` (its input limit; resistance only adds).
The safe set is the braking-distance set of that declaration::

    h_b = z - a0 - L(v, v_lead) >= 0,
    L = max(0, v^2/(2B) - v_lead^2/(2 beta))   if v beta >= v_lead B (the lead stops first)
    L = max(0, v - v_lead)^2 / (2 (B - beta))   otherwise (the ego stops first, beta < B)

``L`` is the largest loss of gap when the ego brakes at ``B`` and the lead at ``beta``
until both stop (responsibility-sensitive-safety style).

The guard's row is ``a <= a_max(x)`` on the scaled input ``a = u/M``: ``a_max`` is the
largest acceleration such that holding it for one period ``dt`` and then braking at
``B`` keeps the gap ``>= a0`` at every instant, against the lead braking at ``beta``
from now on (the worst lead: it minimises the lead's position at every time at once).
The ego's true acceleration ``(u - Fr)/M`` never exceeds ``a``, so this bound is
conservative by the resistance alone. ``a = -B`` is admissible exactly on ``h_b >= 0``,
so with the input limits the row is feasible on the whole safe set and keeps ``h_b >= 0``
and ``z >= a0`` at every instant of the period (docs/design.md, "The sampled-data
guard", with the proof). ``a_max`` is in closed form: the interior part of the period is
one minimisation over time of ``2 (gap(t) - a0 - v t)/t^2``, the part after it the root
of a piecewise quadratic in the end speed.

Options: ``lead_decel`` [m/s^2] (default ``cd g``). The option vector is
``k = (beta, dt)``; the row is ``c = -1``, ``b = a_max`` (``lie`` returns ``Lg = -1/M``
and ``Lf = a_max`` with gain 0).
"""

from __future__ import annotations

import math

from numba import njit

from ncbf_gym.core.barriers.base import Barrier, register

__all__ = ["SAMPLED", "GAP_MARGIN", "FLOOR", "loss", "lie", "max_accel"]

_NEG = -math.inf
GAP_MARGIN = 1e-6
"""[m]: the bound keeps ``z >= a0 + GAP_MARGIN`` where it can, so that rounding (about
1e-14 m) never takes a state the guard has driven to its boundary out of ``h_b >= 0``;
on ``h_b >= 0`` it is never below ``-cd g`` (maximum braking is admissible there)."""
FLOOR = -1e3
"""Lower end of the reported ``a_max`` [m/s^2]: where not even a stop within the period
keeps ``z >= a0`` the bound is ``-inf``; any bound below ``-cd g`` is infeasible alike, and
the numeric backends need finite rows."""


@njit(cache=True)
def loss(v, w, big_b, beta):
    """``L(v, w)`` [m]: the largest gap loss while the ego (speed ``v``) brakes at ``big_b``
    and the lead (speed ``w``) at ``beta`` [m/s^2], both until they stop."""
    if v * beta >= w * big_b:
        return max(0.0, v * v / (2.0 * big_b) - w * w / (2.0 * beta))
    if v > w:
        return (v - w) * (v - w) / (2.0 * (big_b - beta))
    return 0.0


@njit(cache=True)
def _lead(w, beta, t):
    """Distance [m] and speed [m/s] of the lead after braking at ``beta`` for ``t``."""
    if w <= beta * t:
        return w * w / (2.0 * beta), 0.0
    return w * t - 0.5 * beta * t * t, w - beta * t


@njit(cache=True)
def _quad_root(q, half_dt, c):
    """``y >= 0`` with ``y^2/(2 q) + y half_dt = c`` (``c >= 0``, ``q > 0``)."""
    return 2.0 * c / (half_dt + math.sqrt(half_dt * half_dt + 2.0 * c / q))


@njit(cache=True)
def _end_speed(c, w, big_b, beta, dt):
    """The end speed ``s >= 0`` with ``s dt/2 + L(s, w) = c`` (``c >= 0``): ``L`` is 0 up to
    a knot, then quadratic; the pieces are found by the value at their knots."""
    h = 0.5 * dt
    if beta >= big_b:
        s0 = w * math.sqrt(big_b / beta)  # L = 0 below s0
        if c <= s0 * h:
            return c / h
        return _quad_root(big_b, h, c + w * w / (2.0 * beta))
    if c <= w * h:
        return c / h
    s1 = w * big_b / beta  # the lead stops first above s1
    if c <= s1 * h + (s1 - w) * (s1 - w) / (2.0 * (big_b - beta)):
        return w + _quad_root(big_b - beta, h, c - w * h)
    return _quad_root(big_b, h, c + w * w / (2.0 * beta))


@njit(cache=True)
def _bound_at(g, v, t):
    """Largest acceleration [m/s^2] held on ``[0, t]`` that leaves the gap ``>= a0`` at
    ``t``, when ``g`` [m] is the lead's distance plus ``z - a0``: ``2 (g - v t)/t^2``
    while the ego still moves at ``t``, ``-v^2/(2 g)`` when it must stop before."""
    if 2.0 * g >= v * t:
        return 2.0 * (g - v * t) / (t * t)
    if g > 0.0:
        return -v * v / (2.0 * g)
    return _NEG


@njit(cache=True)
def _interior(v, z, w, a0, beta, dt):
    """Largest acceleration with the gap ``>= a0`` at every ``t`` in ``(0, dt]``.

    It is the minimum over ``t`` of :func:`_bound_at`. While the lead moves that is
    ``2 g0/t^2 + 2 (w - v)/t - beta`` (``g0 = z - a0``), falling until
    ``t_m = 2 g0/(v - w)`` (where the speeds meet) and rising after; once the lead has
    stopped it falls until the ego must stop and is constant after. So the minimum is
    at ``t_m`` when it comes before the lead stops and before ``dt``, else at ``dt``.
    """
    g0 = z - a0
    if g0 < 0.0 or (g0 == 0.0 and v > w):
        return _NEG
    best = _bound_at(g0 + _lead(w, beta, dt)[0], v, dt)
    if v > w and 2.0 * g0 < (v - w) * min(w / beta, dt):
        best = min(best, -beta - (v - w) * (v - w) / (2.0 * g0))
    return best


@njit(cache=True)
def max_accel(v, z, w, m, beta, dt, a0):
    """``a_max`` [m/s^2] at speed ``v`` [m/s], gap ``z`` [m], lead speed ``w`` [m/s]: the
    largest acceleration that keeps the gap ``>= a0`` [m]; ``-inf`` where not even a stop
    within the period does."""
    big_b = m.brake
    d_l, w1 = _lead(w, beta, dt)
    c = z + d_l - 0.5 * v * dt - a0  # s dt/2 + L(s, w1) = c at the bound
    if c >= 0.0:
        after = (_end_speed(c, w1, big_b, beta, dt) - v) / dt
    elif c + 0.5 * v * dt > 0.0:  # only a stop inside the period: at rest, L(0, w1) = 0
        after = -v * v / (2.0 * (c + 0.5 * v * dt))
    else:
        after = _NEG
    return min(after, _interior(v, z, w, a0, beta, dt))


@njit(cache=True)
def lie(v, z, v_lead, m, k):
    """``(h_b [m], a_max [m/s^2], -1/M [1/kg])``: the guard's value and its row
    ``a_max - a >= 0`` (``a_max`` no lower than :data:`FLOOR`); ``k = (lead_decel, dt)``."""
    beta, dt = k[0], k[1]
    h = z - m.a0 - loss(v, v_lead, m.brake, beta)
    a_max = max_accel(v, z, v_lead, m, beta, dt, m.a0 + GAP_MARGIN)
    if h >= 0.0:
        a_max = max(a_max, -m.brake)
    return h, max(a_max, FLOOR), -1.0 / m.M


SAMPLED = register(
    Barrier(
        name="sampled",
        lie=lie,
        options={"lead_decel": None},
        pack=lambda params, opts: (
            params.cd * params.g if opts["lead_decel"] is None else opts["lead_decel"],
            params.dt,
        ),
        gain=lambda params, opts: 0.0,
        doc="sampled-data braking guard for a lead braking at most at lead_decel",
        always_feasible=True,
    ),
    guard=True,
)
"""The sampled-data braking guard, registered as the guard ``"sampled"`` (the default)."""
