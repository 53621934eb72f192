"""The paper's longitudinal ACC model (eqs. 25-26) as compiled plain-float functions.

State ``(v, z)``: ego speed v [m/s] and bumper gap z [m]; input u: traction force [N]::

    v' = (u - Fr(v)) / M,    z' = v_lead - v,    Fr(v) = r0 sgn(v) + r1 v + r2 v^2

:func:`period` is one zero-order-hold period, solved exactly
(:mod:`ncbf_gym.core.flow`). The ego cannot reverse: a braking car stops and stays at
rest while the traction force does not exceed the Coulomb friction ``r0``
(docs/design.md, "One control period").
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ncbf_gym.core.flow import zoh_flow
from ncbf_gym.params import ACCParams

__all__ = [
    "Model",
    "model_of",
    "resistance",
    "drift",
    "period",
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
def period(v: float, u: float, dt: float, m: Model) -> tuple[float, float]:
    """One zero-order-hold period of ``dt`` [s] from speed ``v`` [m/s] under the force
    ``u`` [N] held: :func:`ncbf_gym.core.flow.zoh_flow`, the exact solution.

    Returns:
        ``(v_next, distance)``: the speed at the end [m/s] and the distance the ego
        travelled [m].
    """
    return zoh_flow(v, u, dt, m)


@njit(cache=True)
def resistance_many(v: np.ndarray, m: Model, out: np.ndarray) -> None:
    """:func:`resistance` of each element of the flat array ``v`` into ``out`` [N]."""
    for i in range(v.size):
        out[i] = resistance(v[i], m)


@njit(cache=True)
def _periods(v, u, dt, m, v_out, dist_out, lo, hi) -> None:
    """:func:`period` of the states ``lo:hi``."""
    for i in range(lo, hi):
        v_out[i], dist_out[i] = zoh_flow(v[i], u[i], dt, m)


@njit(cache=True)
def step_many(v, u, dt, m, v_out, dist_out) -> None:
    """:func:`period` of each state of the flat arrays ``v``, ``u`` [m/s, N], one
    thread, into ``v_out`` [m/s] and ``dist_out`` [m]."""
    _periods(v, u, dt, m, v_out, dist_out, 0, v.size)


CHUNK = 1024
"""States per task of the threaded loops."""


@njit(cache=True, parallel=True)
def step_many_threads(v, u, dt, m, v_out, dist_out) -> None:
    """:func:`step_many` on numba's threads, in chunks of :data:`CHUNK` states."""
    n = v.size
    for c in prange((n + CHUNK - 1) // CHUNK):
        _periods(v, u, dt, m, v_out, dist_out, c * CHUNK, min(n, (c + 1) * CHUNK))


@njit(cache=True)
def valid_states(v, z, v_lead, u) -> bool:
    """Whether the flat arrays hold finite states and inputs with speeds ``v, v_lead >= 0``
    (one pass; the caller names what is wrong when they do not)."""
    for i in range(v.size):
        if not (v[i] >= 0.0 and v_lead[i] >= 0.0 and math.isfinite(v[i] + z[i] + v_lead[i] + u[i])):
            return False
    return True
