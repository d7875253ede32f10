"""RL and residual RL (agents.rl): zero-initialised residuals, burn-in, training runs, configs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import suction_gym  # noqa: F401  (registers the environments)
from agents.rl.policies import CriticBurnIn, actor_is_zero
from agents.rl.policy_agent import PolicyAgent, load_policy_agent
from agents.rl.residual import ResidualWrapper, make_base_agent
from agents.rl.train import build_model, load_train_config, train, train_config_from_dict
from agents.scripted import ScriptedTiltAgent
from suction_gym.config import ConfigError

ENV_ID = "suction_gym/BlockTilt-v0"
TRAIN_CONFIGS = Path(__file__).resolve().parent.parent / "configs" / "train"
RANGES = {"table_z_offset": [-0.003, 0.003], "cup_stiffness_scale": [0.5, 1.5], "mass_scale": [1.0, 10.0],
          "friction": [0.5, 1.0], "ft_bias": [[-0.3] * 3 + [-0.005] * 3, [0.3] * 3 + [0.005] * 3]}
th.set_num_threads(1)


def _qp_available() -> bool:
    try:
        make_base_agent("qp")
    except ValueError:
        return False
    return True


def _small_config(algo: str = "sac", pure: bool = False, **overrides: Any) -> dict[str, Any]:
    config: dict[str, Any] = {
        "algo": algo,
        "policy": "MlpPolicy" if pure else "ZeroInitMlpPolicy",
        "n_timesteps": 300,
        "normalize": {"norm_obs": True},
        "policy_kwargs": {"net_arch": [32, 32]},
        "hyperparams": {"learning_starts": 50, "batch_size": 32, "buffer_size": 5000} if algo != "ppo"
        else {"n_steps": 128, "batch_size": 32, "n_epochs": 2},
        "env": {"kwargs": {"task": "light"}, "randomize": {"table_z_offset": [-0.002, 0.002]}},
        "eval": {"freq": 200, "n_episodes": 1},
        "checkpoint_freq": 200,
    }
    if not pure:
        config["residual"] = {"base": "scripted", "alpha": 0.2, "burn_in_steps": 100 if algo != "ppo" else 0}
    config.update(overrides)
    return config


def _base_actions(seed: int, base: Any) -> tuple[list[np.ndarray], list[float]]:
    env = gym.make(ENV_ID, randomize=RANGES)
    obs, _ = env.reset(seed=seed)
    base.reset(env)
    actions, angles = [], []
    done = False
    while not done:
        action = base.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(np.asarray(action, dtype=np.float32))
        angles.append(info["object_angle"])
        done = terminated or truncated
    return actions, angles


# ---------------------------------------------------------------------- zero-initialised residual
@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
@pytest.mark.parametrize("base_name", ["scripted", pytest.param("qp", marks=pytest.mark.slow)])
def test_zero_initialised_residual_reproduces_the_base_agent_exactly(algo: str, base_name: str) -> None:
    if base_name == "qp" and not _qp_available():
        pytest.skip("the QP agent is not in this checkout")
    seed = 1  # a whole episode for the scripted agent on RANGES
    base_actions, base_angles = _base_actions(seed, make_base_agent(base_name))
    config = train_config_from_dict(_small_config(algo))
    env = ResidualWrapper(gym.make(ENV_ID, randomize=RANGES), make_base_agent(base_name), alpha=0.3)
    venv = VecNormalize(DummyVecEnv([lambda: env]), norm_obs=True, norm_reward=False)
    model = build_model(config, venv)
    assert actor_is_zero(model)
    # statistics far from the identity: the zero residual must not depend on them
    venv.obs_rms.mean = np.linspace(-1.0, 1.0, venv.observation_space.shape[0])
    venv.obs_rms.var = np.linspace(0.1, 3.0, venv.observation_space.shape[0])
    # (1) through the wrapper, the policy's deterministic residual is exactly zero
    obs, info = env.reset(seed=seed)
    executed, residuals = [], []
    done = False
    while not done:
        residual, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
        residuals.append(residual)
        obs, _, terminated, truncated, info = env.step(residual)
        executed.append(info["action"])
        assert np.array_equal(info["action"], info["base_action"])
        done = terminated or truncated
    assert np.all(np.asarray(residuals) == 0.0)
    assert len(executed) == len(base_actions)
    if base_name == "scripted":
        assert len(executed) == 80, "a whole episode"
    np.testing.assert_array_equal(np.asarray(executed), np.asarray(base_actions))
    # (2) as an agent (what evaluate.py runs): the same actions and the same episode
    agent = PolicyAgent(model, venv, base=make_base_agent(base_name), alpha=0.3)
    plain = gym.make(ENV_ID, randomize=RANGES)
    obs, _ = plain.reset(seed=seed)
    agent.reset(plain)
    for t, expected in enumerate(base_actions):
        action = agent.act(obs)
        assert np.array_equal(action, expected), f"step {t}: {action} != {expected}"
        obs, _, _, _, info = plain.step(action)
        assert info["object_angle"] == base_angles[t]


def test_residual_wrapper_observation_and_info() -> None:
    env = ResidualWrapper(gym.make(ENV_ID), "scripted", alpha=0.25)
    assert env.observation_space.shape == (21,)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[15:], info["base_action"])
    residual = np.full(6, 1.0, dtype=np.float32)
    _, _, _, _, info = env.step(residual)
    expected = np.clip(info["base_action"] + 0.25, -1.0, 1.0).astype(np.float32)
    np.testing.assert_array_equal(info["action"], expected)
    np.testing.assert_array_equal(info["residual_action"], residual)
    with pytest.raises(ValueError, match="alpha"):
        ResidualWrapper(gym.make(ENV_ID), "scripted", alpha=0.0)
    with pytest.raises(ValueError, match="unknown base agent 'pid'"):
        make_base_agent("pid")


# ---------------------------------------------------------------------- burn-in
class _Snapshots(BaseCallback):
    """Record the actor's and critic's parameters at a given step."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.actor, self.critic = at, None, None

    def _on_step(self) -> bool:
        if self.num_timesteps == self.at:
            self.actor = [p.detach().clone() for p in self.model.actor.parameters()]
            self.critic = [p.detach().clone() for p in self.model.critic.parameters()]
        return True


