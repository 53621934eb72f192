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
from numba import njit

from ncbf_gym._compiled import entry_point
from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.params import ACCParams

__all__ = [
    "ForceMap",
    "force_rule",
    "action_rule",
    "clipped_action_rule",
    "box_rule",
    "batch_actions",
    "scalar_action",
]


@njit(cache=True)
def force_rule(a, u_mid, a_mid, gain):
    """The force [N] of the action ``a``: ``u_mid + (a - a_mid) gain`` (:class:`ForceMap`)."""
    return u_mid + (a - a_mid) * gain


@njit(cache=True)
def action_rule(u, u_mid, a_mid, gain):
    """The action of the force ``u`` [N]: ``a_mid + (u - u_mid) / gain``, the inverse of
    :func:`force_rule`."""
    return a_mid + (u - u_mid) / gain


@njit(cache=True)
def box_rule(a, low, high):
    """The action ``a`` [-] clipped to the box ``[low, high]``: ``min(max(a, low), high)``."""
    return min(max(a, low), high)


@njit(cache=True)
def clipped_action_rule(u, u_mid, a_mid, gain, low, high):
    """:func:`action_rule` clipped to ``[low, high]`` (:func:`box_rule`)."""
    return box_rule(action_rule(u, u_mid, a_mid, gain), low, high)


@njit(cache=True)
def _clipped_many(u, u_mid, a_mid, gain, low, high, out):
    for i in range(u.size):
        out[i] = clipped_action_rule(u[i], u_mid, a_mid, gain, low, high)


@njit(cache=True)
def _force_many(a, u_mid, a_mid, gain, out):
    for i in range(a.size):
        out[i] = force_rule(a[i], u_mid, a_mid, gain)


@njit(cache=True)
def _action_many(u, u_mid, a_mid, gain, out):
    for i in range(u.size):
        out[i] = action_rule(u[i], u_mid, a_mid, gain)


_FORCE = entry_point(force_rule, 1.0, 1.0, 1.0, 1.0)
_ACTION = entry_point(action_rule, 1.0, 1.0, 1.0, 1.0)
_CLIPPED = entry_point(clipped_action_rule, 1.0, 1.0, 1.0, 1.0, -1.0, 1.0)


def _map(scalar: Any, loop: Any, x: Any, consts: tuple[float, ...]) -> Any:
    """``scalar`` on a number (a float back), ``loop`` on each element of an array."""
    if type(x) is float:
        return scalar(x, *consts)
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0:
        return np.float64(scalar(float(arr), *consts))
    flat = np.ascontiguousarray(arr).reshape(-1)
    out = np.empty_like(flat)
    loop(flat, *consts, out)
    return out.reshape(arr.shape)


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

    @property
    def consts(self) -> tuple[float, float, float]:
        """``(u_mid [N], a_mid [-], gain [N])``: the arguments of :func:`force_rule` and
        :func:`action_rule` after the action or force."""
        return self._u_mid, self._a_mid, self._gain

    @classmethod
    def of(cls, params: ACCParams, low: float = -1.0, high: float = 1.0) -> ForceMap:
        """The map of the input limits of ``params`` from the action interval ``[low, high]``."""
        return cls(float(params.u_min), float(params.u_max), float(low), float(high))

    def force(self, action: float | np.ndarray) -> float | np.ndarray:
        """Force [N] of an action or an array of them (linear; outside the bounds maps
        outside the input limits)."""
        return _map(_FORCE, _force_many, action, self.consts)

    def action(self, u: float | np.ndarray, clip: bool = False) -> float | np.ndarray:
        """Action of a force ``u`` [N] or an array of them, the inverse of :meth:`force`;
        ``clip`` to the action bounds."""
        if not clip:
            return _map(_ACTION, _action_many, u, self.consts)
        return _map(_CLIPPED, _clipped_many, u, (*self.consts, self.low, self.high))


_NUMERIC_KINDS = frozenset("fiu")
"""The numpy dtype kinds an action may have: float, signed and unsigned integer (not bool,
complex, strings, bytes or objects)."""


