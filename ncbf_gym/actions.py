"""The linear map between an action interval and the input limits, and action parsing.

Every ACC environment of ncbf-gym (``ACC-v0``, ``ACCHighway-v0``) and the safety-filter
wrappers use the same map, so that an action means the same force everywhere::

    u = u_mid + (a - a_mid) * gain,   [low, high] -> [u_min, u_max] = [-cd M g, ca M g]
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.params import ACCParams

__all__ = ["ForceMap", "scalar_action"]


@dataclasses.dataclass(frozen=True)
class ForceMap:
    """Linear map of actions in ``[low, high]`` onto forces in ``[u_min, u_max]`` [N].

    Attributes:
        u_min: Force of the action ``low`` [N] (``-cd M g``).
        u_max: Force of the action ``high`` [N] (``ca M g``).
        low: Lowest action [-].
        high: Highest action [-].
    """

    u_min: float
    u_max: float
    low: float = -1.0
    high: float = 1.0

    def __post_init__(self) -> None:
        for name in ("u_min", "u_max", "low", "high"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"ForceMap.{name}={getattr(self, name)!r} is not finite")
        if not self.high > self.low:
            raise ConfigError(
                f"ForceMap needs action bounds low < high; got [{self.low}, {self.high}]"
            )
        if not self.u_max > self.u_min:
            raise ConfigError(
                f"ForceMap needs input limits u_min < u_max; got [{self.u_min}, {self.u_max}] N"
            )
        # a_mid, u_mid and gain, computed once: with [-1, 1] this is u_mid + a * u_half.
        object.__setattr__(self, "_a_mid", 0.5 * (self.low + self.high))
        object.__setattr__(self, "_u_mid", 0.5 * (self.u_max + self.u_min))
        object.__setattr__(
            self, "_gain", (0.5 * (self.u_max - self.u_min)) / (0.5 * (self.high - self.low))
        )

    @classmethod
    def of(cls, params: ACCParams, low: float = -1.0, high: float = 1.0) -> ForceMap:
        """The map of the input limits of ``params`` from the action interval ``[low, high]``."""
        return cls(float(params.u_min), float(params.u_max), float(low), float(high))

    def force(self, action: float | np.ndarray) -> float | np.ndarray:
        """Force [N] of an action or an array of them (linear; outside the bounds maps
        outside the input limits)."""
        return self._u_mid + (action - self._a_mid) * self._gain

    def action(self, u: float | np.ndarray, clip: bool = False) -> float | np.ndarray:
        """Action of a force ``u`` [N] or an array of them, the inverse of :meth:`force`;
        ``clip`` to the action bounds."""
        a = self._a_mid + (u - self._u_mid) / self._gain
        if not clip:
            return a
        if type(a) is float:  # the lean path of one force: min(max(a, low), high)
            return self.low if a < self.low else (self.high if a > self.high else a)
        if isinstance(a, np.ndarray):
            return np.minimum(np.maximum(a, self.low), self.high)
        return min(max(a, self.low), self.high)


def scalar_action(action: Any, expected: str = "a number in [-1, 1]") -> float:
    """The single finite number an action holds, as a float.

    Args:
        action: A number or an array of one element (any float or integer dtype).
        expected: What a valid action is, for the error message.

    Raises:
        InputError: The action is not numeric, has more than one element, or is NaN or
            infinite.
    """
    if type(action) is float:  # the lean paths: an already-scalar action,
        a = action
    elif type(action) is np.ndarray and action.size == 1 and action.dtype.kind == "f":
        a = float(action.item())  # or one float element (float32 -> float64 is exact)
    else:
        try:
            arr = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"action={action!r} is not {expected}") from exc
        if arr.size != 1:
            raise InputError(f"action={action!r} has shape {arr.shape}: expected shape (1,)")
        a = float(arr.reshape(-1)[0])
    if not math.isfinite(a):
        raise InputError(f"action={action!r} is not finite: expected {expected}")
    return a
