"""The paper's NCBF-CLF-QP controller (eq. 36 with ``u_ref = Fr(v)``) as an agent."""

from __future__ import annotations

from typing import Any

import numpy as np

from ncbf_gym.agents.base import Agent, observation
from ncbf_gym.dynamics import resistance
from ncbf_gym.filter import SafetyFilter
from ncbf_gym.params import ACCParams

__all__ = ["PaperQPAgent"]


class PaperQPAgent(Agent):
    """The paper's controller: the barrier, the relaxed CLF to ``vT``, the input and speed
    limits, no guard (:meth:`ncbf_gym.SafetyFilter.paper`), certifying ``u_ref = Fr(v)``.

    Each step it solves the QP at the observed state and returns the action of the
    optimal force. It is the controller of ``ncbf-gym reproduce`` (Section V) driven
    through the environment's observation; put a safety filter after it to compare.

    Args:
        params: Model parameters.
        barrier: ``"ncbf"`` (the paper) or ``"hocbf"`` (the paper's baseline), or any
            :data:`ncbf_gym.filter.BARRIERS` name.
        solver: QP backend name (``"analytic"``: exact).

    Raises:
        ConfigError: An unknown barrier or solver name.
    """

    name = "paper_qp"

    def __init__(
        self,
        params: ACCParams | dict | None = None,
        barrier: str = "ncbf",
        solver: str = "analytic",
    ) -> None:
        super().__init__(params)
        self.controller = SafetyFilter.paper(barrier, solver=solver, params=self.params)
        self.barrier = barrier

    def force(self, v: float, z: float, v_lead: float) -> float:
        """The QP's optimal force [N] at ``(v, z, v_lead)``."""
        u_ref = float(resistance(v, self.params))
        return float(self.controller.certify(v, z, v_lead, u_ref).u)

    def act(self, obs: Any) -> np.ndarray:
        v, z, v_lead = observation(obs)
        return self.action_of_force(self.force(max(v, 0.0), z, max(v_lead, 0.0)))

    def __repr__(self) -> str:
        return f"PaperQPAgent(barrier={self.barrier!r})"
