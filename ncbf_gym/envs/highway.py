"""The paper's ACC problem inside highway-env: ``ncbf_gym/ACCHighway-v0``.

:class:`ACCHighwayEnv` is a highway-env ``HighwayEnv`` on one straight lane: the ego car,
a lead car ahead and, optionally, a few of highway-env's IDM cars behind. The ego's
longitudinal motion is the paper's model, integrated by :func:`ncbf_gym.dynamics.step`
exactly as in ``ACC-v0``, so that a safety filter built on that model is exact here too
and :class:`~ncbf_gym.wrappers.SafetyFilterWrapper` works unchanged. The lead is driven by
a :mod:`ncbf_gym.lead` profile (the same names and callables as ``ACC-v0``) or by
highway-env's own ``IDMVehicle``.

This module imports highway-env (and pygame); ``import ncbf_gym`` does not import it, only
``gym.make`` of the ``ACCHighway`` ids or an import of this module does.
"""

from __future__ import annotations

import inspect
import math
import os
import sys
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from ncbf_gym.errors import ConfigError, InputError, MissingExtraError, check_keywords

try:
    from highway_env import utils as hw_utils
    from highway_env.envs.common import observation as hw_observation
    from highway_env.envs.common.action import ContinuousAction
    from highway_env.envs.common.graphics import EnvViewer
    from highway_env.envs.common.observation import ObservationType
    from highway_env.envs.highway_env import HighwayEnv
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.graphics import VehicleGraphics
    from highway_env.vehicle.kinematics import Vehicle
except ImportError as exc:  # pragma: no cover - depends on the installed extras
    _MISSING = "pygame" if (exc.name or "").startswith("pygame") else "highway_env"
    raise MissingExtraError("an ACCHighway environment", _MISSING) from exc

from ncbf_gym import dynamics
from ncbf_gym._stepinfo import StepInfo
from ncbf_gym.actions import ForceMap, scalar_action
from ncbf_gym.envs.acc import ACCInterface
from ncbf_gym.envs.task import EPISODE_COST, ACCTask
from ncbf_gym.lead import LEAD_PROFILES, LeadProfile, make_lead
from ncbf_gym.params import ACCParams

__all__ = [
    "ACCHighwayEnv",
    "IDMLead",
    "LEAD_TYPES",
    "OBSERVATION_TYPES",
]

IDM_LEAD = "idm"
"""Name of the lead driven by highway-env's ``IDMVehicle``."""
LEAD_TYPES = (*LEAD_PROFILES, IDM_LEAD)
"""Valid lead names: the :mod:`ncbf_gym.lead` profiles and ``"idm"``."""
ACC_OBSERVATION = "ACCState"
"""Observation type of the default ``[v, z, v_lead]`` observation."""

# highway-env's observation types by config name (observation_factory's names) that work on
# this scene. Left out: MultiAgentObservation (one controlled vehicle), TimeToCollision (needs
# the ego to be a DiscreteMetaAction MDPVehicle), KinematicsGoal (parking goals),
# AttributesObservation (env attributes of other tasks) and ExitObservation (an exit lane).
_HW_OBSERVATIONS: dict[str, type] = {
    "Kinematics": hw_observation.KinematicObservation,
    "OccupancyGrid": hw_observation.OccupancyGridObservation,
    "GrayscaleObservation": hw_observation.GrayscaleObservation,
    "LidarObservation": hw_observation.LidarObservation,
    "TupleObservation": hw_observation.TupleObservation,
}
OBSERVATION_TYPES = (ACC_OBSERVATION, *_HW_OBSERVATIONS)
"""Valid ``config["observation"]["type"]`` values."""

_ACTION_CONFIG = {"type": "ContinuousAction", "longitudinal": True, "lateral": False}
"""The one action configuration: continuous, longitudinal only (a traction force)."""

# Keys of HighwayEnv.default_config() that have no effect on this env (one lane, one ego,
# its own reward and termination, no human control): removed, so that setting one is an
# error instead of a silent no-op.
_REMOVED_KEYS = (
    "lanes_count",
    "vehicles_count",
    "controlled_vehicles",
    "initial_lane_id",
    "ego_spacing",
    "vehicles_density",
    "collision_reward",
    "right_lane_reward",
    "high_speed_reward",
    "lane_change_reward",
    "reward_speed_range",
    "normalize_reward",
    "offroad_terminal",
    "manual_control",
)


def _real(name: str, value: object, ok, expected: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"config[{name!r}]={value!r} is invalid: expected {expected}")
    x = float(value)
    if not (math.isfinite(x) and ok(x)):
        raise ConfigError(f"config[{name!r}]={value!r} is invalid: expected {expected}")
    return x


