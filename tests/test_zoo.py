"""The rl-baselines3-zoo way (configs/train/zoo/*.yml): the zoo's files mirror the project's configs, and
residual SAC trained through ``python -m rl_zoo3.train`` starts as the QP agent itself."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from suction_gym.config import load_yaml

REPO = Path(__file__).resolve().parent.parent
ZOO = REPO / "configs" / "train" / "zoo"
ENV_ID = "suction_gym/BlockTilt-v0"


def _zoo(name: str) -> dict:
    return yaml.safe_load((ZOO / f"{name}.yml").read_text())[ENV_ID]


@pytest.mark.parametrize("name", ["sac", "residual_sac", "residual_sac_gated"])
def test_the_zoo_files_are_the_shipped_training_configs(name: str) -> None:
    zoo, ours = _zoo(name), load_yaml(REPO / "configs" / "train" / f"{name}.yaml")
    assert zoo["n_timesteps"] == ours["n_timesteps"]
    for key, value in ours["hyperparams"].items():
        assert zoo[key] == value, f"{name}: {key} is {zoo[key]!r} in the zoo file, {value!r} in configs/train"
    assert zoo["env_kwargs"] == {**ours["env"]["kwargs"], "randomize": ours["env"]["randomize"]}
    assert eval(zoo["normalize"]) == ours["normalize"] | {"norm_reward": ours["normalize"].get("norm_reward", False)}
    policy_kwargs = eval(zoo["policy_kwargs"], {"dict": dict})
    assert policy_kwargs == ours["policy_kwargs"]
    if name.startswith("residual_sac"):
        residual = ours["residual"]
        assert zoo["policy"] == "agents.rl.policies.ZeroInitSACPolicy" and ours["policy"] == "ZeroInitMlpPolicy"
        gate = {"gate": residual["gate"]} if "gate" in residual else {}
        assert (name == "residual_sac_gated") == bool(gate)
        assert zoo["env_wrapper"] == [{"agents.rl.residual.ResidualWrapper": {"base": residual["base"],
                                                                             "alpha": residual["alpha"], **gate}}]
        assert zoo["callback"] == [{"agents.rl.policies.CriticBurnIn": {
            "burn_in_steps": residual["burn_in_steps"], "explore": residual["burn_in_explore"]}}]


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("rl_zoo3") is None, reason='rl_zoo3 is not installed (".[zoo]")')
@pytest.mark.parametrize("name", ["residual_sac", "residual_sac_gated"])
def test_residual_sac_through_the_zoo_starts_as_the_qp_agent(tmp_path: Path, name: str) -> None:
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.rl.gate import make_gate
    from agents.rl.policies import actor_is_zero
    from agents.rl.policy_agent import PolicyAgent
    from agents.rl.residual import make_base_agent

    steps = 300  # inside the shipped 5,000-step critic burn-in; the critic learns from step 100 on
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", ENV_ID, "--gym-packages",
               "suction_gym", "--conf-file", str(ZOO / f"{name}.yml"), "-n", str(steps), "-f", str(tmp_path),
               "--seed", "0", "--eval-freq", "-1", "-params", "learning_starts:100", "batch_size:32"]
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=1800, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "sac" / "suction_gym-BlockTilt-v0_1"
    model = SAC.load(str(run / "suction_gym-BlockTilt-v0.zip"), device="cpu")
    assert type(model.policy).__name__ == "ZeroInitSACPolicy" and model.num_timesteps == steps
    assert actor_is_zero(model)  # the burn-in kept the actor at zero while the critic learned
    with (run / "suction_gym-BlockTilt-v0" / "vecnormalize.pkl").open("rb") as file:
        import pickle

        vecnormalize: VecNormalize = pickle.load(file)
    wrapper = _zoo(name)["env_wrapper"][0]["agents.rl.residual.ResidualWrapper"]
    residual = PolicyAgent(model, vecnormalize, base=make_base_agent(wrapper["base"]), alpha=wrapper["alpha"],
                           name="zoo residual", gate=make_gate(wrapper.get("gate")))
    qp = make_base_agent(wrapper["base"])
    kwargs = _zoo(name)["env_kwargs"]
    actions = {}
    for label, agent in (("residual", residual), ("qp", qp)):
        env = gym.make(ENV_ID, **kwargs)
        obs, _ = env.reset(seed=3)
        agent.reset(env)
        done, actions[label] = False, []
        while not done:
            action = agent.act(obs)
            obs, _, terminated, truncated, _ = env.step(action)
            actions[label].append(np.asarray(action, dtype=np.float32))
            done = terminated or truncated
    assert len(actions["residual"]) == len(actions["qp"]) > 5
    assert np.array_equal(np.array(actions["residual"]), np.array(actions["qp"]))  # the QP agent, bit for bit
