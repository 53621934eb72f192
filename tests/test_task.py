"""The ACC task's rules (ncbf_gym.envs.task) against hand-computed values, on floats and
arrays, and that ACCEnv, ACCVectorEnv and ACCHighwayEnv apply them."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ncbf_gym.envs.task as task_module
import ncbf_gym.envs.vector as vector_module
from ncbf_gym import ACCEnv, ACCParams, ConfigError, InputError
from ncbf_gym.envs.task import COMFORT_WEIGHT, GAP_RANGE, V0_RANGE, ACCTask, top_speed
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.lead import make_lead

P = ACCParams()  # the paper's: vT = 24 m/s, a0 = 10 m, vmax = 55 m/s, dt = 0.1 s
U_MAX = 0.4 * 1650.0 * 9.81  # [N] ca M g = cd M g = 6474.6 N
TASK = ACCTask(P)


def _highway_available() -> bool:
    try:
        import highway_env  # noqa: F401
    except ImportError:
        return False
    return True


def _highway(**config):
    """An ``ACCHighwayEnv`` (the test is skipped without highway-env)."""
    pytest.importorskip("highway_env")
    from ncbf_gym.envs.highway import ACCHighwayEnv

    return ACCHighwayEnv(**config)


# ---------------------------------------------------------------------- top speed, bounds
def test_top_speed_is_the_root_of_full_traction_against_resistance():
    # 0.25 v^2 + 5 v + 0.1 = 6474.6 N  ->  v = (-5 + sqrt(25 + 4 * 0.25 * 6474.5)) / 0.5
    expected = (-5.0 + math.sqrt(25.0 + 6474.5)) / 0.5
    assert expected == pytest.approx(151.239, abs=1e-3)
    assert top_speed(P) == pytest.approx(expected, rel=1e-12)
    # linear resistance only: (u_max - r0) / r1
    assert top_speed(P.replace(r2=0.0)) == pytest.approx((U_MAX - 0.1) / 5.0, rel=1e-12)
    with pytest.raises(ConfigError, match="r1 > 0 or r2 > 0"):
        top_speed(P.replace(r1=0.0, r2=0.0))
    with pytest.raises(ConfigError, match="r1 > 0 or r2 > 0"):
        ACCTask(P.replace(r1=0.0, r2=0.0))


def test_observation_bounds():
    v_top = (-5.0 + math.sqrt(25.0 + 6474.5)) / 0.5  # above vmax = 55 m/s
    assert TASK.v_top == pytest.approx(v_top, rel=1e-12)
    assert TASK.z_low == pytest.approx(-0.1 * v_top, rel=1e-12)  # one step at top speed
    assert TASK.gap_range == GAP_RANGE == 1000.0
    space = TASK.observation_space()
    np.testing.assert_array_equal(space.low, np.float32([0.0, -0.1 * v_top, 0.0]))
    np.testing.assert_array_equal(space.high, np.float32([v_top, 1000.0, 55.0]))
    assert space.dtype == np.float32
    # A weak resistance-free top speed below vmax: the speed bound is vmax.
    slow = ACCTask(P.replace(ca=0.01, r1=5.0, r2=0.25))
    assert slow.v_top == 55.0
    assert slow.z_low == pytest.approx(-5.5)


# ---------------------------------------------------------------------- action
@pytest.mark.parametrize(
    ("a", "expected", "clipped"),
    [
        (0.5, 0.5, False),
        (1.0, 1.0, False),  # the bounds themselves are not clipped
        (-1.0, -1.0, False),
        (-0.0, -0.0, False),
        (1.5, 1.0, True),
        (-3.0, -1.0, True),
    ],
)
def test_action_clip_by_hand(a, expected, clipped):
    out, flag = TASK.clip_action(a)
    assert out == expected and math.copysign(1.0, out) == math.copysign(1.0, expected)
    assert type(out) is float and flag is clipped


# ---------------------------------------------------------------------- reward
@pytest.mark.parametrize(
    ("v", "u", "expected"),
    [
        (24.0, 0.0, 1.0),  # on target, no force: 1 - 0 - 0
        (12.0, U_MAX, 0.65),  # e = -0.5, c = 1: 1 - 0.25 - 0.1
        (30.0, -U_MAX / 2, 0.9125),  # e = 0.25, c = -0.5: 1 - 0.0625 - 0.025
        (0.0, U_MAX / 2, -0.025),  # e = -1: 1 - 1 - 0.025
        (60.0, 0.0, 0.0),  # e = 1.5, tracking saturates: 1 - min(1, 2.25)
        (13.9, 0.0, 1.0 - (10.1 / 24.0) ** 2),  # following the paper's lead: 0.82 per step
    ],
)
def test_reward_by_hand(v, u, expected):
    assert TASK.reward(v, u) == pytest.approx(expected, abs=1e-12)
    assert type(TASK.reward(v, u)) is float


def test_reward_terms_and_normalisations():
    assert TASK.tracking_reward(12.0) == pytest.approx(0.75, abs=1e-15)
    assert COMFORT_WEIGHT == 0.1
    assert TASK.comfort_penalty(-U_MAX) == pytest.approx(0.1, abs=1e-15)
    # u is normalised by the larger of the two limits: here braking, 0.5 M g
    task = ACCTask(P.replace(ca=0.3, cd=0.5))
    assert task.comfort_penalty(0.5 * 1650.0 * 9.81) == pytest.approx(0.1, abs=1e-15)
    assert task.comfort_penalty(0.25 * 1650.0 * 9.81) == pytest.approx(0.025, abs=1e-15)
    # the speed error is normalised by max(vT, 1 m/s)
    task = ACCTask(P.replace(vT=0.5))
    assert task.tracking_reward(1.0) == pytest.approx(0.75, abs=1e-15)  # e = 0.5 / 1
    assert task.tracking_reward(1.5) == 0.0  # e = 1
    assert TASK.reward(20.0, 1000.0) == (TASK.tracking_reward(20.0) - TASK.comfort_penalty(1000.0))


# ---------------------------------------------------------------------- cost, collision
@pytest.mark.parametrize(
    ("z", "cost", "collision"),
    [
        (100.0, 0.0, False),
        (10.0, 0.0, False),  # z = a0 is safe: the cost is z < a0
        (9.999, 1.0, False),
        (1e-9, 1.0, False),
        (0.0, 1.0, True),  # the collision is z <= 0
        (-0.5, 1.0, True),
    ],
)
def test_cost_and_collision_by_hand(z, cost, collision):
    assert TASK.cost(z) == cost
    assert type(TASK.cost(z)) is float
    assert TASK.collision(z) is collision


# ---------------------------------------------------------------------- observation
def test_observation_by_hand():
    v_top, z_low = TASK.v_top, TASK.z_low
    cases = [
        ((20.0, 50.0, 13.89), (20.0, 50.0, 13.89)),  # inside the box: as is
        ((200.0, 50.0, 13.89), (v_top, 50.0, 13.89)),  # above the top speed
        ((20.0, 2500.0, 0.0), (20.0, 1000.0, 0.0)),  # the gap sensor saturates
        ((20.0, -40.0, 55.0), (20.0, z_low, 55.0)),  # below one colliding step
        ((0.0, -1.0, 13.89), (0.0, -1.0, 13.89)),  # a colliding step's gap is observed
    ]
    for (v, z, v_lead), expected in cases:
        obs = TASK.observation(v, z, v_lead)
        assert obs.dtype == np.float32 and obs.shape == (3,)
        np.testing.assert_array_equal(obs, np.float32(expected))


# ---------------------------------------------------------------------- floats and arrays
def test_rules_on_arrays_equal_the_rules_on_each_float_bit_for_bit():
    rng = np.random.default_rng(0)
    n = 500
    v = np.concatenate([rng.uniform(0.0, 200.0, n), [0.0, 24.0, 48.0, TASK.v_top]])
    z = np.concatenate([rng.uniform(-30.0, 1500.0, n), [0.0, 10.0, -0.0, 1000.0]])
    u = np.concatenate([rng.uniform(-U_MAX, U_MAX, n), [0.0, U_MAX, -U_MAX, -0.0]])
    a = np.concatenate([rng.uniform(-2.0, 2.0, n), [-1.0, 1.0, -0.0, 0.0]])
    v_lead = rng.uniform(0.0, 55.0, v.size)
    scalar = {
        "reward": [TASK.reward(a, b) for a, b in zip(v.tolist(), u.tolist(), strict=True)],
        "tracking": [TASK.tracking_reward(a) for a in v.tolist()],
        "comfort": [TASK.comfort_penalty(b) for b in u.tolist()],
        "cost": [TASK.cost(c) for c in z.tolist()],
        "collision": [TASK.collision(c) for c in z.tolist()],
        "action": [TASK.clip_action(x)[0] for x in a.tolist()],
        "action_clipped": [TASK.clip_action(x)[1] for x in a.tolist()],
    }
    arrays = {
        "reward": TASK.reward(v, u),
        "tracking": TASK.tracking_reward(v),
        "comfort": TASK.comfort_penalty(u),
        "cost": TASK.cost(z),
        "collision": TASK.collision(z),
        "action": TASK.clip_action(a)[0],
        "action_clipped": TASK.clip_action(a)[1],
    }
    for name, values in scalar.items():
        expected = np.array(values)
        assert arrays[name].dtype == expected.dtype, name
        np.testing.assert_array_equal(arrays[name].view(np.uint8), expected.view(np.uint8))
    obs = TASK.observation(v, z, v_lead)
    assert obs.shape == (v.size, 3) and obs.dtype == np.float32 and obs.flags.c_contiguous
    states = zip(v.tolist(), z.tolist(), v_lead.tolist(), strict=True)
    rows = [TASK.observation(*s) for s in states]
    np.testing.assert_array_equal(obs.view(np.uint32), np.array(rows).view(np.uint32))


# ---------------------------------------------------------------------- lead checks
def test_lead_speed_check():
    for ok in (0.0, 13.89, 55.0):
        assert TASK.check_lead_speed(ok, 1.0) == ok
    for bad in (-0.1, 55.001, math.nan, math.inf):
        with pytest.raises(InputError, match=r"v_lead=.* at t=2\.5 s is outside \[0, vmax = 55"):
            TASK.check_lead_speed(bad, 2.5)
    speeds = np.array([13.89, 20.0, 56.0, -1.0])
    with pytest.raises(InputError, match=r"v_lead=.*56\.0.* at t=0\.2 s"):  # the first bad
        TASK.check_lead_speed(speeds, 0.0, 0.1)
    table = np.linspace(0.0, 55.0, 301)
    assert TASK.check_lead_speed(table, 0.0, 0.1) is table


def test_lead_profile_check():
    TASK.check_lead(make_lead("constant", P))  # 13.89 m/s
    TASK.check_lead(make_lead(lambda t: 10.0, P))  # no known top speed: checked per step
    with pytest.raises(ConfigError, match=r"reaches 60\.0 m/s, above vmax = 55\.0"):
        TASK.check_lead(make_lead({"name": "constant", "speed": 60.0}, P))


# ---------------------------------------------------------------------- initial state
def test_initial_state_checks():
    assert TASK.check_v0(0, InputError) == 0.0
    assert TASK.check_v0(np.float32(30.5), InputError) == 30.5
    assert type(TASK.check_v0(7, ConfigError)) is float
    assert TASK.check_v0(TASK.v_top, InputError) == TASK.v_top
    for bad in (-0.1, TASK.v_top + 0.01, math.nan, True, "5", None):
        with pytest.raises(ConfigError, match="v0="):
            TASK.check_v0(bad, ConfigError)
    assert TASK.check_z0(1000, InputError) == 1000.0
    assert TASK.check_z0(0.5, InputError) == 0.5
    for bad in (0.0, -1.0, 1000.5, math.nan, False, [1.0]):
        with pytest.raises(InputError, match="z0="):
            TASK.check_z0(bad, InputError)
    assert TASK.initial_gap() == 100.0  # params.z0
    assert TASK.initial_gap(42) == 42.0
    with pytest.raises(ConfigError, match="z0=0"):
        TASK.initial_gap(0)
    with pytest.raises(ConfigError, match=r"exceeds the gap sensor range 1000\.0 m"):
        ACCTask(P.replace(z0=1500.0)).initial_gap()


def test_initial_speed_draws_uniformly_only_when_not_given():
    assert V0_RANGE == (0.0, 30.0)
    rng, ref = np.random.default_rng(3), np.random.default_rng(3)
    assert TASK.initial_speed(None, rng) == float(ref.uniform(0.0, 30.0))
    assert TASK.initial_speed(7.0, rng) == 7.0  # no draw
    assert rng.random() == ref.random()


# ---------------------------------------------------------------------- the envs apply it
def _envs():
    """The three envs, reset: (name, env, step(action) -> (obs, reward, term, info))."""
    acc = ACCEnv()
    acc.reset(seed=0)
    vec = ACCVectorEnv(3)
    vec.reset(seed=0)
    out = [
        ("ACCEnv", acc, lambda a: acc.step(np.array([a], np.float32))),
        ("ACCVectorEnv", vec, lambda a: vec.step(np.full((3, 1), a, np.float32))),
    ]
    if not _highway_available():
        return out
    hw = _highway()
    hw.reset(seed=0)
    return [*out, ("ACCHighwayEnv", hw, lambda a: hw.step(np.array([a], np.float32)))]


USES = {
    "ACCEnv": {"clip_action", "outcome"},
    "ACCHighwayEnv": {"clip_action", "reward", "cost", "collision", "observation"},
}
"""The ``ACCTask`` methods each scalar env steps by (``ACCEnv`` takes the four rules that
follow a step in one compiled call, :meth:`ACCTask.outcome`)."""


@pytest.mark.parametrize(
    ("rule", "patch", "check"),
    [
        ("reward", lambda self, v, u: v * 0.0 + 42.0, lambda out: np.all(out[1] == 42.0)),
        ("cost", lambda self, z: z * 0.0 + 7.0, lambda out: np.all(out[4]["cost"] == 7.0)),
        ("collision", lambda self, z: z > -math.inf, lambda out: np.all(out[2])),
        (
            "clip_action",  # every action clipped to 0: no force
            lambda self, a: (a * 0.0, (a == a) | True),
            lambda out: np.all(out[4]["action_clipped"]) and np.all(out[4]["u"] == 0.0),
        ),
        (
            "observation",
            lambda self, v, z, v_lead: np.full((*np.shape(v), 3), -3.0, np.float32),
            lambda out: np.all(out[0] == -3.0),
        ),
        (
            "outcome",
            lambda self, v, z, v_lead, u: (np.full(3, -3.0, np.float32), 42.0, 7.0, True),
            lambda out: (
                np.all(out[0] == -3.0)
                and out[1] == 42.0
                and out[4]["cost"] == 7.0
                and out[2] is True
            ),
        ),
    ],
)
def test_each_env_steps_by_the_task_rule(monkeypatch, rule, patch, check):
    """The scalar envs call ACCTask's methods: a patched method changes what they return."""
    envs = [e for e in _envs() if not isinstance(e[1], ACCVectorEnv) and rule in USES[e[0]]]
    if not envs:
        pytest.skip(f"only ACCHighwayEnv steps by ACCTask.{rule}; highway-env is not installed")
    monkeypatch.setattr(ACCTask, rule, patch)
    for name, _, step in envs:
        assert check(step(0.5)), f"{name} does not use ACCTask.{rule}"


