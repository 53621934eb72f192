"""A batch of policy actions certified in one compiled pass (the vector wrapper's step).

For ``n`` environments, :func:`certify_actions` does per environment what
:class:`~ncbf_gym.wrappers.VectorSafetyFilterWrapper` does to its actions: clip the action
to the action box, map it to a force (:func:`~ncbf_gym.actions.force_rule`), certify that
force with the filter's exact solver (the compiled ``solve`` of its (barrier, guard) pair,
:func:`ncbf_gym.core.qp.kernels`), map the safe force back to an action
(:func:`~ncbf_gym.actions.clipped_action_rule`, or the action itself where the force is
unchanged) and write every value of the safety record into three arrays, with no numpy
pass per value. The numbers are those of ``SafetyFilter.certify`` on the same forces
(``tests/test_vector.py`` compares the vector wrapper with ``SyncVectorEnv`` of scalar
wrappers bit for bit).
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit, prange
from numba.np.unsafe.ndarray import to_fixed_tuple

from ncbf_gym._compiled import entry_point
from ncbf_gym.actions import box_rule, clipped_action_rule, force_rule
from ncbf_gym.core.barriers.base import K_SIZE
from ncbf_gym.core.model import CHUNK, THREADS_FROM, Model
from ncbf_gym.core.qp import SPEC_SIZE, Spec, spec_of

__all__ = [
    "F_ROWS",
    "B_ROWS",
    "I_ROWS",
    "RULE_SIZE",
    "Certified",
    "action_rule_of",
    "pack_rule",
    "certify_actions",
]

F_ROWS = (
    "action_raw",
    "u_nominal",
    "u_safe",
    "action_safe",
    "correction",
    "relaxation",
    "barrier",
    "guard",
    "slack",
    "abs_correction",
)
"""The rows of :attr:`Certified.f` (float64; forces in N, actions in [-])."""
B_ROWS = ("clipped", "intervened", "feasible", "fallback", "relaxed")
"""The rows of :attr:`Certified.b` (bool)."""
I_ROWS = ("active", "status")
"""The rows of :attr:`Certified.i` (int64 codes)."""


# The layout of pack_rule's array: the box and force map, the tolerance, kb, kg, the Spec
# and the Model, one after the other.
_KB = 6
_KG = _KB + K_SIZE
_SPEC = _KG + K_SIZE
_MODEL = _SPEC + SPEC_SIZE
_MODEL_SIZE = len(Model._fields)
RULE_SIZE = _MODEL + _MODEL_SIZE
"""The length of :func:`pack_rule`'s array."""


def pack_rule(
    low: float,
    high: float,
    u_mid: float,
    a_mid: float,
    gain: float,
    tol: float,
    kb: tuple,
    kg: tuple,
    spec: Spec,
    m: Model,
) -> np.ndarray:
    """The bound arguments of :func:`action_rule_of`'s rule as one read-only float64 array
    of :data:`RULE_SIZE` (flags as 0.0 or 1.0).

    One array is one object for the entry point to unbox instead of 40 Python floats:
    1.5k fewer instructions per wrapper step, counted with callgrind.
    """
    packed = np.array(
        [low, high, u_mid, a_mid, gain, tol, *kb, *kg, *(float(x) for x in spec), *m],
        dtype=np.float64,
    )
    if packed.size != RULE_SIZE:
        raise ValueError(f"pack_rule got {packed.size} values; the rule takes {RULE_SIZE}")
    packed.flags.writeable = False
    return packed


class Certified(NamedTuple):
    """The arrays of one batch: each row a fresh array of ``n`` values.

    Attributes:
        f: ``(len(F_ROWS), n)`` float64, the rows :data:`F_ROWS`.
        b: ``(len(B_ROWS), n)`` bool, the rows :data:`B_ROWS`.
        i: ``(len(I_ROWS), n)`` int64, the rows :data:`I_ROWS`.
    """

    f: np.ndarray
    b: np.ndarray
    i: np.ndarray


