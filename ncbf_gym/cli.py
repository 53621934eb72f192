"""The ``ncbf-gym`` command line.

Subcommands::

    ncbf-gym reproduce   [--out DIR]     the paper's Section V: figures, CSV, summary
    ncbf-gym feasibility [--out DIR] [--lead-decel B]   Theorem 2, the exact QPs, the hard part
    ncbf-gym train       [--algo ppo|ppo_lag] [--cost-limit C] [--config F] [--filter NAME]
                         [--timesteps N] [--out DIR]
                         [--seeds N] [--backend local|ray] [--address A]
    ncbf-gym benchmark   [--config F] [--out DIR] [--quick] [--agents ...] [--seeds N]
                         [--backend local|ray] [--address A]
    ncbf-gym record      [--env ID] [--policy P] [--out F.gif|F.mp4] [--seed N]
    ncbf-gym bench       [--quick] [--out DIR] [--backends ...]   speed, with the goal ratios
    ncbf-gym conservatism [--out DIR] [--v0s ...] [--steps N]   the gap each filter keeps

Progress goes to ``logging`` (stderr); the short final summary and the paths written go
to stdout. Bad arguments and any :class:`~ncbf_gym.errors.NCBFError` end with exit code 2
and a one-line message, without a traceback; so does a command that needs an optional
package that is not installed (the message names the extra to install). A ``--backend
ray`` run in which some tasks failed on every attempt writes everything else, lists the
failures and ends with exit code 1.

SIGINT (Ctrl-C) and SIGTERM end every command with one line on stderr ("interrupted;
nothing written to DIR") and exit code 130 / 143: what the unfinished run wrote is deleted
(so is a folder it created), as after an ``NCBFError``. A run owns its ``--out`` folder:
it writes :data:`MANIFEST` there (the command, its arguments, the files written) and
refuses a folder that holds files unless ``--overwrite`` is given and every file there is
listed in an earlier run's manifest; then those files are deleted before the run.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from ncbf_gym import __version__
from ncbf_gym.errors import EXTRAS, ConfigError, MissingExtraError, NCBFError, require_extra
from ncbf_gym.filter.presets import FILTER_DESCRIPTIONS

__all__ = ["main", "run", "build_parser"]

logger = logging.getLogger("ncbf_gym.cli")

PROG = "ncbf-gym"
EXIT_USAGE = 2
"""Exit code of a bad argument or an ``NCBFError``."""
EXIT_INTERRUPTED = 128 + signal.SIGINT
"""Exit code of a run stopped by Ctrl-C (SIGINT): 130."""
EXIT_TERMINATED = 128 + signal.SIGTERM
"""Exit code of a run stopped by SIGTERM: 143."""


def _grid_points(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 2:
        raise argparse.ArgumentTypeError(f"{value} is invalid: expected an integer >= 2")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ncbf-gym`` with its subcommands."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Safe control on adaptive cruise control: the paper's NCBF-CLF-QP.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="log warnings and errors only (no progress)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    rep = sub.add_parser(
        "reproduce",
        help="the paper's Section V experiment: trajectories, summary and Figs. 4-7",
        description=(
            "Run the paper's controller (NCBF and HOCBF, CLF on, u_ref = Fr(v)) from "
            "v(0) in {10, 14, ..., 30} m/s, z(0) = 100 m, lead at 13.89 m/s, for 30 s; "
            "write trajectories.csv, summary.json, config.yaml and the figures."
        ),
    )
    rep.add_argument("--out", type=Path, default=Path("results/reproduce"), help="output directory")
    _add_overwrite(rep)

    feas = sub.add_parser(
        "feasibility",
        help="Theorem 2 against the exact QP feasibility over a (v, z) grid",
        description=(
            "Evaluate Theorem 2's condition and the exact feasibility of the NCBF row with "
            "the input limits, the full paper QP, the guarded QP, the hard part of the "
            "default filter (input limits + upper speed row + sampled guard) and the default "
            "filter over v in [0, 40] m/s, z in [0, 150] m; write feasibility_map.png, "
            "grid.npz and summary.json."
        ),
    )
    feas.add_argument(
        "--out", type=Path, default=Path("results/feasibility"), help="output directory"
    )
    _add_overwrite(feas)
    feas.add_argument(
        "--n-v", type=_grid_points, default=401, help="grid points in v (default 401)"
    )
    feas.add_argument(
        "--n-z", type=_grid_points, default=301, help="grid points in z (default 301)"
    )
    feas.add_argument(
        "--lead-decel",
        type=float,
        default=None,
        help="the sampled guard's declared lead deceleration [m/s^2] (default cd g)",
    )
    _add_train_benchmark(sub)
    _add_record(sub)
    _add_bench(sub)
    _add_conservatism(sub)
    return parser


# ---------------------------------------------------------------------- train, benchmark
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is invalid: expected an integer >= 1")
    return value


def _add_train_benchmark(sub) -> None:
    train = sub.add_parser(
        "train",
        help="train PPO (stable-baselines3) on ACC-v0, with or without a safety filter",
        description=(
            "Train PPO with the block of --env-id in a PPO config (default: the "
            "shipped configs/ppo.yaml); write model.zip, config.yaml (resolved), "
            "train_summary.json and TensorBoard logs (tb/) into --out. Needs the rl extra."
        ),
    )
    train.add_argument(
        "--algo",
        default=None,
        metavar="ALGO",
        help="ppo (stable-baselines3's PPO) or ppo_lag (PPO-Lagrangian: a cost critic and a "
        "Lagrange multiplier against a per-episode cost limit); default: the config's algo "
        "key, else ppo",
    )
    train.add_argument(
        "--cost-limit",
        type=float,
        default=None,
        metavar="C",
        help="ppo_lag only: episode-cost limit (steps with z < a0 per episode), a finite "
        "number >= 0 (default: the config's cost_limit)",
    )
    train.add_argument(
        "--config",
        type=Path,
        default=None,
        help="PPO config YAML (default: configs/ppo.yaml, or configs/ppo_lag.yaml for "
        "--algo ppo_lag)",
    )
    train.add_argument(
        "--filter",
        default=None,
        metavar="NAME",
        help="filter preset (the names of SafetyFilterWrapper(preset=...), the benchmark's "
        "filters and the pre-filtered ids): "
        + "; ".join(f"{name}: {what}" for name, what in FILTER_DESCRIPTIONS.items())
        + " (default: the config's)",
    )
    train.add_argument(
        "--timesteps", type=_positive_int, default=None, help="training steps (default: config's)"
    )
    train.add_argument("--seed", type=int, default=None, help="seed (default: the config's)")
    train.add_argument(
        "--seeds",
        type=_positive_int,
        default=None,
        help="train N runs, seeds SEED..SEED+N-1, into --out/seed_<seed>/ with seeds_summary.json",
    )
    train.add_argument("--env-id", default="ncbf_gym/ACC-v0", help="env id (block of the config)")
    train.add_argument(
        "--out", type=Path, default=None, help="output directory (default results/train/FILTER)"
    )
    _add_overwrite(train)
    _add_backend(train, "seed")

    bench = sub.add_parser(
        "benchmark",
        help="agents x filters x lead scenarios x seeds: episodes.csv, summary.md, plots",
        description=(
            "Run the benchmark grid of a benchmark config (default: the shipped "
            "configs/benchmark.yaml) and write episodes.csv, timing.csv, summary.md, "
            "summary.json, PNG plots and the resolved config.yaml into --out."
        ),
    )
    bench.add_argument("--config", type=Path, default=None, help="benchmark config YAML")
    bench.add_argument(
        "--out", type=Path, default=None, help="output directory (default results/<timestamp>)"
    )
    _add_overwrite(bench)
    bench.add_argument("--quick", action="store_true", help="the config's reduced grid")
    bench.add_argument("--agents", nargs="+", metavar="NAME", help="only these agents")
    bench.add_argument("--filters", nargs="+", metavar="NAME", help="only these filters")
    bench.add_argument("--scenarios", nargs="+", metavar="NAME", help="only these scenarios")
    bench.add_argument("--seeds", type=_positive_int, default=None, help="number of seeds 0..N-1")
    bench.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="local worker processes, or the CPUs of a local Ray instance",
    )
    _add_backend(bench, "(cell, seed) episode")


def _add_backend(parser: argparse.ArgumentParser, task: str) -> None:
    from ncbf_gym.experiments.distributed import BACKENDS  # no Ray import: names only

    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help=f"local: this machine, no Ray; ray: one Ray task per {task} (needs the ray "
        "extra), retried on failure (default %(default)s)",
    )
    parser.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: join a Ray cluster ('auto' on a node of it, or "
        "ray://HEAD:10001); default: start a local Ray instance",
    )


MANIFEST = ".ncbf-gym-run.json"
"""The file in every ``--out`` folder that names the run which wrote it and its files."""


class Terminated(BaseException):
    """Raised in the main thread by the SIGTERM handler of :func:`main`, as Ctrl-C raises
    :class:`KeyboardInterrupt`.

    Attributes:
        signum: The signal's number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signum}")
        self.signum = signum