@pytest.mark.parametrize("explore", [False, True])
def test_critic_burn_in_trains_only_the_critic_on_base_transitions(tmp_path: Path, explore: bool) -> None:
    residual = {"base": "scripted", "burn_in_steps": 150, "burn_in_explore": explore}
    config = train_config_from_dict(_small_config("sac", n_timesteps=250, eval={"freq": 0},
                                                  checkpoint_freq=0, residual=residual))
    snapshot = _Snapshots(at=150)
    start = _Snapshots(at=1)
    model = train(config, tmp_path / "run", progress=False, callbacks=[start, snapshot])
    actions = model.replay_buffer.actions[:250, 0]
    if explore:
        assert np.all(np.any(actions[:150] != 0.0, axis=1)), "the zero-mean residual explores around the base"
    else:
        assert np.all(actions[:150] == 0.0), "burn-in transitions must record the zero residual"
    assert np.any(actions[150:] != 0.0), "after the burn-in the residual explores"
    for p0, p1 in zip(start.actor, snapshot.actor, strict=True):
        assert th.equal(p0, p1), "the actor must not learn during the burn-in"
    assert any(not th.equal(p0, p1) for p0, p1 in zip(start.critic, snapshot.critic, strict=True))
    assert not actor_is_zero(model), "the actor learns after the burn-in"
    # the optimizers are the real ones again (and were saved as such)
    assert isinstance(model.actor.optimizer, th.optim.Optimizer)


def test_burn_in_refuses_on_policy_and_pure_runs(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="burn_in_steps"):
        train_config_from_dict(_small_config("ppo", residual={"base": "scripted", "burn_in_steps": 10}))
    config = train_config_from_dict(_small_config("sac", pure=True, n_timesteps=20, eval={"freq": 0},
                                                  checkpoint_freq=0))
    venv = DummyVecEnv([lambda: gym.make(ENV_ID)])
    model = build_model(config, venv)
    with pytest.raises(TypeError, match="residual environments"):
        model.learn(20, callback=CriticBurnIn(10))


# ---------------------------------------------------------------------- training runs and evaluate.py
@pytest.mark.parametrize(("agent", "residual"), [("residual", True), ("sac", False)])
def test_short_training_run_writes_a_model_that_evaluate_runs(tmp_path: Path, agent: str, residual: bool) -> None:
    from agents.experiments.cli.evaluate import main as evaluate_main
    from agents.experiments.cli.train import main as train_main

    config_file = tmp_path / "small.yaml"
    config_file.write_text(yaml.safe_dump(_small_config("sac", pure=not residual)))
    run = tmp_path / "run"
    assert train_main(["--config", str(config_file), "--out", str(run), "--seed", "1", "--no-progress"]) == 0
    for name in ("config.yaml", "state.json", "final_model.zip", "final_model_vecnormalize.pkl",
                 "best/best_model.zip", "best/best_model_vecnormalize.pkl", "checkpoints/ckpt_200.zip",
                 "eval/evaluations.npz", "monitor/0.monitor.csv", "logs/progress_0.csv"):
        assert (run / name).is_file(), name
    assert yaml.safe_load((run / "config.yaml").read_text())["seed"] == 1
    out = tmp_path / "eval"
    for model in (run / "final_model.zip", run / "best" / "best_model.zip"):
        assert evaluate_main(["--agent", agent, "--model", str(model), "--episodes", "1", "--out", str(out)]) == 0
        results = json.loads((out / "results.json").read_text())
        assert results["rows"][0]["episodes"] == 1
    wrong = "sac" if residual else "residual"
    with pytest.raises(ValueError, match="residual"):
        evaluate_main(["--agent", wrong, "--model", str(run / "final_model.zip"), "--episodes", "1",
                       "--out", str(out)])