@functools.cache
def _loops(solve: Any) -> tuple[Any, Any, Any]:
    """The one-action rule around ``solve`` and the one-thread and threaded loops of it
    (compiled once per process and (barrier, guard) pair, as the loops of
    :func:`ncbf_gym.core.qp.kernels`)."""

    @njit(inline="always")
    def certify_one(lo, hi, u_mid, a_mid, gain, tol, kb, kg, spec, m, a, v, z, v_lead):
        # What the wrappers do to one action (finite) in one valid state: clip it to the
        # box, map it to a force, certify the force, map the safe force back.
        clipped = a < lo or a > hi
        a_box = box_rule(a, lo, hi)
        u_nom = force_rule(a_box, u_mid, a_mid, gain)
        u, feasible, slack, h_b, h_g, code, relaxation = solve(kb, kg, spec, m, v, z, v_lead, u_nom)
        if u == u_nom:
            a_safe = a_box
        else:
            a_safe = clipped_action_rule(u, u_mid, a_mid, gain, lo, hi)
        correction = u - u_nom
        intervened = abs(correction) > tol
        return (
            clipped, a_box, u_nom, u, a_safe, correction, intervened,
            feasible, slack, h_b, h_g, code, relaxation,
        )  # fmt: skip

    @njit
    def certify_packed(p, a, v, z, v_lead):
        # certify_one with its bound arguments unpacked from pack_rule's array.
        kb = to_fixed_tuple(p[_KB:_KG], K_SIZE)
        kg = to_fixed_tuple(p[_KG:_SPEC], K_SIZE)
        spec = spec_of(to_fixed_tuple(p[_SPEC:_MODEL], SPEC_SIZE))
        m = Model(*to_fixed_tuple(p[_MODEL:RULE_SIZE], _MODEL_SIZE))
        return certify_one(p[0], p[1], p[2], p[3], p[4], p[5], kb, kg, spec, m, a, v, z, v_lead)

    @njit
    def certify_range(
        lo_i, hi_i, a_in, resets, box, fm, v, z, v_lead, kb, kg, spec, m, consts, f, b, out_i
    ):
        lo, hi = box
        u_mid, a_mid, gain = fm
        tol, optimal, infeasible = consts
        invalid = 0
        for i in range(lo_i, hi_i):
            a = 0.0 if resets[i] else a_in[i]  # an ignored action; keeps the input finite
            vi, zi, wi = v[i], z[i], v_lead[i]
            if not (vi >= 0.0 and wi >= 0.0 and math.isfinite(vi + zi + wi)):
                invalid += 1
                continue
            out = certify_one(lo, hi, u_mid, a_mid, gain, tol, kb, kg, spec, m, a, vi, zi, wi)
            clipped, _, u_nom, u, a_safe, correction, intervened = out[:7]
            feasible, slack, h_b, h_g, code, relaxation = out[7:]
            f[0, i], f[1, i], f[2, i], f[3, i] = a, u_nom, u, a_safe
            f[4, i], f[5, i], f[6, i], f[7, i] = correction, relaxation, h_b, h_g
            f[8, i], f[9, i] = slack, abs(correction)
            b[0, i], b[1, i], b[2, i] = clipped, intervened, feasible
            b[3, i], b[4, i] = not feasible, relaxation > 0.0
            out_i[0, i] = code
            out_i[1, i] = optimal if feasible else infeasible
        return invalid

    @njit
    def certify_all(a_in, resets, box, fm, v, z, v_lead, kb, kg, spec, m, consts, f, b, out_i):
        n = a_in.size
        return certify_range(
            0, n, a_in, resets, box, fm, v, z, v_lead, kb, kg, spec, m, consts, f, b, out_i
        )

    @njit(parallel=True)
    def certify_threads(a_in, resets, box, fm, v, z, v_lead, kb, kg, spec, m, consts, f, b, out_i):
        n = a_in.size
        invalid = 0
        for c in prange((n + CHUNK - 1) // CHUNK):
            lo_i, hi_i = c * CHUNK, min(n, (c + 1) * CHUNK)
            invalid += certify_range(
                lo_i,
                hi_i,
                a_in,
                resets,
                box,
                fm,
                v,
                z,
                v_lead,
                kb,
                kg,
                spec,
                m,
                consts,
                f,
                b,
                out_i,
            )
        return invalid

    return certify_packed, certify_all, certify_threads


def action_rule_of(solve: Any) -> Any:
    """The compiled rule of one action around ``solve`` (the body of :func:`certify_actions`
    for one environment).

    ``rule(packed, a, v, z, v_lead)`` takes :func:`pack_rule` of the action box [-],
    ``ForceMap.consts``, the intervention tolerance [N] and the bound arguments of
    ``solve``, a finite action and a valid state (``v, v_lead >= 0``, all finite;
    unchecked), and returns ``(clipped, a_box, u_nominal, u_safe, action_safe, correction,
    intervened, feasible, slack, barrier, guard, active code, relaxation)``.
    """
    return _loops(solve)[0]


def certify_actions(
    solve: Any,
    args: tuple,
    actions: np.ndarray,
    resets: np.ndarray,
    box: tuple[float, float],
    force_consts: tuple[float, float, float],
    states: tuple[np.ndarray, np.ndarray, np.ndarray],
    consts: tuple[float, int, int],
) -> Certified | None:
    """Certify the actions of ``n`` environments in one compiled pass.

    Args:
        solve: The compiled one-state solver of a filter (``SafetyFilter.compiled_solver()``
            gives it with ``args``).
        args: Its bound arguments.
        actions: ``(n,)`` float64 actions, finite where ``resets`` is False.
        resets: ``(n,)`` bool: environments whose action is ignored (certified as 0).
        box: The action box ``(low, high)`` [-].
        force_consts: ``ForceMap.consts`` of the box's force map.
        states: ``(v, z, v_lead)`` [m/s, m, m/s], flat float64 arrays of ``n``.
        consts: ``(intervention tolerance [N], the status code of a feasible QP, that of
            an infeasible one)``.

    Returns:
        The :class:`Certified` arrays, or ``None`` when some state is not valid (a
        negative or non-finite speed, a non-finite gap): ``SafetyFilter.certify`` then
        says which.
    """
    n = actions.size
    f = np.empty((len(F_ROWS), n))
    b = np.empty((len(B_ROWS), n), dtype=bool)
    out_i = np.empty((len(I_ROWS), n), dtype=np.int64)
    # The arguments in the types of the loop's entry point (the same objects where they
    # are already: C-contiguous arrays of these dtypes, floats and ints).
    call = (
        np.ascontiguousarray(actions, dtype=np.float64),
        np.ascontiguousarray(resets, dtype=np.bool_),
        (float(box[0]), float(box[1])),
        tuple(float(c) for c in force_consts),
        *(np.ascontiguousarray(x, dtype=np.float64) for x in states),
        *args,
        (float(consts[0]), int(consts[1]), int(consts[2])),
        f,
        b,
        out_i,
    )
    threads = n >= THREADS_FROM
    entry = _entries(solve).get(threads)
    if entry is None:  # the entry point skips the dispatcher's typing of every tuple
        loop = _loops(solve)[2 if threads else 1]
        entry = _entries(solve)[threads] = entry_point(loop, *call)
    invalid = entry(*call)
    return None if invalid else Certified(f, b, out_i)


@functools.cache
def _entries(solve: Any) -> dict[bool, Any]:
    """The entry points of the loops of ``solve`` (by ``threads``), made when first used;
    the types of a filter's bound arguments are fixed."""
    return {}
