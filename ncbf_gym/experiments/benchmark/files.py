"""The benchmark's output directory: the CSVs, ``summary.md/json``, the plots and the config.

:func:`write_report` writes every file of a finished grid; :func:`write_csv` writes rows
with floats at 12 significant digits, so the deterministic ``episodes.csv`` is the same
byte for byte wherever the grid ran.
"""

from __future__ import annotations

import copy
import csv
import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from ncbf_gym import __version__
from ncbf_gym.experiments.benchmark.config import BenchmarkConfig, Cell
from ncbf_gym.experiments.benchmark.plots import plot_safety_performance, plot_traces
from ncbf_gym.experiments.benchmark.report import summarize, summary_markdown
from ncbf_gym.experiments.benchmark.run import EPISODE_COLUMNS, TIMING_COLUMNS, CellResult

__all__ = ["write_csv", "write_report"]

logger = logging.getLogger(__name__)


def _csv_value(x: Any) -> str:
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, float):
        return repr(x) if not math.isfinite(x) else f"{x:.12g}"
    return str(x)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write rows (dicts) with ``columns``; floats with 12 significant digits."""
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([_csv_value(r[c]) for c in columns])
    return path


def write_report(
    config: BenchmarkConfig,
    results: Sequence[tuple[Cell, int, CellResult]],
    out: str | Path,
    *,
    seconds: float | None = None,
    plots: bool = True,
    failures: Sequence[Any] = (),
    backend: Mapping[str, Any] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, Path]]:
    """Write ``episodes.csv``, ``timing.csv``, ``summary.md/json``, plots and the config.

    Args:
        config: The grid.
        results: ``(cell, seed, result)`` per task that ran, in grid order.
        out: Output directory (created if missing).
        seconds: Wall time of the grid [s], for the report.
        plots: Also write the PNG plots.
        failures: Tasks that failed on every attempt
            (:class:`~ncbf_gym.experiments.distributed.TaskFailure`).
        backend: How the grid ran
            (:attr:`~ncbf_gym.experiments.benchmark.run.GridRun.backend`).

    Returns:
        ``(rows, summary, paths)``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [row for _, _, r in results for row in r.rows]
    timings = [t for _, _, r in results for t in r.timings]
    summary = summarize(config, rows, timings)
    summary["seconds"] = seconds
    summary["backend"] = dict(backend) if backend is not None else None
    summary["failures"] = [f.to_dict() for f in failures]
    summary["ncbf_gym_version"] = __version__
    paths = {
        "episodes": write_csv(out / "episodes.csv", EPISODE_COLUMNS, rows),
        "timing": write_csv(out / "timing.csv", TIMING_COLUMNS, timings),
    }
    paths["summary_md"] = out / "summary.md"
    paths["summary_md"].write_text(summary_markdown(config, summary, seconds))
    paths["summary_json"] = out / "summary.json"
    paths["summary_json"].write_text(json.dumps(summary, indent=2) + "\n")
    paths["config"] = out / "config.yaml"
    resolved = {"benchmark": config.to_dict(), "params": config.acc_params.to_dict()}
    paths["config"].write_text(yaml.safe_dump(copy.deepcopy(resolved), sort_keys=False))
    if plots:
        for s in config.scenarios:
            paths[f"traces_{s}"] = plot_traces(config, results, s, out / f"traces_{s}.png")
        paths["safety_performance"] = plot_safety_performance(
            config, summary, out / "safety_performance.png"
        )
    for name, path in paths.items():
        logger.debug("wrote %s: %s", name, path)
    return rows, summary, paths
