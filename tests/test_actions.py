"""Actions: what the envs and the filter wrappers accept and refuse, clipping to the Box,
the record's raw and clipped values; and the checks of ``log_path`` at construction."""

from __future__ import annotations

import json
import os
import re
import stat
import sys

import gymnasium as gym
import numpy as np
import pytest

from ncbf_gym import ACCEnv, ACCParams, ConfigError, InputError
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.filter import record
from ncbf_gym.wrappers import SafetyFilterWrapper, VectorSafetyFilterWrapper

PARAMS = ACCParams()
U_MAX = PARAMS.ca * PARAMS.M * PARAMS.g  # [N] the force of the action 1, eq. (31)
U_MIN = -PARAMS.cd * PARAMS.M * PARAMS.g  # [N] the force of the action -1

BAD_SCALAR = [
    ("0.3", "is a string"),
    (b"0.3", "is a string"),
    (np.zeros((1, 1)), r"has shape \(1, 1\)"),
    ([[0.1]], r"has shape \(1, 1\)"),
    (np.zeros(2), r"has shape \(2,\)"),
    (np.zeros(0), r"has shape \(0,\)"),
    (np.array([0.3], dtype=object), "has dtype object"),
    (np.array(["0.3"]), "has dtype <U3"),
    (np.array([1j]), "has dtype complex128"),
    (np.array([True]), "has dtype bool"),
    (True, "has dtype bool"),
    (None, "has dtype object"),
    ([0.1, [0.2]], "not an array of numbers"),
]


def _check_message(exc: pytest.ExceptionInfo, value, why: str, shape: str) -> None:
    msg = str(exc.value)
    assert msg.startswith(f"action={value!r} ") or msg.startswith(f"actions={value!r} "), msg
    assert re.search(why, msg), msg
    assert f"shape {shape}" in msg, msg


# ---------------------------------------------------------------------- refused actions
@pytest.mark.parametrize(("action", "why"), BAD_SCALAR)
@pytest.mark.parametrize("wrap", [False, True])
def test_scalar_env_and_wrapper_refuse_bad_actions_naming_value_and_shape(action, why, wrap):
    env = SafetyFilterWrapper(ACCEnv(v0=10.0)) if wrap else ACCEnv(v0=10.0)
    env.reset(seed=0)
    with pytest.raises(InputError) as exc:
        env.step(action)
    _check_message(exc, action, why, "(1,)")


@pytest.mark.parametrize(("action", "why"), BAD_SCALAR[:5] + BAD_SCALAR[6:8])
def test_filtered_id_refuses_bad_actions(action, why):
    env = gym.make("ncbf_gym/ACC-NCBF-v0")
    env.reset(seed=0)
    with pytest.raises(InputError) as exc:
        env.step(action)
    _check_message(exc, action, why, "(1,)")


def test_highway_env_refuses_bad_actions():
    pytest.importorskip("highway_env")
    from ncbf_gym.envs.highway import ACCHighwayEnv

    env = ACCHighwayEnv()
    env.reset(seed=0)
    for action, why in BAD_SCALAR[:3] + BAD_SCALAR[6:7]:
        with pytest.raises(InputError) as exc:
            env.step(action)
        _check_message(exc, action, why, "(1,)")
    env.close()


N = 3
BAD_VECTOR = [
    (np.zeros((N, 2)), rf"have shape \({N}, 2\)"),
    (np.zeros((1, N)), rf"have shape \(1, {N}\)"),
    (np.zeros((N, 1, 1)), rf"have shape \({N}, 1, 1\)"),
    (np.zeros(N + 1), rf"have shape \({N + 1},\)"),
    ("0.3", "is a string"),
    (np.array([["0.1"]] * N), "has dtype <U3"),
    (np.zeros((N, 1), dtype=object), "has dtype object"),
    (np.zeros((N, 1), dtype=bool), "has dtype bool"),
]


@pytest.mark.parametrize(("actions", "why"), BAD_VECTOR)
@pytest.mark.parametrize("wrap", [False, True])
def test_vector_env_and_wrapper_refuse_bad_actions_naming_value_and_shape(actions, why, wrap):
    venv = VectorSafetyFilterWrapper(ACCVectorEnv(N)) if wrap else ACCVectorEnv(N)
    venv.reset(seed=0)
    with pytest.raises(InputError) as exc:
        venv.step(actions)
    _check_message(exc, actions, why, f"({N}, 1)")


