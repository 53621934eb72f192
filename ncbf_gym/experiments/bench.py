"""``ncbf-gym bench``: the speed of the filter backends, the environments and PPO.

Every figure is a median over repeats with the min-max range of this process's CPU time
(steadier than wall time when other processes share the machine), except the vector
envs': their kernels run on numba's threads from 4096 envs on, so they are wall time.
The figures that a speed goal compares are measured in turns (filtered, unfiltered,
filtered, ...), and the goal's ratio is the median over the repeats of the ratio of the
two samples taken in the same turn (:func:`paired_ratio`): the speed of a shared machine
drifts between seconds, and a pair of samples sees the same drift. Written as
``bench.json`` and ``bench.md``.

Measured:

* per-call latency of every filter backend (``analytic``, ``proxsuite`` and each installed
  qpsolvers solver), as a whole ``SafetyFilter.certify`` call on one state and as the
  solver alone on the same QP (its rows, computed beforehand by
  ``SafetyFilter.problem``, given to every backend), with its largest error against the
  exact solution and its failure count;
* env-steps/s of the scalar ``ACCEnv``, of ``SafetyFilterWrapper(ACCEnv)`` per backend, of
  Gymnasium's ``SyncVectorEnv`` (unfiltered and filtered) and of ``ACCVectorEnv`` with and
  without ``VectorSafetyFilterWrapper`` at N in {1, 64, 1024, 16384};
* env-steps/s of stable-baselines3 PPO (``MlpPolicy``, CPU) on ``ACC-v0`` and on
  ``ACC-NCBF-v0`` (skipped, and said so, without the ``rl`` extra).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ncbf_gym.actions import scalar_action
from ncbf_gym.envs.acc import ACCEnv
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.errors import EXTRAS, ConfigError, MissingExtraError, SolverUnavailableError
from ncbf_gym.filter import SafetyFilter
from ncbf_gym.filter.backends import make_backend, measured_backend_names, timed_solve
from ncbf_gym.params import ACCParams
from ncbf_gym.registration import ACC_ID, ACC_NCBF_ID
from ncbf_gym.wrappers import SafetyFilterWrapper, VectorSafetyFilterWrapper

__all__ = ["BenchConfig", "run_bench", "write_bench", "paired_ratio", "GOALS"]

logger = logging.getLogger(__name__)

GOALS = {
    "certify_one_state_s": ("<=", 2e-6, "analytic SafetyFilter.certify on one state [s]"),
    "analytic_vs_proxqp": (
        ">=",
        100.0,
        "qpsolvers proxqp per call / analytic per call (the same QP's rows given to both)",
    ),
    "analytic_rel_error_vs_daqp": ("<=", 1e-9, "max abs(u - u_daqp) / max(1 N, abs(u_daqp))"),
    "vector_filter_rate": (
        ">=",
        4e6,
        "ACCVectorEnv + VectorSafetyFilterWrapper, N = 16384 [env-steps/s]",
    ),
    "ppo_filter_ratio": (
        ">=",
        0.97,
        "PPO env-steps/s with the filter / without (SB3VecEnv of ACCVectorEnv, 16 envs)",
    ),
    "ppo_filter_ratio_single_env": (
        ">=",
        0.97,
        "PPO env-steps/s with the filter / without (one gym.make env)",
    ),
    "warm_start_s": ("<=", 2.0, "import + gym.make(ACC-NCBF-v0) + reset + step, warm cache [s]"),
}
"""The speed goals: ``(comparison, bound, meaning)`` by figure name. Ratios whose
baseline is the project's own scalar path (``scalar_filter_overhead``,
``vector_vs_sync``, ``vector_filter_overhead``, ``scalar_solver_overhead``) and the cold
compile time are reported beside them, not goals: a faster scalar path makes those
ratios worse while users gain."""


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """How much work each measurement does.

    Attributes:
        repeats: Repeats of every measurement (median and min-max over them).
        states: States per backend for the latency and error figures.
        env_steps: Steps of each scalar-env measurement.
        vector_sizes: ``num_envs`` of the ``ACCVectorEnv`` measurements.
        vector_env_steps: Env-steps (summed over environments) per vector measurement
            (each sample starts with a reset: 2 M gives 122 steps at 16,384 envs; the first
            steps after a whole-batch reset run slower, 4.0 M against 5.3 M env-steps/s
            for samples of 24 and 122 steps at 16,384 filtered envs in one process, so
            short samples would measure the reset's wake rather than the steady rate).
        sync_envs: ``num_envs`` of the ``SyncVectorEnv`` measurements.
        ppo_timesteps: Timesteps of each PPO model, in iterations of 2048 that the
            models take in turns (each iteration is one sample, after an untimed one; 0:
            no PPO). 48 iterations: one turn's ratio with / without the filter strays by
            about 4 % from their median on this 2-core machine (first to third quartile
            0.946-0.980 in one run), against a filter that costs about 3 % of a PPO
            env-step; the median's 95 % interval of 48 turns runs from about their 35th
            to their 67th percentile.
    """

    repeats: int = 5
    states: int = 400
    env_steps: int = 3000
    vector_sizes: tuple[int, ...] = (1, 64, 1024, 16384)
    vector_env_steps: int = 2_000_000
    sync_envs: int = 64
    ppo_timesteps: int = 98304

    @classmethod
    def quick(cls) -> BenchConfig:
        """A reduced run (well under a minute on 2 cores)."""
        return cls(
            repeats=3,
            states=100,
            env_steps=600,
            vector_env_steps=70_000,
            sync_envs=16,
            ppo_timesteps=4096,
        )

    def __post_init__(self) -> None:
        for name in ("repeats", "states", "env_steps", "vector_env_steps", "sync_envs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"BenchConfig.{name}={value!r} is invalid: expected an int >= 1")
        if not self.vector_sizes or any(int(n) < 1 for n in self.vector_sizes):
            raise ConfigError(
                f"BenchConfig.vector_sizes={self.vector_sizes!r} is invalid: expected ints >= 1"
            )
        if self.ppo_timesteps < 0:
            raise ConfigError(f"BenchConfig.ppo_timesteps={self.ppo_timesteps!r} must be >= 0")


# ---------------------------------------------------------------------- timing
_clock = time.process_time
"""CPU time of this process [s]: on a shared machine far steadier than wall time (numpy's
element-wise work and PPO with one torch thread run on this process's thread)."""
_wall = time.perf_counter
"""Wall time [s], for the vector envs, whose kernels may run on several threads."""


def _stats(samples: list[float]) -> dict[str, float]:
    arr = np.asarray(samples, dtype=np.float64)
    return {"median": float(np.median(arr)), "min": float(arr.min()), "max": float(arr.max())}


def _repeat(fn: Callable[[], float], repeats: int) -> dict[str, float]:
    """``fn`` returns one sample; the median and range over ``repeats`` samples."""
    return _stats([fn() for _ in range(repeats)])


def _rate_of(seconds_per_unit: dict[str, float]) -> dict[str, float]:
    """Units per second of a seconds-per-unit figure (min and max swap)."""
    return {
        "median": 1.0 / seconds_per_unit["median"],
        "min": 1.0 / seconds_per_unit["max"],
        "max": 1.0 / seconds_per_unit["min"],
    }


def _interleaved(measure: dict[str, Callable[[], float]], repeats: int) -> dict[str, list[float]]:
    """``repeats`` samples of each measurement, taken in turns, so that the figures a ratio
    compares see the same state of a shared machine; every other turn runs in the reverse
    order (a, b, b, a, a, b, ...), so that a machine that speeds up or slows down within a
    turn favours neither side."""
    samples: dict[str, list[float]] = {key: [] for key in measure}
    keys = list(measure)
    for turn in range(repeats):
        for key in keys if turn % 2 == 0 else keys[::-1]:
            samples[key].append(measure[key]())
    return samples


_SAMPLE_S = 0.02
"""[s] The shortest sample of a per-call figure: a pass over the bench's states by the
analytic solver takes about 0.1 ms, short enough that a sample of one pass taken right
after another backend's runs cold (a median of 1.32 us per call in one run against 0.54 us
with warm passes in the next)."""


def _per_call_sampler(one_pass: Callable[[], float], calls: int) -> Callable[[], float]:
    """A sampler of seconds per call that repeats ``one_pass`` (seconds per call of one pass
    of ``calls`` calls) until the sample lasts :data:`_SAMPLE_S`, after an untimed pass;
    the number of passes is fixed from one measured pass."""
    one_pass()
    passes = max(1, math.ceil(_SAMPLE_S / max(one_pass() * calls, 1e-9) - 1e-9))

    def sample() -> float:
        one_pass()  # untimed: the caches of the other backends' code and data go
        return sum(one_pass() for _ in range(passes)) / passes

    return sample


def _figure(samples: list[float], **extra: Any) -> dict[str, Any]:
    """Seconds per env-step: median, range, the samples and the rate."""
    step_s = _stats(samples)
    return {"step_s": step_s, "samples_s": samples, **extra, "env_steps_per_s": _rate_of(step_s)}


def _turn_ratios(num: dict[str, Any], den: dict[str, Any]) -> np.ndarray:
    """``num / den`` of the samples taken in the same turn."""
    return np.array(num["samples_s"]) / np.array(den["samples_s"])


def paired_ratio(num: dict[str, Any], den: dict[str, Any]) -> float:
    """Median over repeats of ``num / den`` of the samples taken in the same turn."""
    return float(np.median(_turn_ratios(num, den)))


def paired_quartiles(num: dict[str, Any], den: dict[str, Any]) -> tuple[float, float]:
    """The first and third quartiles of the per-turn ratios of :func:`paired_ratio`: how
    far one turn's ratio strays from their median on this machine."""
    q1, q3 = np.percentile(_turn_ratios(num, den), [25.0, 75.0])
    return float(q1), float(q3)


LEVEL = 0.95
"""Confidence level of :func:`median_interval` in the report and the verdicts."""


def median_interval(samples: Sequence[float], level: float = LEVEL) -> tuple[float, float] | None:
    """The distribution-free confidence interval of the median of ``samples``.

    The order statistics ``x_(j)`` and ``x_(n+1-j)`` (1-based) for the largest ``j`` with
    ``2 P(B <= j - 1) <= 1 - level``, ``B ~ Binomial(n, 1/2)``: whatever the samples'
    distribution, the interval holds the true median with probability at least ``level``
    (the sign test's interval; e.g. ``j = 7`` of 24 samples, coverage 0.977).

    Args:
        samples: Independent samples.
        level: The confidence level, in (0, 1).

    Returns:
        ``(low, high)``, or None when there are too few samples for an interval at
        ``level`` (fewer than 6 at 0.95).
    """
    x = sorted(samples)
    n = len(x)
    below, j = 0.0, 0  # below = P(B <= j - 1)
    while j < n and 2.0 * (below + math.comb(n, j) / 2.0**n) <= 1.0 - level:
        below += math.comb(n, j) / 2.0**n
        j += 1
    if j == 0:
        return None
    return x[j - 1], x[n - j]


def paired_interval(num: dict[str, Any], den: dict[str, Any]) -> tuple[float, float] | None:
    """The :data:`LEVEL` confidence interval (:func:`median_interval`) of the median of the
    per-turn ratios of :func:`paired_ratio`, or None with too few turns."""
    return median_interval(_turn_ratios(num, den).tolist())


def _states(n: int, seed: int = 0) -> np.ndarray:

    p = ACCParams()
    rng = np.random.default_rng(seed)
    return np.stack(
        [
            rng.uniform(0.0, 40.0, n),  # v [m/s]
            rng.uniform(0.0, 150.0, n),  # z [m]
            rng.uniform(0.0, 30.0, n),  # v_lead [m/s]
            rng.uniform(p.u_min, p.u_max, n),  # u_ref [N]
        ],
        axis=1,
    )


# ---------------------------------------------------------------------- backends
def bench_backends(cfg: BenchConfig) -> dict[str, dict[str, Any]]:
    """Latency, error and failures of every backend on the same states (the default filter
    with the CLF). The backends' certify calls are measured in turns, and so are their
    solvers alone (every backend once per turn): a ratio of two backends pairs the
    samples of one turn."""

    states = [tuple(map(float, row)) for row in _states(cfg.states)]
    exact_filter = SafetyFilter(clf=True)
    exact = np.array([exact_filter.certify(*s).u for s in states])
    out: dict[str, dict[str, Any]] = {}
    calls: dict[str, Callable[[], float]] = {}
    solvers: dict[str, Callable[[], float]] = {}
    for name in measured_backend_names():
        flt = SafetyFilter(clf=True, solver=name)
        # A whole certify call per state, as a wrapper makes it.
        results = [flt.certify(*s) for s in states]
        u = np.array([r.u for r in results])

        def call(flt=flt) -> float:
            t0 = _clock()
            for s in states:
                flt.certify(*s)
            return (_clock() - t0) / len(states)

        # The solver alone on the same QP: every backend gets the rows of flt.problem
        # (the barrier's, the guard's and the CLF's, computed beforehand).
        extra: dict[str, Any] = {}
        if flt.backend is None:
            solve_rows, rows_args = flt.rows_solver()
            rows = [(flt.problem(*s).kernel_rows(), s[3]) for s in states]
            from_rows = np.array([solve_rows(r, *rows_args, u_ref)[0] for r, u_ref in rows])
            extra["rows_max_abs_error_N"] = float(np.max(np.abs(from_rows - exact)))

            def solver_only(solve_rows=solve_rows, rows=rows, args=rows_args) -> float:
                spec, m = args
                t0 = _clock()
                for r, u_ref in rows:
                    solve_rows(r, spec, m, u_ref)
                return (_clock() - t0) / len(rows)

            # And the compiled solve from the state, its rows computed in the call.
            solve = flt.scalar_solver()

            def with_rows(solve=solve) -> float:
                t0 = _clock()
                for s in states:
                    solve(*s)
                return (_clock() - t0) / len(states)

            sampler = _per_call_sampler(with_rows, len(states))
            extra["solver_with_rows_s"] = _repeat(sampler, cfg.repeats)
        else:
            problems = [flt.problem(*s).matrices() for s in states]

            def solver_only(backend=flt.backend, problems=problems) -> float:
                t0 = _clock()
                for P, q, G, h in problems:
                    timed_solve(backend, P, q, G, h)  # never raises: failures are statuses
                return (_clock() - t0) / len(problems)

        calls[name] = _per_call_sampler(call, len(states))
        solvers[name] = _per_call_sampler(solver_only, len(states))
        err = np.abs(u - exact)
        failed = sum(str(r.status).startswith("failed") for r in results)
        out[name] = {
            "max_abs_error_N": float(err.max()),
            "max_rel_error": float(np.max(err / np.maximum(1.0, np.abs(exact)))),
            "failures": int(failed),
            "infeasible": int(sum(not r.feasible for r in results)),
            "states": len(states),
            **extra,
        }
    for key, measure in (("certify_s", calls), ("solver_s", solvers)):
        for name, samples in _interleaved(measure, cfg.repeats).items():
            out[name][key] = {**_stats(samples), "samples_s": samples}
    for name, figures in out.items():
        logger.info("backend %s: %.1f us per certify", name, 1e6 * figures["certify_s"]["median"])
    return out


# ---------------------------------------------------------------------- environments
_MAX_VECTOR_CALLS = 1000
"""At most this many vector steps per measurement (small N would otherwise take minutes)."""


def _drive_scalar(env: Any, steps: int, seed: int = 0) -> float:
    """Seconds per step of ``env`` over ``steps`` random actions (resets excluded)."""
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, 1)).astype(np.float32)
    env.reset(seed=seed)
    elapsed = 0.0
    t0 = _clock()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            elapsed += _clock() - t0
            env.reset()
            t0 = _clock()
    return (elapsed + _clock() - t0) / steps


