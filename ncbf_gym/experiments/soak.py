"""Long-run soak of the batched safety filter: ``ncbf-gym bench --soak N``.

:func:`run_soak` drives :class:`~ncbf_gym.envs.vector.ACCVectorEnv` behind
:class:`~ncbf_gym.wrappers.VectorSafetyFilterWrapper` for at least ``n_steps`` filtered
env-steps with random policies and randomised lead profiles, and counts what went wrong:
collisions (``z <= 0``), violations (steps that end with ``z < a0``), infeasible QPs,
fallbacks and solver faults (:data:`~ncbf_gym.filter.record.SOLVER_STATUS` starting with
``failed``).

The work is split into rounds. Each round builds a fresh vector env of ``num_envs``
environments, one episode of ``episode_steps`` steps each (no autoreset inside a round),
with per-environment random draws of:

* the lead profile (:func:`random_lead`): :class:`~ncbf_gym.lead.RandomLead` with varied
  parameters (redrawn per episode from the env's generator), ``brake`` and
  ``stop_and_go`` with random decelerations, ``sine`` with random mean, amplitude and
  period, or a constant speed;
* the start: ``v0`` uniform in [0, 30] m/s, the lead's start speed from its profile, and
  a gap ``z0`` that the braking guard can hold (``z0 >= a0 + max(0, v0^2 - vl0^2) /
  (2 cd g)`` plus a random margin in [0, 120] m), so that a violation is the filter's doing
  and not a start that no input can save;
* the policy (:data:`POLICIES`): uniform random actions, full throttle, sticky random
  (an action held for a random number of steps) or aggressive (uniform in [0, 1]).

``capability="within"`` keeps every lead's braking at or below the ego's ``cd g``;
``capability="beyond"`` draws braking decelerations in ``(cd g, 2.5 cd g]`` (at most the
1 g lead limit), where no filter can promise ``z >= a0`` from every state: what happens
there is reported, not hidden.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ncbf_gym import barriers, dynamics
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments.bench import write_json_markdown
from ncbf_gym.filter import record
from ncbf_gym.lead import (
    LEAD_MAX_DECEL,
    BrakeLead,
    ConstantLead,
    LeadProfile,
    RandomLead,
    SineLead,
    StopAndGoLead,
)
from ncbf_gym.params import ACCParams
from ncbf_gym.wrappers import VectorSafetyFilterWrapper

__all__ = [
    "run_soak",
    "between_samples",
    "random_lead",
    "write_soak",
    "soak_markdown",
    "POLICIES",
    "CAPABILITIES",
]

logger = logging.getLogger(__name__)

POLICIES = ("uniform", "full_throttle", "sticky", "aggressive")
"""Random policies of the soak, one drawn per environment and round."""
CAPABILITIES = ("within", "beyond")
"""Lead braking within the ego's capability (``<= cd g``) or beyond it."""
LEAD_KINDS = ("random", "brake", "stop_and_go", "sine", "constant")
"""Lead profile families of the soak."""


def _decel(rng: np.random.Generator, params: ACCParams, capability: str) -> float:
    """A braking deceleration [m/s^2] within ``(0.2, 1] cd g`` or beyond ``cd g``."""
    brake = params.cd * params.g  # [m/s^2] the ego's maximum braking
    if capability == "within":
        return float(rng.uniform(0.2, 1.0) * brake)
    return float(min(rng.uniform(1.05, 2.5) * brake, LEAD_MAX_DECEL))


