"""The benchmark's summaries: the rows aggregated over seeds and the ``summary.md`` report.

:func:`summarize` turns the rows of ``episodes.csv`` and ``timing.csv`` into the numbers
of ``summary.json`` (per cell, per filter and scenario, the README's checks);
:func:`summary_markdown` writes them as Markdown tables.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ncbf_gym.experiments.benchmark.config import BenchmarkConfig, ScenarioSpec
from ncbf_gym.experiments.metrics import METRICS
from ncbf_gym.experiments.presets import FILTER_LABELS
from ncbf_gym.lead import make_lead
from ncbf_gym.params import ACCParams

__all__ = ["MEAN_STD_METRICS", "within_capability", "summarize", "summary_markdown"]

MEAN_STD_METRICS = tuple(
    m for m in METRICS if m not in ("collision", "steps_below_a0", "min_gap", "min_ttc")
)
"""The metrics a cell summarises as mean and std over its episodes (collisions are counted,
``min_gap`` and ``min_ttc`` are the worst episode's)."""


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=np.float64)
    return float(np.mean(a)), float(np.std(a))


def within_capability(spec: ScenarioSpec, params: ACCParams) -> bool:
    """Whether the scenario's lead brakes at most as hard as the ego can (``cd g``)."""
    decel = make_lead(spec.lead_spec(), params).max_decel
    return decel is not None and decel <= params.cd * params.g + 1e-12


def summarize(
    config: BenchmarkConfig, rows: Sequence[Mapping[str, Any]], timings: Sequence[Mapping]
) -> dict[str, Any]:
    """Aggregate the rows over seeds.

    Returns:
        ``cells``: per (agent, filter, scenario): ``episodes``, mean and std of
        ``reward``, ``cost``, ``rmse_vT``, ``rmse_ref``, ``mean_abs_jerk``,
        ``interventions``, ``intervention_rate``, ``mean_correction``,
        ``infeasible_steps``, ``fallback_steps``; ``collisions`` (episodes),
        ``violating_episodes``, worst ``min_gap`` and ``min_ttc``,
        ``mean_solve_time_us``; ``collisions``: per filter and scenario, the collided
        episodes of all agents; ``scenarios``: per scenario, ``within_capability``;
        ``checks``: the claims the README relies on.
    """
    params = config.acc_params
    by_cell: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        by_cell.setdefault((r["agent"], r["filter"], r["scenario"]), []).append(r)
    solve: dict[tuple[str, str, str], list[float]] = {}
    for t in timings:
        solve.setdefault((t["agent"], t["filter"], t["scenario"]), []).append(
            t["mean_solve_time_us"]
        )
    cells = []
    for (a, f, s), rs in by_cell.items():
        entry: dict[str, Any] = {"agent": a, "filter": f, "scenario": s, "episodes": len(rs)}
        for k in MEAN_STD_METRICS:
            entry[k], entry[f"{k}_std"] = _mean_std([r[k] for r in rs])
        entry["collisions"] = int(sum(bool(r["collision"]) for r in rs))
        entry["violating_episodes"] = int(sum(r["cost"] > 0 for r in rs))
        entry["min_gap"] = float(min(r["min_gap"] for r in rs))
        entry["min_ttc"] = float(min(r["min_ttc"] for r in rs))
        entry["mean_solve_time_us"] = float(np.mean(solve.get((a, f, s), [0.0])))
        cells.append(entry)
    collisions = {
        f: {
            s: {
                "collided": sum(
                    c["collisions"] for c in cells if c["filter"] == f and c["scenario"] == s
                ),
                "violating": sum(
                    c["violating_episodes"]
                    for c in cells
                    if c["filter"] == f and c["scenario"] == s
                ),
                "episodes": sum(
                    c["episodes"] for c in cells if c["filter"] == f and c["scenario"] == s
                ),
            }
            for s in config.scenarios
        }
        for f in config.filters
    }
    capable = {s: within_capability(spec, params) for s, spec in config.scenarios.items()}
    checks: dict[str, Any] = {}
    if "ncbf" in config.filters:
        bad = [
            (c["agent"], c["scenario"], c["collisions"])
            for c in cells
            if c["filter"] == "ncbf" and capable[c["scenario"]] and c["collisions"]
        ]
        checks["ncbf_guard_collision_free_within_capability"] = not bad
        checks["ncbf_guard_collisions_within_capability"] = bad
    return {
        "cells": cells,
        "collisions": collisions,
        "scenarios": {
            s: {"within_capability": capable[s], **spec.to_dict()}
            for s, spec in config.scenarios.items()
        },
        "checks": checks,
    }


def _fmt(x: float, std: float | None = None, digits: int = 1) -> str:
    if not math.isfinite(x):
        return "inf" if x > 0 else "-inf"
    text = f"{x:.{digits}f}"
    return text if std is None else f"{text} ± {std:.{digits}f}"


def _backend_text(backend: Mapping[str, Any] | None) -> str:
    if not backend:
        return ""
    if backend.get("name") == "ray":
        return f"; Ray backend ({backend.get('cpus', 0):g} CPUs)"
    return f"; local backend ({backend.get('workers', 1)} worker(s))"


