"""Per-episode metrics of the ACC benchmark (docs/metrics.md has the same definitions).

An episode of ``N`` steps is a :class:`Trajectory`: the states ``x_0 .. x_N`` (``v``,
``z``, ``v_lead``; ``x_0`` the state after ``reset``, ``x_k`` the state after step ``k``)
and, per step ``k = 1 .. N``, the force applied, the filter's record and the env's reward
and cost. Every metric is a plain function of these arrays:

====================== ================================================================ =====
metric                 definition                                                       unit
====================== ================================================================ =====
``collision``          some ``z_k <= 0``, ``k = 1 .. N``                                bool
``steps_below_a0``     number of ``k = 1 .. N`` with ``z_k < a0`` (the episode cost)    steps
``min_gap``            ``min z_k`` over ``k = 0 .. N``                                  m
``min_ttc``            ``min z_k / (v_k - v_lead,k)`` over ``k = 0 .. N`` with          s
                       ``v_k > v_lead,k`` (closing); 0 if the episode collided,
                       ``inf`` if the ego never closes in
``rmse_vT``            ``sqrt(mean_k (v_k - vT)^2)``, ``k = 1 .. N``                    m/s
``rmse_ref``           the same to ``min(vT, v_lead,k)``: to the lead where it is       m/s
                       slower than ``vT`` (what a good ACC tracks)
``mean_abs_jerk``      ``a_k = (v_k - v_(k-1)) / dt``, ``j_k = (a_(k+1) - a_k) / dt``;  m/s^3
                       the mean of ``|j_k|`` (0 for fewer than 2 steps)
``interventions``      steps where the filter changed the action                        steps
``intervention_rate``  ``interventions / N``                                            -
``mean_correction``    mean ``|u_safe - u_nominal|`` over the ``N`` steps               N
``infeasible_steps``   steps whose QP was infeasible                                    steps
``fallback_steps``     steps where the filter applied its fallback                      steps
``relaxed_steps``      steps where the filter relaxed its barrier row (soft below the   steps
                       guard)
``mean_solve_time``    mean filter wall time per step (timing, not deterministic)       s
``reward``             sum of the env's rewards                                         -
``cost``               sum of the env's ``info["cost"]`` (equals ``steps_below_a0``)    -
====================== ================================================================ =====

Without a filter, ``interventions``, ``mean_correction``, ``infeasible_steps``,
``fallback_steps`` and ``relaxed_steps`` are 0 and ``u_nominal = u``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ncbf_gym.errors import InputError
from ncbf_gym.params import ACCParams

__all__ = [
    "METRICS",
    "Trajectory",
    "collision",
    "steps_below",
    "min_gap",
    "min_ttc",
    "speed_rmse",
    "reference_speed",
    "mean_abs_jerk",
    "episode_metrics",
]

METRICS = (
    "reward",
    "cost",
    "collision",
    "steps_below_a0",
    "min_gap",
    "min_ttc",
    "rmse_vT",
    "rmse_ref",
    "mean_abs_jerk",
    "interventions",
    "intervention_rate",
    "mean_correction",
    "infeasible_steps",
    "fallback_steps",
    "relaxed_steps",
)
"""The deterministic metrics of :func:`episode_metrics`, in column order."""


@dataclasses.dataclass
class Trajectory:
    """One episode: ``N + 1`` states and ``N`` steps (1-D float / bool arrays).

    Attributes:
        v: Ego speeds ``v_0 .. v_N`` [m/s].
        z: Gaps ``z_0 .. z_N`` [m].
        v_lead: Lead speeds ``v_lead,0 .. v_lead,N`` [m/s].
        u: Forces applied in steps ``1 .. N`` [N].
        u_nominal: Forces the policy asked for [N] (``u`` without a filter).
        intervened: Whether the filter changed the action, per step.
        feasible: Whether the filter's QP was feasible, per step (True without a filter).
        fallback: Whether the filter's fallback was applied, per step.
        relaxed: Whether the filter relaxed its barrier row, per step.
        reward: The env's reward per step [-].
        cost: The env's ``info["cost"]`` per step [-].
        solve_time: Filter wall time per step [s] (0 without a filter).
    """

    v: np.ndarray
    z: np.ndarray
    v_lead: np.ndarray
    u: np.ndarray
    u_nominal: np.ndarray
    intervened: np.ndarray
    feasible: np.ndarray
    fallback: np.ndarray
    relaxed: np.ndarray
    reward: np.ndarray
    cost: np.ndarray
    solve_time: np.ndarray

    def __post_init__(self) -> None:
        for name in ("v", "z", "v_lead", "u", "u_nominal", "reward", "cost", "solve_time"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(-1))
        for name in ("intervened", "feasible", "fallback", "relaxed"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=bool).reshape(-1))
        n = self.steps
        if self.z.size != n + 1 or self.v_lead.size != n + 1:
            raise InputError(
                f"Trajectory: v, z, v_lead need the same length N + 1; got "
                f"{self.v.size}, {self.z.size}, {self.v_lead.size}"
            )
        names = (
            "u",
            "u_nominal",
            "intervened",
            "feasible",
            "fallback",
            "relaxed",
            "reward",
            "cost",
        )
        for name in names:
            if getattr(self, name).size != n:
                raise InputError(
                    f"Trajectory: {name} needs one value per step (N = {n}); got "
                    f"{getattr(self, name).size}"
                )
        if self.solve_time.size != n:
            raise InputError(f"Trajectory: solve_time needs {n} values")

    @property
    def steps(self) -> int:
        """Number of steps ``N``."""
        return self.v.size - 1

    @classmethod
    def unfiltered(cls, v, z, v_lead, u, reward=None, cost=None, a0: float = 10.0) -> Trajectory:
        """A trajectory without a filter (``u_nominal = u``, no interventions).

        ``reward`` defaults to zeros and ``cost`` to ``z_k < a0`` [m].
        """
        z = np.asarray(z, dtype=np.float64)
        n = np.asarray(u).size
        return cls(
            v=v,
            z=z,
            v_lead=v_lead,
            u=u,
            u_nominal=u,
            intervened=np.zeros(n, bool),
            feasible=np.ones(n, bool),
            fallback=np.zeros(n, bool),
            relaxed=np.zeros(n, bool),
            reward=np.zeros(n) if reward is None else reward,
            cost=(z[1:] < a0).astype(float) if cost is None else cost,
            solve_time=np.zeros(n),
        )


def collision(z: np.ndarray) -> bool:
    """Whether the gap reached 0: some ``z_k <= 0`` for ``k >= 1`` (``z`` = ``z_0 .. z_N``)."""
    return bool(np.any(np.asarray(z, dtype=np.float64)[1:] <= 0.0))


def steps_below(z: np.ndarray, a0: float) -> int:
    """Steps ``k = 1 .. N`` that ended with ``z_k < a0`` [m]: the Safety-Gymnasium cost."""
    return int(np.sum(np.asarray(z, dtype=np.float64)[1:] < a0))


def min_gap(z: np.ndarray) -> float:
    """Smallest gap over the episode, the start included [m]."""
    return float(np.min(z))


def min_ttc(z: np.ndarray, v: np.ndarray, v_lead: np.ndarray) -> float:
    """Smallest time-to-collision ``z / (v - v_lead)`` over the closing states [s].

    States with ``v <= v_lead`` (not closing) are skipped; ``inf`` if none closes; 0 if
    the episode collided (``z_k <= 0``).
    """
    z, v, v_lead = (np.asarray(a, dtype=np.float64) for a in (z, v, v_lead))
    if collision(z):
        return 0.0
    closing = v - v_lead
    mask = closing > 0.0
    if not np.any(mask):
        return math.inf
    return float(np.min(z[mask] / closing[mask]))


def reference_speed(v_lead: np.ndarray, vT: float) -> np.ndarray:
    """Speed a good ACC tracks: ``vT``, or the lead's speed where the lead is slower [m/s]."""
    return np.minimum(np.asarray(v_lead, dtype=np.float64), vT)


