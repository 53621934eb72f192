"""stable-baselines3 on the batched environments: an SB3 ``VecEnv`` over ``ACCVectorEnv``.

SB3 algorithms take an SB3 ``VecEnv``, whose episodes reset in the step that ends them
(the final observation in ``info["terminal_observation"]``); Gymnasium 1.x vector envs
reset on the next step. :class:`SB3VecEnv` bridges the two for
:class:`~ncbf_gym.envs.vector.ACCVectorEnv`, with or without a
:class:`~ncbf_gym.wrappers.VectorSafetyFilterWrapper`, so that PPO trains on the batched
environment directly::

    from stable_baselines3 import PPO
    from ncbf_gym import ACCVectorEnv, VectorSafetyFilterWrapper
    from ncbf_gym.sb3 import SB3VecEnv

    venv = SB3VecEnv(VectorSafetyFilterWrapper(ACCVectorEnv(16, lead="random")))
    PPO("MlpPolicy", venv, seed=0).learn(100_000)

Per environment it is the same as SB3's ``DummyVecEnv`` of ``gym.make`` envs of the same
id: seeds (``seed + i``), observations, rewards, dones and the info values, bit for bit
(``tests/test_sb3.py``). ``infos[i]`` holds the keys that environment ``i`` had this step,
as Python scalars, plus ``TimeLimit.truncated`` and, at an episode's end,
``terminal_observation``.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from ncbf_gym.errors import ConfigError

__all__ = ["SB3VecEnv"]


@functools.cache
def _mask_of(key: str) -> str:
    """The name of ``key``'s mask in Gymnasium's vector ``info``, interned: the same string
    object as the filter's mask names (``wrappers``), so that a lookup matches it by
    identity instead of comparing the characters."""
    return sys.intern("_" + key)


@functools.lru_cache(maxsize=64)
def _row_dicts(keys: tuple[Any, ...]) -> Callable[[list[list[Any]]], list[dict[Any, Any]]]:
    """``rows(columns)``: one dict ``{keys[j]: columns[j][i]}`` per row ``i``.

    The function is generated (the way ``dataclasses`` generates ``__init__``), with the
    key objects themselves bound as closure variables: each row's dict is a copy of a dict
    of those keys (one allocation at its final size) whose values are then stored key by
    key, each store finding its key by identity. With the 35 keys of a filtered env that
    took 104k fewer instructions per step of 16 environments (counted with callgrind)
    than ``dict(zip(keys, row))``, which makes a pair tuple per key and grows the dict as
    it goes; a dict display, which CPython builds in chunks of 16 keys merged one into the
    next, took as many as ``dict(zip(...))``, and string literals in the source (not
    interned when they hold a ``/``) cost a comparison of the characters per store.
    """
    names = [f"v{j}" for j in range(len(keys))]
    bound = [f"k{j}" for j in range(len(keys))]
    stores = "".join(f"            d[{k}] = {n}\n" for k, n in zip(bound, names, strict=True))
    source = (
        f"def make(template, {''.join(k + ', ' for k in bound)}):\n"
        "    def rows(columns):\n"
        "        out = []\n"
        f"        for {''.join(n + ', ' for n in names)}in zip(*columns, strict=True):\n"
        "            d = template.copy()\n"
        f"{stores}"
        "            out.append(d)\n"
        "        return out\n"
        "    return rows\n"
    )
    namespace: dict[str, Any] = {}
    exec(compile(source, f"<SB3VecEnv rows of {len(keys)} keys>", "exec"), namespace)
    return namespace["make"](dict.fromkeys(keys), *keys)


class SB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a Gymnasium vector env with ``reset_envs(mask)``.

    Args:
        venv: An :class:`~ncbf_gym.envs.vector.ACCVectorEnv`, possibly inside a
            :class:`~ncbf_gym.wrappers.VectorSafetyFilterWrapper`.

    Raises:
        ConfigError: ``venv`` cannot reset single environments (no ``reset_envs``).
    """

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        if not callable(getattr(venv, "reset_envs", None)):
            raise ConfigError(
                f"SB3VecEnv needs a vector env with reset_envs(mask) (ACCVectorEnv or "
                f"VectorSafetyFilterWrapper); {type(venv).__name__} has none"
            )
        self.venv = venv  # before VecEnv.__init__, which reads render_mode through get_attr
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options and self._options[0] else None
        obs, _ = self.venv.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs, -1)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos = self._infos(info, terminated, truncated)
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
            obs = self.venv.reset_envs(dones)
        return obs, reward.astype(np.float32), dones, infos

    def _infos(self, info: dict, terminated: np.ndarray, truncated: np.ndarray) -> list[dict]:
        """Per-environment dicts of Python scalars from Gymnasium's vector ``info``."""
        n = self.num_envs
        everywhere: list[str] = []  # keys every environment has
        masked: list[str] = []  # keys some environments have
        full: dict[int, bool] = {}  # mask.all() by mask object: keys often share a mask
        for key in [k for k in info if k[0] != "_"]:
            mask = info.get(_mask_of(key))
            if mask is None:
                everywhere.append(key)
                continue
            ok = full.get(id(mask))
            if ok is None:  # count_nonzero: a fraction of the cost of .all() on 16 flags
                ok = full[id(mask)] = np.count_nonzero(mask) == mask.size
            (everywhere if ok else masked).append(key)
        columns = [info[key].tolist() for key in everywhere]
        everywhere.append("TimeLimit.truncated")
        columns.append((truncated & ~terminated).tolist())
        infos = _row_dicts(tuple(everywhere))(columns)
        for key in masked:
            listed, present = info[key].tolist(), info[_mask_of(key)].tolist()
            for i in range(n):
                if present[i]:
                    infos[i][key] = listed[i]
        return infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The vector env's attribute, once per selected index (all envs share it)."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise ConfigError(
            f"SB3VecEnv cannot set {attr_name!r} per environment: the environments are one "
            "batched object; set it on the vector env itself"
        )

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any):
        """Call a method of the vector env once; its result for each selected index."""
        result = getattr(self.venv, method_name)(*args, **kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        """Always False: the batched environments are not ``gym.Wrapper`` stacks."""
        return [False for _ in self._get_indices(indices)]
