"""Barrier functions and the CLF of the ACC problem, in closed form, batched.

Each function returns a :class:`Lie` triple ``(h, Lf h, Lg h)`` for arrays of states
``(v, z)`` [m/s, m] and lead speeds ``v_lead`` [m/s], with ``u`` in newtons, so that a
relative-degree-1 condition reads ``Lf h + Lg h u + gain * h >= 0``. The lead's
acceleration is taken as 0 in every Lie derivative (the paper's model, eq. 25).

* :func:`ncbf` -- the paper's nonlinear CBF ``Theta`` (eq. 7).
* :func:`hocbf` -- the HOCBF of Xiao & Belta (2019) on ``b = z - a0``, returned as its
  first-order function ``psi1 = b' + p1 b`` (the QP row is ``psi1' + p2 psi1 >= 0``).
* :func:`headway` -- the time-headway CBF of Ames et al. (2014).
* :func:`braking_guard` -- the braking-distance guard of DESIGN.md section 2.
* :func:`clf` -- the CLF ``V = (v - vT)^2`` (eq. 28).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ncbf_gym.dynamics import resistance
from ncbf_gym.params import ACCParams

__all__ = [
    "Lie",
    "ncbf",
    "ncbf_gradient",
    "hocbf",
    "headway",
    "braking_guard",
    "clf",
    "HOCBF_GAINS",
    "HEADWAY_TIME",
    "HEADWAY_GAIN",
    "GUARD_GAIN",
]

HOCBF_GAINS = (0.5, 0.5)
"""Default HOCBF gains ``(p1, p2)`` [1/s]: every Section V start lies inside ``psi1 >= 0``."""
HEADWAY_TIME = 1.8
"""Time headway ``T_h`` of the headway CBF [s] (Ames et al.)."""
HEADWAY_GAIN = 1.0
"""Class-K gain of the headway CBF row [1/s] (CBF-CLF-Helper's ACC demo)."""
GUARD_GAIN = 1.0
"""Class-K gain of the braking guard row, ``h_b' >= -GUARD_GAIN h_b`` [1/s]."""


class Lie(NamedTuple):
    """A function's value and Lie derivatives along the ACC dynamics.

    Attributes:
        h: Value of the function.
        Lf: Lie derivative along the drift ``f`` [unit of h per s].
        Lg: Lie derivative along the input field ``g`` [unit of h per s per N].
    """

    h: np.ndarray
    Lf: np.ndarray
    Lg: np.ndarray


def _f(v: np.ndarray, v_lead: np.ndarray, params: ACCParams) -> tuple[np.ndarray, np.ndarray]:
    return -resistance(v, params) / params.M, v_lead - v


def _arrays(*xs: object) -> list[np.ndarray]:
    return [np.asarray(x, dtype=np.float64) for x in xs]


def ncbf_gradient(
    v: np.ndarray, z: np.ndarray, params: ACCParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Theta`` and its partial derivatives ``(Theta, dTheta/dv, dTheta/dz)`` (eq. 7)."""
    v, z = _arrays(v, z)
    d1, d2 = params.d
    theta = z - params.a0
    norm = np.sqrt((v + d1) ** 2 + (z + d2) ** 2)
    den = norm + params.r
    e = np.exp(theta / den - params.Delta)
    d_dz = e * (den - theta * (z + d2) / norm) / den**2
    d_dv = -e * theta * (v + d1) / (norm * den**2)
    return e - 1.0, d_dv, d_dz


def ncbf(v: np.ndarray, z: np.ndarray, v_lead: np.ndarray, params: ACCParams) -> Lie:
    """The paper's NCBF ``Theta = exp(theta / (||x + d|| + r) - Delta) - 1`` (eq. 7).

    ``Theta >= 0`` is the same as ``theta >= Delta (||x + d|| + r)`` with
    ``theta = z - a0``: a strict inner set of ``z >= a0``.

    Returns:
        ``Lie(Theta [-], Lf Theta [1/s], Lg Theta [1/(N s)])``.
    """
    v, z, v_lead = _arrays(v, z, v_lead)
    big_theta, d_dv, d_dz = ncbf_gradient(v, z, params)
    fv, fz = _f(v, v_lead, params)
    return Lie(big_theta, d_dv * fv + d_dz * fz, d_dv / params.M)


def hocbf(
    v: np.ndarray,
    z: np.ndarray,
    v_lead: np.ndarray,
    params: ACCParams,
    gains: tuple[float, float] = HOCBF_GAINS,
) -> Lie:
    """First-order function ``psi1 = (v_lead - v) + p1 (z - a0)`` of the HOCBF.

    The QP row ``Lf psi1 + Lg psi1 u + p2 psi1 >= 0`` is the HOCBF condition
    ``u <= Fr + M ((p1 + p2)(v_lead - v) + p1 p2 (z - a0))``. It keeps the state safe only
    from starts inside ``psi1 >= 0``.

    Returns:
        ``Lie(psi1 [m/s], Lf psi1 [m/s^2], Lg psi1 [1/kg])``.
    """
    v, z, v_lead = _arrays(v, z, v_lead)
    p1, _ = gains
    fv, fz = _f(v, v_lead, params)
    psi1 = (v_lead - v) + p1 * (z - params.a0)
    return Lie(psi1, -fv + p1 * fz, np.full_like(psi1, -1.0 / params.M))


def headway(
    v: np.ndarray,
    z: np.ndarray,
    v_lead: np.ndarray,
    params: ACCParams,
    time_headway: float = HEADWAY_TIME,
) -> Lie:
    """Time-headway CBF ``h = z - T_h v - (v_lead - v)^2 / (2 cd g)`` (Ames et al.).

    Returns:
        ``Lie(h [m], Lf h [m/s], Lg h [m/(N s)])``.
    """
    v, z, v_lead = _arrays(v, z, v_lead)
    brake = params.cd * params.g
    h = z - time_headway * v - (v_lead - v) ** 2 / (2.0 * brake)
    dh_dv = -time_headway + (v_lead - v) / brake
    fv, fz = _f(v, v_lead, params)
    return Lie(h, dh_dv * fv + fz, dh_dv / params.M)


def braking_guard(
    v: np.ndarray,
    z: np.ndarray,
    v_lead: np.ndarray,
    params: ACCParams,
    lead_decel: float | None = None,
) -> Lie:
    """Braking-distance guard ``h_b = z - a0 - max(0, v^2 - v_lead^2) / (2 cd g)``.

    ``h_b >= 0`` means: if both cars brake at ``cd g`` from now on, the gap when the ego
    stops is still at least ``a0``. Unlike the other functions here, ``h_b`` depends on
    the lead's speed, so its drift term takes the worst case of the lead braking at
    ``lead_decel`` (the lead's acceleration is unknown to the filter): while closing,
    ``Lf h_b`` includes ``dh_b/dv_lead * (-lead_decel) = -v_lead lead_decel / (cd g)``.
    With maximum braking ``u = -cd M g`` the derivative is then still
    ``v Fr(v) / (M cd g) >= 0``, so the guard row is always satisfiable on ``h_b >= 0``.

    Args:
        lead_decel: Worst-case lead deceleration [m/s^2]; default ``cd g``. 0 gives the
            nominal (non-robust) derivative with the lead at constant speed.

    Returns:
        ``Lie(h_b [m], Lf h_b [m/s], Lg h_b [m/(N s)])``.
    """
    v, z, v_lead = _arrays(v, z, v_lead)
    brake = params.cd * params.g
    lead_decel = brake if lead_decel is None else float(lead_decel)
    closing = v > v_lead
    h = z - params.a0 - np.where(closing, v * v - v_lead * v_lead, 0.0) / (2.0 * brake)
    dh_dv = np.where(closing, -v / brake, 0.0)
    dh_dvl = np.where(closing, v_lead / brake, 0.0)
    fv, fz = _f(v, v_lead, params)
    return Lie(h, dh_dv * fv + fz - dh_dvl * lead_decel, dh_dv / params.M)


def clf(v: np.ndarray, params: ACCParams) -> Lie:
    """The CLF ``V = (v - vT)^2`` (eq. 28).

    Returns:
        ``Lie(V [m^2/s^2], Lf V [m^2/s^3], Lg V [m^2/(N s^3)])``.
    """
    (v,) = _arrays(v)
    e = v - params.vT
    return Lie(e * e, 2.0 * e * (-resistance(v, params) / params.M), 2.0 * e / params.M)
