"""The paper's Section V experiment: the NCBF-CLF-QP and the HOCBF-CLF-QP from six speeds.

For each barrier (``"ncbf"``, ``"hocbf"``) and each initial speed ``v0`` [m/s], the ego
starts at gap ``z0 = params.z0`` behind a lead driving at the constant speed
``params.vf``, and the paper's controller (:meth:`SafetyFilter.paper`: the barrier, the
relaxed CLF, the input and speed limits, no guard) certifies ``u_ref = Fr(v)`` every
``params.dt`` for ``steps`` periods; the dynamics are :func:`ncbf_gym.dynamics.step` (the
exact zero-order-hold flow). The six starts of one barrier run together as one batch.

Each run records ``steps + 1`` rows (``t = 0 .. steps dt``); at the last state the
controller is evaluated too, so that ``u`` and ``delta`` are defined on every row.
:func:`write_results` writes ``trajectories.csv``, ``summary.json``, ``config.yaml`` and the
figures of :mod:`ncbf_gym.experiments.plots`.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ncbf_gym import barriers
from ncbf_gym._validate import choice
from ncbf_gym.core.barriers import BARRIERS
from ncbf_gym.dynamics import step
from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments import plots
from ncbf_gym.filter import SafetyFilter
from ncbf_gym.params import ACCParams

__all__ = [
    "V0S",
    "PAPER_BARRIERS",
    "STEPS",
    "COLUMNS",
    "Run",
    "Experiment",
    "simulate",
    "run_experiment",
    "write_results",
    "reproduce",
]

logger = logging.getLogger(__name__)

V0S = (10.0, 14.0, 18.0, 22.0, 26.0, 30.0)
"""Initial ego speeds of Section V [m/s]."""
PAPER_BARRIERS = ("ncbf", "hocbf")
"""Barriers compared in Section V."""
STEPS = 300
"""Control periods per run (30 s at dt = 0.1 s)."""
COLUMNS = ("barrier", "v0", "t", "v", "z", "u", "Theta", "h", "V", "delta")
"""Columns of ``trajectories.csv``."""


@dataclasses.dataclass(frozen=True)
class Run:
    """A batch of closed-loop runs of one barrier; 2-D arrays are ``(len(t), len(v0))``.

    Attributes:
        barrier: The barrier's name.
        v0: Initial speeds [m/s], 1-D.
        t: Times [s], 1-D, ``0 .. steps dt``.
        v: Ego speed [m/s].
        z: Gap [m].
        u: Applied input [N].
        Theta: NCBF value at the state [-] (for every barrier, so that runs compare).
        h: The active barrier's own value (``Theta`` for ncbf, ``psi1`` [m/s] for hocbf).
        V: CLF ``(v - vT)^2`` [m^2/s^2].
        delta: CLF slack [m^2/s^3].
        feasible: Whether the QP was feasible.
    """

    barrier: str
    v0: np.ndarray
    t: np.ndarray
    v: np.ndarray
    z: np.ndarray
    u: np.ndarray
    Theta: np.ndarray
    h: np.ndarray
    V: np.ndarray
    delta: np.ndarray
    feasible: np.ndarray

    def summary(self, params: ACCParams) -> list[dict[str, Any]]:
        """Per-run numbers: final state, minimum gap and ``Theta``, infeasible steps."""
        return [
            {
                "barrier": self.barrier,
                "v0": float(self.v0[j]),
                "final_v": float(self.v[-1, j]),
                "final_z": float(self.z[-1, j]),
                "min_z": float(self.z[:, j].min()),
                "min_Theta": float(self.Theta[:, j].min()),
                "min_h": float(self.h[:, j].min()),
                "infeasible_steps": int(np.sum(~self.feasible[:, j])),
                "gap_never_below_a0": bool(self.z[:, j].min() >= params.a0),
            }
            for j in range(len(self.v0))
        ]


@dataclasses.dataclass(frozen=True)
class Experiment:
    """Every run of the experiment, with the parameters and settings that produced it.

    Attributes:
        params: Model parameters.
        runs: Barrier name -> :class:`Run`.
        settings: ``v0s``, ``z0``, ``v_lead``, ``steps``, ``dt``, ``dynamics``, ``barriers``.
        seconds: Wall time of the simulation [s].
    """

    params: ACCParams
    runs: dict[str, Run]
    settings: dict[str, Any]
    seconds: float = 0.0

    def summary(self) -> dict[str, Any]:
        """Per-run numbers and the steady gaps of each barrier (JSON-ready)."""
        per_run = [row for run in self.runs.values() for row in run.summary(self.params)]
        gaps = {}
        for name, run in self.runs.items():
            final = run.z[-1]
            gaps[name] = {
                "min": float(final.min()),
                "max": float(final.max()),
                "mean": float(final.mean()),
            }
        overall: dict[str, Any] = {
            "final_time": float(next(iter(self.runs.values())).t[-1]) if self.runs else 0.0,
            "steady_gap": gaps,
            "min_z": float(min(run.z.min() for run in self.runs.values())),
            "gap_never_below_a0": all(r["gap_never_below_a0"] for r in per_run),
            "infeasible_steps": int(sum(r["infeasible_steps"] for r in per_run)),
        }
        if "ncbf" in gaps and "hocbf" in gaps:
            diff = gaps["ncbf"]["mean"] - gaps["hocbf"]["mean"]
            overall["steady_gap_ncbf_minus_hocbf"] = diff
            overall["ncbf_ends_closer_to_boundary"] = bool(diff < 0)
            overall["note"] = (
                "the paper says the NCBF ends closer to the boundary z = a0 than the HOCBF; "
                "ncbf_ends_closer_to_boundary records what this run measured"
            )
        return {"runs": per_run, "overall": overall, "seconds": self.seconds}

    def rows(self) -> list[tuple]:
        """One tuple per recorded step, in :data:`COLUMNS` order."""
        out = []
        for name, run in self.runs.items():
            for j, v0 in enumerate(run.v0):
                for k, t in enumerate(run.t):
                    out.append(
                        (
                            name,
                            float(v0),
                            float(t),
                            float(run.v[k, j]),
                            float(run.z[k, j]),
                            float(run.u[k, j]),
                            float(run.Theta[k, j]),
                            float(run.h[k, j]),
                            float(run.V[k, j]),
                            float(run.delta[k, j]),
                        )
                    )
        return out


def _check_settings(v0s: Sequence[float], z0: float, steps: int) -> np.ndarray:
    try:
        v0 = np.asarray(v0s, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"v0s={v0s!r} is invalid: expected a list of speeds [m/s]") from exc
    if v0.size == 0 or not np.all(np.isfinite(v0)) or np.any(v0 < 0):
        raise ConfigError(f"v0s={v0s!r} is invalid: expected one or more finite speeds >= 0 [m/s]")
    if isinstance(z0, bool) or not isinstance(z0, (int, float)) or not math.isfinite(z0):
        raise ConfigError(f"z0={z0!r} is invalid: expected a finite gap [m]")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ConfigError(f"steps={steps!r} is invalid: expected an integer >= 1")
    return v0


def simulate(
    barrier: str = "ncbf",
    v0s: Sequence[float] = V0S,
    *,
    params: ACCParams | dict | None = None,
    z0: float | None = None,
    steps: int = STEPS,
) -> Run:
    """Run the paper's controller with one barrier from several initial speeds at once.

    Args:
        barrier: A :data:`ncbf_gym.core.barriers.BARRIERS` name (the paper: ``"ncbf"``,
            ``"hocbf"``).
        v0s: Initial speeds [m/s], >= 0.
        params: ``ACCParams``, a dict of overrides, or ``None`` for the paper's values.
        z0: Initial gap [m]; default ``params.z0``.
        steps: Control periods of ``params.dt`` (>= 1).

    Returns:
        A :class:`Run` with ``steps + 1`` recorded rows per initial speed.

    Raises:
        ConfigError: On an unknown barrier or an invalid setting.
    """
    choice("barrier", barrier, BARRIERS)
    p = ACCParams.coerce(params)
    z0 = p.z0 if z0 is None else z0
    v0 = _check_settings(v0s, z0, steps)
    ctrl = SafetyFilter.paper(barrier, params=p)
    n = len(v0)
    shape = (steps + 1, n)
    rec = {name: np.empty(shape) for name in ("v", "z", "u", "Theta", "h", "V", "delta")}
    feasible = np.empty(shape, dtype=bool)
    v, z = v0.copy(), np.full(n, float(z0))
    v_lead = np.full(n, p.vf)
    for k in range(steps + 1):
        res = ctrl.certify(v, z, v_lead, ctrl.reference(v))
        rec["v"][k], rec["z"][k], rec["u"][k] = v, z, res.u
        rec["Theta"][k] = barriers.ncbf(v, z, v_lead, p).h
        rec["h"][k] = res.barrier
        rec["V"][k] = barriers.clf(v, p).h
        rec["delta"][k] = res.slack
        feasible[k] = res.feasible
        if k < steps:
            v, z, _ = step(v, z, v_lead, res.u, p)
    t = np.round(np.arange(steps + 1) * p.dt, 12)
    return Run(barrier=barrier, v0=v0, t=t, feasible=feasible, **rec)


def run_experiment(
    params: ACCParams | dict | None = None,
    *,
    v0s: Sequence[float] = V0S,
    barrier_names: Sequence[str] = PAPER_BARRIERS,
    z0: float | None = None,
    steps: int = STEPS,
) -> Experiment:
    """Section V: :func:`simulate` for each barrier.

    Args:
        params: ``ACCParams``, a dict of overrides, or ``None`` for the paper's values.
        v0s: Initial speeds [m/s].
        barrier_names: Barriers to run, each a :data:`ncbf_gym.core.barriers.BARRIERS` name.
        z0: Initial gap [m]; default ``params.z0``.
        steps: Control periods per run.

    Returns:
        The :class:`Experiment`.

    Raises:
        ConfigError: On an unknown barrier or an invalid setting.
    """
    p = ACCParams.coerce(params)
    names = tuple(barrier_names)
    if not names or len(set(names)) != len(names):
        raise ConfigError(
            f"barrier_names={list(names)!r} is invalid: expected distinct names from "
            f"{list(BARRIERS)}"
        )
    t0 = time.perf_counter()
    runs = {}
    for name in names:
        logger.info("simulating barrier=%s from v0=%s m/s", name, list(v0s))
        runs[name] = simulate(name, v0s, params=p, z0=z0, steps=steps)
    seconds = time.perf_counter() - t0
    settings = {
        "barriers": list(names),
        "v0s": [float(x) for x in v0s],
        "z0": float(p.z0 if z0 is None else z0),
        "v_lead": p.vf,
        "steps": int(steps),
        "dt": p.dt,
        "dynamics": "exact zero-order-hold flow",
        "controller": "SafetyFilter.paper(barrier): guard=None, clf=True, solver='analytic'",
        "u_ref": "Fr(v)",
        "hocbf_gains": list(barriers.HOCBF_GAINS),
    }
    return Experiment(params=p, runs=runs, settings=settings, seconds=seconds)


def write_results(
    experiment: Experiment, out: str | Path, *, figures: bool = True
) -> dict[str, Path]:
    """Write ``trajectories.csv``, ``summary.json``, ``config.yaml`` and the figures.

    Args:
        experiment: What :func:`run_experiment` returned.
        out: Output directory (created if missing).
        figures: Also write the PNG figures of :func:`ncbf_gym.experiments.plots.reproduce_figures`.

    Returns:
        Name -> path of every file written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}

    paths["trajectories"] = out / "trajectories.csv"
    with paths["trajectories"].open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(COLUMNS)
        for row in experiment.rows():
            writer.writerow([row[0], *(f"{x:.12g}" for x in row[1:])])

    paths["summary"] = out / "summary.json"
    paths["summary"].write_text(json.dumps(experiment.summary(), indent=2) + "\n")

    paths["config"] = out / "config.yaml"
    config = {"params": experiment.params.to_dict(), "experiment": experiment.settings}
    paths["config"].write_text(yaml.safe_dump(config, sort_keys=False))

    if figures:
        paths.update(plots.reproduce_figures(experiment, out))
    for name, path in paths.items():
        logger.debug("wrote %s: %s", name, path)
    return paths