def test_accepted_forms_give_the_same_step():
    """A (1,) array of any float or integer dtype, a 0-d array, a numpy scalar, a Python
    float or int and a one-element list are the same action."""
    forms = [
        np.array([1.0]),
        np.array([1.0], np.float32),
        np.array([1], np.int64),
        np.array([1], np.uint8),
        np.array(1.0),
        np.float32(1.0),
        1.0,
        1,
        [1.0],
        (1,),
    ]
    outs = []
    for a in forms:
        env = ACCEnv(v0=10.0)
        env.reset(seed=0)
        outs.append(env.step(a))
    for out in outs[1:]:
        assert out[0].tobytes() == outs[0][0].tobytes() and out[1:] == outs[0][1:]
    assert outs[0][4]["u"] == U_MAX


def test_vector_accepts_n_by_1_and_n():
    a = np.array([0.5, -0.25, 1.0])
    outs = []
    for actions in (a.reshape(N, 1), a, a.astype(np.float32).reshape(N, 1), a.tolist()):
        venv = ACCVectorEnv(N, v0=10.0)
        venv.reset(seed=0)
        outs.append(venv.step(actions))
    for out in outs[1:]:
        np.testing.assert_array_equal(out[0], outs[0][0])
        np.testing.assert_array_equal(out[4]["u"], outs[0][4]["u"])


# ---------------------------------------------------------------------- clipping
def _rollout(env, action, steps: int = 80) -> list:
    env.reset(seed=0)
    return [env.step(action) for _ in range(steps)]


@pytest.mark.parametrize("make", [ACCEnv, SafetyFilterWrapper], ids=["env", "filtered"])
def test_action_beyond_the_box_is_the_action_at_its_bound(make):
    """Independent expectation: clipping to the Box. The trajectory of 5.0 is that of
    1.0, and that of -4.0 is that of -1.0; action_clipped is True exactly outside."""
    build = (
        (lambda: ACCEnv(v0=20.0, z0=60.0, lead="stop_and_go"))
        if make is ACCEnv
        else (lambda: SafetyFilterWrapper(ACCEnv(v0=20.0, z0=60.0, lead="stop_and_go")))
    )
    for outside, bound in ((5.0, 1.0), (-4.0, -1.0)):
        far = _rollout(build(), np.array([outside]))
        at = _rollout(build(), np.array([bound]))
        for x, y in zip(far, at, strict=True):
            assert x[0].tobytes() == y[0].tobytes() and x[1:4] == y[1:4]
            assert x[4]["action_clipped"] is True and y[4]["action_clipped"] is False
            assert x[4]["u"] == y[4]["u"]
            if make is not ACCEnv:
                assert x[4][record.ACTION_RAW] == outside and y[4][record.ACTION_RAW] == bound
                for key in record.KEYS:
                    if key != record.ACTION_RAW:
                        assert x[4][key] == y[4][key], key


def test_the_record_of_a_clipped_action():
    env = SafetyFilterWrapper(ACCEnv(v0=10.0))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0]))
    assert info["action_clipped"] is True
    assert info[record.ACTION_RAW] == 5.0
    assert info[record.U_NOMINAL] == U_MAX  # the force of the clipped action, 1.0
    # Full throttle from 10 m/s at 100 m is safe: clipping alone is no intervention.
    assert info[record.U_SAFE] == U_MAX and info[record.INTERVENED] is False
    assert info[record.CORRECTION] == 0.0 and info["u"] == U_MAX
    _, _, _, _, info = env.step(np.array([0.5], np.float32))
    assert info["action_clipped"] is False and info[record.ACTION_RAW] == 0.5
    assert info[record.U_NOMINAL] == pytest.approx(0.5 * U_MAX, rel=1e-15)


def test_clipped_and_corrected_action_is_logged_raw(tmp_path):
    path = tmp_path / "log.jsonl"
    env = SafetyFilterWrapper(ACCEnv(v0=25.0, z0=30.0), log_path=path)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3.0]))
    env.close()
    assert info["action_clipped"] and info[record.INTERVENED]
    assert info[record.U_NOMINAL] == U_MAX and info[record.U_SAFE] < U_MAX
    line = json.loads(path.read_text().splitlines()[0])
    assert line["action_raw"] == 3.0 and line["u_nominal"] == U_MAX
    assert line["u_safe"] == info[record.U_SAFE]


