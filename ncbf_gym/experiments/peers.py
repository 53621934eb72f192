"""``ncbf-gym bench --peers``: the project against the tools a user would pick instead.

Measured in one process run, each pair in turns (:func:`ncbf_gym.experiments.bench.paired_ratio`
gives a goal's ratio from the samples of the same turn):

* ``ACCVectorEnv`` + the default filter (``VectorSafetyFilterWrapper``) against gymnax
  ``Pendulum-v1`` and ``MountainCarContinuous-v0`` as ``jit(vmap(env.step))`` with gymnax's
  auto-reset, one key split per step and ``block_until_ready`` (float32, gymnax's default),
  at each ``N`` of :attr:`PeersConfig.vector_sizes`; wall time per env-step;
* ``SafetyFilter(clf=True).certify`` on one state against cbfpy's adaptive-cruise-control
  demo controller (``cbfpy.examples.adaptive_cruise_control_demo.ACCConfig``, its CLF-CBF
  QP with the elastiqp backend and its recommended CPU settings: 64-bit floats, one Eigen
  and one BLAS thread) under ``jax.jit``, on the same states, CPU time per call; and the
  batched filter (one ``certify`` of arrays) against ``jax.jit(jax.vmap(controller))``,
  wall time per state. Both of ours are checked against daqp (largest relative error);
* our headway CBF + CLF controller with cbfpy's parameters (:func:`headway_like_cbfpy`)
  against cbfpy's on the same states: the largest difference of their inputs [N], on
  the states where our QP is feasible and where it is not;
* ``gym.make("ncbf_gym/ACC-NCBF-v0")`` against ``gym.make("Pendulum-v1")`` (Gymnasium's
  own classic-control env; ``gym.make`` gives both the same wrappers), CPU time per step;
* the peak resident size of a fresh process while it builds, resets and steps
  ``VectorSafetyFilterWrapper(ACCVectorEnv(N))`` at :attr:`PeersConfig.memory_envs`, after a
  warm-up env has loaded the kernels (:func:`bench_memory`).

PPO with and without the filter is measured by ``ncbf-gym bench`` itself (its goal rows
``ppo_filter_ratio*``); :func:`run_peers_bench` runs both and writes one ``bench.json`` and
``bench.md``. The peers are the ``peers`` extra (jax, gymnax, cbfpy, elastiqp).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import logging
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.errors import ConfigError, require_extra
from ncbf_gym.experiments import bench
from ncbf_gym.filter import SafetyFilter
from ncbf_gym.params import ACCParams
from ncbf_gym.registration import ACC_NCBF_ID
from ncbf_gym.wrappers import VectorSafetyFilterWrapper

__all__ = [
    "PEER_GOALS",
    "PEER_MODULES",
    "PeersConfig",
    "headway_like_cbfpy",
    "merge_peers",
    "peers_markdown",
    "run_peers",
    "run_peers_bench",
    "write_peers_bench",
]

logger = logging.getLogger(__name__)

FEATURE = "ncbf-gym bench --peers"
PEER_MODULES = ("jax", "gymnax", "cbfpy", "elastiqp")
"""The top-level modules of the ``peers`` extra."""

GYMNAX_ENVS = ("Pendulum-v1", "MountainCarContinuous-v0")
VERSIONS = (
    "ncbf-gym",
    "numpy",
    "numba",
    "gymnasium",
    "daqp",
    "stable-baselines3",
    "torch",
    "jax",
    "jaxlib",
    "gymnax",
    "flax",
    "cbfpy",
    "qpax",
    "elastiqp",
)
"""The packages whose versions a peers run records."""

_CBFPY_ENV = {
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false",
    "OPENBLAS_NUM_THREADS": "1",
    "JAX_PLATFORMS": "cpu",
    "JAX_ENABLE_X64": "1",
}
"""cbfpy's recommended CPU settings (its demo sets them before importing jax), set where
they are not set already, before jax is first imported. Each measurement sets its
precision itself (``jax.enable_x64``): cbfpy in 64-bit floats, gymnax in its float32."""

GIB = 2**30

PEER_GOALS = {
    "peers_vector_vs_gymnax_pendulum_16384": (
        ">=",
        1.0,
        "ACCVectorEnv + filter / gymnax Pendulum-v1 jit(vmap), env-steps/s, N = 16384",
    ),
    "peers_vector_vs_gymnax_pendulum_262144": (
        ">=",
        1.0,
        "ACCVectorEnv + filter / gymnax Pendulum-v1 jit(vmap), env-steps/s, N = 262144",
    ),
    "peers_certify_vs_cbfpy_jit": (
        ">=",
        5.0,
        "cbfpy ACC jit controller per call / SafetyFilter.certify on one state",
    ),
    "peers_batch_vs_cbfpy_vmap": (
        ">=",
        100.0,
        "cbfpy ACC jit(vmap) per state / batched SafetyFilter.certify per state",
    ),
    "peers_rel_error_vs_daqp": (
        "<=",
        1e-9,
        "certify (one state and batched) vs daqp, max abs(du) / max(1 N, abs(u_daqp))",
    ),
    "peers_gym_make_vs_pendulum": (
        "<=",
        1.0,
        "gym.make(ACC-NCBF-v0) step / gym.make(Pendulum-v1) step, time per step",
    ),
    "peers_memory_262144_gib": (
        "<=",
        1.0,
        "peak resident size, a process with ACCVectorEnv + filter, N = 262144 [GiB]",
    ),
}
"""The peer goals: ``(comparison, bound, meaning)`` by figure name; a goal whose ``N`` this
run did not measure (``--quick``) is "not measured". The PPO goals are ``bench``'s own
(:data:`ncbf_gym.experiments.bench.GOALS`)."""


@dataclasses.dataclass(frozen=True)
class PeersConfig:
    """How much work each peer measurement does.

    Attributes:
        repeats: Samples of every measurement, taken in turns with its pair.
        vector_sizes: ``num_envs`` of the vector-env pairs.
        vector_env_steps: Env-steps (summed over environments) per vector sample.
        states: States of the one-state latency pair (and of its daqp check).
        batch_states: States of the batched pair (one call per sample).
        gym_steps: Steps of each ``gym.make`` sample.
        memory_envs: ``num_envs`` of the memory figure.
    """

    repeats: int = 5
    vector_sizes: tuple[int, ...] = (1024, 16384, 262144)
    vector_env_steps: int = 2_000_000
    states: int = 400
    batch_states: int = 16384
    gym_steps: int = 3000
    memory_envs: int = 262144

    @classmethod
    def quick(cls) -> PeersConfig:
        """A reduced run (small ``N``; the memory figure keeps its ``N``)."""
        return cls(
            repeats=3,
            vector_sizes=(256, 1024),
            vector_env_steps=100_000,
            states=100,
            batch_states=1024,
            gym_steps=600,
        )

    def __post_init__(self) -> None:
        for name in (
            "repeats",
            "vector_env_steps",
            "states",
            "batch_states",
            "gym_steps",
            "memory_envs",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"PeersConfig.{name}={value!r} is invalid: expected an int >= 1")
        sizes = self.vector_sizes
        if not sizes or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in sizes):
            raise ConfigError(f"PeersConfig.vector_sizes={sizes!r} is invalid: expected ints >= 1")


# ---------------------------------------------------------------------- jax
def _jax() -> Any:
    """jax, imported with cbfpy's CPU settings (after checking the extra is installed).

    Raises:
        MissingExtraError: A package of the ``peers`` extra is not installed.
    """
    require_extra(FEATURE, *PEER_MODULES)
    for key, value in _CBFPY_ENV.items():
        os.environ.setdefault(key, value)
    import jax

    return jax


def versions() -> dict[str, str | None]:
    """The installed version of every package of :data:`VERSIONS` (``None``: not installed)."""
    out: dict[str, str | None] = {}
    for name in VERSIONS:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


# ---------------------------------------------------------------------- vector envs
def _gymnax_stepper(name: str, n: int, seed: int = 0) -> Any:
    """``sample(calls) -> wall seconds per env-step`` of gymnax ``name`` at ``n`` envs:
    ``jit(vmap(env.step))`` with auto-reset, a key split per step, random actions."""
    jax = _jax()
    import gymnax

    with jax.enable_x64(False):
        env, params = gymnax.make(name)
        key = jax.random.PRNGKey(seed)
        key, sub = jax.random.split(key)
        _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(sub, n), params)
        low, high = env.action_space(params).low, env.action_space(params).high
        actions = jax.random.uniform(sub, (8, n), minval=low, maxval=high)
        vstep = jax.vmap(env.step, in_axes=(0, 0, 0, None))

        @jax.jit
        def step(key, state, action):
            key, sub = jax.random.split(key)
            obs, state, reward, done, _ = vstep(jax.random.split(sub, n), state, action, params)
            return key, state, obs, reward, done

        # Compiled here, outside the timing; twice, as the reset's state may differ in
        # weak types from the step's and compile a second time.
        key, state, obs, _, _ = step(*step(key, state, actions[0])[:2], actions[1])
        obs.block_until_ready()
        carry = [key, state]

    def sample(calls: int) -> float:
        with jax.enable_x64(False):
            key, state = carry
            t0 = bench._wall()
            for k in range(calls):
                key, state, obs, _, _ = step(key, state, actions[k % 8])
            obs.block_until_ready()
            elapsed = bench._wall() - t0
            carry[:] = [key, state]
        return elapsed / (calls * n)

    return sample


def bench_vector_pairs(cfg: PeersConfig) -> dict[str, dict[str, Any]]:
    """Wall seconds per env-step of ACCVectorEnv + the default filter and of the gymnax envs,
    in turns, at each ``N``."""
    out: dict[str, dict[str, Any]] = {}
    for n in cfg.vector_sizes:
        calls = max(3, min(cfg.vector_env_steps // n, bench._MAX_VECTOR_CALLS))
        ours = VectorSafetyFilterWrapper(ACCVectorEnv(n))
        ours.reset(seed=0)
        bench._drive_vector(ours, 3 * n)  # the first batch of its kind compiles
        measure = {f"vector+filter[{n}]": functools.partial(bench._drive_vector, ours, calls * n)}
        for name in GYMNAX_ENVS:
            sample = _gymnax_stepper(name, n)
            measure[f"gymnax {name}[{n}]"] = functools.partial(sample, calls)
        samples = bench._interleaved(measure, cfg.repeats)
        for key, values in samples.items():
            out[key] = bench._figure(values, n=n)
            logger.info("%s: %.3g env-steps/s", key, out[key]["env_steps_per_s"]["median"])
        ours.close()
    return out


# ---------------------------------------------------------------------- cbfpy
def _cbfpy_controller() -> tuple[Any, Any]:
    """cbfpy's ACC demo CLF-CBF (``CLFCBF.from_config(ACCConfig())``) and its config."""
    jax = _jax()
    with jax.enable_x64(True):
        from cbfpy.cbfs.clf_cbf import CLFCBF
        from cbfpy.examples.adaptive_cruise_control_demo import ACCConfig

        config = ACCConfig()
        return CLFCBF.from_config(config), config


