"""ncbf-gym: safe control and safe RL on adaptive cruise control.

The paper's NCBF-CLF-QP (Yang et al.) as a batched, exact safety filter, with baselines.
"""

from ncbf_gym.envs.acc import ACCEnv
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.errors import (
    ConfigError,
    InputError,
    MissingExtraError,
    MissingRecordError,
    NCBFError,
    SolverError,
    SolverUnavailableError,
)
from ncbf_gym.filter import FilterResult, SafetyFilter
from ncbf_gym.params import ACCParams
from ncbf_gym.registration import register_envs
from ncbf_gym.wrappers import FilteredEnv, SafetyFilterWrapper, VectorSafetyFilterWrapper

register_envs()

__version__ = "0.1.0"

__all__ = [
    "ACCParams",
    "ACCEnv",
    "ACCVectorEnv",
    "SafetyFilterWrapper",
    "VectorSafetyFilterWrapper",
    "FilteredEnv",
    "SafetyFilter",
    "FilterResult",
    "NCBFError",
    "ConfigError",
    "InputError",
    "SolverError",
    "SolverUnavailableError",
    "MissingRecordError",
    "MissingExtraError",
    "__version__",
]
