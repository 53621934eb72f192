"""The safety-filter presets: the names ``--filter`` and the benchmark's ``filters`` take.

A preset is a set of :class:`~ncbf_gym.wrappers.SafetyFilterWrapper` arguments
(:data:`FILTERS`), so this module sits above the wrappers; the core modules (params,
dynamics, barriers, filter) do not import it.

================ ============================================ ================================
name             :class:`~ncbf_gym.wrappers.SafetyFilterWrapper` what it is
================ ============================================ ================================
``none``         no wrapper                                   the policy unfiltered
``ncbf_paper``   ``barrier="ncbf", guard=None``               the paper's NCBF as published
``ncbf``         ``barrier="ncbf", guard="sampled"``          NCBF (soft) + sampled-data guard
                                                              (default)
``ncbf_braking`` ``barrier="ncbf", guard="braking"``          NCBF + the continuous-time
                                                              braking guard (the former
                                                              default)
``guard``        ``barrier="none", guard="sampled"``          the sampled-data guard alone
``hocbf``        ``barrier="hocbf", guard=None``              HOCBF of Xiao & Belta
``headway``      ``barrier="headway", guard=None``            time-headway CBF (Ames et al.)
================ ============================================ ================================
"""

from __future__ import annotations

from typing import Any

from ncbf_gym.experiments.config import check_choice
from ncbf_gym.wrappers import SafetyFilterWrapper

__all__ = ["FILTERS", "FILTER_LABELS", "wrap_filter"]

FILTERS: dict[str, dict[str, Any] | None] = {
    "none": None,
    "ncbf_paper": {"barrier": "ncbf", "guard": None},
    "ncbf": {"barrier": "ncbf", "guard": "sampled"},
    "ncbf_braking": {"barrier": "ncbf", "guard": "braking"},
    "guard": {"barrier": "none", "guard": "sampled"},
    "hocbf": {"barrier": "hocbf", "guard": None},
    "headway": {"barrier": "headway", "guard": None},
}
"""Filter presets by name: ``SafetyFilterWrapper`` arguments, ``None`` for no filter."""

FILTER_LABELS = {
    "none": "none",
    "ncbf_paper": "NCBF (paper)",
    "ncbf": "NCBF + sampled guard",
    "ncbf_braking": "NCBF + braking guard",
    "guard": "sampled guard",
    "hocbf": "HOCBF",
    "headway": "headway CBF",
}
"""Display names of the filter presets (tables, plots)."""


def wrap_filter(env: Any, name: str, **options: Any) -> Any:
    """``env`` behind the filter preset ``name`` (:data:`FILTERS`); ``none`` returns ``env``.

    Args:
        env: A Gymnasium ACC env.
        name: A :data:`FILTERS` name.
        **options: More :class:`~ncbf_gym.wrappers.SafetyFilterWrapper` arguments
            (``time_solver``, ``log_path``, gains, ``lead_decel``).

    Returns:
        The wrapped env, or ``env`` itself for ``none``.

    Raises:
        ConfigError: ``name`` is not a preset (the message lists them).
    """
    check_choice("filter", name, tuple(FILTERS))
    preset = FILTERS[name]
    if preset is None:
        return env
    return SafetyFilterWrapper(env, **preset, **options)
