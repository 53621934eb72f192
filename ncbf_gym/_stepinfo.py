"""The ``info`` dict of one step, whose deep copy skips its immutable scalars.

stable-baselines3's ``DummyVecEnv`` deep-copies every env's ``info`` on every step
(``copy.deepcopy(self.buf_infos)``). A generic deep copy visits each key and value
through Python-level dispatch: on ``ACC-NCBF-v0``'s record of 34 keys (numpy scalars
among them) that took 20 us per step, more than the filtered step itself. Every value
the envs and the safety record store is an immutable scalar, so copying the dict and
deep-copying only its other values (what a wrapper added: Monitor's ``episode`` dict, a
``terminal_observation`` array) gives the same result as ``copy.deepcopy``.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

__all__ = ["StepInfo"]

_IMMUTABLE = frozenset(
    {
        float,
        int,
        bool,
        str,
        type(None),
        np.float64,
        np.float32,
        np.int64,
        np.int32,
        np.bool_,
    }
)
"""Types whose instances cannot change: a deep copy may share them."""


class StepInfo(dict):
    """A ``dict`` (the ``info`` of a step) whose ``copy.deepcopy`` shares its immutable
    scalars instead of copying them one by one; other values are deep-copied as usual.

    It is a plain ``dict`` in every other way (``isinstance(info, dict)``, equality,
    pickling, ``copy.copy``).
    """

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any]) -> StepInfo:
        out = StepInfo(self)
        memo[id(self)] = out
        if not _IMMUTABLE.issuperset(map(type, self.values())):
            for key, value in self.items():
                if type(value) not in _IMMUTABLE:
                    out[key] = copy.deepcopy(value, memo)
        return out
