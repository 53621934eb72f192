"""How much distance each filter costs: ``ncbf-gym conservatism``.

Behind the paper's lead (constant speed ``params.vf`` = 13.89 m/s, ``lead="constant"``)
a full-throttle policy (action +1) starts from each speed of ``v0s`` at the paper's gap
``z0 = params.z0`` = 100 m, once behind every filter preset of
:data:`~ncbf_gym.filter.presets.FILTERS` except ``none``. Each filter lets the ego
close in until its constraint binds; where it then holds the gap is the filter's
conservatism. Per filter and start the experiment reports:

* the smallest gap of the run [m] (a collision ends the run: ``z <= 0``);
* the steady gap [m]: the gap at the end of a run that has settled, i.e. a run in which
  ``|z_k - z_(k-1)| <`` :data:`GAP_TOL` and ``|v_k - v_lead| <`` :data:`SPEED_TOL` hold
  at every step from the settle step ``k`` to the end (it can take more than a thousand
  steps, hence the default of :data:`DEFAULT_STEPS`); ``None`` for a run that collided
  or did not settle;
* the steps that end with ``z < a0``, and the steps where the filter's fallback was
  applied, its QP was infeasible or its barrier row was relaxed, read from the safety
  record (:mod:`ncbf_gym.filter.record`).

For comparison it gives the analytic margin of one sample period at the lead's speed,
``v_lead dt`` [m]: the sampled-data guard must leave room for the distance closed before
the next sample, so its steady gap is ``a0`` plus about that.

All starts of one filter run as one :class:`~ncbf_gym.envs.vector.ACCVectorEnv` behind a
:class:`~ncbf_gym.wrappers.VectorSafetyFilterWrapper` (one environment per ``v0``), the
same filter and numbers as :class:`~ncbf_gym.wrappers.SafetyFilterWrapper` per env.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ncbf_gym import barriers
from ncbf_gym.envs.task import GAP_RANGE, V0_RANGE
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments.bench import write_json_markdown
from ncbf_gym.filter import record
from ncbf_gym.filter.presets import FILTER_LABELS, FILTERS
from ncbf_gym.params import ACCParams
from ncbf_gym.wrappers import VectorSafetyFilterWrapper

__all__ = [
    "FILTER_NAMES",
    "DEFAULT_V0S",
    "DEFAULT_STEPS",
    "GAP_TOL",
    "SPEED_TOL",
    "PLOT_V0",
    "ConservatismResult",
    "settle_step",
    "run_conservatism",
    "conservatism_markdown",
    "plot_gaps",
    "write_conservatism",
]

logger = logging.getLogger(__name__)

FILTER_NAMES = tuple(name for name, preset in FILTERS.items() if preset is not None)
"""The filter presets of the experiment: every one of :data:`FILTERS` but ``none``."""
DEFAULT_V0S = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
"""Start speeds [m/s]."""
DEFAULT_STEPS = 5000
"""Steps per run (500 s at dt = 0.1 s); the slowest filter settles after about 1,230."""
MAX_STEPS = 1_000_000
"""Largest ``steps`` accepted."""
GAP_TOL = 1e-9
"""[m]: settled while the gap changes by less than this per step..."""
SPEED_TOL = 1e-9
"""[m/s]: ... and the ego's speed is this close to the lead's."""
PLOT_V0 = 25.0
"""Start speed [m/s] of the plot's runs (the nearest of ``v0s``)."""


@dataclass(frozen=True)
class ConservatismResult:
    """What :func:`run_conservatism` measured.

    Attributes:
        summary: The JSON-ready report (see :func:`run_conservatism`).
        v0s: The start speeds [m/s], one per run of each filter.
        gaps: Per filter, the gap after each step, shape ``(steps + 1, len(v0s))`` [m]
            (row 0 the start; NaN after a collision).
        dt: The control period [s].
    """

    summary: dict[str, Any]
    v0s: np.ndarray
    gaps: dict[str, np.ndarray]
    dt: float


