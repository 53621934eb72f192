"""Policies for the ACC environments: one protocol (:mod:`ncbf_gym.agents.base`), several agents.

================= ================================================== ===============================
name              agent                                              module
================= ================================================== ===============================
``idm``           Intelligent Driver Model (highway-env's constants) :mod:`ncbf_gym.agents.idm`
``random``        uniform random actions in ``[-1, 1]``              :mod:`ncbf_gym.agents.random`
``constant``      a fixed action (``action=...``)                    :mod:`ncbf_gym.agents.constant`
``full_throttle`` action 1 (``ca M g``) on every step                :mod:`ncbf_gym.agents.constant`
``paper_qp``      the paper's NCBF-CLF-QP controller                 :mod:`ncbf_gym.agents.paper_qp`
``ppo``           a stable-baselines3 PPO policy (``model=...``)     :mod:`ncbf_gym.agents.ppo`
================= ================================================== ===============================

Every agent has ``act(obs) -> action`` and stable-baselines3's ``predict``, so an agent and
an SB3 model can stand in for each other::

    from ncbf_gym.agents import make_agent
    agent = make_agent("idm", params=env.unwrapped.params)
    action, _ = agent.predict(obs)

Agents read only the observation and the :class:`~ncbf_gym.params.ACCParams` they are
given; they import no environment internals.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from ncbf_gym.agents.base import Agent, Policy
from ncbf_gym.errors import ConfigError
from ncbf_gym.params import ACCParams

__all__ = ["AGENTS", "Agent", "Policy", "agent_class", "make_agent"]

_CLASSES = {
    "idm": ("ncbf_gym.agents.idm", "IDMAgent"),
    "random": ("ncbf_gym.agents.random", "RandomAgent"),
    "constant": ("ncbf_gym.agents.constant", "ConstantAgent"),
    "full_throttle": ("ncbf_gym.agents.constant", "FullThrottle"),
    "paper_qp": ("ncbf_gym.agents.paper_qp", "PaperQPAgent"),
    "ppo": ("ncbf_gym.agents.ppo", "PPOAgent"),
}

AGENTS = tuple(_CLASSES)
"""Names :func:`make_agent` knows."""


def agent_class(name: str) -> type[Agent]:
    """The class of an agent name (``ppo`` imports stable-baselines3 only here).

    Raises:
        ConfigError: An unknown name (the message lists the valid ones).
    """
    if not isinstance(name, str) or name not in _CLASSES:
        raise ConfigError(f"unknown agent {name!r}; valid choices are {list(AGENTS)}")
    module, cls = _CLASSES[name]
    return getattr(importlib.import_module(module), cls)


def agent_options(name: str) -> list[str]:
    """Keyword options of an agent (besides ``params``)."""
    sig = inspect.signature(agent_class(name).__init__)
    return [n for n in sig.parameters if n not in ("self", "params")]


def make_agent(name: str, params: ACCParams | dict | None = None, **options: Any) -> Agent:
    """Build an agent by name.

    Args:
        name: One of :data:`AGENTS`.
        params: Model parameters the agent is built for (``None``: the paper's).
        **options: The agent's own options (e.g. ``model="ppo_ncbf"`` for ``ppo``,
            ``action=0.5`` for ``constant``, ``target_speed=20.0`` for ``idm``).

    Raises:
        ConfigError: An unknown name or option (the message lists the valid ones), or an
            invalid value.
    """
    cls = agent_class(name)
    valid = agent_options(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ConfigError(f"unknown option(s) {unknown} of agent {name!r}; valid ones are {valid}")
    return cls(params=ACCParams.coerce(params), **options)
