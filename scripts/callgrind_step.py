"""Where a filtered step's instructions and cache misses go, counted by callgrind.

Counts, with valgrind's callgrind and its cache simulator, what one step costs inside
stable-baselines3's PPO rollout (``collect_rollouts`` on one ``gym.make`` env, the policy's
forward pass between steps included) for ``ACC-v0``, for ``ACC-NCBF-v0``, and for
``ACC-NCBF-v0`` with the safety record's stores taken out (``record.write_step`` and
``EpisodeTotals.write`` made no-ops: a measurement only, the record is then empty); and
what one step of ``SB3VecEnv`` over 16 batched envs costs with and without the filter.
Only the measured calls are counted (``--toggle-collect`` on ``operator.call``), after
untimed warm-up steps. Prints the events per step (instructions ``Ir``, L1 instruction and
data misses ``I1mr``, ``D1mr``, ``D1mw``, last-level misses ``ILmr``, ``DLmr``, ``DLmw``) and
each variant minus its unfiltered one, as Markdown, and writes them to ``--out``.

Needs valgrind (not a Python package) and the ``rl`` extra. About 30 minutes on 2 cores
(callgrind runs the code some 50 times slower)::

    python scripts/callgrind_step.py --out results/callgrind
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import logging
import operator
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

from ncbf_gym import ACCVectorEnv, VectorSafetyFilterWrapper
from ncbf_gym.filter import record
from ncbf_gym.registration import ACC_ID, ACC_NCBF_ID

logger = logging.getLogger("callgrind_step")

VARIANTS = {
    "ppo": "PPO rollout, ACC-v0 (per env-step)",
    "ppo+filter": "PPO rollout, ACC-NCBF-v0 (per env-step)",
    "ppo+filter-record": "PPO rollout, ACC-NCBF-v0 without the record's stores (per env-step)",
    "vector": "SB3VecEnv(ACCVectorEnv(16)) (per 16-env step)",
    "vector+filter": "SB3VecEnv(VectorSafetyFilterWrapper(ACCVectorEnv(16))) (per 16-env step)",
}
BASELINE = {"ppo+filter": "ppo", "ppo+filter-record": "ppo", "vector+filter": "vector"}
WARM_UP = 2  # untimed rollouts (PPO) before the counted one
VECTOR_WARM_UP = 200  # untimed SB3VecEnv steps


def _child(variant: str, steps: int) -> None:
    """The measured run of one variant (inside valgrind): warm up, then one call of the
    measured function through ``operator.call``, the only calls callgrind counts."""
    import torch  # the rl extra
    from stable_baselines3 import PPO

    from ncbf_gym.sb3 import SB3VecEnv  # imports stable-baselines3

    torch.set_num_threads(1)
    if variant.startswith("vector"):
        inner = ACCVectorEnv(16)
        venv = SB3VecEnv(VectorSafetyFilterWrapper(inner) if variant.endswith("filter") else inner)
        venv.seed(0)
        venv.reset()
        shape = (VECTOR_WARM_UP + steps, 16, 1)
        actions = np.random.default_rng(0).uniform(-1, 1, shape).astype(np.float32)

        def loop(k0: int, k1: int) -> None:
            for k in range(k0, k1):
                venv.step_async(actions[k])
                venv.step_wait()

        loop(0, VECTOR_WARM_UP)
        operator.call(loop, VECTOR_WARM_UP, VECTOR_WARM_UP + steps)
        return
    if variant == "ppo+filter-record":
        record.write_step = lambda *args: None
        record.EpisodeTotals.write = lambda self, info: None
    env = gym.make(ACC_ID if variant == "ppo" else ACC_NCBF_ID)
    model = PPO("MlpPolicy", env, n_steps=steps, batch_size=64, seed=0, device="cpu", verbose=0)
    _, callback = model._setup_learn(10**9, None, reset_num_timesteps=True)
    callback.on_training_start(locals(), globals())
    for _ in range(WARM_UP):
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=steps)
    operator.call(model.collect_rollouts, model.env, callback, model.rollout_buffer, steps)


def _events(path: Path) -> dict[str, int]:
    """The event totals of a callgrind output file (its ``events:`` and ``summary:`` or
    ``totals:`` lines)."""
    names, values = None, None
    for line in path.read_text().splitlines():
        if line.startswith("events:"):
            names = line.split()[1:]
        elif line.startswith(("summary:", "totals:")) and values is None:
            values = [int(x) for x in line.split()[1:]]
    if names is None or values is None:
        raise RuntimeError(f"{path} has no events or totals: did callgrind finish?")
    return dict(zip(names, values, strict=True))


def _measure(variant: str, steps: int, folder: Path) -> dict[str, int]:
    out = folder / f"callgrind.{variant}.out"
    command = [
        "valgrind",
        "--tool=callgrind",
        "--cache-sim=yes",
        "--collect-atstart=no",
        "--toggle-collect=_operator_call",
        f"--callgrind-out-file={out}",
        sys.executable,
        __file__,
        "--child",
        variant,
        "--steps",
        str(steps),
    ]
    logger.info("callgrind: %s", variant)
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        tail = "\n".join(done.stderr.splitlines()[-15:])
        raise RuntimeError(f"the {variant} run failed (exit {done.returncode}):\n{tail}")
    return _events(out)


def _table(per_step: dict[str, dict[str, float]]) -> str:
    names = list(next(iter(per_step.values())))
    lines = [
        "| variant | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for variant, events in per_step.items():
        cells = " | ".join(f"{events[n]:,.0f}" for n in names)
        lines.append(f"| {VARIANTS[variant]} | {cells} |")
    for variant, base in BASELINE.items():
        cells = " | ".join(f"{per_step[variant][n] - per_step[base][n]:+,.0f}" for n in names)
        lines.append(f"| {variant} minus {base} | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, help="counted steps (default 256 PPO, 500 vector)")
    parser.add_argument("--out", type=Path, default=Path("results/callgrind"))
    parser.add_argument("--child", choices=list(VARIANTS), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        _child(args.child, args.steps)
        return 0
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if shutil.which("valgrind") is None:
        logger.error("valgrind is not installed: this script runs the steps under callgrind")
        return 2
    steps = {v: args.steps or (500 if v.startswith("vector") else 256) for v in VARIANTS}
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, concurrent.futures.ThreadPoolExecutor(2) as pool:
        futures = {v: pool.submit(_measure, v, steps[v], Path(tmp)) for v in VARIANTS}
        try:
            totals = {v: f.result() for v, f in futures.items()}
        except KeyboardInterrupt:
            logger.error("interrupted: nothing written")
            return 130
    per_step = {v: {n: x / steps[v] for n, x in t.items()} for v, t in totals.items()}
    table = _table(per_step)
    (args.out / "callgrind.json").write_text(
        json.dumps({"steps": steps, "totals": totals, "per_step": per_step}, indent=2) + "\n"
    )
    (args.out / "callgrind.md").write_text(table)
    sys.stdout.write(table)
    logger.info("wrote %s and %s", args.out / "callgrind.json", args.out / "callgrind.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