def settle_step(z: np.ndarray, v: np.ndarray, v_lead: np.ndarray) -> int | None:
    """The first step from which the run stays settled to its end, or ``None``.

    Step ``k`` is settled when ``|z_k - z_(k-1)| <`` :data:`GAP_TOL` and
    ``|v_k - v_lead_k| <`` :data:`SPEED_TOL`.

    Args:
        z: Gaps ``z_0 .. z_n`` of one run [m].
        v: Ego speeds ``v_0 .. v_n`` [m/s].
        v_lead: Lead speeds ``v_lead_0 .. v_lead_n`` [m/s].

    Returns:
        The smallest ``k`` in ``1..n`` such that steps ``k..n`` are all settled; ``None``
        when step ``n`` is not (or the run has no step, or a value is not finite).
    """
    z, v, v_lead = (np.asarray(x, dtype=np.float64) for x in (z, v, v_lead))
    with np.errstate(invalid="ignore"):
        ok = (np.abs(np.diff(z)) < GAP_TOL) & (np.abs(v[1:] - v_lead[1:]) < SPEED_TOL)
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return int(bad[-1]) + 2 if bad.size else 1


def _check_args(
    v0s: Any, steps: Any, z0: Any, filters: Any, params: ACCParams
) -> tuple[np.ndarray, int, float, tuple[str, ...]]:
    """The arguments of :func:`run_conservatism`, checked (``ConfigError`` naming them)."""
    lo, hi = V0_RANGE
    if isinstance(v0s, (str, bytes)) or not isinstance(v0s, Sequence | np.ndarray):
        raise ConfigError(
            f"conservatism: v0s={v0s!r} is invalid: expected a sequence of speeds in "
            f"[{lo:g}, {hi:g}] m/s"
        )
    values = list(v0s)
    if not values:
        raise ConfigError("conservatism: v0s is empty: expected at least one start speed [m/s]")
    for x in values:
        real = not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating))
        if not (real and math.isfinite(float(x)) and lo <= float(x) <= hi):
            raise ConfigError(
                f"conservatism: v0={x!r} is invalid: expected a speed in [{lo:g}, {hi:g}] m/s"
            )
    if (
        isinstance(steps, bool)
        or not isinstance(steps, (int, np.integer))
        or not 1 <= steps <= MAX_STEPS
    ):
        raise ConfigError(
            f"conservatism: steps={steps!r} is invalid: expected an integer in [1, {MAX_STEPS}]"
        )
    z0 = params.z0 if z0 is None else z0
    if (
        isinstance(z0, bool)
        or not isinstance(z0, (int, float, np.integer, np.floating))
        or not (math.isfinite(float(z0)) and 0.0 < float(z0) <= GAP_RANGE)
    ):
        raise ConfigError(
            f"conservatism: z0={z0!r} is invalid: expected a gap in (0, {GAP_RANGE:g}] m"
        )
    if isinstance(filters, str) or not isinstance(filters, Sequence) or not filters:
        raise ConfigError(
            f"conservatism: filters={filters!r} is invalid: expected a non-empty sequence of "
            f"{list(FILTER_NAMES)}"
        )
    for name in filters:
        if not isinstance(name, str) or name not in FILTER_NAMES:
            raise ConfigError(
                f"conservatism: unknown filter {name!r}; valid choices are {list(FILTER_NAMES)}"
            )
    return np.array([float(x) for x in values]), int(steps), float(z0), tuple(filters)


_TOTALS = {
    "below_a0": record.EPISODE_VIOLATIONS,
    "fallbacks": record.EPISODE_FALLBACKS,
    "infeasible": record.EPISODE_INFEASIBLE,
    "relaxed": record.EPISODE_RELAXED,
}
"""Per-run counts [steps] and the episode totals of the record they come from."""