def random_lead(
    rng: np.random.Generator, params: ACCParams, capability: str = "within", kind: str | None = None
) -> LeadProfile:
    """One random lead profile, its braking within (or beyond) the ego's ``cd g``.

    Args:
        rng: Generator of the draw.
        params: Model parameters (``cd``, ``g``, ``vmax``).
        capability: ``"within"`` (braking <= ``cd g``) or ``"beyond"`` (``> cd g``).
        kind: One of :data:`LEAD_KINDS`; ``None`` draws one (constant and sine only
            ``"within"``: they never brake hard).

    Raises:
        ConfigError: An unknown ``capability`` or ``kind``.
    """
    if capability not in CAPABILITIES:
        raise ConfigError(f"unknown capability {capability!r}; valid choices are {CAPABILITIES}")
    kinds = LEAD_KINDS if capability == "within" else ("random", "brake", "stop_and_go")
    if kind is None:
        kind = kinds[int(rng.integers(len(kinds)))]
    elif kind not in kinds:
        raise ConfigError(
            f"unknown lead kind {kind!r} for capability {capability!r}; valid choices are {kinds}"
        )
    v_cap = min(30.0, params.vmax)  # [m/s]
    speed = float(rng.uniform(0.0, v_cap))
    if kind == "random":
        return RandomLead(
            speed=speed,
            max_decel=_decel(rng, params, capability),
            max_accel=float(rng.uniform(0.3, min(0.5 * params.ca * params.g, 5.0))),
            v_max=v_cap,
            min_duration=float(rng.uniform(0.5, 3.0)),
            max_duration=float(rng.uniform(3.0, 10.0)),
            p_cruise=float(rng.uniform(0.0, 0.5)),
        )
    cruise = max(speed, 1.0)
    if kind == "brake":
        return BrakeLead(
            speed=cruise,
            t_brake=float(rng.uniform(0.0, 20.0)),
            decel=_decel(rng, params, capability),
            v_low=float(rng.uniform(0.0, 0.5) * cruise) if rng.random() < 0.5 else 0.0,
            hold=float(rng.uniform(0.0, 8.0)),
            accel=float(rng.uniform(0.5, 3.0)),
        )
    if kind == "stop_and_go":
        return StopAndGoLead(
            speed=cruise,
            cruise=float(rng.uniform(1.0, 10.0)),
            decel=_decel(rng, params, capability),
            stop=float(rng.uniform(0.0, 6.0)),
            accel=float(rng.uniform(0.5, 3.0)),
            v_low=0.0,
        )
    if kind == "sine":
        period = float(rng.uniform(4.0, 40.0))  # [s]
        peak = min(params.cd * params.g, 5.0)  # [m/s^2] amplitude * omega <= this
        amplitude = float(rng.uniform(0.0, min(cruise, peak * period / (2.0 * math.pi))))
        return SineLead(
            mean=cruise, amplitude=amplitude, period=period, phase=float(rng.uniform(0, 2 * np.pi))
        )
    return ConstantLead(speed=speed)


class _Policies:
    """Per-environment random policies, batched: actions ``(n, 1)`` in ``[-1, 1]``."""

    def __init__(self, n: int, rng: np.random.Generator) -> None:
        self.rng = rng
        self.kind = rng.integers(len(POLICIES), size=n)
        self.held = rng.uniform(-1.0, 1.0, n)
        self.left = np.zeros(n, dtype=np.int64)

    def __call__(self) -> np.ndarray:
        rng, n = self.rng, self.kind.size
        uniform = rng.uniform(-1.0, 1.0, n)
        renew = self.left <= 0
        self.held = np.where(renew, rng.uniform(-1.0, 1.0, n), self.held)
        self.left = np.where(renew, rng.integers(1, 50, n), self.left - 1)
        a = np.select(
            [self.kind == 0, self.kind == 1, self.kind == 2],
            [uniform, np.ones(n), self.held],
            default=0.5 * (uniform + 1.0),
        )
        return a.reshape(n, 1).astype(np.float32)


def _start_states(
    leads: list[LeadProfile], rng: np.random.Generator, params: ACCParams
) -> tuple[np.ndarray, np.ndarray]:
    """``(v0, z0)`` with the braking guard satisfied at the start [m/s, m]."""
    n = len(leads)
    v0 = rng.uniform(0.0, 30.0, n)
    vl0 = np.array([lead.speed(0.0) for lead in leads])
    need = np.maximum(0.0, v0 * v0 - vl0 * vl0) / (2.0 * params.cd * params.g)  # [m]
    z0 = params.a0 + need + rng.uniform(0.0, 120.0, n)
    return v0, np.minimum(z0, 1000.0)


