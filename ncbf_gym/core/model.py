"""The paper's longitudinal ACC model (eqs. 25-26) as compiled plain-float functions.

State ``(v, z)``: ego speed v [m/s] and bumper gap z [m]; input u: traction force [N]::

    v' = (u - Fr(v)) / M,    z' = v_lead - v,    Fr(v) = r0 sgn(v) + r1 v + r2 v^2

:func:`rk4_period` integrates one zero-order-hold period with classical RK4 on equal
substeps. The ego cannot reverse: when braking would drive ``v`` below 0 inside a
substep, the car stops at the time the substep's own deceleration gives and stays at
rest while the traction force does not exceed the Coulomb friction ``r0``
(docs/design.md, "One control period").
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ncbf_gym.params import ACCParams

__all__ = [
    "Model",
    "model_of",
    "resistance",
    "drift",
    "accel",
    "rk4_substep",
    "rk4_period",
    "resistance_many",
    "step_many",
    "step_many_threads",
    "THREADS_FROM",
    "valid_states",
]

THREADS_FROM = 4096
"""Batches of at least this many states run on numba's threads; smaller ones on one
(waking the thread pool costs more than a small batch's arithmetic)."""


class Model(NamedTuple):
    """The constants every kernel reads, from :class:`~ncbf_gym.params.ACCParams`.

    The fields are those of ``ACCParams`` (same names and units), with ``d`` split into
    ``d1`` [m/s] and ``d2`` [m], and the braking ``brake = cd g`` [m/s^2].
    """

    M: float
    g: float
    r0: float
    r1: float
    r2: float
    a0: float
    vmin: float
    vmax: float
    vT: float
    cd: float
    ca: float
    chi3: float
    p: float
    Delta: float
    K: float
    r: float
    d1: float
    d2: float
    brake: float


def model_of(params: ACCParams) -> Model:
    """The kernel constants of ``params``, made once per ``ACCParams`` object and kept on
    it (a frozen dataclass: its fields cannot change)."""
    cached = params.__dict__.get("_kernel_model")
    if cached is not None:
        return cached
    p = params
    model = Model(
        M=p.M,
        g=p.g,
        r0=p.r0,
        r1=p.r1,
        r2=p.r2,
        a0=p.a0,
        vmin=p.vmin,
        vmax=p.vmax,
        vT=p.vT,
        cd=p.cd,
        ca=p.ca,
        chi3=p.chi3,
        p=p.p,
        Delta=p.Delta,
        K=p.K,
        r=p.r,
        d1=p.d[0],
        d2=p.d[1],
        brake=p.cd * p.g,
    )
    params.__dict__["_kernel_model"] = model
    return model


@njit(cache=True)
def resistance(v: float, m: Model) -> float:
    """Resistance force ``Fr(v) = r0 sgn(v) + r1 v + r2 v^2`` [N] (eq. 26)."""
    sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    return m.r0 * sgn + m.r1 * v + m.r2 * v * v


@njit(cache=True)
def drift(v: float, v_lead: float, m: Model) -> tuple[float, float]:
    """Drift ``f(x) = (-Fr(v)/M, v_lead - v)`` [(m/s^2, m/s)]; the input field is
    ``g(x) = (1/M, 0)`` [1/kg], constant."""
    return -resistance(v, m) / m.M, v_lead - v


@njit(cache=True)
def accel(v: float, u: float, m: Model) -> float:
    """Ego acceleration [m/s^2] inside the integrator, the speed clamped at 0.

    Coulomb friction ``r0`` acts whenever the car moves or pulls away (``u > r0``).
    """
    w = v if v > 0.0 else 0.0
    coulomb = m.r0 if (w > 0.0 or u > m.r0) else 0.0
    return (u - (coulomb + m.r1 * w + m.r2 * w * w)) / m.M


@njit(cache=True)
def rk4_substep(v: float, u: float, h: float, m: Model) -> tuple[float, float]:
    """One classical RK4 substep of ``h`` [s] from speed ``v`` [m/s] under force ``u`` [N].

    Returns:
        ``(v_next, distance)`` [m/s, m]. A car at rest stays at rest while ``u <= r0``
        (static friction); a car that would pass ``v = 0`` halts after ``v / |a|`` at the
        substep's first-stage deceleration ``a``.
    """
    if v <= 0.0 and u <= m.r0:
        return 0.0, 0.0
    hh = 0.5 * h
    h6 = h / 6.0
    k1 = accel(v, u, m)
    v2 = v + hh * k1
    k2 = accel(v2, u, m)
    v3 = v + hh * k2
    k3 = accel(v3, u, m)
    v4 = v + h * k3
    k4 = accel(v4, u, m)
    v_new = v + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if v_new < 0.0:
        t_stop = min(max(v / -min(k1, -1e-12), 0.0), h)
        return 0.0, 0.5 * v * t_stop
    return v_new, h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)


