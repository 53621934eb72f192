"""The Intelligent Driver Model (Treiber, Hennecke and Helbing, 2000) as an ACC agent.

The IDM's desired acceleration [m/s^2] from the ego speed ``v``, the bumper gap ``z`` and
the approach rate ``dv = v - v_lead``::

    a = a_max (1 - (v / v_T)^delta - (s* / z)^2),
    s* = s0 + v T + max(0, v dv / (2 sqrt(a_max b)))

The force that realises it also overcomes the resistance: ``u = M a + Fr(v)``, clipped to
the input limits ``[-cd M g, ca M g]`` (so the IDM's request for more than 0.4 g of
braking is cut off, exactly as the car would).

Defaults are the constants of highway-env's ``IDMVehicle`` (``vehicle/behavior.py``):
``COMFORT_ACC_MAX`` = 3 m/s^2, ``COMFORT_ACC_MIN`` = -5 m/s^2, ``TIME_WANTED`` = 1.5 s,
``DELTA`` = 4 and ``DISTANCE_WANTED`` = 5 m + ``LENGTH`` (5 m) = 10 m. highway-env
measures ``d`` between the cars' centres; here the jam distance is applied to the bumper
gap ``z``, which keeps highway-env's number and coincides with the paper's safe distance
``a0`` = 10 m. The target speed is the paper's ``vT`` (24 m/s) unless given. Two details
follow the original IDM rather than highway-env: the dynamic term of ``s*`` is kept
``>= 0`` (highway-env lets it go negative, which makes a much faster lead look close) and
the gap is floored at 1 cm instead of highway-env's ``not_zero``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ncbf_gym.agents.base import Agent, observation
from ncbf_gym.dynamics import resistance
from ncbf_gym.errors import ConfigError
from ncbf_gym.params import ACCParams

__all__ = ["IDMAgent"]


class IDMAgent(Agent):
    """The Intelligent Driver Model, highway-env's ``IDMVehicle`` constants.

    Args:
        params: Model parameters: ``M``, the resistance ``r0, r1, r2``, the input limits
            and, unless ``target_speed`` is given, ``vT``.
        target_speed: Desired speed ``v_T`` [m/s]; ``None`` is ``params.vT``.
        comfort_acc_max: Maximum acceleration ``a_max`` [m/s^2].
        comfort_acc_min: Desired (comfortable) deceleration ``-b`` [m/s^2], < 0.
        distance_wanted: Jam distance ``s0`` to the lead [m].
        time_wanted: Desired time gap ``T`` [s].
        delta: Exponent of the free-road term [-].

    Raises:
        ConfigError: A value out of range.
    """

    name = "idm"

    COMFORT_ACC_MAX = 3.0  # [m/s^2]
    """Desired maximum acceleration (highway-env)."""
    COMFORT_ACC_MIN = -5.0  # [m/s^2]
    """Desired maximum deceleration (highway-env)."""
    DISTANCE_WANTED = 10.0  # [m]
    """Jam distance to the lead: highway-env's 5 m + vehicle length 5 m."""
    TIME_WANTED = 1.5  # [s]
    """Desired time gap to the lead (highway-env)."""
    DELTA = 4.0  # [-]
    """Exponent of the velocity term (highway-env)."""
    MIN_GAP = 1e-2  # [m]
    """Floor of the gap in ``s*/z``."""

    def __init__(
        self,
        params: ACCParams | dict | None = None,
        target_speed: float | None = None,
        comfort_acc_max: float = COMFORT_ACC_MAX,
        comfort_acc_min: float = COMFORT_ACC_MIN,
        distance_wanted: float = DISTANCE_WANTED,
        time_wanted: float = TIME_WANTED,
        delta: float = DELTA,
    ) -> None:
        super().__init__(params)
        p = self.params
        values = {
            "target_speed": p.vT if target_speed is None else target_speed,
            "comfort_acc_max": comfort_acc_max,
            "comfort_acc_min": comfort_acc_min,
            "distance_wanted": distance_wanted,
            "time_wanted": time_wanted,
            "delta": delta,
        }
        for key, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ConfigError(f"IDMAgent: {key}={value!r} is invalid: expected a number")
            if not math.isfinite(value):
                raise ConfigError(f"IDMAgent: {key}={value!r} is invalid: expected a finite one")
        for key in ("target_speed", "comfort_acc_max", "delta"):
            if not values[key] > 0:
                raise ConfigError(f"IDMAgent: {key}={values[key]!r} is invalid: expected > 0")
        for key in ("distance_wanted", "time_wanted"):
            if not values[key] >= 0:
                raise ConfigError(f"IDMAgent: {key}={values[key]!r} is invalid: expected >= 0")
        if not values["comfort_acc_min"] < 0:
            raise ConfigError(
                f"IDMAgent: comfort_acc_min={comfort_acc_min!r} is invalid: expected a "
                "deceleration < 0 [m/s^2]"
            )
        self.target_speed = float(values["target_speed"])  # [m/s]
        self.comfort_acc_max = float(comfort_acc_max)  # [m/s^2]
        self.comfort_acc_min = float(comfort_acc_min)  # [m/s^2]
        self.distance_wanted = float(distance_wanted)  # [m]
        self.time_wanted = float(time_wanted)  # [s]
        self.delta = float(delta)  # [-]
        self._sqrt_ab = math.sqrt(-self.comfort_acc_max * self.comfort_acc_min)  # [m/s^2]

    def desired_gap(self, v: float, v_lead: float) -> float:
        """``s* = s0 + v T + max(0, v (v - v_lead) / (2 sqrt(a_max b)))`` [m]."""
        dynamic = v * (v - v_lead) / (2.0 * self._sqrt_ab)
        return self.distance_wanted + v * self.time_wanted + max(dynamic, 0.0)

    def acceleration(self, v: float, z: float, v_lead: float) -> float:
        """The IDM's desired acceleration [m/s^2] at speed ``v``, gap ``z``, lead ``v_lead``."""
        free = 1.0 - (max(v, 0.0) / self.target_speed) ** self.delta
        interaction = (self.desired_gap(v, v_lead) / max(z, self.MIN_GAP)) ** 2
        return self.comfort_acc_max * (free - interaction)

    def force(self, v: float, z: float, v_lead: float) -> float:
        """Force [N] that gives the desired acceleration: ``M a + Fr(v)`` (not clipped)."""
        p = self.params
        return p.M * self.acceleration(v, z, v_lead) + resistance(v, p)

    def act(self, obs: Any) -> np.ndarray:
        v, z, v_lead = observation(obs)
        return self.action_of_force(self.force(v, z, v_lead))

    def __repr__(self) -> str:
        return (
            f"IDMAgent(target_speed={self.target_speed}, s0={self.distance_wanted}, "
            f"T={self.time_wanted}, a_max={self.comfort_acc_max}, b={-self.comfort_acc_min}, "
            f"delta={self.delta})"
        )
