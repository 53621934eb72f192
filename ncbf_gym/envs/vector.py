"""N ACC environments as arrays: a batched Gymnasium ``VectorEnv``.

:class:`ACCVectorEnv` steps ``num_envs`` copies of :class:`~ncbf_gym.envs.acc.ACCEnv` with
one batched call of :func:`ncbf_gym.dynamics.step` per step. Per environment it is the
same as ``ACCEnv`` under ``gym.make`` (``TimeLimit`` included) in a ``SyncVectorEnv``: the
same seeds (``seed + i`` for environment ``i``), the same random draws, the same
observations, rewards, terminations, truncations and info values, bit for bit
(``tests/test_vector.py``), in each of Gymnasium 1.1+'s autoreset modes (next-step, the
default; same-step; disabled).

Lead profiles are read from tables of ``max_episode_steps + 1`` speeds and distances
(:meth:`ncbf_gym.lead.LeadProfile.table`): one table for each deterministic profile,
computed once; one per environment and episode for random and callable profiles (about
10 kB per environment at 300 steps).
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit, prange

from ncbf_gym.actions import batch_actions, force_rule
from ncbf_gym.core.model import CHUNK, THREADS_FROM, model_of, period
from ncbf_gym.envs.acc import ACCEnv, _draw
from ncbf_gym.envs.task import (
    EPISODE_COST,
    clip_rule,
    collision_rule,
    cost_rule,
    observe_rule,
    reward_rule,
)
from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.lead import CallableLead, RandomLead, make_lead

__all__ = ["ACCVectorEnv", "AUTORESET_MODES", "check_autoreset_mode"]

_CHUNK = 1000
"""Table length [steps] when there is no ``max_episode_steps``; tables grow by doubling."""
_EPISODE_COST_MASK = sys.intern("_" + EPISODE_COST)
"""The mask name of :data:`~ncbf_gym.envs.task.EPISODE_COST` in the vector ``info``, made
once and interned (as ``ncbf_gym.sb3`` makes its mask names), so that a lookup matches it
by identity."""


AUTORESET_MODES = {
    "next_step": AutoresetMode.NEXT_STEP,
    "same_step": AutoresetMode.SAME_STEP,
    "disabled": AutoresetMode.DISABLED,
}
"""The autoreset modes ``ACCVectorEnv`` supports, all of Gymnasium's, by name (their
values ``"NextStep"``, ... and ``AutoresetMode`` members are accepted too)."""


@njit(cache=True)
def _step_range(lo, hi, a, resets, state, k, rows, lead_v, lead_d, limits, m, dt, rules, fm, out):
    """One step of the environments ``lo:hi`` (see :func:`_step_all`); returns how many
    of the stepped ones got a non-finite gap (a lead table with a non-finite distance)."""
    u_mid, a_mid, gain = fm
    length, max_steps = limits
    v, z = state
    v1, z1, vl1, k1, reward, cost, collision, truncated, clipped, u_out, t_out, obs = out
    bad = 0
    for i in range(lo, hi):
        ai = a[i]
        if not math.isfinite(ai):  # only an environment being reset may have one
            ai = 0.0
        ac, cl = clip_rule(ai)
        u = force_rule(ac, u_mid, a_mid, gain)
        ki = k[i]
        row = rows[i]
        vn, dist = period(v[i], u, dt, m)
        zn = z[i] + lead_d[row, min(ki, length - 1)] - dist
        kn = ki + 1
        vln = lead_v[row, min(kn, length)]
        v1[i], z1[i], vl1[i], k1[i] = vn, zn, vln, kn
        v_obs, z_obs = observe_rule(vn, zn, rules)
        obs[i, 0], obs[i, 1], obs[i, 2] = v_obs, z_obs, vln
        if resets[i]:  # next-step autoreset: reset after this, its action unused
            reward[i], cost[i], u_out[i], t_out[i] = 0.0, 0.0, 0.0, 0.0
            collision[i], truncated[i], clipped[i] = False, False, False
        else:
            reward[i] = reward_rule(vn, u, rules)
            cost[i] = cost_rule(zn, rules)
            collision[i] = collision_rule(zn)
            truncated[i] = max_steps > 0 and kn >= max_steps
            u_out[i], t_out[i], clipped[i] = u, kn * dt, cl
            if not math.isfinite(zn):
                bad += 1
    return bad


@njit(cache=True)
def _step_all(a, resets, state, k, rows, lead_v, lead_d, limits, m, dt, rules, fm, out):
    """One step of every environment, one thread: the task's rules
    (:mod:`ncbf_gym.envs.task`) and the exact flow (:func:`ncbf_gym.core.model.period`) of
    each, into the arrays of ``out`` (``v1, z1, v_lead1, k1, reward, cost, collision,
    truncated, action_clipped, u, t, obs``)."""
    return _step_range(
        0, a.size, a, resets, state, k, rows, lead_v, lead_d, limits, m, dt, rules, fm, out
    )


@njit(cache=True, parallel=True)
def _step_all_threads(a, resets, state, k, rows, lead_v, lead_d, limits, m, dt, rules, fm, out):
    """:func:`_step_all` on numba's threads, in chunks of ``CHUNK`` environments."""
    n = a.size
    bad = 0
    for c in prange((n + CHUNK - 1) // CHUNK):
        lo, hi = c * CHUNK, min(n, (c + 1) * CHUNK)
        bad += _step_range(
            lo, hi, a, resets, state, k, rows, lead_v, lead_d, limits, m, dt, rules, fm, out
        )
    return bad


class ACCVectorEnv(VectorEnv):
    """``num_envs`` ACC environments stepped as arrays.

    Observation, action, reward, termination and ``info`` keys are those of
    :class:`~ncbf_gym.envs.acc.ACCEnv`, batched: observations ``(num_envs, 3)`` float32,
    actions ``(num_envs, 1)`` in ``[-1, 1]`` (or ``(num_envs,)``; any other shape, a string
    or a non-numeric dtype raises ``InputError``; an action outside ``[-1, 1]`` is clipped
    to it and flagged in ``action_clipped``, as in ``ACCEnv``), and ``info`` as Gymnasium
    vector envs shape it (an array per key and a boolean mask ``"_key"`` of the
    environments that have it).
    What happens after an environment terminates or truncates is Gymnasium's
    ``autoreset_mode`` (``metadata["autoreset_mode"]``, also :attr:`autoreset_mode`):

    * ``"next_step"`` (default): on the next step that environment is reset (its action is
      ignored, its reward is 0) and its ``info`` holds only ``t``.
    * ``"same_step"``: it is reset within the step that ended it; the step returns the new
      episode's first observation, ``info["final_obs"]`` (an object array of the ending
      observations, mask ``"_final_obs"``) and ``info["final_info"]`` (the ending step's
      ``info`` keys as arrays with their masks, mask ``"_final_info"``); the top-level keys
      of that environment are its reset ``info`` (``t`` = 0).
    * ``"disabled"``: nothing is reset; ``reset(options={"reset_mask": mask})`` resets the
      environments of ``mask`` (a boolean array), and stepping an ended environment
      without it raises ``InputError``.

    Args:
        num_envs: Number of environments (>= 1).
        v0, z0, params, render_mode: As for ``ACCEnv``, shared by every environment.
        lead: A lead profile spec as for ``ACCEnv`` (each environment gets its own copy),
            or a sequence of ``num_envs`` specs, one per environment.
        max_episode_steps: Truncation after this many steps (300 for the registered ids);
            ``None``: no truncation.
        autoreset_mode: ``"next_step"``, ``"same_step"`` or ``"disabled"`` (or a
            ``gymnasium.vector.AutoresetMode`` or its value).

    Raises:
        ConfigError: On an invalid argument.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 10,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        v0: float | None = None,
        z0: float | None = None,
        lead: Any = "constant",
        params: Any = None,
        max_episode_steps: int | None = 300,
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
    ) -> None:
        self.autoreset_mode = check_autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ConfigError(f"num_envs={num_envs!r} is invalid: expected an integer >= 1")
        if num_envs < 1:
            raise ConfigError(f"num_envs={num_envs!r} is invalid: expected an integer >= 1")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ConfigError(
                f"max_episode_steps={max_episode_steps!r} is invalid: expected an integer >= 1 "
                "or None"
            )
        n = int(num_envs)
        specs = list(lead) if isinstance(lead, (list, tuple)) else [lead] * n
        if len(specs) != n:
            raise ConfigError(
                f"lead has {len(specs)} profiles for num_envs={n}: expected one per environment"
            )
        # ACCEnv checks v0, z0, params, render_mode and each lead against the observation.
        first = ACCEnv(v0=v0, z0=z0, lead=specs[0], params=params, render_mode=render_mode)
        self.single = first
        self.params = first.params
        self.task = first.task  # the rules of ACCEnv, applied to arrays
        self.num_envs = n
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, n)
        self.action_space = batch_space(first.action_space, n)
        self.force_map = first.force_map
        self._model = model_of(self.params)

        # Lead profiles: deterministic ones share a table row, random ones get their own.
        self._leads = []
        row_of: dict[Any, int] = {}
        rows = np.empty(n, dtype=np.int64)
        self._row_lead: list[Any] = []
        self._per_episode = np.zeros(n, dtype=bool)  # rows recomputed at each reset
        for i, spec in enumerate(specs):
            profile = make_lead(spec, self.params)
            self.task.check_lead(profile)  # the checks of a single env
            if isinstance(profile, RandomLead | CallableLead):
                profile = copy.deepcopy(profile)
                rows[i] = len(self._row_lead)
                self._row_lead.append(profile)
                self._per_episode[i] = True
            else:
                key = ("name", spec) if isinstance(spec, str) else id(spec)
                if key not in row_of:
                    row_of[key] = len(self._row_lead)
                    self._row_lead.append(profile)
                rows[i] = row_of[key]
            self._leads.append(profile)
        self._rows = rows
        self._length = self.max_episode_steps or _CHUNK
        self._lead_v = np.zeros((len(self._row_lead), self._length + 1))
        self._lead_d = np.zeros((len(self._row_lead), self._length))
        for r, profile in enumerate(self._row_lead):
            self._fill_row(r, profile)

        self._rngs: list[np.random.Generator | None] = [None] * n
        self._v = np.zeros(n)
        self._z = np.zeros(n)
        self._vl = np.zeros(n)
        self._k = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._ended = np.zeros(n, dtype=bool)  # ended and not reset (disabled autoreset)
        self._end_gaps = np.zeros(n)  # [m] gaps after the last step, before any reset
        self._episode_cost = np.zeros(n)  # running totals of info["cost"]
        self._ready = False

    # ------------------------------------------------------------------ lead tables
    def _fill_row(self, r: int, profile: Any) -> None:
        speeds, dists = profile.table(self._length, self.params.dt)
        self.task.check_lead_speed(speeds, 0.0, self.params.dt)
        self._lead_v[r] = speeds
        self._lead_d[r] = dists

    def _grow(self) -> None:
        """Double the table length (only without ``max_episode_steps``)."""
        self._length *= 2
        self._lead_v = np.zeros((len(self._row_lead), self._length + 1))
        self._lead_d = np.zeros((len(self._row_lead), self._length))
        for r, profile in enumerate(self._row_lead):
            self._fill_row(r, profile)

    # ------------------------------------------------------------------ state
    @property
    def acc_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(v [m/s], z [m], v_lead [m/s])`` of every environment, as read-only arrays."""
        self._check_ready("acc_states")
        out = (self._v.view(), self._z.view(), self._vl.view())
        for arr in out:
            arr.flags.writeable = False
        return out

    @property
    def autoreset_mask(self) -> np.ndarray:
        """Which environments the next :meth:`step` resets instead of stepping (a copy)."""
        return self._autoreset.copy()

    @property
    def end_gaps(self) -> np.ndarray:
        """The gaps [m] right after the last :meth:`step`, before a same-step autoreset
        replaced them (a copy; what a wrapper counts for the episodes that just ended)."""
        return self._end_gaps.copy()

    @property
    def leads(self) -> list[Any]:
        """The lead profile of each environment."""
        return list(self._leads)

    def _check_ready(self, what: str) -> None:
        if not self._ready:
            from gymnasium.error import ResetNeeded

            raise ResetNeeded(f"ACCVectorEnv.{what} is undefined before reset()")

    def _obs(self) -> np.ndarray:
        return self.task.observation(self._v, self._z, self._vl)

    def _reset_envs(self, idx: np.ndarray, seeds: Sequence[int | None], options: dict) -> None:
        """Reset the environments ``idx`` as ``ACCEnv.reset`` does, one generator each."""
        single, task = self.single, self.task
        v0_opt, z0_opt = options.get("v0"), options.get("z0")
        for i, seed in zip(idx, seeds, strict=True):
            if seed is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seed)
            rng = self._rngs[i]
            v0, z0 = _pick(v0_opt, i), _pick(z0_opt, i)
            v0 = single.v0 if v0 is None else task.check_v0(v0, InputError)
            v = task.initial_speed(v0, rng)
            z = single.z0 if z0 is None else task.check_z0(z0, InputError)
            profile = self._leads[i]
            profile.reset(rng)
            if self._per_episode[i]:
                self._fill_row(self._rows[i], profile)
            self._v[i], self._z[i] = v, z
        self._k[idx] = 0
        self._episode_cost[idx] = 0.0
        self._vl[idx] = self._lead_v[self._rows[idx], 0]

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every environment; ``seed`` is an int (``seed + i`` each) or one per env.

        ``options`` may hold ``v0`` [m/s] and ``z0`` [m], each a number or one per env, and
        ``reset_mask``, a boolean array of shape ``(num_envs,)`` with a True: then only
        those environments are reset (Gymnasium's convention for disabled autoreset; any
        mode accepts it), the others keep their state, and ``info`` has ``t`` for the reset
        ones only.
        """
        n = self.num_envs
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None:
            return self._reset_mask(mask, seed, options)
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise InputError(f"reset got {len(seeds)} seeds for {n} environments")
        _check_options(options)
        self._reset_envs(np.arange(n), seeds, options)
        self._autoreset[:] = False
        self._ended[:] = False
        self._ready = True
        return self._obs(), {"t": np.zeros(n), "_t": np.ones(n, dtype=bool)}

    def _reset_mask(self, mask: Any, seed: Any, options: dict) -> tuple[np.ndarray, dict[str, Any]]:
        """``reset(options={"reset_mask": mask, ...})``: reset the environments of ``mask``."""
        n = self.num_envs
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
            raise InputError(
                f"options['reset_mask']={mask!r} is invalid: expected a numpy bool array of "
                f"shape ({n},)"
            )
        if not mask.any():
            raise InputError("options['reset_mask'] has no True: expected at least one")
        self._check_ready("reset(options={'reset_mask': ...})")
        _check_options(options)
        idx = np.flatnonzero(mask)
        if seed is None:
            seeds = [None] * idx.size
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + int(i) for i in idx]  # as a full reset seeds environment i
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise InputError(f"reset got {len(seeds)} seeds for {n} environments")
            seeds = [seeds[i] for i in idx]
        self._reset_envs(idx, seeds, options)
        self._autoreset[idx] = False
        self._ended[idx] = False
        return self._obs(), {"t": np.zeros(n), "_t": mask.copy()}

    def reset_envs(self, mask: np.ndarray, seeds: Sequence[int | None] | None = None) -> np.ndarray:
        """Reset the environments of ``mask`` now (same-step autoreset, e.g. for SB3).

        Args:
            mask: Boolean array of shape ``(num_envs,)``: which environments to reset.
            seeds: One seed (or None) per reset environment, in index order.

        Returns:
            The observations of every environment after the resets, ``(num_envs, 3)``.
        """
        self._check_ready("reset_envs()")
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_envs,):
            raise InputError(f"mask has shape {mask.shape}: expected ({self.num_envs},)")
        idx = np.flatnonzero(mask)
        seeds = [None] * idx.size if seeds is None else list(seeds)
        if len(seeds) != idx.size:
            raise InputError(f"reset_envs got {len(seeds)} seeds for {idx.size} environments")
        self._reset_envs(idx, seeds, {})
        self._autoreset[idx] = False
        self._ended[idx] = False
        return self._obs()

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        self._check_ready("step()")
        n = self.num_envs
        a = batch_actions(actions, n)
        if self._ended.any():  # disabled autoreset: the caller must reset them first
            idx = np.flatnonzero(self._ended)[:5].tolist()
            raise InputError(
                f"environments {idx} have ended and autoreset_mode is 'disabled': reset them "
                "with reset(options={'reset_mask': mask}) before stepping"
            )
        resets = self._autoreset
        bad = None if np.isfinite(a).all() else ~np.isfinite(a) & ~resets
        if bad is not None and bad.any():
            idx = np.flatnonzero(bad)[:5].tolist()
            raise InputError(
                f"actions of environments {idx} are not finite ({a[idx].tolist()}): expected "
                "numbers in [-1, 1]"
            )
        if self.max_episode_steps is None and int(self._k.max()) + 1 > self._length:
            self._grow()
        p = self.params
        v1, z1, vl1 = np.empty(n), np.empty(n), np.empty(n)
        k1 = np.empty(n, dtype=np.int64)
        reward, cost, u, t = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        collision = np.empty(n, dtype=bool)
        truncated = np.empty(n, dtype=bool)
        clipped = np.empty(n, dtype=bool)
        obs = np.empty((n, 3), dtype=np.float32)
        out = (v1, z1, vl1, k1, reward, cost, collision, truncated, clipped, u, t, obs)
        step = _step_all_threads if n >= THREADS_FROM else _step_all
        limits = (self._length, -1 if self.max_episode_steps is None else self.max_episode_steps)
        bad = step(
            a,
            resets,
            (self._v, self._z),
            self._k,
            self._rows,
            self._lead_v,
            self._lead_d,
            limits,
            self._model,
            p.dt,
            self.task.rules,
            self.force_map.consts,
            out,
        )
        if bad:
            idx = np.flatnonzero(~np.isfinite(z1) & ~resets)[:5].tolist()
            raise InputError(
                f"the gaps of environments {idx} are not finite after the step: a lead "
                "profile gave a non-finite distance"
            )
        self._v, self._z, self._vl, self._k = v1, z1, vl1, k1
        self._end_gaps = z1.copy()
        if np.any(resets):
            # Next-step autoreset: these environments start over; their action is unused.
            idx = np.flatnonzero(resets)
            self._reset_envs(idx, [None] * idx.size, {})
            obs[idx] = self.task.observation(self._v[idx], self._z[idx], self._vl[idx])
        info: dict[str, Any] = {"t": t, "_t": np.ones(n, dtype=bool)}
        stepped = ~resets
        self._episode_cost += cost
        if np.any(stepped):  # a key is present when some environment has it (Gymnasium)
            info["cost"], info["_cost"] = cost, stepped
            info[EPISODE_COST], info[_EPISODE_COST_MASK] = self._episode_cost.copy(), stepped.copy()
            info["collision"], info["_collision"] = collision.copy(), stepped.copy()
            info["u"], info["_u"] = u, stepped.copy()
            info["action_clipped"], info["_action_clipped"] = clipped, stepped.copy()
        ended = collision | truncated
        mode = self.autoreset_mode
        if mode is AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        elif mode is AutoresetMode.DISABLED:
            self._ended = ended
        elif ended.any():  # same-step: the ended environments start over now
            obs = self._obs()
            info = _same_step_info(info, obs, ended)
            idx = np.flatnonzero(ended)
            self._reset_envs(idx, [None] * idx.size, {})
            t_now = t.copy()  # [s] the reset ones' time is 0, as their reset info's
            t_now[idx] = 0.0
            info["t"], info["_t"] = t_now, np.ones(n, dtype=bool)
            obs = self._obs()
        return obs, reward, collision, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB image per environment (``render_mode="rgb_array"``), as ``ACCEnv``."""
        if self.render_mode is None:
            return None
        self._check_ready("render()")
        states = zip(self._v.tolist(), self._z.tolist(), self._vl.tolist(), strict=True)
        return tuple(_draw(s, self.params, self.single.top_speed) for s in states)


