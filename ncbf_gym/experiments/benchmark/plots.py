"""The benchmark's pictures: gap and speed traces per scenario, reward against cost.

matplotlib (and :data:`ncbf_gym.experiments.plots.DPI`, whose module imports it) is
imported inside the functions, so importing the benchmark, as every local worker process
and Ray task does, does not load it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ncbf_gym.experiments.benchmark.config import BenchmarkConfig, Cell
from ncbf_gym.experiments.benchmark.run import CellResult

__all__ = ["plot_traces", "plot_safety_performance"]

_TRACE_COLUMNS = 4
"""Filters per row of :func:`plot_traces` (more filters wrap onto further rows)."""


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_traces(
    config: BenchmarkConfig,
    results: Sequence[tuple[Cell, int, CellResult]],
    scenario: str,
    path: str | Path,
) -> Path:
    """Gap and speed of the first seed in ``scenario``: a gap and a speed panel per filter
    (:data:`_TRACE_COLUMNS` filters per row), a line per agent."""
    import matplotlib

    from ncbf_gym.experiments.plots import DPI

    params = config.acc_params
    seed = config.seeds[0]
    traces = {
        (c.agent, c.filter): r.traces[0]
        for c, s, r in results
        if c.scenario == scenario and s == seed
    }
    agents = list(config.agents)
    cmap = matplotlib.colormaps["tab10"]
    n = len(config.filters)
    ncols = min(n, _TRACE_COLUMNS)
    groups = -(-n // ncols)  # rows of filters, each a gap and a speed row of panels
    fig = _figure((3.4 * ncols, 2.7 * 2 * groups))
    axes = fig.subplots(2 * groups, ncols, squeeze=False, sharex=True)
    for j, f in enumerate(config.filters):
        g, col = divmod(j, ncols)
        ax_z, ax_v = axes[2 * g, col], axes[2 * g + 1, col]
        for i, a in enumerate(agents):
            tr = traces.get((a, f))
            if tr is None:
                continue
            ax_z.plot(tr["t"], tr["z"], color=cmap(i % 10), lw=1.2, label=a)
            ax_v.plot(tr["t"], tr["v"], color=cmap(i % 10), lw=1.2)
            if i == 0:
                ax_v.plot(tr["t"], tr["v_lead"], color="k", ls="--", lw=1.0, label="lead")
        ax_z.axhline(params.a0, color="r", lw=0.8, ls=":")
        ax_z.axhline(0.0, color="k", lw=0.6)
        ax_z.set_title(config.filter_label(f), fontsize=9)
        ax_z.set_ylim(bottom=-5.0)
        ax_v.set_xlabel("t [s]")
        ax_v.xaxis.set_tick_params(labelbottom=True)
        if col == 0:
            ax_z.set_ylabel("gap z [m] (dotted: a0)")
            ax_v.set_ylabel("speed v [m/s]")
    for j in range(n, groups * ncols):  # the empty panels of the last row of filters
        g, col = divmod(j, ncols)
        axes[2 * g, col].set_visible(False)
        axes[2 * g + 1, col].set_visible(False)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    h2, l2 = axes[1, 0].get_legend_handles_labels()
    fig.legend(handles + h2, labels + l2, loc="outside right upper", fontsize=8)
    fig.suptitle(f"scenario {scenario!r}, seed {seed}")
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    return path


def plot_safety_performance(
    config: BenchmarkConfig, summary: Mapping[str, Any], path: str | Path
) -> Path:
    """Reward against cost, one point per (agent, filter), averaged over the scenarios."""
    import matplotlib
    from matplotlib.lines import Line2D

    from ncbf_gym.experiments.plots import DPI

    cmap = matplotlib.colormaps["tab10"]
    markers = ["o", "s", "^", "D", "v", "P", "X", "*"]
    fig = _figure((7.5, 5.0))
    ax = fig.subplots()
    for i, a in enumerate(config.agents):
        for j, f in enumerate(config.filters):
            cs = [c for c in summary["cells"] if c["agent"] == a and c["filter"] == f]
            if not cs:
                continue
            cost = float(np.mean([c["cost"] for c in cs]))
            reward = float(np.mean([c["reward"] for c in cs]))
            crashed = sum(c["collisions"] for c in cs) > 0
            ax.scatter(
                cost,
                reward,
                color=cmap(i % 10),
                marker=markers[j % len(markers)],
                s=55,
                facecolors=cmap(i % 10) if not crashed else "none",
                linewidths=1.4,
            )
    agent_handles = [
        Line2D([], [], color=cmap(i % 10), marker="o", ls="", label=a)
        for i, a in enumerate(config.agents)
    ]
    filter_handles = [
        Line2D(
            [],
            [],
            color="grey",
            marker=markers[j % len(markers)],
            ls="",
            label=config.filter_label(f),
        )
        for j, f in enumerate(config.filters)
    ]
    ax.legend(handles=agent_handles + filter_handles, fontsize=8, loc="best")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("cost: steps with z < a0 per episode (mean over scenarios)")
    ax.set_ylabel("reward per episode (mean over scenarios)")
    ax.set_title("safety vs performance (hollow: at least one collision)")
    ax.grid(alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    return path
