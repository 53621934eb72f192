"""The ``ncbf-gym`` command line.

Subcommands::

    ncbf-gym reproduce   [--out DIR]     the paper's Section V: figures, CSV, summary
    ncbf-gym feasibility [--out DIR]     Theorem 2 against the exact QP over (v, z)

Progress goes to ``logging`` (stderr); the short final summary and the paths written go
to stdout. Bad arguments and any :class:`~ncbf_gym.errors.NCBFError` end with exit code 2
and a one-line message, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from ncbf_gym import __version__
from ncbf_gym.errors import ConfigError, NCBFError

__all__ = ["main", "build_parser"]

logger = logging.getLogger("ncbf_gym.cli")

PROG = "ncbf-gym"
EXIT_USAGE = 2
"""Exit code of a bad argument or an ``NCBFError``."""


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

    feas = sub.add_parser(
        "feasibility",
        help="Theorem 2 against the exact QP feasibility over a (v, z) grid",
        description=(
            "Evaluate Theorem 2's condition and the exact feasibility of the NCBF row with "
            "the input limits, the full paper QP and the guarded QP over v in [0, 40] m/s, "
            "z in [0, 150] m; write feasibility_map.png, grid.npz and summary.json."
        ),
    )
    feas.add_argument(
        "--out", type=Path, default=Path("results/feasibility"), help="output directory"
    )
    feas.add_argument(
        "--n-v", type=_grid_points, default=401, help="grid points in v (default 401)"
    )
    feas.add_argument(
        "--n-z", type=_grid_points, default=301, help="grid points in z (default 301)"
    )
    return parser


def _prepare_out(out: Path) -> Path:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is invalid: it exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {str(out)!r} is invalid: cannot create it ({exc})") from exc
    return out


def _write(lines: Sequence[str]) -> None:
    sys.stdout.write("\n".join(lines) + "\n")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from ncbf_gym.reproduce import reproduce

    out = _prepare_out(args.out)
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
            f"{c['infeasible_steps']} infeasible steps"
        )
    lines += [f"  wrote {path}" for path in paths.values()]
    _write(lines)
    return 0


def _cmd_feasibility(args: argparse.Namespace) -> int:
    from ncbf_gym import plots
    from ncbf_gym.feasibility import feasibility_map
    from ncbf_gym.params import ACCParams

    out = _prepare_out(args.out)
    t0 = time.perf_counter()
    params = ACCParams()
    logger.info("evaluating the feasibility map on %d x %d points", args.n_v, args.n_z)
    fmap = feasibility_map(params, n_v=args.n_v, n_z=args.n_z)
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
    }
    paths["config"].write_text(yaml.safe_dump(config, sort_keys=False))
    for name, path in paths.items():
        logger.info("wrote %s: %s", name, path)
    t2 = summary["theorem2_vs_exact_input"]
    pos, neg = t2["theta_positive"], t2["theta_negative"]
    _write(
        [
            f"feasibility: {time.perf_counter() - t0:.1f} s, {summary['grid']['points']} "
            f"points, results in {out}",
            f"  Theorem 2 vs exact (NCBF row + input limits), theta > 0: "
            f"{pos['agree']}/{pos['points']} agree, {pos['disagree']} disagree",
            f"  theta < 0: {neg['agree']}/{neg['points']} agree, {neg['disagree']} disagree "
            f"(Theorem 2 false, exact true: {neg['theorem2_false_exact_true']}); "
            f"theta = 0 (undefined): {t2['undefined_theta_zero']}",
            *(f"  wrote {path}" for path in paths.values()),
        ]
    )
    return 0


_COMMANDS = {"reproduce": _cmd_reproduce, "feasibility": _cmd_feasibility}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ncbf-gym`` with ``argv`` (default ``sys.argv[1:]``).

    Args:
        argv: The arguments, without the program name.

    Returns:
        The exit code: 0 on success, 2 on a bad argument or an ``NCBFError``
        (``--help`` and ``--version`` return 0).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed the usage and the message
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    # Progress of ncbf_gym at INFO; other libraries (matplotlib, ...) only at WARNING.
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("ncbf_gym").setLevel(logging.WARNING if args.quiet else logging.INFO)
    try:
        return _COMMANDS[args.command](args)
    except NCBFError as exc:
        sys.stderr.write(f"{PROG} {args.command}: error: {exc}\n")
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