def test_outcome_is_the_four_rules():
    """``ACCTask.outcome`` returns what the four methods return, on floats across the box
    (collisions, steps below a0, clipped speeds and gaps included)."""
    rng = np.random.default_rng(0)
    for _ in range(500):
        v, z = rng.uniform(-1.0, 200.0), rng.uniform(-20.0, 1200.0)
        v_lead, u = rng.uniform(0.0, 40.0), rng.uniform(P.u_min, P.u_max)
        obs, reward, cost, collision = TASK.outcome(v, z, v_lead, u)
        np.testing.assert_array_equal(obs, TASK.observation(v, z, v_lead))
        assert (reward, cost, collision) == (TASK.reward(v, u), TASK.cost(z), TASK.collision(z))


@pytest.mark.parametrize(
    "name", ["clip_rule", "reward_rule", "cost_rule", "collision_rule", "observe_rule"]
)
def test_the_vector_env_steps_by_the_task_rules(name):
    """The vector env's compiled step calls the task's compiled rules, the functions that
    ACCTask's methods call (a patched method cannot reach a compiled loop, so this checks
    the functions its kernel resolves; tests/test_vector.py checks that its steps equal
    ACCEnv's under SyncVectorEnv bit for bit)."""
    assert getattr(vector_module, name) is getattr(task_module, name)
    assert name in vector_module._step_range.py_func.__code__.co_names


