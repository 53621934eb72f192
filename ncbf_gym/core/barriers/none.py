"""No barrier: the filter reports ``z - a0`` [m] as the barrier value and adds no row."""

from __future__ import annotations

from numba import njit

from ncbf_gym.core.barriers.base import Barrier, register

__all__ = ["NONE", "lie"]


@njit(cache=True)
def lie(v, z, v_lead, m, k):
    """``(z - a0 [m], 0, 0)``: a value to report, no constraint."""
    return z - m.a0, 0.0, 0.0


NONE = register(
    Barrier(
        name="none",
        lie=lie,
        options={},
        pack=lambda params, opts: (),
        gain=lambda params, opts: 0.0,
        row=False,
        doc="no barrier row (the input and speed limits only)",
    )
)
"""No barrier row, registered as ``"none"`` (it reports ``z - a0``)."""
