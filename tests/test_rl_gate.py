"""The gated residual (agents.rl.gate): closed, the agent is its base bit for bit; the gate opens where the base's
control QP leaves its model's limits (the low-friction slips of the RL study)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.experiments.rl_study import DEFAULT_GATE, DISTRIBUTIONS
from agents.rl.gate import DegradationGate, make_gate
from agents.rl.policy_agent import PolicyAgent
from agents.rl.residual import ResidualWrapper, make_base_agent
from agents.rl.train import build_model, train_config_from_dict
from suction_gym.config import ConfigError

ENV_ID = "suction_gym/BlockTilt-v0"
NOMINAL_SEED = 3  # F/T noise only: the robust agent's routine relaxations, none that opens the gate
LOW_FRICTION_SEED = 700_000  # friction below the told 0.4: the pivot slips, its plan needs a widened bound at step 1


def _config() -> dict:
    return {"algo": "sac", "n_timesteps": 100, "policy": "ZeroInitMlpPolicy", "policy_kwargs": {"net_arch": [8, 8]},
            "hyperparams": {"learning_starts": 10, "batch_size": 8, "buffer_size": 200},
            "residual": {"base": "qp_robust", "alpha": 0.5, "gate": DEFAULT_GATE}, "eval": {"freq": 0},
            "checkpoint_freq": 0}


def _pushing_model(env: gym.Env):
    """A gated residual SAC whose deterministic residual is far from zero everywhere (+0.8 on every axis)."""
    venv = DummyVecEnv([lambda: env])
    model = build_model(train_config_from_dict(_config()), venv)
    with th.no_grad():
        model.policy.actor.mu.bias.fill_(1.1)  # tanh(1.1) = 0.8: alpha 0.5 moves every action by 0.4
    return model, venv


@pytest.fixture(scope="module")
def base_nominal(light_episode) -> tuple[list[np.ndarray], list[float], dict]:
    return light_episode(make_base_agent("qp_robust"), NOMINAL_SEED)


def test_the_gated_residual_is_its_base_agent_bit_for_bit_on_the_nominal_task(base_nominal, light_episode) -> None:
    base_actions, base_angles, base_info = base_nominal
    assert len(base_actions) == 80 and base_info["is_success"], "the base agent's whole nominal episode"
    wrapper = ResidualWrapper(gym.make(ENV_ID, task="light"), "qp_robust", alpha=0.5, gate=DEFAULT_GATE)
    model, venv = _pushing_model(wrapper)
    gate = make_gate(DEFAULT_GATE)
    agent = PolicyAgent(model, None, base=make_base_agent("qp_robust"), alpha=0.5, gate=gate)
    actions, angles, info = light_episode(agent, NOMINAL_SEED)
    assert gate.opened_at is None, "the nominal task never opens the gate"
    assert len(actions) == len(base_actions)
    for t, (a, b) in enumerate(zip(actions, base_actions, strict=True)):
        assert a.dtype == b.dtype and np.array_equal(a, b), f"step {t}: {a} != {b}"
    assert angles == base_angles and info["object_angle"] == base_info["object_angle"]

    # the training env: whatever residual the policy sends, the closed gate executes the base action
    obs, reset_info = wrapper.reset(seed=NOMINAL_SEED)
    assert wrapper.observation_space.shape == (22,) and obs[-1] == 0.0
    rng = np.random.default_rng(0)
    for t in range(len(base_actions)):
        _, _, terminated, truncated, step_info = wrapper.step(rng.uniform(-1, 1, 6).astype(np.float32))
        assert step_info["gate"] == 0.0 and np.array_equal(step_info["action"], base_actions[t]), f"step {t}"
        assert step_info["object_angle"] == base_angles[t]
    assert truncated and not terminated


def test_without_its_gate_the_same_residual_leaves_the_base_agents_episode(base_nominal, light_episode) -> None:
    """The equality above is the gate's doing: forced open, the same policy changes the nominal episode."""
    base_actions, base_angles, _ = base_nominal
    wrapper = ResidualWrapper(gym.make(ENV_ID, task="light"), "qp_robust", alpha=0.5, gate=DEFAULT_GATE)
    model, _ = _pushing_model(wrapper)
    gate = make_gate(DEFAULT_GATE)
    gate.update = lambda obs, info: 1.0  # the gate removed: always open
    agent = PolicyAgent(model, None, base=make_base_agent("qp_robust"), alpha=0.5, gate=gate)
    actions, angles, _ = light_episode(agent, NOMINAL_SEED)
    assert not np.array_equal(actions[0], base_actions[0])
    assert angles[: len(base_angles)] != base_angles[: len(angles)]


def test_the_gate_opens_where_the_base_slips_on_low_friction_and_the_residual_acts_from_there(light_episode) -> None:
    ranges = DISTRIBUTIONS["low_friction"]
    base_actions, _, base_info = light_episode(make_base_agent("qp_robust"), LOW_FRICTION_SEED, ranges)
    assert base_info["failure"] == "edge_slipped"
    wrapper = ResidualWrapper(gym.make(ENV_ID, task="light", randomize=ranges), "qp_robust", alpha=0.5,
                              gate=DEFAULT_GATE)
    model, _ = _pushing_model(wrapper)
    gate = make_gate(DEFAULT_GATE)
    agent = PolicyAgent(model, None, base=make_base_agent("qp_robust"), alpha=0.5, gate=gate)
    actions, _, _ = light_episode(agent, LOW_FRICTION_SEED, ranges)
    assert gate.opened_at is not None and gate.opened_at <= 2, "opened at the start of the slip"
    for t in range(gate.opened_at):
        assert np.array_equal(actions[t], base_actions[t]), f"step {t}: before the gate opened, the base's"
    assert not np.array_equal(actions[gate.opened_at], base_actions[gate.opened_at])
    assert agent.info["gate"] == 1.0


def test_gate_configs_are_checked_by_name() -> None:
    assert make_gate(None) is None
    assert make_gate({"open_on": ["hold"]}).to_dict() == {"kind": "degradation", "open_on": ["hold"],
                                                          "while_reference": True}
    with pytest.raises(ValueError, match="unknown residual gate kind 'entropy'"):
        make_gate({"kind": "entropy"})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['threshold'\]"):
        make_gate({"threshold": 1.0})
    with pytest.raises(ValueError, match="open_on must be a non-empty subset"):
        DegradationGate(open_on=["slip"])
    with pytest.raises(ConfigError, match="config.residual.gate: .*'slip'"):
        train_config_from_dict({**_config(), "residual": {"base": "qp_robust", "gate": {"open_on": ["slip"]}}})


def test_a_gate_needs_a_base_agent_that_reports_its_degradations() -> None:
    env = ResidualWrapper(gym.make(ENV_ID), "scripted", alpha=0.2, gate=DEFAULT_GATE)
    with pytest.raises(ValueError, match="needs a base agent that reports info\\['degradation'\\]"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="needs a base agent"):
        PolicyAgent(None, None, base=None, gate=make_gate(DEFAULT_GATE))  # type: ignore[arg-type]