def headway_like_cbfpy(config: Any) -> SafetyFilter:
    """Our headway CBF + CLF controller with the parameters of cbfpy's ACC demo ``config``.

    cbfpy's QP minimises ``0.5 u' H u + F u + 0.5 p_c delta^2`` with ``H = 2/M^2``,
    ``F = -2 Fr(v)/M^2``: up to a constant ``((u - Fr)/M)^2 + (p_c/2) delta^2``, the paper's
    controller cost with ``u_ref = Fr(v)`` and ``p = p_c/2``; its CLF row is
    ``Lf V + Lg V u + V <= delta`` (``chi3 = 1``), its barrier the headway CBF with gain 1
    and ``T``, its limits ``cd``, ``ca``. It has no speed rows (eq. 29), so neither has
    this filter.

    Args:
        config: A ``cbfpy.examples.adaptive_cruise_control_demo.ACCConfig``.

    Returns:
        The filter; certify ``u_ref = filter.reference(v)`` to get the controller's input.
    """
    r0, r1, r2 = config.drag_coeffs
    params = ACCParams(
        M=config.mass,
        g=config.gravity,
        r0=r0,
        r1=r1,
        r2=r2,
        vT=config.v_des,
        cd=config.cd,
        ca=config.ca,
        chi3=1.0,
        p=config.clf_relaxation_penalty / 2.0,
    )
    return SafetyFilter(
        barrier="headway",
        guard=None,
        clf=True,
        params=params,
        headway_time=config.T,
        headway_gain=1.0,
        speed_rows=False,
    )