def _numeric_array(action: Any, what: str, expected: str) -> np.ndarray:
    """``action`` as a numpy array of a float or integer dtype, else an ``InputError``."""
    if isinstance(action, (str, bytes)):
        raise InputError(f"{what}={action!r} is a string: expected {expected}")
    try:
        arr = np.asarray(action)
    except (TypeError, ValueError) as exc:  # a ragged sequence
        raise InputError(
            f"{what}={action!r} is not an array of numbers: expected {expected}"
        ) from exc
    if arr.dtype.kind not in _NUMERIC_KINDS:
        raise InputError(
            f"{what}={action!r} has dtype {arr.dtype} (not a float or integer dtype): "
            f"expected {expected}"
        )
    return arr


def scalar_action(
    action: Any, expected: str = "a number in [-1, 1]", shape: tuple[int, ...] = (1,)
) -> float:
    """The single finite number an action holds, as a float.

    Accepted: a numpy array of a float or integer dtype whose shape is the action space's
    ``shape`` (Gymnasium's convention: ``Box(shape=(1,))`` takes ``(1,)`` arrays) or ``()``
    (a 0-d array or numpy scalar, as ``SyncVectorEnv`` passes the rows of ``(n,)``
    actions); a Python ``float`` or ``int``; a list or tuple that makes such an array.

    Args:
        action: The action.
        expected: What a valid action is, for the error message (e.g. ``"a number in
            [-1, 1]"``).
        shape: The shape of the action space.

    Raises:
        InputError: The action is a string, a bool, of a non-numeric dtype (object,
            complex, bool, str), of another shape (e.g. ``(1, 1)`` or ``(2,)``), or NaN
            or infinite; the message names the action and the expected shape.
    """
    if type(action) is float:  # the lean paths: an already-scalar action,
        a = action
    elif (
        type(action) is np.ndarray
        and action.dtype.kind == "f"
        and (action.shape == shape or action.ndim == 0)
    ):
        a = float(action.item())  # or one float element (float32 -> float64 is exact)
    else:
        full = f"{expected} as an array of shape {shape} (or a single number)"
        if type(action) is int:
            arr = np.asarray(float(action))
        else:
            arr = _numeric_array(action, "action", full)
        if arr.shape != shape and arr.ndim != 0:
            raise InputError(f"action={action!r} has shape {arr.shape}: expected {full}")
        a = float(arr.item())
    if not math.isfinite(a):
        raise InputError(f"action={action!r} is not finite: expected {expected}")
    return a


def batch_actions(actions: Any, n: int, expected: str = "numbers in [-1, 1]") -> np.ndarray:
    """The actions of ``n`` environments of a ``Box(shape=(1,))`` each, as float64 ``(n,)``.

    Accepted: a numpy array (or a list that makes one) of a float or integer dtype of
    shape ``(n, 1)`` (Gymnasium's batched space) or ``(n,)`` (one number per environment,
    which ``SyncVectorEnv`` also accepts: each row is a 0-d action). Finiteness is checked
    by the caller (an environment that is being reset ignores its action).

    Args:
        actions: The actions.
        n: The number of environments.
        expected: What a valid action is, for the error message.

    Raises:
        InputError: A string, a non-numeric dtype (object, complex, bool, str) or another
            shape (e.g. ``(n, 2)`` or ``(1, n)``); the message names the actions and the
            expected shape.
    """
    if type(actions) is np.ndarray and actions.dtype.kind == "f":
        arr = actions  # the lean path: a float array
    else:
        arr = _numeric_array(actions, "actions", f"{expected}, an array of shape ({n}, 1)")
    if arr.shape != (n, 1) and arr.shape != (n,):
        raise InputError(
            f"actions={actions!r} have shape {arr.shape}: expected {expected}, an array of "
            f"shape ({n}, 1) (or ({n},))"
        )
    return arr.astype(np.float64, copy=False).reshape(n)
