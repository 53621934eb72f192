"""The :class:`Barrier` record and the registry of barriers and guards."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numba import njit

from ncbf_gym.errors import ConfigError
from ncbf_gym.params import ACCParams

__all__ = [
    "Barrier",
    "BARRIERS",
    "GUARDS",
    "K_SIZE",
    "register",
    "get_barrier",
    "get_guard",
    "lie_many",
]

K_SIZE = 4
"""Length of the option vector ``k`` every ``lie`` function receives (unused entries 0)."""


@dataclasses.dataclass(frozen=True)
class Barrier:
    """One barrier function of the ACC state, ready for the QP's row ``Lf h + Lg h u +
    gain h >= 0``.

    Attributes:
        name: The name the filter and the command line know it by.
        lie: Compiled ``lie(v, z, v_lead, m, k) -> (h, Lf h, Lg h)``: the value, its Lie
            derivative along the drift [unit of h per s] and along the input field [unit
            of h per s per N], at speed ``v`` [m/s], gap ``z`` [m] and lead speed
            ``v_lead`` [m/s], for the kernel constants ``m``
            (:class:`~ncbf_gym.core.model.Model`) and the option vector ``k``
            (a tuple of :data:`K_SIZE` floats, from :attr:`pack`: a tuple, not an array,
            so that passing it costs no reference counting). A sampled-data guard
            returns any affine row ``(h, b, g)`` of ``b + g u >= 0`` in those places
            (:mod:`~ncbf_gym.core.barriers.sampled`: ``b = a_max``, ``g = -1/M``, gain 0).
        options: The option names and their defaults (e.g. ``{"time_headway": 1.8}``);
            a default of ``None`` is derived from the parameters by :attr:`pack`.
        pack: ``pack(params, options) -> tuple`` of at most :data:`K_SIZE` floats: the
            option vector ``k`` of :attr:`lie`.
        gain: ``gain(params, options) -> float``: the class-K gain of the row [1/s].
        row: Whether it adds a row to the QP (``False`` only for ``"none"``, which
            reports ``z - a0`` and constrains nothing).
        doc: One line on what it is.
        always_feasible: For a guard: its row and the input limits are jointly feasible on
            its whole safe set ``h >= 0`` (proved in docs/design.md). The QP then makes
            the guard, the input limits and the upper speed limit its hard part, and the
            barrier row and the lower speed limit soft, with strict priority.
        holds: Optional, for a barrier whose row is costly (a root to find): compiled
            ``holds(v, z, v_lead, m, k, u) -> (h, ok)``, the barrier's value and whether
            the row, at this state, bounds the input from above and holds at the input
            ``u`` [N]. The solver then first solves the QP without the barrier's row and
            keeps that solution where ``ok`` is True at it; only elsewhere does it call
            :attr:`lie` (docs/design.md, "The row computed only where it can bind").
    """

    name: str
    lie: Any
    options: Mapping[str, float | None]
    pack: Callable[[ACCParams, Mapping[str, float | None]], tuple[float, ...]]
    gain: Callable[[ACCParams, Mapping[str, float | None]], float]
    row: bool = True
    doc: str = ""
    always_feasible: bool = False
    holds: Any = None

    def configure(
        self, params: ACCParams, options: Mapping[str, Any] | None = None
    ) -> tuple[tuple[float, ...], float]:
        """The option vector ``k`` (:data:`K_SIZE` floats) and the gain [1/s] for
        ``params`` and ``options``.

        Raises:
            ConfigError: An unknown option, or a value that is not a finite number > 0.
        """
        values = dict(self.options)
        for key, value in (options or {}).items():
            if value is None and key in self.options:
                continue  # the default
            if key not in self.options:
                raise ConfigError(
                    f"{self.name} has no option {key!r}; its options are {sorted(self.options)}"
                )
            real = isinstance(value, (int, float, np.integer, np.floating))
            if isinstance(value, bool) or not (real and math.isfinite(value) and value > 0):
                raise ConfigError(
                    f"{self.name} option {key}={value!r} is invalid: expected a finite value > 0"
                )
            values[key] = float(value)
        packed = tuple(float(x) for x in self.pack(params, values))
        k = packed + (0.0,) * (K_SIZE - len(packed))
        return k, float(self.gain(params, values))


BARRIERS: dict[str, Barrier] = {}
"""The registered barriers by name (``SafetyFilter(barrier=name)``)."""
GUARDS: dict[str, Barrier] = {}
"""The registered guards by name (``SafetyFilter(guard=name)``)."""


def register(barrier: Barrier, *, guard: bool = False) -> Barrier:
    """Make ``barrier`` available by its name, as a barrier or (``guard=True``) a guard.

    Raises:
        ConfigError: The name is taken.
    """
    table = GUARDS if guard else BARRIERS
    if barrier.name in table:
        raise ConfigError(f"a {'guard' if guard else 'barrier'} {barrier.name!r} is registered")
    table[barrier.name] = barrier
    return barrier


def _get(table: dict[str, Barrier], kind: str, name: object) -> Barrier:
    if not isinstance(name, str) or name not in table:
        raise ConfigError(f"unknown {kind} {name!r}; valid choices are {sorted(table)}")
    return table[name]


def get_barrier(name: object) -> Barrier:
    """The registered barrier ``name`` (``ConfigError`` listing the valid ones if none)."""
    return _get(BARRIERS, "barrier", name)


def get_guard(name: object) -> Barrier:
    """The registered guard ``name`` (``ConfigError`` listing the valid ones if none)."""
    return _get(GUARDS, "guard", name)


@functools.cache
def lie_many(lie: Any) -> Any:
    """The compiled loop ``loop(v, z, v_lead, m, k, out)`` of ``lie`` (a barrier's
    compiled function) over the flat arrays ``v, z, v_lead``, into the rows of ``out``
    (``(3, n)``: ``h, Lf h, Lg h``); compiled once per process and function (numba's
    cache cannot keep functions that take compiled functions)."""

    @njit
    def loop(v, z, v_lead, m, k, out):
        for i in range(v.size):
            out[0, i], out[1, i], out[2, i] = lie(v[i], z[i], v_lead[i], m, k)

    return loop