def _cbfpy_states(jax: Any, states: np.ndarray) -> tuple[Any, Any]:
    """cbfpy's states ``[v_follower, v_leader, gap]`` and desired states of ours."""
    z = np.stack([states[:, 0], states[:, 2], states[:, 1]], axis=1)
    z_des = np.zeros_like(z)
    z_des[:, 0] = 24.0
    return jax.device_put(z), jax.device_put(z_des)


def _rel_error(u: np.ndarray, exact: np.ndarray) -> float:
    return float(np.max(np.abs(u - exact) / np.maximum(1.0, np.abs(exact))))


def _one_by_one(flt: SafetyFilter, rows: list[tuple[float, ...]]) -> Any:
    """A sampler of CPU seconds per ``certify`` call of ``flt`` on the states ``rows``."""

    def sample() -> float:
        t0 = bench._clock()
        for s in rows:
            flt.certify(*s)
        return (bench._clock() - t0) / len(rows)

    return sample


def _batched(flt: SafetyFilter, columns: list[np.ndarray]) -> Any:
    """A sampler of wall seconds per state of one batched ``certify`` of ``flt``."""

    def sample() -> float:
        t0 = bench._wall()
        flt.certify(*columns)
        return (bench._wall() - t0) / columns[0].size

    return sample


def bench_cbfpy(cfg: PeersConfig) -> dict[str, Any]:
    """The one-state and batched pairs against cbfpy's ACC controller, the daqp check, and
    the input difference of the headway CBF + CLF controllers."""
    jax = _jax()
    controller, config = _cbfpy_controller()
    ours = SafetyFilter(clf=True)  # the default filter (NCBF + sampled guard) + the CLF
    one = bench._states(cfg.states, seed=1)
    many = bench._states(cfg.batch_states, seed=2)
    one_rows = [tuple(map(float, row)) for row in one]
    with jax.enable_x64(True):
        z_one, zd_one = _cbfpy_states(jax, one)
        z_one = list(z_one)  # one device array per state, made outside the timing
        zd_one = list(zd_one)
        z_many, zd_many = _cbfpy_states(jax, many)
        single = jax.jit(controller.controller)
        batched = jax.jit(jax.vmap(controller.controller))
        single(z_one[0], zd_one[0]).block_until_ready()
        batched(z_many, zd_many).block_until_ready()
    columns = [np.ascontiguousarray(many[:, k]) for k in range(4)]
    ours.certify(*columns)  # the batch loop compiles on its first call
    # cbfpy's own problem solved by ours: the headway CBF + CLF with its parameters and
    # u_ref = Fr(v) (the same inputs, compare_headway), on the same states.
    headway = headway_like_cbfpy(config)
    h_columns = [*columns[:3], headway.reference(columns[0])]
    h_rows = [(v, z, vl, float(headway.reference(v))) for v, z, vl, _ in one_rows]
    headway.certify(*h_columns)

    def cbfpy_one() -> float:
        with jax.enable_x64(True):
            t0 = bench._clock()
            for z, zd in zip(z_one, zd_one, strict=True):
                single(z, zd).block_until_ready()
            return (bench._clock() - t0) / len(z_one)

    def cbfpy_many() -> float:
        with jax.enable_x64(True):
            t0 = bench._wall()
            batched(z_many, zd_many).block_until_ready()
            return (bench._wall() - t0) / len(many)

    samples = bench._interleaved(
        {
            "certify[one state]": _one_by_one(ours, one_rows),
            "cbfpy jit[one state]": cbfpy_one,
            "certify[batch]": _batched(ours, columns),
            "cbfpy jit(vmap)[batch]": cbfpy_many,
            "headway+CLF[one state]": _one_by_one(headway, h_rows),
            "headway+CLF[batch]": _batched(headway, h_columns),
        },
        cfg.repeats,
    )
    out: dict[str, Any] = {
        "figures": {
            key: {"call_s": bench._stats(values), "samples_s": values}
            for key, values in samples.items()
        },
        "states": cfg.states,
        "batch_states": cfg.batch_states,
        "ours": repr(ours),
        "cbfpy": "CLFCBF.from_config(cbfpy.examples.adaptive_cruise_control_demo.ACCConfig())",
    }
    # Exactness against daqp: the one-state path and the batched path.
    daqp = SafetyFilter(clf=True, solver="daqp")
    exact_one = np.array([daqp.certify(*s).u for s in one_rows])
    check = many[: min(len(many), 2000)]
    exact_many = daqp.certify(*(np.ascontiguousarray(check[:, k]) for k in range(4))).u
    u_one = np.array([ours.certify(*s).u for s in one_rows])
    u_many = ours.certify(*columns).u[: len(check)]
    out["rel_error_vs_daqp"] = {
        "one_state": _rel_error(u_one, exact_one),
        "batch": _rel_error(u_many, exact_many),
        "batch_states_checked": len(check),
    }
    out["headway"] = compare_headway(controller, config, many)
    return out