def test_vector_clipping_equals_scalar_bit_for_bit():
    """Out-of-Box actions in the vector env and its filter: the numbers of the scalar ones."""
    n, steps = 6, 400
    rng = np.random.default_rng(4)
    actions = rng.uniform(-3.0, 3.0, (steps, n, 1))
    actions[:, : n // 2] = rng.choice([1.0, 1.5, 7.0], (steps, n // 2, 1))
    for filtered in (False, True):
        kw = {"lead": "stop_and_go", "max_episode_steps": 300}
        venv = ACCVectorEnv(n, **kw)
        sync = gym.vector.SyncVectorEnv(
            [lambda: gym.wrappers.TimeLimit(ACCEnv(lead="stop_and_go"), 300)] * n
        )
        if filtered:
            venv = VectorSafetyFilterWrapper(venv)
            sync = gym.vector.SyncVectorEnv(
                [
                    lambda: gym.wrappers.TimeLimit(
                        SafetyFilterWrapper(ACCEnv(lead="stop_and_go")), 300
                    )
                ]
                * n
            )
        venv.reset(seed=1)
        sync.reset(seed=1)
        clipped_seen = 0
        for a in actions:
            out1, out2 = venv.step(a), sync.step(a)
            for x, y in zip(out1[:4], out2[:4], strict=True):
                np.testing.assert_array_equal(x, y)
            keys = ["action_clipped", "u"] + (list(record.KEYS) if filtered else [])
            for key in keys:
                if key == record.SOLVE_TIME or key not in out2[4]:
                    continue
                mask = out2[4]["_" + key]
                np.testing.assert_array_equal(out1[4]["_" + key], mask, err_msg=key)
                got, want = out1[4][key][mask], out2[4][key][mask]
                np.testing.assert_array_equal(got, want.astype(got.dtype), err_msg=key)
            if "action_clipped" in out1[4]:
                clipped_seen += int(out1[4]["action_clipped"].sum())
                np.testing.assert_array_equal(
                    out1[4]["action_clipped"],
                    (np.abs(a[:, 0]) > 1.0) & out1[4]["_action_clipped"],
                )
        assert clipped_seen > steps


# ---------------------------------------------------------------------- log_path
def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _refused(path, match: str) -> None:
    before = _open_fds() if os.path.isdir("/proc/self/fd") else None
    with pytest.raises(ConfigError, match=match) as exc:
        SafetyFilterWrapper(ACCEnv(), log_path=path)
    assert f"log_path={os.fspath(path)!r}" in str(exc.value)
    if before is not None:
        assert _open_fds() == before  # no handle left open by the failed check


def test_log_path_in_a_missing_folder(tmp_path):
    path = tmp_path / "no_such_folder" / "log.jsonl"
    _refused(path, r"its folder .*no_such_folder' does not exist")
    assert not path.parent.exists()


def test_log_path_that_is_a_directory(tmp_path):
    _refused(tmp_path, "it is a directory")


def test_log_path_in_a_read_only_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        if os.access(folder, os.W_OK):  # root writes anyway
            pytest.skip("running as root: a read-only folder is still writable")
        _refused(folder / "log.jsonl", "permission denied")
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(stat.S_IRWXU)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs Linux's sysfs")
def test_log_path_under_sys():
    """The issue's case: sysfs refuses new files, even to root."""
    _refused("/sys/x.jsonl", "permission denied")
    assert not os.path.exists("/sys/x.jsonl")


def test_valid_log_path_is_created_lazily_and_appends(tmp_path):
    path = tmp_path / "log.jsonl"
    env = SafetyFilterWrapper(ACCEnv(v0=10.0), log_path=path)
    assert not path.exists()  # checked at build, created at its first line
    env.reset(seed=0)
    env.step(np.zeros(1))  # no intervention: nothing to log
    assert not path.exists()
    env.close()
    path.write_text("earlier\n")
    env = SafetyFilterWrapper(ACCEnv(v0=25.0, z0=30.0), log_path=path)
    assert path.read_text() == "earlier\n"  # the check leaves an existing file alone
    env.reset(seed=0)
    env.step(np.ones(1))
    env.close()
    lines = path.read_text().splitlines()
    assert lines[0] == "earlier" and len(lines) == 2 and json.loads(lines[1])["step"] == 0
