"""Safety-filter wrapper: certify every action of any policy with :class:`SafetyFilter`.

``SafetyFilterWrapper(env)`` works with any environment whose ``unwrapped`` exposes
``acc_state`` (``(v, z, v_lead)`` [m/s, m, m/s]) and ``params`` (an
:class:`~ncbf_gym.params.ACCParams`) and whose action space is a one-dimensional ``Box``
mapped linearly from its bounds onto the input limits ``[-cd M g, ca M g]`` (true for
:class:`~ncbf_gym.envs.acc.ACCEnv`, also under ``RescaleAction``).

Each step: the policy's action -> clipped to the action Box -> its force ``u_nominal`` [N]
-> ``SafetyFilter.certify`` -> ``u_safe`` -> the action of ``u_safe`` -> ``env.step``. An
action within the Box that the filter leaves alone is passed on unchanged, bit for bit; a
clipped or corrected one is passed as float64, so that the force the environment applies
equals ``u_safe`` to ~1e-12 N.

The record each step writes into ``info`` (the per-step ``safety/...`` keys and the running
episode totals, with their units and types) and the JSON lines of the intervention log are
defined in :mod:`ncbf_gym.filter.record`, the one place that lists them; consumers read them
through it (:func:`ncbf_gym.filter.record.read`,
:data:`ncbf_gym.filter.record.INTERVENED`, ...). The
episode totals are running totals of the episode so far, on every step, so that the last
step of an episode carries them whatever ends it (termination, a ``TimeLimit`` inside or
outside this wrapper), for ``gymnasium.wrappers.RecordEpisodeStatistics`` and
``stable_baselines3.common.monitor.Monitor(env, info_keywords=EPISODE_KEYS)``.

With ``log_path``, every step where the filter intervened or the QP was infeasible is
appended to that file as one JSON object per line (:data:`ncbf_gym.filter.record.LOG_FIELDS`),
readable with ``pandas.read_json(path, lines=True)``. Give each environment its own file.
The wrapper checks when it is built that the file can be written (a ``ConfigError`` naming
the path and the reason otherwise: a missing folder, a directory, no permission) and opens
it, for appending, at the first line it writes.

Actions: those of ``ACC-v0`` (:func:`ncbf_gym.actions.scalar_action`): an array of the
Box's shape, of a float or integer dtype, or a single number; a string, another shape, a
non-numeric dtype, NaN or infinity raises ``InputError`` naming the action and the expected
shape. An action outside the Box is clipped to it, as Gymnasium's ``ClipAction`` does,
before the filter sees it: ``info["action_clipped"]`` is True exactly then, the record
keeps the action as it came (:data:`~ncbf_gym.filter.record.ACTION_RAW`) and the force of
the clipped one (:data:`~ncbf_gym.filter.record.U_NOMINAL`), and the clipping alone is not
an intervention (the filter corrects the force of the clipped action, if at all).
"""

from __future__ import annotations

import inspect
import math
import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from ncbf_gym._stepinfo import StepInfo
from ncbf_gym.actions import ForceMap, batch_actions, scalar_action
from ncbf_gym.errors import ConfigError, InputError, check_keywords
from ncbf_gym.filter import INTERVENTION_TOL, SafetyFilter, record
from ncbf_gym.filter.backends import QPBackend
from ncbf_gym.filter.presets import FILTERS, UNSET, check_preset, preset_arguments
from ncbf_gym.filter.record import EPISODE_KEYS, STEP_KEYS, EpisodeTotals, VectorTotals
from ncbf_gym.params import ACCParams

__all__ = [
    "SafetyFilterWrapper",
    "VectorSafetyFilterWrapper",
    "FilteredEnv",
    "wrap_filter",
    "STEP_KEYS",
    "EPISODE_KEYS",
]