def compare_headway(controller: Any, config: Any, states: np.ndarray) -> dict[str, Any]:
    """The inputs of our headway CBF + CLF controller (:func:`headway_like_cbfpy`) and of
    cbfpy's on the same states (their ``(v, z, v_lead)``; the reference is ``Fr(v)``).

    Returns:
        The largest ``|u_ours - u_cbfpy|`` [N] over the states where our QP is feasible,
        over those where it is not, the counts, and the largest relative difference.
    """
    jax = _jax()
    flt = headway_like_cbfpy(config)
    v, z, v_lead = (np.ascontiguousarray(states[:, k]) for k in range(3))
    result = flt.certify(v, z, v_lead, flt.reference(v))
    with jax.enable_x64(True):
        zs, zd = _cbfpy_states(jax, states)
        theirs = np.asarray(jax.jit(jax.vmap(controller.controller))(zs, zd))[:, 0]
    diff = np.abs(result.u - theirs)
    feasible = np.asarray(result.feasible, dtype=bool)
    p = flt.params
    beyond_limits = np.maximum(0.0, np.maximum(theirs - p.u_max, p.u_min - theirs))

    def worst(mask: np.ndarray) -> float | None:
        return float(diff[mask].max()) if mask.any() else None

    return {
        "states": len(states),
        "feasible": int(feasible.sum()),
        "infeasible": int((~feasible).sum()),
        "max_abs_diff_N_feasible": worst(feasible),
        "max_abs_diff_N_infeasible": worst(~feasible),
        "max_rel_diff_feasible": (
            float(np.max(diff[feasible] / np.maximum(1.0, np.abs(theirs[feasible]))))
            if feasible.any()
            else None
        ),
        "above_1e-6_N": int((diff > 1e-6).sum()),
        "cbfpy_beyond_input_limits_N": float(beyond_limits.max()),
        "ours_fallback_at_limit": int(
            np.sum(~feasible & ((result.u == p.u_min) | (result.u == p.u_max)))
        ),
        "u_ours_N": result.u.tolist()[:5],
        "u_cbfpy_N": theirs.tolist()[:5],
        "ours": repr(flt),
        "params": {
            "M": config.mass,
            "drag": list(config.drag_coeffs),
            "v_des": config.v_des,
            "T_h": config.T,
            "cd": config.cd,
            "ca": config.ca,
            "chi3": 1.0,
            "p": config.clf_relaxation_penalty / 2.0,
            "cbfpy_relaxation_penalties": list(controller.constraint_relaxation_penalties),
            "cbfpy_solver_tol": controller.solver_tol,
            "cbfpy_backend": controller.backend,
        },
    }