def _on_sigterm(signum, frame) -> None:
    raise Terminated(signum)


@dataclasses.dataclass
class _Run:
    """The output of the running command: its ``--out`` folder (or file, for ``record``)
    and whether this run created it."""

    command: str
    argv: list[str]
    out: Path | None = None
    created: bool = False
    is_file: bool = False
    file_stat: tuple | None = None


_RUN: _Run | None = None


def _files(folder: Path) -> list[str]:
    """Every file under ``folder`` but the manifest, as sorted POSIX paths relative to it."""
    return sorted(
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if not p.is_dir() and p.relative_to(folder).as_posix() != MANIFEST
    )


def _remove(folder: Path, names: Sequence[str]) -> None:
    """Delete ``names`` (relative to ``folder``), then the sub-folders left empty."""
    for name in names:
        (folder / name).unlink(missing_ok=True)
    subdirs = sorted((p for p in folder.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts))
    for d in subdirs:
        if not any(d.iterdir()):
            d.rmdir()


def _read_manifest(folder: Path) -> dict | None:
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), list):
        return None
    return manifest


def _prepare_out(out: Path, overwrite: bool = False) -> Path:
    """Create the ``--out`` folder, or check that this run may own it.

    A folder that holds files is refused unless ``overwrite`` is set and every file in it
    was written by an earlier run (listed in its :data:`MANIFEST`); then those files are
    deleted first, so two runs' files never mix.

    Raises:
        ConfigError: ``out`` is a file, cannot be created, or holds files this run may
            not replace.
    """
    run = _RUN
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is invalid: it exists and is not a directory")
    created = not out.exists()
    if not created:
        present = _files(out)
        manifest = _read_manifest(out)
        if manifest is None and present:
            raise ConfigError(
                f"--out {str(out)!r} is not empty and no ncbf-gym run wrote it (it has no "
                f"{MANIFEST}), so neither this run nor --overwrite replaces its files: move "
                "them away or choose another --out"
            )
        if manifest is not None:
            if not overwrite:
                raise ConfigError(
                    f"--out {str(out)!r} holds an earlier '{PROG} {manifest.get('command')}' "
                    "run; pass --overwrite to replace that run's files, or choose another --out"
                )
            foreign = sorted(set(present) - set(manifest["files"]))
            if foreign:
                shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise ConfigError(
                    f"--out {str(out)!r} holds {len(foreign)} file(s) that no ncbf-gym run "
                    f"listed in its {MANIFEST} ({shown}); --overwrite replaces only an earlier "
                    "run's files: move them away or choose another --out"
                )
            _remove(out, present)  # those of the manifest that are there, nothing outside
            (out / MANIFEST).unlink(missing_ok=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {str(out)!r} is invalid: cannot create it ({exc})") from exc
    if run is not None:
        run.out, run.created = out, created
    return out


def _finish_run(run: _Run) -> None:
    """Write the manifest of a run that ended normally."""
    if run.out is None or run.is_file:
        return
    manifest = {
        "command": run.command,
        "argv": run.argv,
        "ncbf_gym_version": __version__,
        "files": _files(run.out),
    }
    (run.out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


def _discard_run(run: _Run) -> None:
    """Delete what a run that did not finish wrote (and the folder, if it created it)."""
    if run.out is None:
        return
    if run.is_file:
        if run.out.exists() and _stat(run.out) != run.file_stat:
            run.out.unlink()
        return
    _remove(run.out, _files(run.out))  # the folder was empty or cleared when the run began
    if run.created and not any(run.out.iterdir()):
        run.out.rmdir()


def _stat(path: Path) -> tuple | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size, st.st_ino)


def _add_overwrite(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help=f"replace the files of an earlier run in --out (listed in its {MANIFEST})",
    )


def _write(lines: Sequence[str]) -> None:
    sys.stdout.write("\n".join(lines) + "\n")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from ncbf_gym.experiments.reproduce import reproduce

    out = _prepare_out(args.out, args.overwrite)
    t0 = time.perf_counter()
    experiment, paths = reproduce(out)
    summary = experiment.summary()
    lines = [f"reproduce: {time.perf_counter() - t0:.1f} s, results in {out}"]
    for row in summary["runs"]:
        lines.append(
            f"  {row['barrier']:>5} v0={row['v0']:4.1f} m/s: v(end)={row['final_v']:.3f} m/s, "
            f"z(end)={row['final_z']:.3f} m, min z={row['min_z']:.3f} m, "
            f"min Theta={row['min_Theta']:.4f}, infeasible steps={row['infeasible_steps']}"
        )
    gaps = summary["overall"]["steady_gap"]
    lines.append(
        "  steady gap: "
        + ", ".join(f"{k} {g['min']:.2f}-{g['max']:.2f} m" for k, g in gaps.items())
    )
    check = json.loads(paths["filter_check"].read_text())
    for name, c in check.items():
        lines.append(
            f"  filter check (full throttle, {name}): {c['collisions']}/{c['episodes']} "
            f"episodes collided, {c['violations']} below a0, "
            f"{c['infeasible_steps']} infeasible steps, {c['relaxed_steps']} relaxed steps"
        )
    lines += [f"  wrote {path}" for path in paths.values()]
    _write(lines)
    return 0


def _cmd_feasibility(args: argparse.Namespace) -> int:
    from ncbf_gym.experiments import plots
    from ncbf_gym.experiments.feasibility import feasibility_map
    from ncbf_gym.params import ACCParams

    out = _prepare_out(args.out, args.overwrite)
    t0 = time.perf_counter()
    params = ACCParams()
    logger.info("evaluating the feasibility map on %d x %d points", args.n_v, args.n_z)
    fmap = feasibility_map(params, n_v=args.n_v, n_z=args.n_z, lead_decel=args.lead_decel)
    summary = fmap.summary()
    paths = {
        "map": plots.fig_feasibility(fmap, out / "feasibility_map.png"),
        "grid": out / "grid.npz",
        "summary": out / "summary.json",
        "config": out / "config.yaml",
    }
    np.savez_compressed(paths["grid"], **fmap.arrays())
    paths["summary"].write_text(json.dumps(summary, indent=2) + "\n")
    config = {
        "params": params.to_dict(),
        "grid": {k: summary["grid"][k] for k in ("v_min", "v_max", "n_v", "z_min", "z_max", "n_z")},
        "v_lead": fmap.v_lead,
        "lead_decel": fmap.lead_decel,
    }
    paths["config"].write_text(yaml.safe_dump(config, sort_keys=False))
    for name, path in paths.items():
        logger.debug("wrote %s: %s", name, path)
    t2 = summary["theorem2_vs_exact_input"]
    pos, neg = t2["theta_positive"], t2["theta_negative"]
    hard, new = summary["hard_part_sampled_guard"], summary["default_filter"]
    _write(
        [
            f"feasibility: {time.perf_counter() - t0:.1f} s, {summary['grid']['points']} "
            f"points, results in {out}",
            f"  Theorem 2 vs exact (NCBF row + input limits), theta > 0: "
            f"{pos['agree']}/{pos['points']} agree, {pos['disagree']} disagree",
            f"  theta < 0: {neg['agree']}/{neg['points']} agree, {neg['disagree']} disagree "
            f"(Theorem 2 false, exact true: {neg['theorem2_false_exact_true']}); "
            f"theta = 0 (undefined): {t2['undefined_theta_zero']}",
            f"  hard part of the default filter ({hard['rows']}, lead_decel="
            f"{hard['lead_decel']:g} m/s^2): infeasible at {hard['infeasible_inside']} of "
            f"{hard['inside_safe_set']} points with h_b >= 0, at {hard['infeasible_outside']} "
            f"of {hard['outside_safe_set']} with h_b < 0",
            f"  default filter (implicit NCBF row soft + sampled guard): NCBF row relaxed at "
            f"{new['ncbf_row_relaxed_inside_safe_set']} points with h_b >= 0; feasible "
            f"where the hard part is except at {new['feasible_differs_from_hard_part']}",
            *(f"  wrote {path}" for path in paths.values()),
        ]
    )
    return 0


EXIT_FAILED_TASKS = 1
"""Exit code of a Ray run in which some tasks failed on every attempt (the rest is written)."""


def _cmd_train(args: argparse.Namespace) -> int:
    from ncbf_gym.experiments.distributed import check_backend
    from ncbf_gym.experiments.training import load_ppo_config, train

    require_extra(f"{PROG} train", "stable_baselines3", "torch", "tensorboard")
    check_backend(args.backend, args.address)
    config = load_ppo_config(args.config, env_id=args.env_id, algo=args.algo)
    changes = {}
    if args.cost_limit is not None:
        changes["cost_limit"] = args.cost_limit
    if args.filter is not None:
        changes["filter"] = args.filter
    if args.timesteps is not None:
        changes["n_timesteps"] = args.timesteps
    if args.seed is not None:
        changes["seed"] = args.seed
    config = config.replace(**changes)
    default_out = Path("results/train") / ("" if config.algo == "ppo" else config.algo)
    out = _prepare_out(args.out or default_out / config.filter, args.overwrite)
    if args.seeds is not None or args.backend != "local":
        return _train_seeds(args, config, out)
    result = train(config, out)
    s = result.summary
    lines = [
        f"train: {s['algo']}, {s['timesteps']} steps in {s['wall_time_s']:.1f} s, "
        f"filter={s['filter']}, results in {out}",
        f"  training: {s['episodes']} episodes, {s['collisions']} collisions, "
        f"{s['violations']} steps below a0, intervention rate {s['intervention_rate']:.3f}",
    ]
    if "final_lambda" in s:
        lines.append(
            f"  Lagrangian: cost limit {s['cost_limit']:g} per episode, final lambda "
            f"{s['final_lambda']:.4g}"
        )
    for lead, e in s["final_evaluation"]["leads"].items():
        lines.append(
            f"  evaluation ({lead}, {e['episodes']} episodes): reward {e['mean_reward']:.1f} "
            f"+- {e['std_reward']:.1f}, {e['collisions']} collisions, "
            f"{e['violations']} steps below a0"
        )
    lines += [f"  wrote {path}" for path in result.paths.values()]
    _write(lines)
    return 0


def _train_seeds(args: argparse.Namespace, config, out: Path) -> int:
    from ncbf_gym.experiments.training import train_seeds

    result = train_seeds(config, out, args.seeds or 1, backend=args.backend, address=args.address)
    s = result.summary
    lines = [
        f"train: {config.algo}, {len(result.runs)}/{len(result.seeds)} seeds x "
        f"{config.n_timesteps} steps "
        f"in {result.seconds:.1f} s, filter={config.filter}, backend {args.backend}, "
        f"results in {out}"
    ]
    for r in s["runs"]:
        evals = ", ".join(
            f"{lead} reward {e['mean_reward']:.1f} ({e['collisions']} collisions)"
            for lead, e in r["evaluation"].items()
        )
        lines.append(
            f"  seed {r['seed']}: {r['episodes']} episodes, {r['collisions']} collisions, "
            f"{r['violations']} steps below a0" + (f"; evaluation: {evals}" if evals else "")
        )
    if result.failures:
        lines.append(f"  FAILED: {len(result.failures)} seed(s) failed on every attempt:")
        lines += [f"    {f.describe()}" for f in result.failures]
    lines += [f"  wrote {path}" for path in result.paths.values()]
    _write(lines)
    return EXIT_FAILED_TASKS if result.failures else 0


def _quick_grid(full, args: argparse.Namespace):
    """The config's ``--quick`` grid; a name given with ``--agents``, ``--filters`` or
    ``--scenarios`` that the full grid has but the quick one leaves out is refused with
    the quick grid's names and how to run it."""
    quick = full.quick_grid()
    for flag, names in (
        ("agents", args.agents),
        ("filters", args.filters),
        ("scenarios", args.scenarios),
    ):
        have, everything = list(getattr(quick, flag)), list(getattr(full, flag))
        left_out = [n for n in names or () if n not in have and n in everything]
        if left_out:
            raise ConfigError(
                f"--{flag} {' '.join(left_out)} is not in the --quick grid, whose {flag} are "
                f"{have}; run it without --quick (e.g. {PROG} benchmark --{flag} "
                f"{' '.join(left_out)} --seeds 2) or add it to quick.{flag} of a config"
            )
    return quick


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from ncbf_gym.experiments.benchmark import load_benchmark_config, run_benchmark
    from ncbf_gym.experiments.distributed import check_backend

    check_backend(args.backend, args.address)
    config = load_benchmark_config(args.config)
    if args.quick:
        config = _quick_grid(config, args)
    config = config.select(
        agents=args.agents, filters=args.filters, scenarios=args.scenarios, seeds=args.seeds
    )
    if args.workers is not None:
        config = config.replace(workers=args.workers)
    out = _prepare_out(args.out or Path("results") / time.strftime("%Y%m%d-%H%M%S"), args.overwrite)
    result = run_benchmark(config, out, backend=args.backend, address=args.address)
    lines = [
        f"benchmark: {len(result.rows)} episodes ({result.cells} cells x "
        f"{len(config.seeds)} seeds) in {result.seconds:.1f} s, backend {args.backend}, "
        f"results in {out}",
        *(f"  {line}" for line in result.headline()),
        *(f"  wrote {path}" for path in result.paths.values()),
    ]
    _write(lines)
    return EXIT_FAILED_TASKS if result.failures else 0


# ---------------------------------------------------------------------- record
def _env_kwarg(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: expected KEY=VALUE")
    try:
        return key, yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE is not YAML ({exc})") from None


def _scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value} is invalid: expected a factor in (0, 1]")
    return value


def _add_record(sub) -> None:
    from ncbf_gym.experiments.video import POLICIES

    rec = sub.add_parser(
        "record",
        help="run one episode with rendering and save it as an animated GIF or an MP4",
        description=(
            "Make --env with render_mode='rgb_array', drive one episode with --policy and "
            "save the frames (one per step, captioned with t, v, z, v_lead and the filter's "
            "active constraint) to --out; .gif needs only Pillow, .mp4 an ffmpeg plugin of "
            "imageio (imageio-ffmpeg or av)."
        ),
    )
    rec.add_argument(
        "--env",
        default="ncbf_gym/ACCHighway-NCBF-v0",
        help="registered env id (default %(default)s)",
    )
    rec.add_argument(
        "--policy", choices=POLICIES, default="full_throttle", help="policy (default %(default)s)"
    )
    rec.add_argument(
        "--out", type=Path, default=Path("results/record/episode.gif"), help="output .gif or .mp4"
    )
    rec.add_argument("--seed", type=int, default=0, help="seed of the reset and the policy")
    rec.add_argument(
        "--set",
        dest="env_kwargs",
        type=_env_kwarg,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="gym.make keyword argument, VALUE in YAML (repeatable), e.g. lead=stop_and_go",
    )
    rec.add_argument(
        "--steps",
        type=_positive_int,
        default=None,
        help="stop after N steps (default: episode end)",
    )
    rec.add_argument(
        "--every", type=_positive_int, default=1, help="keep every N-th frame (default 1)"
    )
    rec.add_argument("--scale", type=_scale, default=1.0, help="resize factor in (0, 1]")
    rec.add_argument("--no-captions", action="store_true", help="no text on the frames")


def _cmd_record(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from ncbf_gym.experiments.video import check_video_path, record_episode, save_video

    require_extra(f"{PROG} record", "imageio")  # before the episode, as the MP4 plugin
    check_video_path(args.out)  # before the episode: an MP4 without ffmpeg fails at once
    if _RUN is not None:  # an interrupted run removes the file it began to write
        _RUN.out, _RUN.is_file, _RUN.file_stat = args.out, True, _stat(args.out)
    kwargs = dict(args.env_kwargs)
    try:
        env = gym.make(args.env, render_mode="rgb_array", **kwargs)
    except gym.error.Error as exc:
        raise ConfigError(f"--env {args.env!r} is invalid: {exc}") from exc
    try:
        episode = record_episode(
            env, args.policy, args.seed, max_steps=args.steps, captions=not args.no_captions
        )
    finally:
        env.close()
    path = save_video(episode.frames, args.out, episode.fps, every=args.every, scale=args.scale)
    s = episode.summary()
    end = "collision" if s["terminated"] else "time limit" if s["truncated"] else "--steps"
    _write(
        [
            f"record: {args.env}, policy {args.policy}, seed {args.seed}: {s['steps']} steps "
            f"(ended by {end}), return {s['total_reward']:.1f}",
            f"  min gap {s['min_gap']:.2f} m, {s['violations']} steps below a0, "
            f"{s['interventions']} interventions, {s['infeasible']} infeasible steps",
            f"  wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {s['frames']} frames)",
        ]
    )
    return 0


_COMMANDS = {
    "reproduce": _cmd_reproduce,
    "feasibility": _cmd_feasibility,
    "train": _cmd_train,
    "benchmark": _cmd_benchmark,
}
_COMMANDS["record"] = _cmd_record


# ---------------------------------------------------------------------- bench
def _add_bench(sub) -> None:
    bench = sub.add_parser(
        "bench",
        help="speed of the filter backends, the environments and PPO, with the goal ratios",
        description=(
            "Measure per-call latency and error of every filter backend, env-steps/s of the "
            "scalar, SyncVectorEnv and ACCVectorEnv environments with and without the "
            "filter, and PPO env-steps/s with and without it; write bench.json and bench.md."
        ),
    )
    bench.add_argument("--quick", action="store_true", help="a reduced run (under a minute)")
    bench.add_argument("--out", type=Path, default=Path("results/bench"), help="output directory")
    _add_overwrite(bench)
    bench.add_argument(
        "--backends",
        nargs="+",
        metavar="NAME",
        default=None,
        help="filter backends to measure (default: every installed one)",
    )
    bench.add_argument("--no-ppo", action="store_true", help="skip the PPO measurement")
    bench.add_argument(
        "--peers",
        action="store_true",
        help="also measure against the peers, in the same run: gymnax Pendulum-v1 and "
        "MountainCarContinuous-v0 (jit(vmap)), cbfpy's ACC controller (jit, jit(vmap)), "
        "gym.make(Pendulum-v1), and the memory at 262,144 envs (needs the peers extra; "
        "with --quick: small sizes)",
    )
    bench.add_argument(
        "--solver-table",
        action="store_true",
        help="instead of the speed run: each numeric solver's max violation and failure rate "
        "on --table-states states of the QP, scaled and in newtons (solver_table.md/.json)",
    )
    bench.add_argument(
        "--table-states",
        type=_positive_int,
        default=10_000,
        metavar="N",
        help="states of --solver-table (default 10000)",
    )
    bench.add_argument(
        "--soak",
        type=_positive_int,
        default=None,
        metavar="N",
        help="instead of the speed run: N filtered env-steps of random policies and random "
        "leads per run (soak.json/.md): leads within the ego's braking cd g behind the "
        "default filter (NCBF + sampled guard), the former default (NCBF + braking guard) "
        "and the paper's NCBF; leads braking at 1.05-2.5 cd g behind the default filter "
        "with the default declaration (cd g), with the declared --lead-decel, and behind "
        "the former default",
    )
    bench.add_argument(
        "--soak-envs",
        type=_positive_int,
        default=1024,
        metavar="N",
        help="environments per round of --soak (default 1024)",
    )
    bench.add_argument(
        "--lead-decel",
        type=float,
        default=None,
        metavar="A",
        help="declared lead deceleration [m/s^2] of --soak's emergency-braking run: the "
        "filter's lead_decel and the safe set of its starts (default 2.5 cd g = 9.81, the "
        "hardest braking of its leads; a finite value > 0)",
    )


def _cmd_bench_extras(args: argparse.Namespace, out: Path) -> int:
    """``--solver-table`` and ``--soak``: write their reports into ``out``."""
    import json

    lines = []
    if args.solver_table:
        from ncbf_gym.experiments.solver_table import solver_table, solver_table_markdown

        table = solver_table(args.table_states)
        command = f"ncbf-gym bench --solver-table --table-states {args.table_states}"
        (out / "solver_table.json").write_text(json.dumps(table, indent=2) + "\n")
        (out / "solver_table.md").write_text(solver_table_markdown(table, command))
        lines.append(f"solver table: {table['states']} states, {table['seconds']:.0f} s")
        for key, r in table["results"].items():
            lines.append(
                f"  {key}: failure rate {100.0 * r['failure_rate']:.2f} %, "
                f"max violation {r['max_violation_N']:.3g} N"
            )
        lines += [f"  wrote {out / 'solver_table.md'}", f"  wrote {out / 'solver_table.json'}"]
    if args.soak is not None:
        from ncbf_gym.experiments.soak import check_lead_decel, run_soak, soak_runs, write_soak

        if args.lead_decel is not None:  # before the first run
            check_lead_decel(args.lead_decel, "ncbf-gym bench --lead-decel")
        t0 = time.perf_counter()
        runs = soak_runs(args.lead_decel)
        results = [run_soak(args.soak, num_envs=args.soak_envs, **kw) for kw in runs]
        paths = write_soak(results, out)
        for res in results:
            lines.append(
                f"soak {res['capability']} capability, barrier={res['filter']['barrier']}, "
                f"guard={res['filter']['guard']}, "
                f"lead_decel={res['lead_decel']:.4g} m/s^2: {res['env_steps']} env-steps, "
                f"{res['collisions']} collisions, {res['violations']} steps below a0, "
                f"{res['infeasible']} infeasible, {res['fallbacks']} fallbacks, "
                f"{res['relaxed']} relaxed, {res['solver_faults']} solver faults "
                f"({res['seconds']:.1f} s)"
            )
            sd = res["sampled_data"]
            if sd["env_steps"]:
                lines.append(
                    f"  between samples ({sd['env_steps']} steps): min gap {sd['min_z']:.3f} m, "
                    f"min Theta {sd['min_theta']:.4g}, min h_b ({sd['guard']}) "
                    f"{sd['min_guard']:.4f} m"
                )
        lines.append(f"  soak wall time {time.perf_counter() - t0:.1f} s")
        lines += [f"  wrote {path}" for path in paths.values()]
    _write(lines)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    import dataclasses

    from ncbf_gym.experiments.bench import BenchConfig, run_bench, write_bench

    if args.lead_decel is not None and args.soak is None:
        raise ConfigError(f"--lead-decel {args.lead_decel!r} applies only to --soak N")
    if args.peers:
        if args.solver_table or args.soak is not None:
            raise ConfigError("--peers applies to the speed run, not to --solver-table or --soak")
        from ncbf_gym.experiments.peers import PEER_MODULES

        require_extra(f"{PROG} bench --peers", *PEER_MODULES)  # before anything is written
    out = _prepare_out(args.out, args.overwrite)
    if args.solver_table or args.soak is not None:
        return _cmd_bench_extras(args, out)
    cfg = BenchConfig.quick() if args.quick else BenchConfig()
    if args.no_ppo:
        cfg = dataclasses.replace(cfg, ppo_timesteps=0)
    if args.peers:
        from ncbf_gym.experiments.peers import PeersConfig, run_peers_bench, write_peers_bench

        peers_cfg = PeersConfig.quick() if args.quick else PeersConfig()
        result = run_peers_bench(cfg, peers_cfg, backends=args.backends)
        paths = write_peers_bench(result, out)
    else:
        result = run_bench(cfg, backends=args.backends)
        paths = write_bench(result, out)
    lines = [f"bench: {result['seconds']:.0f} s, results in {out}"]
    for name, goal in result["goals"].items():
        value = result["ratios"][name]
        shown = "not measured" if value is None else f"{value:.3g}"
        if goal.get("interval") is not None:  # a paired ratio's interval of its median
            shown += " [{:.3g}, {:.3g}]".format(*goal["interval"])
        lines.append(
            f"  {goal['meaning']}: {shown} ({goal['op']} {goal['bound']:g}: {goal['verdict']})"
        )
    if "skipped" in result["ppo"] and not args.no_ppo:
        lines.append(f"  PPO not measured: {result['ppo']['skipped']}")
    lines += [f"  wrote {path}" for path in paths.values()]
    _write(lines)
    return 0


_COMMANDS["bench"] = _cmd_bench


# ---------------------------------------------------------------------- conservatism
def _add_conservatism(sub) -> None:
    from ncbf_gym.experiments.conservatism import DEFAULT_STEPS, DEFAULT_V0S

    cons = sub.add_parser(
        "conservatism",
        help="the gap each filter keeps: full throttle behind the paper's constant lead",
        description=(
            "Run a full-throttle policy from each --v0s (z0 = 100 m) behind a lead at "
            "13.89 m/s, once behind every filter preset but none, and report per filter the "
            "minimum gap, the steady gap (and the steps to settle), steps below a0, "
            "collisions, fallbacks and relaxed steps; write conservatism.json, "
            "conservatism.md and conservatism.png (gap against time from v0 = 25 m/s)."
        ),
    )
    cons.add_argument(
        "--out", type=Path, default=Path("results/conservatism"), help="output directory"
    )
    _add_overwrite(cons)
    cons.add_argument(
        "--v0s",
        type=float,
        nargs="+",
        default=list(DEFAULT_V0S),
        metavar="V0",
        help="start speeds in [0, 30] m/s (default %(default)s)",
    )
    cons.add_argument(
        "--steps",
        type=_positive_int,
        default=DEFAULT_STEPS,
        help="steps per run (default %(default)s; settling can take over 1,200)",
    )


def _cmd_conservatism(args: argparse.Namespace) -> int:
    from ncbf_gym.experiments.conservatism import (
        DEFAULT_STEPS,
        DEFAULT_V0S,
        run_conservatism,
        write_conservatism,
    )

    out = _prepare_out(args.out, args.overwrite)
    command = "ncbf-gym conservatism"
    if list(args.v0s) != list(DEFAULT_V0S):
        command += " --v0s " + " ".join(f"{v:g}" for v in args.v0s)
    if args.steps != DEFAULT_STEPS:
        command += f" --steps {args.steps}"
    result = run_conservatism(args.v0s, args.steps)
    paths = write_conservatism(result, out, command)
    s = result.summary
    n = len(s["setting"]["v0s"])
    lines = [
        f"conservatism: {len(s['filters'])} filters x {n} starts x up to "
        f"{s['setting']['steps']} steps in {s['seconds']:.1f} s, results in {out}",
        f"  one sample period at the lead's speed: v_lead dt = {s['sample_margin']:.3f} m",
    ]
    for name, f in s["filters"].items():
        steady = (
            "none settled"
            if f["steady_gap_max"] is None
            else f"{f['steady_gap_max']:.4f} m ({f['settled_runs']}/{n} settled, "
            f"<= {f['settle_steps_max']} steps)"
        )
        lines.append(
            f"  {name}: min gap {f['min_gap']:.4f} m, steady gap {steady}, "
            f"{f['collisions']} collisions, {f['below_a0']} steps below a0, "
            f"{f['fallbacks']} fallbacks, {f['relaxed']} relaxed"
        )
    lines += [f"  wrote {path}" for path in paths.values()]
    _write(lines)
    return 0


_COMMANDS["conservatism"] = _cmd_conservatism


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ncbf-gym`` with ``argv`` (default ``sys.argv[1:]``).

    Args:
        argv: The arguments, without the program name.

    Returns:
        The exit code: 0 on success, 2 on a bad argument or an ``NCBFError``
        (``--help`` and ``--version`` return 0).
    """
    global _RUN
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed the usage and the message
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    # Progress of ncbf_gym at INFO; other libraries (matplotlib, ...) only at WARNING.
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("ncbf_gym").setLevel(logging.WARNING if args.quiet else logging.INFO)
    run = _RUN = _Run(args.command, list(sys.argv[1:] if argv is None else argv))
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: SIGTERM keeps its handler
        previous = None
    try:
        return _run_command(args, run)
    finally:
        _RUN = None
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run_command(args: argparse.Namespace, run: _Run) -> int:
    """Run the command of ``args``: write its manifest if it ends normally; on an error or
    an interrupt delete what it wrote and say so in one line."""
    try:
        try:
            code = _COMMANDS[args.command](args)
        except BaseException:
            if run.out is not None:  # what an unfinished run wrote is removed, not left half
                with _signals_ignored():
                    _discard_run(run)
            raise
        with _signals_ignored():
            _finish_run(run)
        return code
    except (KeyboardInterrupt, Terminated) as exc:
        signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
        kept = "nothing written" if run.out is None else f"nothing written to {run.out}"
        sys.stderr.write(f"{PROG} {args.command}: interrupted; {kept}\n")
        return EXIT_TERMINATED if signum == signal.SIGTERM else EXIT_INTERRUPTED
    except NCBFError as exc:
        sys.stderr.write(f"{PROG} {args.command}: error: {exc}\n")
        return EXIT_USAGE
    except ImportError as exc:  # an optional package missing where no check caught it
        missing = (exc.name or "").split(".")[0]
        if missing not in EXTRAS:
            raise
        sys.stderr.write(
            f"{PROG} {args.command}: error: {MissingExtraError(f'{PROG} {args.command}', missing)}"
            "\n"
        )
        return EXIT_USAGE


@contextlib.contextmanager
def _signals_ignored():
    """Ignore SIGINT and SIGTERM meanwhile (a second Ctrl-C must not stop the clean-up)."""
    try:
        saved = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread
        saved = {}
    try:
        yield
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)


def run() -> None:
    """The ``ncbf-gym`` program: :func:`main` on ``sys.argv``, its code as the exit code.

    After an interrupt (codes 130 and 143) the run is already discarded and said so; the
    process then ends at once with that code (``os._exit``, after flushing stdout and
    stderr). Through a normal interpreter exit the process once died by SIGINT instead
    (the interrupt test of ``train`` in CI: the line printed, then exit status -2), which
    is what CPython does at exit when it has recorded a KeyboardInterrupt as unhandled;
    the likely cause, not pinned down, is a KeyboardInterrupt raised inside code that a C
    extension ran, before :func:`main` caught it.
    """
    code = main()
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
