"""The exact flow of the ego's speed equation with the input held (zero-order hold).

While the car moves, ``M v' = u - r0 - r1 v - r2 v^2`` is a Riccati equation with constant
coefficients, ``v' = a - 2 s0 v - k v^2`` with ``a = (u - r0)/M`` [m/s^2],
``s0 = r1/(2M)`` [1/s] and ``k = r2/M`` [1/m]. With ``v = y1/y2`` it becomes the linear
system ``y' = N y``, ``N = [[-s0, a], [k, s0]]``, whose matrix exponential is
``C I + S N`` (``N^2 = D I``, ``D = s0^2 + a k``; ``C = cosh(sqrt(D) t)``,
``S = sinh(sqrt(D) t)/sqrt(D)``, or ``cos``/``sin`` when ``D < 0``). Hence, exactly::

    v(t) = ((C - s0 S) v0 + a S) / y2(t),   y2(t) = C + s0 S + k v0 S,
    distance(t) = (ln y2(t) - s0 t) / k          (since k v = y2'/y2 - s0).

When ``u < r0`` the car stops, at ``t_s = atanh(sqrt(D)/R)/sqrt(D)`` (``atan`` when
``D < 0``, ``1/R`` when ``D = 0``), ``R = s0 - a/v0`` > 0, and stays at rest; a car at
rest pulls away when ``u > r0`` (docs/design.md, "One control period").

The distance is written so that no digits cancel: for ``D > 0`` the logarithm's argument
is ``1 + eps`` with ``eps`` proportional to ``k``; for ``D <= 0`` (braking harder than
``r1^2/(4 r2)`` N) the rounding error is about ``1e-16 / k`` m (1e-12 m with the paper's
values); ``r2 = 0`` has its own linear form.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["zoh_flow"]

_FEW = 0.05
"""Where ``sqrt(D) >= _FEW s0`` the Riccati solution is written with two ``expm1`` and one
``log1p`` (no digits cancel there); below it, near ``D = 0``, with ``cosh`` and ``sinh``."""


@njit(cache=True)
def _e1(y: float) -> float:
    """``(e^y - 1)/y``, 1 at 0."""
    return math.expm1(y) / y if y != 0.0 else 1.0


@njit(cache=True)
def _e2(y: float) -> float:
    """``(e^y - 1 - y)/y^2``, 1/2 at 0 (a series where the difference cancels)."""
    if abs(y) < 1e-3:
        return 0.5 + y * (1.0 / 6.0 + y * (1.0 / 24.0 + y / 120.0))
    return (math.expm1(y) - y) / (y * y)


@njit(cache=True)
def _linear(v0: float, a: float, b: float, t: float) -> tuple[float, float]:
    """``v' = a + b v`` (``r2 = 0``) from ``v0`` over ``t``, stopping at 0 when ``a < 0``."""
    if a < 0.0:
        x = b * v0 / a
        t_stop = -(v0 / a) * (math.log1p(x) / x if x != 0.0 else 1.0)
        if t_stop <= t:
            return 0.0, v0 * t_stop * _e1(b * t_stop) + a * t_stop * t_stop * _e2(b * t_stop)
    return v0 * math.exp(b * t) + a * t * _e1(b * t), v0 * t * _e1(b * t) + a * t * t * _e2(b * t)