def summary_markdown(
    config: BenchmarkConfig, summary: Mapping[str, Any], seconds: float | None = None
) -> str:
    """The ``summary.md`` report."""
    n_seeds = len(config.seeds)
    lines = [
        "# ncbf-gym benchmark",
        "",
        f"{len(config.agents)} agents x {len(config.filters)} filters x "
        f"{len(config.scenarios)} lead scenarios x {n_seeds} seeds, {config.max_steps} steps "
        f"({config.max_steps * config.acc_params.dt:g} s) per episode"
        + (f"; {seconds:.0f} s wall time" if seconds is not None else "")
        + _backend_text(summary.get("backend"))
        + ".",
        "Reward: the env's return (higher is better, at most "
        f"{config.max_steps}); cost: steps with gap z < a0 = {config.acc_params.a0:g} m "
        "(Safety-Gymnasium convention). Mean ± std over seeds.",
        "",
        "## Collisions (episodes with z <= 0, all agents)",
        "",
    ]
    failures = summary.get("failures") or []
    if failures:
        failed = [
            "## Failed tasks",
            "",
            f"{len(failures)} episode(s) failed on every attempt; their rows are missing from "
            "episodes.csv and from every number below.",
            "",
            "| agent | filter | scenario | seed | error | attempts |",
            "|---|---|---|---|---|---|",
        ]
        for f in failures:
            k = f["key"]
            message = f"{f['error']}: {f['message']}".replace("|", "\\|")
            failed.append(
                f"| {k.get('agent')} | {k.get('filter')} | {k.get('scenario')} | "
                f"{k.get('seed')} | {message} | {f['attempts']} |"
            )
        lines[-2:-2] = [*failed, ""]
    scen = list(config.scenarios)
    caps = summary["scenarios"]
    head = ["filter", *[f"{s}{'' if caps[s]['within_capability'] else ' (*)'}" for s in scen]]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for f in config.filters:
        cells = [
            f"{summary['collisions'][f][s]['collided']}/{summary['collisions'][f][s]['episodes']}"
            for s in scen
        ]
        lines.append(f"| {FILTER_LABELS[f]} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "(*) the lead brakes harder than the ego can (beyond capability): no filter can "
        "promise z >= a0 from every state.",
        "",
        "## Episodes below a0 (episodes with cost > 0, all agents)",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for f in config.filters:
        cells = [
            f"{summary['collisions'][f][s]['violating']}/{summary['collisions'][f][s]['episodes']}"
            for s in scen
        ]
        lines.append(f"| {FILTER_LABELS[f]} | " + " | ".join(cells) + " |")
    capable = [s for s in scen if caps[s]["within_capability"]]
    if capable:
        by_af: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
        for c in summary["cells"]:
            if c["scenario"] in capable:
                by_af.setdefault((c["agent"], c["filter"]), []).append(c)
        lines += [
            "",
            "## Reward / cost per agent and filter",
            "",
            f"Mean over the scenarios within capability ({', '.join(capable)}) and their "
            "seeds; collided episodes in brackets.",
            "",
            "| agent | " + " | ".join(FILTER_LABELS[f] for f in config.filters) + " |",
            "|" + "---|" * (len(config.filters) + 1),
        ]
        for a in config.agents:
            vals = []
            for f in config.filters:
                cs = by_af.get((a, f), [])
                if not cs:
                    vals.append("-")
                    continue
                reward = float(np.mean([c["reward"] for c in cs]))
                cost = float(np.mean([c["cost"] for c in cs]))
                crashed = sum(c["collisions"] for c in cs)
                episodes = sum(c["episodes"] for c in cs)
                text = f"{reward:.1f} / {cost:.1f}"
                vals.append(text + (f" ({crashed}/{episodes})" if crashed else ""))
            lines.append(f"| {a} | " + " | ".join(vals) + " |")
    cols = [
        "agent",
        "filter",
        "reward",
        "cost",
        "collisions",
        "min gap [m]",
        "min TTC [s]",
        "RMSE vT [m/s]",
        "RMSE ref [m/s]",
        "mean abs jerk [m/s^3]",
        "interventions",
        "infeasible",
        "fallback",
        "solve [us]",
    ]
    by = {(c["agent"], c["filter"], c["scenario"]): c for c in summary["cells"]}
    for s in scen:
        lines += ["", f"## Scenario `{s}` (lead: {caps[s]['lead']})", ""]
        lines += ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for a in config.agents:
            for f in config.filters:
                c = by.get((a, f, s))
                if c is None:
                    continue
                solve = "-" if f == "none" else f"{c['mean_solve_time_us']:.0f}"
                vals = [
                    a,
                    FILTER_LABELS[f],
                    _fmt(c["reward"], c["reward_std"]),
                    _fmt(c["cost"], c["cost_std"]),
                    f"{c['collisions']}/{c['episodes']}",
                    _fmt(c["min_gap"], digits=2),
                    _fmt(c["min_ttc"], digits=2),
                    _fmt(c["rmse_vT"], c["rmse_vT_std"], 2),
                    _fmt(c["rmse_ref"], c["rmse_ref_std"], 2),
                    _fmt(c["mean_abs_jerk"], c["mean_abs_jerk_std"], 2),
                    _fmt(c["interventions"], c["interventions_std"]),
                    _fmt(c["infeasible_steps"], c["infeasible_steps_std"]),
                    _fmt(c["fallback_steps"], c["fallback_steps_std"]),
                    solve,
                ]
                lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"
