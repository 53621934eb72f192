"""Gymnasium environments of the ACC problem.

* :class:`ACCEnv` -- the paper's longitudinal dynamics with a lead vehicle (``ncbf_gym/ACC-v0``).
* :mod:`ncbf_gym.envs.task` -- the rules every ACC environment applies: reward, cost,
  termination, observation bounds, the checks of the lead and of the initial state.

The environments import no QP solver: a safety filter is added around them with
:class:`ncbf_gym.wrappers.SafetyFilterWrapper`.
"""

from ncbf_gym.envs.acc import ACCEnv

__all__ = ["ACCEnv"]
