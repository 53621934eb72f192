"""Running the benchmark grid: one episode per ``(cell, seed)``, locally or on Ray.

:func:`run_cell` is a pure function of ``(cell, seed)``: its rows of ``episodes.csv``
(:data:`EPISODE_COLUMNS`) depend on nothing else; its wall times go to ``timing.csv``
(:data:`TIMING_COLUMNS`). :func:`run_grid` runs every task of a
:class:`~ncbf_gym.experiments.benchmark.config.BenchmarkConfig` in this process, in local
worker processes or as Ray tasks, and returns the results in grid order.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from ncbf_gym.experiments.benchmark.config import BenchmarkConfig, Cell
from ncbf_gym.experiments.distributed import DEFAULT_MAX_RETRIES, check_backend, run_tasks
from ncbf_gym.experiments.metrics import METRICS, Trajectory, episode_metrics
from ncbf_gym.filter import record
from ncbf_gym.filter.presets import FILTERS
from ncbf_gym.params import ACCParams
from ncbf_gym.registration import ACC_ID
from ncbf_gym.wrappers import wrap_filter

__all__ = [
    "KEY_COLUMNS",
    "EPISODE_COLUMNS",
    "TIMING_COLUMNS",
    "CellResult",
    "GridRun",
    "run_cell",
    "run_grid",
    "default_workers",
]

KEY_COLUMNS = ("agent", "filter", "scenario", "seed")
"""Columns that identify a row."""
EPISODE_COLUMNS = (*KEY_COLUMNS, "v0", "steps", *METRICS)
"""Columns of ``episodes.csv`` (deterministic)."""
TIMING_COLUMNS = (*KEY_COLUMNS, "mean_solve_time_us", "max_solve_time_us", "wall_time_s")
"""Columns of ``timing.csv`` (wall times, not deterministic)."""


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
    preset = cell.filter_spec.preset
    env = wrap_filter(env, preset, time_solver=True, **cell.filter_spec.option_dict())
    filtered = FILTERS[preset] is not None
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
                record.read(info, record.RELAXED),
                float(reward),
                info["cost"],
                record.read(info, record.SOLVE_TIME),
            )
        else:
            rec = (
                info["u"],
                info["u"],
                False,
                True,
                False,
                False,
                float(reward),
                info["cost"],
                0.0,
            )
        steps.append(rec)
        done = terminated or truncated
    env.close()
    s = np.asarray(states, dtype=np.float64)
    cols = list(zip(*steps, strict=True)) if steps else [()] * 9
    traj = Trajectory(
        v=s[:, 0],
        z=s[:, 1],
        v_lead=s[:, 2],
        u=cols[0],
        u_nominal=cols[1],
        intervened=cols[2],
        feasible=cols[3],
        fallback=cols[4],
        relaxed=cols[5],
        reward=cols[6],
        cost=cols[7],
        solve_time=cols[8],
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


_QUIET = (signal.SIGINT, signal.SIGTERM)


_CHUNK = 4
"""Tasks per submission to a local worker."""


def _quiet_worker() -> None:
    """A local worker ignores SIGINT and SIGTERM: Ctrl-C reaches the whole process group,
    and the parent, which handles it, stops its workers (:func:`_stop_workers`); so no
    worker prints a traceback. It starts with both blocked (:func:`_signals_blocked`)."""
    for s in _QUIET:
        signal.signal(s, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _QUIET)


@contextlib.contextmanager
def _signals_blocked():
    """Block SIGINT and SIGTERM while the pool starts its workers: they inherit the mask,
    so they cannot be stopped while they import (before :func:`_quiet_worker`); here a
    signal that came meanwhile is delivered when the block ends."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _QUIET)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _run_tasks(tasks: list) -> list[CellResult]:
    """:func:`_run_task` of each of ``tasks`` (one chunk of a local worker's work)."""
    return [_run_task(task) for task in tasks]


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the worker processes of ``pool``, reap them, and shut the pool down.

    The pool is shut down once its manager thread has seen the killed workers and marked
    the pool broken (it sets the pending tasks' futures to failed, and closes the reading
    end of the task pipe first). A shutdown that raced it could wait forever on the
    feeder thread, blocked writing a task into the pipe of a killed worker."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for p in processes:
        if p.is_alive():
            p.kill()
    for p in processes:
        p.join(timeout=5.0)
    deadline = time.monotonic() + 5.0
    while processes and not getattr(pool, "_broken", True) and time.monotonic() < deadline:
        time.sleep(0.01)
    pool.shutdown(wait=True)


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
    check_backend(backend, address)
    tasks = config.tasks()
    if backend == "ray":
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
            ctx = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(config.workers, mp_context=ctx, initializer=_quiet_worker)
            chunks = [tasks[i : i + _CHUNK] for i in range(0, len(tasks), _CHUNK)]
            try:
                with _signals_blocked():  # the workers start with it
                    futures = [pool.submit(_run_tasks, chunk) for chunk in chunks]
                # Not pool.map: its iterator cancels the pending futures when interrupted,
                # and the pool's manager then fails on them (InvalidStateError).
                for future in futures:
                    for res in future.result():
                        out.append(res)
                        bar.update(1)
            except BaseException:  # Ctrl-C, SIGTERM, a failed task: stop the workers now
                _stop_workers(pool)
                raise
            pool.shutdown()
    finally:
        bar.close()
    results = [(cell, seed, res) for (cell, seed), res in zip(tasks, out, strict=True)]
    return GridRun(results, [], {"name": "local", "workers": config.workers})


def default_workers() -> int:
    """``os.cpu_count()`` capped at 2 (the CI machine's cores)."""
    return max(1, min(2, os.cpu_count() or 1))