def test_each_env_starts_and_checks_by_the_task_rules(monkeypatch):
    monkeypatch.setattr(ACCTask, "initial_speed", lambda self, v0, rng: 3.25)
    monkeypatch.setattr(ACCTask, "initial_gap", lambda self, z0=None: 77.0)
    for name, env, _ in _envs():
        if isinstance(env, ACCVectorEnv):
            v, z, _ = env.acc_states
            assert np.all(v == 3.25) and np.all(z == 77.0), name
        else:
            assert env.unwrapped.acc_state[:2] == (3.25, 77.0), name

    def refuse(self, v_lead, t, dt=0.0):
        raise InputError("refused by the patched rule")

    monkeypatch.setattr(ACCTask, "check_lead_speed", refuse)
    with pytest.raises(InputError, match="refused"):
        ACCEnv().reset(seed=0)
    with pytest.raises(InputError, match="refused"):
        ACCVectorEnv(2)  # the lead tables are checked when they are built
    if _highway_available():
        with pytest.raises(InputError, match="refused"):
            _highway().reset(seed=0)

    def refuse_lead(self, lead):
        raise ConfigError("lead refused by the patched rule")

    monkeypatch.setattr(ACCTask, "check_lead", refuse_lead)
    with pytest.raises(ConfigError, match="refused"):
        ACCEnv()
    with pytest.raises(ConfigError, match="refused"):
        ACCVectorEnv(2)
    if _highway_available():
        with pytest.raises(ConfigError, match="refused"):
            _highway()


