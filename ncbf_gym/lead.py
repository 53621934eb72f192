"""Lead-vehicle speed profiles for the ACC environments.

A profile is a small, picklable object that gives the lead's speed ``v_lead(t)`` [m/s] at
time ``t`` [s] since the start of the episode, and the distance the lead travels over one
control period, so that the gap ``z`` integrated by the environment stays consistent with
the lead's speed. Every built-in profile is piecewise analytic and its distance is exact:
piecewise-constant acceleration (constant, brake, stop-and-go, random) or a sine.

Physical limits of the lead (every built-in profile is checked against them):

* speed ``0 <= v_lead`` (the lead never reverses; the environment also checks
  ``v_lead <= vmax``);
* braking at most :data:`LEAD_MAX_DECEL` = 9.81 m/s^2 (1 g, about the tyre-road limit);
* acceleration at most :data:`LEAD_MAX_ACCEL` = 5 m/s^2.

Built-in profiles by name (:data:`LEAD_PROFILES`, built by :func:`make_lead` from the
environment's :class:`~ncbf_gym.params.ACCParams`; ``cd g`` is the ego's maximum braking,
3.924 m/s^2 with the paper's values):

=================== ================================================================ ===========
name                what the lead does (defaults with the paper's parameters)        max braking
=================== ================================================================ ===========
``constant``        the paper's lead: constant ``vf`` = 13.89 m/s                    0
``brake``           cruises at ``vf``, at t = 10 s brakes at ``0.9 cd g``            3.53 m/s^2
                    (3.53 m/s^2) to a stop, waits 5 s, accelerates back at
                    1.5 m/s^2: a hard brake *within* the ego's capability
``emergency_brake`` the same event at ``2 cd g`` (7.85 m/s^2): *beyond* the ego's    7.85 m/s^2
                    capability, no filter can promise ``z >= a0`` from every state
``stop_and_go``     cycles: 8 s at ``vf``, brake at ``0.5 cd g`` (1.96 m/s^2) to     1.96 m/s^2
                    a stop, wait 4 s, accelerate at 1 m/s^2 back to ``vf``
``sine``            ``vf + 0.3 vf sin(2 pi t / 20 s)``: 13.89 +- 4.17 m/s            1.31 m/s^2
``random``          piecewise-constant random accelerations for training             2.94 m/s^2
                    diversity: segments of U[2, 8] s, 30 % cruising, else an
                    acceleration ~ U[-0.75 cd g, 0.5 ca g], speed kept in
                    [0, min(30, vmax)] m/s; drawn from the environment's RNG
=================== ================================================================ ===========

``make_lead`` also accepts a mapping ``{"name": "brake", "decel": 5.0, ...}`` (overrides of
the profile's parameters), a :class:`LeadProfile` instance, or any callable
``t [s] -> v_lead [m/s]`` (:class:`CallableLead`; its distance is the trapezoid rule, and
the environment pickles only if the callable does, so prefer a module-level function over
a lambda).
"""

from __future__ import annotations

import bisect
import copy
import inspect
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ncbf_gym.errors import ConfigError, InputError
from ncbf_gym.params import ACCParams

__all__ = [
    "LEAD_MAX_DECEL",
    "LEAD_MAX_ACCEL",
    "LEAD_PROFILES",
    "LeadProfile",
    "PiecewiseLead",
    "ConstantLead",
    "BrakeLead",
    "StopAndGoLead",
    "SineLead",
    "RandomLead",
    "CallableLead",
    "make_lead",
]

LEAD_MAX_DECEL = 9.81  # [m/s^2]
"""Hardest braking a built-in profile may use: 1 g, about the tyre-road friction limit."""
LEAD_MAX_ACCEL = 5.0  # [m/s^2]
"""Strongest acceleration a built-in profile may use."""


