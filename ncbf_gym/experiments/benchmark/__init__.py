"""``ncbf-gym benchmark``: agents x filters x lead scenarios x seeds, and its report.

The grid is a list of *cells* (an agent, a filter preset, a lead scenario, the model
parameters and the episode length: :class:`Cell`), each run once per seed.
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
* ``summary.md``: collisions per filter and scenario (all agents), then per scenario a
  table of every (agent, filter): reward and cost side by side (mean ± std over seeds,
  the Safety-Gymnasium convention), collisions, worst min gap and min TTC, speed RMSE,
  jerk, interventions, infeasible and fallback steps, solve time;
* ``summary.json``: the same numbers, machine-readable, with the ``backend`` and the
  ``failures`` (tasks that failed on every attempt: none with the local backend, which
  stops at the first error);
* ``traces_<scenario>.png`` (gap and speed of the first seed, one column per filter, one
  line per agent) and ``safety_performance.png`` (reward against cost per agent and
  filter);
* ``config.yaml``: the resolved config.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from ncbf_gym import __version__
from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments.config import (
    check_choice,
    check_float,
    check_int,
    check_keys,
    check_str,
    config_path,
    load_yaml,
)
from ncbf_gym.experiments.metrics import METRICS, Trajectory, episode_metrics
from ncbf_gym.experiments.presets import FILTER_LABELS, FILTERS, wrap_filter
from ncbf_gym.filter import record
from ncbf_gym.lead import LEAD_PROFILES, make_lead
from ncbf_gym.params import ACCParams
from ncbf_gym.registration import ACC_ID, MAX_EPISODE_STEPS

__all__ = [
    "KEY_COLUMNS",
    "EPISODE_COLUMNS",
    "TIMING_COLUMNS",
    "AgentSpec",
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
]

logger = logging.getLogger(__name__)

KEY_COLUMNS = ("agent", "filter", "scenario", "seed")
"""Columns that identify a row."""
EPISODE_COLUMNS = (*KEY_COLUMNS, "v0", "steps", *METRICS)
MEAN_STD_METRICS = tuple(
    m for m in METRICS if m not in ("collision", "steps_below_a0", "min_gap", "min_ttc")
)
"""The metrics a cell summarises as mean and std over its episodes (collisions are counted,
``min_gap`` and ``min_ttc`` are the worst episode's)."""
"""Columns of ``episodes.csv`` (deterministic)."""
TIMING_COLUMNS = (*KEY_COLUMNS, "mean_solve_time_us", "max_solve_time_us", "wall_time_s")
"""Columns of ``timing.csv`` (wall times, not deterministic)."""

_CONFIG_KEYS = (
    "agents",
    "filters",
    "scenarios",
    "seeds",
    "max_steps",
    "workers",
    "params",
    "quick",
)
_QUICK_KEYS = ("agents", "filters", "scenarios", "seeds", "max_steps")
_SCENARIO_KEYS = ("lead", "v0", "z0")


# ---------------------------------------------------------------------- config
@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """An agent of the grid: :func:`ncbf_gym.agents.make_agent` ``name`` and its options."""

    name: str
    options: tuple[tuple[str, Any], ...] = ()

    def build(self, params: ACCParams):
        """A fresh agent for ``params``."""
        from ncbf_gym.agents import make_agent

        return make_agent(self.name, params=params, **dict(self.options))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **dict(self.options)}


@dataclasses.dataclass(frozen=True)
class ScenarioSpec:
    """A lead scenario: a lead profile (name or ``{name, **overrides}``) and the start.

    Attributes:
        lead: A built-in lead name or a mapping ``{"name": ..., **overrides}`` as JSON text
            (kept hashable).
        v0: Initial speed [m/s]; ``None`` draws ``U[0, 30]`` from the seed.
        z0: Initial gap [m]; ``None`` is ``params.z0`` (100 m).
    """

    lead: str
    v0: float | None = None
    z0: float | None = None

    def lead_spec(self) -> Any:
        return json.loads(self.lead) if self.lead.startswith("{") else self.lead

    def to_dict(self) -> dict[str, Any]:
        return {"lead": self.lead_spec(), "v0": self.v0, "z0": self.z0}


