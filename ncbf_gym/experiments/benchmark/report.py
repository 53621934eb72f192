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
from ncbf_gym.lead import make_lead
from ncbf_gym.params import ACCParams

__all__ = [
    "MEAN_STD_METRICS",
    "JERK_SCENARIO",
    "within_capability",
    "within_declaration",
    "reward_cost_groups",
    "COST_NOTE",
    "summarize",
    "summary_markdown",
]

MEAN_STD_METRICS = tuple(
    m for m in METRICS if m not in ("collision", "steps_below_a0", "min_gap", "min_ttc")
)
"""The metrics a cell summarises as mean and std over its episodes (collisions are counted,
``min_gap`` and ``min_ttc`` are the worst episode's)."""
JERK_SCENARIO = "brake"
"""The scenario whose mean ``|jerk|`` per filter and agent ``summary.md`` tables on its own
(the lead braking to a stop: where a filter's stop-go shows)."""


COST_NOTE = (
    "cost counts the steps that ended with z < a0 until the episode ends: an episode "
    "that ends in a collision stops counting there, so a filter whose episodes crash "
    "early can show a lower cost than one that stays below a0 without crashing; read "
    "the cost together with the collided episodes"
)
"""What the cost means and where it stops counting (``summary.md`` and the
safety-performance picture say it)."""


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=np.float64)
    return float(np.mean(a)), float(np.std(a))


def within_declaration(spec: ScenarioSpec, params: ACCParams, lead_decel: float) -> bool:
    """Whether the scenario's lead brakes at most at ``lead_decel`` [m/s^2] (the lead a
    filter's guard declares); ``False`` for a lead whose hardest braking is unknown."""
    decel = make_lead(spec.lead_spec(), params).max_decel
    return decel is not None and decel <= lead_decel + 1e-12


def within_capability(spec: ScenarioSpec, params: ACCParams) -> bool:
    """Whether the scenario's lead brakes at most as hard as the ego can (``cd g``)."""
    return within_declaration(spec, params, params.cd * params.g)


def _declared_checks(
    config: BenchmarkConfig, cells: Sequence[Mapping[str, Any]]
) -> dict[str, dict[str, Any]]:
    """Per filter with a guard: its collided and below-a0 episodes on the scenarios within
    its declared lead (all agents), and the cells that had any."""
    params = config.acc_params
    out: dict[str, dict[str, Any]] = {}
    for f, spec in config.filters.items():
        if not spec.has_guard():
            continue
        decel = config.lead_decel_of(f)
        scen = [s for s, sc in config.scenarios.items() if within_declaration(sc, params, decel)]
        mine = [c for c in cells if c["filter"] == f and c["scenario"] in scen]
        failing = [
            [c["agent"], c["scenario"], c["collisions"], c["violating_episodes"]]
            for c in mine
            if c["collisions"] or c["violating_episodes"]
        ]
        out[f] = {
            "filter": config.filter_label(f),
            "lead_decel": decel,
            "scenarios": scen,
            "episodes": sum(c["episodes"] for c in mine),
            "collided": sum(c["collisions"] for c in mine),
            "violating": sum(c["violating_episodes"] for c in mine),
            "failing_cells": failing,
            "safe": bool(mine) and not failing,
        }
    return out


