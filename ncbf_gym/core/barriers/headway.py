"""The time-headway CBF of Ames et al. (2014).

``h = z - T_h v - (v_lead - v)^2 / (2 cd g)`` [m], with
``dh/dv = -T_h + (v_lead - v) / (cd g)`` (docs/design.md, "The time-headway CBF"). The lead's
acceleration is taken as 0. Options: ``time_headway`` ``T_h`` [s] (1.8) and ``gain``
[1/s] (1.0, as the CBF-CLF-Helper's ACC demo).
"""

from __future__ import annotations

from numba import njit

from ncbf_gym.core.barriers.base import Barrier, register
from ncbf_gym.core.model import drift

__all__ = ["HEADWAY", "lie"]


@njit(cache=True)
def lie(v, z, v_lead, m, k):
    """``(h [m], Lf h [m/s], Lg h [m/(N s)])``; ``k[0] = T_h`` [s]."""
    t_h = k[0]
    dv = v_lead - v
    h = z - t_h * v - dv * dv / (2.0 * m.brake)
    dh_dv = -t_h + dv / m.brake
    fv, fz = drift(v, v_lead, m)
    return h, dh_dv * fv + fz, dh_dv / m.M


HEADWAY = register(
    Barrier(
        name="headway",
        lie=lie,
        options={"time_headway": 1.8, "gain": 1.0},
        pack=lambda params, opts: (opts["time_headway"],),
        gain=lambda params, opts: opts["gain"],
        doc="time-headway CBF z - T_h v - (v_lead - v)^2 / (2 cd g) (Ames et al.)",
    )
)
"""The time-headway CBF of Ames et al., registered as ``"headway"``."""
