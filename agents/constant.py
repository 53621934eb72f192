"""Constant-action agents: full throttle, full braking, coasting, or any fixed action."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ncbf_gym.agents.base import Agent, observation
from ncbf_gym.errors import ConfigError
from ncbf_gym.params import ACCParams

__all__ = ["ConstantAgent", "FullThrottle"]


class ConstantAgent(Agent):
    """Always the same action.

    The harshest nominal for a safety filter: with ``action=1`` (full throttle, ``ca M g``)
    the ego accelerates towards its top speed whatever the gap.

    Args:
        action: The action, in ``[-1, 1]`` (``1``: full throttle, ``-1``: full braking).
        params: Model parameters (unused; for a uniform signature).

    Raises:
        ConfigError: ``action`` is not a number in ``[-1, 1]``.
    """

    name = "constant"

    def __init__(self, action: float = 1.0, params: ACCParams | dict | None = None) -> None:
        super().__init__(params)
        if isinstance(action, bool) or not isinstance(action, (int, float, np.number)):
            raise ConfigError(f"ConstantAgent: action={action!r} is invalid: expected a number")
        if not (math.isfinite(action) and -1.0 <= action <= 1.0):
            raise ConfigError(
                f"ConstantAgent: action={action!r} is invalid: expected a value in [-1, 1]"
            )
        self.action = float(action)
        self._action = np.array([self.action], dtype=np.float32)

    def act(self, obs: Any) -> np.ndarray:
        observation(obs)  # a bad observation is an error even when it is not used
        return self._action.copy()

    def __repr__(self) -> str:
        return f"ConstantAgent(action={self.action})"


class FullThrottle(ConstantAgent):
    """Full throttle (action 1, the force ``ca M g``) on every step."""

    name = "full_throttle"

    def __init__(self, params: ACCParams | dict | None = None) -> None:
        super().__init__(1.0, params)

    def __repr__(self) -> str:
        return "FullThrottle()"
