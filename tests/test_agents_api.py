"""The agent contract, the one registry and the calibration data handed to the agents."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.base import Agent, agent_info
from agents.baselines.open_loop import OpenLoopAgent
from agents.qp.agent import QPAgent, calibration_dataset
from agents.qp.config import load_agent_config
from agents.registry import AGENTS, BASE_AGENTS, make_agent
from agents.rl.residual import make_base_agent
from agents.scripted import ScriptedTiltAgent
from suction_gym.calibration import calibration_for_task
from suction_gym.calibration.cache import calibration_cache_path
from suction_gym.config import ConfigError

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"progress": False}


# ---------------------------------------------------------------------- the contract and the registry
def test_the_agents_follow_the_contract(first_actions: Callable[..., np.ndarray]) -> None:
    env = gym.make(ENV_ID, task="light")
    for agent in (ScriptedTiltAgent(), QPAgent(calibration=QUIET), make_agent("scripted")):
        assert isinstance(agent, Agent)
        actions = first_actions(agent, env, 2)
        assert actions.dtype == np.float32 and actions.shape == (2, 6) and np.all(np.abs(actions) <= 1.0)
        assert isinstance(agent_info(agent), dict)
    assert not isinstance(object(), Agent), "an object without reset/act is no agent"
    env.close()


def test_agent_info_is_empty_for_an_agent_without_one() -> None:
    class Bare:
        def reset(self, env) -> None: ...

        def act(self, obs):
            return np.zeros(6, dtype=np.float32)

    assert isinstance(Bare(), Agent) and agent_info(Bare()) == {}


def test_one_registry_names_the_base_agents() -> None:
    assert set(BASE_AGENTS) <= set(AGENTS)
    assert isinstance(make_base_agent("scripted", press_depth=0.001), ScriptedTiltAgent)
    assert make_base_agent("scripted", press_depth=0.001).press_depth == pytest.approx(0.001)
    with pytest.raises(ValueError, match="known base agents"):
        make_base_agent("sac")  # registered, but it needs a learned model
    with pytest.raises(ValueError, match="known agents"):
        make_agent("nothing")
    qp = make_agent("qp", calibration=QUIET, controller={"normal_force": 3.0})
    assert isinstance(qp, QPAgent) and qp.config.controller.normal_force == pytest.approx(3.0)


# ---------------------------------------------------------------------- calibration data
def test_calibration_for_task_caches_by_what_the_data_depend_on(tmp_path: Path) -> None:
    path = calibration_cache_path("light", n_samples=12, seed=3, cache_dir=tmp_path)
    assert not path.exists()
    first = calibration_for_task("light", n_samples=12, seed=3, cache_dir=tmp_path, progress=False)
    assert path.is_file() and len(first.X) == 12
    again = calibration_for_task("light", n_samples=12, seed=3, cache_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(first.X, again.X)
    np.testing.assert_array_equal(first.W, again.W)
    assert calibration_cache_path("light", n_samples=12, seed=4, cache_dir=tmp_path) != path
    assert calibration_cache_path("heavy", n_samples=12, seed=3, cache_dir=tmp_path) != path
    assert calibration_cache_path("light", n_samples=12, seed=3, rig={"max_bend_deg": 30.0},
                                  cache_dir=tmp_path) != path


def test_calibration_for_task_refuses_bad_settings(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="max_bend"):
        calibration_for_task("light", n_samples=5, rig={"max_bend": 30.0}, cache_dir=tmp_path)
    with pytest.raises(ConfigError, match="seed"):
        calibration_for_task("light", n_samples=5, rig={"seed": 1}, cache_dir=tmp_path)
    with pytest.raises(ConfigError, match="n_samples"):
        calibration_for_task("light", n_samples=0, cache_dir=tmp_path)
    with pytest.raises(ConfigError, match="unknown task"):
        calibration_for_task("no_such_preset", n_samples=5, cache_dir=tmp_path)
    assert not any(tmp_path.rglob("*.npz")), "a refused call collects nothing"


def test_agents_take_the_calibration_data_as_an_argument(tmp_path: Path,
                                                         first_actions: Callable[..., np.ndarray]) -> None:
    """A data set, or its file, handed in gives the same agent as the default for the task."""
    dataset = calibration_dataset(load_agent_config(calibration=QUIET))
    env = gym.make(ENV_ID, task="light")
    default = first_actions(QPAgent(calibration=QUIET), env)
    np.testing.assert_array_equal(first_actions(QPAgent(calibration=dataset), env), default)
    path = tmp_path / "cal.npz"
    dataset.save(path)
    np.testing.assert_array_equal(first_actions(QPAgent(calibration=path), env), default)
    open_loop = OpenLoopAgent(calibration=dataset)
    np.testing.assert_array_equal(first_actions(open_loop, env), first_actions(OpenLoopAgent(), env))
    other = calibration_for_task("light", n_samples=200, seed=1, cache_dir=tmp_path, progress=False)
    assert not np.array_equal(first_actions(QPAgent(calibration=other), env), default), \
        "the agent uses the data it is handed"
    with pytest.raises(FileNotFoundError, match="nothing.npz"):
        QPAgent(calibration=tmp_path / "nothing.npz")
    with pytest.raises(TypeError, match="calibration"):
        QPAgent(calibration=42)
    env.close()
