"""The benchmark grid: its config (agents, filter presets, lead scenarios, seeds) and cells.

:func:`load_benchmark_config` reads and validates ``benchmark.yaml`` (or another file) into
a :class:`BenchmarkConfig`; :meth:`BenchmarkConfig.cells` lists its cells (:class:`Cell`:
with a seed, one episode) in grid order. Every bad key, type, value or name fails here,
before any episode runs.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ncbf_gym.agents import AGENTS, agent_options, make_agent
from ncbf_gym.errors import ConfigError
from ncbf_gym.experiments.config import (
    check_choice,
    check_float,
    check_int,
    check_keys,
    check_str,
    config_path,
    load_yaml,
)
from ncbf_gym.experiments.presets import FILTERS
from ncbf_gym.lead import LEAD_PROFILES, make_lead
from ncbf_gym.params import ACCParams
from ncbf_gym.registration import MAX_EPISODE_STEPS

__all__ = [
    "AgentSpec",
    "ScenarioSpec",
    "BenchmarkConfig",
    "Cell",
    "load_benchmark_config",
]

_CONFIG_KEYS = (
    "agents",
    "filters",
    "scenarios",
    "seeds",
    "max_steps",
    "workers",
    "params",
    "quick",
)
_QUICK_KEYS = ("agents", "filters", "scenarios", "seeds", "max_steps")
_SCENARIO_KEYS = ("lead", "v0", "z0")


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """An agent of the grid: :func:`ncbf_gym.agents.make_agent` ``name`` and its options."""

    name: str
    options: tuple[tuple[str, Any], ...] = ()

    def build(self, params: ACCParams):
        """A fresh agent for ``params``."""
        return make_agent(self.name, params=params, **dict(self.options))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **dict(self.options)}


@dataclasses.dataclass(frozen=True)
class ScenarioSpec:
    """A lead scenario: a lead profile (name or ``{name, **overrides}``) and the start.

    Attributes:
        lead: A built-in lead name or a mapping ``{"name": ..., **overrides}`` as JSON text
            (kept hashable).
        v0: Initial speed [m/s]; ``None`` draws ``U[0, 30]`` from the seed.
        z0: Initial gap [m]; ``None`` is ``params.z0`` (100 m).
    """

    lead: str
    v0: float | None = None
    z0: float | None = None

    def lead_spec(self) -> Any:
        return json.loads(self.lead) if self.lead.startswith("{") else self.lead

    def to_dict(self) -> dict[str, Any]:
        return {"lead": self.lead_spec(), "v0": self.v0, "z0": self.z0}


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell of the grid; with a seed, it determines an episode completely.

    Attributes:
        agent: Agent label.
        agent_spec: How to build the agent.
        filter: Filter preset name.
        scenario: Scenario label.
        scenario_spec: Lead profile and start.
        params: ``ACCParams`` overrides as sorted ``(name, value)`` pairs.
        max_steps: Episode length [steps].
    """

    agent: str
    agent_spec: AgentSpec
    filter: str
    scenario: str
    scenario_spec: ScenarioSpec
    params: tuple[tuple[str, Any], ...] = ()
    max_steps: int = MAX_EPISODE_STEPS


