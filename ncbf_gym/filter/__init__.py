"""The safety filter: the QP of each step projected exactly (the compiled kernel of
:mod:`ncbf_gym.core`), the numeric backends that cross-check it, and the record the
wrappers keep of it.

* :mod:`ncbf_gym.filter.safety_filter` -- :class:`SafetyFilter` and :class:`FilterResult`;
* :mod:`ncbf_gym.filter.backends` -- the problem the numeric backends receive
  (:class:`~ncbf_gym.filter.backends.Problem`) and the backends (proxsuite, qpsolvers);
* :mod:`ncbf_gym.filter.presets` -- the filter presets, the public names of the filters
  (:data:`~ncbf_gym.filter.presets.FILTERS`);
* :mod:`ncbf_gym.filter.record` -- the safety record: the ``info`` keys, the episode
  totals and the intervention log.
"""

from ncbf_gym.filter.presets import FILTER_DESCRIPTIONS, FILTER_LABELS, FILTERS
from ncbf_gym.filter.safety_filter import (
    INTERVENTION_TOL,
    FilterResult,
    SafetyFilter,
    ScalarSolution,
)

__all__ = [
    "SafetyFilter",
    "FilterResult",
    "INTERVENTION_TOL",
    "ScalarSolution",
    "FILTERS",
    "FILTER_LABELS",
    "FILTER_DESCRIPTIONS",
]
