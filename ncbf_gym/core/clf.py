"""The CLF ``V = (v - vT)^2`` of the paper (eq. 28) and its relaxed row.

``Lf V = 2 (v - vT)(-Fr(v)/M)`` and ``Lg V = 2 (v - vT)/M``; the QP's CLF row is
``Lf V + Lg V u + chi3 V <= delta`` (docs/design.md, "The CLF").
"""

from __future__ import annotations

from numba import njit

from ncbf_gym.core.model import resistance

__all__ = ["lie"]


@njit(cache=True)
def lie(v, z, v_lead, m, k) -> tuple[float, float, float]:
    """``(V [m^2/s^2], Lf V [m^2/s^3], Lg V [m^2/(N s^3)])`` at speed ``v`` [m/s]; the
    arguments are those of a barrier's ``lie`` (``V`` depends on ``v`` alone)."""
    e = v - m.vT
    return e * e, 2.0 * e * (-resistance(v, m) / m.M), 2.0 * e / m.M
