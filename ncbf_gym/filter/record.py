"""The safety record: what the safety filter writes into ``info``, defined once.

:class:`~ncbf_gym.wrappers.SafetyFilterWrapper` writes, on every step, the per-step keys
(:data:`STEP_FIELDS`) and the running episode totals (:data:`EPISODE_FIELDS`) into the
step's ``info``; :class:`~ncbf_gym.wrappers.VectorSafetyFilterWrapper` writes the same keys
as arrays of shape ``(num_envs,)``, with Gymnasium's masks ``"_" + key``. With
``log_path``, the scalar wrapper also appends one JSON line (:data:`LOG_FIELDS`) per step
where the filter intervened or the QP was infeasible.

This module is the one definition of all three: the keys with their units, meanings and
types (the tables below are generated from them, and so is the table of
``docs/metrics.md``), how the episode totals update from one step (:class:`EpisodeTotals`
for one environment, :class:`VectorTotals` for arrays of them), how a log line is written
(:func:`log_line`), and how consumers read the record: through the key constants
(:data:`INTERVENED`, :data:`U_SAFE`, ...) and :func:`read`, which raises a
:class:`~ncbf_gym.errors.MissingRecordError` naming the key when an env is not filtered.
A consumer that also runs unfiltered envs asks :func:`has_record` first.

Every value is a number or a flag, so that tensor-based clients (TorchRL's info readers,
tensordicts) can hold them: the two names of a step, the binding constraint
(:data:`ACTIVE`) and the solver status (:data:`SOLVER_STATUS`), are small integer codes of
the enums :data:`ACTIVE_NAMES` and :data:`STATUS_NAMES`, defined here once; :func:`decode`
(or :func:`active_name`, :func:`status_name`) gives the names back, and the intervention log
writes the names. The type of a field is that of the scalar wrapper's value (``int64``: a
``numpy.int64``); the vector wrapper's arrays hold ``float64`` for ``float``, ``int64`` for
``int`` and ``int64`` and ``bool`` for ``bool``.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from ncbf_gym._compiled import entry_point
from ncbf_gym.errors import ConfigError, MissingRecordError

__all__ = [
    "Field",
    "STEP_FIELDS",
    "EPISODE_FIELDS",
    "LOG_FIELDS",
    "STEP_KEYS",
    "EPISODE_KEYS",
    "KEYS",
    "ACTIVE_NAMES",
    "STATUS_NAMES",
    "active_code",
    "status_code",
    "active_name",
    "status_name",
    "decode",
    "EpisodeTotals",
    "VectorTotals",
    "write_step",
    "log_line",
    "has_record",
    "read",
    "stepped",
    "rst_table",
    "markdown_table",
    "markdown",
]


class Field(NamedTuple):
    """One entry of the record.

    Attributes:
        name: Its key in ``info`` (or in a log line).
        unit: Its unit (``-`` for a pure number, a flag or a name).
        meaning: What it is.
        dtype: The Python type of the scalar wrapper's value.
    """

    name: str
    unit: str
    meaning: str
    dtype: type


# ---------------------------------------------------------------------- the two enums
ACTIVE_NAMES = ("none", "input", "speed", "barrier", "guard", "clf")
"""The codes of :data:`ACTIVE`, the binding constraint of a step: code ``i`` is
``ACTIVE_NAMES[i]``: 0 none (no row binds), 1 input (an input limit), 2 speed (a speed row),
3 barrier, 4 guard, 5 clf (the CLF moved the input)."""
STATUS_NAMES = ("optimal", "solved", "infeasible", "failed")
"""The codes of :data:`SOLVER_STATUS`: 0 optimal (the analytic solution), 1 solved (a
numeric backend's, verified), 2 infeasible (the fallback was applied), 3 failed (a numeric
backend failed; the exact solution was applied; the reason is in the log and in
``FilterResult.status``)."""
_ACTIVE_CODE = {name: np.int64(i) for i, name in enumerate(ACTIVE_NAMES)}
_STATUS_CODE = {name: np.int64(i) for i, name in enumerate(STATUS_NAMES)}
FAILED = _STATUS_CODE["failed"]
ACTIVE_CODES = tuple(_ACTIVE_CODE[name] for name in ACTIVE_NAMES)
"""``ACTIVE_CODES[i]``: code ``i`` of :data:`ACTIVE` as the ``numpy.int64`` the record holds."""
OPTIMAL = _STATUS_CODE["optimal"]
"""The :data:`SOLVER_STATUS` code of an exact solution."""
INFEASIBLE = _STATUS_CODE["infeasible"]
"""The :data:`SOLVER_STATUS` code of an infeasible QP (the fallback was applied)."""


def active_code(name: Any) -> Any:
    """The code of a binding-constraint name (a ``numpy.int64``), or an ``int64`` array of
    the codes of an array of names.

    Raises:
        ConfigError: A name outside :data:`ACTIVE_NAMES`.
    """
    if isinstance(name, str):
        return _code(_ACTIVE_CODE, name, "binding constraint", ACTIVE_NAMES)
    return np.array(
        [
            _code(_ACTIVE_CODE, n, "binding constraint", ACTIVE_NAMES)
            for n in np.asarray(name).tolist()
        ],
        dtype=np.int64,
    )


def status_code(status: Any) -> Any:
    """The code of a solver status (``"failed: <reason>"`` is ``failed``), as
    :func:`active_code`.

    Raises:
        ConfigError: A status outside :data:`STATUS_NAMES`.
    """
    if isinstance(status, str):
        word = "failed" if status.startswith("failed") else status
        return _code(_STATUS_CODE, word, "solver status", STATUS_NAMES)
    return np.array([status_code(x) for x in np.asarray(status).tolist()], dtype=np.int64)


def _code(codes: dict, name: Any, what: str, names: tuple[str, ...]) -> np.int64:
    try:
        return codes[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown {what} {name!r}; valid ones are {list(names)}") from None


def active_name(code: Any) -> Any:
    """The name of a :data:`ACTIVE` code (a ``str``), or an array of names (``str``)."""
    return _name(ACTIVE_NAMES, code, ACTIVE)


def status_name(code: Any) -> Any:
    """The name of a :data:`SOLVER_STATUS` code (a ``str``), or an array of names."""
    return _name(STATUS_NAMES, code, SOLVER_STATUS)


def _name(names: tuple[str, ...], code: Any, key: str) -> Any:
    arr = np.asarray(code)
    if arr.dtype.kind not in "iu" or (arr.size and (arr.min() < 0 or arr.max() >= len(names))):
        raise ConfigError(
            f"{code!r} is not a code of {key}: expected integers in [0, {len(names) - 1}]"
        )
    if arr.ndim == 0:
        return names[int(arr)]
    return np.array(names)[arr]


def decode(key: str, value: Any) -> Any:
    """The value of ``key`` as a name where the record stores a code (:data:`ACTIVE`,
    :data:`SOLVER_STATUS`); any other key's value as it is.

    Raises:
        ConfigError: ``key`` is not a key of the record, or ``value`` is not a code.
    """
    if key == ACTIVE:
        return active_name(value)
    if key == SOLVER_STATUS:
        return status_name(value)
    if key not in _KEYS:
        raise ConfigError(f"{key!r} is not a key of the safety record; valid keys are {list(KEYS)}")
    return value


# ---------------------------------------------------------------------- per-step keys
ACTION_RAW = "safety/action_raw"
U_NOMINAL = "safety/u_nominal"
U_SAFE = "safety/u_safe"
ACTION_SAFE = "safety/action_safe"
INTERVENED = "safety/intervened"
CORRECTION = "safety/correction"
FEASIBLE = "safety/feasible"
FALLBACK = "safety/fallback"
RELAXED = "safety/barrier_relaxed"
RELAXATION = "safety/relaxation"
BARRIER = "safety/barrier"
GUARD = "safety/guard"
SLACK = "safety/slack"
ACTIVE = "safety/active"
SOLVER_STATUS = "safety/solver_status"
SOLVE_TIME = "safety/solve_time"

STEP_FIELDS = (
    Field(
        ACTION_RAW,
        "-",
        "action the policy gave, as it came (may lie outside the action Box; "
        'info["action_clipped"] says whether it did)',
        float,
    ),
    Field(
        U_NOMINAL,
        "N",
        "force of the policy's action clipped to the action Box, within [-cd M g, ca M g]",
        float,
    ),
    Field(U_SAFE, "N", "certified force, always within [-cd M g, ca M g]", float),
    Field(ACTION_SAFE, "-", "action passed to the environment", float),
    Field(INTERVENED, "-", "abs(u_safe - u_nominal) > INTERVENTION_TOL (1e-2 N)", bool),
    Field(CORRECTION, "N", "u_safe - u_nominal", float),
    Field(FEASIBLE, "-", "whether the QP had a feasible point", bool),
    Field(FALLBACK, "-", "whether the infeasible-QP fallback was applied", bool),
    Field(
        RELAXED,
        "-",
        "whether the barrier row was relaxed (soft below an always-feasible guard)",
        bool,
    ),
    Field(
        RELAXATION,
        "unit of barrier / s",
        "how much the applied input misses the barrier row by (0 when met)",
        float,
    ),
    Field(
        BARRIER,
        "-, m/s or m",
        "barrier value: Theta [-] (ncbf), psi1 [m/s] (hocbf), h [m] (headway), z - a0 [m] (none)",
        float,
    ),
    Field(
        GUARD,
        "m",
        "braking-guard value h_b for the declared lead (computed even when the guard is off)",
        float,
    ),
    Field(SLACK, "m^2/s^3", "CLF slack (0 without the CLF)", float),
    Field(
        ACTIVE,
        "-",
        "binding constraint, a code of ACTIVE_NAMES: 0 none, 1 input, 2 speed, 3 barrier, "
        "4 guard, 5 clf (record.decode gives the name)",
        np.int64,
    ),
    Field(
        SOLVER_STATUS,
        "-",
        "solver status, a code of STATUS_NAMES: 0 optimal, 1 solved, 2 infeasible, 3 failed "
        "(record.decode gives the name)",
        np.int64,
    ),
    Field(SOLVE_TIME, "s", "solve wall time with time_solver=True, else 0.0", float),
)
"""The per-step keys, in the order the wrappers write them."""

# ---------------------------------------------------------------------- episode totals
EPISODE_STEPS = "safety/episode_steps"
EPISODE_INTERVENTIONS = "safety/episode_interventions"
EPISODE_INTERVENTION_RATE = "safety/episode_intervention_rate"
EPISODE_INFEASIBLE = "safety/episode_infeasible"
EPISODE_FALLBACKS = "safety/episode_fallbacks"
EPISODE_RELAXED = "safety/episode_relaxed"
EPISODE_SOLVER_FAILURES = "safety/episode_solver_failures"
EPISODE_MEAN_CORRECTION = "safety/episode_mean_correction"
EPISODE_MAX_CORRECTION = "safety/episode_max_correction"
EPISODE_VIOLATIONS = "safety/episode_violations"
EPISODE_COLLISION = "safety/episode_collision"
EPISODE_MIN_GAP = "safety/episode_min_gap"

EPISODE_FIELDS = (
    Field(EPISODE_STEPS, "steps", "steps so far", int),
    Field(EPISODE_INTERVENTIONS, "steps", "steps where the filter intervened", int),
    Field(EPISODE_INTERVENTION_RATE, "-", "interventions / steps (0.0 before a step)", float),
    Field(EPISODE_INFEASIBLE, "steps", "steps whose QP was infeasible", int),
    Field(EPISODE_FALLBACKS, "steps", "steps where the fallback was applied", int),
    Field(EPISODE_RELAXED, "steps", "steps where the barrier row was relaxed", int),
    Field(
        EPISODE_SOLVER_FAILURES,
        "steps",
        "steps whose numeric backend failed (status failed: ...; the exact solution was applied)",
        int,
    ),
    Field(
        EPISODE_MEAN_CORRECTION,
        "N",
        "mean abs(u_safe - u_nominal) over the steps (0.0 before a step)",
        float,
    ),
    Field(EPISODE_MAX_CORRECTION, "N", "largest abs(u_safe - u_nominal)", float),
    Field(EPISODE_VIOLATIONS, "steps", "steps that ended with z < a0", int),
    Field(EPISODE_COLLISION, "-", "whether z <= 0 was reached", bool),
    Field(EPISODE_MIN_GAP, "m", "smallest gap z, the start included", float),
)
"""The episode totals: running totals of the episode so far, on every step, so that the
last step of an episode carries them whatever ends it (termination, a ``TimeLimit`` inside
or outside the wrapper), e.g. for ``gymnasium.wrappers.RecordEpisodeStatistics`` or
``stable_baselines3.common.monitor.Monitor(env, info_keywords=EPISODE_KEYS)``."""

STEP_KEYS = tuple(f.name for f in STEP_FIELDS)
"""The per-step ``info`` keys the wrappers write."""
EPISODE_KEYS = tuple(f.name for f in EPISODE_FIELDS)
"""The episode-total ``info`` keys (running totals), e.g. for ``Monitor(info_keywords=...)``."""
KEYS = STEP_KEYS + EPISODE_KEYS
"""Every key of the record, in the order the wrappers write them."""
_KEYS = frozenset(KEYS)

# ---------------------------------------------------------------------- the log
_LOG_OWN = (
    Field("episode", "-", "index of the episode (0 for the first reset)", int),
    Field("step", "-", "index of the step in the episode (0 for the first)", int),
    Field("time", "s", "step * dt", float),
    Field("v", "m/s", "ego speed of the state that was certified", float),
    Field("z", "m", "gap of the state that was certified", float),
    Field("v_lead", "m/s", "lead speed of the state that was certified", float),
)
_LOG_FROM_STEP = (
    ("action_raw", ACTION_RAW),
    ("u_nominal", U_NOMINAL),
    ("u_safe", U_SAFE),
    ("correction", CORRECTION),
    ("active", ACTIVE),
    ("feasible", FEASIBLE),
    ("fallback", FALLBACK),
    ("barrier_relaxed", RELAXED),
    ("relaxation", RELAXATION),
    ("status", SOLVER_STATUS),
    ("barrier", BARRIER),
    ("guard", GUARD),
    ("slack", SLACK),
)
_STEP_FIELD = {f.name: f for f in STEP_FIELDS}
_NAMED = {ACTIVE: "the name of", SOLVER_STATUS: "the name of"}
LOG_FIELDS = _LOG_OWN + tuple(
    Field(name, _STEP_FIELD[key].unit, f"{key} of the step", _STEP_FIELD[key].dtype)
    if key not in _NAMED
    else Field(name, "-", f"{key} of the step, as its name (record.decode)", str)
    for name, key in _LOG_FROM_STEP
)
"""The fields of a line of the intervention log, in order (flat keys; readable with
``pandas.read_json(path, lines=True)``)."""


def log_line(
    episode: int,
    step: int,
    time: float,
    v: float,
    z: float,
    v_lead: float,
    info: Mapping,
    status: str | None = None,
) -> str:
    """One line of the intervention log: a JSON object of :data:`LOG_FIELDS` and a newline.

    Args:
        episode: Index of the episode (0 for the first reset).
        step: Index of the step in the episode.
        time: Time of the step in the episode [s].
        v: Ego speed of the certified state [m/s].
        z: Gap of the certified state [m].
        v_lead: Lead speed of the certified state [m/s].
        info: The step's ``info`` with the per-step record.
        status: The solver status as the filter gave it (``"failed: <reason>"`` keeps the
            reason); ``None``: the name of the record's code.

    Returns:
        The line, ending with ``"\\n"``.
    """
    line = {"episode": episode, "step": step, "time": time, "v": v, "z": z, "v_lead": v_lead}
    for name, key in _LOG_FROM_STEP:
        value = info[key]
        line[name] = decode(key, value) if key in _NAMED else value
    if status is not None:
        line["status"] = status
    return json.dumps(line) + "\n"


# ---------------------------------------------------------------------- writing a step
def write_step(
    info: dict[str, Any],
    action_raw: Any,
    u_nominal: Any,
    u_safe: Any,
    action_safe: Any,
    intervened: Any,
    correction: Any,
    feasible: Any,
    fallback: Any,
    relaxed: Any,
    relaxation: Any,
    barrier: Any,
    guard: Any,
    slack: Any,
    active: Any,
    status: Any,
    solve_time: Any,
) -> None:
    """Store the per-step record (:data:`STEP_FIELDS`, in order) into ``info``.

    The arguments are the fields' values (scalars, or arrays for a vector env), in the
    units of :data:`STEP_FIELDS`; ``active`` and ``status`` may be names (strings, or
    arrays of them), which are stored as their codes. One store per key (cheaper than
    one ``dict.update``).
    """
    if type(active) is not np.int64:  # the scalar wrappers pass codes: no conversion
        if not isinstance(active, np.integer | int) and not _is_codes(active):
            active = active_code(active)
    if type(status) is not np.int64:
        if not isinstance(status, np.integer | int) and not _is_codes(status):
            status = status_code(status)
    info[ACTION_RAW] = action_raw
    info[U_NOMINAL] = u_nominal
    info[U_SAFE] = u_safe
    info[ACTION_SAFE] = action_safe
    info[INTERVENED] = intervened
    info[CORRECTION] = correction
    info[FEASIBLE] = feasible
    info[FALLBACK] = fallback
    info[RELAXED] = relaxed
    info[RELAXATION] = relaxation
    info[BARRIER] = barrier
    info[GUARD] = guard
    info[SLACK] = slack
    info[ACTIVE] = active
    info[SOLVER_STATUS] = status
    info[SOLVE_TIME] = solve_time


def _is_codes(value: Any) -> bool:
    return isinstance(value, np.ndarray) and value.dtype.kind in "iu"


# The rows of the totals array (:func:`_new_totals`): counts, the sum and the max of
# abs(correction) [N], the collision flag (0.0 or 1.0) and the min gap [m].
(
    _STEPS,
    _INTERVENTIONS,
    _INFEASIBLE,
    _FALLBACKS,
    _RELAXED,
    _FAILURES,
    _SUM_ABS,
    _MAX_ABS,
    _VIOLATIONS,
    _COLLISION,
    _MIN_GAP,
) = range(11)
_COUNT_ROWS = [_STEPS, _INTERVENTIONS, _INFEASIBLE, _FALLBACKS, _RELAXED, _FAILURES, _VIOLATIONS]


def _new_totals(n: int) -> np.ndarray:
    """The totals of ``n`` environments before their first reset: a float64 array
    ``(11, n)`` of zeros with min gaps ``inf`` (counts in float64 are exact below 2^53)."""
    totals = np.zeros((11, n))
    totals[_MIN_GAP] = math.inf
    return totals


@njit(cache=True, inline="always")
def _count(t, i, intervened, feasible, fallback, relaxed, failed, abs_corr, gap, a0):
    """Count one step of environment ``i`` into the totals array ``t``; ``gap`` is the gap
    after the step [m], ``a0`` the standstill distance [m]."""
    t[_STEPS, i] += 1.0
    t[_INTERVENTIONS, i] += intervened
    t[_INFEASIBLE, i] += not feasible
    t[_FALLBACKS, i] += fallback
    t[_RELAXED, i] += relaxed
    t[_FAILURES, i] += failed
    t[_SUM_ABS, i] += abs_corr
    if abs_corr > t[_MAX_ABS, i]:
        t[_MAX_ABS, i] = abs_corr
    if gap < a0:
        t[_VIOLATIONS, i] += 1.0
    if gap <= 0.0:
        t[_COLLISION, i] = 1.0
    if gap < t[_MIN_GAP, i]:
        t[_MIN_GAP, i] = gap


@njit(cache=True, inline="always")
def _per_step(total, steps):
    """``total / steps``, 0.0 before the first step (the rate and the mean correction)."""
    return total / max(steps, 1.0)


@njit(cache=True)
def _episode_values(t, i):
    """The :data:`EPISODE_FIELDS` of environment ``i``, in order (Python ``int``, ``float``
    and ``bool`` once returned)."""
    n = t[_STEPS, i]
    return (
        int(n),
        int(t[_INTERVENTIONS, i]),
        _per_step(t[_INTERVENTIONS, i], n),
        int(t[_INFEASIBLE, i]),
        int(t[_FALLBACKS, i]),
        int(t[_RELAXED, i]),
        int(t[_FAILURES, i]),
        _per_step(t[_SUM_ABS, i], n),
        t[_MAX_ABS, i],
        int(t[_VIOLATIONS, i]),
        t[_COLLISION, i] != 0.0,
        t[_MIN_GAP, i],
    )


@njit(cache=True)
def _add_one(t, intervened, feasible, fallback, relaxed, failed, abs_corr, gap, a0):
    """One step into the totals of one environment (``t`` of shape ``(11, 1)``); its
    :data:`EPISODE_FIELDS` after the step."""
    _count(t, 0, intervened, feasible, fallback, relaxed, failed, abs_corr, gap, a0)
    return _episode_values(t, 0)


@njit(cache=True)
def _add_many(every, where, intervened, feasible, fallback, relaxed, failed, abs_corr, gap, a0, t):
    """One step into the totals of the environments of ``where`` (all when ``every``);
    ``failed`` has one value (False: no numeric backend) or one per environment."""
    one_failed = failed.size == 1
    for i in range(t.shape[1]):
        if every or where[i]:
            fail = failed[0] if one_failed else failed[i]
            _count(
                t, i, intervened[i], feasible[i], fallback[i], relaxed[i], fail, abs_corr[i],
                gap[i], a0,
            )  # fmt: skip


@njit(cache=True)
def _per_step_many(t, out_rate, out_mean):
    """The intervention rates and mean corrections of every environment (:func:`_per_step`)."""
    for i in range(t.shape[1]):
        out_rate[i] = _per_step(t[_INTERVENTIONS, i], t[_STEPS, i])
        out_mean[i] = _per_step(t[_SUM_ABS, i], t[_STEPS, i])


@functools.cache
def _entry(kernel: str) -> Any:
    """The entry point of the totals kernel ``kernel``, made when first used: the types of
    its arguments are fixed (the array of :func:`_new_totals`, Python bools and floats;
    for ``many`` the C-contiguous arrays :meth:`VectorTotals.add` makes)."""
    t, flag, real = _new_totals(1), np.zeros(1, dtype=np.bool_), np.zeros(1)
    if kernel == "one":
        return entry_point(_add_one, t, True, True, True, True, True, 0.0, 0.0, 0.0)
    if kernel == "many":
        return entry_point(_add_many, True, flag, flag, flag, flag, flag, flag, real, real, 0.0, t)
    return entry_point(_per_step_many, t, real, real)


class EpisodeTotals:
    """The running episode totals of one environment (:data:`EPISODE_FIELDS`).

    Args:
        a0: Standstill distance [m]: a step that ends with ``z < a0`` is a violation.
        gap: Gap at the start of the episode [m] (``inf`` before the first reset).
    """

    __slots__ = ("_add", "_totals", "_values", "a0")

    def __init__(self, a0: float, gap: float = math.inf) -> None:
        self.a0 = float(a0)
        self._add = _entry("one")
        self._totals = _new_totals(1)
        self.restart(gap)

    def restart(self, gap: float) -> None:
        """Start a new episode whose first state has gap ``gap`` [m]."""
        self._totals[:] = 0.0
        self._totals[_MIN_GAP] = gap
        self._values = _episode_values(self._totals, 0)

    def add(
        self,
        intervened: bool,
        feasible: bool,
        fallback: bool,
        relaxed: bool,
        failed: bool,
        abs_correction: float,
        gap: float,
    ) -> tuple:
        """Count one step (the rule of :class:`VectorTotals`, for one environment).

        Args:
            intervened: The filter intervened.
            feasible: The QP had a feasible point.
            fallback: The fallback was applied.
            relaxed: The barrier row was relaxed.
            failed: The numeric backend failed.
            abs_correction: ``abs(u_safe - u_nominal)`` [N].
            gap: The gap ``z`` after the step [m].

        The flags are Python ``bool`` and the numbers Python ``float`` (the types of the
        compiled entry point).

        Returns:
            The totals after the step, in the order of :data:`EPISODE_FIELDS`.
        """
        self._values = values = self._add(
            self._totals, intervened, feasible, fallback, relaxed, failed, abs_correction, gap,
            self.a0,
        )  # fmt: skip
        return values

    def write(self, info: dict[str, Any]) -> None:
        """Store the totals (:data:`EPISODE_FIELDS`, in order) into ``info`` (one store per
        key: cheaper than one ``dict.update``)."""
        (
            info[EPISODE_STEPS],
            info[EPISODE_INTERVENTIONS],
            info[EPISODE_INTERVENTION_RATE],
            info[EPISODE_INFEASIBLE],
            info[EPISODE_FALLBACKS],
            info[EPISODE_RELAXED],
            info[EPISODE_SOLVER_FAILURES],
            info[EPISODE_MEAN_CORRECTION],
            info[EPISODE_MAX_CORRECTION],
            info[EPISODE_VIOLATIONS],
            info[EPISODE_COLLISION],
            info[EPISODE_MIN_GAP],
        ) = self._values

    def as_dict(self) -> dict[str, float | int | bool]:
        """The totals as a dict of :data:`EPISODE_KEYS`."""
        return dict(zip(EPISODE_KEYS, self._values, strict=True))

    def __getstate__(self) -> tuple:
        return (self.a0, self._totals)

    def __setstate__(self, state: tuple) -> None:
        self.a0, self._totals = state
        self._add = _entry("one")  # an entry point does not pickle
        self._values = _episode_values(self._totals, 0)


_ONE_TRUE = np.ones(1, dtype=bool)
_ONE_FALSE = np.zeros(1, dtype=bool)
for _flag in (_ONE_TRUE, _ONE_FALSE):
    _flag.flags.writeable = False


def _per_env(x: Any, n: int, dtype: Any) -> np.ndarray:
    """``x`` as an array of ``n`` values of ``dtype``: itself when it is one already (the
    vector wrapper's rows), else broadcast (a scalar for every environment)."""
    if type(x) is np.ndarray and x.shape == (n,) and x.dtype == dtype:
        return x
    return np.broadcast_to(np.asarray(x, dtype=dtype), (n,))


class VectorTotals:
    """The running episode totals of ``n`` environments, as arrays of shape ``(n,)``.

    The same numbers as an :class:`EpisodeTotals` per environment (the same compiled
    rule): :meth:`as_dict` gives counts as ``int64``, corrections [N] and gaps [m] as
    ``float64``, the collision flags as ``bool``.

    Args:
        n: Number of environments.
        a0: Standstill distance [m].
    """

    def __init__(self, n: int, a0: float) -> None:
        self.a0 = a0
        self._totals = _new_totals(n)

    def restart(self, idx: np.ndarray | slice, gap: np.ndarray | float) -> None:
        """Start new episodes in the environments ``idx`` (a mask, indices or a slice),
        whose first states have the gaps ``gap`` [m]."""
        self._totals[:, idx] = 0.0
        self._totals[_MIN_GAP, idx] = gap

    def add(
        self,
        intervened: np.ndarray,
        feasible: np.ndarray,
        fallback: np.ndarray,
        relaxed: np.ndarray,
        failed: np.ndarray | None,
        abs_correction: np.ndarray,
        gap: np.ndarray,
        where: np.ndarray | bool = True,
    ) -> None:
        """Count one step of the environments of ``where``.

        Args:
            intervened, feasible, fallback, relaxed: Boolean arrays, as for
                :meth:`EpisodeTotals.add`.
            failed: Boolean array of failed numeric solves, or ``None`` (none failed).
            abs_correction: ``abs(u_safe - u_nominal)`` [N].
            gap: The gaps ``z`` after the step [m].
            where: Boolean mask of the environments that stepped, or ``True`` for all.
        """
        t = self._totals
        n = t.shape[1]
        every = where is True
        flags = (intervened, feasible, fallback, relaxed)
        _entry("many")(
            every,
            _ONE_TRUE if every else np.ascontiguousarray(where, dtype=bool),
            *(np.ascontiguousarray(_per_env(x, n, np.bool_)) for x in flags),
            _ONE_FALSE if failed is None else np.ascontiguousarray(failed, dtype=bool),
            np.ascontiguousarray(_per_env(abs_correction, n, np.float64)),
            np.ascontiguousarray(_per_env(gap, n, np.float64)),
            float(self.a0),
            t,
        )  # C-contiguous arrays of fixed dtypes: the entry point's types

    def as_dict(self) -> dict[str, np.ndarray]:
        """The totals as a dict of :data:`EPISODE_KEYS`, new arrays (an environment that
        has not stepped yet has rate and mean correction 0.0)."""
        t = self._totals
        rate, mean = np.empty(t.shape[1]), np.empty(t.shape[1])
        _entry("rates")(t, rate, mean)
        counts = t[_COUNT_ROWS].astype(np.int64)  # one new array; each key gets a row of it
        floats = t[[_MAX_ABS, _MIN_GAP]]
        return {
            EPISODE_STEPS: counts[0],
            EPISODE_INTERVENTIONS: counts[1],
            EPISODE_INTERVENTION_RATE: rate,
            EPISODE_INFEASIBLE: counts[2],
            EPISODE_FALLBACKS: counts[3],
            EPISODE_RELAXED: counts[4],
            EPISODE_SOLVER_FAILURES: counts[5],
            EPISODE_MEAN_CORRECTION: mean,
            EPISODE_MAX_CORRECTION: floats[0],
            EPISODE_VIOLATIONS: counts[6],
            EPISODE_COLLISION: t[_COLLISION] != 0.0,
            EPISODE_MIN_GAP: floats[1],
        }


# ---------------------------------------------------------------------- reading
def has_record(info: Mapping[str, Any]) -> bool:
    """Whether ``info`` carries the filter's record.

    False for the ``info`` of an env that is not wrapped by a safety filter, and for a
    vector env's ``info`` on a step where every environment was being reset.
    """
    return U_SAFE in info


def read(info: Mapping[str, Any], key: str) -> Any:
    """The value of the record's ``key`` in ``info`` (a scalar, or an array for a vector env).

    Args:
        info: A step's ``info``.
        key: One of :data:`KEYS` (e.g. :data:`INTERVENED`).

    Raises:
        MissingRecordError: ``info`` has no ``key``: the env is not wrapped by a safety
            filter (a ``KeyError`` naming the key).
        ConfigError: ``key`` is not a key of the record.
    """
    try:
        return info[key]
    except KeyError:
        if key not in _KEYS:
            raise ConfigError(
                f"{key!r} is not a key of the safety record; valid keys are {list(KEYS)}"
            ) from None
        raise MissingRecordError(
            f"info has no {key!r}: the env is not wrapped by a safety filter (wrap it in "
            "ncbf_gym.SafetyFilterWrapper or VectorSafetyFilterWrapper, or make a filtered "
            "id such as ncbf_gym/ACC-NCBF-v0; a vector env's info has no record on a step "
            f"where every environment resets); info has the keys {sorted(info)}"
        ) from None


def stepped(info: Mapping[str, Any]) -> np.ndarray:
    """The mask of the environments whose record a vector env's ``info`` holds this step.

    Raises:
        MissingRecordError: ``info`` has no record (see :func:`has_record`).
    """
    read(info, U_SAFE)
    return info["_" + U_SAFE]


# ---------------------------------------------------------------------- documentation
def _rows(fields: tuple[Field, ...]) -> list[tuple[str, str, str, str]]:
    return [(f"``{f.name}``", f.unit, f.dtype.__name__, f.meaning) for f in fields]


def rst_table(fields: tuple[Field, ...]) -> str:
    """A reStructuredText table (key, unit, type, meaning) of ``fields``."""
    head = ("key", "unit", "type", "meaning")
    rows = _rows(fields)
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(4)]
    rule = " ".join("=" * w for w in widths)

    def line(row: tuple[str, ...]) -> str:
        return " ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()

    return "\n".join([rule, line(head), rule, *(line(r) for r in rows), rule])


def markdown_table(fields: tuple[Field, ...]) -> str:
    """A Markdown table (key, unit, type, meaning) of ``fields``."""
    lines = ["| key | unit | type | meaning |", "|---|---|---|---|"]
    for key, unit, dtype, meaning in _rows(fields):
        lines.append(f"| {key.replace('``', '`')} | {unit} | {dtype} | {meaning} |")
    return "\n".join(lines)


def markdown() -> str:
    """The record's three Markdown tables (per step, episode totals, log), as in
    ``docs/metrics.md``."""
    return "\n\n".join(
        [
            "Per-step keys:",
            markdown_table(STEP_FIELDS),
            "Episode totals (running totals of the episode so far, on every step):",
            markdown_table(EPISODE_FIELDS),
            "Fields of a line of the intervention log (`log_path=`):",
            markdown_table(LOG_FIELDS),
        ]
    )


if __doc__ is not None:  # None under python -OO
    __doc__ += f"""
Per-step keys:

{rst_table(STEP_FIELDS)}

Episode totals:

{rst_table(EPISODE_FIELDS)}

Fields of a line of the intervention log:

{rst_table(LOG_FIELDS)}
"""