class IDMLead:
    """A lead driven by highway-env's ``IDMVehicle`` (no vehicle ahead of it, no lane change).

    With nothing ahead, the IDM accelerates as ``3 (1 - (v / v_target)^4)`` m/s^2 towards its
    target speed. The target speed is ``target_speed`` or, when that is ``None``, drawn per
    episode uniformly from ``target_speed_range`` with the environment's ``np_random``. With
    the defaults (start at 13.89 m/s, target in [12, 20] m/s) the lead brakes at most
    2.4 m/s^2 and accelerates at most 2.3 m/s^2, within the ego's ``cd g`` = 3.92 m/s^2.

    Args:
        speed: Initial speed [m/s]; ``None`` is ``params.vf``.
        target_speed: Target speed [m/s], in ``(0, 30]``; ``None`` draws it per episode.
        target_speed_range: ``(low, high)`` of the drawn target speed [m/s], ``0 < low <=
            high <= 30`` (30 m/s is the lane's speed limit, which the IDM never exceeds).
    """

    name = IDM_LEAD
    SPEED_LIMIT = 30.0  # [m/s]
    """Speed limit of the lane: highway-env's IDM clips its target speed to it [m/s]."""

    def __init__(
        self,
        speed: float | None = None,
        target_speed: float | None = None,
        target_speed_range: tuple[float, float] | list[float] = (12.0, 20.0),
    ) -> None:
        limit = self.SPEED_LIMIT
        self.speed = None if speed is None else _lead_real("speed", speed, 0.0, limit)
        self.target_speed = (
            None if target_speed is None else _lead_real("target_speed", target_speed, 0.0, limit)
        )
        if self.target_speed is not None and self.target_speed <= 0.0:
            raise ConfigError(f"IDM lead: target_speed={target_speed!r} must be > 0 [m/s]")
        if not isinstance(target_speed_range, (tuple, list)) or len(target_speed_range) != 2:
            raise ConfigError(
                f"IDM lead: target_speed_range={target_speed_range!r} is invalid: expected "
                "(low, high) [m/s]"
            )
        lo = _lead_real("target_speed_range[0]", target_speed_range[0], 0.0, limit)
        hi = _lead_real("target_speed_range[1]", target_speed_range[1], lo, limit)
        if lo <= 0.0:
            raise ConfigError(f"IDM lead: target_speed_range low={lo!r} must be > 0 [m/s]")
        self.target_speed_range = (lo, hi)
        self.max_speed = limit

    def draw_target(self, rng: np.random.Generator) -> float:
        """The target speed of one episode [m/s]."""
        if self.target_speed is not None:
            return self.target_speed
        return float(rng.uniform(*self.target_speed_range))

    def __repr__(self) -> str:
        return (
            f"IDMLead(speed={self.speed!r}, target_speed={self.target_speed!r}, "
            f"target_speed_range={self.target_speed_range!r})"
        )


def _lead_real(name: str, value: object, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"IDM lead: {name}={value!r} is invalid: expected a speed [m/s]")
    x = float(value)
    if not lo <= x <= hi:
        raise ConfigError(
            f"IDM lead: {name}={value!r} is invalid: expected a speed in [{lo}, {hi}] m/s"
        )
    return x


def _make_lead(spec: object, params: ACCParams) -> LeadProfile | IDMLead:
    """A lead profile (:func:`ncbf_gym.lead.make_lead`) or an :class:`IDMLead`."""
    if isinstance(spec, IDMLead):
        return IDMLead(spec.speed, spec.target_speed, spec.target_speed_range)
    name = spec.get("name") if isinstance(spec, Mapping) else spec
    if isinstance(name, str) and name not in LEAD_TYPES:
        raise ConfigError(
            f"unknown lead type {name!r}; valid choices are {list(LEAD_TYPES)}, a mapping "
            "{'name': ..., **overrides}, a LeadProfile or a callable t -> v_lead [m/s]"
        )
    if name == IDM_LEAD:
        overrides = (
            {k: v for k, v in spec.items() if k != "name"} if isinstance(spec, Mapping) else {}
        )
        valid = [n for n in inspect.signature(IDMLead.__init__).parameters if n != "self"]
        unknown = sorted(set(overrides) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown parameter(s) {unknown} of lead type 'idm'; valid ones are {valid}"
            )
        return IDMLead(**overrides)
    return make_lead(spec, params)