@pytest.mark.parametrize("algo", ["td3", "ppo"])
def test_td3_and_ppo_runs_train_and_load(tmp_path: Path, algo: str) -> None:
    extra: dict[str, Any] = {"n_timesteps": 256, "eval": {"freq": 128, "n_episodes": 1}, "checkpoint_freq": 0}
    if algo == "td3":
        extra["action_noise"] = {"type": "normal", "std": 0.1}
        extra["hyperparams"] = {"learning_starts": 50, "batch_size": 32, "buffer_size": 1000, "train_freq": [1, "step"]}
    else:
        extra |= {"policy": "MlpPolicy", "n_envs": 2, "normalize": True}
        extra["policy_kwargs"] = {"net_arch": {"pi": [16], "vf": [16]}, "activation_fn": "tanh"}
        extra["hyperparams"] = {"learning_rate": "lin_3e-4", "n_steps": 64, "batch_size": 32, "n_epochs": 1}
    config = _small_config(algo, pure=algo == "ppo", **extra)
    model = train(train_config_from_dict(config), tmp_path / "run", progress=False)
    assert model.num_timesteps == 256
    agent = load_policy_agent(tmp_path / "run", algo, residual=algo == "td3")
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    action = agent.act(obs)
    assert action.shape == (6,) and action.dtype == np.float32 and np.all(np.abs(action) <= 1.0)


def test_training_is_deterministic_and_resumes(tmp_path: Path) -> None:
    short = {"eval": {"freq": 0}, "checkpoint_freq": 60}
    config = train_config_from_dict(_small_config("sac", n_timesteps=120, **short))
    a = train(config, tmp_path / "a", progress=False, save_replay_buffer=True)
    b = train(config, tmp_path / "b", progress=False)
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        assert th.equal(pa, pb), "same config and seed, same weights"
    with pytest.raises(FileExistsError):
        train(config, tmp_path / "a", progress=False)
    longer = train_config_from_dict(_small_config("sac", n_timesteps=180, **short))
    resumed = train(longer, tmp_path / "a", resume=True, progress=False)
    assert resumed.num_timesteps == 180
    assert resumed.replay_buffer.size() == 180, "the replay buffer carries over"
    other = train_config_from_dict(_small_config("sac", n_timesteps=180, seed=5, **short))
    with pytest.raises(ConfigError, match="seed"):
        train(other, tmp_path / "a", resume=True, progress=False)


# ---------------------------------------------------------------------- configs
@pytest.mark.parametrize("name", ["sac", "ppo", "residual_sac", "residual_sac_gated"])
def test_shipped_configs_load(name: str) -> None:
    config = load_train_config(TRAIN_CONFIGS / f"{name}.yaml")
    assert config.env.randomize["cup_stiffness_scale"] == [0.5, 1.5]
    if name.startswith("residual_sac"):
        assert config.residual is not None and config.residual.base == "qp_robust"
        assert config.env.randomize["friction"] == [0.2, 0.5]  # the RL study's low_friction, where the base slips
        assert config.policy == "ZeroInitMlpPolicy"
        assert (config.residual.gate is not None) == (name == "residual_sac_gated")


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"n_timestep": 10}, "n_timestep"),
        ({"residual": {"base": "scripted", "alhpa": 0.2}}, "alhpa"),
        ({"hyperparams": {"learning_rat": 1e-3}}, "learning_rat"),
        ({"policy_kwargs": {"net_arc": [8]}}, "net_arc"),
        ({"env": {"kwargs": {}, "randomise": {}}}, "randomise"),
        ({"normalize": {"norm_ob": True}}, "norm_ob"),
        ({"eval": {"frequency": 10}}, "frequency"),
        ({"algo": "ddpg"}, "ddpg"),
        ({"policy": "CnnPolicyy"}, "CnnPolicyy"),
    ],
)
def test_configs_with_unknown_keys_are_refused_by_name(tmp_path: Path, change: dict[str, Any], named: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(_small_config("sac") | change))
    with pytest.raises(ConfigError, match=named):
        load_train_config(path)


def test_missing_model_and_base_errors_are_clear(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from agents import registry

    monkeypatch.setitem(registry.AGENTS, "qp", "agents.qp.not_there:make_agent")
    with pytest.raises(ValueError, match=r"base agent 'qp' .* is not available.*base: scripted"):
        make_base_agent("qp")
    with pytest.raises(ValueError, match="--model"):
        load_policy_agent(None, "sac")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_policy_agent(tmp_path / "nothing.zip", "sac")
    scripted = make_base_agent("scripted")
    assert isinstance(scripted, ScriptedTiltAgent)
