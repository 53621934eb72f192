"""SB3VecEnv: SB3 on the batched env, the same as DummyVecEnv of gym.make envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from ncbf_gym import ConfigError
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.registration import ACC_ID, ACC_NCBF_ID
from ncbf_gym.sb3 import SB3VecEnv, _row_dicts
from ncbf_gym.wrappers import VectorSafetyFilterWrapper

KEYS = ("cost", "collision", "u", "TimeLimit.truncated")


@pytest.mark.parametrize("filtered", [False, True])
def test_equals_dummy_vec_env_bit_for_bit(filtered):
    n = 4
    env_id = ACC_NCBF_ID if filtered else ACC_ID
    dummy = DummyVecEnv([lambda: gym.make(env_id, lead="random") for _ in range(n)])
    inner = ACCVectorEnv(n, lead="random")
    ours = SB3VecEnv(VectorSafetyFilterWrapper(inner) if filtered else inner)
    keys = (*KEYS, "safety/u_safe", "safety/intervened") if filtered else KEYS
    dummy.seed(3)
    ours.seed(3)
    np.testing.assert_array_equal(ours.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(650):
        actions = rng.uniform(-0.5, 1.2, (n, 1)).astype(np.float32)
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = dummy.step(actions)
        np.testing.assert_array_equal(o1, o2)
        assert r1.dtype == r2.dtype and np.array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            for key in keys:
                assert a[key] == b[key], key
            if "terminal_observation" in b:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
            else:
                assert "terminal_observation" not in a
        ends += int(d1.sum())
    assert ends >= n  # truncations at 300 steps (and collisions) with same-step resets


def test_ppo_trains_on_the_batched_filtered_env():
    venv = SB3VecEnv(VectorSafetyFilterWrapper(ACCVectorEnv(8, lead="random")))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (8, 1)


def test_needs_a_vector_env_that_resets_single_envs():
    with pytest.raises(ConfigError, match="reset_envs"):
        SB3VecEnv(gym.make_vec(ACC_ID, num_envs=2, vectorization_mode="sync"))


def test_public_names_are_exported():
    import ncbf_gym

    for name in (
        "ACCEnv",
        "ACCVectorEnv",
        "SafetyFilterWrapper",
        "VectorSafetyFilterWrapper",
        "SafetyFilter",
        "ACCParams",
        "FilterResult",
    ):
        assert name in ncbf_gym.__all__ and hasattr(ncbf_gym, name), name
    venv = ncbf_gym.VectorSafetyFilterWrapper(ncbf_gym.ACCVectorEnv(4))  # the sb3 example
    assert isinstance(SB3VecEnv(venv).reset(), np.ndarray)


@pytest.mark.parametrize(
    "keys",
    [
        ("cost", "safety/u_safe", "TimeLimit.truncated"),
        ("it's", 'say "x"', "back\\slash", "new\nline", "", "v0", "template", "out"),
        (3, "mixed", (1, 2)),  # keys that are not strings: no generated code
        ("only",),
    ],
)
def test_row_dicts_are_the_rows_zipped_with_the_keys(keys):
    # The generated function against the plain construction, on keys that a generated
    # source could get wrong (quotes, escapes, the function's own names) and on
    # non-string keys; the dicts must be separate objects (SB3 adds keys to them).
    rng = np.random.default_rng(1)
    columns = [rng.normal(size=5).tolist() for _ in keys]
    rows = _row_dicts(tuple(keys))(columns)
    expected = [dict(zip(keys, row, strict=True)) for row in zip(*columns, strict=True)]
    assert rows == expected
    assert [list(r) for r in rows] == [list(keys)] * 5  # the keys' order
    assert len({id(r) for r in rows}) == 5
    rows[0]["terminal_observation"] = 1.0
    assert "terminal_observation" not in rows[1]
    if len(keys) > 1:
        with pytest.raises(ValueError):  # a column of another length
            _row_dicts(tuple(keys))([*columns[:-1], columns[-1][:4]])