# ---------------------------------------------------------------------- vehicles
class ACCVehicle(Vehicle):
    """The ego: highway-env's ``Vehicle`` moved by the paper's longitudinal model.

    The action it stores holds the traction force ``"force"`` [N]; each simulation step
    integrates ``v' = (u - Fr(v)) / M`` with :func:`ncbf_gym.dynamics.step` (RK4, the ego
    never reverses) and moves the car along its heading by the exact distance travelled.
    """

    def __init__(
        self,
        road: Road,
        position: Any,
        heading: float = 0.0,
        speed: float = 0.0,
        params: ACCParams | None = None,
    ) -> None:
        super().__init__(road, position, heading, speed)
        self.params = ACCParams.coerce(params)
        self.force = 0.0  # [N] traction force held until the next action
        self.step_distance = 0.0  # [m] distance travelled since the env's last reset of it
        self.action = {"steering": 0.0, "acceleration": 0.0, "force": 0.0}

    def act(self, action: dict | str | None = None) -> None:
        if action:
            force = action.get("force")
            if force is None:  # e.g. highway-env's trajectory prediction: an acceleration
                force = float(action.get("acceleration", 0.0)) * self.params.M
            self.force = float(force)
            self.action = {
                "steering": 0.0,
                "acceleration": self.force / self.params.M,
                "force": self.force,
            }

    def step(self, dt: float) -> None:
        v1, _, dist = dynamics.step(self.speed, 0.0, 0.0, self.force, self.params, dt=dt)
        d = float(dist)
        self.speed = float(v1)
        self.position = self.position + d * self.direction
        self.step_distance += d
        self.on_state_update()


class ProfileLeadVehicle(Vehicle):
    """A lead whose speed follows a :class:`~ncbf_gym.lead.LeadProfile` exactly.

    Each step moves it by the profile's exact distance over the step, and its speed is the
    profile's speed at the end of the step (``t = n dt`` after ``n`` steps of ``dt``).
    """

    def __init__(self, road: Road, position: Any, profile: LeadProfile, heading: float = 0.0):
        super().__init__(road, position, heading, profile.speed(0.0))
        self.profile = profile
        self.n = 0  # simulation steps since the start of the episode
        self.step_distance = 0.0  # [m]

    def act(self, action: dict | str | None = None) -> None:
        """The profile decides: actions are ignored."""

    def step(self, dt: float) -> None:
        t = self.n * dt
        d = float(self.profile.distance(t, dt))
        self.n += 1
        self.speed = float(self.profile.speed(self.n * dt))
        self.position = self.position + d * self.direction
        self.step_distance += d
        self.on_state_update()


class ACCStateObservation(ObservationType):
    """``[v, z, v_lead]`` in physical units, float32: the observation of ``ACC-v0``."""

    def __init__(self, env: ACCHighwayEnv, **kwargs: Any) -> None:
        super().__init__(env)

    def space(self) -> spaces.Box:
        return self.env._acc_observation_space

    def observe(self) -> np.ndarray:
        return self.env._acc_observation()


class ForceAction(ContinuousAction):
    """highway-env's ``ContinuousAction`` (longitudinal only) whose action is a force.

    The action ``a`` in ``[-1, 1]`` is the traction force ``ForceMap.force(a)`` [N], the
    map of ``ACC-v0``; the acceleration range is ``[u_min, u_max] / M`` [m/s^2].
    """

    def __init__(self, env: ACCHighwayEnv, force_map: ForceMap, params: ACCParams) -> None:
        super().__init__(
            env,
            acceleration_range=(force_map.u_min / params.M, force_map.u_max / params.M),
            longitudinal=True,
            lateral=False,
            clip=False,
        )
        self.force_map = force_map
        self.mass = params.M

    def get_action(self, action: np.ndarray) -> dict[str, float]:
        u = self.force_map.force(float(np.ravel(action)[0]))
        return {"acceleration": u / self.mass, "steering": 0.0, "force": u}

    def act(self, action: np.ndarray) -> None:
        self.controlled_vehicle.act(self.get_action(action))
        self.last_action = action