def filter_check(
    params: ACCParams | dict | None = None,
    *,
    episodes: int = 400,
    seed: int = 0,
    guards: Sequence[str | None] = (None, "braking", "sampled"),
) -> dict[str, dict[str, int]]:
    """The NCBF as a FILTER in front of a full-throttle policy (docs/design.md, "The NCBF as
    a filter: reference numbers").

    ``episodes`` episodes of 30 s with the nominal input ``u_ref = ca M g`` (full
    throttle), a lead at constant ``vf``, ``z(0) = z0`` and ``v(0) ~ U[0, 30]`` m/s,
    certified by ``SafetyFilter("ncbf", guard=...)`` (no CLF; the guard's declared lead
    brakes at ``cd g``), batched. The guards: ``None`` (the paper's NCBF alone),
    ``"braking"`` (the continuous-time guard, the former default) and ``"sampled"`` (the
    sampled-data guard, the default: the NCBF row is soft below it).

    Returns:
        ``{"guard=None": counts, "guard=braking": counts, "guard=sampled": counts}`` with
        counts ``episodes``, ``collisions`` (episodes with ``z <= 0``), ``violations``
        (episodes with ``z < a0``), ``infeasible_steps``, ``fallback_steps`` and
        ``relaxed_steps`` (steps whose NCBF row was relaxed), all before any collision.
    """
    p = ACCParams.coerce(params)
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(0.0, 30.0, episodes)
    out: dict[str, dict[str, int]] = {}
    for guard in guards:
        flt = SafetyFilter("ncbf", guard=guard, params=p)
        v, z = v0.copy(), np.full(episodes, p.z0)
        collided = np.zeros(episodes, dtype=bool)
        violated = np.zeros(episodes, dtype=bool)
        infeasible = fallback = relaxed = 0
        for _ in range(STEPS):
            res = flt.certify(v, z, p.vf, np.full(episodes, p.u_max))
            infeasible += int(np.sum(~res.feasible & ~collided))
            fallback += int(np.sum(res.fallback & ~collided))
            relaxed += int(np.sum(res.relaxed & ~collided))
            v, z, _ = step(v, z, p.vf, res.u, p)
            collided |= z <= 0
            violated |= z < p.a0
        out[f"guard={guard}"] = {
            "episodes": episodes,
            "collisions": int(collided.sum()),
            "violations": int(violated.sum()),
            "infeasible_steps": infeasible,
            "fallback_steps": fallback,
            "relaxed_steps": relaxed,
        }
    return out


def reproduce(
    out: str | Path = "results/reproduce",
    params: ACCParams | dict | None = None,
    *,
    figures: bool = True,
) -> tuple[Experiment, dict[str, Path]]:
    """Run Section V with the paper's settings and write every result into ``out``.

    Args:
        out: Output directory [path].
        params: ``ACCParams``, a dict of overrides, or ``None`` for the paper's values.
        figures: Also write the figures.

    Returns:
        ``(experiment, paths)``.
    """
    experiment = run_experiment(params)
    paths = write_results(experiment, out, figures=figures)
    check = filter_check(experiment.params)
    paths["filter_check"] = Path(out) / "filter_check.json"
    paths["filter_check"].write_text(json.dumps(check, indent=2) + "\n")
    logger.debug("wrote filter_check: %s", paths["filter_check"])
    return experiment, paths
