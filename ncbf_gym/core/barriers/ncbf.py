"""The paper's nonlinear CBF ``Theta = exp(theta / (||x + d|| + r) - Delta) - 1`` (eq. 7).

``Theta >= 0`` is the same as ``theta >= Delta (||x + d|| + r)`` with ``theta = z - a0``:
a strict inner set of ``z >= a0``. With ``x + d = (v + d1, z + d2)``, ``N = ||x + d||``
and ``D = N + r`` (docs/design.md, "The NCBF")::

    dTheta/dz = e (D - theta (z + d2) / N) / D^2,   dTheta/dv = -e theta (v + d1) / (N D^2)

where ``e = Theta + 1``. The lead's acceleration does not enter (``Theta`` does not
depend on ``v_lead``). Row gain: ``K`` of :class:`~ncbf_gym.params.ACCParams` [1/s].
"""

from __future__ import annotations

import math

from numba import njit

from ncbf_gym.core.barriers.base import Barrier, register
from ncbf_gym.core.model import drift

__all__ = ["NCBF", "gradient", "lie"]


@njit(cache=True)
def gradient(v: float, z: float, m) -> tuple[float, float, float]:
    """``(Theta [-], dTheta/dv [s/m], dTheta/dz [1/m])`` at ``(v, z)`` [m/s, m]."""
    theta = z - m.a0
    vd = v + m.d1
    zd = z + m.d2
    norm = math.sqrt(vd * vd + zd * zd)
    den = norm + m.r
    den2 = den * den
    e = math.exp(theta / den - m.Delta)
    d_dz = e * (den - theta * zd / norm) / den2
    d_dv = -e * theta * vd / (norm * den2)
    return e - 1.0, d_dv, d_dz


@njit(cache=True)
def lie(v, z, v_lead, m, k):
    """``(Theta [-], Lf Theta [1/s], Lg Theta [1/(N s)])``."""
    big_theta, d_dv, d_dz = gradient(v, z, m)
    fv, fz = drift(v, v_lead, m)
    return big_theta, d_dv * fv + d_dz * fz, d_dv / m.M


NCBF = register(
    Barrier(
        name="ncbf",
        lie=lie,
        options={},
        pack=lambda params, opts: (),
        gain=lambda params, opts: params.K,
        doc="the paper's NCBF Theta (eq. 7), gain K",
    )
)
"""The paper's NCBF (eq. 7) with its explicit row, registered as ``"ncbf"``."""