def _drive_vector(venv: Any, env_steps: int, seed: int = 0) -> float:
    """Wall seconds per env-step of a vector env (``num_envs`` env-steps per call): from
    ``THREADS_FROM`` envs on the kernels run on numba's threads, whose CPU times add up,
    so these figures are wall time."""
    n = venv.num_envs
    calls = max(3, min(env_steps // n, _MAX_VECTOR_CALLS))
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (8, n, 1)).astype(np.float32)
    venv.reset(seed=seed)
    t0 = _wall()
    for k in range(calls):
        venv.step(actions[k % 8])
    return (_wall() - t0) / (calls * n)


class SolverOnly:
    """``ACCEnv`` whose actions go through the analytic solver and nothing else: no
    wrapper, no ``info`` record, no episode totals. Not for use: the bench's floor of
    what any filter wrapper of the scalar env can cost (``scalar+solver``)."""

    def __init__(self) -> None:

        self.env = ACCEnv()
        self.solve = SafetyFilter().scalar_solver()

    def reset(self, *, seed: int | None = None) -> Any:
        return self.env.reset(seed=seed)

    def step(self, action: Any) -> Any:

        env, force_map = self.env, self.env.force_map
        u = force_map.force(scalar_action(action))
        v, z, v_lead = env.acc_state
        u_safe = self.solve(v, z, v_lead, u)[0]
        if u_safe == u:
            return env.step(action)
        return env.step(np.array([force_map.action(u_safe, clip=True)]))

    def close(self) -> None:
        self.env.close()


def bench_envs(cfg: BenchConfig, backends: list[str]) -> dict[str, dict[str, Any]]:
    """Seconds per env-step of the scalar, sync-vector and batched environments."""

    m = cfg.sync_envs
    sync_steps = max(2 * m, cfg.env_steps * 4)
    scalar: dict[str, tuple[Callable[[], Any], Callable[[Any], float], int]] = {
        "scalar": (ACCEnv, lambda e: _drive_scalar(e, cfg.env_steps), 1),
        "scalar+solver": (SolverOnly, lambda e: _drive_scalar(e, cfg.env_steps), 1),
    }
    for name in backends:
        steps = cfg.env_steps if name == "analytic" else max(100, cfg.env_steps // 10)
        scalar[f"scalar+filter[{name}]"] = (
            lambda name=name: SafetyFilterWrapper(ACCEnv(), solver=name),
            lambda e, steps=steps: _drive_scalar(e, steps),
            1,
        )
    sync = {
        "sync": (
            lambda: gym.make_vec(ACC_ID, num_envs=m, vectorization_mode="sync"),
            lambda e: _drive_vector(e, sync_steps),
            m,
        )
    }
    sync_filter = {
        "sync+filter": (
            lambda: gym.make_vec(ACC_NCBF_ID, num_envs=m, vectorization_mode="sync"),
            lambda e: _drive_vector(e, sync_steps),
            m,
        )
    }
    groups = [scalar, sync]
    for n in cfg.vector_sizes:
        drive = functools.partial(_drive_vector, env_steps=max(cfg.vector_env_steps, 3 * n))
        group = {
            f"vector[{n}]": (lambda n=n: ACCVectorEnv(n), drive, n),
            f"vector+filter[{n}]": (
                lambda n=n: VectorSafetyFilterWrapper(ACCVectorEnv(n)),
                drive,
                n,
            ),
        }
        if n == max(cfg.vector_sizes):  # the vector_vs_sync goal pairs these two
            group.update(sync_filter)
        groups.append(group)
    measured: dict[str, dict[str, Any]] = {}
    for group in groups:
        envs = {key: make() for key, (make, _, _) in group.items()}
        samples = _interleaved(
            {key: functools.partial(group[key][1], env) for key, env in envs.items()}, cfg.repeats
        )
        for key, env in envs.items():
            measured[key] = _figure(samples[key], n=group[key][2])
            logger.info("%s: %.3g env-steps/s", key, measured[key]["env_steps_per_s"]["median"])
            env.close()
    # Table order: scalar, sync, sync+filter, then the vector sizes.
    order = dict.fromkeys([*scalar, *sync, *sync_filter, *(k for g in groups[2:] for k in g)])
    return {key: measured[key] for key in order}


def bench_ppo(cfg: BenchConfig) -> dict[str, Any]:
    """Env-steps/s of SB3 PPO (``MlpPolicy``, SB3's defaults) on one ``gym.make`` env and on
    16 batched envs, with and without the filter: four models taking turns, iteration by
    iteration."""
    if cfg.ppo_timesteps == 0:
        return {"skipped": "ppo_timesteps = 0"}
    try:
        import torch
        from stable_baselines3 import PPO

        from ncbf_gym.sb3 import SB3VecEnv  # imports stable-baselines3 at its top
    except ImportError as exc:
        missing = (exc.name or "").split(".")[0]
        missing = missing if missing in EXTRAS else "stable_baselines3"
        return {"skipped": str(MissingExtraError("the PPO measurement", missing))}

    torch.set_num_threads(1)
    rollout = min(2048, cfg.ppo_timesteps)  # transitions per PPO iteration (SB3's default)
    cycles = max(1, cfg.ppo_timesteps // rollout)
    out: dict[str, Any] = {
        "timesteps": cycles * rollout,
        "iterations": cycles,
        "untimed_iterations": 1,
        "threads": 1,
        "vector_envs": 16,
    }
    makers = {
        "ppo": lambda: gym.make(ACC_ID),
        "ppo+filter": lambda: gym.make(ACC_NCBF_ID),
        "ppo[vector]": lambda: SB3VecEnv(ACCVectorEnv(16)),
        "ppo[vector]+filter": lambda: SB3VecEnv(VectorSafetyFilterWrapper(ACCVectorEnv(16))),
    }
    models = {
        key: PPO(
            "MlpPolicy",
            make(),
            n_steps=rollout if "vector" not in key else max(1, rollout // 16),
            batch_size=64,
            seed=0,
            device="cpu",
            verbose=0,
        )
        for key, make in makers.items()
    }
    first = dict.fromkeys(models, True)

    def iteration(key: str) -> float:
        # One PPO iteration (a rollout of `rollout` transitions and its training epochs),
        # so that the four models take turns every second or so.
        t0 = _clock()
        models[key].learn(total_timesteps=rollout, reset_num_timesteps=first[key])
        first[key] = False
        return (_clock() - t0) / rollout

    for key in models:  # untimed: the first iteration sets up the logger and the kernels
        iteration(key)
    samples = _interleaved({key: functools.partial(iteration, key) for key in models}, cycles)
    for key, model in models.items():
        out[key] = _figure(samples[key])
        logger.info("%s: %.0f env-steps/s", key, out[key]["env_steps_per_s"]["median"])
        model.get_env().close()
    return out


# ---------------------------------------------------------------------- the run
def _ratios(backends: dict, envs: dict, ppo: dict, startup: dict) -> dict[str, float | None]:
    def med(entry: dict, key: str = "step_s") -> float:
        return entry[key]["median"]

    big = max(int(k[len("vector[") : -1]) for k in envs if k.startswith("vector["))
    ratios: dict[str, float | None] = {
        "scalar_filter_overhead": paired_ratio(envs["scalar+filter[analytic]"], envs["scalar"]),
        "analytic_vs_proxqp": None,
        "analytic_rel_error_vs_daqp": None,
        "vector_vs_sync": paired_ratio(envs["sync+filter"], envs[f"vector+filter[{big}]"]),
        "vector_filter_overhead": paired_ratio(
            envs[f"vector+filter[{big}]"], envs[f"vector[{big}]"]
        ),
        "ppo_filter_ratio": None,
        "ppo_filter_ratio_single_env": None,
        "certify_one_state_s": med(backends["analytic"], "certify_s"),
        "vector_filter_rate": med(envs[f"vector+filter[{big}]"], "env_steps_per_s"),
        "warm_start_s": startup.get("warm_s"),
        "cold_start_s": startup.get("cold_s"),
    }
    for name, (num, den) in _paired_goals(backends, ppo).items():
        ratios[name] = paired_ratio(num, den)
    if "proxqp" in backends:
        ratios["certify_proxqp_vs_analytic"] = paired_ratio(
            backends["proxqp"]["certify_s"], backends["analytic"]["certify_s"]
        )
    if "daqp" in backends:
        ratios["analytic_rel_error_vs_daqp"] = backends["daqp"]["max_rel_error"]
    if "scalar+solver" in envs:
        ratios["scalar_solver_overhead"] = paired_ratio(envs["scalar+solver"], envs["scalar"])
    return ratios


def _paired_goals(backends: dict, ppo: dict) -> dict[str, tuple[dict, dict]]:
    """The goals whose figure is a median of per-turn ratios, as the ``(num, den)``
    figures of :func:`paired_ratio`, for those this run measured."""
    pairs: dict[str, tuple[dict, dict]] = {}
    if "proxqp" in backends:
        pairs["analytic_vs_proxqp"] = (
            backends["proxqp"]["solver_s"],
            backends["analytic"]["solver_s"],
        )
    if "ppo" in ppo:
        pairs["ppo_filter_ratio"] = (ppo["ppo[vector]"], ppo["ppo[vector]+filter"])
        pairs["ppo_filter_ratio_single_env"] = (ppo["ppo"], ppo["ppo+filter"])
    return pairs


def _intervals(backends: dict, ppo: dict) -> dict[str, tuple[float, float] | None]:
    """The :data:`LEVEL` confidence intervals of the paired-ratio goals this run measured
    (None: too few turns)."""
    return {
        name: paired_interval(num, den) for name, (num, den) in _paired_goals(backends, ppo).items()
    }


def _meets(x: float, op: str, bound: float) -> bool:
    return x <= bound if op == "<=" else x >= bound


def _verdicts(
    ratios: dict[str, float | None], intervals: dict[str, tuple[float, float] | None]
) -> dict[str, str]:
    """``met`` or ``missed`` by the figure; for a paired ratio whose confidence interval
    holds the bound, ``undecided``: the run cannot tell which side the true ratio is on."""
    verdicts = {}
    for name, (op, bound, _) in GOALS.items():
        value, interval = ratios.get(name), intervals.get(name)
        if value is None:
            verdicts[name] = "not measured"
        elif interval is not None and _meets(interval[0], op, bound) != _meets(
            interval[1], op, bound
        ):
            verdicts[name] = "undecided"
        else:
            verdicts[name] = "met" if _meets(value, op, bound) else "missed"
    return verdicts


_STARTUP = """
import time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
import ncbf_gym
env = gym.make("ncbf_gym/ACC-NCBF-v0")
env.reset(seed=0)
env.step(np.array([0.5], dtype=np.float32))
print(time.perf_counter() - t0)
"""


def bench_startup() -> dict[str, float]:
    """Wall time [s] of a fresh Python process's import + ``gym.make("ncbf_gym/ACC-NCBF-v0")``
    + reset + one step: ``cold_s`` with an empty numba cache (every kernel compiled, as
    the first run after an install), ``warm_s`` with the package's own cache."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        for key, env in (("cold_s", {"NUMBA_CACHE_DIR": cache}), ("warm_s", {})):
            run = subprocess.run(
                [sys.executable, "-c", _STARTUP],
                env={**os.environ, **env},
                capture_output=True,
                text=True,
                check=False,
            )
            if run.returncode != 0:
                raise RuntimeError(f"the start-up measurement failed: {run.stderr[-2000:]}")
            out[key] = float(run.stdout.strip().splitlines()[-1])
    return out


def machine() -> dict[str, Any]:
    """What the run ran on."""

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def run_bench(cfg: BenchConfig | None = None, backends: list[str] | None = None) -> dict:
    """Run every measurement; the result as one JSON-ready dict.

    Args:
        cfg: The work per measurement (default :class:`BenchConfig`).
        backends: Filter backends of the latency and scalar-env figures (default: every
            installed one).
    """

    cfg = cfg or BenchConfig()
    names = measured_backend_names()
    if backends is not None:
        unknown = sorted(set(backends) - set(names))
        for name in unknown:  # a qpsolvers solver that is not installed says what to install
            try:
                make_backend(name)
            except SolverUnavailableError:
                raise
            except ConfigError:  # not a solver name at all: the message below
                pass
        if unknown:
            raise ConfigError(f"unknown backend(s) {unknown}; installed ones are {names}")
        names = ["analytic", *(b for b in backends if b != "analytic")]
    t0 = time.perf_counter()
    backend_figures = (
        bench_backends(cfg)
        if backends is None
        else {k: v for k, v in bench_backends(cfg).items() if k in names}
    )
    env_figures = bench_envs(cfg, names)
    ppo_figures = bench_ppo(cfg)
    startup = bench_startup()
    ratios = _ratios(backend_figures, env_figures, ppo_figures, startup)
    intervals = _intervals(backend_figures, ppo_figures)
    verdicts = _verdicts(ratios, intervals)
    return {
        "machine": machine(),
        "config": dataclasses.asdict(cfg),
        "seconds": time.perf_counter() - t0,
        "backends": backend_figures,
        "envs": env_figures,
        "ppo": ppo_figures,
        "startup": startup,
        "ratios": ratios,
        "goals": {
            name: {
                "op": op,
                "bound": bound,
                "meaning": meaning,
                "interval": intervals.get(name),
                "level": LEVEL,
                "verdict": verdicts[name],
            }
            for name, (op, bound, meaning) in GOALS.items()
        },
    }


# ---------------------------------------------------------------------- report
def _us(fig: dict[str, float]) -> str:
    return f"{1e6 * fig['median']:.3g} ({1e6 * fig['min']:.3g}-{1e6 * fig['max']:.3g})"


def _rate(fig: dict[str, float]) -> str:
    return f"{fig['median']:,.0f} ({fig['min']:,.0f}-{fig['max']:,.0f})"


def markdown(result: dict) -> str:
    """The Markdown report of a :func:`run_bench` result."""
    m = result["machine"]
    cfg = result["config"]
    lines = [
        "# ncbf-gym bench",
        "",
        f"Machine: {m['platform']}, {m['cpus']} CPUs, Python {m['python']}, numpy {m['numpy']}. "
        f"CPU time of the process (wall time for the vector envs, whose kernels may run on "
        f"threads), medians (min-max) over {cfg['repeats']} repeats; the run "
        f"took {result['seconds']:.0f} s of wall time. The measurements a goal compares ran "
        "in turns; a goal's ratio is the median of the ratios of the samples of each turn.",
        "",
        "## Filter backends (the default filter with the CLF, one state per call)",
        "",
        f"{result['backends'][next(iter(result['backends']))]['states']} random states "
        "(some infeasible); error against the exact analytic solution.",
        "",
        "| backend | certify call [us] | solver alone [us] | max error [N] | failures |",
        "|---|---|---|---|---|",
    ]
    for name, b in result["backends"].items():
        lines.append(
            f"| {name} | {_us(b['certify_s'])} | {_us(b['solver_s'])} | "
            f"{b['max_abs_error_N']:.2g} | {b['failures']} |"
        )
    analytic = result["backends"].get("analytic", {})
    if "solver_with_rows_s" in analytic:
        lines += [
            "",
            "Solver alone: the QP solved from its rows, which every backend receives computed "
            "beforehand (`SafetyFilter.problem`; the analytic solver through "
            "`SafetyFilter.rows_solver`, its inputs equal to certify's within "
            f"{analytic['rows_max_abs_error_N']:.2g} N). The analytic solve from the state, "
            "its rows (the guard's bound, the barrier's root, the CLF) computed in the call: "
            f"{_us(analytic['solver_with_rows_s'])} us.",
        ]
    lines += [
        "",
        "## Environments",
        "",
        "| environment | num_envs | env-steps/s | us per env-step |",
        "|---|---|---|---|",
    ]
    for key, e in result["envs"].items():
        lines.append(f"| {key} | {e['n']} | {_rate(e['env_steps_per_s'])} | {_us(e['step_s'])} |")
    ppo = result["ppo"]
    lines += [
        "",
        "## PPO (stable-baselines3, MlpPolicy, CPU, 1 torch thread)",
        "",
        "One `gym.make` env, or 16 batched envs through `ncbf_gym.sb3.SB3VecEnv`; "
        f"{ppo.get('timesteps', 0)} timesteps per model, in {ppo.get('iterations', 0)} PPO "
        "iterations that the four models take in turns (each iteration is a sample), "
        "after one untimed iteration of each.",
        "",
    ]
    if "skipped" in ppo:
        lines.append(f"Skipped: {ppo['skipped']}")
    else:
        lines += ["| run | env-steps/s |", "|---|---|"]
        for key in ("ppo", "ppo+filter", "ppo[vector]", "ppo[vector]+filter"):
            lines.append(f"| {key} | {_rate(ppo[key]['env_steps_per_s'])} |")
        spread = [
            f"{label} {q1:.3f}-{q3:.3f}"
            for label, (q1, q3) in (
                ("one env", paired_quartiles(ppo["ppo"], ppo["ppo+filter"])),
                ("16 envs", paired_quartiles(ppo["ppo[vector]"], ppo["ppo[vector]+filter"])),
            )
        ]
        lines += [
            "",
            "Per-iteration ratios with / without the filter (env-steps/s), first to third "
            f"quartile: {'; '.join(spread)}.",
        ]
    start = result.get("startup", {})
    if start:
        lines += [
            "",
            "## Start-up (a fresh process: import, gym.make, reset, one step)",
            "",
            f"Warm numba cache: {start['warm_s']:.2f} s; cold (an empty cache, every kernel "
            f"compiled, as the first run after an install): {start['cold_s']:.1f} s.",
        ]
    lines += [
        "",
        "## Goals (figures of this run)",
        "",
        f"A paired ratio's {LEVEL:.0%} confidence interval of the median over the turns "
        "(the sign test's, distribution-free) is given in brackets when the run has turns "
        "enough; the verdict is `undecided` when the interval holds the bound.",
        "",
        "| goal | value | bound | verdict |",
        "|---|---|---|---|",
    ]
    for name, g in result["goals"].items():
        value = result["ratios"][name]
        shown = "-" if value is None else f"{value:.3g}"
        if g.get("interval") is not None:
            shown += " [{:.3g}, {:.3g}]".format(*g["interval"])
        lines.append(f"| {g['meaning']} | {shown} | {g['op']} {g['bound']:g} | {g['verdict']} |")
    r = result["ratios"]
    if r.get("certify_proxqp_vs_analytic") is not None:
        lines += [
            "",
            "A whole certify call on one state, proxqp / analytic (the rows computed in "
            f"both): {r['certify_proxqp_vs_analytic']:.3g}.",
        ]
    lines += [
        "",
        "Reported, not goals (their baseline is the project's own scalar path, so a faster "
        "scalar path makes them worse while users gain):",
        "",
        f"- scalar env + analytic filter / scalar env: {r['scalar_filter_overhead']:.3g}"
        + (
            f" (the solver alone in front of the env, no wrapper: "
            f"{r['scalar_solver_overhead']:.3g})"
            if r.get("scalar_solver_overhead") is not None
            else ""
        ),
        f"- SyncVectorEnv of filtered envs / ACCVectorEnv + filter, per env-step: "
        f"{r['vector_vs_sync']:.3g}",
        f"- ACCVectorEnv + filter / ACCVectorEnv, per step: {r['vector_filter_overhead']:.3g}",
    ]
    return "\n".join(lines) + "\n"


def write_json_markdown(out: Path, stem: str, data: Any, text: str) -> dict[str, Path]:
    """Write ``data`` as ``<stem>.json`` and ``text`` as ``<stem>.md`` into ``out``
    (created if needed)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / f"{stem}.json", "markdown": out / f"{stem}.md"}
    paths["json"].write_text(json.dumps(data, indent=2) + "\n")
    paths["markdown"].write_text(text)
    return paths


def write_bench(result: dict, out: Path) -> dict[str, Path]:
    """Write ``bench.json`` and ``bench.md`` into ``out``."""
    return write_json_markdown(out, "bench", result, markdown(result))