# ---------------------------------------------------------------------- gym.make
def bench_gym_make(cfg: PeersConfig) -> dict[str, dict[str, Any]]:
    """CPU seconds per step of ``gym.make("ncbf_gym/ACC-NCBF-v0")`` and of
    ``gym.make("Pendulum-v1")``, in turns (random actions in [-1, 1])."""
    envs = {
        "gym.make(ACC-NCBF-v0)": gym.make(ACC_NCBF_ID),
        "gym.make(Pendulum-v1)": gym.make("Pendulum-v1"),
    }
    for env in envs.values():
        bench._drive_scalar(env, 50)  # first calls (and compiles) outside the timing
    samples = bench._interleaved(
        {
            key: functools.partial(bench._drive_scalar, env, cfg.gym_steps)
            for key, env in envs.items()
        },
        cfg.repeats,
    )
    out = {}
    for key, env in envs.items():
        out[key] = bench._figure(samples[key], n=1, wrappers=str(env))
        env.close()
    return out


# ---------------------------------------------------------------------- memory
_MEMORY = """
import gc, sys
import numpy as np
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.wrappers import VectorSafetyFilterWrapper
def status(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
def run(n, steps):
    env = VectorSafetyFilterWrapper(ACCVectorEnv(n))
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (n, 1)).astype(np.float32)
    for _ in range(steps):
        env.step(actions)
    return env
n = int(sys.argv[1])
run(min(n, 8192), 2).close()  # every kernel loaded or compiled before the measurement
gc.collect()
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # resets the peak resident size (VmHWM) to the current one
before = status("VmRSS")
env = run(n, 5)
print(before, status("VmRSS"), status("VmHWM"))
"""