def test_envs_bounds_are_the_task_bounds():
    assert ACCEnv().observation_space == TASK.observation_space()
    assert ACCEnv().top_speed == TASK.v_top
    assert ACCVectorEnv(2).single_observation_space == TASK.observation_space()
    if _highway_available():
        env = _highway()
        assert env.observation_space == TASK.observation_space()
        assert env.top_speed == TASK.v_top


def test_acc_env_rollout_equals_the_rules_on_its_state():
    env = ACCEnv(lead="stop_and_go")
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=1)
    task = env.task
    ends = 0
    for _ in range(600):
        action = rng.uniform(-0.5, 1.2, 1)
        obs, reward, terminated, truncated, info = env.step(action)
        v, z, v_lead = env.acc_state
        assert reward == task.reward(v, info["u"])
        assert info["cost"] == task.cost(z) and info["collision"] is task.collision(z)
        assert terminated is task.collision(z) and truncated is False
        assert info["action_clipped"] is task.clip_action(float(action[0]))[1]
        np.testing.assert_array_equal(obs, task.observation(v, z, v_lead))
        if terminated:
            ends += 1
            obs, _ = env.reset()
    assert ends > 0  # the rollout saw collisions


def test_vector_env_rollout_equals_the_rules_on_its_states():
    n = 40
    env = ACCVectorEnv(n, lead="brake", max_episode_steps=100)
    rng = np.random.default_rng(2)
    env.reset(seed=2)
    task = env.task
    stepped_total = 0
    for _ in range(250):
        obs, reward, terminated, _, info = env.step(rng.uniform(-0.5, 1.2, (n, 1)))
        v, z, v_lead = env.acc_states
        np.testing.assert_array_equal(obs, task.observation(v, z, v_lead))
        stepped = info.get("_cost", np.zeros(n, dtype=bool))
        stepped_total += int(stepped.sum())
        s = stepped
        np.testing.assert_array_equal(reward[s], task.reward(v, info["u"])[s])
        np.testing.assert_array_equal(info["cost"][s], task.cost(z)[s])
        np.testing.assert_array_equal(terminated[s], task.collision(z)[s])
        assert not np.any(reward[~s])  # autoreset steps earn nothing
    assert stepped_total > 0 and stepped_total < 250 * n  # some autoresets happened


def test_highway_env_rollout_equals_the_rules_on_its_state():
    env = _highway(lead="stop_and_go")
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    task = env.task
    for _ in range(200):
        obs, reward, terminated, _, info = env.step(rng.uniform(-0.5, 1.2, 1))
        v, z, v_lead = env.acc_state
        assert reward == task.reward(v, info["u"])
        rewards = env._rewards(None)
        assert rewards["tracking"] + rewards["comfort"] == reward
        assert info["cost"] == task.cost(z) and info["collision"] is task.collision(z)
        assert terminated is task.collision(z)
        np.testing.assert_array_equal(obs, task.observation(v, z, v_lead))
        if terminated:
            env.reset()