def _run_filter(
    name: str, v0s: np.ndarray, steps: int, z0: float, params: ACCParams
) -> tuple[dict[str, Any], np.ndarray]:
    """One filter from every start: its report and its gaps ``(steps + 1, n)`` [m]."""
    n = v0s.size
    env = VectorSafetyFilterWrapper(
        ACCVectorEnv(n, lead="constant", params=params, max_episode_steps=steps), preset=name
    )
    try:
        env.reset(seed=0, options={"v0": v0s, "z0": z0})
        inner = env.unwrapped
        shape = (steps + 1, n)
        gaps, speeds, leads = np.full(shape, np.nan), np.full(shape, np.nan), np.full(shape, np.nan)
        gaps[0], speeds[0], leads[0] = inner.acc_states[1], inner.acc_states[0], inner.acc_states[2]
        totals = {key: np.zeros(n, dtype=np.int64) for key in _TOTALS}
        alive = np.ones(n, dtype=bool)
        collided_at = np.full(n, -1, dtype=np.int64)
        full_throttle = np.ones((n, 1), dtype=np.float32)
        for k in range(1, steps + 1):
            _, _, terminated, _, info = env.step(full_throttle)
            v, z, v_lead = inner.acc_states
            gaps[k] = np.where(alive, z, np.nan)
            speeds[k] = np.where(alive, v, np.nan)
            leads[k] = np.where(alive, v_lead, np.nan)
            for key, field in _TOTALS.items():  # the record's episode totals, while alive
                totals[key] = np.where(alive, record.read(info, field), totals[key])
            hit = alive & terminated
            collided_at[hit] = k
            alive &= ~terminated
            if not alive.any():
                break
    finally:
        env.close()
    runs = []
    for j in range(n):
        k_settle = settle_step(gaps[:, j], speeds[:, j], leads[:, j])
        steady = None if k_settle is None else float(gaps[-1, j])
        runs.append(
            {
                "v0": float(v0s[j]),
                "min_gap": float(np.nanmin(gaps[:, j])),
                "collided": bool(collided_at[j] >= 0),
                "collision_step": int(collided_at[j]) if collided_at[j] >= 0 else None,
                "steady_gap": steady,
                "settle_step": k_settle,
                "settle_time": None if k_settle is None else k_settle * params.dt,
                "drift_after_settling": None
                if k_settle is None
                else float(np.max(np.abs(gaps[k_settle:, j] - gaps[-1, j]))),
                **{key: int(totals[key][j]) for key in _TOTALS},
            }
        )
    return _filter_summary(name, runs, params), gaps


def _filter_summary(name: str, runs: list[dict[str, Any]], params: ACCParams) -> dict[str, Any]:
    """One filter's totals over its runs."""
    settled = [r for r in runs if r["steady_gap"] is not None]
    steady = [r["steady_gap"] for r in settled]
    steady_max = max(steady) if steady else None
    return {
        "filter": name,
        "label": FILTER_LABELS[name],
        "preset": dict(FILTERS[name]),
        "runs": runs,
        "min_gap": min(r["min_gap"] for r in runs),
        "steady_gap_max": steady_max,
        "steady_gap_min": min(steady) if steady else None,
        "steady_above_a0": None if steady_max is None else steady_max - params.a0,
        "settled_runs": len(settled),
        "settle_steps_max": max((r["settle_step"] for r in settled), default=None),
        "collisions": sum(r["collided"] for r in runs),
        "collided_v0s": [r["v0"] for r in runs if r["collided"]],
        **{key: sum(r[key] for r in runs) for key in _TOTALS},
    }