def bench_memory(n: int) -> dict[str, Any]:
    """Resident size [bytes] of a fresh process (Linux ``/proc``): ``before`` after the
    imports and a warm-up env (its kernels loaded or compiled), then with
    ``VectorSafetyFilterWrapper(ACCVectorEnv(n))`` after a reset and 5 steps: ``rss`` at
    the end and ``peak``, the largest resident size since ``before`` (the goal's figure)."""
    run = subprocess.run(
        [sys.executable, "-c", _MEMORY, str(n)], capture_output=True, text=True, check=False
    )
    if run.returncode != 0:
        raise RuntimeError(f"the memory measurement failed: {run.stderr[-2000:]}")
    before, rss, peak = map(int, run.stdout.split()[-3:])
    return {"num_envs": n, "before_bytes": before, "rss_bytes": rss, "peak_bytes": peak}


# ---------------------------------------------------------------------- the run
def run_peers(cfg: PeersConfig | None = None) -> dict[str, Any]:
    """Every peer measurement; the result as one JSON-ready dict.

    Raises:
        MissingExtraError: The ``peers`` extra is not installed (before any work).
    """
    cfg = cfg or PeersConfig()
    jax = _jax()
    t0 = time.perf_counter()
    result = {
        "config": dataclasses.asdict(cfg),
        "versions": versions(),
        "jax": {
            "devices": [str(d) for d in jax.devices()],
            **{key: os.environ.get(key) for key in _CBFPY_ENV},
        },
        "vector": bench_vector_pairs(cfg),
        "cbfpy": bench_cbfpy(cfg),
        "gym_make": bench_gym_make(cfg),
        "memory": bench_memory(cfg.memory_envs),
    }
    result["seconds"] = time.perf_counter() - t0
    result["ratios"] = peer_ratios(result)
    return result


def peer_ratios(peers: dict[str, Any]) -> dict[str, float | None]:
    """The figures of :data:`PEER_GOALS` (and the MountainCar ratios, reported)."""
    vec = peers["vector"]
    ratios: dict[str, float | None] = {}
    for n in (16384, 262144):
        key = f"vector+filter[{n}]"
        ratios[f"peers_vector_vs_gymnax_pendulum_{n}"] = (
            bench.paired_ratio(vec[f"gymnax Pendulum-v1[{n}]"], vec[key]) if key in vec else None
        )
    for key in vec:
        if key.startswith("vector+filter["):
            n = key[len("vector+filter[") : -1]
            for name in GYMNAX_ENVS:
                ratios[f"vector_vs_gymnax[{name}][{n}]"] = bench.paired_ratio(
                    vec[f"gymnax {name}[{n}]"], vec[key]
                )
    figs = peers["cbfpy"]["figures"]

    def pair(num: str, den: str) -> float:
        return float(
            np.median(
                [a / b for a, b in zip(figs[num]["samples_s"], figs[den]["samples_s"], strict=True)]
            )
        )

    ratios["peers_certify_vs_cbfpy_jit"] = pair("cbfpy jit[one state]", "certify[one state]")
    ratios["peers_batch_vs_cbfpy_vmap"] = pair("cbfpy jit(vmap)[batch]", "certify[batch]")
    if "headway+CLF[batch]" in figs:  # reported: cbfpy's own problem, solved by ours
        ratios["cbfpy_jit_vs_headway_one"] = pair("cbfpy jit[one state]", "headway+CLF[one state]")
        ratios["cbfpy_vmap_vs_headway_batch"] = pair("cbfpy jit(vmap)[batch]", "headway+CLF[batch]")
    err = peers["cbfpy"]["rel_error_vs_daqp"]
    ratios["peers_rel_error_vs_daqp"] = max(err["one_state"], err["batch"])
    gm = peers["gym_make"]
    ratios["peers_gym_make_vs_pendulum"] = bench.paired_ratio(
        gm["gym.make(ACC-NCBF-v0)"], gm["gym.make(Pendulum-v1)"]
    )
    mem = peers["memory"]
    ratios["peers_memory_262144_gib"] = (
        mem["peak_bytes"] / GIB if mem["num_envs"] == 262144 else None
    )
    ratios["peers_memory_gib"] = mem["peak_bytes"] / GIB
    return ratios