def _agent_spec(label: str, value: Any, params: ACCParams) -> AgentSpec:
    where = f"agents.{label}"
    if not isinstance(value, Mapping) or "name" not in value:
        raise ConfigError(f"{where}={value!r} is invalid: expected a mapping with a 'name' key")
    name = check_choice(f"agent ({where}.name)", value["name"], AGENTS)
    options = {k: v for k, v in value.items() if k != "name"}
    valid = agent_options(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ConfigError(
            f"unknown option(s) {unknown} of agent {name!r} in {where}; valid ones are {valid}"
        )
    if name == "ppo":
        # Lazy: ncbf_gym.agents.ppo imports torch and stable-baselines3 when they are there.
        from ncbf_gym.agents.ppo import SHIPPED_MODELS

        if importlib.util.find_spec("stable_baselines3") is None:
            raise ConfigError(
                f"agent {label!r} is a PPO policy, which needs stable-baselines3 and torch: "
                'pip install "ncbf-gym[rl]" (or leave the PPO agents out of the config)'
            )

        model = check_str(f"{where}.model", options.get("model", "ppo_ncbf"))
        if model not in SHIPPED_MODELS and not Path(model).is_file():
            raise ConfigError(
                f"PPO model {model!r} in {where}.model not found: expected a shipped model "
                f"{list(SHIPPED_MODELS)} or the path of a .zip"
            )
    spec = AgentSpec(name, tuple(sorted(options.items())))
    if name != "ppo":  # option values fail here, before any work (a PPO agent loads a model)
        try:
            spec.build(params)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc
    return spec


def _scenario_spec(label: str, value: Any, params: ACCParams) -> ScenarioSpec:
    where = f"scenarios.{label}"
    d = check_keys(where, value, _SCENARIO_KEYS, ("lead",))
    lead = d["lead"]
    if isinstance(lead, str):
        check_choice(f"lead profile ({where}.lead)", lead, LEAD_PROFILES)
        text = lead
    elif isinstance(lead, Mapping):
        text = json.dumps(dict(lead), sort_keys=True)
    else:
        raise ConfigError(
            f"{where}.lead={lead!r} is invalid: expected a lead name {list(LEAD_PROFILES)} "
            "or a mapping {name: ..., **overrides}"
        )
    make_lead(lead, params)  # unknown lead names and parameters fail here, before any work
    v0 = None if d.get("v0") is None else check_float(f"{where}.v0", d["v0"], 0.0, 100.0)
    z0 = (
        None
        if d.get("z0") is None
        else check_float(f"{where}.z0", d["z0"], 0.0, 1000.0, lo_open=True)  # z <= 0: a crash
    )
    return ScenarioSpec(text, v0, z0)


def _seeds(where: str, value: Any) -> tuple[int, ...]:
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"{where}=[] is invalid: expected one or more seeds")
        seeds = tuple(check_int(f"{where}[]", s, 0) for s in value)
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"{where}={value!r} is invalid: seeds must be distinct")
        return seeds
    return tuple(range(check_int(where, value, 1, 10_000)))


def _names(where: str, value: Any, valid: Sequence[str]) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{where}={value!r} is invalid: expected a non-empty list of names")
    out = tuple(check_choice(where.rstrip("s").split(".")[-1], x, valid) for x in value)
    if len(set(out)) != len(out):
        raise ConfigError(f"{where}={list(value)!r} is invalid: names must be distinct")
    return out