def speed_rmse(v: np.ndarray, reference: np.ndarray | float) -> float:
    """Root-mean-square of ``v_k - ref_k`` over the steps ``k = 1 .. N`` [m/s] (0 if N = 0).

    Args:
        v: Speeds ``v_0 .. v_N`` [m/s].
        reference: A speed [m/s], or one per state ``ref_0 .. ref_N``.
    """
    v = np.asarray(v, dtype=np.float64)
    ref = np.broadcast_to(np.asarray(reference, dtype=np.float64), v.shape)
    if v.size < 2:
        return 0.0
    e = v[1:] - ref[1:]
    return float(np.sqrt(np.mean(e * e)))


def mean_abs_jerk(v: np.ndarray, dt: float) -> float:
    """Mean ``|jerk|`` [m/s^3] from the speeds ``v_0 .. v_N`` sampled every ``dt`` [s].

    ``a_k = (v_k - v_(k-1)) / dt`` for ``k = 1 .. N``; ``j_k = (a_(k+1) - a_k) / dt``;
    the mean of ``|j_k|`` over its ``N - 1`` values (0 if ``N < 2``).
    """
    v = np.asarray(v, dtype=np.float64)
    if v.size < 3:
        return 0.0
    a = np.diff(v) / dt
    return float(np.mean(np.abs(np.diff(a) / dt)))


def episode_metrics(traj: Trajectory, params: ACCParams | dict | None = None) -> dict[str, Any]:
    """Every metric of :data:`METRICS` for one episode, plus ``mean_solve_time`` [s].

    Args:
        traj: The episode.
        params: Model parameters (``a0``, ``vT``, ``dt``); default the paper's.

    Returns:
        ``{metric: value}`` in :data:`METRICS` order, then ``mean_solve_time``
        (``bool`` for ``collision``, ``int`` for counts, ``float`` otherwise).
    """
    p = ACCParams.coerce(params)
    n = traj.steps
    interventions = int(np.sum(traj.intervened))
    out: dict[str, Any] = {
        "reward": float(np.sum(traj.reward)),
        "cost": float(np.sum(traj.cost)),
        "collision": collision(traj.z),
        "steps_below_a0": steps_below(traj.z, p.a0),
        "min_gap": min_gap(traj.z),
        "min_ttc": min_ttc(traj.z, traj.v, traj.v_lead),
        "rmse_vT": speed_rmse(traj.v, p.vT),
        "rmse_ref": speed_rmse(traj.v, reference_speed(traj.v_lead, p.vT)),
        "mean_abs_jerk": mean_abs_jerk(traj.v, p.dt),
        "interventions": interventions,
        "intervention_rate": interventions / n if n else 0.0,
        "mean_correction": float(np.mean(np.abs(traj.u - traj.u_nominal))) if n else 0.0,
        "infeasible_steps": int(np.sum(~traj.feasible)),
        "fallback_steps": int(np.sum(traj.fallback)),
        "relaxed_steps": int(np.sum(traj.relaxed)),
        "mean_solve_time": float(np.mean(traj.solve_time)) if n else 0.0,
    }
    return out
