"""ACCVectorEnv: the same per-env semantics as ACCEnv in a SyncVectorEnv, bit for bit."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import ncbf_gym  # noqa: F401  (registers the ids)
from ncbf_gym import ConfigError, InputError
from ncbf_gym.core.model import THREADS_FROM
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.registration import ACC_HOCBF_ID, ACC_ID, ACC_NCBF_ID
from ncbf_gym.wrappers import EPISODE_KEYS, STEP_KEYS, VectorSafetyFilterWrapper

INFO_KEYS = ("cost", "collision", "t", "u", "action_clipped")


def _sync(n: int, lead, **kw) -> gym.vector.SyncVectorEnv:
    leads = lead if isinstance(lead, list) else [lead] * n
    return gym.vector.SyncVectorEnv(
        [lambda spec=spec: gym.make(ACC_ID, lead=spec, **kw) for spec in leads]
    )


def _compare(n: int, lead, steps: int, seed: int, **kw) -> int:
    """Drive both with the same random actions; return the number of episode ends seen."""
    vec = ACCVectorEnv(n, lead=lead, **kw)
    sync = _sync(n, lead, **kw)
    o1, _ = vec.reset(seed=seed)
    o2, _ = sync.reset(seed=seed)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(seed)
    ends = 0
    for _ in range(steps):
        # Mostly throttle, so that some episodes collide and autoreset mid-run.
        actions = rng.uniform(-0.6, 1.3, (n, 1)).astype(np.float32)
        out1 = vec.step(actions)
        out2 = sync.step(actions)
        for a, b in zip(out1[:4], out2[:4], strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
        assert set(out1[4]) == set(out2[4])
        for key in set(INFO_KEYS) & set(out2[4]):
            np.testing.assert_array_equal(out1[4]["_" + key], out2[4]["_" + key], err_msg=key)
            np.testing.assert_array_equal(out1[4][key], out2[4][key], err_msg=key)
        ends += int(np.sum(out1[2] | out1[3]))
    return ends


@pytest.mark.parametrize("lead", ["constant", "brake", "stop_and_go", "sine", "random"])
def test_equals_sync_vector_env_of_acc_env_bit_for_bit(lead):
    ends = _compare(6, lead, steps=700, seed=3)
    assert ends >= 6  # collisions and truncations at 300 steps, then autoreset


def test_forty_envs_equal_sync_bit_for_bit():
    ends = _compare(40, "random", steps=320, seed=5)
    assert ends >= 40


def test_per_env_lead_profiles_and_custom_horizon():
    leads = ["constant", "random", "sine", "random"]
    ends = _compare(4, leads, steps=130, seed=11, max_episode_steps=None)
    assert ends >= 1
    vec = ACCVectorEnv(4, lead=leads, max_episode_steps=None)
    assert [p.name for p in vec.leads] == leads


def test_no_horizon_grows_the_lead_tables():
    vec = ACCVectorEnv(2, lead="sine", max_episode_steps=None, v0=10.0, z0=900.0)
    single = gym.make(ACC_ID, lead="sine", v0=10.0, z0=900.0, max_episode_steps=None)
    vec.reset(seed=0)
    single.reset(seed=0)
    for _ in range(2100):  # beyond two doublings of the 1000-step table
        obs, _, term, trunc, _ = vec.step(np.full((2, 1), -0.05, np.float32))
        obs1, *_ = single.step(np.array([-0.05], np.float32))
        assert not term.any() and not trunc.any()
    np.testing.assert_array_equal(obs[0], obs1)


def test_make_vec_returns_it():
    venv = gym.make_vec(ACC_ID, num_envs=8, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, ACCVectorEnv)
    assert venv.unwrapped.max_episode_steps == 300
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (8, 3) and obs.dtype == np.float32
    assert venv.action_space.shape == (8, 1)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_acc_states_are_read_only_views():
    vec = ACCVectorEnv(3)
    vec.reset(seed=1)
    v, z, vl = vec.acc_states
    assert v.shape == (3,) and np.all(z == 100.0) and np.all(vl == 13.89)
    with pytest.raises(ValueError):
        v[0] = 1.0


def test_render_gives_one_frame_per_env():
    vec = ACCVectorEnv(2, render_mode="rgb_array")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].shape == (160, 600, 3)
    assert frames[0].dtype == np.uint8


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, r"num_envs=0 is invalid"),
        ({"num_envs": 2.5}, r"num_envs=2.5 is invalid"),
        ({"num_envs": 2, "lead": ["constant"]}, r"lead has 1 profiles for num_envs=2"),
        ({"num_envs": 2, "lead": "nope"}, r"unknown lead profile 'nope'"),
        ({"num_envs": 2, "max_episode_steps": 0}, r"max_episode_steps=0 is invalid"),
        ({"num_envs": 2, "v0": -1.0}, r"v0=-1.0 is invalid"),
    ],
)
def test_bad_configuration(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        ACCVectorEnv(**kwargs)


def test_bad_actions_and_seeds():
    vec = ACCVectorEnv(3)
    with pytest.raises(gym.error.ResetNeeded):
        vec.step(np.zeros((3, 1)))
    vec.reset(seed=0)
    with pytest.raises(InputError, match=r"environments \[1\] are not finite"):
        vec.step(np.array([[0.0], [np.nan], [0.0]]))
    with pytest.raises(InputError, match=r"shape \(2, 1\)"):
        vec.step(np.zeros((2, 1)))
    with pytest.raises(InputError, match=r"2 seeds for 3 environments"):
        vec.reset(seed=[1, 2])
    with pytest.raises(InputError, match=r"unknown reset option"):
        vec.reset(options={"speed": 1.0})
    obs, _ = vec.reset(seed=[5, None, 7], options={"v0": [1.0, 2.0, 3.0], "z0": 50.0})
    np.testing.assert_array_equal(obs[:, 0], np.float32([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(obs[:, 1], np.float32([50.0] * 3))


# ---------------------------------------------------------------------- the vector filter
FILTER_KEYS = [k for k in STEP_KEYS if k != "safety/solve_time"] + list(EPISODE_KEYS)


@pytest.mark.parametrize(
    ("env_id", "lead", "kw", "n"),
    [
        (ACC_NCBF_ID, "random", {}, 5),
        (ACC_NCBF_ID, "stop_and_go", {"guard": None}, 5),
        (ACC_HOCBF_ID, "brake", {"clf": True}, 5),
        (ACC_NCBF_ID, "random", {}, 30),
        (ACC_HOCBF_ID, "brake", {"clf": True}, 30),
    ],
)
def test_vector_filter_equals_sync_of_filtered_envs_bit_for_bit(env_id, lead, kw, n):
    venv = gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", lead=lead, **kw
    )
    assert isinstance(venv, VectorSafetyFilterWrapper)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", lead=lead, **kw)
    o1, _ = venv.reset(seed=2)
    o2, _ = sync.reset(seed=2)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    ends = interventions = 0
    for _ in range(650):
        actions = rng.uniform(-1.0, 1.0, (n, 1)).astype(np.float32)
        actions[: n // 2] = 1.0  # full throttle in some envs
        out1, out2 = venv.step(actions), sync.step(actions)
        for a, b in zip(out1[:4], out2[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        assert set(out1[4]) == set(out2[4])
        for key in set(FILTER_KEYS) & set(out2[4]):
            mask = out2[4]["_" + key]
            np.testing.assert_array_equal(out1[4]["_" + key], mask, err_msg=key)
            got, want = out1[4][key][mask], out2[4][key][mask]
            np.testing.assert_array_equal(got, want.astype(got.dtype), err_msg=key)
        ends += int(np.sum(out1[2] | out1[3]))
        interventions += int(np.sum(out1[4].get("safety/intervened", 0)))
    assert ends >= n and interventions > 100


def test_vector_filter_keeps_full_throttle_safe_and_counts_honestly():
    n = 64
    guarded = VectorSafetyFilterWrapper(ACCVectorEnv(n, lead="stop_and_go"))
    paper = VectorSafetyFilterWrapper(ACCVectorEnv(n, lead="stop_and_go"), guard=None)
    totals = {}
    for name, venv in (("guarded", guarded), ("paper", paper)):
        venv.reset(seed=0)
        collisions = violations = 0
        for _ in range(300):
            _, _, term, _, info = venv.step(np.ones((n, 1), np.float32))
            collisions += int(term.sum())
            if "cost" in info:
                violations += int(np.sum(info["cost"][info["_cost"]]))
        totals[name] = (collisions, violations)
    assert totals["guarded"] == (0, 0)
    assert totals["paper"][0] > 0  # the paper's NCBF alone lets full throttle collide


def test_vector_filter_rejects_what_does_not_fit():
    with pytest.raises(ConfigError, match="acc_states"):
        VectorSafetyFilterWrapper(gym.make_vec(ACC_ID, num_envs=2, vectorization_mode="sync"))
    with pytest.raises(ConfigError, match=r"Wrapper got an unexpected keyword argument .gard."):
        VectorSafetyFilterWrapper(ACCVectorEnv(2), gard="braking")
    with pytest.raises(ConfigError, match=r"unknown barrier 'cbf'"):
        VectorSafetyFilterWrapper(ACCVectorEnv(2), barrier="cbf")
    venv = VectorSafetyFilterWrapper(ACCVectorEnv(2))
    venv.reset(seed=0)
    with pytest.raises(InputError, match=r"environments \[0\] are not finite"):
        venv.step(np.array([[np.inf], [0.0]]))


# ---------------------------------------------------------------------- Gymnasium's checks
@pytest.mark.parametrize("env_id", [ACC_ID, ACC_NCBF_ID])
def test_gymnasium_vector_conventions(env_id):
    # Gymnasium 1.x has no check_env for vector envs; these are the checks make_vec and
    # its vector wrappers rely on: metadata, spaces, seeding, info masks, no warnings.
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        venv = gym.make_vec(env_id, num_envs=3, lead="random")
        obs1, info = venv.reset(seed=42)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert venv.observation_space.contains(obs1)
    assert venv.single_observation_space.contains(obs1[0])
    obs2, _ = venv.reset(seed=42)
    np.testing.assert_array_equal(obs1, obs2)
    assert np.all(info["_t"]) and info["t"].shape == (3,)
    venv.action_space.seed(0)
    for _ in range(320):
        obs, reward, term, trunc, info = venv.step(venv.action_space.sample())
        assert venv.observation_space.contains(obs)
        assert reward.dtype == np.float64 and term.dtype == np.bool_ and trunc.dtype == np.bool_
        for key, value in info.items():
            if not key.startswith("_"):
                assert value.shape == (3,) and info["_" + key].dtype == np.bool_, key
    stats = gym.wrappers.vector.RecordEpisodeStatistics(gym.make_vec(env_id, num_envs=3))
    stats.reset(seed=0)
    episodes = 0
    for _ in range(301):
        *_, info = stats.step(np.ones((3, 1), np.float32))
        if "episode" in info:
            episodes += int(info["_episode"].sum())
            assert np.all(info["episode"]["l"][info["_episode"]] <= 300)
    # Full throttle: unfiltered, episodes end in collisions; filtered, all three run 300 steps.
    assert episodes == 3 if env_id == ACC_NCBF_ID else episodes > 3


def test_threaded_batches_equal_one_state_at_a_time_bit_for_bit():
    """From ``THREADS_FROM`` states on, the filter and the dynamics run on numba's threads
    in chunks; every state's numbers are those of the float path of that state alone."""
    from ncbf_gym import ACCParams, SafetyFilter, dynamics

    n = THREADS_FROM + 7
    rng = np.random.default_rng(3)
    v, z, vl = rng.uniform(0, 40, n), rng.uniform(-5, 150, n), rng.uniform(0, 30, n)
    u = rng.uniform(-7000, 7000, n)
    params = ACCParams()
    for flt in (SafetyFilter(), SafetyFilter("hocbf", clf=True), SafetyFilter("ncbf", None)):
        res = flt.certify(v, z, vl, u)
        for i in rng.choice(n, 300, replace=False):
            one = flt.certify(float(v[i]), float(z[i]), float(vl[i]), float(u[i]))
            assert (res.u[i], res.feasible[i], res.active[i]) == (one.u, one.feasible, one.active)
            assert (res.barrier[i], res.guard[i], res.slack[i]) == (
                one.barrier,
                one.guard,
                one.slack,
            )
    v1, z1, d1 = dynamics.step(v, z, vl, u, params)
    for i in rng.choice(n, 300, replace=False):
        assert (v1[i], z1[i], d1[i]) == dynamics.step(
            float(v[i]), float(z[i]), float(vl[i]), float(u[i]), params
        )


@pytest.mark.parametrize("n", [4, THREADS_FROM])
def test_filtered_vector_env_pickles_and_goes_on_bit_for_bit(n):
    """A stepped VectorSafetyFilterWrapper survives pickling (its compiled entry points are
    made again) and its clone steps as the original does: observations, rewards and every
    record value, bit for bit."""
    env = VectorSafetyFilterWrapper(ACCVectorEnv(n, lead="random"))
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(5):
        env.step(rng.uniform(-1.5, 1.5, (n, 1)))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(5):
        a = rng.uniform(-1.5, 1.5, (n, 1))
        x, y = env.step(a), clone.step(a)
        for k in range(4):
            assert np.array_equal(x[k], y[k])
        assert sorted(x[4]) == sorted(y[4])
        for key in x[4]:
            if key.startswith("safety/"):
                assert np.array_equal(x[4][key], y[4][key]), key
