"""ncbf-gym: safe control and safe RL on adaptive cruise control.

The paper's NCBF-CLF-QP (Yang et al.) as a batched, exact safety filter, with baselines.
"""

from ncbf_gym.errors import (
    ConfigError,
    InputError,
    NCBFError,
    SolverError,
    SolverUnavailableError,
)
from ncbf_gym.filter import FilterResult, SafetyFilter
from ncbf_gym.params import ACCParams

__version__ = "0.1.0"

__all__ = [
    "ACCParams",
    "SafetyFilter",
    "FilterResult",
    "NCBFError",
    "ConfigError",
    "InputError",
    "SolverError",
    "SolverUnavailableError",
    "__version__",
]