@njit(cache=True)
def rk4_period(v: float, u: float, dt: float, substeps: int, m: Model) -> tuple[float, float]:
    """One zero-order-hold period of ``dt`` [s] on ``substeps`` equal :func:`rk4_substep`.

    Args:
        v: Speed at the start [m/s].
        u: Traction force held over the period [N].
        dt: Period [s].
        substeps: Equal RK4 substeps (>= 1).
        m: Kernel constants.

    Returns:
        ``(v_next, distance)``: the speed at the end [m/s] and the distance the ego
        travelled [m].
    """
    h = dt / substeps
    dist = 0.0
    for _ in range(substeps):
        v, d = rk4_substep(v, u, h, m)
        dist += d
    return v, dist


@njit(cache=True)
def resistance_many(v: np.ndarray, m: Model, out: np.ndarray) -> None:
    """:func:`resistance` of each element of the flat array ``v`` into ``out`` [N]."""
    for i in range(v.size):
        out[i] = resistance(v[i], m)


@njit(cache=True)
def _periods(v, u, dt, substeps, m, v_out, dist_out, lo, hi) -> None:
    """:func:`rk4_period` of the states ``lo:hi``, substep by substep over all of them (the
    states are independent, so the CPU overlaps them; the same operations per state)."""
    h = dt / substeps
    for i in range(lo, hi):
        v_out[i] = v[i]
        dist_out[i] = 0.0
    for _ in range(substeps):
        for i in range(lo, hi):
            v_out[i], d = rk4_substep(v_out[i], u[i], h, m)
            dist_out[i] += d


@njit(cache=True)
def step_many(v, u, dt, substeps, m, v_out, dist_out) -> None:
    """:func:`rk4_period` of each state of the flat arrays ``v``, ``u`` [m/s, N], one
    thread, into ``v_out`` [m/s] and ``dist_out`` [m]."""
    _periods(v, u, dt, substeps, m, v_out, dist_out, 0, v.size)


CHUNK = 1024
"""States per task of the threaded loops."""


@njit(cache=True, parallel=True)
def step_many_threads(v, u, dt, substeps, m, v_out, dist_out) -> None:
    """:func:`step_many` on numba's threads, in chunks of :data:`CHUNK` states."""
    n = v.size
    for c in prange((n + CHUNK - 1) // CHUNK):
        _periods(v, u, dt, substeps, m, v_out, dist_out, c * CHUNK, min(n, (c + 1) * CHUNK))


@njit(cache=True)
def valid_states(v, z, v_lead, u) -> bool:
    """Whether the flat arrays hold finite states and inputs with speeds ``v, v_lead >= 0``
    (one pass; the caller names what is wrong when they do not)."""
    for i in range(v.size):
        if not (v[i] >= 0.0 and v_lead[i] >= 0.0 and math.isfinite(v[i] + z[i] + v_lead[i] + u[i])):
            return False
    return True
