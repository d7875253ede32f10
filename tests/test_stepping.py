"""The scene's compiled and one-call steppings (``stepping="compiled"``, ``"rollout"``) against the chunk-by-chunk
Python loop, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)

ENV_ID = "suction_gym/BlockTilt-v0"


def _trajectory(stepping: str, actions: np.ndarray, **kwargs) -> list[np.ndarray]:
    """Observations, rewards, seal state and the MuJoCo state after the reset and every step (10 entries a step)."""
    env = gym.make(ENV_ID, **kwargs)
    u = env.unwrapped
    u.scene.stepping = stepping
    d = u.data
    obs, info = env.reset(seed=4)
    out = [obs, d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy()]
    for action in actions:
        obs, reward, _, _, info = env.step(action)
        out += [obs, np.array([reward, info["sealed"], info["seal_broken"], d.time]), d.qpos.copy(), d.qvel.copy(),
                d.qacc_warmstart.copy(), d.mocap_pos.copy(), d.mocap_quat.copy(), d.sensordata.copy(),
                d.xpos.copy(), d.efc_force[:d.nefc].copy()]
    return out


@pytest.mark.parametrize(("kwargs", "actions"), [
    ({}, np.random.default_rng(0).uniform(-0.4, 0.4, size=(25, 6))),
    ({"perturbation": {"pad_thickness": 0.008, "table_z_offset": 0.001}},
     np.random.default_rng(1).uniform(-0.3, 0.3, size=(15, 6))),
    # the seal breaks within a period: the rollout's record sees it and the period is re-run chunk by chunk
    ({"task": "heavy", "finger_offset": 0.012}, np.tile([0.0, 0.0, 0.4, 0.0, 0.0, 0.0], (13, 1))),
])
@pytest.mark.parametrize("stepping", ["rollout", "compiled"])
def test_one_call_stepping_is_bitwise_the_python_loop(stepping: str, kwargs: dict, actions: np.ndarray) -> None:
    fast, slow = _trajectory(stepping, actions, **kwargs), _trajectory("python", actions, **kwargs)
    assert len(fast) == len(slow)
    for k, (a, b) in enumerate(zip(fast, slow, strict=True)):
        np.testing.assert_array_equal(a, b, err_msg=f"entry {k} differs between {stepping} and the python loop")
    broken = [entry[2] for entry in fast[5::10]]  # info["seal_broken"] after every step
    assert any(broken) == ("task" in kwargs), "the heavy lift breaks the seal, the others keep it"


@pytest.mark.parametrize("stepping", ["rollout", "compiled"])
def test_one_call_stepping_keeps_the_data_warning_counters(stepping: str) -> None:
    env = gym.make(ENV_ID)
    u = env.unwrapped
    u.scene.stepping = stepping
    env.reset(seed=0)
    u.data.warning.number[2] = 3
    u.data.warning.lastinfo[2] = 17
    env.step(np.zeros(6))
    assert u.data.warning.number[2] >= 3 and u.data.warning.lastinfo[2] == 17


def test_the_point_finger_steps_chunk_by_chunk() -> None:
    actions = np.random.default_rng(2).uniform(-0.3, 0.3, size=(6, 6))
    slow = _trajectory("python", actions, effector="point_finger")
    for stepping in ("rollout", "compiled"):
        fast = _trajectory(stepping, actions, effector="point_finger")
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(a, b)


def test_an_unknown_stepping_is_refused() -> None:
    scene = gym.make(ENV_ID).unwrapped.scene
    with pytest.raises(ValueError, match="stepping"):
        scene.stepping = "numba"
    assert scene.stepping == "compiled", "the compiled stepping is the default where numba is installed"
