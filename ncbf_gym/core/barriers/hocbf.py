"""The HOCBF of Xiao & Belta (2019) on ``b = z - a0``, as its first-order function.

``psi1 = b' + p1 b = (v_lead - v) + p1 (z - a0)`` [m/s]; the QP row
``Lf psi1 + Lg psi1 u + p2 psi1 >= 0`` is the HOCBF condition
``u <= Fr + M ((p1 + p2)(v_lead - v) + p1 p2 (z - a0))`` (docs/design.md, "The HOCBF").
It keeps the state safe only from starts inside ``psi1 >= 0``. The lead's acceleration is
taken as 0. Options: ``p1``, ``p2`` [1/s] (0.5 each: every Section V start lies inside
``psi1 >= 0``); the row gain is ``p2``.
"""

from __future__ import annotations

from numba import njit

from ncbf_gym.core.barriers.base import Barrier, register
from ncbf_gym.core.model import drift

__all__ = ["HOCBF", "lie"]


@njit(cache=True)
def lie(v, z, v_lead, m, k):
    """``(psi1 [m/s], Lf psi1 [m/s^2], Lg psi1 [1/kg])``; ``k[0] = p1`` [1/s]."""
    p1 = k[0]
    fv, fz = drift(v, v_lead, m)
    return (v_lead - v) + p1 * (z - m.a0), -fv + p1 * fz, -1.0 / m.M


HOCBF = register(
    Barrier(
        name="hocbf",
        lie=lie,
        options={"p1": 0.5, "p2": 0.5},
        pack=lambda params, opts: (opts["p1"],),
        gain=lambda params, opts: opts["p2"],
        doc="HOCBF psi1 = (v_lead - v) + p1 (z - a0) (Xiao & Belta), gain p2",
    )
)
"""The HOCBF of Xiao & Belta, registered as ``"hocbf"``."""