def run_peers_bench(
    cfg: bench.BenchConfig | None = None,
    peers_cfg: PeersConfig | None = None,
    backends: list[str] | None = None,
) -> dict[str, Any]:
    """``ncbf-gym bench`` (:func:`ncbf_gym.experiments.bench.run_bench`) and the peers, in one
    process run: the result has the key ``peers`` and the peer goals among its goals.

    Raises:
        MissingExtraError: The ``peers`` extra is not installed (before any work).
    """
    require_extra(FEATURE, *PEER_MODULES)
    result = bench.run_bench(cfg, backends=backends)
    return merge_peers(result, run_peers(peers_cfg))


def merge_peers(result: dict[str, Any], peers: dict[str, Any]) -> dict[str, Any]:
    """Add a :func:`run_peers` result to a :func:`~ncbf_gym.experiments.bench.run_bench`
    result (in place, returned): the key ``peers``, its ratios and the goals of
    :data:`PEER_GOALS` with their verdicts."""
    result["peers"] = peers
    result["seconds"] += peers["seconds"]
    result["ratios"].update(peers["ratios"])
    for name, (op, bound, meaning) in PEER_GOALS.items():
        value = peers["ratios"][name]
        verdict = "not measured"
        if value is not None:
            verdict = "met" if (value <= bound if op == "<=" else value >= bound) else "missed"
        result["goals"][name] = {"op": op, "bound": bound, "meaning": meaning, "verdict": verdict}
    return result


# ---------------------------------------------------------------------- report
def _why_headway_differs(h: dict[str, Any]) -> str:
    """A sentence on why the two headway controllers' inputs differ, from the figures."""
    p = h["params"]
    pen = p["cbfpy_relaxation_penalties"]
    return (
        "Why they differ where they do: cbfpy relaxes every row of its QP with an elastic "
        f"penalty (CLF row {pen[0]:g}, CBF row {pen[1]:g}, input limits {pen[-1]:g}) and "
        f"solves it with {p['cbfpy_backend']} to a tolerance of {p['cbfpy_solver_tol']:g} "
        "on a cost of order 1/M^2 in newtons; ours is the exact solution. A penalty above "
        "its row's multiplier gives the hard row's solution, so on feasible states the "
        "difference is the solver's tolerance. Where our QP is infeasible (the headway "
        "row asks for more than the input limits allow) ours keeps the limits (its "
        f"fallback ends at a limit on {h['ours_fallback_at_limit']} of the "
        f"{h['infeasible']} states); cbfpy, "
        "whose input limits weigh more than its CBF row, breaks its limits by at most "
        f"{h['cbfpy_beyond_input_limits_N']:.2g} N. States with |du| > 1e-6 N: "
        f"{h['above_1e-6_N']} of {h['states']}."
    )


