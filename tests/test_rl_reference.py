"""The reference residual (agents.rl.residual, target "reference"): zero, the agent is its base bit for bit; a
correction shifts the reference the base tracks, and so where the block ends (the RL study's table_high)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.experiments.rl_study import DEFAULT_GATE
from agents.rl.policy_agent import PolicyAgent
from agents.rl.residual import REFERENCE_BOUND, ResidualWrapper, make_base_agent
from agents.rl.train import build_model, train_config_from_dict
from suction_gym.config import ConfigError

ENV_ID = "suction_gym/BlockTilt-v0"
NOMINAL_SEED = 3
ALPHA = 0.5


def _config(**residual) -> dict:
    return {"algo": "sac", "n_timesteps": 100, "policy": "ZeroInitMlpPolicy", "policy_kwargs": {"net_arch": [8, 8]},
            "hyperparams": {"learning_starts": 10, "batch_size": 8, "buffer_size": 200},
            "residual": {"base": "qp_robust", "alpha": ALPHA, "target": "reference", **residual},
            "eval": {"freq": 0}, "checkpoint_freq": 0}


def _model(env: gym.Env, bias: float | None):
    """A reference residual SAC: zero-initialised (``bias`` None) or with a constant deterministic output."""
    model = build_model(train_config_from_dict(_config()), DummyVecEnv([lambda: env]))
    if bias is not None:
        with th.no_grad():
            model.policy.actor.mu.bias.fill_(bias)
    return model


@pytest.fixture(scope="module")
def base_nominal(light_episode) -> tuple[list[np.ndarray], list[float], dict]:
    return light_episode(make_base_agent("qp_robust"), NOMINAL_SEED)


def test_the_zero_reference_residual_is_its_base_agent_bit_for_bit(base_nominal, light_episode) -> None:
    base_actions, base_angles, base_info = base_nominal
    assert len(base_actions) == 80 and base_info["is_success"]
    wrapper = ResidualWrapper(gym.make(ENV_ID, task="light"), "qp_robust", alpha=ALPHA, target="reference")
    assert wrapper.action_space.shape == (1,) and wrapper.observation_space.shape == (15,)
    agent = PolicyAgent(_model(wrapper, None), None, base=make_base_agent("qp_robust"), alpha=ALPHA,
                        target="reference")
    actions, angles, info = light_episode(agent, NOMINAL_SEED)
    assert len(actions) == len(base_actions)
    for t, (a, b) in enumerate(zip(actions, base_actions, strict=True)):
        assert a.dtype == b.dtype and np.array_equal(a, b), f"step {t}: {a} != {b}"
    assert angles == base_angles and info["object_angle"] == base_info["object_angle"]

    # the training env with a zero residual: the base agent's episode, step for step
    wrapper.reset(seed=NOMINAL_SEED)
    for t in range(len(base_actions)):
        _, _, terminated, truncated, step_info = wrapper.step(np.zeros(1, dtype=np.float32))
        assert step_info["reference_shift"] == 0.0 and np.array_equal(step_info["action"], base_actions[t]), t
        assert step_info["object_angle"] == base_angles[t]
    assert truncated and not terminated


def test_a_constant_reference_residual_moves_where_the_block_ends(base_nominal, light_episode) -> None:
    """The base tracks the shifted reference: -0.8 x 0.5 x 0.1 rad (-2.3 deg) ends the tilt lower by about that."""
    _, base_angles, _ = base_nominal
    shift = ALPHA * REFERENCE_BOUND * float(np.tanh(-1.1))
    wrapper = ResidualWrapper(gym.make(ENV_ID, task="light"), "qp_robust", alpha=ALPHA, target="reference")
    agent = PolicyAgent(_model(wrapper, -1.1), None, base=make_base_agent("qp_robust"), alpha=ALPHA,
                        target="reference")
    _, angles, info = light_episode(agent, NOMINAL_SEED)
    assert agent.info["reference_shift"] == pytest.approx(shift, rel=1e-6)
    moved = angles[-1] - base_angles[-1]
    assert shift * 1.3 < moved < shift * 0.7, f"the final tilt moved by {np.degrees(moved):.2f} deg"

    wrapper.reset(seed=NOMINAL_SEED)
    done, step_angles = False, []
    while not done:
        _, _, terminated, truncated, step_info = wrapper.step(np.full(1, np.tanh(-1.1), dtype=np.float32))
        step_angles.append(step_info["object_angle"])
        done = terminated or truncated
    assert step_angles == angles, "training and deployment execute the same reference residual"


def test_a_reference_residual_refuses_a_gate_and_unknown_targets() -> None:
    env = gym.make(ENV_ID, task="light")
    with pytest.raises(ValueError, match="reference residual has no gate"):
        ResidualWrapper(env, "scripted", alpha=ALPHA, gate=DEFAULT_GATE, target="reference")
    with pytest.raises(ValueError, match="target must be one of"):
        ResidualWrapper(env, "scripted", alpha=ALPHA, target="setpoint")
    with pytest.raises(ConfigError, match="config.residual.target"):
        train_config_from_dict(_config(gate=DEFAULT_GATE))
    with pytest.raises(ConfigError, match="config.residual.target"):
        train_config_from_dict(_config(target="wrench"))
