"""The paper's adaptive-cruise-control scenario as a Gymnasium environment."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from ncbf_gym import dynamics
from ncbf_gym.actions import ForceMap, scalar_action
from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.lead import LeadProfile, make_lead
from ncbf_gym.params import ACCParams

__all__ = ["ACCEnv", "ACCInterface", "top_speed", "check_v0", "check_z0"]


def top_speed(params: ACCParams) -> float:
    """The ego's top speed under full traction, where ``Fr(v) = ca M g`` [m/s].

    Raises:
        ConfigError: With ``r1 = r2 = 0`` there is no finite top speed.
    """
    u_max = params.u_max
    if params.r2 > 0:
        disc = params.r1 * params.r1 + 4.0 * params.r2 * (u_max - params.r0)
        return max((-params.r1 + math.sqrt(max(disc, 0.0))) / (2.0 * params.r2), 0.0)
    if params.r1 > 0:
        return max((u_max - params.r0) / params.r1, 0.0)
    raise ConfigError(
        "ACCEnv needs r1 > 0 or r2 > 0 so that the ego has a finite top speed "
        f"(got r1={params.r1}, r2={params.r2})"
    )


def check_v0(v0: object, v_top: float, err: type[Exception]) -> float:
    """``v0`` as a float in ``[0, v_top]`` [m/s], else ``err`` naming it."""
    if isinstance(v0, bool) or not isinstance(v0, (int, float, np.floating, np.integer)):
        raise err(f"v0={v0!r} is invalid: expected a speed in [0, {v_top:.4g}] m/s")
    x = float(v0)
    if not 0.0 <= x <= v_top:
        raise err(
            f"v0={v0!r} is invalid: expected a speed in [0, {v_top:.4g}] m/s (the ego's top speed)"
        )
    return x


def check_z0(z0: object, gap_range: float, err: type[Exception]) -> float:
    """``z0`` as a float in ``(0, gap_range]`` [m], else ``err`` naming it."""
    if isinstance(z0, bool) or not isinstance(z0, (int, float, np.floating, np.integer)):
        raise err(f"z0={z0!r} is invalid: expected a gap in (0, {gap_range}] m")
    x = float(z0)
    if not 0.0 < x <= gap_range:
        raise err(
            f"z0={z0!r} is invalid: expected a gap in (0, {gap_range}] m (z <= 0 is a collision)"
        )
    return x


class ACCInterface:
    """What a safety filter reads of an ACC environment, shared by ``ACCEnv`` and
    ``ACCHighwayEnv``: the action-force map and the state ``acc_state``.

    The class using it sets ``force_map`` (:class:`~ncbf_gym.actions.ForceMap`) and keeps
    ``_state = (v, z, v_lead)`` (``None`` before the first reset).
    """

    force_map: ForceMap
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
    :func:`ncbf_gym.dynamics.step` does (classical RK4, 10 substeps per 0.1 s zero-order-hold
    period; the ego never reverses, ``v >= 0``)::

        v' = (u - Fr(v)) / M,    z' = v_lead - v,    Fr(v) = r0 sgn(v) + r1 v + r2 v^2

    The lead follows a profile of :mod:`ncbf_gym.lead` (``"constant"`` is the paper's); the
    gap integrates the exact distance the lead travels in each period.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``, mapped linearly onto the input limits (eq. 31):

    | Num | Action          | Min                    | Max                    | Unit |
    |-----|-----------------|------------------------|------------------------|------|
    | 0   | traction force  | -1 = ``-cd M g`` brake | +1 = ``ca M g`` thrust | -    |

    With the paper's values ``[-1, 1] -> [-6474.6, 6474.6] N`` (0.4 g each way). An action
    outside ``[-1, 1]`` is clipped to it (``info["action_clipped"]`` is then True); a NaN or
    infinite action, or one that is not a single number, raises ``InputError``. Actions of
    any float dtype are accepted; float64 is used as given (no rounding to float32).

    ## Observation Space

    ``Box(float32)`` in physical units:

    | Num | Observation     | Min                | Max                      | Unit |
    |-----|-----------------|--------------------|--------------------------|------|
    | 0   | ego speed ``v`` | 0                  | ``top_speed`` (151.2)    | m/s  |
    | 1   | gap ``z``       | ``-top_speed * dt``| ``gap_range`` (1000)     | m    |
    | 2   | lead speed      | 0                  | ``vmax`` (55)            | m/s  |

    ``top_speed`` is where the resistance equals full traction (no input can go faster);
    the gap can only be negative on the step that collides; beyond ``gap_range`` the gap
    sensor saturates (the true gap is in :attr:`acc_state`). The lead's speed must stay
    within ``[0, vmax]``.

    ## Rewards

    Per step, from the speed after the step and the force ``u`` applied::

        r = 1 - min(1, ((v - vT) / max(vT, 1 m/s))^2) - 0.1 (u / max(ca, cd) M g)^2

    i.e. speed tracking of ``vT`` (24 m/s) in ``[0, 1]`` minus a small comfort term in
    ``[0, 0.1]``. A 300-step episode scores in ``[-30, 300]``: the paper's controller
    behind the paper's lead (13.89 m/s) scores 250-263 (for v0 in [0, 30] m/s; following
    at 13.9 m/s earns 0.82 per step); a car parked at 0 m/s scores 0.
    There is no explicit crash penalty: a collision ends the episode and forfeits the
    remaining (non-negative) tracking reward. Safety is reported separately as a cost.

    ## Starting State

    ``v0`` if given, else uniform in :attr:`V0_RANGE` = [0, 30] m/s from ``self.np_random``;
    ``z0`` if given, else ``params.z0`` = 100 m; the lead at its profile's ``t = 0`` speed.
    ``reset(options={"v0": ..., "z0": ...})`` overrides both for one episode.

    ## Episode End

    * Termination: collision, ``z <= 0``.
    * Truncation: by ``max_episode_steps`` (300 = the paper's 30 s for the registered ids).

    ``info["cost"]`` is 1.0 on a step that ends with ``z < a0`` (a safety violation), else 0.0
    (the Safety-Gymnasium convention). ``info`` also has ``collision`` (bool), ``t`` (time
    after the step [s]), ``u`` (force applied [N]) and ``action_clipped`` (bool).

    ## Arguments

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

    V0_RANGE = (0.0, 30.0)  # [m/s]
    """Range of the initial speed drawn when ``v0`` is None [m/s]."""
    gap_range = 1000.0  # [m]
    """Range of the gap sensor: the observed gap saturates here [m]."""
    COMFORT_WEIGHT = 0.1  # [-]
    """Weight of the comfort term ``(u / u_scale)^2`` in the reward."""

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
        self.top_speed = max(top_speed(p), p.vmax)  # [m/s]
        self.v0 = None if v0 is None else self._check_v0(v0, ConfigError)
        if z0 is None:
            if not p.z0 <= self.gap_range:
                raise ConfigError(
                    f"params.z0={p.z0} exceeds the gap sensor range {self.gap_range} m"
                )
            self.z0 = p.z0
        else:
            self.z0 = self._check_z0(z0, ConfigError)
        self.lead = make_lead(lead, p)
        if self.lead.max_speed is not None and self.lead.max_speed > p.vmax:
            raise ConfigError(
                f"lead profile {self.lead!r} reaches {self.lead.max_speed} m/s, above "
                f"vmax = {p.vmax} m/s (the bound of the lead-speed observation)"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"unknown render_mode {render_mode!r}; valid choices are "
                f"{[None, *self.metadata['render_modes']]}"
            )
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._z_low = -self.top_speed * p.dt  # [m] lowest gap after a colliding step
        self.observation_space = spaces.Box(
            low=np.array([0.0, self._z_low, 0.0], dtype=np.float32),
            high=np.array([self.top_speed, self.gap_range, p.vmax], dtype=np.float32),
            dtype=np.float32,
        )
        self.force_map = ForceMap.of(p)  # actions [-1, 1] -> forces [u_min, u_max] [N]
        self._u_scale = max(p.u_max, -p.u_min)  # [N] comfort normalisation
        self._v_scale = max(p.vT, 1.0)  # [m/s] tracking normalisation
        self._state: tuple[float, float, float] | None = None  # (v, z, v_lead)
        self._k = 0  # steps since reset

    # ------------------------------------------------------------------ checks
    def _check_v0(self, v0: object, err: type[Exception]) -> float:
        return check_v0(v0, self.top_speed, err)

    def _check_z0(self, z0: object, err: type[Exception]) -> float:
        return check_z0(z0, self.gap_range, err)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Time since the start of the episode [s]."""
        return self._k * self.params.dt

    def _lead_speed(self, t: float) -> float:
        v = self.lead.speed(t)
        if not 0.0 <= v <= self.params.vmax:
            raise InputError(
                f"lead speed v_lead={v!r} at t={t:.6g} s is outside [0, vmax = "
                f"{self.params.vmax}] m/s"
            )
        return v

    def _obs(self) -> np.ndarray:
        v, z, v_lead = self._state
        z = min(max(z, self._z_low), self.gap_range)
        return np.array([min(v, self.top_speed), z, v_lead], dtype=np.float32)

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
        if options.get("v0") is not None:
            v = self._check_v0(options["v0"], InputError)
        elif self.v0 is not None:
            v = self.v0
        else:
            v = float(self.np_random.uniform(*self.V0_RANGE))
        z = self.z0 if options.get("z0") is None else self._check_z0(options["z0"], InputError)
        self.lead.reset(self.np_random)
        self._k = 0
        self._state = (v, z, self._lead_speed(0.0))
        return self._obs(), {"t": 0.0}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise ResetNeeded("Cannot call ACCEnv.step() before calling reset()")
        a = scalar_action(action)
        clipped = a < -1.0 or a > 1.0
        if clipped:
            a = min(max(a, -1.0), 1.0)
        p = self.params
        u = self.force_map.force(a)  # [N]
        v, z, v_lead = self._state
        dt = p.dt
        lead_distance = self.lead.distance(self._k * dt, dt)  # [m]
        v1, z1, _ = dynamics.step(v, z, v_lead, u, p, lead_distance=lead_distance)
        self._k += 1
        t1 = self._k * dt
        v1, z1 = float(v1), float(z1)
        self._state = (v1, z1, self._lead_speed(t1))

        e = (v1 - p.vT) / self._v_scale
        c = u / self._u_scale
        reward = 1.0 - min(1.0, e * e) - self.COMFORT_WEIGHT * c * c
        collision = z1 <= 0.0
        info = {
            "cost": 1.0 if z1 < p.a0 else 0.0,
            "collision": collision,
            "t": t1,
            "u": u,
            "action_clipped": clipped,
        }
        return self._obs(), reward, collision, False, info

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
