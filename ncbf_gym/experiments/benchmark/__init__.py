"""``ncbf-gym benchmark``: agents x filters x lead scenarios x seeds, and its report.

The grid is a list of *cells* (an agent, a filter: a preset with its options and the
lead deceleration it declares, a lead scenario, the model parameters and the episode
length: :class:`Cell`), each run once per seed.
:func:`run_cell` is a pure function of ``(cell, seed)``: it builds a fresh env
(``gym.make("ncbf_gym/ACC-v0", lead=..., ...)`` behind the filter preset), a fresh agent,
resets both with ``seed`` and drives one episode of at most ``max_steps`` steps. Its
deterministic result (:attr:`CellResult.rows`, the rows of ``episodes.csv``) depends on
nothing else, so running the cells in another process, in another order or on another
machine (a Ray task) gives the same CSV row for row. Wall times (the filter's solve time,
the episode's wall time) are not deterministic and go to ``timing.csv`` instead.

:func:`run_benchmark` runs the grid on a backend, rows always in grid order:

* ``"local"`` (the default): sequentially or in ``workers`` local processes; Ray is not
  imported;
* ``"ray"``: one Ray task per ``(cell, seed)`` (:mod:`ncbf_gym.experiments.distributed`, the ``ray``
  extra), on a local Ray instance with ``workers`` CPUs or on a cluster (``address``).
  A task that raises or whose worker dies is retried; one that fails every attempt is
  listed under ``failures`` in ``summary.json`` / ``summary.md`` and its row is missing
  from ``episodes.csv``, every other row is there.

It writes into the output directory:

* ``episodes.csv``: one row per (cell, seed), columns :data:`EPISODE_COLUMNS`
  (metrics of :mod:`ncbf_gym.experiments.metrics`);
* ``timing.csv``: the same keys with ``mean_solve_time_us``, ``max_solve_time_us`` and
  ``wall_time_s``;
* ``summary.md``: collisions and episodes below a0 per filter and scenario (all agents),
  reward / cost per agent and filter, each filter with a guard on the scenarios within
  its declared lead, the mean ``|jerk|`` per filter and agent behind the braking lead
  (:data:`JERK_SCENARIO`), then per scenario a table of every (agent, filter): reward and
  cost side by side (mean ± std over seeds, the Safety-Gymnasium convention), collisions,
  worst min gap and min TTC, speed RMSE, jerk, interventions, infeasible steps (= the
  fallback steps: one column), relaxed steps, solve time; under each table one line per
  column says what it means;
* ``summary.json``: the same numbers, machine-readable, with the ``backend`` and the
  ``failures`` (tasks that failed on every attempt: none with the local backend, which
  stops at the first error);
* ``traces_<scenario>.png`` (gap and speed of the first seed, one column per filter, one
  line per agent) and ``safety_performance.png`` (reward against cost per agent and
  filter, a panel for the scenarios within capability, the reward / cost table's numbers,
  and one for those beyond), with ``safety_performance.json``, the points it drew;
* ``config.yaml``: the resolved config.

The modules, each importing only those above it: :mod:`.config` (the grid and its cells),
:mod:`.run` (one episode per task, the backends), :mod:`.report` (the summaries and
``summary.md``), :mod:`.plots` (the pictures), :mod:`.files` (the output directory) and
:mod:`.main` (:func:`run_benchmark`). This package re-exports their public names.
"""

from __future__ import annotations

from ncbf_gym.experiments.benchmark.config import (
    FILTER_OPTIONS,
    AgentSpec,
    BenchmarkConfig,
    Cell,
    FilterSpec,
    ScenarioSpec,
    load_benchmark_config,
)
from ncbf_gym.experiments.benchmark.files import write_csv, write_report
from ncbf_gym.experiments.benchmark.main import BenchmarkResult, run_benchmark
from ncbf_gym.experiments.benchmark.plots import plot_safety_performance, plot_traces
from ncbf_gym.experiments.benchmark.report import (
    JERK_SCENARIO,
    MEAN_STD_METRICS,
    summarize,
    summary_markdown,
    within_capability,
    within_declaration,
)
from ncbf_gym.experiments.benchmark.run import (
    EPISODE_COLUMNS,
    KEY_COLUMNS,
    TIMING_COLUMNS,
    CellResult,
    GridRun,
    default_workers,
    run_cell,
    run_grid,
)

__all__ = [
    "KEY_COLUMNS",
    "EPISODE_COLUMNS",
    "TIMING_COLUMNS",
    "FILTER_OPTIONS",
    "AgentSpec",
    "FilterSpec",
    "ScenarioSpec",
    "Cell",
    "CellResult",
    "GridRun",
    "BenchmarkConfig",
    "BenchmarkResult",
    "load_benchmark_config",
    "run_cell",
    "run_grid",
    "summarize",
    "write_report",
    "run_benchmark",
    "MEAN_STD_METRICS",
    "JERK_SCENARIO",
    "within_capability",
    "within_declaration",
    "summary_markdown",
    "plot_traces",
    "plot_safety_performance",
    "write_csv",
    "default_workers",
]
