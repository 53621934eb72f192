"""Agents: the protocol (act and SB3's predict), a short episode each, IDM's numbers,
the paper QP against reproduce, the shipped PPO models, and bad names."""

from __future__ import annotations

import math
import sys

import gymnasium as gym
import numpy as np
import pytest
from reference import resistance  # Fr(v) of eq. (26), written out

from ncbf_gym import ACCEnv, ACCParams, ConfigError, SafetyFilterWrapper
from ncbf_gym.agents import AGENTS, Policy, make_agent
from ncbf_gym.agents.idm import IDMAgent
from ncbf_gym.agents.ppo import SHIPPED_MODELS, ScaledObs, load_ppo, model_path
from ncbf_gym.registration import ACC_ID

PARAMS = ACCParams()
OPTIONS = {"ppo": {"model": "ppo_ncbf"}}


def _episode(agent, lead="constant", steps=60, seed=0, filtered=False):
    env = ACCEnv(lead=lead)
    if filtered:
        env = SafetyFilterWrapper(env)
    obs, _ = env.reset(seed=seed)
    agent.reset(seed)
    actions = []
    for _ in range(steps):
        action = agent.act(obs)
        actions.append(float(action[0]))
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            break
    return np.array(actions), env


@pytest.mark.parametrize("name", AGENTS)
def test_every_agent_drives_a_short_episode(name):
    agent = make_agent(name, params=PARAMS, **OPTIONS.get(name, {}))
    assert isinstance(agent, Policy)
    actions, env = _episode(agent, lead="sine")
    assert actions.size > 0
    assert np.all((actions >= -1.0) & (actions <= 1.0))
    obs = env.observation_space.sample()
    a = agent.act(obs)
    assert a.shape == (1,) and a.dtype == np.float32
    # SB3's signature: one observation and a batch
    single, state = agent.predict(obs, deterministic=True)
    assert np.shape(single) == (1,) and state is None
    batch, _ = agent.predict(np.stack([obs, obs, obs]))
    assert np.shape(batch) == (3, 1)


def test_random_agent_is_seeded_per_episode():
    agent = make_agent("random")
    a1, _ = _episode(agent, seed=3)
    a2, _ = _episode(agent, seed=3)
    a3, _ = _episode(agent, seed=4)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, a3)
    assert a1.std() > 0.3  # uniform on [-1, 1]: std 0.577


def test_constant_agents():
    assert np.all(_episode(make_agent("full_throttle"), steps=10)[0] == 1.0)
    assert np.all(_episode(make_agent("constant", action=-0.25), steps=10)[0] == -0.25)
    with pytest.raises(ConfigError, match=r"\[-1, 1\]"):
        make_agent("constant", action=1.5)


def test_idm_defaults_are_highway_env_constants():
    behavior = pytest.importorskip("highway_env.vehicle.behavior")
    idm, agent = behavior.IDMVehicle, IDMAgent(PARAMS)
    assert (agent.comfort_acc_max, agent.comfort_acc_min) == (3.0, -5.0)
    assert (agent.time_wanted, agent.delta, agent.distance_wanted) == (1.5, 4.0, 10.0)
    # the same numbers as highway-env's own IDMVehicle
    assert (agent.comfort_acc_max, agent.comfort_acc_min) == (
        idm.COMFORT_ACC_MAX,
        idm.COMFORT_ACC_MIN,
    )
    assert (agent.time_wanted, agent.delta) == (idm.TIME_WANTED, idm.DELTA)
    assert agent.distance_wanted == idm.DISTANCE_WANTED
    assert agent.target_speed == PARAMS.vT


def test_idm_acceleration_hand_computed():
    agent = IDMAgent(PARAMS)
    v, z, v_lead = 12.0, 40.0, 10.0
    s_star = 10.0 + 12.0 * 1.5 + 12.0 * 2.0 / (2.0 * math.sqrt(15.0))
    expected = 3.0 * (1.0 - (12.0 / 24.0) ** 4 - (s_star / 40.0) ** 2)
    assert agent.acceleration(v, z, v_lead) == pytest.approx(expected)
    # the force realises that acceleration against the resistance
    u = agent.force(v, z, v_lead)
    assert u == pytest.approx(PARAMS.M * expected + float(resistance(v, PARAMS)))
    # free road at the target speed: no acceleration; far below it: a_max
    assert agent.acceleration(24.0, 1e9, 24.0) == pytest.approx(0.0, abs=1e-9)
    assert agent.acceleration(0.0, 1e9, 0.0) == pytest.approx(3.0)


def test_idm_follows_the_paper_lead_without_violating_a0():
    actions, env = _episode(make_agent("idm"), lead="constant", steps=300, seed=1)
    v, z, v_lead = env.unwrapped.acc_state
    assert actions.size == 300
    assert z > PARAMS.a0 and abs(v - v_lead) < 0.5  # settled behind the lead


def test_paper_qp_matches_reproduce():
    from ncbf_gym.experiments.reproduce import simulate

    run = simulate("ncbf", [18.0], steps=100)
    agent = make_agent("paper_qp")
    env = ACCEnv(v0=18.0, lead="constant")
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        obs, *_ = env.step(agent.act(obs))
    v, z, _ = env.unwrapped.acc_state
    # the agent sees float32 observations and float32 actions: close, not bit-equal
    assert v == pytest.approx(run.v[-1, 0], abs=1e-2)
    assert z == pytest.approx(run.z[-1, 0], abs=5e-2)


@pytest.mark.parametrize("name", SHIPPED_MODELS)
def test_shipped_ppo_models_are_sb3_policies(name):
    model = load_ppo(name)
    assert model_path(name).is_file()
    env = gym.make(ACC_ID)
    obs, _ = env.reset(seed=0)
    a_model, _ = model.predict(obs, deterministic=True)
    a_agent = make_agent("ppo", model=name).act(obs)
    np.testing.assert_allclose(a_agent, a_model, rtol=0, atol=0)


@pytest.mark.parametrize("name", SHIPPED_MODELS)
def test_shipped_ppo_models_load_without_the_old_agents_package(name, monkeypatch):
    # they were saved while agents/ was the top-level package `agents`: their pickled
    # policy_kwargs name agents.ppo.ScaledObs, which must not be imported (another
    # distribution may own the name, or a checkout's agents/ may shadow it)
    monkeypatch.setitem(sys.modules, "agents", None)  # `import agents` raises
    model = load_ppo(name)
    assert type(model.policy.features_extractor) is ScaledObs
    assert model.policy.features_extractor.scale.tolist() == [30.0, 100.0, 30.0]


def test_shipped_ppo_follows_the_paper_lead_with_the_filter():
    agent = make_agent("ppo", model="ppo_ncbf")
    actions, env = _episode(agent, lead="constant", steps=300, seed=2, filtered=True)
    v, z, v_lead = env.unwrapped.acc_state
    assert actions.size == 300 and z >= PARAMS.a0
    assert abs(v - v_lead) < 1.0


def test_bad_names_and_options_list_the_valid_ones():
    with pytest.raises(ConfigError, match=r"valid choices are.*'idm'"):
        make_agent("bogus")
    with pytest.raises(ConfigError, match="valid ones are"):
        make_agent("idm", speed=3.0)
    with pytest.raises(ConfigError, match="not found"):
        make_agent("ppo", model="/nonexistent/model.zip")
    with pytest.raises(ConfigError, match="comfort_acc_min"):
        make_agent("idm", comfort_acc_min=1.0)
