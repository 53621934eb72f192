"""The paper's longitudinal ACC model (eqs. 25-26) on floats and numpy arrays.

State ``(v, z)``: ego speed v [m/s] and bumper gap z [m]; input u: traction force [N]::

    v' = (u - Fr(v)) / M,    z' = v_lead - v,    Fr(v) = r0 sgn(v) + r1 v + r2 v^2

:func:`step` is one zero-order-hold period, solved in closed form (the compiled
:func:`ncbf_gym.core.flow.zoh_flow`: the speed equation with the input held is a Riccati
equation with constant coefficients). Against a tight adaptive integrator it agrees to
rounding, far below 1e-9 m and 1e-10 m/s per 0.1 s step, stops inside the period
included (``tests/test_dynamics.py``). The ego cannot reverse: a braking car stops at the
exact stop time and stays at rest while the traction force does not exceed the Coulomb
friction ``r0``.
"""

from __future__ import annotations

import math

import numpy as np

from ncbf_gym._compiled import entry_point
from ncbf_gym._validate import flat_broadcast
from ncbf_gym.core import model as kernel
from ncbf_gym.errors import InputError
from ncbf_gym.params import ACCParams

__all__ = ["resistance", "drift", "input_gain", "step"]

_FLOATS = frozenset({float, int, np.float64})
_PERIOD = entry_point(kernel.period, 1.0, 1.0, 0.1, kernel.model_of(ACCParams()))
""":func:`ncbf_gym.core.model.period` on floats, without dispatch."""
_RESISTANCE = entry_point(kernel.resistance, 1.0, kernel.model_of(ACCParams()))
""":func:`ncbf_gym.core.model.resistance` on a float, without dispatch."""


def resistance(v: np.ndarray | float, params: ACCParams) -> np.ndarray | float:
    """Resistance force ``Fr(v) = r0 sgn(v) + r1 v + r2 v^2`` [N] (eq. 26).

    Args:
        v: Ego speed(s) [m/s].
        params: Model parameters.

    Returns:
        A float for a float ``v``, else a float64 array of the shape of ``v``.
    """
    if type(v) in _FLOATS:
        return _RESISTANCE(float(v), kernel.model_of(params))
    v = np.asarray(v, dtype=np.float64)
    flat = np.ascontiguousarray(v).reshape(-1)
    out = np.empty_like(flat)
    kernel.resistance_many(flat, kernel.model_of(params), out)
    return out.reshape(v.shape)


def drift(
    v: np.ndarray | float, z: np.ndarray | float, v_lead: np.ndarray | float, params: ACCParams
) -> tuple[np.ndarray, np.ndarray]:
    """Drift vector field ``f(x) = (-Fr(v)/M, v_lead - v)`` [(m/s^2, m/s)]."""
    del z  # the drift does not depend on the gap
    v = np.asarray(v, dtype=np.float64)
    return -resistance(v, params) / params.M, np.asarray(v_lead, dtype=np.float64) - v


def input_gain(params: ACCParams) -> tuple[float, float]:
    """Input vector field ``g(x) = (1/M, 0)`` [(1/kg, -)]: it does not depend on the state."""
    return 1.0 / params.M, 0.0


def _not_finite(v, z, v_lead, u, lead) -> None:
    """Raise the ``InputError`` of a NaN or infinite argument of :func:`step`, naming it."""
    named = {"v": v, "z": z, "v_lead": v_lead, "u": u, "lead_distance": lead}
    for name, value in named.items():
        arr = np.asarray(value, dtype=np.float64)
        if not np.isfinite(arr).all():
            bad = np.ravel(arr[~np.isfinite(arr)] if arr.ndim else arr)[:5].tolist()
            raise InputError(
                f"dynamics.step: {name} must be finite; got {bad} (a NaN or infinite state, "
                "input or lead distance)"
            )
    raise InputError("dynamics.step: the state, input and lead distance must be finite")


def step(
    v: np.ndarray | float,
    z: np.ndarray | float,
    v_lead: np.ndarray | float,
    u: np.ndarray | float,
    params: ACCParams,
    *,
    dt: float | None = None,
    lead_distance: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate one zero-order-hold period of the ego and the gap.

    Args:
        v: Ego speed(s) at the start of the period [m/s], >= 0.
        z: Gap(s) at the start [m].
        v_lead: Lead speed(s) [m/s], held over the period unless ``lead_distance`` is given.
        u: Traction force(s) held over the period [N].
        params: Model parameters.
        dt: Period [s]; default ``params.dt``.
        lead_distance: Distance the lead travels over the period [m]; default
            ``v_lead * dt`` (a lead at constant speed). A time-varying lead passes its own.

    Returns:
        ``(v_next, z_next, ego_distance)``: speed [m/s], gap [m] and the distance the ego
        travelled [m], as float64 arrays of the broadcast shape; as floats when every state
        argument is a float (a lean path with the same arithmetic, equal bit for bit).

    Raises:
        InputError: A NaN or infinite ``v``, ``z``, ``v_lead``, ``u`` or ``lead_distance``
            (the message names it), a bad ``dt``.
    """
    try:
        dt = params.dt if dt is None else float(dt)
    except (TypeError, ValueError):
        raise InputError(f"dt={dt!r} is invalid: expected a finite period > 0 [s]") from None
    if not (math.isfinite(dt) and dt > 0):  # a float: math's test, not a numpy ufunc call
        raise InputError(f"dt={dt!r} is invalid: expected a finite period > 0 [s]")
    m = kernel.model_of(params)
    if (
        type(v) in _FLOATS
        and type(z) in _FLOATS
        and type(v_lead) in _FLOATS
        and type(u) in _FLOATS
        and (lead_distance is None or type(lead_distance) in _FLOATS)
    ):
        lead = v_lead * dt if lead_distance is None else lead_distance
        if not math.isfinite(v + z + u + lead):
            _not_finite(v, z, v_lead, u, lead)
        v1, dist = _PERIOD(float(v), float(u), dt, m)
        return v1, z + lead - dist, dist
    arrays = [np.asarray(a, dtype=np.float64) for a in (v, z, v_lead, u)]
    v, z, v_lead, u = np.broadcast_arrays(*arrays)
    lead = v_lead * dt if lead_distance is None else np.asarray(lead_distance, np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        total = v + z + u + lead
    if not np.isfinite(total).all():
        _not_finite(v, z, v_lead, u, lead)
    shape = v.shape
    flat_v = flat_broadcast(arrays[0], shape)
    flat_u = flat_broadcast(arrays[3], shape)
    v1 = np.empty_like(flat_v)
    dist = np.empty_like(flat_v)
    loop = kernel.step_many_threads if flat_v.size >= kernel.THREADS_FROM else kernel.step_many
    loop(flat_v, flat_u, dt, m, v1, dist)
    dist = dist.reshape(shape)
    return v1.reshape(shape), z + lead - dist, dist