def _agent_spec(label: str, value: Any, params: ACCParams) -> AgentSpec:
    from ncbf_gym.agents import AGENTS, agent_options

    where = f"agents.{label}"
    if not isinstance(value, Mapping) or "name" not in value:
        raise ConfigError(f"{where}={value!r} is invalid: expected a mapping with a 'name' key")
    name = check_choice(f"agent ({where}.name)", value["name"], AGENTS)
    options = {k: v for k, v in value.items() if k != "name"}
    valid = agent_options(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ConfigError(
            f"unknown option(s) {unknown} of agent {name!r} in {where}; valid ones are {valid}"
        )
    if name == "ppo":
        import importlib.util

        from ncbf_gym.agents.ppo import SHIPPED_MODELS

        if importlib.util.find_spec("stable_baselines3") is None:
            raise ConfigError(
                f"agent {label!r} is a PPO policy, which needs stable-baselines3 and torch: "
                'pip install "ncbf-gym[rl]" (or leave the PPO agents out of the config)'
            )

        model = check_str(f"{where}.model", options.get("model", "ppo_ncbf"))
        if model not in SHIPPED_MODELS and not Path(model).is_file():
            raise ConfigError(
                f"PPO model {model!r} in {where}.model not found: expected a shipped model "
                f"{list(SHIPPED_MODELS)} or the path of a .zip"
            )
    spec = AgentSpec(name, tuple(sorted(options.items())))
    if name != "ppo":  # option values fail here, before any work (a PPO agent loads a model)
        try:
            spec.build(params)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc
    return spec


def _scenario_spec(label: str, value: Any, params: ACCParams) -> ScenarioSpec:
    where = f"scenarios.{label}"
    d = check_keys(where, value, _SCENARIO_KEYS, ("lead",))
    lead = d["lead"]
    if isinstance(lead, str):
        check_choice(f"lead profile ({where}.lead)", lead, LEAD_PROFILES)
        text = lead
    elif isinstance(lead, Mapping):
        text = json.dumps(dict(lead), sort_keys=True)
    else:
        raise ConfigError(
            f"{where}.lead={lead!r} is invalid: expected a lead name {list(LEAD_PROFILES)} "
            "or a mapping {name: ..., **overrides}"
        )
    make_lead(lead, params)  # unknown lead names and parameters fail here, before any work
    v0 = None if d.get("v0") is None else check_float(f"{where}.v0", d["v0"], 0.0, 100.0)
    z0 = (
        None
        if d.get("z0") is None
        else check_float(f"{where}.z0", d["z0"], 0.0, 1000.0, lo_open=True)  # z <= 0: a crash
    )
    return ScenarioSpec(text, v0, z0)


def _seeds(where: str, value: Any) -> tuple[int, ...]:
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"{where}=[] is invalid: expected one or more seeds")
        seeds = tuple(check_int(f"{where}[]", s, 0) for s in value)
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"{where}={value!r} is invalid: seeds must be distinct")
        return seeds
    return tuple(range(check_int(where, value, 1, 10_000)))


def _names(where: str, value: Any, valid: Sequence[str]) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{where}={value!r} is invalid: expected a non-empty list of names")
    out = tuple(check_choice(where.rstrip("s").split(".")[-1], x, valid) for x in value)
    if len(set(out)) != len(out):
        raise ConfigError(f"{where}={list(value)!r} is invalid: names must be distinct")
    return out