def check_autoreset_mode(mode: Any) -> AutoresetMode:
    """``mode`` as a ``gymnasium.vector.AutoresetMode``.

    Raises:
        ConfigError: ``mode`` is not one of :data:`AUTORESET_MODES` (named with them).
    """
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str) and mode in AUTORESET_MODES:
        return AUTORESET_MODES[mode]
    try:
        return AutoresetMode(mode)
    except (ValueError, TypeError):
        raise ConfigError(
            f"autoreset_mode={mode!r} is invalid: expected one of {list(AUTORESET_MODES)}, "
            f"their values {[m.value for m in AutoresetMode]} or a gymnasium AutoresetMode"
        ) from None


def _check_options(options: dict) -> None:
    unknown = sorted(set(options) - {"v0", "z0"})
    if unknown:
        raise InputError(
            f"unknown reset option(s) {unknown}; valid ones are ['v0', 'z0', 'reset_mask']"
        )


def _same_step_info(info: dict[str, Any], obs: np.ndarray, ended: np.ndarray) -> dict[str, Any]:
    """The ``info`` of a same-step autoreset, as Gymnasium's ``SyncVectorEnv`` shapes it:
    the ended environments' step keys move into ``final_info`` (with their masks), their
    observations into ``final_obs`` (an object array), and the top-level masks keep only
    the environments that go on."""
    n = ended.size
    final: dict[str, Any] = {}
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info["_" + key]
        final[key], final["_" + key] = value.copy(), mask & ended
        if (mask & ~ended).any():  # a key is present when some environment has it
            out[key], out["_" + key] = value, mask & ~ended
    final_obs = np.full(n, None, dtype=object)
    for i in np.flatnonzero(ended):
        final_obs[i] = obs[i].copy()
    out["final_obs"], out["_final_obs"] = final_obs, ended.copy()
    out["final_info"], out["_final_info"] = final, ended.copy()
    return out


def _pick(value: Any, i: int) -> Any:
    """Element ``i`` of a per-env option, or the option itself when it is a number."""
    if value is None or np.ndim(value) == 0:
        return value
    arr = np.asarray(value)
    return arr.reshape(-1)[i].item()
