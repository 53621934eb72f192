"""The paper's NCBF row evaluated at the end of the sample: ``"ncbf_implicit"``.

The paper's row (eq. 36) asks ``G(x, u) = Lf Theta(x) + Lg Theta(x) u + K Theta(x) >= 0``
at the state ``x`` where the input is chosen, and the input is then held for ``dt``.
Near rest behind a slow or stopped lead that explicit evaluation is unstable: ``Theta``
depends on the speed only through ``||x + d||``, so ``Lg Theta`` is tiny there while the
drift term ``dTheta/dz (v_lead - v)`` is not, and the largest admissible acceleration
falls by ``lambda = (dTheta/dz) / |dTheta/dv|`` [1/s] per m/s of speed. The sampled
closed loop of the binding row is ``v' = v + dt a_max(v)``, whose slope ``1 - lambda dt``
is ``-13.4`` at ``(v, z) = (0.39 m/s, 11.7 m)`` (``lambda dt = 14.4``; unstable wherever
``lambda dt > 2``): the input alternates
between full throttle at rest and full braking a period later (docs/design.md, "The
implicit NCBF row", with the numbers).

This barrier asks the same row at the state the held input reaches at the end of the
period, ``G(x1(u), u) >= 0`` with ``x1(u) = (v1, z + v_lead dt - d)`` from the exact
zero-order-hold flow (:func:`ncbf_gym.core.model.period`; the lead is held at its
current speed for the prediction: ``Theta`` does not see the lead's acceleration). The
binding loop's slope is then ``1 / (1 + lambda dt)`` in ``(0, 1)``: it settles without
overshoot, as backward Euler does on a stiff equation where forward Euler oscillates.

For ``z > a0``, ``G(x1(u), u)`` decreases with ``u`` (a larger input gives a faster,
closer ego, and ``Lg Theta < 0``; sampled over the state box it rises by at most 1e-4
1/s, over input ranges where it keeps one sign), so the row is the bound
``a <= a_imp = u*/M``, ``u*`` the largest input of ``[-cd M g, ca M g]`` where it holds,
found by the Illinois (modified regula falsi) method to 1e-9 m/s^2. ``lie`` returns it as
the affine row ``a_imp - a >= 0`` (``Lf = a_imp`` [m/s^2], ``Lg = -1/M``, gain 0), with
``Theta(x)`` as the barrier value. Where the row fails even at full braking, ``a_imp`` is
extrapolated below ``-cd g`` along the secant of ``G`` over the input range (no lower
than :data:`~ncbf_gym.core.barriers.sampled.FLOOR`), so the strict-priority QP relaxes
it and reports by how much [m/s^2]. Below ``a0`` (``z <= a0``) the paper's row bounds
``u`` from below (``Lg Theta >= 0``: ``Theta`` rises with the speed there) and is kept
as published, explicit (states outside the guard's safe set). The row is soft in the
default filter: nothing in the safety argument rests on it (the sampled guard is the
hard part).

Option vector ``k = (K, dt)``; no user options.
"""

from __future__ import annotations

import math

from numba import njit

from ncbf_gym.core.barriers import ncbf
from ncbf_gym.core.barriers.base import Barrier, register
from ncbf_gym.core.barriers.sampled import FLOOR
from ncbf_gym.core.model import period, resistance

__all__ = ["NCBF_IMPLICIT", "row_at_next", "max_accel", "lie", "surely_holds", "holds"]

_TOL = 1e-9
"""Bracket width [m/s^2] at which the root of the row is accepted."""
_MAX_ITER = 100


@njit(cache=True)
def row_at_next(u, v, z, v_lead, m, gain, dt):
    """``G(x1(u), u)`` [1/s]: the paper's row at the state reached by holding ``u`` [N]
    for ``dt`` [s] from ``(v, z)`` [m/s, m] behind a lead held at ``v_lead`` [m/s]."""
    v1, dist = period(v, u, dt, m)
    z1 = z + v_lead * dt - dist
    big_theta, lf, lg = ncbf.lie(v1, z1, v_lead, m, 0.0)
    return lf + lg * u + gain * big_theta


