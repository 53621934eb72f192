"""Bad input everywhere: each case raises an error of the ``NCBFError`` tree whose message
names the offending value (and the valid choices, for names). One test per case.

Cases already covered elsewhere (``test_filter``, ``test_envs``, ``test_vector``,
``test_params``, ``test_benchmark``, ``test_train``, ``test_highway``) are not repeated.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from ncbf_gym import ACCEnv, ACCParams, SafetyFilter, dynamics
from ncbf_gym.agents import AGENTS, make_agent
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.errors import ConfigError, InputError, NCBFError
from ncbf_gym.experiments.config import config_path
from ncbf_gym.wrappers import SafetyFilterWrapper, VectorSafetyFilterWrapper, wrap_filter

P = ACCParams()
NAN, INF = float("nan"), float("inf")


def _raises(kind, fn, *needles):
    with pytest.raises(kind) as info:
        fn()
    assert isinstance(info.value, NCBFError)
    message = str(info.value)
    for needle in needles:
        assert needle in message, (needle, message)


# ---------------------------------------------------------------------- observations
BAD_OBS = {
    "nan": np.array([NAN, 50.0, 10.0], np.float32),
    "inf": np.array([10.0, INF, 10.0]),
    "short": np.zeros(2),
    "long": np.zeros(4),
    "text": "fast",
}
BAD_BATCH = {
    "nan_row": np.array([[20.0, 50.0, 10.0], [20.0, NAN, 10.0]], np.float32),
    "inf_row": np.array([[-INF, 50.0, 10.0]]),
    "wide": np.zeros((2, 4)),
    "3d": np.zeros((2, 2, 3)),
}


@pytest.mark.parametrize("obs", list(BAD_OBS))
@pytest.mark.parametrize("name", AGENTS)
def test_agent_act_rejects_bad_observations(name, obs):
    agent = make_agent(name)
    _raises(InputError, lambda: agent.act(BAD_OBS[obs]), "observation")


@pytest.mark.parametrize("obs", list(BAD_BATCH))
@pytest.mark.parametrize("name", AGENTS)
def test_agent_predict_rejects_bad_observations(name, obs):
    agent = make_agent(name)
    _raises(InputError, lambda: agent.predict(BAD_BATCH[obs]), "observation")


# ---------------------------------------------------------------------- states and actions
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ((10.0, 50.0, INF, 0.0), "v_lead must be finite"),
        ((10.0, 50.0, 10.0, -INF), "u_ref must be finite"),
        ((None, 50.0, 10.0, 0.0), "v=None"),
        (([1.0, NAN], 50.0, 10.0, 0.0), "v must be finite"),
        ((np.ones((2, 3)), np.ones((3, 2)), 10.0, 0.0), "shapes do not broadcast"),
    ],
)
def test_filter_rejects_bad_states(args, needle):
    _raises(InputError, lambda: SafetyFilter().certify(*args), needle)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ((NAN, 50.0, 10.0, 0.0), "v must be finite"),
        ((10.0, INF, 10.0, 0.0), "z must be finite"),
        ((10.0, 50.0, 10.0, NAN), "u must be finite"),
        ((np.array([1.0, 2.0]), 50.0, 10.0, np.array([0.0, INF])), "u must be finite"),
        ((np.array([1.0]), np.array([NAN]), 10.0, 0.0), "z must be finite"),
    ],
)
def test_dynamics_step_never_returns_nan(args, needle):
    _raises(InputError, lambda: dynamics.step(*args, P), needle)


@pytest.mark.parametrize("dt", [NAN, -0.1, 0.0, "x", [0.1, 0.2]])
def test_dynamics_step_names_a_bad_period(dt):
    _raises(InputError, lambda: dynamics.step(10.0, 50.0, 10.0, 0.0, P, dt=dt), f"dt={dt!r}")


@pytest.mark.parametrize(
    ("options", "needle"), [({"v0": NAN}, "v0=nan"), ({"z0": INF}, "z0=inf"), ({"z0": "x"}, "z0")]
)
def test_env_reset_rejects_bad_options(options, needle):
    _raises(InputError, lambda: ACCEnv().reset(seed=0, options=options), needle)


@pytest.mark.parametrize(
    ("actions", "needle"),
    [
        (np.zeros((3, 2)), "shape (3, 2)"),
        (np.zeros(2), "shape (2,)"),
        ("go", "'go'"),
        (np.array([[0.0], [-INF], [0.0]]), "environments [1] are not finite"),
    ],
)
def test_vector_env_rejects_bad_actions(actions, needle):
    venv = ACCVectorEnv(3)
    venv.reset(seed=0)
    _raises(InputError, lambda: venv.step(actions), needle)


@pytest.mark.parametrize(
    ("options", "needle"),
    [({"v0": [1.0, NAN, 2.0]}, "v0=nan"), ({"z0": [1.0, 2.0, -3.0]}, "z0=-3.0")],
)
def test_vector_env_reset_rejects_bad_options(options, needle):
    _raises(InputError, lambda: ACCVectorEnv(3).reset(seed=0, options=options), needle)


@pytest.mark.parametrize(
    ("actions", "needle"),
    [
        (np.zeros(4), "shape (4,)"),
        ("go", "'go'"),
        (np.array([[NAN], [0.0], [0.0]]), "environments [0] are not finite"),
    ],
)
def test_vector_wrapper_rejects_bad_actions(actions, needle):
    venv = VectorSafetyFilterWrapper(ACCVectorEnv(3))
    venv.reset(seed=0)
    _raises(InputError, lambda: venv.step(actions), needle)


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [("_z", NAN, "z must be finite"), ("_v", -1.0, "v must be >= 0"), ("_vl", INF, "v_lead must")],
)
@pytest.mark.parametrize("n", [3, 4096])  # the one-thread and the threaded batch loop
def test_vector_wrapper_names_a_bad_state(field, value, needle, n):
    """A vector env whose state is not valid (here one put there by hand) gets the
    certify error naming the argument, from the batched path as from the scalar one."""
    venv = VectorSafetyFilterWrapper(ACCVectorEnv(n))
    venv.reset(seed=0)
    getattr(venv.unwrapped, field)[1] = value
    _raises(InputError, lambda: venv.step(np.zeros((n, 1))), needle)


@pytest.mark.parametrize("action", [None, np.array([INF]), np.zeros(3), {"a": 1}])
def test_wrapper_rejects_bad_actions(action):
    env = SafetyFilterWrapper(ACCEnv())
    env.reset(seed=0)
    _raises(InputError, lambda: env.step(action), "action")


# ---------------------------------------------------------------------- ACCParams
@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"d": "ab"}, "ACCParams.d='ab'"),
        ({"d": (0.1, NAN)}, "ACCParams.d="),
        ({"vf": 60.0}, "ACCParams.vf=60.0"),
        ({"chi3": -1.0}, "ACCParams.chi3=-1.0"),
        ({"cd": 3.0}, "ACCParams.cd=3.0"),
        ({"dt": 2.0}, "ACCParams.dt=2.0"),
        ({"vT": "fast"}, "ACCParams.vT='fast'"),
        ({"p": None}, "ACCParams.p=None"),
    ],
)
def test_invalid_params(changes, needle):
    _raises(ConfigError, lambda: ACCParams(**changes), needle, "expected")


# ---------------------------------------------------------------------- configs
PPO = yaml.safe_load(config_path("ppo.yaml").read_text())
BENCHMARK = yaml.safe_load(config_path("benchmark.yaml").read_text())
BLOCK = "ncbf_gym/ACC-v0"
SCENARIOS = BENCHMARK["scenarios"]


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"n_timesteps": "many"}, "'many'"),
        ({"n_envs": 100}, "n_envs=100"),
        ({"learning_rate": "fast"}, "'fast'"),
        ({"gamma": 1.5}, "gamma=1.5"),
        ({"gae_lambda": 2.0}, "gae_lambda=2.0"),
        ({"n_epochs": 2.5}, "n_epochs=2.5"),
        ({"seed": True}, "seed=True"),
        ({"policy": "CnnPolicy"}, "'CnnPolicy'"),
        ({"env_kwargs": {"leed": "random"}}, "'leed'"),
        ({"obs_scale": [1.0, -1.0, 1.0]}, "obs_scale"),
        ({"eval_leads": ["moon"]}, "'moon'"),
        ({"policy_kwargs": {"net_arch": "big"}}, "'big'"),
    ],
)
def test_bad_ppo_config(tmp_path, change, needle):
    from ncbf_gym.experiments.training import load_ppo_config

    data = copy.deepcopy(PPO)
    data[BLOCK].update(change)
    path = tmp_path / "ppo.yaml"
    path.write_text(yaml.safe_dump(data))
    _raises(ConfigError, lambda: load_ppo_config(path), needle)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"max_steps": -3}, "max_steps=-3"),
        ({"seeds": [0, "a"]}, "'a'"),
        ({"seeds": [-1]}, "-1"),
        ({"workers": "two"}, "'two'"),
        ({"params": {"M": "heavy"}}, "'heavy'"),
        ({"scenarios": {**SCENARIOS, "paper": {"lead": "brake", "v0": -1}}}, "v0=-1"),
        ({"scenarios": {**SCENARIOS, "paper": {"lead": "brake", "z0": -1}}}, "z0=-1"),
        ({"scenarios": {**SCENARIOS, "paper": {"lead": "brake", "z0": 0}}}, "z0=0"),
        (
            {"agents": {"x": {"name": "idm", "time_wanted": -1}}},
            "agents.x: IDMAgent: time_wanted=-1",
        ),
        ({"agents": {"x": {"name": "random", "seed": "s"}}}, "agents.x: RandomAgent: seed='s'"),
        ({"agents": {"x": {"name": "constant", "action": 5}}}, "agents.x: ConstantAgent: action=5"),
        (
            {"scenarios": {**SCENARIOS, "paper": {"lead": {"name": "brake", "decel": 100}}}},
            "decel=100",
        ),
        ({"agents": {"x": {"name": "idm", "speed": 3}}}, "'speed'"),
        ({"filters": []}, "filters"),
        ({"quick": {"foo": 1}}, "'foo'"),
    ],
)
def test_bad_benchmark_config(tmp_path, change, needle):
    from ncbf_gym.experiments.benchmark import load_benchmark_config

    data = {**copy.deepcopy(BENCHMARK), **change}
    path = tmp_path / "benchmark.yaml"
    path.write_text(yaml.safe_dump(data))
    _raises(ConfigError, lambda: load_benchmark_config(path), needle)


@pytest.mark.parametrize(
    ("config", "needle"),
    [
        ({"simulation_frequency": "10"}, "'10'"),
        ({"policy_frequency": 0}, "policy_frequency"),
        ({"screen_width": -1}, "screen_width"),
        ({"screen_height": "tall"}, "'tall'"),
        ({"scaling": INF}, "scaling"),
        ({"centering_position": [0.2]}, "centering_position"),
        ({"render_agent": 3}, "render_agent"),
        ({"duration": NAN}, "duration"),
        ({"road_length": -1.0}, "road_length"),
    ],
)
def test_bad_highway_config(config, needle):
    from ncbf_gym.envs.highway import ACCHighwayEnv

    _raises(ConfigError, lambda: ACCHighwayEnv(**config), needle)


# ---------------------------------------------------------------------- unknown names
def _names():
    from ncbf_gym.experiments.benchmark import load_benchmark_config
    from ncbf_gym.experiments.soak import run_soak
    from ncbf_gym.experiments.solver_table import solver_table
    from ncbf_gym.lead import make_lead

    return {
        "barrier": (lambda: SafetyFilter(barrier="cbf"), "'cbf'", "'ncbf'"),
        "guard": (lambda: SafetyFilter(guard="stop"), "'stop'", "'braking'"),
        "solver": (lambda: SafetyFilter(solver="gurobi_typo"), "'gurobi_typo'", "'daqp'"),
        "solver_type": (lambda: SafetyFilter(solver=3), "solver=3", "'analytic'"),
        "on_failure": (lambda: SafetyFilter(on_failure="ignore"), "'ignore'", "'raise'"),
        "agent": (lambda: make_agent("pid"), "'pid'", "'idm'"),
        "lead": (lambda: make_lead("crash"), "'crash'", "'brake'"),
        "lead_in_env": (lambda: ACCEnv(lead="crash"), "'crash'", "'stop_and_go'"),
        "scenario": (
            lambda: load_benchmark_config().select(scenarios=["moon"]),
            "'moon'",
            "'paper'",
        ),
        "filter_preset": (lambda: wrap_filter(ACCEnv(), "cbf"), "'cbf'", "'ncbf_paper'"),
        "wrapper_barrier": (lambda: SafetyFilterWrapper(ACCEnv(), barrier="x"), "'x'", "'hocbf'"),
        "wrapper_option": (lambda: SafetyFilterWrapper(ACCEnv(), gard=1), "'gard'", "'guard'"),
        "vector_barrier": (
            lambda: VectorSafetyFilterWrapper(ACCVectorEnv(2), barrier="x"),
            "'x'",
            "'headway'",
        ),
        "render_mode": (lambda: ACCEnv(render_mode="human"), "'human'", "'rgb_array'"),
        "soak_capability": (lambda: run_soak(10, capability="far"), "'far'", "'beyond'"),
        "table_solver": (lambda: solver_table(5, solvers=["gurobi"]), "'gurobi'", "'daqp'"),
    }


@pytest.mark.parametrize(
    "case",
    [
        "barrier",
        "guard",
        "solver",
        "solver_type",
        "on_failure",
        "agent",
        "lead",
        "lead_in_env",
        "scenario",
        "filter_preset",
        "wrapper_barrier",
        "wrapper_option",
        "vector_barrier",
        "render_mode",
        "soak_capability",
        "table_solver",
    ],
)
def test_unknown_name_lists_the_valid_ones(case):
    fn, bad, valid = _names()[case]
    _raises(ConfigError, fn, bad, valid)