def run_conservatism(
    v0s: Sequence[float] = DEFAULT_V0S,
    steps: int = DEFAULT_STEPS,
    *,
    z0: float | None = None,
    filters: Sequence[str] = FILTER_NAMES,
    params: ACCParams | dict | None = None,
) -> ConservatismResult:
    """Run full throttle behind the paper's constant lead for each filter and start.

    Args:
        v0s: Start speeds [m/s], each in [0, 30]; one run per speed and filter.
        steps: Steps per run (a run that collides ends there).
        z0: Start gap [m]; default ``params.z0`` (100 m, the paper's).
        filters: Presets of :data:`FILTER_NAMES`.
        params: Model parameters (the lead's speed is ``params.vf``).

    Returns:
        A :class:`ConservatismResult` whose ``summary`` holds the setting (``v_lead``
        [m/s], ``dt`` [s], ``a0`` [m], ``z0`` [m], ``steps``, ``v0s``, the tolerances,
        and ``start_h_b`` [m]: the sampled guard's ``h_b`` at each start, negative outside
        its safe set, where the guarded filters brake at the limit on the first step),
        ``sample_margin`` = ``v_lead dt`` [m] and ``a0_plus_sample_margin`` [m], and per
        filter (``filters``, in order): ``min_gap`` [m] over its runs, ``steady_gap_max``
        and ``steady_gap_min`` [m] over the settled runs (``None`` if none settled),
        ``steady_above_a0`` [m], ``settled_runs``, ``settle_steps_max``, ``collisions``
        and ``collided_v0s``, ``below_a0``, ``fallbacks``, ``infeasible`` and ``relaxed``
        [steps, summed over the runs], and ``runs``: the same per start (with
        ``settle_step``, ``settle_time`` [s], ``collision_step`` and
        ``drift_after_settling`` [m], the largest change of the gap after settling).

    Raises:
        ConfigError: An invalid argument (the message names it).
    """
    params = ACCParams.coerce(params)
    v0_arr, steps, z0, filters = _check_args(v0s, steps, z0, filters, params)
    v_lead = params.vf  # [m/s] the "constant" lead's speed
    summary: dict[str, Any] = {
        "setting": {
            "lead": "constant",
            "v_lead": v_lead,
            "policy": "full throttle (action +1)",
            "v0s": v0_arr.tolist(),
            "z0": z0,
            "steps": steps,
            "dt": params.dt,
            "a0": params.a0,
            "gap_tol": GAP_TOL,
            "speed_tol": SPEED_TOL,
            "start_h_b": barriers.sampled_guard(v0_arr, z0, v_lead, params).h.tolist(),
        },
        "sample_margin": v_lead * params.dt,
        "a0_plus_sample_margin": params.a0 + v_lead * params.dt,
        "filters": {},
    }
    gaps = {}
    t0 = time.perf_counter()
    for name in filters:
        t1 = time.perf_counter()
        summary["filters"][name], gaps[name] = _run_filter(name, v0_arr, steps, z0, params)
        s = summary["filters"][name]
        steady = "none settled" if s["steady_gap_max"] is None else f"{s['steady_gap_max']:.4f} m"
        logger.info(
            "conservatism %s: %d runs x %d steps in %.1f s: min gap %.4f m, steady gap %s "
            "(%d/%d settled), %d collisions, %d steps below a0",
            name,
            v0_arr.size,
            steps,
            time.perf_counter() - t1,
            s["min_gap"],
            steady,
            s["settled_runs"],
            v0_arr.size,
            s["collisions"],
            s["below_a0"],
        )
    summary["seconds"] = time.perf_counter() - t0
    return ConservatismResult(summary=summary, v0s=v0_arr, gaps=gaps, dt=params.dt)