@dataclasses.dataclass(frozen=True)
class BenchmarkConfig:
    """A validated benchmark grid.

    Attributes:
        agents: Agent label -> :class:`AgentSpec`, in grid order.
        filters: Filter presets (:data:`ncbf_gym.experiments.presets.FILTERS` names).
        scenarios: Scenario label -> :class:`ScenarioSpec`.
        seeds: Seeds; each is one episode per cell.
        max_steps: Episode length [steps] (300 = 30 s).
        workers: Local worker processes (1: run in this process).
        params: ``ACCParams`` overrides (a dict).
        quick: The reduced grid of ``--quick`` (``agents``, ``filters``, ``scenarios``,
            ``seeds``, ``max_steps``), or ``None``.
    """

    agents: dict[str, AgentSpec]
    filters: tuple[str, ...]
    scenarios: dict[str, ScenarioSpec]
    seeds: tuple[int, ...]
    max_steps: int = MAX_EPISODE_STEPS
    workers: int = 1
    params: dict[str, Any] = dataclasses.field(default_factory=dict)
    quick: dict[str, Any] | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "benchmark config"):
        """Validate a config mapping (the contents of ``benchmark.yaml``)."""
        d = check_keys(where, data, _CONFIG_KEYS, ("agents", "filters", "scenarios", "seeds"))
        params_d = check_keys("params", d.get("params") or {}, ACCParams.__dataclass_fields__)
        params = ACCParams.coerce(params_d)
        agents_d = d["agents"]
        if not isinstance(agents_d, Mapping) or not agents_d:
            raise ConfigError(
                f"agents={agents_d!r} is invalid: expected a mapping label -> {{name: ...}}"
            )
        agents = {str(k): _agent_spec(str(k), v, params) for k, v in agents_d.items()}
        filters = _names("filters", d["filters"], tuple(FILTERS))
        scen_d = d["scenarios"]
        if not isinstance(scen_d, Mapping) or not scen_d:
            raise ConfigError(
                f"scenarios={scen_d!r} is invalid: expected a mapping label -> {{lead: ...}}"
            )
        scenarios = {str(k): _scenario_spec(str(k), v, params) for k, v in scen_d.items()}
        seeds = _seeds("seeds", d["seeds"])
        max_steps = check_int("max_steps", d.get("max_steps", MAX_EPISODE_STEPS), 1, 100_000)
        workers = check_int("workers", d.get("workers", 1), 1, 256)
        quick = None
        if d.get("quick") is not None:
            q = check_keys("quick", d["quick"], _QUICK_KEYS)
            quick = {}
            if "agents" in q:
                quick["agents"] = _names("quick.agents", q["agents"], tuple(agents))
            if "filters" in q:
                quick["filters"] = _names("quick.filters", q["filters"], filters)
            if "scenarios" in q:
                quick["scenarios"] = _names("quick.scenarios", q["scenarios"], tuple(scenarios))
            if "seeds" in q:
                quick["seeds"] = _seeds("quick.seeds", q["seeds"])
            if "max_steps" in q:
                quick["max_steps"] = check_int("quick.max_steps", q["max_steps"], 1, 100_000)
        return cls(agents, filters, scenarios, seeds, max_steps, workers, params_d, quick)

    @property
    def acc_params(self) -> ACCParams:
        return ACCParams.coerce(self.params)

    def quick_grid(self) -> BenchmarkConfig:
        """The reduced grid of the ``quick`` block (the full grid if there is none)."""
        q = self.quick or {}
        return self.select(
            agents=q.get("agents"),
            filters=q.get("filters"),
            scenarios=q.get("scenarios"),
        ).replace(seeds=q.get("seeds", self.seeds), max_steps=q.get("max_steps", self.max_steps))

    def select(
        self,
        agents: Sequence[str] | None = None,
        filters: Sequence[str] | None = None,
        scenarios: Sequence[str] | None = None,
        seeds: int | None = None,
    ) -> BenchmarkConfig:
        """A sub-grid: only the named agents, filters, scenarios; seeds ``0 .. seeds-1``.

        Raises:
            ConfigError: A name that is not in this grid (the message lists the valid ones).
        """
        changes: dict[str, Any] = {}
        if agents is not None:
            names = _names("agents", list(agents), tuple(self.agents))
            changes["agents"] = {k: self.agents[k] for k in names}
        if filters is not None:
            changes["filters"] = _names("filters", list(filters), self.filters)
        if scenarios is not None:
            names = _names("scenarios", list(scenarios), tuple(self.scenarios))
            changes["scenarios"] = {k: self.scenarios[k] for k in names}
        if seeds is not None:
            changes["seeds"] = _seeds("seeds", seeds)
        return self.replace(**changes)

    def replace(self, **changes: Any) -> BenchmarkConfig:
        """A copy with some fields changed."""
        if "workers" in changes:
            check_int("workers", changes["workers"], 1, 256)
        return dataclasses.replace(self, **changes)

    def cells(self) -> list[Cell]:
        """Every cell in grid order: agents, then filters, then scenarios."""
        params = tuple(sorted(self.params.items()))
        return [
            Cell(a, spec, f, s, self.scenarios[s], params, self.max_steps)
            for a, spec in self.agents.items()
            for f in self.filters
            for s in self.scenarios
        ]

    def tasks(self) -> list[tuple[Cell, int]]:
        """Every ``(cell, seed)`` in grid order (seeds innermost)."""
        return [(cell, seed) for cell in self.cells() for seed in self.seeds]

    def to_dict(self) -> dict[str, Any]:
        """The resolved config (YAML-ready)."""
        out: dict[str, Any] = {
            "agents": {k: v.to_dict() for k, v in self.agents.items()},
            "filters": list(self.filters),
            "scenarios": {k: v.to_dict() for k, v in self.scenarios.items()},
            "seeds": list(self.seeds),
            "max_steps": self.max_steps,
            "workers": self.workers,
            "params": dict(self.params),
        }
        if self.quick is not None:
            out["quick"] = {
                k: list(v) if isinstance(v, tuple) else v for k, v in self.quick.items()
            }
        return out


def load_benchmark_config(path: str | Path | None = None, *, quick: bool = False):
    """Load and validate a benchmark config (default: the shipped ``benchmark.yaml``).

    Args:
        path: YAML file.
        quick: Return its reduced ``quick`` grid.

    Raises:
        ConfigError: An unknown key, a wrong type, an out-of-range value or an unknown
            agent, filter or scenario name.
    """
    path = config_path("benchmark.yaml") if path is None else Path(path)
    config = BenchmarkConfig.from_dict(load_yaml(path), where=str(path.name))
    return config.quick_grid() if quick else config