_MASKS = {key: sys.intern("_" + key) for key in record.KEYS}
"""The name of each record key's mask in Gymnasium's vector ``info``, made once and
interned (the same objects as ``ncbf_gym.sb3``'s, so that its lookups match by identity)."""
_FILTER_OPTIONS = (
    "hocbf_gains",
    "headway_time",
    "headway_gain",
    "guard_gain",
    "lead_decel",
    "barrier_options",
    "on_failure",
)
WRAPPER_OPTIONS = (
    "preset",
    "barrier",
    "guard",
    "clf",
    "solver",
    "log_path",
    "time_solver",
    *_FILTER_OPTIONS,
)
"""Every keyword argument of :class:`SafetyFilterWrapper` after ``env``."""


def _check_options(owner: str, filter_options: dict, valid: tuple[str, ...]) -> None:
    """An ``UnknownKeywordError`` (a ``ConfigError`` and a ``TypeError``) naming the unknown
    ones of ``filter_options`` and the valid ones."""
    check_keywords(owner, set(filter_options) - set(_FILTER_OPTIONS), valid)


def _fit(owner: str, unwrapped: Any, space: Any) -> tuple[ACCParams, float, float]:
    """The env's ``ACCParams`` and its action bounds, or a ``ConfigError`` saying why not."""
    params = getattr(unwrapped, "params", None)
    if not isinstance(params, ACCParams):
        raise ConfigError(
            f"{owner} needs env.unwrapped.params to be an ACCParams; "
            f"{type(unwrapped).__name__}.params is {params!r}"
        )
    if not isinstance(space, spaces.Box) or space.shape not in ((1,), ()):
        raise ConfigError(
            f"{owner} needs a one-dimensional Box action space (a force); got {space!r}"
        )
    lo, hi = float(np.ravel(space.low)[0]), float(np.ravel(space.high)[0])
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ConfigError(f"{owner} needs finite action bounds low < high; got [{lo}, {hi}]")
    return params, lo, hi


def _check_log_path(path: str) -> None:
    """A ``ConfigError`` naming ``path`` and the reason if it cannot be appended to.

    Opens the file for appending and closes it at once; a file that did not exist is
    removed again, so that, as before, the log appears with its first line.
    """
    existed = os.path.lexists(path)
    try:
        if os.path.isdir(path):
            raise IsADirectoryError(21, "Is a directory")
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    except OSError as exc:
        folder = os.path.dirname(os.path.abspath(path))
        if isinstance(exc, IsADirectoryError):
            reason = "it is a directory"
        elif isinstance(exc, FileNotFoundError | NotADirectoryError) and not os.path.isdir(folder):
            reason = f"its folder {folder!r} does not exist (or is not a directory)"
        elif isinstance(exc, PermissionError):
            reason = "permission denied"
        else:
            reason = exc.strerror or str(exc)
        raise ConfigError(
            f"log_path={path!r} cannot be written: {reason}; expected a file in an existing, "
            "writable folder"
        ) from None
    os.close(fd)
    if not existed:
        os.remove(path)


class SafetyFilterWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Project every action onto the safe inputs of the ACC model before the env sees it.

    Args:
        env: The environment (its ``unwrapped`` must expose ``acc_state`` and ``params``).
        barrier: ``"ncbf_implicit"`` (the default preset's), ``"ncbf"`` (the paper),
            ``"hocbf"``, ``"headway"`` or ``"none"``; replaces the preset's (default: the
            preset's).
        guard: ``"sampled"`` (the sampled-data guard for the declared lead), ``"braking"``
            (the continuous-time guard) or ``None`` (no guard); replaces the preset's
            (default: the preset's).
        clf: Add the relaxed CLF row (off by default: a safe action passes untouched).
        solver: ``"analytic"`` (exact, default), ``"proxsuite"``, a qpsolvers name or a
            :class:`~ncbf_gym.filter.backends.QPBackend` instance (recorded in the env spec by
            its name).
        log_path: File to append one JSON line per intervention to (``None``: no log);
            checked for writing here, created at the first line.
        time_solver: Report the solve wall time in :data:`~ncbf_gym.filter.record.SOLVE_TIME`;
            off by default so that ``info`` is a deterministic function of the seed and the
            actions
            (``gymnasium.utils.env_checker.check_env`` compares step infos exactly).
        preset: A filter preset (:data:`ncbf_gym.filter.presets.FILTERS`, not ``none``):
            its ``barrier`` and ``guard``; default ``"ncbf"`` (the implicit NCBF row soft
            below the sampled guard).
        **filter_options: Passed to :class:`~ncbf_gym.filter.SafetyFilter`:
            ``hocbf_gains``, ``headway_time``, ``headway_gain``, ``guard_gain``,
            ``lead_decel`` (the lead's declared worst-case deceleration [m/s^2], default
            ``cd g``), ``barrier_options``, ``on_failure``.

    Raises:
        ConfigError: The env does not fit (no ``acc_state`` or ``params``, an action space
            that is not a one-dimensional finite ``Box``), an unknown filter name or
            option (the message lists the valid ones), or a ``log_path`` that cannot be
            written (the message names it and why).
    """

    def __init__(
        self,
        env: gym.Env,
        barrier: str | None = None,
        guard: str | None = UNSET,
        clf: bool = False,
        solver: str | QPBackend = "analytic",
        *,
        log_path: str | os.PathLike | None = None,
        time_solver: bool = False,
        preset: str | None = None,
        **filter_options: Any,
    ) -> None:
        log_path = None if log_path is None else os.fspath(log_path)
        chosen = preset_arguments(preset, barrier, guard)
        barrier, guard = chosen["barrier"], chosen["guard"]
        gym.utils.RecordConstructorArgs.__init__(
            self,
            preset=preset,
            barrier=barrier,
            guard=guard,
            clf=clf,
            # A QPBackend instance (it may hold a module) is recorded by its name.
            solver=solver if isinstance(solver, str) else getattr(solver, "name", "custom"),
            log_path=log_path,
            time_solver=time_solver,
            **filter_options,
        )
        gym.Wrapper.__init__(self, env)
        inner = env
        while isinstance(inner, gym.Wrapper | FilteredEnv):
            if isinstance(inner, SafetyFilterWrapper | FilteredEnv):
                raise ConfigError(
                    "the env is already wrapped in a SafetyFilterWrapper: two filters would "
                    "write the same safety/ info keys"
                )
            inner = inner.env
        unwrapped = env.unwrapped
        name = type(unwrapped).__name__
        if inspect.getattr_static(unwrapped, "acc_state", None) is None:
            raise ConfigError(
                f"SafetyFilterWrapper needs an env whose unwrapped exposes acc_state = "
                f"(v, z, v_lead); {name} has none (use ncbf_gym.envs.ACCEnv or add it)"
            )
        params, lo, hi = _fit("SafetyFilterWrapper", unwrapped, env.action_space)
        _check_options("SafetyFilterWrapper", filter_options, WRAPPER_OPTIONS)
        self.params = params
        self.preset = preset
        self._config = {
            "barrier": barrier,
            "guard": guard,
            "clf": clf,
            "solver": solver,
            **filter_options,
        }
        self.safety_filter = SafetyFilter(params=params, **self._config)
        self.time_solver = bool(time_solver)
        if log_path is not None:
            _check_log_path(log_path)
        self.log_path = log_path
        self._log_file = None
        self.force_map = ForceMap.of(params, lo, hi)  # this action space -> forces [N]
        self._lo, self._hi = lo, hi
        self._expected = f"an action in [{lo}, {hi}]"
        self._shape = env.action_space.shape
        self._inner = unwrapped
        self._bind_solver()
        self.episode = -1  # index of the current episode (0 after the first reset)
        self._k = 0  # step index within the episode
        self._totals = EpisodeTotals(params.a0)
        self.last_status = "optimal"
        """The filter's status at the last step, as text: the record holds its code
        (:data:`~ncbf_gym.filter.record.SOLVER_STATUS`); a failed numeric solve's text keeps
        the reason (``"failed: <reason>"``)."""

    # ------------------------------------------------------------------ mapping
    def action_to_force(self, action: float) -> float:
        """Force [N] of an action of this wrapper's action space (linear, no clipping)."""
        return self.force_map.force(float(action))

    def force_to_action(self, u: float) -> float:
        """Action of a force [N], clipped to the action bounds (the inverse map)."""
        return self.force_map.action(float(u), clip=True)

    # ------------------------------------------------------------------ episode totals
    @property
    def episode_statistics(self) -> dict[str, float | int | bool]:
        """The episode totals so far (the ``EPISODE_KEYS`` of ``info``)."""
        return self._totals.as_dict()

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.episode += 1
        self._k = 0
        self._totals.restart(float(self.env.unwrapped.acc_state[1]))
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        a_raw = scalar_action(action, self._expected, self._shape)
        inner = self._inner
        v, z, v_lead = inner.acc_state
        rule = self._rule
        if (
            rule is not None
            and type(v) is float
            and type(z) is float
            and type(v_lead) is float
            and v >= 0.0
            and v_lead >= 0.0
            and math.isfinite(v + z + v_lead)
        ):
            # The lean path (analytic backend, float state): the compiled rule of one
            # action, the numbers of certify() and of the vector wrapper in one call.
            (
                clipped, a, u_nom, u_safe, a_safe, correction, intervened,
                feasible, slack, barrier, guard, code, relaxation,
            ) = rule(*self._rule_args, a_raw, v, z, v_lead)  # fmt: skip
            active = record.ACTIVE_CODES[code]
            if feasible:
                status, status_code = "optimal", record.OPTIMAL
            else:
                status, status_code = "infeasible", record.INFEASIBLE
            fallback, failed, solve_time = not feasible, False, 0.0
        else:
            lo, hi = self._lo, self._hi
            clipped = a_raw < lo or a_raw > hi  # clipped to the Box, as ClipAction does
            a = lo if a_raw < lo else (hi if a_raw > hi else a_raw)
            u_nom = self.force_map.force(a)  # [N]
            res = self.safety_filter.certify(v, z, v_lead, u_nom)
            u_safe, feasible, slack = float(res.u), bool(res.feasible), float(res.slack)
            barrier, guard, active = float(res.barrier), float(res.guard), str(res.active)
            status, fallback = str(res.status), bool(res.fallback)
            relaxation = float(res.relaxation)
            failed = status.startswith("failed")
            status_code = status
            solve_time = float(res.solve_time) if self.time_solver else 0.0
            a_safe = a if u_safe == u_nom else self.force_map.action(u_safe, clip=True)
            correction = u_safe - u_nom
            intervened = abs(correction) > INTERVENTION_TOL
        self.last_status = status
        if u_safe == u_nom and not clipped:  # left alone: the action goes on as it came
            obs, reward, terminated, truncated, info = self.env.step(action)
        else:
            obs, reward, terminated, truncated, info = self.env.step(
                np.array([a_safe]) if self._shape == (1,) else np.full(self._shape, a_safe)
            )
        if record.has_record(info):
            raise ConfigError(
                "the env's info already has safety/ keys: is there a second safety filter "
                "inside this SafetyFilterWrapper?"
            )
        if type(info) is not StepInfo:  # another env's dict: the record's cheap deep copy
            info = StepInfo(info)
        # Clipped here, or (an env's own flag) by the env itself.
        info["action_clipped"] = clipped or bool(info.get("action_clipped", False))
        relaxed = relaxation > 0.0
        gap = float(inner.acc_state[1])
        totals = self._totals
        totals.add(intervened, feasible, fallback, relaxed, failed, abs(correction), gap)
        record.write_step(
            info,
            a_raw,
            u_nom,
            u_safe,
            a_safe,
            intervened,
            correction,
            feasible,
            fallback,
            relaxed,
            relaxation,
            barrier,
            guard,
            slack,
            active,
            status_code,
            solve_time,
        )
        totals.write(info)
        if self.log_path is not None and (intervened or not feasible):
            self._log(v, z, v_lead, info, status)
        self._k += 1
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ log
    def _log(self, v: float, z: float, v_lead: float, info: dict[str, Any], status: str) -> None:
        if self._log_file is None:
            try:
                self._log_file = open(self.log_path, "a", encoding="utf-8", buffering=1)
            except OSError as exc:  # e.g. the folder was removed since the wrapper was built
                raise ConfigError(
                    f"log_path={self.log_path!r} cannot be opened for appending: "
                    f"{exc.strerror or exc}"
                ) from exc
        k = self._k
        line = record.log_line(self.episode, k, k * self.params.dt, v, z, v_lead, info, status)
        self._log_file.write(line)

    def close(self) -> None:
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        super().close()

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        # The log file and a numeric backend (which may hold a module) are rebuilt.
        state = self.__dict__.copy()
        state["_log_file"] = None
        state["safety_filter"] = None
        state["_rule"] = None
        state["_rule_args"] = ()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.safety_filter = SafetyFilter(params=self.params, **self._config)
        self._bind_solver()

    def _bind_solver(self) -> None:
        # The filter's lean scalar solver, or None: a numeric backend, or solve times
        # asked for, go through SafetyFilter.certify.
        compiled = None if self.time_solver else self.safety_filter.action_solver(self.force_map)
        self._rule, self._rule_args = (None, ()) if compiled is None else compiled


class FilteredEnv(gym.Env):
    """A :class:`SafetyFilterWrapper` stack as one environment: the pre-filtered ids.

    ``gym.make("ncbf_gym/ACC-NCBF-v0").unwrapped`` is this env, so that what Gymnasium
    calls the raw environment (``env.unwrapped``, which its ``check_env`` asks for) is the
    filtered one, with the filter's ``info`` keys, and ``unwrapped.acc_state`` and
    ``unwrapped.params`` still give the ACC state and parameters. ``reset``, ``step``,
    ``render`` and ``close`` go to the wrapper; the random generator is the inner env's.

    Args:
        filtered: The wrapped environment, e.g. ``SafetyFilterWrapper(ACCEnv(...))``.
    """

    def __init__(self, filtered: SafetyFilterWrapper) -> None:
        if not isinstance(filtered, SafetyFilterWrapper):
            raise ConfigError(
                f"FilteredEnv needs a SafetyFilterWrapper; got {type(filtered).__name__}"
            )
        self.filtered = filtered
        # The wrapper's own step, one call less per step than a method that forwards to it.
        self.step = filtered.step
        self.metadata = dict(filtered.metadata)
        self.render_mode = filtered.render_mode
        self.action_space = filtered.action_space
        self.observation_space = filtered.observation_space

    @property
    def params(self) -> ACCParams:
        """The ACC parameters of the inner environment."""
        return self.filtered.params

    @property
    def acc_state(self) -> tuple[float, float, float]:
        """``(v [m/s], z [m], v_lead [m/s])`` of the inner environment."""
        return self.filtered.unwrapped.acc_state

    @property
    def lead(self) -> Any:
        """The lead-vehicle profile of the inner environment."""
        return self.filtered.unwrapped.lead

    @property
    def safety_filter(self) -> SafetyFilter:
        """The :class:`~ncbf_gym.filter.SafetyFilter` that certifies each action."""
        return self.filtered.safety_filter

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        out = self.filtered.reset(seed=seed, options=options)
        inner = self.filtered.unwrapped
        self._np_random = inner.np_random
        self._np_random_seed = inner.np_random_seed
        return out

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """The wrapper's step (the instance's ``step`` is that bound method itself)."""
        return self.filtered.step(action)

    def render(self) -> Any:
        return self.filtered.render()

    def close(self) -> None:
        self.filtered.close()
        super().close()


class VectorSafetyFilterWrapper(gym.vector.VectorWrapper):
    """The vector form of :class:`SafetyFilterWrapper`: one batched certify per step (up to
    24 environments, the analytic backend's scalar solver per environment, which is
    faster there and gives the same numbers).

    Works with a vector env whose ``unwrapped`` exposes ``acc_states`` (arrays ``(v, z,
    v_lead)``), ``params`` and ``autoreset_mask`` (which environments its next step resets),
    such as :class:`~ncbf_gym.envs.vector.ACCVectorEnv`, in any of its autoreset modes
    (:attr:`autoreset_mode`, the env's ``metadata["autoreset_mode"]``; a same-step env must
    also expose ``end_gaps``, its gaps before the reset). Each
    environment's action is certified exactly as :class:`SafetyFilterWrapper` certifies it
    (the same filter, the same numbers), and ``info`` gets the same record
    (:data:`~ncbf_gym.filter.record.STEP_KEYS` and the running
    :data:`~ncbf_gym.filter.record.EPISODE_KEYS`) as arrays of shape ``(num_envs,)`` with the
    masks ``"_" + key`` of Gymnasium's vector ``info``: an environment that this step
    resets has no filter record (mask False) and starts new episode totals. Under same-step
    autoreset, the record of an environment whose episode ended this step is in
    ``info["final_info"]`` with the env's own final keys (its top level has none). When
    every environment stepped, the masks are one read-only array.

    Args:
        env: The vector environment.
        barrier, guard, clf, solver, time_solver, preset, filter_options: As for
            :class:`SafetyFilterWrapper` (``solver="analytic"`` is batched; a numeric
            backend solves the states one by one).

    Raises:
        ConfigError: The vector env does not fit, or an unknown filter name or option.
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        barrier: str | None = None,
        guard: str | None = UNSET,
        clf: bool = False,
        solver: str | QPBackend = "analytic",
        *,
        time_solver: bool = False,
        preset: str | None = None,
        **filter_options: Any,
    ) -> None:
        chosen = preset_arguments(preset, barrier, guard)
        barrier, guard = chosen["barrier"], chosen["guard"]
        super().__init__(env)
        unwrapped = env.unwrapped
        name = type(unwrapped).__name__
        for attr in ("acc_states", "autoreset_mask"):
            if inspect.getattr_static(unwrapped, attr, None) is None:
                raise ConfigError(
                    f"VectorSafetyFilterWrapper needs a vector env whose unwrapped exposes "
                    f"{attr}; {name} has none (use ncbf_gym.envs.vector.ACCVectorEnv)"
                )
        params, lo, hi = _fit("VectorSafetyFilterWrapper", unwrapped, env.single_action_space)
        valid = tuple(k for k in WRAPPER_OPTIONS if k != "log_path")
        _check_options("VectorSafetyFilterWrapper", filter_options, valid)
        self.params = params
        self.preset = preset
        self.safety_filter = SafetyFilter(
            barrier=barrier, guard=guard, clf=clf, solver=solver, params=params, **filter_options
        )
        self.time_solver = bool(time_solver)
        self.force_map = ForceMap.of(params, lo, hi)
        self._lo, self._hi = lo, hi
        self._expected = f"actions in [{lo}, {hi}]"
        n = self.num_envs
        self._totals = VectorTotals(n, params.a0)
        self._all_stepped = np.ones(n, dtype=bool)
        self._all_stepped.flags.writeable = False
        self._last_status = np.full(n, "optimal", dtype=object)
        self._status_codes: np.ndarray | None = None  # the analytic path's, made text lazily
        mode = self.env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self._same_step = AutoresetMode(mode) is AutoresetMode.SAME_STEP
        if self._same_step and inspect.getattr_static(unwrapped, "end_gaps", None) is None:
            raise ConfigError(
                f"VectorSafetyFilterWrapper needs a same-step vector env whose unwrapped "
                f"exposes end_gaps; {name} has none (use ncbf_gym.envs.vector.ACCVectorEnv)"
            )

    @property
    def last_status(self) -> np.ndarray:
        """The filter's status of each environment at the last step, as text (an object
        array): the record holds its code (:data:`~ncbf_gym.filter.record.SOLVER_STATUS`);
        a failed numeric solve's text keeps the reason (``"failed: <reason>"``)."""
        if self._status_codes is not None:
            ok = self._status_codes == record.OPTIMAL
            self._last_status = np.where(ok, "optimal", "infeasible").astype(object)
            self._status_codes = None
        return self._last_status

    @property
    def autoreset_mode(self) -> AutoresetMode:
        """The wrapped env's autoreset mode (``metadata["autoreset_mode"]``)."""
        return AutoresetMode(self.env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))

    # ------------------------------------------------------------------ totals
    @property
    def episode_statistics(self) -> dict[str, np.ndarray]:
        """The running episode totals of every environment (the ``EPISODE_KEYS``)."""
        return self._totals.as_dict()

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: Any = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        mask = (options or {}).get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=options)
        which = slice(None) if mask is None else mask
        self._totals.restart(which, np.array(self.env.unwrapped.acc_states[1])[which])
        return obs, info

    def reset_envs(self, mask: np.ndarray, seeds: Any = None) -> np.ndarray:
        """Reset the environments of ``mask`` now and start their episode totals anew."""
        obs = self.env.reset_envs(mask, seeds)
        mask = np.asarray(mask, dtype=bool)
        self._totals.restart(mask, np.array(self.env.unwrapped.acc_states[1])[mask])
        return obs

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        n = self.num_envs
        a = batch_actions(actions, n, self._expected)
        shape = (n, 1) if np.ndim(actions) == 2 else (n,)
        inner = self.env.unwrapped
        resets = inner.autoreset_mask
        any_reset = resets.any()
        if not np.isfinite(a).all():
            bad = ~np.isfinite(a) & ~resets
            if bad.any():
                idx = np.flatnonzero(bad)[:5].tolist()
                raise InputError(
                    f"actions of environments {idx} are not finite ({a[idx].tolist()}): "
                    f"VectorSafetyFilterWrapper expects {self._expected}"
                )
        if self.safety_filter.backend is None and not self.time_solver:
            states = inner.acc_states
            codes = (record.OPTIMAL, record.INFEASIBLE)
            cert = self.safety_filter.certify_actions(a, resets, self.force_map, states, codes)
            if cert is not None:  # else a state is not valid: certify below says which
                return self._step_certified(cert, shape, resets, any_reset)
        if any_reset:
            a = np.where(resets, 0.0, a)  # an ignored action; keeps the certify input finite
        a_raw = a
        lo, hi = self._lo, self._hi
        clipped = (a < lo) | (a > hi)  # clipped to the Box, as ClipAction does
        a = np.minimum(np.maximum(a, lo), hi)
        v, z, v_lead = inner.acc_states
        u_nom = self.force_map.force(a)  # [N]
        res = self.safety_filter.certify(v, z, v_lead, u_nom)
        a_safe = np.where(res.u == u_nom, a, self.force_map.action(res.u, clip=True))
        obs, reward, terminated, truncated, info = self.env.step(a_safe.reshape(shape))
        self._check_info(info, clipped)
        z_next = inner.end_gaps if self._same_step else inner.acc_states[1].copy()
        self._last_status = np.asarray(res.status)
        self._status_codes = None
        if self.safety_filter.backend is not None:  # the analytic path never fails
            failed = np.char.startswith(res.status.astype(str), "failed")
            status = res.status
        else:
            failed = None  # and its status is optimal or infeasible, by feasible
            status = np.where(res.feasible, record.OPTIMAL, record.INFEASIBLE)
        stepped, where = self._count(resets, any_reset, z_next)
        abs_corr = np.abs(res.correction)
        self._totals.add(
            res.intervened, res.feasible, res.fallback, res.relaxed, failed, abs_corr, z_next, where
        )
        if any_reset and not stepped.any():
            return obs, reward, terminated, truncated, info
        step: dict[str, Any] = {}
        record.write_step(
            step,
            a_raw,
            u_nom,
            res.u,
            a_safe,
            res.intervened,
            res.correction,
            res.feasible,
            res.fallback,
            res.relaxed,
            res.relaxation,
            res.barrier,
            res.guard,
            res.slack,
            res.active if res.active_code is None else res.active_code,
            status,
            res.solve_time if self.time_solver else np.zeros(n),
        )
        return self._finish(step, stepped, obs, reward, terminated, truncated, info)

    def _count(
        self, resets: np.ndarray, any_reset: bool, z_next: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | bool]:
        """Restart the totals of the environments this step resets; the mask of those that
        stepped and the ``where`` of :meth:`VectorTotals.add`."""
        if any_reset:  # these environments start new episodes and have no record
            self._totals.restart(resets, z_next[resets])
            stepped = ~resets
            return stepped, stepped
        return self._all_stepped, True

    def _step_certified(
        self, cert: Any, shape: tuple[int, ...], resets: np.ndarray, any_reset: bool
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        """The rest of :meth:`step` after :meth:`SafetyFilter.certify_actions`."""
        f, b, codes = cert
        inner = self.env.unwrapped
        obs, reward, terminated, truncated, info = self.env.step(f[3].reshape(shape))
        self._check_info(info, b[0])
        z_next = inner.end_gaps if self._same_step else inner.acc_states[1].copy()
        self._status_codes = codes[1]
        stepped, where = self._count(resets, any_reset, z_next)
        self._totals.add(b[1], b[2], b[3], b[4], None, f[9], z_next, where)
        if any_reset and not stepped.any():
            return obs, reward, terminated, truncated, info
        step: dict[str, Any] = {}
        record.write_step(
            step, f[0], f[1], f[2], f[3], b[1], f[4], b[2], b[3], b[4], f[5], f[6], f[7], f[8],
            codes[0], codes[1], np.zeros(f.shape[1]),
        )  # fmt: skip
        return self._finish(step, stepped, obs, reward, terminated, truncated, info)

    def _check_info(self, info: dict[str, Any], clipped: np.ndarray) -> None:
        """Refuse a second filter inside; merge the clipped flags into ``action_clipped``."""
        if record.has_record(info):
            raise ConfigError(
                "the vector env's info already has safety/ keys: is there a second safety "
                "filter inside this VectorSafetyFilterWrapper?"
            )
        for where in (info, info.get("final_info", {})):
            if "action_clipped" in where:  # clipped here, or by the env itself
                where["action_clipped"] = clipped | where["action_clipped"]

    def _finish(
        self,
        step: dict[str, Any],
        stepped: np.ndarray,
        obs: Any,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        info: dict[str, Any],
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Put the step's record and the totals into ``info`` (or its ``final_info``)."""
        inner = self.env.unwrapped
        totals = self._totals
        step.update(totals.as_dict())
        # A key is present when some environment has it (Gymnasium's vector info); the
        # masks share one read-only array.
        ended = (terminated | truncated) if self._same_step else None
        if ended is not None and ended.any():
            # Same-step autoreset: the ended environments' record goes with their final
            # info; they start new episode totals from their new first states.
            final = info["final_info"]
            going_on = stepped & ~ended
            some = going_on.any()  # a key is present when some environment has it
            for key, value in step.items():
                final[key], final[_MASKS[key]] = value, ended
                if some:
                    info[key], info[_MASKS[key]] = value, going_on
            totals.restart(ended, inner.acc_states[1][ended])
            return obs, reward, terminated, truncated, info
        for key, value in step.items():
            info[key] = value
            info[_MASKS[key]] = stepped
        return obs, reward, terminated, truncated, info


def wrap_filter(env: Any, name: str, **options: Any) -> Any:
    """``env`` behind the filter preset ``name``; ``none`` returns ``env`` itself.

    Args:
        env: A Gymnasium ACC env.
        name: A :data:`ncbf_gym.filter.presets.FILTERS` name.
        **options: More :class:`SafetyFilterWrapper` arguments (``time_solver``,
            ``log_path``, gains, ``lead_decel``).

    Returns:
        The wrapped env, or ``env`` itself for ``none``.

    Raises:
        ConfigError: ``name`` is not a preset (the message lists them).
    """
    if FILTERS[check_preset(name, "filter")] is None:
        return env  # no filter: its options (time_solver, ...) have nothing to set
    return SafetyFilterWrapper(env, preset=name, **options)