# ---------------------------------------------------------------------- the env
class ACCHighwayEnv(ACCInterface, HighwayEnv):
    """Adaptive cruise control in highway-env: the ego follows a lead on one straight lane.

    The ego's longitudinal model is the paper's (Yang et al., eqs. 25-26), integrated as in
    ``ACC-v0`` by :func:`ncbf_gym.dynamics.step` (the exact zero-order-hold flow; the ego
    never reverses, ``v >= 0``)::

        v' = (u - Fr(v)) / M,    z' = v_lead - v,    Fr(v) = r0 sgn(v) + r1 v + r2 v^2

    The gap ``z`` is bumper to bumper (the cars' lengths, 5 m each, subtracted from the
    distance of their centres) and integrates the exact distances each car travels. The
    lead follows a :mod:`ncbf_gym.lead` profile (``"constant"``, the paper's, by default)
    or is highway-env's ``IDMVehicle`` (``lead="idm"``, see :class:`IDMLead`). Behind the
    ego, ``rear_vehicles_count`` highway-env IDM cars may follow it; they react to the ego
    but never act on it (their collision checks are off), so the ego's model stays exact.
    Reward, cost, termination, the ``ACCState`` observation and the checks of the lead and
    the start are ``ACC-v0``'s: the rules of ``self.task``
    (:class:`~ncbf_gym.envs.task.ACCTask`).

    .. rubric:: Action Space

    ``Box(-1, 1, (1,), float32)`` (highway-env's ``ContinuousAction``, longitudinal only),
    mapped linearly onto the input limits (eq. 31) by the :class:`~ncbf_gym.actions.ForceMap`
    of ``ACC-v0``, so an action means the same force in both environments (the table of
    :class:`~ncbf_gym.envs.acc.ACCEnv`). With the paper's values ``[-1, 1] -> [-6474.6,
    6474.6] N``. An action outside ``[-1, 1]`` is clipped (``info["action_clipped"]`` is
    True exactly then); the actions accepted and refused (``InputError``) are those of
    ``ACC-v0``.

    .. rubric:: Observation Space

    By default (``config["observation"] = {"type": "ACCState"}``) the ``Box(float32)`` of
    ``ACC-v0``, in physical units (the table of :class:`~ncbf_gym.envs.acc.ACCEnv`). Any
    highway-env observation type can be chosen instead through the config (one of
    :data:`OBSERVATION_TYPES`, e.g. ``{"type": "Kinematics", "vehicles_count": 3}``); its
    parameters are checked against the type's signature.

    .. rubric:: Rewards

    As in ``ACC-v0``, per step, from the speed after the step and the force ``u`` applied::

        r = 1 - min(1, ((v - vT) / max(vT, 1 m/s))^2) - 0.1 (u / max(ca, cd) M g)^2

    speed tracking of ``vT`` (24 m/s) in ``[0, 1]`` minus a comfort term in ``[0, 0.1]``.
    No crash penalty: a collision ends the episode; safety is reported as a cost.

    .. rubric:: Starting State

    The ego at ``v0`` (if given, else uniform in [0, 30] m/s from ``self.np_random``) and the
    lead ``z0`` (default ``params.z0`` = 100 m) ahead at its profile's ``t = 0`` speed (the
    IDM lead at its ``speed``, default ``params.vf``). The rear cars start at the ego's
    speed, bumpers about ``12 + v0`` m apart (+-10 %), with target speed 30 m/s.
    ``reset(options={"v0": ..., "z0": ..., "config": {...}})`` overrides the start for one
    episode (``config`` is applied with :meth:`configure`, as in highway-env).

    .. rubric:: Episode End

    * Termination: collision of the ego with the lead, ``z <= 0``.
    * Truncation: after ``config["duration"]`` seconds if it is set (default ``None``); the
      registered ids truncate at ``max_episode_steps`` = 300 (the paper's 30 s).

    ``info["cost"]`` is 1.0 on a step that ends with ``z < a0`` (a safety violation), else 0.0,
    and ``info["episode_cost"]`` its running total over the episode (``numpy.float64``s).
    ``info`` also has ``collision`` (bool), ``t`` (time after the step [s]), ``u`` (force
    applied [N]) and ``action_clipped`` (bool), as in ``ACC-v0``.

    .. rubric:: Arguments

    ``ACCHighwayEnv(config=None, render_mode=None, **config_overrides)``: keyword arguments
    are config keys, so ``gym.make(id, lead="sine")`` and
    ``gym.make(id, config={"lead": "sine"})`` are the same. The keys beyond highway-env's own
    (``observation``, ``simulation_frequency``, ``policy_frequency``,
    ``other_vehicles_type``, the screen and rendering keys):

    ======================= ========== ================================================
    Key                     Default    Meaning
    ======================= ========== ================================================
    ``v0``                  ``None``   initial ego speed [m/s]; ``None`` draws it
    ``z0``                  ``None``   initial gap [m]; ``None`` is ``params.z0``
    ``lead``                "constant" one of :data:`LEAD_TYPES`, a mapping, a profile
                                       or a callable ``t [s] -> v_lead [m/s]``
    ``params``              ``None``   ``ACCParams``, dict of overrides, or the paper's
    ``rear_vehicles_count`` 0          IDM cars behind the ego
    ``duration``            ``None``   episode length [s] (``None``: no truncation)
    ``road_length``         10000      length of the lane [m]
    ======================= ========== ================================================

    ``policy_frequency`` is ``1 / params.dt`` (10 Hz) and is derived from ``params``;
    ``simulation_frequency`` must be an integer multiple of it (10 Hz by default: one
    simulation step per action, exactly ``ACC-v0``'s integration). The action config is
    fixed (``ContinuousAction``, longitudinal only). ``render_mode="rgb_array"`` renders
    through highway-env, also headless (no display, ``SDL_VIDEODRIVER=dummy``).

    Raises:
        ConfigError: An unknown config key, lead type or observation type (the message
            names it and lists the valid ones), or an invalid value.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    EGO_COLOR = VehicleGraphics.EGO_COLOR
    """Colour of the ego in renderings (green)."""
    LEAD_COLOR = VehicleGraphics.PURPLE
    """Colour of the lead in renderings (purple); both turn red on a collision."""
    MAX_REAR_VEHICLES = 20
    """Largest ``rear_vehicles_count``."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        for key in _REMOVED_KEYS:
            config.pop(key, None)
        hw_utils.update_config(
            config,
            {
                "observation": {"type": ACC_OBSERVATION},
                "action": dict(_ACTION_CONFIG),
                "simulation_frequency": 10,  # [Hz]
                "policy_frequency": 10,  # [Hz] = 1 / params.dt
                "screen_width": 800,  # [px]
                "screen_height": 100,  # [px]
                "centering_position": [0.2, 0.5],
                "scaling": 5.0,  # [px/m]
                "duration": None,  # [s]
                "v0": None,  # [m/s]
                "z0": None,  # [m]
                "lead": "constant",
                "params": None,
                "rear_vehicles_count": 0,
                "road_length": 10000.0,  # [m]
            },
        )
        return config

    def __init__(
        self, config: dict | None = None, render_mode: str | None = None, **overrides: Any
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"unknown render_mode {render_mode!r}; valid choices are "
                f"{[None, *self.metadata['render_modes']]}"
            )
        if config is not None and not isinstance(config, Mapping):
            raise ConfigError(f"config={config!r} is invalid: expected a mapping of config keys")
        check_keywords(
            type(self).__name__, overrides, ["config", "render_mode", *self.default_config()]
        )
        config = dict(config or {})
        twice = sorted(set(config) & set(overrides))
        if twice:
            raise ConfigError(f"config key(s) {twice} given both in config and as keywords")
        config.update(overrides)
        # AbstractEnv.__init__ without its reset(): constructing the env simulates nothing.
        self.render_mode = render_mode
        self.viewer = None
        self._record_video_wrapper = None
        self.enable_auto_render = False
        self.config = self.default_config()
        self.road = None
        self.controlled_vehicles = []
        self.action_type = None
        self.action_space = None
        self.observation_type = None
        self.observation_space = None
        self.time = 0.0  # [s]
        self.steps = 0  # simulation steps
        self.done = False
        self._state: tuple[float, float, float] | None = None  # (v, z, v_lead)
        self._k = 0  # actions since reset
        self.lead_vehicle: Vehicle | None = None
        self.configure(config)

    # ------------------------------------------------------------------ config
    def configure(self, config: dict | None) -> None:
        """Apply config overrides, checked: an unknown key or an invalid value is an error.

        Raises:
            ConfigError: An unknown key (the message lists the valid ones) or a bad value;
                the config is then left as it was.
        """
        config = dict(config or {})
        valid = self.default_config()
        unknown = sorted(set(config) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown config key(s) {unknown} of {type(self).__name__}; valid ones are "
                f"{sorted(valid)}"
            )
        new = {**self.config, **config}
        params = ACCParams.coerce(new["params"])
        numeric = all(
            not isinstance(new[k], bool) and isinstance(new[k], (int, float, np.number))
            for k in ("simulation_frequency", "policy_frequency")
        )
        if "policy_frequency" not in config and numeric and new["policy_frequency"] > 0:
            old_ratio = new["simulation_frequency"] / new["policy_frequency"]
            pf = 1.0 / params.dt
            new["policy_frequency"] = round(pf) if abs(pf - round(pf)) < 1e-9 else pf
            if "simulation_frequency" not in config:
                sf = old_ratio * new["policy_frequency"]
                new["simulation_frequency"] = round(sf) if abs(sf - round(sf)) < 1e-9 else sf
        derived = self._check_config(new, params)
        self.config = new
        for name, value in derived.items():
            setattr(self, name, value)
        if self.config["offscreen_rendering"] is None:
            self.config["offscreen_rendering"] = self.render_mode != "human"
        self.update_metadata()
        self.define_spaces()

    def _check_config(self, c: dict, params: ACCParams) -> dict[str, Any]:
        """Validate the merged config; return the attributes it derives."""
        task = ACCTask(params)  # reward, cost, termination, observation, checks
        out: dict[str, Any] = {"params": params, "task": task, "top_speed": task.v_top}
        pf = _real(
            "policy_frequency", c["policy_frequency"], lambda x: x > 0, "a frequency > 0 [Hz]"
        )
        if abs(pf * params.dt - 1.0) > 1e-9:
            raise ConfigError(
                f"config['policy_frequency']={c['policy_frequency']!r} is invalid: it must be "
                f"1 / params.dt = {1.0 / params.dt:.6g} Hz (set params.dt to change it)"
            )
        sf = _real(
            "simulation_frequency",
            c["simulation_frequency"],
            lambda x: x > 0,
            "a frequency > 0 [Hz]",
        )
        frames = round(sf / pf)
        if frames < 1 or abs(sf / pf - frames) > 1e-9:
            raise ConfigError(
                f"config['simulation_frequency']={c['simulation_frequency']!r} is invalid: "
                f"expected an integer multiple of policy_frequency = {pf:.6g} Hz"
            )
        out["_frames"] = int(frames)
        out["v0"] = None if c["v0"] is None else task.check_v0(c["v0"], ConfigError)
        out["z0"] = task.initial_gap(c["z0"])
        lead = _make_lead(c["lead"], params)
        task.check_lead(lead)
        out["lead"] = lead
        n = c["rear_vehicles_count"]
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise ConfigError(
                f"config['rear_vehicles_count']={n!r} is invalid: expected an integer in "
                f"[0, {self.MAX_REAR_VEHICLES}]"
            )
        if not 0 <= n <= self.MAX_REAR_VEHICLES:
            raise ConfigError(
                f"config['rear_vehicles_count']={n!r} is invalid: expected an integer in "
                f"[0, {self.MAX_REAR_VEHICLES}]"
            )
        if c["duration"] is not None:
            _real("duration", c["duration"], lambda x: x > 0, "None or a duration > 0 [s]")
        _real("road_length", c["road_length"], lambda x: x > 0, "a length > 0 [m]")
        for key in ("screen_width", "screen_height"):
            px = c[key]
            if isinstance(px, bool) or not isinstance(px, (int, np.integer)) or px < 1:
                raise ConfigError(
                    f"config[{key!r}]={px!r} is invalid: expected an integer >= 1 [px]"
                )
        _real("scaling", c["scaling"], lambda x: x > 0, "a scale > 0 [px/m]")
        centre = c["centering_position"]
        if (
            not isinstance(centre, (list, tuple))
            or len(centre) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in centre)
            or not all(math.isfinite(x) for x in centre)
        ):
            raise ConfigError(
                f"config['centering_position']={centre!r} is invalid: expected two finite "
                "numbers [x, y] (fractions of the screen)"
            )
        for key in ("show_trajectories", "render_agent", "real_time_rendering"):
            if not isinstance(c[key], (bool, np.bool_)):
                raise ConfigError(f"config[{key!r}]={c[key]!r} is invalid: expected True or False")
        if c["action"] != _ACTION_CONFIG:
            raise ConfigError(
                f"config['action']={c['action']!r} is invalid: the action of "
                f"{type(self).__name__} is fixed to {_ACTION_CONFIG} (a traction force mapped "
                "as in ACC-v0)"
            )
        self._check_observation_config(c["observation"])
        out["force_map"] = ForceMap.of(params)
        out["_acc_observation_space"] = task.observation_space()
        return out

    @staticmethod
    def _check_observation_config(obs: object) -> None:
        if not isinstance(obs, Mapping) or "type" not in obs:
            raise ConfigError(
                f"config['observation']={obs!r} is invalid: expected a mapping with a 'type', "
                f"one of {list(OBSERVATION_TYPES)}"
            )
        kind = obs["type"]
        if kind not in OBSERVATION_TYPES:
            raise ConfigError(
                f"unknown observation type {kind!r}; valid choices are {list(OBSERVATION_TYPES)}"
            )
        if kind == ACC_OBSERVATION:
            valid = ["type"]
        else:
            sig = inspect.signature(_HW_OBSERVATIONS[kind].__init__).parameters
            valid = [
                "type",
                *(
                    n
                    for n, p in sig.items()
                    if n not in ("self", "env") and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)
                ),
            ]
        unknown = sorted(set(obs) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown parameter(s) {unknown} of observation type {kind!r}; valid ones "
                f"are {valid}"
            )

    def update_metadata(self, video_real_time_ratio: float = 1.0) -> None:
        """``render_fps``: one frame per action, in real time by default [Hz]."""
        self.metadata = {
            **type(self).metadata,
            "render_fps": video_real_time_ratio * self.config["policy_frequency"],
        }

    def define_spaces(self) -> None:
        """Build the observation and action types; keep the spaces if they did not change."""
        obs_cfg = self.config["observation"]
        if obs_cfg["type"] == ACC_OBSERVATION:
            self.observation_type = ACCStateObservation(self)
        else:
            kwargs = {k: v for k, v in obs_cfg.items() if k != "type"}
            self.observation_type = _HW_OBSERVATIONS[obs_cfg["type"]](self, **kwargs)
            parts = [
                self.observation_type,
                *getattr(self.observation_type, "observation_types", []),
            ]
            for part in parts:
                viewer = getattr(part, "viewer", None)
                if viewer is not None and viewer.offscreen:
                    viewer.enabled = True  # highway-env draws nothing if SDL_VIDEODRIVER=dummy
        self.action_type = ForceAction(self, self.force_map, self.params)
        obs_space = self.observation_type.space()
        if self.observation_space is None or obs_space != self.observation_space:
            self.observation_space = obs_space
        act_space = self.action_type.space()
        if self.action_space is None or act_space != self.action_space:
            self.action_space = act_space

    # ------------------------------------------------------------------ state
    def _lead_speed(self) -> float:
        return self.task.check_lead_speed(float(self.lead_vehicle.speed), self._k * self.params.dt)

    def _acc_observation(self) -> np.ndarray:
        return self.task.observation(*self._state)

    # ------------------------------------------------------------------ scene
    def _reset(self) -> None:
        self._create_road()
        self._create_vehicles()

    def _create_road(self) -> None:
        """One straight lane, ``road_length`` long."""
        self.road = Road(
            network=RoadNetwork.straight_road_network(
                1, length=float(self.config["road_length"]), speed_limit=IDMLead.SPEED_LIMIT
            ),
            np_random=self.np_random,
            record_history=self.config["show_trajectories"],
            neighbour_vehicles_connected_lanes=self.config["neighbour_vehicles_connected_lanes"],
        )

    def _create_vehicles(self, v0: float | None = None, z0: float | None = None) -> None:
        """The ego, the lead ``z0`` ahead and the rear cars; draws from ``self.np_random``."""
        p = self.params
        rng = self.np_random
        if v0 is None:
            v0 = self.task.initial_speed(self.v0, rng)
        z0 = self.z0 if z0 is None else z0
        n_rear = int(self.config["rear_vehicles_count"])
        spacing = 12.0 + 1.0 * v0 + Vehicle.LENGTH  # [m] highway-env's default spacing
        x_ego = 20.0 + n_rear * 1.1 * spacing  # [m] centre of the ego
        ego = ACCVehicle(self.road, [x_ego, 0.0], 0.0, v0, params=p)
        ego.color = self.EGO_COLOR
        if isinstance(self.lead, IDMLead):
            speed = p.vf if self.lead.speed is None else self.lead.speed
            target = self.lead.draw_target(rng)
            x_lead = x_ego + z0 + 0.5 * (Vehicle.LENGTH + IDMVehicle.LENGTH)
            lead = IDMVehicle(
                self.road, [x_lead, 0.0], 0.0, speed, target_speed=target, enable_lane_change=False
            )
        else:
            self.lead.reset(rng)
            x_lead = x_ego + z0 + 0.5 * (Vehicle.LENGTH + ProfileLeadVehicle.LENGTH)
            lead = ProfileLeadVehicle(self.road, [x_lead, 0.0], self.lead)
        lead.color = self.LEAD_COLOR
        self.controlled_vehicles = [ego]
        self.lead_vehicle = lead
        self.road.vehicles = [ego, lead]
        rear_type = hw_utils.class_from_path(self.config["other_vehicles_type"])
        x = x_ego
        for _ in range(n_rear):
            x -= spacing * float(rng.uniform(0.9, 1.1))
            car = rear_type(self.road, [x, 0.0], 0.0, v0, target_speed=IDMLead.SPEED_LIMIT)
            if hasattr(car, "enable_lane_change"):
                car.enable_lane_change = False
            self.road.vehicles.append(car)
        for vehicle in self.road.vehicles:
            vehicle.check_collisions = False  # the env decides collisions from z

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode; ``options`` may hold ``v0`` [m/s], ``z0`` [m] and ``config``."""
        gym.Env.reset(self, seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"v0", "z0", "config"})
        if unknown:
            raise InputError(
                f"unknown reset option(s) {unknown}; valid ones are ['config', 'v0', 'z0']"
            )
        if options.get("config"):
            self.configure(options["config"])
        v0 = options.get("v0")
        if v0 is not None:
            v0 = self.task.check_v0(v0, InputError)
        z0 = options.get("z0")
        if z0 is not None:
            z0 = self.task.check_z0(z0, InputError)
        self.time = 0.0
        self.steps = 0
        self._k = 0
        self.done = False
        self._create_road()
        self._create_vehicles(v0=v0, z0=z0)
        ego = self.vehicle
        z = self.z0 if z0 is None else z0
        self._state = (float(ego.speed), z, self._lead_speed())
        self._episode_cost = 0.0
        self.define_spaces()
        return self.observation_type.observe(), {"t": 0.0}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._state is None or self.road is None:
            raise ResetNeeded("Cannot call ACCHighwayEnv.step() before calling reset()")
        a, clipped = self.task.clip_action(scalar_action(action))
        p = self.params
        z = self._state[1]
        ego, lead = self.vehicle, self.lead_vehicle
        x_lead = float(lead.position[0])
        ego.step_distance = 0.0
        if isinstance(lead, ProfileLeadVehicle):
            lead.step_distance = 0.0
        self._simulate(np.array([a], dtype=np.float64))
        if isinstance(lead, ProfileLeadVehicle):
            lead_distance = lead.step_distance  # [m] the profile's exact distance
        else:
            lead_distance = float(lead.position[0]) - x_lead  # [m] highway-env's kinematics
        self._k += 1
        self.time = self._k * p.dt
        z1 = z + lead_distance - ego.step_distance
        v1 = float(ego.speed)
        self._state = (v1, z1, self._lead_speed())
        if self.task.collision(z1):
            for vehicle in (ego, lead):
                vehicle.crashed = True
                vehicle.color = VehicleGraphics.RED
        u = ego.force
        self._last = {"u": u, "clipped": clipped}
        self._episode_cost += self.task.cost(z1)
        obs = self.observation_type.observe()
        reward = self._reward(a)
        terminated = self._is_terminated()
        truncated = self._is_truncated()
        info = self._info(obs, a)
        return obs, reward, terminated, truncated, info

    def _simulate(self, action: np.ndarray | None = None) -> None:
        """``_frames`` simulation steps of ``params.dt / _frames`` with the action held."""
        frames = self._frames
        h = self.params.dt / frames  # [s]
        for frame in range(frames):
            if frame == 0 and action is not None:
                self.action_type.act(action)
            self.road.act()
            self.road.step(h)
            self.steps += 1
            if frame < frames - 1:
                self._automatic_rendering()
        self.enable_auto_render = False

    def _reward(self, action: Any) -> float:
        """``ACC-v0``'s reward: speed tracking of ``vT`` minus a comfort term."""
        return self.task.reward(self._state[0], self._last["u"])

    def _rewards(self, action: Any) -> dict[str, float]:
        """The two terms of :meth:`_reward`, which is their sum."""
        task = self.task
        return {
            "tracking": task.tracking_reward(self._state[0]),
            "comfort": -task.comfort_penalty(self._last["u"]),
        }

    def _is_terminated(self) -> bool:
        """A collision with the lead, ``z <= 0``."""
        return bool(self.task.collision(self._state[1]))

    def _is_truncated(self) -> bool:
        """After ``config["duration"]`` seconds, if set."""
        duration = self.config["duration"]
        return duration is not None and self._k * self.params.dt >= duration - 1e-9

    def _info(self, obs: Any, action: Any = None) -> dict[str, Any]:
        z = self._state[1]
        return StepInfo(
            {
                "cost": np.float64(self.task.cost(z)),
                EPISODE_COST: np.float64(self._episode_cost),
                "collision": bool(self.task.collision(z)),
                "t": self._k * self.params.dt,
                "u": self._last["u"],
                "action_clipped": self._last["clipped"],
            }
        )

    # ------------------------------------------------------------------ render
    def render(self) -> np.ndarray | None:
        """An RGB image (``uint8``, ``screen_height`` x ``screen_width``) from highway-env."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Set render_mode="rgb_array" at initialisation, e.g. '
                'gym.make("ncbf_gym/ACCHighway-v0", render_mode="rgb_array")'
            )
            return None
        if self.road is None:
            raise ResetNeeded("Cannot call ACCHighwayEnv.render() before calling reset()")
        if self.viewer is None:
            _headless_video_driver()
            self.viewer = EnvViewer(self)
            # highway-env disables drawing under SDL_VIDEODRIVER=dummy, although offscreen
            # surfaces need no display: draw anyway.
            self.viewer.enabled = True
        self.enable_auto_render = True
        self.viewer.display()
        return self.viewer.get_image()

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["viewer"] = None  # pygame surfaces do not pickle; rebuilt on render()
        state["_record_video_wrapper"] = None
        return state


def _headless_video_driver() -> None:
    """Use SDL's dummy video driver when there is no display (offscreen rendering only)."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


# ---------------------------------------------------------------------- pre-filtered id
