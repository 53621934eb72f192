"""The safety-filter presets: the public names of the filters, everywhere.

``SafetyFilter.from_preset(name)``, ``SafetyFilterWrapper(env, preset=name)``,
``VectorSafetyFilterWrapper(env, preset=name)``, ``ncbf-gym train --filter NAME``, the
benchmark config's ``filters`` (``ncbf`` or ``{label: {preset: ncbf, ...}}``), the
training config's ``filter`` and the pre-filtered Gymnasium ids
(:data:`ncbf_gym.registration.PRESET_IDS`) take these names, and a name means the same
``barrier`` and ``guard`` everywhere:

================ ============================== ============================================
name             ``barrier``, ``guard``         what it is (pre-filtered id)
================ ============================== ============================================
``none``         no filter                      the policy unfiltered (``ACC-v0``)
``ncbf_paper``   ``"ncbf"``, ``None``           the paper's NCBF as published
                                                (``ACC-NCBFPaper-v0``)
``ncbf``         ``"ncbf_implicit"``,           the NCBF row at the end of the sample
                 ``"sampled"``                  (soft) + sampled-data guard, the default
                                                (``ACC-NCBF-v0``)
``ncbf_braking`` ``"ncbf"``, ``"braking"``      NCBF + the continuous-time braking guard,
                                                the former default (``ACC-NCBFBraking-v0``)
``guard``        ``"none"``, ``"sampled"``      the sampled-data guard alone
                                                (``ACC-Guard-v0``)
``hocbf``        ``"hocbf"``, ``None``          HOCBF of Xiao & Belta (``ACC-HOCBF-v0``)
``headway``      ``"headway"``, ``None``        time-headway CBF, Ames et al.
                                                (``ACC-Headway-v0``)
================ ============================== ============================================

``barrier=`` and ``guard=`` stay for fine control. Given together with a preset, an
explicit ``barrier`` or ``guard`` wins over the preset's (as a ``gym.make`` keyword wins
over the id's registered ones): ``preset="ncbf_paper", guard="sampled"`` is the paper's
explicit row soft below the sampled guard (the default before the implicit row,
docs/design.md "The implicit NCBF row"). Every other keyword (``clf``, gains,
``lead_decel``, ...) is passed on unchanged.
The preset ``none`` is no filter: the wrappers and :meth:`SafetyFilter.from_preset` refuse
it (use the env without a wrapper; :func:`ncbf_gym.wrappers.wrap_filter` returns the env).
"""

from __future__ import annotations

from typing import Any

from ncbf_gym.errors import ConfigError

__all__ = [
    "DEFAULT_PRESET",
    "FILTERS",
    "FILTER_DESCRIPTIONS",
    "FILTER_LABELS",
    "UNSET",
    "check_preset",
    "preset_arguments",
]


class _Unset:
    """The type of :data:`UNSET`: an argument that was not given."""

    def __repr__(self) -> str:
        return "UNSET"


UNSET: Any = _Unset()
"""Default of a ``guard`` argument that was not given (``None`` means "no guard")."""

FILTERS: dict[str, dict[str, Any] | None] = {
    "none": None,
    "ncbf_paper": {"barrier": "ncbf", "guard": None},
    "ncbf": {"barrier": "ncbf_implicit", "guard": "sampled"},
    "ncbf_braking": {"barrier": "ncbf", "guard": "braking"},
    "guard": {"barrier": "none", "guard": "sampled"},
    "hocbf": {"barrier": "hocbf", "guard": None},
    "headway": {"barrier": "headway", "guard": None},
}
"""Filter presets by name: their ``barrier`` and ``guard``, ``None`` for no filter."""

DEFAULT_PRESET = "ncbf"
"""The preset of ``SafetyFilter()`` and ``SafetyFilterWrapper(env)`` without arguments."""

FILTER_LABELS: dict[str, str] = {
    "none": "none",
    "ncbf_paper": "NCBF (paper)",
    "ncbf": "implicit NCBF + sampled guard",
    "ncbf_braking": "NCBF + braking guard",
    "guard": "sampled guard",
    "hocbf": "HOCBF",
    "headway": "headway CBF",
}
"""Display names of the filter presets (tables, plots)."""

FILTER_DESCRIPTIONS: dict[str, str] = {
    "none": "no filter: the policy unfiltered",
    "ncbf_paper": "the paper's NCBF as published, no guard",
    "ncbf": "NCBF row at the end of the sample, soft below the sampled-data braking guard "
    "(the wrappers' default)",
    "ncbf_braking": "NCBF + the continuous-time braking guard (the former default)",
    "guard": "the sampled-data braking guard alone, no barrier",
    "hocbf": "HOCBF of Xiao & Belta, no guard",
    "headway": "time-headway CBF (Ames et al.), no guard",
}
"""One line per preset: what is inside (``--help``, docs)."""


def check_preset(name: Any, where: str = "filter preset") -> str:
    """``name`` if it is a preset, else a ``ConfigError`` naming it and listing the presets."""
    if not isinstance(name, str) or name not in FILTERS:
        raise ConfigError(f"unknown {where} {name!r}; valid presets are {list(FILTERS)}")
    return name


def preset_arguments(
    preset: str | None, barrier: str | None = None, guard: Any = UNSET
) -> dict[str, Any]:
    """The ``barrier`` and ``guard`` of ``preset``, an explicit ``barrier``/``guard`` winning.

    Args:
        preset: A :data:`FILTERS` name other than ``none``; ``None`` for
            :data:`DEFAULT_PRESET`.
        barrier: A barrier name that replaces the preset's, or ``None`` to keep it.
        guard: A guard name or ``None`` (no guard) that replaces the preset's, or
            :data:`UNSET` to keep it.

    Returns:
        ``{"barrier": ..., "guard": ...}`` (the names are checked by ``SafetyFilter``).

    Raises:
        ConfigError: ``preset`` is not a preset (the message lists them) or is ``none``.
    """
    name = DEFAULT_PRESET if preset is None else check_preset(preset)
    arguments = FILTERS[name]
    if arguments is None:
        raise ConfigError(
            "preset 'none' is no filter: use the env without a safety-filter wrapper "
            f"(or one of {[n for n, a in FILTERS.items() if a is not None]})"
        )
    out = dict(arguments)
    if barrier is not None:
        out["barrier"] = barrier
    if guard is not UNSET:
        out["guard"] = guard
    return out