@njit(cache=True)
def _riccati(v0: float, a: float, s0: float, k: float, t: float) -> tuple[float, float]:
    """``v' = a - 2 s0 v - k v^2`` (``k > 0``) from ``v0 >= 0`` over ``t`` [s], no stop."""
    d = s0 * s0 + a * k
    if d > 0.0:
        s = math.sqrt(d)
        ds = a * k / (s + s0)  # s - s0, without the cancellation
        e1 = math.expm1(ds * t)  # e^((s - s0) t) - 1
        e2 = math.expm1(-(s + s0) * t)  # e^(-(s + s0) t) - 1
        q = 0.5 * (e1 * (1.0 + s0 / s) + e2 * ds / s)
        if s >= _FEW * s0:
            # e^(-s0 t) C and e^(-s0 t) S from e1, e2 (the factor e^(-s0 t) cancels in v,
            # and dist needs only 1 + eps = e^(-s0 t) y2); e1 - e2 ~ 2 s t loses at most
            # (s + s0)/(2 s) <= (1 + 1/_FEW)/2 = 10.5 times the rounding of e1 and e2.
            half = 0.5 * (e1 - e2)
            c_e = 1.0 + 0.5 * (e1 + e2)
            s_e = half / s
            eps = q + s_e * k * v0
            return ((c_e - s0 * s_e) * v0 + a * s_e) / (1.0 + eps), math.log1p(eps) / k
        c = math.cosh(s * t)
        big_s = math.sinh(s * t) / s
        eps = q + math.exp(-s0 * t) * big_s * k * v0
        dist = math.log1p(eps) / k
    else:
        if d < 0.0:
            s = math.sqrt(-d)
            half = math.sin(0.5 * s * t)
            c_minus_1 = -2.0 * half * half
            # sin(s t) = 2 sin(x) cos(x), x = s t/2 < pi/4: D < 0 needs a < 0, and the
            # car stops at t_s = atan(s/R)/s < pi/(2 s), so t <= t_s here.
            big_s = 2.0 * half * math.sqrt(1.0 - half * half) / s
        else:
            c_minus_1 = 0.0
            big_s = t
        c = 1.0 + c_minus_1
        dist = (math.log1p(c_minus_1 + big_s * (s0 + k * v0)) - s0 * t) / k
    y2 = c + (s0 + k * v0) * big_s
    return ((c - s0 * big_s) * v0 + a * big_s) / y2, dist


@njit(cache=True)
def _stop_time(v0: float, a: float, s0: float, k: float) -> float:
    """Time [s] at which ``v' = a - 2 s0 v - k v^2`` (``a < 0``) brings ``v0 > 0`` to 0."""
    big_r = s0 - a / v0
    d = s0 * s0 + a * k
    if d > 0.0:
        x = math.sqrt(d) / big_r
        return math.atanh(x) / (x * big_r)
    if d < 0.0:
        x = math.sqrt(-d) / big_r
        return math.atan(x) / (x * big_r)
    return 1.0 / big_r


@njit(cache=True)
def zoh_flow(v0: float, u: float, t: float, m) -> tuple[float, float]:
    """The exact speed and distance after holding the force ``u`` for ``t`` from ``v0``.

    Args:
        v0: Speed at the start [m/s], >= 0.
        u: Traction force held [N].
        t: Duration [s], >= 0.
        m: Kernel constants (:class:`~ncbf_gym.core.model.Model`).

    Returns:
        ``(v(t), distance)`` [m/s, m]. The car cannot reverse: a braking car stops at the
        closed-form stop time and stays at rest while ``u <= r0`` (static friction);
        Coulomb friction ``r0`` acts whenever it moves.
    """
    if v0 <= 0.0 and u <= m.r0:
        return 0.0, 0.0
    v0 = max(v0, 0.0)
    a = (u - m.r0) / m.M
    s0 = 0.5 * m.r1 / m.M
    k = m.r2 / m.M
    if k == 0.0:
        return _linear(v0, a, -2.0 * s0, t)
    # While braking v' >= a - (2 s0 + k v0) v0 (v <= v0): a car that this bound keeps above
    # 1e-9 v0 over t stops after t (by a relative 1e-9, far beyond the stop time's
    # rounding), and needs no stop time.
    if a < 0.0 and v0 + t * (a - (2.0 * s0 + k * v0) * v0) < 1e-9 * v0:
        t_stop = _stop_time(v0, a, s0, k)
        if t_stop <= t:
            return 0.0, _riccati(v0, a, s0, k, t_stop)[1]
    v1, dist = _riccati(v0, a, s0, k, t)
    return max(v1, 0.0), dist
