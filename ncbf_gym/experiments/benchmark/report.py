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


_SCENARIO_COLUMNS = (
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
)
"""Columns of a scenario's table in ``summary.md``."""


def _row(values: Sequence[str]) -> str:
    return "| " + " | ".join(values) + " |"


def _rule(n: int) -> str:
    return "|" + "---|" * n


def _intro(config: BenchmarkConfig, summary: Mapping[str, Any], seconds: float | None) -> list[str]:
    """The title, the grid (its size, episode length, wall time [s], backend), the legend."""
    params = config.acc_params
    return [
        "# ncbf-gym benchmark",
        "",
        f"{len(config.agents)} agents x {len(config.filters)} filters x "
        f"{len(config.scenarios)} lead scenarios x {len(config.seeds)} seeds, "
        f"{config.max_steps} steps ({config.max_steps * params.dt:g} s) per episode"
        + (f"; {seconds:.0f} s wall time" if seconds is not None else "")
        + _backend_text(summary.get("backend"))
        + ".",
        "Reward: the env's return (higher is better, at most "
        f"{config.max_steps}); cost: steps with gap z < a0 = {params.a0:g} m "
        "(Safety-Gymnasium convention). Mean ± std over seeds.",
    ]


def _failures_section(failures: Sequence[Mapping[str, Any]]) -> list[str]:
    """The tasks that failed on every attempt, one row each (no lines if there are none)."""
    if not failures:
        return []
    lines = [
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
        lines.append(
            f"| {k.get('agent')} | {k.get('filter')} | {k.get('scenario')} | "
            f"{k.get('seed')} | {message} | {f['attempts']} |"
        )
    return lines


def _filter_scenario_table(
    config: BenchmarkConfig, summary: Mapping[str, Any], count: str
) -> list[str]:
    """Per filter and scenario, the ``count`` episodes (``"collided"`` or ``"violating"``,
    all agents) out of those run; ``(*)`` marks the scenarios beyond capability."""
    caps = summary["scenarios"]
    scen = list(config.scenarios)
    head = ["filter", *[f"{s}{'' if caps[s]['within_capability'] else ' (*)'}" for s in scen]]
    lines = [_row(head), _rule(len(head))]
    for f in config.filters:
        per = summary["collisions"][f]
        lines.append(
            _row([FILTER_LABELS[f], *[f"{per[s][count]}/{per[s]['episodes']}" for s in scen]])
        )
    return lines


def _collisions_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Collided episodes (``z <= 0``) per filter and scenario, and what ``(*)`` means."""
    return [
        "## Collisions (episodes with z <= 0, all agents)",
        "",
        *_filter_scenario_table(config, summary, "collided"),
        "",
        "(*) the lead brakes harder than the ego can (beyond capability): no filter can "
        "promise z >= a0 from every state.",
    ]


def _below_a0_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Episodes with cost > 0 (gap below ``a0`` on some step) per filter and scenario."""
    return [
        "## Episodes below a0 (episodes with cost > 0, all agents)",
        "",
        *_filter_scenario_table(config, summary, "violating"),
    ]


def _reward_cost_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Mean reward / cost per agent and filter over the scenarios within capability, and
    the collided episodes (no lines if no scenario is within capability)."""
    caps = summary["scenarios"]
    capable = [s for s in config.scenarios if caps[s]["within_capability"]]
    if not capable:
        return []
    by_af: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for c in summary["cells"]:
        if c["scenario"] in capable:
            by_af.setdefault((c["agent"], c["filter"]), []).append(c)
    lines = [
        "## Reward / cost per agent and filter",
        "",
        f"Mean over the scenarios within capability ({', '.join(capable)}) and their "
        "seeds; collided episodes in brackets.",
        "",
        _row(["agent", *[FILTER_LABELS[f] for f in config.filters]]),
        _rule(len(config.filters) + 1),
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
        lines.append(_row([a, *vals]))
    return lines


def _scenario_section(
    config: BenchmarkConfig, summary: Mapping[str, Any], scenario: str
) -> list[str]:
    """Every (agent, filter) of ``scenario``: the metrics of :data:`_SCENARIO_COLUMNS`
    (mean ± std over seeds, worst min gap [m] and min TTC [s], solve time [us])."""
    by = {(c["agent"], c["filter"]): c for c in summary["cells"] if c["scenario"] == scenario}
    lines = [
        f"## Scenario `{scenario}` (lead: {summary['scenarios'][scenario]['lead']})",
        "",
        _row(_SCENARIO_COLUMNS),
        _rule(len(_SCENARIO_COLUMNS)),
    ]
    for a in config.agents:
        for f in config.filters:
            c = by.get((a, f))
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
            lines.append(_row(vals))
    return lines


def summary_markdown(
    config: BenchmarkConfig, summary: Mapping[str, Any], seconds: float | None = None
) -> str:
    """The ``summary.md`` report: its sections, one blank line apart.

    Args:
        config: The grid.
        summary: What :func:`summarize` returned, with the ``backend`` and ``failures``
            that :func:`~ncbf_gym.experiments.benchmark.files.write_report` adds.
        seconds: Wall time of the grid [s] (``None``: not stated).

    Returns:
        The Markdown text, ending in a newline.
    """
    sections = [
        _intro(config, summary, seconds),
        _failures_section(summary.get("failures") or []),
        _collisions_section(config, summary),
        _below_a0_section(config, summary),
        _reward_cost_section(config, summary),
        *[_scenario_section(config, summary, s) for s in config.scenarios],
    ]
    return "\n\n".join("\n".join(lines) for lines in sections if lines) + "\n"