# ---------------------------------------------------------------------- report
def _m(x: float | None, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _outside_note(setting: dict[str, Any]) -> list[str]:
    """A sentence on the starts outside the sampled guard's safe set, if any."""
    outside = [(v, h) for v, h in zip(setting["v0s"], setting["start_h_b"], strict=True) if h < 0]
    if not outside:
        return []
    starts = ", ".join(f"v0 = {v:g} m/s (h_b = {h:.3f} m)" for v, h in outside)
    return [
        f"Starts outside the sampled guard's safe set: {starts}; there the guard's QP is "
        "infeasible on the first step and the max-brake fallback applies.",
        "",
    ]


def conservatism_markdown(summary: dict[str, Any], command: str) -> str:
    """The Markdown report of a :func:`run_conservatism` summary.

    Args:
        summary: ``ConservatismResult.summary``.
        command: The command line that made it (printed in the report).
    """
    s = summary["setting"]
    v0s = ", ".join(f"{v:g}" for v in s["v0s"])
    lines = [
        "# ncbf-gym conservatism",
        "",
        f"Full throttle behind a constant lead at {s['v_lead']:g} m/s from v0 in {{{v0s}}} m/s, "
        f"z0 = {s['z0']:g} m, up to {s['steps']} steps of {s['dt']:g} s; a0 = {s['a0']:g} m. "
        f"Steady gap: the gap once |z_k - z_(k-1)| < {s['gap_tol']:g} m and "
        f"|v - v_lead| < {s['speed_tol']:g} m/s hold to the end of the run (max over the "
        "settled runs). Steps below a0, fallbacks, infeasible and relaxed steps are summed "
        "over the runs; collisions are runs.",
        "",
        f"Analytic margin of one sample period at the lead's speed: v_lead dt = "
        f"{summary['sample_margin']:.3f} m (a0 + v_lead dt = "
        f"{summary['a0_plus_sample_margin']:.3f} m).",
        "",
        f"Command: `{command}`",
        "",
        *_outside_note(s),
        "| preset | filter | min gap [m] | steady gap [m] | steady - a0 [m] | "
        "settled (max steps) | collisions | steps below a0 | fallbacks | infeasible | relaxed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    n = len(s["v0s"])
    for name, f in summary["filters"].items():
        collided = (
            f"{f['collisions']} (v0 = {', '.join(f'{v:g}' for v in f['collided_v0s'])})"
            if f["collisions"]
            else "0"
        )
        settled = f"{f['settled_runs']}/{n}" + (
            f" ({f['settle_steps_max']})" if f["settle_steps_max"] is not None else ""
        )
        lines.append(
            f"| `{name}` | {f['label']} | {_m(f['min_gap'])} | {_m(f['steady_gap_max'])} | "
            f"{_m(f['steady_above_a0'])} | {settled} | {collided} | {f['below_a0']} | "
            f"{f['fallbacks']} | {f['infeasible']} | {f['relaxed']} |"
        )
    lines += [
        "",
        "## Steady gap [m] per start (settle step in brackets; - : collided or not settled)",
        "",
        "| filter | " + " | ".join(f"v0 = {v:g}" for v in s["v0s"]) + " |",
        "|---|" + "---|" * n,
    ]
    for f in summary["filters"].values():
        cells = [
            ("collided" if r["collided"] else "-")
            if r["steady_gap"] is None
            else f"{r['steady_gap']:.4f} ({r['settle_step']})"
            for r in f["runs"]
        ]
        lines.append(f"| {f['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_gaps(result: ConservatismResult, path: str | Path, v0: float = PLOT_V0) -> Path:
    """Gap against time of every filter from the start speed nearest ``v0``, ``a0`` marked.

    Two panels: the whole approach, and the gaps near ``a0`` where they settle.

    Args:
        result: A :func:`run_conservatism` result.
        path: The PNG to write.
        v0: Start speed [m/s]; the nearest of ``result.v0s`` is drawn.

    Returns:
        ``path``.
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ncbf_gym.experiments.plots import DPI

    summary = result.summary
    a0 = summary["setting"]["a0"]
    j = int(np.argmin(np.abs(result.v0s - v0)))
    names = list(result.gaps)
    settle = [summary["filters"][n]["runs"][j]["settle_step"] for n in names]
    steps = summary["setting"]["steps"]
    last = max([k for k in settle if k is not None] or [steps])
    end = min(steps, math.ceil(1.15 * last))
    t = np.arange(end + 1) * result.dt
    fig = Figure(figsize=(12.0, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax_all, ax_zoom = fig.subplots(1, 2)
    colors = matplotlib.colormaps["tab10"]
    for i, name in enumerate(names):
        f = summary["filters"][name]
        run = f["runs"][j]
        z = result.gaps[name][: end + 1, j]
        label = f"{f['label']}: " + (
            f"collided at t = {run['collision_step'] * result.dt:.1f} s"
            if run["collided"]
            else f"steady {run['steady_gap']:.3f} m"
            if run["steady_gap"] is not None
            else "not settled"
        )
        for ax in (ax_all, ax_zoom):
            ax.plot(t, z, color=colors(i), lw=1.6, label=label)
    margin = summary["a0_plus_sample_margin"]
    for ax in (ax_all, ax_zoom):
        ax.axhline(a0, color="k", ls="--", lw=1.0, label=f"a0 = {a0:g} m")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("gap z [m]")
        ax.grid(alpha=0.3)
    ax_zoom.axhline(margin, color="gray", ls=":", lw=1.2, label=f"a0 + v_lead dt = {margin:.3f} m")
    ax_zoom.set_ylim(a0 - 0.5, a0 + 2.5)
    ax_all.set_title(
        f"Full throttle behind a lead at {summary['setting']['v_lead']:g} m/s, "
        f"v0 = {result.v0s[j]:g} m/s, z0 = {summary['setting']['z0']:g} m",
        fontsize=10,
    )
    ax_zoom.set_title(f"zoom: gaps within {a0 - 0.5:g}-{a0 + 2.5:g} m", fontsize=10)
    ax_all.legend(fontsize=8, loc="upper right")
    ax_zoom.legend(
        handles=ax_zoom.get_legend_handles_labels()[0][-2:], fontsize=8, loc="upper right"
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def write_conservatism(
    result: ConservatismResult, out: str | Path, command: str = "ncbf-gym conservatism"
) -> dict[str, Path]:
    """Write ``conservatism.json``, ``conservatism.md`` and ``conservatism.png`` into ``out``.

    Args:
        result: A :func:`run_conservatism` result.
        out: The output directory (created if needed).
        command: The command line that made it (printed in the Markdown report).
    """
    out = Path(out)
    paths = write_json_markdown(
        out, "conservatism", result.summary, conservatism_markdown(result.summary, command)
    )
    paths["plot"] = plot_gaps(result, out / "conservatism.png")
    return paths