def reward_cost_groups(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The (agent, filter) means of ``summary.md``'s reward / cost table and of the
    safety-performance picture, per group of scenarios.

    Args:
        config: The grid.
        summary: What :func:`summarize` returned.

    Returns:
        Up to two groups (none without scenarios): ``within capability`` and
        ``beyond capability``, each with its ``name``, ``scenarios`` (in grid order),
        ``episodes`` and ``collided`` (all its agents and filters) and ``points``: per
        (agent, filter) with a cell in the group, in grid order, ``agent``, ``filter``,
        ``label``, ``reward`` and ``cost`` (means over the group's episodes: the cells'
        means weighted by their episodes), ``collided`` and ``episodes``.
    """
    caps = summary["scenarios"]
    groups = []
    for name, capable in (("within capability", True), ("beyond capability", False)):
        scen = [s for s in config.scenarios if caps[s]["within_capability"] is capable]
        if not scen:
            continue
        points = []
        for a in config.agents:
            for f in config.filters:
                cs = [
                    c
                    for c in summary["cells"]
                    if c["agent"] == a and c["filter"] == f and c["scenario"] in scen
                ]
                n = sum(c["episodes"] for c in cs)
                if not n:
                    continue
                points.append(
                    {
                        "agent": a,
                        "filter": f,
                        "label": config.filter_label(f),
                        "reward": float(sum(c["reward"] * c["episodes"] for c in cs) / n),
                        "cost": float(sum(c["cost"] * c["episodes"] for c in cs) / n),
                        "collided": int(sum(c["collisions"] for c in cs)),
                        "episodes": int(n),
                    }
                )
        groups.append(
            {
                "name": name,
                "scenarios": scen,
                "episodes": sum(p["episodes"] for p in points),
                "collided": sum(p["collided"] for p in points),
                "points": points,
            }
        )
    return groups


def summarize(
    config: BenchmarkConfig, rows: Sequence[Mapping[str, Any]], timings: Sequence[Mapping]
) -> dict[str, Any]:
    """Aggregate the rows over seeds.

    Returns:
        ``cells``: per (agent, filter, scenario): ``episodes``, mean and std of
        ``reward``, ``cost``, ``rmse_vT``, ``rmse_ref``, ``mean_abs_jerk``,
        ``interventions``, ``intervention_rate``, ``mean_correction``,
        ``infeasible_steps``, ``fallback_steps``, ``relaxed_steps``; ``collisions``
        (episodes), ``violating_episodes``, worst ``min_gap`` and ``min_ttc``,
        ``mean_solve_time_us``; ``collisions``: per filter and scenario, the collided
        episodes of all agents; ``filters``: per filter label, its ``preset``, display
        ``label``, ``options`` and declared ``lead_decel`` [m/s^2]; ``scenarios``: per
        scenario, ``within_capability``; ``checks``: the claims the README relies on:
        ``within_declaration``, per filter with a guard, its collided and below-a0
        episodes on the scenarios within its declared lead (``safe``: none).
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
    filters = {
        f: {
            "preset": spec.preset,
            "label": config.filter_label(f),
            "options": spec.option_dict(),
            "lead_decel": config.lead_decel_of(f),
        }
        for f, spec in config.filters.items()
    }
    return {
        "cells": cells,
        "collisions": collisions,
        "filters": filters,
        "scenarios": {
            s: {"within_capability": capable[s], **spec.to_dict()}
            for s, spec in config.scenarios.items()
        },
        "checks": {"within_declaration": _declared_checks(config, cells)},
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
    "infeasible = fallback",
    "relaxed",
    "solve [us]",
)
"""Columns of a scenario's table in ``summary.md``."""

_SCENARIO_NOTES = (
    "`reward`: the env's return per episode (higher is better), mean ± std over seeds",
    "`cost`: mean ± std over seeds; " + COST_NOTE,
    "`collisions`: episodes that ended in a collision (some z <= 0) / episodes",
    "`min gap [m]`: the smallest gap z of any step, worst (smallest) over the seeds",
    "`min TTC [s]`: the smallest time to collision z / (v - v_lead) over the closing "
    "steps, worst over the seeds (0: a seed collided; inf: the ego never closed in)",
    "`RMSE vT [m/s]`, `RMSE ref [m/s]`: speed error to vT and to min(vT, v_lead), "
    "mean ± std over seeds",
    "`mean abs jerk [m/s^3]`: each episode's mean abs(jerk), mean ± std over seeds",
    "`interventions`: steps where the filter changed the action, mean ± std over seeds",
    "`infeasible = fallback`: steps whose QP had no feasible point, on which (and only "
    "on which) the filter applied its max-braking fallback, mean ± std over seeds: "
    "`infeasible_steps` = `fallback_steps` in episodes.csv by construction (the analytic "
    "solver applies the fallback exactly where the QP is infeasible; a numeric backend's "
    "answer is checked against the exact one, and a failed answer is replaced by the "
    "exact one, the fallback only where the QP is infeasible); a cell where they differed "
    "would show both, as `infeasible / fallback`",
    "`relaxed`: steps where the filter relaxed its barrier row (soft NCBF row below the "
    "sampled guard), mean ± std over seeds",
    "`solve [us]`: mean wall time of the filter per step (not deterministic; `-`: no filter)",
)
"""One line per column of a scenario's table, written under it."""


def _notes(notes: Sequence[str]) -> list[str]:
    """The column notes under a table: a blank line (it ends the table), one bullet each."""
    return ["", *(f"- {n}" for n in notes)]


def _filter_column_note() -> str:
    return (
        "`filter`: the filter's preset label (`(lead ... m/s^2)`: it declares that lead "
        "instead of the grid's lead_decel)"
    )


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
        "(Safety-Gymnasium convention). Mean ± std over seeds. Every filter declares the "
        f"lead braking at most at lead_decel = {config.declared_lead_decel:g} m/s^2 "
        "unless its name says otherwise (only a guard depends on it).",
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
            _row(
                [
                    config.filter_label(f),
                    *[f"{per[s][count]}/{per[s]['episodes']}" for s in scen],
                ]
            )
        )
    return lines


