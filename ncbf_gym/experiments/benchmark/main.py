"""``ncbf-gym benchmark``'s work: run the grid on a backend, then write its report.

:func:`run_benchmark` is :func:`~ncbf_gym.experiments.benchmark.run.run_grid` followed by
:func:`~ncbf_gym.experiments.benchmark.files.write_report`; it returns a
:class:`BenchmarkResult`, whose :meth:`~BenchmarkResult.headline` the CLI prints.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

from ncbf_gym.experiments.benchmark.config import BenchmarkConfig
from ncbf_gym.experiments.benchmark.files import write_report
from ncbf_gym.experiments.benchmark.run import run_grid

__all__ = ["BenchmarkResult", "run_benchmark"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass
class BenchmarkResult:
    """What :func:`run_benchmark` produced.

    Attributes:
        config: The grid that ran.
        rows: Rows of ``episodes.csv``, in grid order.
        summary: The contents of ``summary.json``.
        paths: Name -> path of every file written.
        seconds: Wall time of the grid [s].
        cells: Number of cells.
        failures: Tasks that failed on every attempt (Ray backend), as
            :class:`ncbf_gym.experiments.distributed.TaskFailure`; their rows are missing.
    """

    config: BenchmarkConfig
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    paths: dict[str, Path]
    seconds: float
    cells: int
    failures: list[Any] = dataclasses.field(default_factory=list)

    def headline(self) -> list[str]:
        """A few lines for the terminal: failed tasks, collisions per filter, and per filter
        with a guard its collisions and episodes below a0 within its declared lead."""
        out = []
        if self.failures:
            out.append(
                f"FAILED: {len(self.failures)} episode(s) failed on every attempt "
                "(listed in summary.md / summary.json; their rows are missing):"
            )
            out += [f"  {f.describe()}" for f in self.failures]
        width = max(len(self.config.filter_label(f)) for f in self.config.filters)
        for f in self.config.filters:
            per = self.summary["collisions"][f]
            col = sum(v["collided"] for v in per.values())
            eps = sum(v["episodes"] for v in per.values())
            out.append(f"{self.config.filter_label(f):>{width}}: {col}/{eps} episodes collided")
        for c in self.summary["checks"]["within_declaration"].values():
            n = c["episodes"]
            verdict = "safe" if c["safe"] else f"NOT SAFE {c['failing_cells']}"
            out.append(
                f"{c['filter']}: {c['collided']}/{n} collided, {c['violating']}/{n} below a0 "
                f"within its declared lead ({c['lead_decel']:.3g} m/s^2: "
                f"{', '.join(c['scenarios']) or 'no scenario'}): {verdict}"
            )
        return out


def run_benchmark(
    config: BenchmarkConfig,
    out: str | Path,
    *,
    progress: bool | None = None,
    plots: bool = True,
    backend: str = "local",
    address: str | None = None,
    max_retries: int | None = None,
) -> BenchmarkResult:
    """Run the grid of ``config`` and write the report into ``out``.

    Args:
        config: A validated :class:`BenchmarkConfig`.
        out: Output directory (created if missing).
        progress: Show a tqdm bar over the episodes (``None``: only on a TTY).
        plots: Also write the PNG plots.
        backend: ``"local"`` or ``"ray"`` (see :func:`run_grid`).
        address: Ray cluster address (``None``: a local Ray instance).
        max_retries: Ray only: retries of a failed task.

    Raises:
        ConfigError: A bad backend or address, or Ray asked for but not installed.
    """
    n_tasks = len(config.tasks())
    logger.info(
        "benchmark: %d cells x %d seeds = %d episodes, backend %s%s",
        len(config.cells()),
        len(config.seeds),
        n_tasks,
        backend,
        f" ({config.workers} worker(s))" if address is None else f" at {address}",
    )
    t0 = time.perf_counter()
    run = run_grid(
        config, progress=progress, backend=backend, address=address, max_retries=max_retries
    )
    seconds = time.perf_counter() - t0
    rows, summary, paths = write_report(
        config,
        run.results,
        out,
        seconds=seconds,
        plots=plots,
        failures=run.failures,
        backend=run.backend,
    )
    return BenchmarkResult(
        config, rows, summary, paths, seconds, len(config.cells()), list(run.failures)
    )