@dataclasses.dataclass(frozen=True)
class BenchmarkConfig:
    """A validated benchmark grid.

    Attributes:
        agents: Agent label -> :class:`AgentSpec`, in grid order.
        filters: Filter presets (:data:`ncbf_gym.experiments.presets.FILTERS` names).
        scenarios: Scenario label -> :class:`ScenarioSpec`.
        seeds: Seeds; each is one episode per cell.
        max_steps: Episode length [steps] (300 = 30 s).
        workers: Local worker processes (1: run in this process).
        params: ``ACCParams`` overrides (a dict).
        quick: The reduced grid of ``--quick`` (``agents``, ``filters``, ``scenarios``,
            ``seeds``, ``max_steps``), or ``None``.
    """

    agents: dict[str, AgentSpec]
    filters: tuple[str, ...]
    scenarios: dict[str, ScenarioSpec]
    seeds: tuple[int, ...]
    max_steps: int = MAX_EPISODE_STEPS
    workers: int = 1
    params: dict[str, Any] = dataclasses.field(default_factory=dict)
    quick: dict[str, Any] | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "benchmark config"):
        """Validate a config mapping (the contents of ``benchmark.yaml``)."""
        d = check_keys(where, data, _CONFIG_KEYS, ("agents", "filters", "scenarios", "seeds"))
        params_d = check_keys("params", d.get("params") or {}, ACCParams.__dataclass_fields__)
        params = ACCParams.coerce(params_d)
        agents_d = d["agents"]
        if not isinstance(agents_d, Mapping) or not agents_d:
            raise ConfigError(
                f"agents={agents_d!r} is invalid: expected a mapping label -> {{name: ...}}"
            )
        agents = {str(k): _agent_spec(str(k), v, params) for k, v in agents_d.items()}
        filters = _names("filters", d["filters"], tuple(FILTERS))
        scen_d = d["scenarios"]
        if not isinstance(scen_d, Mapping) or not scen_d:
            raise ConfigError(
                f"scenarios={scen_d!r} is invalid: expected a mapping label -> {{lead: ...}}"
            )
        scenarios = {str(k): _scenario_spec(str(k), v, params) for k, v in scen_d.items()}
        seeds = _seeds("seeds", d["seeds"])
        max_steps = check_int("max_steps", d.get("max_steps", MAX_EPISODE_STEPS), 1, 100_000)
        workers = check_int("workers", d.get("workers", 1), 1, 256)
        quick = None
        if d.get("quick") is not None:
            q = check_keys("quick", d["quick"], _QUICK_KEYS)
            quick = {}
            if "agents" in q:
                quick["agents"] = _names("quick.agents", q["agents"], tuple(agents))
            if "filters" in q:
                quick["filters"] = _names("quick.filters", q["filters"], filters)
            if "scenarios" in q:
                quick["scenarios"] = _names("quick.scenarios", q["scenarios"], tuple(scenarios))
            if "seeds" in q:
                quick["seeds"] = _seeds("quick.seeds", q["seeds"])
            if "max_steps" in q:
                quick["max_steps"] = check_int("quick.max_steps", q["max_steps"], 1, 100_000)
        return cls(agents, filters, scenarios, seeds, max_steps, workers, params_d, quick)

    @property
    def acc_params(self) -> ACCParams:
        return ACCParams.coerce(self.params)

    def quick_grid(self) -> BenchmarkConfig:
        """The reduced grid of the ``quick`` block (the full grid if there is none)."""
        q = self.quick or {}
        return self.select(
            agents=q.get("agents"),
            filters=q.get("filters"),
            scenarios=q.get("scenarios"),
        ).replace(seeds=q.get("seeds", self.seeds), max_steps=q.get("max_steps", self.max_steps))

    def select(
        self,
        agents: Sequence[str] | None = None,
        filters: Sequence[str] | None = None,
        scenarios: Sequence[str] | None = None,
        seeds: int | None = None,
    ) -> BenchmarkConfig:
        """A sub-grid: only the named agents, filters, scenarios; seeds ``0 .. seeds-1``.

        Raises:
            ConfigError: A name that is not in this grid (the message lists the valid ones).
        """
        changes: dict[str, Any] = {}
        if agents is not None:
            names = _names("agents", list(agents), tuple(self.agents))
            changes["agents"] = {k: self.agents[k] for k in names}
        if filters is not None:
            changes["filters"] = _names("filters", list(filters), self.filters)
        if scenarios is not None:
            names = _names("scenarios", list(scenarios), tuple(self.scenarios))
            changes["scenarios"] = {k: self.scenarios[k] for k in names}
        if seeds is not None:
            changes["seeds"] = _seeds("seeds", seeds)
        return self.replace(**changes)

    def replace(self, **changes: Any) -> BenchmarkConfig:
        """A copy with some fields changed."""
        if "workers" in changes:
            check_int("workers", changes["workers"], 1, 256)
        return dataclasses.replace(self, **changes)

    def cells(self) -> list[Cell]:
        """Every cell in grid order: agents, then filters, then scenarios."""
        params = tuple(sorted(self.params.items()))
        return [
            Cell(a, spec, f, s, self.scenarios[s], params, self.max_steps)
            for a, spec in self.agents.items()
            for f in self.filters
            for s in self.scenarios
        ]

    def tasks(self) -> list[tuple[Cell, int]]:
        """Every ``(cell, seed)`` in grid order (seeds innermost)."""
        return [(cell, seed) for cell in self.cells() for seed in self.seeds]

    def to_dict(self) -> dict[str, Any]:
        """The resolved config (YAML-ready)."""
        out: dict[str, Any] = {
            "agents": {k: v.to_dict() for k, v in self.agents.items()},
            "filters": list(self.filters),
            "scenarios": {k: v.to_dict() for k, v in self.scenarios.items()},
            "seeds": list(self.seeds),
            "max_steps": self.max_steps,
            "workers": self.workers,
            "params": dict(self.params),
        }
        if self.quick is not None:
            out["quick"] = {
                k: list(v) if isinstance(v, tuple) else v for k, v in self.quick.items()
            }
        return out


