"""The barriers and the CLF on numpy arrays: ``(h, Lf h, Lg h)`` of a batch of states.

Each function returns a :class:`Lie` triple for arrays of states ``(v, z)`` [m/s, m]
and lead speeds ``v_lead`` [m/s], with ``u`` in newtons, so that a relative-degree-1
condition reads ``Lf h + Lg h u + gain * h >= 0``. The formulas are the compiled
kernel's (:mod:`ncbf_gym.core.barriers`, one file each; docs/design.md derives them);
this module evaluates them over arrays, for analysis, plots and tests.

* :func:`ncbf` -- the paper's nonlinear CBF ``Theta`` (eq. 7).
* :func:`hocbf` -- the HOCBF of Xiao & Belta (2019) on ``b = z - a0``, returned as its
  first-order function ``psi1 = b' + p1 b`` (the QP row is ``psi1' + p2 psi1 >= 0``).
* :func:`headway` -- the time-headway CBF of Ames et al. (2014).
* :func:`braking_guard` -- the continuous-time braking-distance guard.
* :func:`sampled_guard` -- the sampled-data braking guard for a declared lead: ``h_b``
  and the bound ``a_max`` of its row.
* :func:`clf` -- the CLF ``V = (v - vT)^2`` (eq. 28).
* :func:`lie` -- any registered barrier by name.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ncbf_gym._validate import flat_broadcast
from ncbf_gym.core import clf as clf_kernel
from ncbf_gym.core.barriers import BRAKING, HEADWAY, HOCBF, SAMPLED, Barrier, get_barrier
from ncbf_gym.core.barriers.base import K_SIZE, lie_many
from ncbf_gym.core.model import model_of
from ncbf_gym.params import ACCParams

__all__ = [
    "Lie",
    "lie",
    "ncbf",
    "hocbf",
    "headway",
    "braking_guard",
    "sampled_guard",
    "SampledGuard",
    "clf",
    "HOCBF_GAINS",
    "HEADWAY_TIME",
    "HEADWAY_GAIN",
    "GUARD_GAIN",
]

HOCBF_GAINS = (HOCBF.options["p1"], HOCBF.options["p2"])
"""Default HOCBF gains ``(p1, p2)`` [1/s]: every Section V start lies inside ``psi1 >= 0``."""
HEADWAY_TIME = HEADWAY.options["time_headway"]
"""Time headway ``T_h`` of the headway CBF [s] (Ames et al.)."""
HEADWAY_GAIN = HEADWAY.options["gain"]
"""Class-K gain of the headway CBF row [1/s] (CBF-CLF-Helper's ACC demo)."""
GUARD_GAIN = BRAKING.options["gain"]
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


def _evaluate(fn, k: np.ndarray, v, z, v_lead, params: ACCParams) -> Lie:
    arrays = [np.asarray(a, dtype=np.float64) for a in (v, z, v_lead)]
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    flat = [flat_broadcast(a, shape) for a in arrays]
    out = np.empty((3, flat[0].size))
    lie_many(fn)(*flat, model_of(params), k, out)
    return Lie(*(row.reshape(shape) for row in out))


def lie(
    barrier: str | Barrier,
    v: np.ndarray | float,
    z: np.ndarray | float,
    v_lead: np.ndarray | float,
    params: ACCParams,
    options: Mapping[str, float] | None = None,
) -> Lie:
    """The ``Lie`` triple of a registered barrier (by name) or of a :class:`Barrier`.

    Args:
        barrier: A registered name (e.g. ``"ncbf"``) or a ``Barrier``.
        v, z, v_lead: Speeds [m/s], gaps [m] and lead speeds [m/s] (broadcast).
        params: Model parameters.
        options: The barrier's options (its defaults where not given).
    """
    bar = barrier if isinstance(barrier, Barrier) else get_barrier(barrier)
    k, _ = bar.configure(params, options)
    return _evaluate(bar.lie, k, v, z, v_lead, params)


def ncbf(v, z, v_lead, params: ACCParams) -> Lie:
    """The paper's NCBF ``Theta = exp(theta / (||x + d|| + r) - Delta) - 1`` (eq. 7).

    ``Theta >= 0`` is the same as ``theta >= Delta (||x + d|| + r)`` with
    ``theta = z - a0``: a strict inner set of ``z >= a0``.

    Returns:
        ``Lie(Theta [-], Lf Theta [1/s], Lg Theta [1/(N s)])``.
    """
    return lie("ncbf", v, z, v_lead, params)


def hocbf(v, z, v_lead, params: ACCParams, gains: tuple[float, float] = HOCBF_GAINS) -> Lie:
    """First-order function ``psi1 = (v_lead - v) + p1 (z - a0)`` of the HOCBF.

    Returns:
        ``Lie(psi1 [m/s], Lf psi1 [m/s^2], Lg psi1 [1/kg])``.
    """
    return lie("hocbf", v, z, v_lead, params, {"p1": gains[0], "p2": gains[1]})


def headway(v, z, v_lead, params: ACCParams, time_headway: float = HEADWAY_TIME) -> Lie:
    """Time-headway CBF ``h = z - T_h v - (v_lead - v)^2 / (2 cd g)`` (Ames et al.).

    Returns:
        ``Lie(h [m], Lf h [m/s], Lg h [m/(N s)])``.
    """
    return lie("headway", v, z, v_lead, params, {"time_headway": time_headway})


def braking_guard(v, z, v_lead, params: ACCParams, lead_decel: float | None = None) -> Lie:
    """Braking-distance guard ``h_b = z - a0 - max(0, v^2 - v_lead^2) / (2 cd g)``.

    Args:
        lead_decel: Worst-case lead deceleration [m/s^2] in ``Lf h_b``; default ``cd g``.
            0 gives the nominal (non-robust) derivative with the lead at constant speed.

    Returns:
        ``Lie(h_b [m], Lf h_b [m/s], Lg h_b [m/(N s)])``.
    """
    decel = params.cd * params.g if lead_decel is None else float(lead_decel)
    k = (decel,) + (0.0,) * (K_SIZE - 1)
    return _evaluate(BRAKING.lie, k, v, z, v_lead, params)


class SampledGuard(NamedTuple):
    """The sampled-data guard at a batch of states.

    Attributes:
        h: ``h_b = z - a0 - L(v, v_lead)`` [m]: the gap left when the ego brakes at
            ``cd g`` and the lead at ``lead_decel`` until both stop (``>= 0``: safe set).
        a_max: The row's bound on ``a = u/M`` [m/s^2]: holding ``a <= a_max`` for one
            period keeps ``z >= a0`` at every instant against the declared lead.
    """

    h: np.ndarray
    a_max: np.ndarray


def sampled_guard(v, z, v_lead, params: ACCParams, lead_decel: float | None = None) -> SampledGuard:
    """The sampled-data guard (:mod:`ncbf_gym.core.barriers.sampled`).

    Args:
        v, z, v_lead: Speeds [m/s], gaps [m] and lead speeds [m/s] (broadcast).
        params: Model parameters (``dt`` is the hold period).
        lead_decel: The lead's declared worst-case deceleration [m/s^2]; default ``cd g``.

    Returns:
        ``SampledGuard(h [m], a_max [m/s^2])``.
    """
    k, _ = SAMPLED.configure(params, {"lead_decel": lead_decel})
    out = _evaluate(SAMPLED.lie, k, v, z, v_lead, params)
    return SampledGuard(out.h, out.Lf)


def clf(v, params: ACCParams) -> Lie:
    """The CLF ``V = (v - vT)^2`` (eq. 28).

    Returns:
        ``Lie(V [m^2/s^2], Lf V [m^2/s^3], Lg V [m^2/(N s^3)])``.
    """
    zeros = np.zeros(np.shape(v))
    return _evaluate(clf_kernel.lie, (0.0,) * K_SIZE, v, zeros, zeros, params)