def peers_markdown(peers: dict[str, Any]) -> str:
    """The Markdown section of a :func:`run_peers` result."""
    v = peers["versions"]
    shown = ", ".join(f"{k} {v[k]}" for k in VERSIONS if v.get(k))
    lines = [
        "## Peers (one process run, each pair in turns)",
        "",
        f"Versions: {shown}. jax on {', '.join(peers['jax']['devices'])}, "
        f"XLA_FLAGS={peers['jax']['XLA_FLAGS']}; gymnax in float32, cbfpy with 64-bit floats "
        "(its recommended CPU settings). The run took "
        f"{peers['seconds']:.0f} s.",
        "",
        "### Vector envs (wall time; gymnax: jit(vmap(step)) with auto-reset)",
        "",
        "| environment | num_envs | env-steps/s | us per env-step |",
        "|---|---|---|---|",
    ]
    for key, e in peers["vector"].items():
        lines.append(
            f"| {key} | {e['n']} | {bench._rate(e['env_steps_per_s'])} | {bench._us(e['step_s'])} |"
        )
    cb = peers["cbfpy"]
    err = cb["rel_error_vs_daqp"]
    lines += [
        "",
        "### Filter against cbfpy's ACC demo controller (the same states)",
        "",
        f"Ours: `{cb['ours']}`; cbfpy: `{cb['cbfpy']}`. One state: CPU time per call over "
        f"{cb['states']} states; batch: wall time of one call on {cb['batch_states']} states, "
        "per state. Largest relative error against daqp: "
        f"{err['one_state']:.2g} (one state), {err['batch']:.2g} (batch, "
        f"{err['batch_states_checked']} states).",
        "",
        "| call | us (per state for a batch) |",
        "|---|---|",
    ]
    for key, f in cb["figures"].items():
        lines.append(f"| {key} | {bench._us(f['call_s'])} |")
    h = cb["headway"]

    def n_or_dash(x: float | None) -> str:
        return "-" if x is None else f"{x:.3g}"

    lines += [
        "",
        "Headway CBF + CLF, ours (`headway_like_cbfpy`: cbfpy's mass, drag, v_des, T_h, "
        f"cd = {h['params']['cd']}, ca = {h['params']['ca']}, chi3 = 1, p = {h['params']['p']:g}, "
        "no speed rows, u_ref = Fr(v)) against cbfpy's, on "
        f"{h['states']} states: largest |du| {n_or_dash(h['max_abs_diff_N_feasible'])} N on the "
        f"{h['feasible']} states where our QP is feasible, "
        f"{n_or_dash(h['max_abs_diff_N_infeasible'])} N on the {h['infeasible']} where it is not.",
        "",
        _why_headway_differs(h),
    ]
    r = peers["ratios"]
    if "cbfpy_vmap_vs_headway_batch" in r:
        lines += [
            "",
            "cbfpy's own problem solved by ours (the `headway+CLF` rows: the controller above, "
            "timed like the others), reported beside the goals, which time our default filter "
            f"(the implicit NCBF and the guard): cbfpy jit / ours on one state "
            f"{r['cbfpy_jit_vs_headway_one']:.3g}; cbfpy jit(vmap) / ours per state in a batch "
            f"{r['cbfpy_vmap_vs_headway_batch']:.3g}.",
        ]
    gm = peers["gym_make"]
    mem = peers["memory"]
    lines += [
        "",
        "### gym.make (CPU time, the same wrappers: TimeLimit, OrderEnforcing, PassiveEnvChecker)",
        "",
        "| environment | env-steps/s | us per step |",
        "|---|---|---|",
    ]
    for key, e in gm.items():
        lines.append(f"| {key} | {bench._rate(e['env_steps_per_s'])} | {bench._us(e['step_s'])} |")
    lines += [
        "",
        "### Memory",
        "",
        f"A fresh process with `VectorSafetyFilterWrapper(ACCVectorEnv({mem['num_envs']}))`, "
        f"a reset and 5 steps: peak {mem['peak_bytes'] / GIB:.3f} GiB resident, "
        f"{mem['rss_bytes'] / GIB:.3f} GiB at the end; {mem['before_bytes'] / GIB:.3f} GiB "
        "before it (the imports and a warm-up env that loads or compiles the kernels).",
        "",
        "Reported beside the goals, our env-steps/s over gymnax's (> 1: ours faster): "
        + "; ".join(
            f"{k[len('vector_vs_gymnax') :]} {r:.3g}"
            for k, r in peers["ratios"].items()
            if k.startswith("vector_vs_gymnax")
        )
        + ".",
    ]
    return "\n".join(lines) + "\n"


def write_peers_bench(result: dict[str, Any], out: Path) -> dict[str, Path]:
    """Write ``bench.json`` and ``bench.md`` (the bench report and the peers section)."""
    text = bench.markdown(result)
    if "peers" in result:
        text += "\n" + peers_markdown(result["peers"])
    return bench.write_json_markdown(out, "bench", result, text)