FINE_POINTS = 20
"""Sub-intervals per control period of the sampled-data check (points inside a step)."""


def between_samples(
    v: np.ndarray,
    z: np.ndarray,
    vl0: np.ndarray,
    vl1: np.ndarray,
    u: np.ndarray,
    params: ACCParams,
    points: int = FINE_POINTS,
) -> dict[str, np.ndarray]:
    """Smallest gap, ``Theta`` and guard ``h_b`` strictly inside one held-input period.

    The step from ``(v, z)`` with the force ``u`` [N] held is integrated on ``points``
    equal sub-intervals (the exact flow of :func:`ncbf_gym.dynamics.step` on each), the
    lead's speed taken linear from ``vl0`` to ``vl1`` over the period (exact for a lead at
    constant acceleration; the built-in profiles change acceleration at a few knots).

    Returns:
        ``{"z", "theta", "guard"}``: per state, the minimum over the ``points - 1``
        interior points [m, -, m].
    """

    h = params.dt / points
    vk, zk = np.array(v, dtype=np.float64), np.array(z, dtype=np.float64)
    low = {key: np.full(vk.shape, np.inf) for key in ("z", "theta", "guard")}
    for k in range(1, points):
        a, b = (k - 1) / points, k / points
        la, lb = vl0 + a * (vl1 - vl0), vl0 + b * (vl1 - vl0)
        vk, zk, _ = dynamics.step(vk, zk, la, u, params, dt=h, lead_distance=0.5 * (la + lb) * h)
        low["z"] = np.minimum(low["z"], zk)
        low["theta"] = np.minimum(low["theta"], barriers.ncbf(vk, zk, lb, params).h)
        low["guard"] = np.minimum(low["guard"], barriers.braking_guard(vk, zk, lb, params).h)
    return low