def _real(owner: str, name: str, value: object, lo: float, hi: float, *, lo_open=False) -> float:
    """``value`` as a float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"{owner}: {name}={value!r} is invalid: expected a real number")
    x = float(value)
    ok = (lo < x if lo_open else lo <= x) and x <= hi and not math.isnan(x)
    if not ok:
        left = "(" if lo_open else "["
        raise ConfigError(
            f"{owner}: {name}={value!r} is invalid: expected a value in {left}{lo}, {hi}]"
        )
    return x


class LeadProfile:
    """Base class of the lead's speed profiles.

    Subclasses implement :meth:`speed` and, when they can, an exact :meth:`distance`.

    Attributes:
        name: Short name of the profile.
        max_speed: Upper bound of the lead's speed over all time [m/s] (``None``: unknown).
        max_decel: Hardest braking of the profile [m/s^2] (``None``: unknown).
    """

    name = "lead"
    max_speed: float | None = None
    max_decel: float | None = None

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Start a new episode at ``t = 0`` (a random profile draws from ``rng``)."""

    def speed(self, t: float) -> float:
        """Lead speed at time ``t`` [s] since the start of the episode [m/s]."""
        raise NotImplementedError

    def distance(self, t: float, dt: float) -> float:
        """Distance the lead travels over ``[t, t + dt]`` [m] (default: trapezoid rule)."""
        return 0.5 * (self.speed(t) + self.speed(t + dt)) * dt

    def table(self, n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Speeds at ``t = k dt`` for ``k = 0..n`` and distances over ``[k dt, k dt + dt]``
        for ``k = 0..n-1``: what an environment reads over ``n`` steps, for a batch.

        Equal bit for bit to calling :meth:`speed` and :meth:`distance` step by step (the
        base class does exactly that; :class:`PiecewiseLead` vectorises it).

        Returns:
            ``(speeds [m/s] of shape (n + 1,), distances [m] of shape (n,))``.
        """
        speeds = np.array([self.speed(k * dt) for k in range(n + 1)], dtype=np.float64)
        dists = np.array([self.distance(k * dt, dt) for k in range(n)], dtype=np.float64)
        return speeds, dists

    def __call__(self, t: float) -> float:
        return self.speed(t)

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in self._params().items())
        return f"{type(self).__name__}({fields})"

    def _params(self) -> dict[str, Any]:
        return {}


class PiecewiseLead(LeadProfile):
    """A lead with piecewise-constant acceleration: exact speed and distance.

    Args:
        speed: Initial speed [m/s], >= 0.
        segments: ``(duration [s], acceleration [m/s^2])`` pairs, driven in order; after the
            last one the lead keeps its speed (or the list starts over with ``repeat``).
        repeat: Cycle through ``segments`` forever.
        v_max: Speed cap [m/s]: an acceleration that would pass it holds the speed there,
            as braking below 0 holds the lead at rest.

    Raises:
        ConfigError: A speed, duration or acceleration outside the lead's physical limits.
    """

    name = "piecewise"

    def __init__(
        self,
        speed: float,
        segments: list[tuple[float, float]] | tuple = (),
        *,
        repeat: bool = False,
        v_max: float | None = None,
    ) -> None:
        owner = type(self).__name__
        self.v_max = math.inf if v_max is None else _real(owner, "v_max", v_max, 0.0, math.inf)
        self.v0 = _real(owner, "speed", speed, 0.0, self.v_max)
        checked = []
        for i, seg in enumerate(segments):
            if not isinstance(seg, (tuple, list)) or len(seg) != 2:
                raise ConfigError(
                    f"{owner}: segments[{i}]={seg!r} is invalid: expected (duration, acceleration)"
                )
            dur = _real(owner, f"segments[{i}] duration", seg[0], 0.0, math.inf)
            acc = _real(
                owner, f"segments[{i}] acceleration", seg[1], -LEAD_MAX_DECEL, LEAD_MAX_ACCEL
            )
            checked.append((dur, acc))
        if repeat and not any(d > 0 for d, _ in checked):
            raise ConfigError(f"{owner}: repeat=True needs a segment of positive duration")
        if repeat and any(math.isinf(d) for d, _ in checked):
            raise ConfigError(f"{owner}: repeat=True needs finite segment durations")
        self.segments = tuple(checked)
        self.repeat = bool(repeat)
        accels = [a for _, a in self.segments]
        self.max_decel = max([0.0, *(-a for a in accels)])
        self.max_accel = max([0.0, *accels])
        self.max_speed = self._speed_bound()
        self.reset()

    def _speed_bound(self) -> float:
        if self.repeat and self.max_accel > 0:
            return self.v_max
        v = top = self.v0
        for dur, acc in self.segments:
            v = min(max(v + acc * dur, 0.0), self.v_max)
            top = max(top, v)
        return top

    def _params(self) -> dict[str, Any]:
        return {"speed": self.v0, "segments": list(self.segments), "repeat": self.repeat}

    # ------------------------------------------------------------------ knots
    def reset(self, rng: np.random.Generator | None = None) -> None:
        del rng
        self._t = [0.0]  # knot times [s]
        self._v = [self.v0]  # speeds at the knots [m/s]
        self._s = [0.0]  # distance travelled at the knots [m]
        self._a: list[float] = []  # acceleration on [t[k], t[k+1]) [m/s^2]
        self._next = 0  # index of the next segment to append

    def _next_segment(self) -> tuple[float, float]:
        """The next ``(duration, acceleration)``; ``(inf, 0)`` once the list is used up."""
        if self._next >= len(self.segments):
            if not self.repeat:
                return math.inf, 0.0
            self._next = 0
        seg = self.segments[self._next]
        self._next += 1
        return seg

    def _push(self, dur: float, acc: float, v_end: float | None = None) -> None:
        t0, v0, s0 = self._t[-1], self._v[-1], self._s[-1]
        if math.isinf(dur):
            t1, v1, s1 = math.inf, v0, math.inf
        else:
            t1 = t0 + dur
            v1 = v0 + acc * dur if v_end is None else v_end
            s1 = s0 + (v0 + 0.5 * acc * dur) * dur
        self._a.append(acc)
        self._t.append(t1)
        self._v.append(v1)
        self._s.append(s1)

    def _append(self, dur: float, acc: float) -> None:
        """Append a segment, holding the speed at 0 or ``v_max`` when it would pass them."""
        if dur <= 0.0:
            return
        v0 = self._v[-1]
        v1 = v0 + acc * dur
        bound = 0.0 if acc < 0 and v1 < 0.0 else self.v_max if acc > 0 and v1 > self.v_max else None
        if bound is None:
            self._push(dur, acc)
            return
        t_hit = min(max((bound - v0) / acc, 0.0), dur)  # [s] time to reach the bound
        if t_hit > 0.0:
            self._push(t_hit, acc, v_end=bound)
        if dur - t_hit > 0.0:
            self._push(dur - t_hit, 0.0)

    def _index(self, t: float) -> int:
        while self._t[-1] <= t:
            self._append(*self._next_segment())
        return bisect.bisect_right(self._t, t) - 1

    def _position(self, t: float) -> float:
        k = self._index(t)
        tau = t - self._t[k]
        return self._s[k] + (self._v[k] + 0.5 * self._a[k] * tau) * tau

    def speed(self, t: float) -> float:
        k = self._index(t)
        v = self._v[k] + self._a[k] * (t - self._t[k])
        return min(max(v, 0.0), self.v_max)

    def table(self, n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        t = np.arange(n + 1) * dt  # [s] the same k * dt as an env's step counter gives
        t1 = t[:-1] + dt
        if n > 0:
            self._index(float(t1[-1]))  # knots up to the last time asked for
        knots = np.array(self._t)
        v_k, s_k = np.array(self._v), np.array(self._s)
        a_k = np.array([*self._a, 0.0])
        k = np.searchsorted(knots, t, side="right") - 1
        speeds = np.minimum(np.maximum(v_k[k] + a_k[k] * (t - knots[k]), 0.0), self.v_max)
        k0 = k[:-1]
        a0 = a_k[k0]
        v0 = v_k[k0] + a0 * (t[:-1] - knots[k0])
        dists = np.maximum((v0 + 0.5 * a0 * dt) * dt, 0.0)
        across = ~(t1 <= knots[k0 + 1])  # the step crosses a knot: exact positions
        if np.any(across):
            t0, t1c, j0 = t[:-1][across], t1[across], k0[across]
            j1 = np.searchsorted(knots, t1c, side="right") - 1
            tau0, tau1 = t0 - knots[j0], t1c - knots[j1]
            p0 = s_k[j0] + (v_k[j0] + 0.5 * a_k[j0] * tau0) * tau0
            p1 = s_k[j1] + (v_k[j1] + 0.5 * a_k[j1] * tau1) * tau1
            dists[across] = np.maximum(p1 - p0, 0.0)
        return speeds, dists

    def distance(self, t: float, dt: float) -> float:
        """Exact distance over ``[t, t + dt]`` [m] (``v dt`` bit for bit at constant speed)."""
        k = self._index(t)
        t1 = t + dt
        if t1 <= self._t[k + 1]:
            a = self._a[k]
            v = self._v[k] + a * (t - self._t[k])
            return max((v + 0.5 * a * dt) * dt, 0.0)
        return max(self._position(t1) - self._position(t), 0.0)


class ConstantLead(PiecewiseLead):
    """The paper's lead: constant speed.

    Args:
        speed: Lead speed [m/s] (the paper: ``vf = 13.89``).
    """

    name = "constant"

    def __init__(self, speed: float = 13.89) -> None:
        super().__init__(speed)

    def _params(self) -> dict[str, Any]:
        return {"speed": self.v0}


def _dip(
    lead: LeadProfile, speed: float, decel: float, v_low: float, accel: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Check and set ``lead.decel``, ``v_low``, ``accel``; the braking and recovery segments.

    Returns:
        ``(duration [s], acceleration [m/s^2])`` of braking from ``speed`` to ``v_low`` and of
        accelerating back.
    """
    owner = type(lead).__name__
    lead.decel = _real(owner, "decel", decel, 0.0, LEAD_MAX_DECEL, lo_open=True)
    lead.v_low = _real(owner, "v_low", v_low, 0.0, speed)
    lead.accel = _real(owner, "accel", accel, 0.0, LEAD_MAX_ACCEL, lo_open=True)
    drop = speed - lead.v_low  # [m/s]
    return (drop / lead.decel, -lead.decel), (drop / lead.accel, lead.accel)


class BrakeLead(PiecewiseLead):
    """A hard braking event: cruise, brake to ``v_low``, wait, accelerate back.

    Args:
        speed: Cruise speed before and after the event [m/s].
        t_brake: Time at which the braking starts [s].
        decel: Braking deceleration [m/s^2], in ``(0, LEAD_MAX_DECEL]``. Within the ego's
            capability when ``decel <= cd g`` (3.924 m/s^2 with the paper's values).
        v_low: Speed braked down to [m/s] (0: a full stop).
        hold: Time spent at ``v_low`` [s] (``inf``: stay there).
        accel: Acceleration back to ``speed`` [m/s^2], in ``(0, LEAD_MAX_ACCEL]``.
    """

    name = "brake"

    def __init__(
        self,
        speed: float = 13.89,
        t_brake: float = 10.0,
        decel: float = 3.5,
        v_low: float = 0.0,
        hold: float = 5.0,
        accel: float = 1.5,
    ) -> None:
        owner = type(self).__name__
        speed = _real(owner, "speed", speed, 0.0, math.inf)
        self.t_brake = _real(owner, "t_brake", t_brake, 0.0, 1e9)
        self.hold = _real(owner, "hold", hold, 0.0, math.inf)
        brake, back = _dip(self, speed, decel, v_low, accel)
        segments = [(self.t_brake, 0.0), brake, (self.hold, 0.0)]
        if not math.isinf(self.hold):
            segments.append(back)
        super().__init__(speed, segments, v_max=speed)

    def _params(self) -> dict[str, Any]:
        keys = ("t_brake", "decel", "v_low", "hold", "accel")
        return {"speed": self.v0, **{k: getattr(self, k) for k in keys}}


class StopAndGoLead(PiecewiseLead):
    """Stop-and-go traffic: cruise, brake to ``v_low``, wait, accelerate back, forever.

    Args:
        speed: Cruise speed [m/s].
        cruise: Time at ``speed`` in each cycle [s].
        decel: Braking deceleration [m/s^2], in ``(0, LEAD_MAX_DECEL]``.
        stop: Time at ``v_low`` in each cycle [s].
        accel: Acceleration [m/s^2], in ``(0, LEAD_MAX_ACCEL]``.
        v_low: Lowest speed of a cycle [m/s] (0: the lead stops).
    """

    name = "stop_and_go"

    def __init__(
        self,
        speed: float = 13.89,
        cruise: float = 8.0,
        decel: float = 2.0,
        stop: float = 4.0,
        accel: float = 1.0,
        v_low: float = 0.0,
    ) -> None:
        owner = type(self).__name__
        speed = _real(owner, "speed", speed, 0.0, math.inf, lo_open=True)
        self.cruise = _real(owner, "cruise", cruise, 0.0, 1e9)
        self.stop = _real(owner, "stop", stop, 0.0, 1e9)
        brake, back = _dip(self, speed, decel, v_low, accel)
        segments = [(self.cruise, 0.0), brake, (self.stop, 0.0), back]
        super().__init__(speed, segments, repeat=True, v_max=speed)
        self.max_speed = speed

    def _params(self) -> dict[str, Any]:
        keys = ("cruise", "decel", "stop", "accel", "v_low")
        return {"speed": self.v0, **{k: getattr(self, k) for k in keys}}


class SineLead(LeadProfile):
    """A lead oscillating around a mean speed: ``mean + amplitude sin(2 pi t / period + phase)``.

    Speed and distance are exact. Its largest acceleration and braking are
    ``amplitude * 2 pi / period``.

    Args:
        mean: Mean speed [m/s].
        amplitude: Amplitude [m/s], in ``[0, mean]`` (the lead never reverses).
        period: Period [s].
        phase: Phase at ``t = 0`` [rad].

    Raises:
        ConfigError: A value out of range, or an acceleration beyond the lead's limits.
    """

    name = "sine"

    def __init__(
        self, mean: float = 13.89, amplitude: float = 4.0, period: float = 20.0, phase: float = 0.0
    ) -> None:
        owner = type(self).__name__
        self.mean = _real(owner, "mean", mean, 0.0, math.inf)
        self.amplitude = _real(owner, "amplitude", amplitude, 0.0, self.mean)
        self.period = _real(owner, "period", period, 0.0, math.inf, lo_open=True)
        self.phase = _real(owner, "phase", phase, -math.inf, math.inf)
        self._omega = 2.0 * math.pi / self.period  # [rad/s]
        peak = self.amplitude * self._omega  # [m/s^2]
        if peak > min(LEAD_MAX_DECEL, LEAD_MAX_ACCEL):
            raise ConfigError(
                f"{owner}: amplitude * 2 pi / period = {peak:.3g} m/s^2 exceeds the lead's "
                f"limits (braking <= {LEAD_MAX_DECEL}, acceleration <= {LEAD_MAX_ACCEL} m/s^2)"
            )
        self.max_decel = peak
        self.max_accel = peak
        self.max_speed = self.mean + self.amplitude

    def _params(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("mean", "amplitude", "period", "phase")}

    def speed(self, t: float) -> float:
        return max(self.mean + self.amplitude * math.sin(self._omega * t + self.phase), 0.0)

    def distance(self, t: float, dt: float) -> float:
        w, ph = self._omega, self.phase
        wave = self.amplitude / w * (math.cos(w * t + ph) - math.cos(w * (t + dt) + ph))
        return max(self.mean * dt + wave, 0.0)


class RandomLead(PiecewiseLead):
    """Piecewise-constant random accelerations, for training diversity.

    Each segment lasts ``U[min_duration, max_duration]`` seconds; with probability
    ``p_cruise`` the lead holds its speed, otherwise it accelerates at
    ``U[-max_decel, max_accel]``. The speed stays in ``[0, v_max]``. Segments are drawn
    lazily from a generator that :meth:`reset` derives from the environment's
    ``np_random``, so a seeded reset gives the same profile.

    Args:
        speed: Initial speed [m/s].
        max_decel: Hardest braking [m/s^2], in ``(0, LEAD_MAX_DECEL]``.
        max_accel: Strongest acceleration [m/s^2], in ``(0, LEAD_MAX_ACCEL]``.
        v_max: Speed cap [m/s].
        min_duration: Shortest segment [s].
        max_duration: Longest segment [s].
        p_cruise: Probability that a segment holds the speed.
        seed: Seed of the generator used before the first :meth:`reset` with an ``rng``.
    """

    name = "random"

    def __init__(
        self,
        speed: float = 13.89,
        max_decel: float = 3.0,
        max_accel: float = 2.0,
        v_max: float = 30.0,
        min_duration: float = 2.0,
        max_duration: float = 8.0,
        p_cruise: float = 0.3,
        seed: int | None = None,
    ) -> None:
        owner = type(self).__name__
        decel = _real(owner, "max_decel", max_decel, 0.0, LEAD_MAX_DECEL, lo_open=True)
        accel = _real(owner, "max_accel", max_accel, 0.0, LEAD_MAX_ACCEL, lo_open=True)
        self.min_duration = _real(owner, "min_duration", min_duration, 0.0, 1e6, lo_open=True)
        self.max_duration = _real(owner, "max_duration", max_duration, self.min_duration, 1e6)
        self.p_cruise = _real(owner, "p_cruise", p_cruise, 0.0, 1.0)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        super().__init__(speed, (), v_max=v_max)
        self.max_decel, self.max_accel, self.max_speed = decel, accel, self.v_max

    def _params(self) -> dict[str, Any]:
        keys = ("max_decel", "max_accel", "v_max", "min_duration", "max_duration", "p_cruise")
        return {"speed": self.v0, **{k: getattr(self, k) for k in keys}}

    def reset(self, rng: np.random.Generator | None = None) -> None:
        if rng is not None:
            self._rng = np.random.default_rng(int(rng.integers(2**63 - 1)))
        super().reset()

    def _next_segment(self) -> tuple[float, float]:
        rng = self._rng
        dur = float(rng.uniform(self.min_duration, self.max_duration))
        if rng.random() < self.p_cruise:
            return dur, 0.0
        return dur, float(rng.uniform(-self.max_decel, self.max_accel))


class CallableLead(LeadProfile):
    """Any callable ``t [s] -> v_lead [m/s]`` as a profile.

    The distance over a period is the trapezoid rule on the callable's speeds (exact for a
    speed that is linear within each period). Returned speeds must be finite and >= 0.

    Args:
        fn: The callable.
    """

    name = "callable"

    def __init__(self, fn: Callable[[float], float]) -> None:
        if not callable(fn):
            raise ConfigError(f"CallableLead: fn={fn!r} is not callable")
        self.fn = fn
        self._last: tuple[float, float] | None = None

    def _params(self) -> dict[str, Any]:
        return {"fn": self.fn}

    def reset(self, rng: np.random.Generator | None = None) -> None:
        self._last = None

    def speed(self, t: float) -> float:
        if self._last is not None and self._last[0] == t:
            return self._last[1]
        raw = self.fn(t)
        try:
            v = float(raw)
        except (TypeError, ValueError) as exc:
            raise InputError(f"lead callable returned {raw!r} at t={t!r} s: not a speed") from exc
        if not (math.isfinite(v) and v >= 0.0):
            raise InputError(
                f"lead callable returned v_lead={v!r} at t={t!r} s: expected a finite speed "
                ">= 0 [m/s]"
            )
        self._last = (t, v)
        return v


# ---------------------------------------------------------------------- named profiles
def _constant(params: ACCParams, **kw: Any) -> LeadProfile:
    return ConstantLead(**{"speed": params.vf, **kw})


def _brake(params: ACCParams, **kw: Any) -> LeadProfile:
    return BrakeLead(**{"speed": params.vf, "decel": 0.9 * params.cd * params.g, **kw})


def _emergency_brake(params: ACCParams, **kw: Any) -> LeadProfile:
    decel = min(2.0 * params.cd * params.g, LEAD_MAX_DECEL)
    return BrakeLead(**{"speed": params.vf, "decel": decel, **kw})


def _stop_and_go(params: ACCParams, **kw: Any) -> LeadProfile:
    return StopAndGoLead(**{"speed": params.vf, "decel": 0.5 * params.cd * params.g, **kw})


def _sine(params: ACCParams, **kw: Any) -> LeadProfile:
    return SineLead(**{"mean": params.vf, "amplitude": 0.3 * params.vf, **kw})


def _random(params: ACCParams, **kw: Any) -> LeadProfile:
    defaults = {
        "speed": params.vf,
        "max_decel": 0.75 * params.cd * params.g,
        "max_accel": min(0.5 * params.ca * params.g, LEAD_MAX_ACCEL),
        "v_max": max(min(30.0, params.vmax), params.vf),
    }
    return RandomLead(**{**defaults, **kw})


_FACTORIES: dict[str, tuple[Callable[..., LeadProfile], type]] = {
    "constant": (_constant, ConstantLead),
    "brake": (_brake, BrakeLead),
    "emergency_brake": (_emergency_brake, BrakeLead),
    "stop_and_go": (_stop_and_go, StopAndGoLead),
    "sine": (_sine, SineLead),
    "random": (_random, RandomLead),
}

LEAD_PROFILES = tuple(_FACTORIES)
"""Names of the built-in lead profiles."""


def make_lead(spec: object = "constant", params: ACCParams | None = None) -> LeadProfile:
    """Build a lead profile.

    Args:
        spec: A built-in name (:data:`LEAD_PROFILES`), a mapping ``{"name": ..., **overrides}``,
            a :class:`LeadProfile` (deep-copied, so several environments never share one), or
            any callable ``t [s] -> v_lead [m/s]``.
        params: Parameters the named profiles are scaled from (``vf``, ``cd``, ``ca``,
            ``g``, ``vmax``); default the paper's.

    Returns:
        A fresh profile.

    Raises:
        ConfigError: An unknown name (the message lists the valid ones), an unknown
            parameter (the message lists the valid ones) or an invalid value.
    """
    params = ACCParams.coerce(params)
    if isinstance(spec, LeadProfile):
        return copy.deepcopy(spec)
    overrides: dict[str, Any] = {}
    if isinstance(spec, Mapping):
        overrides = dict(spec)
        if "name" not in overrides:
            raise ConfigError(
                f"lead={spec!r} is invalid: a mapping needs a 'name' key, one of "
                f"{list(LEAD_PROFILES)}"
            )
        spec = overrides.pop("name")
    if isinstance(spec, str):
        if spec not in _FACTORIES:
            raise ConfigError(
                f"unknown lead profile {spec!r}; valid choices are {list(LEAD_PROFILES)} "
                "or a callable t -> v_lead [m/s]"
            )
        factory, cls = _FACTORIES[spec]
        valid = [n for n in inspect.signature(cls.__init__).parameters if n != "self"]
        unknown = sorted(set(overrides) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown parameter(s) {unknown} of lead profile {spec!r}; valid ones are {valid}"
            )
        profile = factory(params, **overrides)
        profile.name = spec
        return profile
    if callable(spec):
        return CallableLead(spec)
    raise ConfigError(
        f"lead={spec!r} is invalid: expected one of {list(LEAD_PROFILES)}, a mapping with a "
        "'name' key, a LeadProfile or a callable t -> v_lead [m/s]"
    )
