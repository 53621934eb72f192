"""The paper's longitudinal ACC model (eqs. 25-26), batched over numpy arrays.

State ``(v, z)``: ego speed v [m/s] and bumper gap z [m]; input u: traction force [N]::

    v' = (u - Fr(v)) / M,    z' = v_lead - v,    Fr(v) = r0 sgn(v) + r1 v + r2 v^2

:func:`step` integrates one zero-order-hold period with classical RK4 on ``substeps``
equal substeps. With the default 10 substeps the error against a tight adaptive
integrator is below 1e-9 m and 1e-10 m/s per 0.1 s step (``tests/test_dynamics.py``).
The ego cannot reverse: when braking would drive ``v`` below 0 inside a substep, the car
stops at the time the substep's own deceleration gives and stays at rest while the
traction force does not exceed the Coulomb friction ``r0``.
"""

from __future__ import annotations

import math

import numpy as np

from ncbf_gym.errors import InputError
from ncbf_gym.params import ACCParams

__all__ = ["resistance", "drift", "input_gain", "step", "DEFAULT_SUBSTEPS"]

DEFAULT_SUBSTEPS = 10
"""RK4 substeps per control period (10 per 0.1 s, as the reference implementation)."""


def resistance(v: np.ndarray | float, params: ACCParams) -> np.ndarray:
    """Resistance force ``Fr(v) = r0 sgn(v) + r1 v + r2 v^2`` [N] (eq. 26).

    Args:
        v: Ego speed(s) [m/s].
        params: Model parameters.
    """
    v = np.asarray(v, dtype=np.float64)
    return params.r0 * np.sign(v) + params.r1 * v + params.r2 * v * v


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


def _accel(v: np.ndarray, u: np.ndarray, params: ACCParams) -> np.ndarray:
    """Ego acceleration [m/s^2], the speed clamped at 0 inside the resistance.

    Coulomb friction ``r0`` acts whenever the car moves or pulls away (``u > r0``).
    """
    vc = np.maximum(v, 0.0)
    coulomb = params.r0 * ((vc > 0.0) | (u > params.r0))
    return (u - (coulomb + params.r1 * vc + params.r2 * vc * vc)) / params.M


_FLOATS = frozenset({float, int, np.float64})


def _step_scalar(
    v: float, z: float, u: float, lead: float, params: ACCParams, dt: float, substeps: int
) -> tuple[float, float, float]:
    """:func:`step` for one state in plain floats, operation for operation the same.

    The acceleration of :func:`_accel` is written out four times (a function call per
    stage would cost more than its arithmetic).
    """
    r0, r1, r2, M = params.r0, params.r1, params.r2, params.M
    pulling = u > r0  # Coulomb friction acts while moving or pulling away
    h = dt / substeps
    h6 = h / 6.0
    hh = 0.5 * h
    dist = 0.0
    for _ in range(substeps):
        if v <= 0.0 and not pulling:
            v = 0.0  # static friction holds the car at rest
            continue
        w = v if v > 0.0 else 0.0
        k1 = (u - ((r0 if (w > 0.0 or pulling) else 0.0) + r1 * w + r2 * w * w)) / M
        v2 = v + hh * k1
        w = v2 if v2 > 0.0 else 0.0
        k2 = (u - ((r0 if (w > 0.0 or pulling) else 0.0) + r1 * w + r2 * w * w)) / M
        v3 = v + hh * k2
        w = v3 if v3 > 0.0 else 0.0
        k3 = (u - ((r0 if (w > 0.0 or pulling) else 0.0) + r1 * w + r2 * w * w)) / M
        v4 = v + h * k3
        w = v4 if v4 > 0.0 else 0.0
        k4 = (u - ((r0 if (w > 0.0 or pulling) else 0.0) + r1 * w + r2 * w * w)) / M
        v_new = v + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        d_new = h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        if v_new < 0.0:
            t_stop = min(max(v / -min(k1, -1e-12), 0.0), h)
            d_new = 0.5 * v * t_stop
            v_new = 0.0
        v = v_new
        dist += d_new
    return v, z + lead - dist, dist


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
    substeps: int = DEFAULT_SUBSTEPS,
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
        substeps: RK4 substeps per period (>= 1).
        lead_distance: Distance the lead travels over the period [m]; default
            ``v_lead * dt`` (a lead at constant speed). A time-varying lead passes its own.

    Returns:
        ``(v_next, z_next, ego_distance)``: speed [m/s], gap [m] and the distance the ego
        travelled [m], as float64 arrays of the broadcast shape; as floats when every state
        argument is a float (a lean path with the same arithmetic, equal bit for bit).

    Raises:
        InputError: A NaN or infinite ``v``, ``z``, ``v_lead``, ``u`` or ``lead_distance``
            (the message names it), a bad ``dt`` or ``substeps``.
    """
    dt = params.dt if dt is None else float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"dt={dt!r} is invalid: expected a finite period > 0 [s]")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise InputError(f"substeps={substeps!r} is invalid: expected an integer >= 1")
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
        return _step_scalar(float(v), float(z), float(u), float(lead), params, dt, substeps)
    v, z, v_lead, u = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (v, z, v_lead, u))
    )
    lead_d = v_lead if lead_distance is None else np.asarray(lead_distance, np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        total = v + z + u + lead_d
    if not np.isfinite(total).all():
        _not_finite(v, z, v_lead, u, lead_d)
    h = dt / substeps
    v = v.copy()
    dist = np.zeros_like(v)
    for _ in range(substeps):
        # Static friction holds a car at rest unless the traction force exceeds r0.
        at_rest = (v <= 0.0) & (u <= params.r0)
        k1 = _accel(v, u, params)
        v2 = v + 0.5 * h * k1
        k2 = _accel(v2, u, params)
        v3 = v + 0.5 * h * k2
        k3 = _accel(v3, u, params)
        v4 = v + h * k3
        k4 = _accel(v4, u, params)
        v_new = v + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        d_new = (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
        stops = v_new < 0.0
        if np.any(stops):
            # Braking to a halt inside the substep: stop after v / |a| at the local rate.
            decel = np.where(stops, np.minimum(k1, -1e-12), -1.0)
            t_stop = np.clip(v / -decel, 0.0, h)
            d_new = np.where(stops, 0.5 * v * t_stop, d_new)
            v_new = np.where(stops, 0.0, v_new)
        v = np.where(at_rest, 0.0, v_new)
        dist += np.where(at_rest, 0.0, d_new)
    lead = v_lead * dt if lead_distance is None else np.asarray(lead_distance, np.float64)
    return v, z + lead - dist, dist
