"""``StepInfo``'s deep copy against the standard library's generic ``copy.deepcopy`` of the
same content as a plain dict: the same keys, values and types, mutable values copied
(sharing kept as ``deepcopy`` keeps it), immutable scalars shared."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import ncbf_gym  # noqa: F401  (registers the ids)
from ncbf_gym._stepinfo import StepInfo
from ncbf_gym.registration import ACC_ID, ACC_NCBF_ID


def _same(a, b) -> None:
    """Equal content, type by type, recursively."""
    assert type(a) is type(b) or (isinstance(a, dict) and isinstance(b, dict))
    if isinstance(a, dict):
        assert list(a) == list(b)
        for key in a:
            _same(a[key], b[key])
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    else:
        assert a == b


def test_deep_copy_equals_the_generic_one_and_copies_what_can_change():
    shared = np.arange(3.0)
    content = {
        "cost": np.float64(1.0),
        "code": np.int64(4),
        "flag": np.bool_(True),
        "collision": False,
        "t": 0.1,
        "steps": 3,
        "name": "guard",
        "none": None,
        "episode": {"r": 1.5, "l": 10, "hist": [1, 2]},
        "terminal_observation": shared,
        "again": shared,
    }
    info = StepInfo(content)
    reference = copy.deepcopy(dict(content))
    out = copy.deepcopy(info)
    assert type(out) is StepInfo
    _same(out, reference)
    # What can change is a new object, with the sharing of the original.
    assert out["episode"] is not info["episode"]
    assert out["episode"]["hist"] is not info["episode"]["hist"]
    assert out["terminal_observation"] is not shared
    assert out["again"] is out["terminal_observation"]
    out["episode"]["hist"].append(3)
    out["terminal_observation"][0] = 9.0
    assert info["episode"]["hist"] == [1, 2] and shared[0] == 0.0
    # Inside a list (DummyVecEnv deep-copies its list of infos) and under a shared memo.
    listed = copy.deepcopy([info, info])
    assert listed[0] is listed[1]
    _same(listed[0], reference)


def test_it_is_a_dict_for_pickle_equality_and_shallow_copy():
    info = StepInfo({"a": 1.0, "b": np.arange(2)})
    back = pickle.loads(pickle.dumps(info))
    assert type(back) is StepInfo and list(back) == ["a", "b"] and back["a"] == 1.0
    assert isinstance(info, dict) and StepInfo({"a": 1.0}) == {"a": 1.0}
    shallow = copy.copy(info)
    assert type(shallow) is StepInfo and shallow["b"] is info["b"]


@pytest.mark.parametrize("env_id", [ACC_ID, ACC_NCBF_ID])
def test_the_envs_infos_deep_copy_as_plain_dicts_do(env_id):
    env = gym.make(env_id, lead="brake")
    env.reset(seed=0)
    for _ in range(30):
        *_, info = env.step(np.ones(1))
        assert type(info) is StepInfo
        _same(copy.deepcopy(info), copy.deepcopy(dict(info)))
