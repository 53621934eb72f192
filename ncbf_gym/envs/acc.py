"""The paper's adaptive-cruise-control scenario as a Gymnasium environment."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from ncbf_gym import dynamics
from ncbf_gym._stepinfo import StepInfo
from ncbf_gym.actions import ForceMap, scalar_action
from ncbf_gym.envs.task import (
    COMFORT_WEIGHT,
    EPISODE_COST,
    GAP_RANGE,
    V0_RANGE,
    ACCTask,
    check_v0,
    check_z0,
    top_speed,
)
from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.lead import LeadProfile, make_lead
from ncbf_gym.params import ACCParams

__all__ = ["ACCEnv", "ACCInterface", "top_speed", "check_v0", "check_z0"]


class ACCInterface:
    """What a safety filter reads of an ACC environment, shared by ``ACCEnv`` and
    ``ACCHighwayEnv``: the action-force map and the state ``acc_state``; and the task's
    constants (:mod:`ncbf_gym.envs.task`) under the names the environments give them.

    The class using it sets ``force_map`` (:class:`~ncbf_gym.actions.ForceMap`) and
    ``task`` (:class:`~ncbf_gym.envs.task.ACCTask`), and keeps ``_state = (v, z, v_lead)``
    (``None`` before the first reset).
    """

    V0_RANGE = V0_RANGE  # [m/s]
    """Range of the initial speed drawn when ``v0`` is None [m/s] (the task's)."""
    gap_range = GAP_RANGE  # [m]
    """Range of the gap sensor: the observed gap saturates here [m] (the task's)."""
    COMFORT_WEIGHT = COMFORT_WEIGHT  # [-]
    """Weight of the comfort term ``(u / u_scale)^2`` in the reward (the task's)."""

    force_map: ForceMap
    task: ACCTask
    _state: tuple[float, float, float] | None = None

    def action_to_force(self, action: float) -> float:
        """Traction force [N] of an action in ``[-1, 1]`` (linear, no clipping)."""
        return self.force_map.force(float(action))

    def force_to_action(self, u: float) -> float:
        """Action of a traction force [N] (the inverse of :meth:`action_to_force`)."""
        return self.force_map.action(float(u))

    @property
    def acc_state(self) -> tuple[float, float, float]:
        """``(v [m/s], z [m], v_lead [m/s])`` now, as floats: what a safety filter reads."""
        if self._state is None:
            raise ResetNeeded(f"{type(self).__name__}.acc_state is undefined before reset()")
        return self._state


class ACCEnv(ACCInterface, gym.Env):
    """Adaptive cruise control: the ego follows a lead vehicle on a straight lane.

    The longitudinal model of the paper (Yang et al., eqs. 25-26), integrated exactly as
    :func:`ncbf_gym.dynamics.step` does (the exact flow over each 0.1 s zero-order-hold
    period; the ego never reverses, ``v >= 0``)::

        v' = (u - Fr(v)) / M,    z' = v_lead - v,    Fr(v) = r0 sgn(v) + r1 v + r2 v^2

    The lead follows a profile of :mod:`ncbf_gym.lead` (``"constant"`` is the paper's); the
    gap integrates the exact distance the lead travels in each period.

    The reward, the cost, the termination, the observation and its bounds, and the checks
    of the lead's speed and the initial state below are the rules of ``self.task``
    (:class:`~ncbf_gym.envs.task.ACCTask`), the same for ``ACCVectorEnv`` and
    ``ACCHighwayEnv``.

    .. rubric:: Action Space

    ``Box(-1, 1, (1,), float32)``, mapped linearly onto the input limits (eq. 31):

    === ============== ====================== ====================== ====
    Num Action         Min                    Max                    Unit
    === ============== ====================== ====================== ====
    0   traction force -1 = ``-cd M g`` brake +1 = ``ca M g`` thrust -
    === ============== ====================== ====================== ====

    With the paper's values ``[-1, 1] -> [-6474.6, 6474.6] N`` (0.4 g each way). An action
    outside ``[-1, 1]`` is clipped to it, as Gymnasium's ``ClipAction`` does
    (``info["action_clipped"]`` is True exactly then). Accepted: an array of shape ``(1,)``
    of any float or integer dtype (float64 is used as given, no rounding to float32), a 0-d
    array or numpy scalar, a Python float or int. A string, another shape (e.g. ``(1, 1)``),
    a non-numeric dtype (bool, complex, object, str), NaN or infinity raises ``InputError``
    naming the action and the expected shape (:func:`ncbf_gym.actions.scalar_action`).

    .. rubric:: Observation Space

    ``Box(float32)`` in physical units:

    === =============== =================== ===================== ====
    Num Observation     Min                 Max                   Unit
    === =============== =================== ===================== ====
    0   ego speed ``v`` 0                   ``top_speed`` (151.2) m/s
    1   gap ``z``       ``-top_speed * dt`` ``gap_range`` (1000)  m
    2   lead speed      0                   ``vmax`` (55)         m/s
    === =============== =================== ===================== ====

    ``top_speed`` is where the resistance equals full traction (no input can go faster);
    the gap can only be negative on the step that collides; beyond ``gap_range`` the gap
    sensor saturates (the true gap is in :attr:`acc_state`). The lead's speed must stay
    within ``[0, vmax]``.

    .. rubric:: Rewards

    Per step, from the speed after the step and the force ``u`` applied::

        r = 1 - min(1, ((v - vT) / max(vT, 1 m/s))^2) - 0.1 (u / max(ca, cd) M g)^2

    i.e. speed tracking of ``vT`` (24 m/s) in ``[0, 1]`` minus a small comfort term in
    ``[0, 0.1]``. A 300-step episode scores in ``[-30, 300]``: the paper's controller
    behind the paper's lead (13.89 m/s) scores 250-263 (for v0 in [0, 30] m/s; following
    at 13.9 m/s earns 0.82 per step); a car parked at 0 m/s scores 0.
    There is no explicit crash penalty: a collision ends the episode and forfeits the
    remaining (non-negative) tracking reward. Safety is reported separately as a cost.

    .. rubric:: Starting State

    ``v0`` if given, else uniform in :attr:`V0_RANGE` = [0, 30] m/s from ``self.np_random``;
    ``z0`` if given, else ``params.z0`` = 100 m; the lead at its profile's ``t = 0`` speed.
    ``reset(options={"v0": ..., "z0": ...})`` overrides both for one episode.

    .. rubric:: Episode End

    * Termination: collision, ``z <= 0``.
    * Truncation: by ``max_episode_steps`` (300 = the paper's 30 s for the registered ids).

    ``info["cost"]`` is 1.0 on a step that ends with ``z < a0`` (a safety violation), else 0.0
    (the Safety-Gymnasium convention; a ``numpy.float64``), and ``info["episode_cost"]`` the
    episode's running total of it. ``info`` also has ``collision`` (bool), ``t`` (time after
    the step [s]), ``u`` (force applied [N]) and ``action_clipped`` (bool).

    .. rubric:: Arguments

    Args:
        v0: Initial ego speed [m/s], in ``[0, top_speed]``; ``None`` draws it.
        z0: Initial gap [m], in ``(0, gap_range]``; ``None`` is ``params.z0``.
        lead: A built-in profile name (``ncbf_gym.lead.LEAD_PROFILES``), a mapping
            ``{"name": ..., **overrides}``, a ``LeadProfile`` or a callable ``t -> v_lead``.
        params: ``ACCParams``, a dict of overrides of its fields, or ``None`` (the paper's).
        render_mode: ``None`` or ``"rgb_array"`` (the two cars and the gap).

    Raises:
        ConfigError: On an invalid argument (the message says what is expected).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        v0: float | None = None,
        z0: float | None = None,
        lead: str | LeadProfile | Any = "constant",
        params: ACCParams | dict | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.params = ACCParams.coerce(params)
        p = self.params
        self.task = task = ACCTask(p)  # reward, cost, termination, observation, checks
        self.top_speed = task.v_top  # [m/s]
        self.v0 = None if v0 is None else task.check_v0(v0, ConfigError)
        self.z0 = task.initial_gap(z0)
        self.lead = make_lead(lead, p)
        task.check_lead(self.lead)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"unknown render_mode {render_mode!r}; valid choices are "
                f"{[None, *self.metadata['render_modes']]}"
            )
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = task.observation_space()
        self.force_map = ForceMap.of(p)  # actions [-1, 1] -> forces [u_min, u_max] [N]
        self._state: tuple[float, float, float] | None = None  # (v, z, v_lead)
        self._k = 0  # steps since reset

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Time since the start of the episode [s]."""
        return self._k * self.params.dt

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options`` may hold ``v0`` [m/s] and ``z0`` [m] for this one."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"v0", "z0"})
        if unknown:
            raise InputError(f"unknown reset option(s) {unknown}; valid ones are ['v0', 'z0']")
        task = self.task
        v0, z0 = options.get("v0"), options.get("z0")
        v0 = self.v0 if v0 is None else task.check_v0(v0, InputError)
        v = task.initial_speed(v0, self.np_random)
        z = self.z0 if z0 is None else task.check_z0(z0, InputError)
        self.lead.reset(self.np_random)
        self._k = 0
        v_lead = task.check_lead_speed(self.lead.speed(0.0), 0.0)
        self._state = (v, z, v_lead)
        self._episode_cost = 0.0
        return task.observation(v, z, v_lead), {"t": 0.0}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise ResetNeeded("Cannot call ACCEnv.step() before calling reset()")
        task = self.task
        a, clipped = task.clip_action(scalar_action(action))
        p = self.params
        u = self.force_map.force(a)  # [N]
        v, z, v_lead = self._state
        dt = p.dt
        lead_distance = self.lead.distance(self._k * dt, dt)  # [m]
        v1, z1, _ = dynamics.step(v, z, v_lead, u, p, lead_distance=lead_distance)
        self._k += 1
        t1 = self._k * dt
        v1, z1 = float(v1), float(z1)
        vl1 = task.check_lead_speed(self.lead.speed(t1), t1)
        self._state = (v1, z1, vl1)
        obs, reward, cost, collision = task.outcome(v1, z1, vl1, u)
        self._episode_cost += cost
        info = StepInfo(
            {
                "cost": np.float64(cost),
                EPISODE_COST: np.float64(self._episode_cost),
                "collision": collision,
                "t": t1,
                "u": u,
                "action_clipped": clipped,
            }
        )
        return obs, reward, collision, False, info

    # ------------------------------------------------------------------ render
    def render(self) -> np.ndarray | None:
        """An RGB image (``uint8``, 160 x 600) of the two cars, the gap and the speeds."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Set render_mode="rgb_array" at initialisation, e.g. '
                'gym.make("ncbf_gym/ACC-v0", render_mode="rgb_array")'
            )
            return None
        if self._state is None:
            raise ResetNeeded("Cannot call ACCEnv.render() before calling reset()")
        return _draw(self._state, self.params, self.top_speed)


# ---------------------------------------------------------------------- drawing
_W, _H = 600, 160  # [px]
_CAR_LEN = 4.5  # [m] drawn length of a car
_SKY = (235, 241, 247)
_ROAD = (90, 90, 96)
_LANE = (230, 230, 230)
_EGO = (40, 90, 200)
_LEAD = (200, 50, 40)
_SAFE = (255, 200, 120)
_GAP_OK = (40, 170, 80)
_GAP_BAD = (220, 30, 30)


def _box(img: np.ndarray, x0: float, x1: float, y0: int, y1: int, color) -> None:
    a, b = int(max(0, min(_W, round(x0)))), int(max(0, min(_W, round(x1))))
    if b > a:
        img[y0:y1, a:b] = color


def _draw(state: tuple[float, float, float], params: ACCParams, v_top: float) -> np.ndarray:
    v, z, v_lead = state
    img = np.empty((_H, _W, 3), dtype=np.uint8)
    img[:] = _SKY
    road_top, road_bot = 40, 110
    img[road_top:road_bot] = _ROAD
    # Scale: the ego's rear at 20 px, the lead's front at most 20 px from the right edge.
    span = min(max(z, params.a0) + 2 * _CAR_LEN + 10.0, 400.0)  # [m]
    scale = (_W - 40) / span  # [px/m]
    x_ego_front = 20 + _CAR_LEN * scale
    shown_gap = min(max(z, -_CAR_LEN), span - 2 * _CAR_LEN - 10.0)
    x_lead_rear = x_ego_front + shown_gap * scale
    for x in range(0, _W, 40):  # lane markings
        img[74:76, x : x + 20] = _LANE
    _box(img, x_ego_front, x_ego_front + params.a0 * scale, 52, 98, _SAFE)  # safe distance a0
    _box(img, 20, x_ego_front, 60, 90, _EGO)
    _box(img, x_lead_rear, x_lead_rear + _CAR_LEN * scale, 60, 90, _LEAD)
    gap_color = _GAP_OK if z >= params.a0 else _GAP_BAD
    _box(img, x_ego_front, max(x_lead_rear, x_ego_front + 1), 100, 104, gap_color)
    # Speed bars: ego (blue) and lead (red) on the same scale, target speed vT marked.
    bar = (_W - 40) / max(v_top, 1.0)  # [px per m/s]
    _box(img, 20, 20 + v * bar, 120, 130, _EGO)
    _box(img, 20, 20 + v_lead * bar, 138, 148, _LEAD)
    _box(img, 20 + params.vT * bar - 1, 20 + params.vT * bar + 1, 116, 152, (0, 0, 0))
    return img