def _collisions_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Collided episodes (``z <= 0``) per filter and scenario, and what ``(*)`` means."""
    return [
        "## Collisions (episodes with z <= 0, all agents)",
        "",
        *_filter_scenario_table(config, summary, "collided"),
        *_notes(
            [
                _filter_column_note(),
                "one column per scenario: the episodes that ended in a collision "
                "(some z <= 0: the episode ends there) / the episodes run, all agents and "
                "seeds",
            ]
        ),
        "",
        "(*) the lead brakes harder than the ego can (beyond capability): no filter can "
        "promise z >= a0 from every state; a guard that declares such a lead (lead_decel) "
        "promises it from the states of its declared safe set.",
    ]


def _below_a0_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Episodes with cost > 0 (gap below ``a0`` on some step) per filter and scenario."""
    return [
        "## Episodes below a0 (episodes with cost > 0, all agents)",
        "",
        *_filter_scenario_table(config, summary, "violating"),
        *_notes(
            [
                _filter_column_note(),
                "one column per scenario: the episodes with cost > 0 (some step ended with "
                "z < a0) / the episodes run, all agents and seeds; (*) as above",
            ]
        ),
    ]


def _reward_cost_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Mean reward / cost per agent and filter over the scenarios within capability
    (:func:`reward_cost_groups`), and the collided episodes (no lines if no scenario is
    within capability)."""
    groups = [g for g in reward_cost_groups(config, summary) if g["name"] == "within capability"]
    if not groups:
        return []
    (group,) = groups
    by_af = {(p["agent"], p["filter"]): p for p in group["points"]}
    lines = [
        "## Reward / cost per agent and filter",
        "",
        f"Mean over the scenarios within capability ({', '.join(group['scenarios'])}) and "
        "their seeds; collided episodes in brackets.",
        "",
        _row(["agent", *[config.filter_label(f) for f in config.filters]]),
        _rule(len(config.filters) + 1),
    ]
    for a in config.agents:
        vals = []
        for f in config.filters:
            p = by_af.get((a, f))
            if p is None:
                vals.append("-")
                continue
            text = f"{p['reward']:.1f} / {p['cost']:.1f}"
            vals.append(text + (f" ({p['collided']}/{p['episodes']})" if p["collided"] else ""))
        lines.append(_row([a, *vals]))
    lines += _notes(
        [
            "`agent`: the policy that asks for the action (label of the config)",
            "one column per filter: `reward / cost (collided/episodes)`: the mean return "
            f"per episode (at most {config.max_steps}) / the mean cost (steps that ended "
            "with z < a0) over these scenarios and seeds; in brackets, when there are any, "
            "the episodes that ended in a collision",
            COST_NOTE[0].upper() + COST_NOTE[1:] + ".",
        ]
    )
    return lines


def _declared_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Per filter with a guard: the scenarios within its declared lead and its collided and
    below-a0 episodes there (all agents); no lines without such a filter."""
    checks = summary["checks"]["within_declaration"]
    if not checks:
        return []
    lines = [
        "## Filters with a guard, on the scenarios within their declared lead",
        "",
        "Episodes (all agents) whose lead brakes at most at the lead_decel the filter declares.",
        "",
        _row(["filter", "lead_decel [m/s^2]", "scenarios", "collided", "below a0", "safe"]),
        _rule(6),
    ]
    for c in checks.values():
        n = c["episodes"]
        lines.append(
            _row(
                [
                    c["filter"],
                    f"{c['lead_decel']:.3g}",
                    ", ".join(c["scenarios"]) or "-",
                    f"{c['collided']}/{n}",
                    f"{c['violating']}/{n}",
                    "yes" if c["safe"] else "NO",
                ]
            )
        )
    lines += _notes(
        [
            "`filter`: a filter with a braking guard; `lead_decel [m/s^2]`: the hardest "
            "lead braking it declares",
            "`scenarios`: the scenarios whose lead brakes at most that hard",
            "`collided`, `below a0`: its episodes there (all agents and seeds) that ended "
            "in a collision / that had cost > 0, out of the episodes run",
            "`safe`: yes when both are 0 (what the guard promises within its declaration)",
        ]
    )
    return lines


