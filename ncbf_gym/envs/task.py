"""The rules of the ACC task, defined once for ``ACC-v0``, its vector env and ``ACCHighway-v0``.

The dynamics (:mod:`ncbf_gym.dynamics`) say how the cars move; this module says what an
environment makes of the state: its reward, its cost, when an episode ends, what it
observes and within which bounds, which lead speeds and initial states are valid, and the
ego's top speed. :class:`~ncbf_gym.envs.acc.ACCEnv`,
:class:`~ncbf_gym.envs.vector.ACCVectorEnv` and
:class:`~ncbf_gym.envs.highway.ACCHighwayEnv` each hold an :class:`ACCTask` and apply it.

Each rule is one compiled function of floats (numba, below :class:`ACCTask`, with the
task's constants in :class:`Rules`), from which every path is built: the methods of
:class:`ACCTask` call it on a float (through its compiled entry point) or on each element
of a numpy array (a compiled loop), and the vector env's compiled step calls it per
environment. So every path gives the scalar case's value, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple, TypeVar

import numpy as np
from gymnasium import spaces
from numba import njit

from ncbf_gym._compiled import entry_point
from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.params import ACCParams

__all__ = [
    "ACCTask",
    "Rules",
    "clip_rule",
    "tracking_rule",
    "comfort_rule",
    "reward_rule",
    "cost_rule",
    "collision_rule",
    "observe_rule",
    "outcome_rule",
    "EPISODE_COST",
    "COMFORT_WEIGHT",
    "GAP_RANGE",
    "OBSERVATION_FIELDS",
    "V0_RANGE",
    "check_v0",
    "check_z0",
    "top_speed",
]

EPISODE_COST = "episode_cost"
"""The ``info`` key of every env's running episode cost: the sum of ``info["cost"]`` over the
episode so far (steps that ended with ``z < a0``) [steps], a ``numpy.float64`` on every step
(an array for a vector env), so that the last step carries the total whatever ends the
episode (e.g. for ``Monitor(env, info_keywords=("episode_cost",))``)."""

V0_RANGE = (0.0, 30.0)  # [m/s]
"""Range of the initial ego speed drawn when no ``v0`` is given [m/s]."""
GAP_RANGE = 1000.0  # [m]
"""Range of the gap sensor: the observed gap saturates here [m]."""
COMFORT_WEIGHT = 0.1  # [-]
"""Weight of the comfort term ``(u / u_scale)^2`` in the reward [-]."""
OBSERVATION_FIELDS = (
    ("v", "ego speed", "m/s"),
    ("z", "gap to the lead (bumper to bumper)", "m"),
    ("v_lead", "lead speed", "m/s"),
)
"""The entries of the observation, in order: ``(name, meaning, unit)`` (the bounds are
those of :meth:`ACCTask.observation_space`)."""

Value = TypeVar("Value", float, np.ndarray)
"""A float, or a numpy array of them (each rule applies elementwise)."""


class Rules(NamedTuple):
    """The constants of the compiled rules (:class:`ACCTask`'s, same names and units)."""

    vT: float
    v_scale: float
    u_scale: float
    a0: float
    v_top: float
    z_low: float
    gap_range: float


@njit(cache=True)
def clip_rule(a):
    """``(min(max(a, -1), 1), a < -1 or a > 1)``: the action [-] clipped, and whether it
    was outside (a NaN passes unflagged)."""
    clipped = a < -1.0 or a > 1.0
    if not clipped:
        return a, False
    return (-1.0 if a < -1.0 else 1.0), True


@njit(cache=True)
def tracking_rule(v, r):
    """Speed tracking ``1 - min(1, ((v - vT) / v_scale)^2)`` in ``[0, 1]`` at ``v`` [m/s]."""
    e = (v - r.vT) / r.v_scale
    return 1.0 - min(1.0, e * e)


@njit(cache=True)
def comfort_rule(u, r):
    """Comfort term ``0.1 (u / u_scale)^2`` in ``[0, 0.1]`` of the force ``u`` [N]."""
    c = u / r.u_scale
    return COMFORT_WEIGHT * c * c


@njit(cache=True)
def reward_rule(v, u, r):
    """Reward of a step: :func:`tracking_rule` at ``v`` [m/s] minus :func:`comfort_rule`
    of ``u`` [N]."""
    return tracking_rule(v, r) - comfort_rule(u, r)


@njit(cache=True)
def cost_rule(z, r):
    """Cost of a step that ends with gap ``z`` [m]: 1.0 if ``z < a0``, else 0.0."""
    return 1.0 if z < r.a0 else 0.0


@njit(cache=True)
def collision_rule(z):
    """Whether a gap ``z`` [m] is a collision, ``z <= 0``: the termination."""
    return z <= 0.0


@njit(cache=True)
def observe_rule(v, z, r):
    """The observed speed and gap: ``(min(v, v_top), min(max(z, z_low), gap_range))``."""
    return min(v, r.v_top), min(max(z, r.z_low), r.gap_range)


@njit(cache=True)
def outcome_rule(v, z, u, r):
    """Every rule that follows a step, at once: ``(v_obs, z_obs, reward, cost, collision)``
    for the speed ``v`` [m/s] and gap ``z`` [m] after it and the force ``u`` [N] applied
    (:func:`observe_rule`, :func:`reward_rule`, :func:`cost_rule`, :func:`collision_rule`)."""
    v_obs, z_obs = observe_rule(v, z, r)
    return v_obs, z_obs, reward_rule(v, u, r), cost_rule(z, r), collision_rule(z)


@njit(cache=True)
def _clip_many(a, out, flags):
    for i in range(a.size):
        out[i], flags[i] = clip_rule(a[i])


@njit(cache=True)
def _tracking_many(v, r, out):
    for i in range(v.size):
        out[i] = tracking_rule(v[i], r)


@njit(cache=True)
def _comfort_many(u, r, out):
    for i in range(u.size):
        out[i] = comfort_rule(u[i], r)


@njit(cache=True)
def _reward_many(v, u, r, out):
    for i in range(v.size):
        out[i] = reward_rule(v[i], u[i], r)


@njit(cache=True)
def _cost_many(z, r, out):
    for i in range(z.size):
        out[i] = cost_rule(z[i], r)


@njit(cache=True)
def _collision_many(z, out):
    for i in range(z.size):
        out[i] = collision_rule(z[i])


@njit(cache=True)
def _observe_many(v, z, v_lead, r, out):
    for i in range(v.size):
        v_obs, z_obs = observe_rule(v[i], z[i], r)
        out[i, 0] = v_obs
        out[i, 1] = z_obs
        out[i, 2] = v_lead[i]


_R = Rules(1.0, 1.0, 1.0, 1.0, 1.0, -1.0, 1.0)  # example constants, for the entry points
_CLIP = entry_point(clip_rule, 1.0)
_TRACKING = entry_point(tracking_rule, 1.0, _R)
_COMFORT = entry_point(comfort_rule, 1.0, _R)
_REWARD = entry_point(reward_rule, 1.0, 1.0, _R)
_COST = entry_point(cost_rule, 1.0, _R)
_COLLISION = entry_point(collision_rule, 1.0)
_OBSERVE = entry_point(observe_rule, 1.0, 1.0, _R)
_OUTCOME = entry_point(outcome_rule, 1.0, 1.0, 1.0, _R)


def _flat(x: Any) -> np.ndarray:
    """``x`` as a C-contiguous float64 array, flat (a view where it can be)."""
    return np.ascontiguousarray(x, dtype=np.float64).reshape(-1)


def _is_float(x: Any) -> bool:
    return type(x) is float or type(x) is int


def top_speed(params: ACCParams) -> float:
    """The ego's top speed under full traction, where ``Fr(v) = ca M g`` [m/s].

    Args:
        params: The ACC parameters.

    Returns:
        The largest root ``v >= 0`` of ``r0 + r1 v + r2 v^2 = u_max`` [m/s] (0 if none).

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


def check_v0(v0: object, v_top: float, err: type[Exception], vmax: float | None = None) -> float:
    """An initial ego speed, checked.

    Args:
        v0: The speed [m/s].
        v_top: The largest valid speed [m/s] (the observation's speed bound,
            ``max(top_speed(params), vmax)``).
        err: The exception class to raise.
        vmax: The parameters' speed limit [m/s], if known: the message then says what
            ``v_top`` is and that ``vmax`` bounds the lead and the filters' speed row,
            not the ego in the env.

    Returns:
        ``v0`` as a float in ``[0, v_top]`` [m/s].

    Raises:
        err: ``v0`` is not a real number in ``[0, v_top]`` (the message names it).
    """
    expected = f"expected a speed in [0, {v_top:.4g}] m/s"
    if vmax is not None and v_top > vmax:
        expected += (
            f"; {v_top:.4g} m/s is the ego's top speed under full traction (Fr(v) = ca M g) "
            f"and the bound of the observed speed; vmax = {vmax:g} m/s bounds the lead's speed "
            "and the safety filters' speed row, not the ego's speed in the env"
        )
    elif vmax is not None:
        expected += " (vmax, the bound of the observed speed, above the ego's top speed)"
    if isinstance(v0, bool) or not isinstance(v0, (int, float, np.floating, np.integer)):
        raise err(f"v0={v0!r} is invalid: {expected}")
    x = float(v0)
    if not 0.0 <= x <= v_top:
        raise err(f"v0={v0!r} is invalid: {expected}")
    return x


def check_z0(z0: object, gap_range: float, err: type[Exception]) -> float:
    """An initial gap, checked.

    Args:
        z0: The gap [m].
        gap_range: The largest valid gap [m] (the gap sensor's range).
        err: The exception class to raise.

    Returns:
        ``z0`` as a float in ``(0, gap_range]`` [m].

    Raises:
        err: ``z0`` is not a real number in ``(0, gap_range]`` (the message names it).
    """
    if isinstance(z0, bool) or not isinstance(z0, (int, float, np.floating, np.integer)):
        raise err(f"z0={z0!r} is invalid: expected a gap in (0, {gap_range}] m")
    x = float(z0)
    if not 0.0 < x <= gap_range:
        raise err(
            f"z0={z0!r} is invalid: expected a gap in (0, {gap_range}] m (z <= 0 is a collision)"
        )
    return x


@dataclasses.dataclass(frozen=True, eq=False)
class ACCTask:
    """The task of the ACC environments for one set of parameters.

    With the speed ``v`` [m/s] and gap ``z`` [m] after a step, the lead's speed ``v_lead``
    [m/s] and the force ``u`` [N] applied during it:

    * action: clipped to ``[-1, 1]`` (and flagged when it was outside);
    * reward: ``1 - min(1, ((v - vT) / max(vT, 1 m/s))^2) - 0.1 (u / max(ca, cd) M g)^2``,
      speed tracking of ``vT`` in ``[0, 1]`` minus a comfort term in ``[0, 0.1]``;
    * cost: 1.0 when ``z < a0``, else 0.0 (the Safety-Gymnasium convention);
    * termination: a collision, ``z <= 0``;
    * observation: ``[min(v, v_top), min(max(z, z_low), gap_range), v_lead]`` as float32,
      in the box ``[0, z_low, 0] .. [v_top, gap_range, vmax]``, with
      ``v_top = max(top_speed(params), vmax)`` and ``z_low = -v_top dt`` (the gap can only
      be negative on the step that collides, by at most one step at top speed);
    * the lead's speed must stay within ``[0, vmax]``;
    * the initial state: ``v0`` in ``[0, v_top]`` (drawn uniformly from :data:`V0_RANGE`
      when not given), ``z0`` in ``(0, gap_range]`` (``params.z0`` when not given).

    The methods of the rules take floats or numpy arrays of one shape (elementwise).

    Args:
        params: The ACC parameters.

    Attributes:
        params: The ACC parameters.
        rules: The constants of the compiled rules (:class:`Rules`).
        v_top: Bound of the observed speed, ``max(top_speed(params), vmax)`` [m/s].
        z_low: Lowest observed gap, ``-v_top dt`` [m].
        gap_range: Highest observed gap, :data:`GAP_RANGE` [m].
        v_scale: Normalisation of the speed error, ``max(vT, 1)`` [m/s].
        u_scale: Normalisation of the force, ``max(u_max, -u_min)`` [N].

    Raises:
        ConfigError: ``params`` give no finite top speed (``r1 = r2 = 0``).
    """

    params: ACCParams
    rules: Rules = dataclasses.field(init=False, repr=False)
    v_top: float = dataclasses.field(init=False)
    z_low: float = dataclasses.field(init=False)
    gap_range: float = dataclasses.field(init=False)
    v_scale: float = dataclasses.field(init=False)
    u_scale: float = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        p = self.params
        v_top = max(top_speed(p), p.vmax)
        derived = {
            "v_top": v_top,  # [m/s]
            "z_low": -v_top * p.dt,  # [m]
            "gap_range": GAP_RANGE,  # [m]
            "v_scale": max(p.vT, 1.0),  # [m/s]
            "u_scale": max(p.u_max, -p.u_min),  # [N]
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)
        object.__setattr__(
            self,
            "rules",
            Rules(
                vT=float(p.vT),
                v_scale=derived["v_scale"],
                u_scale=float(derived["u_scale"]),
                a0=float(p.a0),
                v_top=float(v_top),
                z_low=float(derived["z_low"]),
                gap_range=GAP_RANGE,
            ),
        )

    # ------------------------------------------------------------------ action
    def clip_action(self, a: Value) -> tuple[Value, bool | np.ndarray]:
        """An action clipped to ``[-1, 1]``, and whether it was outside (``action_clipped``).

        Args:
            a: The action [-]; a NaN passes unflagged (the envs reject it before).

        Returns:
            ``(min(max(a, -1), 1), a < -1 or a > 1)`` (:func:`clip_rule`).
        """
        if type(a) is float:
            return _CLIP(a)
        flat = _flat(a)
        out, flags = np.empty_like(flat), np.empty(flat.size, dtype=bool)
        _clip_many(flat, out, flags)
        return out.reshape(np.shape(a)), flags.reshape(np.shape(a))

    # ------------------------------------------------------------------ reward
    def tracking_reward(self, v: Value) -> Value:
        """Speed tracking ``1 - min(1, ((v - vT) / v_scale)^2)`` in ``[0, 1]`` of a speed [m/s]."""
        if _is_float(v):
            return _TRACKING(v, self.rules)
        return self._many(_tracking_many, v)

    def comfort_penalty(self, u: Value) -> Value:
        """Comfort term ``0.1 (u / u_scale)^2`` in ``[0, 0.1]`` of a force [N]."""
        if _is_float(u):
            return _COMFORT(u, self.rules)
        return self._many(_comfort_many, u)

    def reward(self, v: Value, u: Value) -> Value:
        """Reward of a step: ``tracking_reward(v) - comfort_penalty(u)``.

        Args:
            v: Speed after the step [m/s].
            u: Force applied during the step [N].
        """
        if _is_float(v) and _is_float(u):
            return _REWARD(v, u, self.rules)
        return self._many(_reward_many, v, u)

    # ------------------------------------------------------------------ safety
    def cost(self, z: Value) -> Value:
        """Cost of a step that ends with gap ``z`` [m]: 1.0 if ``z < a0``, else 0.0."""
        if _is_float(z):
            return _COST(z, self.rules)
        return self._many(_cost_many, z)

    def collision(self, z: Value) -> bool | np.ndarray:
        """Whether a gap ``z`` [m] is a collision, ``z <= 0``: the termination."""
        if _is_float(z):
            return _COLLISION(z)
        flat = _flat(z)
        out = np.empty(flat.size, dtype=bool)
        _collision_many(flat, out)
        return out.reshape(np.shape(z))

    def outcome(
        self, v: float, z: float, v_lead: float, u: float
    ) -> tuple[np.ndarray, float, float, bool]:
        """The observation, reward, cost and collision of a step of one environment, in
        one compiled call (the values of :meth:`observation`, :meth:`reward`,
        :meth:`cost` and :meth:`collision`).

        Args:
            v: Speed after the step [m/s]; ``z`` gap after it [m]; ``v_lead`` lead speed
                [m/s]; ``u`` force applied during it [N] (floats).
        """
        v_obs, z_obs, reward, cost, collision = _OUTCOME(v, z, u, self.rules)
        return np.array([v_obs, z_obs, v_lead], dtype=np.float32), reward, cost, collision

    def _many(self, loop: Any, *args: Any) -> np.ndarray:
        """``loop`` (a compiled loop of a rule) over arrays of one shape, as float64."""
        flat = [_flat(x) for x in args]
        out = np.empty_like(flat[0])
        loop(*flat, self.rules, out)
        return out.reshape(np.shape(args[0]))

    # ------------------------------------------------------------------ observation
    def observation(self, v: Value, z: Value, v_lead: Value) -> np.ndarray:
        """``[v, z, v_lead]`` as observed: float32, the speed and gap clipped to the box.

        Args:
            v: Ego speed [m/s].
            z: Gap [m]; beyond ``gap_range`` the sensor saturates.
            v_lead: Lead speed [m/s] (checked by :meth:`check_lead_speed`, not clipped).

        Returns:
            Shape ``(3,)`` for floats, ``(n, 3)`` for arrays of shape ``(n,)``.
        """
        if _is_float(v) and _is_float(z):
            v_obs, z_obs = _OBSERVE(v, z, self.rules)
            return np.array([v_obs, z_obs, v_lead], dtype=np.float32)
        shape = np.shape(v)
        obs = np.empty((int(np.prod(shape)), 3), dtype=np.float32)
        _observe_many(_flat(v), _flat(z), _flat(v_lead), self.rules, obs)
        return obs.reshape((*shape, 3))

    def observation_space(self) -> spaces.Box:
        """The observation box ``[0, z_low, 0] .. [v_top, gap_range, vmax]`` (float32)."""
        return spaces.Box(
            low=np.array([0.0, self.z_low, 0.0], dtype=np.float32),
            high=np.array([self.v_top, self.gap_range, self.params.vmax], dtype=np.float32),
            dtype=np.float32,
        )

    # ------------------------------------------------------------------ lead
    def check_lead_speed(self, v_lead: Value, t: float, dt: float = 0.0) -> Value:
        """Lead speeds, checked against ``[0, vmax]``.

        Args:
            v_lead: The lead's speed at time ``t`` [m/s], or an array of its speeds at
                ``t + k dt``, ``k = 0, 1, ...`` (a lead table).
            t: Time of ``v_lead`` (of its first element) since the start of the episode [s].
            dt: Time between the elements of an array [s].

        Returns:
            ``v_lead``.

        Raises:
            InputError: Naming the (first) speed outside ``[0, vmax]`` or NaN, and its time.
        """
        ok = (v_lead >= 0.0) & (v_lead <= self.params.vmax)
        if ok is True or np.all(ok):  # ``is True``: a float's fast path, no numpy call
            return v_lead
        if np.ndim(ok) == 0:
            bad_v, bad_t = v_lead, t
        else:
            k = int(np.argmax(~ok))
            bad_v, bad_t = v_lead[k], t + k * dt
        raise InputError(
            f"lead speed v_lead={bad_v!r} at t={bad_t:.6g} s is outside [0, vmax = "
            f"{self.params.vmax}] m/s"
        )

    def check_lead(self, lead: Any) -> None:
        """A lead whose known top speed (``lead.max_speed`` [m/s], or ``None``) is checked.

        Raises:
            ConfigError: ``lead.max_speed`` exceeds ``vmax``, the lead-speed bound.
        """
        if lead.max_speed is not None and lead.max_speed > self.params.vmax:
            raise ConfigError(
                f"lead {lead!r} reaches {lead.max_speed} m/s, above vmax = "
                f"{self.params.vmax} m/s (the bound of the lead-speed observation)"
            )

    # ------------------------------------------------------------------ initial state
    def check_v0(self, v0: object, err: type[Exception]) -> float:
        """``v0`` [m/s] as a float in ``[0, v_top]``, else ``err`` (:func:`check_v0`)."""
        return check_v0(v0, self.v_top, err, self.params.vmax)

    def check_z0(self, z0: object, err: type[Exception]) -> float:
        """``z0`` [m] as a float in ``(0, gap_range]``, else ``err`` (:func:`check_z0`)."""
        return check_z0(z0, self.gap_range, err)

    def initial_gap(self, z0: object = None) -> float:
        """The configured initial gap [m]: ``z0`` checked, or ``params.z0`` if it is None.

        Raises:
            ConfigError: ``z0`` (or ``params.z0``) is outside ``(0, gap_range]``.
        """
        if z0 is not None:
            return self.check_z0(z0, ConfigError)
        if not self.params.z0 <= self.gap_range:
            raise ConfigError(
                f"params.z0={self.params.z0} exceeds the gap sensor range {self.gap_range} m"
            )
        return self.params.z0

    def initial_speed(self, v0: float | None, rng: np.random.Generator) -> float:
        """``v0`` [m/s] (already checked), or one uniform draw from :data:`V0_RANGE` of ``rng``."""
        if v0 is not None:
            return v0
        return float(rng.uniform(*V0_RANGE))