def run_soak(
    n_steps: int,
    *,
    capability: str = "within",
    barrier: str = "ncbf",
    guard: str | None = "braking",
    clf: bool = False,
    solver: str = "analytic",
    num_envs: int = 1024,
    episode_steps: int = 300,
    seed: int = 0,
    params: ACCParams | dict | None = None,
    fine_rounds: int = 1,
) -> dict[str, Any]:
    """Run at least ``n_steps`` filtered env-steps and count what went wrong.

    Args:
        n_steps: Filtered env-steps to run (rounded up to whole rounds of
            ``num_envs * episode_steps``; collided environments stop counting).
        capability: ``"within"`` (lead braking <= ``cd g``) or ``"beyond"``.
        barrier, guard, clf, solver: The filter (as :class:`~ncbf_gym.SafetyFilter`).
        num_envs: Environments per round.
        episode_steps: Steps per episode (one episode per environment and round).
        seed: Seed of every draw (leads, starts, policies, env generators).
        params: Model parameters.
        fine_rounds: Rounds whose every step also gets the sampled-data check
            (:func:`between_samples`; it costs about ten plain steps per step).

    Returns:
        A JSON-ready dict: ``env_steps``, ``episodes``, ``collisions``, ``violations``
        (steps ending with ``z < a0``), ``violating_episodes``, ``infeasible``,
        ``fallbacks``, ``solver_faults`` (with the distinct fault messages), ``min_gap``
        [m], ``min_guard`` [m] and ``min_barrier`` (at the samples), ``sampled_data``
        (the smallest gap, ``Theta`` and ``h_b`` between the samples of the checked
        rounds, how often they went negative only between samples and how deep), per
        lead kind and per policy breakdowns, and the wall time.

    Raises:
        ConfigError: An invalid argument.
    """

    for name, value, low in (
        ("n_steps", n_steps, 1),
        ("num_envs", num_envs, 1),
        ("episode_steps", episode_steps, 1),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ConfigError(f"run_soak: {name}={value!r} is invalid: expected an integer >= 1")
    if (
        isinstance(fine_rounds, bool)
        or not isinstance(fine_rounds, (int, np.integer))
        or (fine_rounds < 0)
    ):
        raise ConfigError(f"run_soak: fine_rounds={fine_rounds!r} is invalid: expected an int >= 0")
    if capability not in CAPABILITIES:
        raise ConfigError(f"unknown capability {capability!r}; valid choices are {CAPABILITIES}")
    params = ACCParams.coerce(params)
    rng = np.random.default_rng(seed)
    per_round = num_envs * episode_steps
    rounds = -(-int(n_steps) // per_round)
    totals: dict[str, Any] = {
        "env_steps": 0,
        "episodes": 0,
        "collisions": 0,
        "violations": 0,
        "violating_episodes": 0,
        "infeasible": 0,
        "fallbacks": 0,
        "interventions": 0,
        "solver_faults": 0,
    }
    faults: dict[str, int] = {}
    min_gap = min_guard = min_barrier = math.inf
    by_lead = {k: {"episodes": 0, "collisions": 0, "violating_episodes": 0} for k in LEAD_KINDS}
    by_policy = {k: {"episodes": 0, "collisions": 0, "violating_episodes": 0} for k in POLICIES}
    worst: list[dict[str, Any]] = []
    sampled = {
        "env_steps": 0,
        "min_z": math.inf,
        "min_theta": math.inf,
        "min_guard": math.inf,
        "min_theta_at_samples": math.inf,
        "min_guard_at_samples": math.inf,
        "z_below_a0_inside": 0,
        "theta_negative_inside_only": 0,
        "guard_negative_inside_only": 0,
        "deepest_theta_dip": 0.0,
        "deepest_guard_dip": 0.0,
    }
    t0 = time.perf_counter()
    for r in range(rounds):
        kinds = [None] * num_envs
        leads = []
        for i in range(num_envs):
            lead = random_lead(rng, params, capability)
            kinds[i] = type(lead).__name__
            leads.append(lead)
        kind_names = np.array([_KIND_OF[k] for k in kinds], dtype=object)
        venv = VectorSafetyFilterWrapper(
            ACCVectorEnv(num_envs, lead=leads, params=params, max_episode_steps=episode_steps + 1),
            barrier=barrier,
            guard=guard,
            clf=clf,
            solver=solver,
        )
        v0, z0 = _start_states(leads, rng, params)
        seeds = rng.integers(2**31 - 1, size=num_envs).tolist()
        venv.reset(seed=seeds, options={"v0": v0, "z0": z0})
        policy = _Policies(num_envs, rng)
        alive = np.ones(num_envs, dtype=bool)
        violated = np.zeros(num_envs, dtype=bool)
        collided = np.zeros(num_envs, dtype=bool)
        for _ in range(episode_steps):
            before = [np.array(x) for x in venv.unwrapped.acc_states]
            _, _, term, _, info = venv.step(policy())
            if not record.has_record(info):  # every environment is being reset
                continue
            stepped = alive & record.stepped(info)
            z = np.asarray(venv.unwrapped.acc_states[1])
            if r < fine_rounds and np.any(stepped):
                _sampled_data(sampled, before, venv, info, stepped, params)
            below = stepped & (z < params.a0)
            totals["env_steps"] += int(stepped.sum())
            totals["violations"] += int(below.sum())
            totals["infeasible"] += int(np.sum(~record.read(info, record.FEASIBLE) & stepped))
            totals["fallbacks"] += int(np.sum(record.read(info, record.FALLBACK) & stepped))
            totals["interventions"] += int(np.sum(record.read(info, record.INTERVENED) & stepped))
            status = record.read(info, record.SOLVER_STATUS)
            failed = stepped & np.char.startswith(status.astype(str), "failed")
            if np.any(failed):
                totals["solver_faults"] += int(failed.sum())
                for s in status[failed]:
                    faults[str(s)] = faults.get(str(s), 0) + 1
            if np.any(stepped):
                min_gap = min(min_gap, float(z[stepped].min()))
                h_guard = record.read(info, record.GUARD)[stepped]  # [m]
                h_barrier = record.read(info, record.BARRIER)[stepped]
                min_guard = min(min_guard, float(h_guard.min()))
                min_barrier = min(min_barrier, float(h_barrier.min()))
            violated |= below
            hit = stepped & term
            collided |= hit
            alive &= ~hit
        totals["episodes"] += num_envs
        totals["collisions"] += int(collided.sum())
        totals["violating_episodes"] += int(violated.sum())
        for kind in LEAD_KINDS:
            sel = kind_names == kind
            by_lead[kind]["episodes"] += int(sel.sum())
            by_lead[kind]["collisions"] += int((collided & sel).sum())
            by_lead[kind]["violating_episodes"] += int((violated & sel).sum())
        for j, name in enumerate(POLICIES):
            sel = policy.kind == j
            by_policy[name]["episodes"] += int(sel.sum())
            by_policy[name]["collisions"] += int((collided & sel).sum())
            by_policy[name]["violating_episodes"] += int((violated & sel).sum())
        for i in np.flatnonzero(violated)[: max(0, 5 - len(worst))]:
            worst.append(
                {
                    "round": r,
                    "env": int(i),
                    "lead": repr(leads[i]),
                    "policy": POLICIES[int(policy.kind[i])],
                    "v0": float(v0[i]),
                    "z0": float(z0[i]),
                    "collided": bool(collided[i]),
                }
            )
        venv.close()
        logger.info(
            "soak %s round %d/%d: %d env-steps, %d collisions, %d violations so far",
            capability,
            r + 1,
            rounds,
            totals["env_steps"],
            totals["collisions"],
            totals["violations"],
        )
    seconds = time.perf_counter() - t0
    return {
        "capability": capability,
        "filter": {"barrier": barrier, "guard": guard, "clf": clf, "solver": solver},
        "num_envs": num_envs,
        "episode_steps": episode_steps,
        "rounds": rounds,
        "seed": seed,
        **totals,
        "fault_messages": faults,
        "min_gap": min_gap,
        "min_guard": min_guard,
        "min_barrier": min_barrier,
        "by_lead": by_lead,
        "by_policy": by_policy,
        "violating_examples": worst,
        "sampled_data": sampled,
        "seconds": seconds,
        "env_steps_per_s": totals["env_steps"] / seconds if seconds > 0 else math.inf,
    }


def _sampled_data(
    acc: dict[str, Any],
    before: list[np.ndarray],
    venv: Any,
    info: dict[str, Any],
    stepped: np.ndarray,
    params: ACCParams,
) -> None:
    """Add one step of :func:`between_samples` over the ``stepped`` envs to ``acc``."""

    v0, z0, vl0 = (x[stepped] for x in before)
    v1, z1, vl1 = (np.asarray(x)[stepped] for x in venv.unwrapped.acc_states)
    u = record.read(info, record.U_SAFE)[stepped]  # [N]
    low = between_samples(v0, z0, vl0, vl1, u, params)
    theta_ends = np.minimum(
        barriers.ncbf(v0, z0, vl0, params).h, barriers.ncbf(v1, z1, vl1, params).h
    )
    guard_ends = np.minimum(
        barriers.braking_guard(v0, z0, vl0, params).h, barriers.braking_guard(v1, z1, vl1, params).h
    )
    acc["env_steps"] += int(stepped.sum())
    acc["min_z"] = min(acc["min_z"], float(low["z"].min()))
    acc["min_theta"] = min(acc["min_theta"], float(low["theta"].min()))
    acc["min_guard"] = min(acc["min_guard"], float(low["guard"].min()))
    acc["min_theta_at_samples"] = min(acc["min_theta_at_samples"], float(theta_ends.min()))
    acc["min_guard_at_samples"] = min(acc["min_guard_at_samples"], float(guard_ends.min()))
    acc["z_below_a0_inside"] += int(
        np.sum((low["z"] < params.a0) & (np.minimum(z0, z1) >= params.a0))
    )
    acc["theta_negative_inside_only"] += int(np.sum((low["theta"] < 0) & (theta_ends >= 0)))
    acc["guard_negative_inside_only"] += int(np.sum((low["guard"] < 0) & (guard_ends >= 0)))
    acc["deepest_theta_dip"] = min(
        acc["deepest_theta_dip"], float(np.min(low["theta"] - theta_ends))
    )
    acc["deepest_guard_dip"] = min(
        acc["deepest_guard_dip"], float(np.min(low["guard"] - guard_ends))
    )


_KIND_OF = {
    "RandomLead": "random",
    "BrakeLead": "brake",
    "StopAndGoLead": "stop_and_go",
    "SineLead": "sine",
    "ConstantLead": "constant",
}


# ---------------------------------------------------------------------- report
def soak_markdown(results: list[dict[str, Any]]) -> str:
    """The Markdown report of one or more :func:`run_soak` results."""
    lines = [
        "# ncbf-gym soak",
        "",
        "Random policies (uniform, full throttle, sticky, aggressive) behind "
        "VectorSafetyFilterWrapper on ACCVectorEnv, randomised lead profiles; starts inside "
        "the braking guard's safe set. Violations are steps that end with z < a0.",
        "",
        "| leads | filter | env-steps | episodes | collisions | violations (steps) | "
        "violating episodes | infeasible | fallbacks | solver faults | min gap [m] | "
        "env-steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        f = res["filter"]
        name = f"{f['barrier']} + guard={f['guard']}" + (" + clf" if f["clf"] else "")
        lines.append(
            f"| {res['capability']} capability | {name} ({f['solver']}) | {res['env_steps']:,} | "
            f"{res['episodes']:,} | {res['collisions']} | {res['violations']} | "
            f"{res['violating_episodes']} | {res['infeasible']} | {res['fallbacks']} | "
            f"{res['solver_faults']} | {res['min_gap']:.3f} | {res['env_steps_per_s']:,.0f} |"
        )
    for res in results:
        f = res["filter"]
        lines += [
            "",
            f"## {res['capability']} capability, {f['barrier']} + guard={f['guard']}: by lead kind",
            "",
            "| lead | episodes | collisions | violating episodes |",
            "|---|---|---|---|",
        ]
        for kind, c in res["by_lead"].items():
            if c["episodes"]:
                lines.append(
                    f"| {kind} | {c['episodes']} | {c['collisions']} | {c['violating_episodes']} |"
                )
        lines += [
            "",
            f"Smallest values at the samples: gap {res['min_gap']:.3f} m, braking guard h_b "
            f"{res['min_guard']:.3f} m, barrier {res['min_barrier']:.4g}.",
        ]
        sd = res.get("sampled_data", {})
        if sd.get("env_steps"):
            lines += [
                "",
                f"Between the samples ({sd['env_steps']:,} steps, each integrated on "
                f"{FINE_POINTS} sub-intervals): smallest gap {sd['min_z']:.3f} m "
                f"({sd['z_below_a0_inside']} steps below a0 only between samples); smallest "
                f"Theta {sd['min_theta']:.4g} (at the samples {sd['min_theta_at_samples']:.4g}; "
                f"negative only between samples in {sd['theta_negative_inside_only']} steps, "
                f"deepest dip below the lower sample {sd['deepest_theta_dip']:.3g}); smallest "
                f"h_b {sd['min_guard']:.3f} m (at the samples {sd['min_guard_at_samples']:.3f} "
                f"m; negative only between samples in {sd['guard_negative_inside_only']} "
                f"steps, deepest dip {sd['deepest_guard_dip']:.3g} m).",
            ]
    return "\n".join(lines) + "\n"


def write_soak(results: list[dict[str, Any]], out: Path) -> dict[str, Path]:
    """Write ``soak.json`` and ``soak.md`` into ``out``."""
    return write_json_markdown(out, "soak", results, soak_markdown(results))