def load_benchmark_config(path: str | Path | None = None, *, quick: bool = False):
    """Load and validate a benchmark config (default: the shipped ``benchmark.yaml``).

    Args:
        path: YAML file.
        quick: Return its reduced ``quick`` grid.

    Raises:
        ConfigError: An unknown key, a wrong type, an out-of-range value or an unknown
            agent, filter or scenario name.
    """
    path = config_path("benchmark.yaml") if path is None else Path(path)
    config = BenchmarkConfig.from_dict(load_yaml(path), where=str(path.name))
    return config.quick_grid() if quick else config


# ---------------------------------------------------------------------- one cell
@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell of the grid; with a seed, it determines an episode completely.

    Attributes:
        agent: Agent label.
        agent_spec: How to build the agent.
        filter: Filter preset name.
        scenario: Scenario label.
        scenario_spec: Lead profile and start.
        params: ``ACCParams`` overrides as sorted ``(name, value)`` pairs.
        max_steps: Episode length [steps].
    """

    agent: str
    agent_spec: AgentSpec
    filter: str
    scenario: str
    scenario_spec: ScenarioSpec
    params: tuple[tuple[str, Any], ...] = ()
    max_steps: int = MAX_EPISODE_STEPS


@dataclasses.dataclass
class CellResult:
    """What :func:`run_cell` returns for one ``(cell, seed)``.

    Attributes:
        rows: Rows of ``episodes.csv`` (dicts in :data:`EPISODE_COLUMNS` order);
            deterministic.
        timings: Rows of ``timing.csv`` (:data:`TIMING_COLUMNS`); wall times.
        traces: Per row: ``t``, ``v``, ``z``, ``v_lead`` lists (``N + 1`` states).
    """

    rows: list[dict[str, Any]]
    timings: list[dict[str, Any]]
    traces: list[dict[str, list[float]]]


def _episode(cell: Cell, seed: int) -> tuple[Trajectory, float]:
    params = ACCParams.coerce(dict(cell.params))
    spec = cell.scenario_spec
    env = gym.make(
        ACC_ID,
        lead=spec.lead_spec(),
        v0=spec.v0,
        z0=spec.z0,
        params=params,
        max_episode_steps=cell.max_steps,
    )
    env = wrap_filter(env, cell.filter, time_solver=True)
    filtered = FILTERS[cell.filter] is not None
    agent = cell.agent_spec.build(params)
    agent.reset(seed)
    obs, _ = env.reset(seed=seed)
    v, z, vl = env.unwrapped.acc_state
    states = [(v, z, vl)]
    steps: list[tuple] = []
    done = False
    while not done:
        action = agent.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        states.append(env.unwrapped.acc_state)
        if filtered:
            rec = (
                info["u"],
                record.read(info, record.U_NOMINAL),
                record.read(info, record.INTERVENED),
                record.read(info, record.FEASIBLE),
                record.read(info, record.FALLBACK),
                float(reward),
                info["cost"],
                record.read(info, record.SOLVE_TIME),
            )
        else:
            rec = (info["u"], info["u"], False, True, False, float(reward), info["cost"], 0.0)
        steps.append(rec)
        done = terminated or truncated
    env.close()
    s = np.asarray(states, dtype=np.float64)
    cols = list(zip(*steps, strict=True)) if steps else [()] * 8
    traj = Trajectory(
        v=s[:, 0],
        z=s[:, 1],
        v_lead=s[:, 2],
        u=cols[0],
        u_nominal=cols[1],
        intervened=cols[2],
        feasible=cols[3],
        fallback=cols[4],
        reward=cols[5],
        cost=cols[6],
        solve_time=cols[7],
    )
    return traj, float(np.max(traj.solve_time)) if traj.steps else 0.0


def run_cell(cell: Cell, seed: int) -> CellResult:
    """Run one episode of ``cell`` with ``seed``: a pure function of its arguments.

    The env is reset with ``seed`` (initial speed, random lead) and so is the agent
    (random actions); nothing else is random.

    Returns:
        A :class:`CellResult` with one row.
    """
    t0 = time.perf_counter()
    traj, max_solve = _episode(cell, seed)
    wall = time.perf_counter() - t0
    m = episode_metrics(traj, dict(cell.params))
    keys = {"agent": cell.agent, "filter": cell.filter, "scenario": cell.scenario, "seed": seed}
    row = {**keys, "v0": float(traj.v[0]), "steps": traj.steps}
    row.update({k: m[k] for k in METRICS})
    timing = {
        **keys,
        "mean_solve_time_us": m["mean_solve_time"] * 1e6,
        "max_solve_time_us": max_solve * 1e6,
        "wall_time_s": wall,
    }
    dt = ACCParams.coerce(dict(cell.params)).dt
    trace = {
        "t": [round(k * dt, 9) for k in range(traj.steps + 1)],
        "v": traj.v.tolist(),
        "z": traj.z.tolist(),
        "v_lead": traj.v_lead.tolist(),
    }
    return CellResult([row], [timing], [trace])


def _run_task(task: tuple[Cell, int]) -> CellResult:
    _init_worker()
    return run_cell(*task)


_WORKER_READY = False


def _init_worker() -> None:
    global _WORKER_READY
    if _WORKER_READY:
        return
    _WORKER_READY = True
    try:  # one torch thread per process: PPO's small MLP is not faster with more
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - without the rl extra
        pass


@dataclasses.dataclass
class GridRun:
    """What :func:`run_grid` returns.

    Attributes:
        results: ``(cell, seed, result)`` per task that ran, in grid order.
        failures: Tasks that failed on every attempt (Ray backend only), as
            :class:`ncbf_gym.experiments.distributed.TaskFailure`.
        backend: How it ran: ``name`` and ``workers`` (local) or ``address``, ``cpus``
            and ``max_retries`` (Ray).
    """

    results: list[tuple[Cell, int, CellResult]]
    failures: list[Any]
    backend: dict[str, Any]


def _task_key(cell: Cell, seed: int) -> dict[str, Any]:
    return {"agent": cell.agent, "filter": cell.filter, "scenario": cell.scenario, "seed": seed}


def run_grid(
    config: BenchmarkConfig,
    *,
    progress: bool | None = None,
    backend: str = "local",
    address: str | None = None,
    max_retries: int | None = None,
) -> GridRun:
    """Run every ``(cell, seed)`` of ``config``; results in grid order.

    Args:
        config: The grid.
        progress: Show a tqdm bar (``None``: only on a TTY).
        backend: ``"local"`` (``config.workers`` processes) or ``"ray"`` (one Ray task per
            ``(cell, seed)``; needs the ``ray`` extra).
        address: Ray only: ``None`` starts a local Ray instance with ``config.workers``
            CPUs; ``"auto"``, ``"HOST:PORT"`` or ``"ray://HOST:PORT"`` joins a cluster.
        max_retries: Ray only: retries of a failed task (default
            :data:`ncbf_gym.experiments.distributed.DEFAULT_MAX_RETRIES`).

    Returns:
        A :class:`GridRun`.

    Raises:
        ConfigError: An unknown backend, an address without ``backend="ray"``, or Ray
            asked for but not installed (the message says what to install).
    """
    from ncbf_gym.experiments.distributed import DEFAULT_MAX_RETRIES, check_backend

    check_backend(backend, address)
    tasks = config.tasks()
    if backend == "ray":
        from ncbf_gym.experiments.distributed import run_tasks

        retries = DEFAULT_MAX_RETRIES if max_retries is None else max_retries
        run = run_tasks(
            _run_task,
            [(task,) for task in tasks],
            keys=[_task_key(cell, seed) for cell, seed in tasks],
            address=address,
            num_cpus=config.workers,
            max_retries=retries,
            progress=progress,
            desc="benchmark",
            unit="episode",
        )
        results = [
            (cell, seed, res)
            for (cell, seed), res in zip(tasks, run.results, strict=True)
            if res is not None
        ]
        info = {"name": "ray", "address": run.address, "cpus": run.cpus, "max_retries": retries}
        return GridRun(results, run.failures, info)

    from tqdm.auto import tqdm

    needs_torch = any(c.agent_spec.name == "ppo" for c in config.cells())
    if needs_torch:
        _init_worker()
    bar = tqdm(
        total=len(tasks),
        unit="episode",
        desc="benchmark",
        disable=None if progress is None else not progress,
    )
    out: list[CellResult] = []
    try:
        if config.workers <= 1:
            for task in tasks:
                out.append(_run_task(task))
                bar.update(1)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(config.workers, mp_context=ctx) as pool:
                for res in pool.map(_run_task, tasks, chunksize=4):
                    out.append(res)
                    bar.update(1)
    finally:
        bar.close()
    results = [(cell, seed, res) for (cell, seed), res in zip(tasks, out, strict=True)]
    return GridRun(results, [], {"name": "local", "workers": config.workers})


# ---------------------------------------------------------------------- report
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


# ---------------------------------------------------------------------- plots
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
    """Gap and speed of the first seed in ``scenario``: one column per filter, a line per agent."""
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
    fig = _figure((3.4 * n, 5.4))
    axes = fig.subplots(2, n, squeeze=False, sharex=True)
    for j, f in enumerate(config.filters):
        ax_z, ax_v = axes[0, j], axes[1, j]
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
        ax_z.set_title(FILTER_LABELS[f])
        ax_z.set_ylim(bottom=-5.0)
        ax_v.set_xlabel("t [s]")
        if j == 0:
            ax_z.set_ylabel("gap z [m] (dotted: a0)")
            ax_v.set_ylabel("speed v [m/s]")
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
    from matplotlib.lines import Line2D

    agent_handles = [
        Line2D([], [], color=cmap(i % 10), marker="o", ls="", label=a)
        for i, a in enumerate(config.agents)
    ]
    filter_handles = [
        Line2D(
            [], [], color="grey", marker=markers[j % len(markers)], ls="", label=FILTER_LABELS[f]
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


# ---------------------------------------------------------------------- run + write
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
        """A few lines for the terminal: failed tasks, collisions per filter, the guard's check."""
        out = []
        if self.failures:
            out.append(
                f"FAILED: {len(self.failures)} episode(s) failed on every attempt "
                "(listed in summary.md / summary.json; their rows are missing):"
            )
            out += [f"  {f.describe()}" for f in self.failures]
        for f in self.config.filters:
            per = self.summary["collisions"][f]
            col = sum(v["collided"] for v in per.values())
            eps = sum(v["episodes"] for v in per.values())
            out.append(f"{FILTER_LABELS[f]:>13}: {col}/{eps} episodes collided")
        check = self.summary["checks"].get("ncbf_guard_collision_free_within_capability")
        if check is not None:
            out.append(
                "NCBF + guard collision-free on every scenario within capability: "
                + (
                    "yes"
                    if check
                    else f"NO {self.summary['checks']['ncbf_guard_collisions_within_capability']}"
                )
            )
        return out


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
        backend: How the grid ran (:attr:`GridRun.backend`).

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
        logger.info("wrote %s: %s", name, path)
    return rows, summary, paths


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


def default_workers() -> int:
    """``os.cpu_count()`` capped at 2 (the CI machine's cores)."""
    return max(1, min(2, os.cpu_count() or 1))