@njit(cache=True)
def max_accel(v, z, v_lead, m, gain, dt):
    """The bound ``a_imp`` [m/s^2] of the implicit row (see the module docstring)."""
    u_lo = -m.brake * m.M
    u_hi = m.ca * m.g * m.M
    g_hi = row_at_next(u_hi, v, z, v_lead, m, gain, dt)
    if g_hi >= 0.0:
        return u_hi / m.M
    g_lo = row_at_next(u_lo, v, z, v_lead, m, gain, dt)
    if g_lo < 0.0:
        slope = (g_hi - g_lo) / (u_hi - u_lo)
        if slope >= 0.0:
            return FLOOR
        return max((u_lo - g_lo / slope) / m.M, FLOOR)
    # Illinois: keep g(lo) >= 0 > g(hi), halve the stale end's value after a repeat.
    lo, hi = u_lo, u_hi
    side = 0
    for _ in range(_MAX_ITER):
        if (hi - lo) <= _TOL * m.M:
            break
        mid = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        if not (lo < mid < hi):
            mid = 0.5 * (lo + hi)
        g_mid = row_at_next(mid, v, z, v_lead, m, gain, dt)
        if g_mid >= 0.0:
            lo, g_lo = mid, g_mid
            if side == 1:
                g_hi *= 0.5
            side = 1
        else:
            hi, g_hi = mid, g_mid
            if side == -1:
                g_lo *= 0.5
            side = -1
    return lo / m.M


@njit(cache=True)
def lie(v, z, v_lead, m, k):
    """``(Theta [-], b, Lg)`` of the row ``b + Lg u >= 0``; ``k = (K, dt)``.

    For ``z > a0``: ``b = a_imp`` [m/s^2], ``Lg = -1/M`` [1/kg] (the implicit row). For
    ``z <= a0``, where the paper's row bounds ``u`` from below (``Lg Theta >= 0``), the
    paper's explicit row ``b = Lf Theta + K Theta`` [1/s], ``Lg = Lg Theta`` [1/(N s)].
    """
    big_theta, lf, lg = ncbf.lie(v, z, v_lead, m, 0.0)
    if z - m.a0 <= 0.0:
        return big_theta, lf + k[0] * big_theta, lg
    return big_theta, max_accel(v, z, v_lead, m, k[0], k[1]), -1.0 / m.M


_SURE = 1e-6
"""Relative margin [-] of :func:`surely_holds`: it asks ``e^phi_min (K - Q) (1 - _SURE)
>= K``, so that the true ``G`` exceeds ``_SURE e1 (K - Q)``, far above the rounding of
the flow and of ``G`` (about 1e-13 ``e1 K``)."""
_Q_MAX = 1.0 - 1e-3
""":func:`surely_holds` asks ``Q <= _Q_MAX K``: with the margin above, ``G`` then exceeds
1e-9 ``e1 K``."""


