"""The one protocol every policy of ncbf-gym follows.

A policy maps an observation ``[v, z, v_lead]`` (ego speed [m/s], bumper gap [m], lead
speed [m/s], float32, physical units, as :class:`ncbf_gym.ACCEnv` returns it) to an action
in ``[-1, 1]`` (shape ``(1,)``, float32), which the environment maps linearly onto the
input limits ``[-cd M g, ca M g]``.

Two entry points, so that the agents here and stable-baselines3 models are
interchangeable wherever a policy is expected:

* ``act(obs) -> action``: one observation, one action;
* ``predict(observation, state=None, episode_start=None, deterministic=True)
  -> (action, state)``: stable-baselines3's signature (a batch ``(n, 3)`` of observations
  gives a batch ``(n, 1)`` of actions).

``reset(seed)`` starts an episode; a stochastic agent reseeds its generator there, so that
an episode is a deterministic function of the seed.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from ncbf_gym.actions import ForceMap
from ncbf_gym.errors import InputError
from ncbf_gym.params import ACCParams

__all__ = ["Agent", "Policy", "observation", "observations"]


@runtime_checkable
class Policy(Protocol):
    """Anything with stable-baselines3's ``predict`` (an :class:`Agent` or an SB3 model)."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for observations, and the recurrent state (``None`` here)."""
        ...


def observations(obs: Any) -> np.ndarray:
    """One observation ``(3,)`` or a batch ``(n, 3)`` as a finite float64 array.

    Raises:
        InputError: ``obs`` is not numeric, has another shape, or holds a NaN or inf.
    """
    try:
        arr = np.asarray(obs, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"observation {obs!r} is invalid: expected [v, z, v_lead] or a batch (n, 3) of them"
        ) from exc
    if arr.shape != (3,) and not (arr.ndim == 2 and arr.shape[1] == 3):
        raise InputError(
            f"observation of shape {arr.shape} is invalid: expected (3,) [v, z, v_lead] or (n, 3)"
        )
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(np.atleast_2d(arr)))[:5].tolist()
        raise InputError(
            f"observation {obs!r} is invalid: not finite at (row, column) {bad}; expected "
            "finite [v, z, v_lead]"
        )
    return arr


def observation(obs: Any) -> tuple[float, float, float]:
    """``(v [m/s], z [m], v_lead [m/s])`` of one observation, as floats.

    Raises:
        InputError: ``obs`` is not three finite numbers.
    """
    try:
        arr = np.asarray(obs, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"observation {obs!r} is invalid: expected three finite numbers [v, z, v_lead]"
        ) from exc
    if arr.size != 3 or not np.all(np.isfinite(arr)):
        raise InputError(
            f"observation {obs!r} is invalid: expected three finite numbers [v, z, v_lead]"
        )
    return float(arr[0]), float(arr[1]), float(arr[2])


class Agent:
    """Base class of the built-in agents: implement :meth:`act`, get ``predict`` for free.

    Attributes:
        name: Short name of the agent (as :func:`ncbf_gym.agents.make_agent` knows it).
        params: The model parameters the agent was built for.
        force_map: Forces [N] <-> actions ``[-1, 1]`` of ``params``' input limits.
    """

    name = "agent"

    def __init__(self, params: ACCParams | dict | None = None) -> None:
        self.params = ACCParams.coerce(params)
        self.force_map = ForceMap.of(self.params)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode (deterministic agents ignore ``seed``)."""

    def act(self, obs: Any) -> np.ndarray:
        """The action, shape ``(1,)`` float32 in ``[-1, 1]``, for one observation."""
        raise NotImplementedError

    def action_of_force(self, u: float) -> np.ndarray:
        """The action of a force ``u`` [N], clipped to ``[-1, 1]``, as an ``(1,)`` array."""
        return np.array([self.force_map.action(float(u), clip=True)], dtype=np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """stable-baselines3's ``predict``: ``(actions, state)`` for one or a batch of obs.

        Raises:
            InputError: The observation is not ``(3,)`` or ``(n, 3)``, or not finite.
        """
        obs = observations(observation)
        if obs.ndim == 2:
            return np.stack([self.act(o) for o in obs]), state
        return self.act(obs), state

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