def _jerk_section(config: BenchmarkConfig, summary: Mapping[str, Any]) -> list[str]:
    """Mean ``|jerk|`` [m/s^3] per filter and agent in :data:`JERK_SCENARIO` (mean over seeds);
    no lines if that scenario is not in the grid."""
    if JERK_SCENARIO not in config.scenarios:
        return []
    by = {(c["agent"], c["filter"]): c for c in summary["cells"] if c["scenario"] == JERK_SCENARIO}
    lines = [
        f"## Mean abs jerk behind the braking lead (scenario `{JERK_SCENARIO}`)",
        "",
        "Mean over seeds of each episode's mean abs(jerk) [m/s^3].",
        "",
        _row(["filter", *config.agents]),
        _rule(len(config.agents) + 1),
    ]
    for f in config.filters:
        vals = [
            "-" if (a, f) not in by else _fmt(by[(a, f)]["mean_abs_jerk"], digits=2)
            for a in config.agents
        ]
        lines.append(_row([config.filter_label(f), *vals]))
    lines += _notes(
        [
            _filter_column_note(),
            "one column per agent: the mean over seeds of each episode's mean abs(jerk) "
            "[m/s^3], jerk = change of the acceleration per step / dt",
        ]
    )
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
            unfiltered = config.filters[f].preset == "none"
            solve = "-" if unfiltered else f"{c['mean_solve_time_us']:.0f}"
            vals = [
                a,
                config.filter_label(f),
                _fmt(c["reward"], c["reward_std"]),
                _fmt(c["cost"], c["cost_std"]),
                f"{c['collisions']}/{c['episodes']}",
                _fmt(c["min_gap"], digits=2),
                _fmt(c["min_ttc"], digits=2),
                _fmt(c["rmse_vT"], c["rmse_vT_std"], 2),
                _fmt(c["rmse_ref"], c["rmse_ref_std"], 2),
                _fmt(c["mean_abs_jerk"], c["mean_abs_jerk_std"], 2),
                _fmt(c["interventions"], c["interventions_std"]),
                _infeasible_text(c),
                _fmt(c["relaxed_steps"], c["relaxed_steps_std"]),
                solve,
            ]
            lines.append(_row(vals))
    agent_note = "`agent`: the policy that asks for the action (label of the config)"
    return lines + _notes([agent_note, _filter_column_note(), *_SCENARIO_NOTES])


def _infeasible_text(cell: Mapping[str, Any]) -> str:
    """The merged ``infeasible = fallback`` entry: one number, or both if they differ."""
    text = _fmt(cell["infeasible_steps"], cell["infeasible_steps_std"])
    same = (cell["infeasible_steps"], cell["infeasible_steps_std"]) == (
        cell["fallback_steps"],
        cell["fallback_steps_std"],
    )
    return text if same else f"{text} / {_fmt(cell['fallback_steps'], cell['fallback_steps_std'])}"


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
        _declared_section(config, summary),
        _jerk_section(config, summary),
        *[_scenario_section(config, summary, s) for s in config.scenarios],
    ]
    return "\n\n".join("\n".join(lines) for lines in sections if lines) + "\n"