@njit(cache=True)
def surely_holds(v, z, v_lead, m, gain, dt, u):
    """A sufficient condition for ``G(x1(u), u) >= 0`` that needs no flow: bounds of the
    next state from the speed equation's monotonicity, and of the row over them
    (docs/design.md, "The row without the flow").

    With ``a(v) = (u - Fr(v))/M`` the speed over the period lies in ``[v, v + dt a(v)]``
    when accelerating, ``[max(0, v + dt a(v)), v]`` when braking, the next gap in
    ``[z + v_lead dt - dt vhi, z + v_lead dt - dt vlo]``. Over that box, with ``z >= a0``
    there and ``d1, d2, r, r0, r1, r2 >= 0``: ``phi = ln(Theta + 1)`` is smallest at
    ``(vhi, zlo)``, and ``grad phi . x' >= -Q``, ``Q = (c1 closing + c2 accel) / D_min``
    (the largest closing speed ``v1 - v_lead`` and acceleration ``a1``, ``c1, c2 <= 1``
    bounds of ``D dphi/dz`` and ``D |dphi/dv|``); ``G = e1 (grad phi . x' + K) - K >=
    e^phi_min (K - Q) - K``.

    Returns:
        True only where that lower bound is positive by the margins :data:`_SURE` and
        :data:`_Q_MAX` (then the exact ``G`` is positive); False where it cannot tell.
    """
    if min(m.d1, m.d2, m.r, m.r0, m.r1, m.r2, v) < 0.0 or gain <= 0.0:
        return False
    a = (u - resistance(v, m)) / m.M
    if a >= 0.0:
        v_lo, v_hi = v, v + dt * a
    else:
        v_lo, v_hi = max(0.0, v + dt * a), v
    z_lo = z + (v_lead - v_hi) * dt
    if z_lo - m.a0 < 0.0:
        return False
    # The largest closing speed and acceleration over the box: Fr(v1) >= Fr(v_lo) for
    # v_lo > 0 (Fr is nondecreasing), >= Fr(0) = 0 else.
    closing = max(0.0, v_hi - v_lead)
    accel = max(0.0, u - (resistance(v_lo, m) if v_lo > 0.0 else 0.0)) / m.M
    z_hi = z + (v_lead - v_lo) * dt
    zd_lo = z_lo + m.d2
    n_min = math.sqrt((v_lo + m.d1) ** 2 + zd_lo * zd_lo)
    n_max = math.sqrt((v_hi + m.d1) ** 2 + (z_hi + m.d2) ** 2)
    if not n_min > 0.0:  # only with a0 = d1 = d2 = 0 at rest
        return False
    d_min = n_min + m.r
    # D dphi/dz = (D - theta zd/N)/D and D |dphi/dv| = theta vd/(N D): each at most 1, and
    # at most its numerator's largest over its denominator's smallest on the box.
    c1 = min(1.0, (n_max + m.r - (z_lo - m.a0) * zd_lo / n_max) / d_min)
    c2 = min(1.0, (z_hi - m.a0) * (v_hi + m.d1) / (n_min * d_min))
    q = (c1 * closing + c2 * accel) / d_min
    if q > _Q_MAX * gain:
        return False
    phi_min = (z_lo - m.a0) / (math.sqrt((v_hi + m.d1) ** 2 + zd_lo * zd_lo) + m.r) - m.Delta
    return math.exp(phi_min) * (gain - q) * (1.0 - _SURE) >= gain


@njit(cache=True)
def holds(v, z, v_lead, m, k, u):
    """``(Theta [-], ok)``: ``ok`` when the row bounds the input from above here (``z >
    a0``) and holds at the input ``u`` [N], ``G(x1(u), u) >= 0``: then every QP solution
    at or below ``u`` meets it, and the bound ``a_imp`` is not needed (one evaluation of
    ``G`` instead of the root's five to twenty, and none where :func:`surely_holds`)."""
    big_theta = ncbf.gradient(v, z, m)[0]
    if z - m.a0 <= 0.0:
        return big_theta, False
    if surely_holds(v, z, v_lead, m, k[0], k[1], u):
        return big_theta, True
    return big_theta, row_at_next(u, v, z, v_lead, m, k[0], k[1]) >= 0.0


NCBF_IMPLICIT = register(
    Barrier(
        name="ncbf_implicit",
        lie=lie,
        options={},
        pack=lambda params, opts: (params.K, params.dt),
        gain=lambda params, opts: 0.0,
        doc="the paper's NCBF row, held at the end of the sample (stable near rest)",
        holds=holds,
    )
)
"""The implicit NCBF row, registered as ``"ncbf_implicit"`` (the default filter's barrier)."""
