"""Outcomes a reader can trust: success within the task's tolerance, no seal break, slip or lift-off, all measured."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)
from agents.scripted import ScriptedTiltAgent
from suction_gym.tasks import load_task_config

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"ft_noise_std": [0.0, 0.0]}


def _run(env: gym.Env, agent=None) -> dict:
    obs, info = env.reset(seed=0)
    if agent is not None:
        agent.reset(env)
    terminated = truncated = False
    while not (terminated or truncated):
        action = agent.act(obs) if agent is not None else np.zeros(6)
        obs, _, terminated, truncated, info = env.step(action)
    return info


def test_a_clean_tilt_succeeds_with_no_reasons_and_its_extremes_measured() -> None:
    info = _run(gym.make(ENV_ID, perturbation=QUIET), ScriptedTiltAgent())
    assert info["is_success"] and info["failure_reasons"] == []
    assert 0.0 <= info["max_edge_slip"] < 1e-3 and info["max_edge_lift"] < 1e-3
    assert info["max_push"] >= info["contact_wrench"][2] and info["max_contact_force"] > 1.0
    assert not info["seal_broken"]


def test_an_episode_off_target_at_the_end_is_not_a_success_and_says_why() -> None:
    info = _run(gym.make(ENV_ID, perturbation=QUIET))  # the wrist never moves
    assert info["failure"] is None and not info["is_success"]
    assert info["failure_reasons"] == ["off_target"]


def test_the_tolerance_is_a_task_setting() -> None:
    config = load_task_config("light")
    lenient = dataclasses.replace(config, failure=dataclasses.replace(config.failure, success_tolerance_deg=90.0))
    info = _run(gym.make(ENV_ID, task=lenient, perturbation=QUIET))  # 0 deg is within 90 deg of 60 deg
    assert info["is_success"] and info["failure_reasons"] == []


def test_a_slip_below_the_termination_limit_still_fails_the_episode() -> None:
    env = gym.make(ENV_ID, perturbation={"friction": 0.3, **QUIET})
    env.reset(seed=0)
    info = {}
    for _ in range(12):  # drag the sealed block sideways, away from the pivot edge
        _, _, terminated, _, info = env.step(np.array([-0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
        if info["max_edge_slip"] > 0.0025 or terminated:
            break
    assert info["failure"] is None, "still below the 5 mm termination limit"
    limits = env.unwrapped.config.failure
    assert limits.success_edge_slip < info["max_edge_slip"] < limits.edge_slip
    assert "edge_slipped" in info["failure_reasons"] and not info["is_success"]
