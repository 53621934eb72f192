"""The braking-distance guard ``h_b = z - a0 - max(0, v^2 - v_lead^2) / (2 cd g)``.

``h_b >= 0`` means: if both cars brake at ``cd g`` from now on, the gap when the ego
stops is still at least ``a0``. ``h_b`` depends on the lead's speed, so its drift term
takes the worst case of the lead braking at ``lead_decel`` (the filter does not know the
lead's acceleration): while closing (``v > v_lead``), ``Lf h_b`` includes
``dh_b/dv_lead * (-lead_decel) = -v_lead lead_decel / (cd g)``. With maximum braking
``u = -cd M g`` the derivative is then ``v Fr(v) / (M cd g) >= 0`` (for the default
``lead_decel = cd g``), so the guard row alone is always satisfiable on ``h_b >= 0``
(docs/design.md, "The braking-distance guard"). Options: ``gain`` [1/s] (1.0) and
``lead_decel`` [m/s^2] (default ``cd g``).
"""

from __future__ import annotations

from numba import njit

from ncbf_gym.core.barriers.base import Barrier, register
from ncbf_gym.core.model import drift

__all__ = ["BRAKING", "lie"]


@njit(cache=True)
def lie(v, z, v_lead, m, k):
    """``(h_b [m], Lf h_b [m/s], Lg h_b [m/(N s)])``; ``k[0]`` = the lead's worst-case
    deceleration [m/s^2]."""
    fv, fz = drift(v, v_lead, m)
    if v > v_lead:
        h = z - m.a0 - (v * v - v_lead * v_lead) / (2.0 * m.brake)
        dh_dv = -v / m.brake
        return h, dh_dv * fv + fz - v_lead / m.brake * k[0], dh_dv / m.M
    return z - m.a0, fz, 0.0


BRAKING = register(
    Barrier(
        name="braking",
        lie=lie,
        options={"gain": 1.0, "lead_decel": None},
        pack=lambda params, opts: (
            params.cd * params.g if opts["lead_decel"] is None else opts["lead_decel"],
        ),
        gain=lambda params, opts: opts["gain"],
        doc="braking-distance guard, robust to the lead braking at lead_decel",
    ),
    guard=True,
)
"""The continuous-time braking-distance guard, registered as ``"braking"``."""
