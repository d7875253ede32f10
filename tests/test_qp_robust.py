"""The QP agent at low block-table friction (issue 12): the paper's agent slips, the robust preset tilts.

The tests read the environment's truth to judge the agent; the agents get the nominal
task, their calibration data and observations only (not the true friction).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp.agent import QPAgent
from agents.qp.config import QPAgentConfig, load_agent_config
from agents.registry import make_agent

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"progress": False}


def _episode(agent: QPAgent, seed: int = 0, **env_kwargs) -> tuple[dict, QPAgent]:
    env = gym.make(ENV_ID, **env_kwargs)
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
    env.close()
    return info, agent


def test_the_robust_preset_moves_only_named_switches_off_the_paper() -> None:
    robust, paper = load_agent_config("qp_robust").controller, QPAgentConfig().controller
    changed = {f for f in robust.__dataclass_fields__ if getattr(robust, f) != getattr(paper, f)}
    assert changed == {"friction", "friction_margin", "normal_force", "late_normal_force", "threshold_relaxation",
                       "step_fractions", "preload_weight"}
    assert paper.threshold_relaxation == () and paper.step_fractions == () and paper.preload_weight is None
    assert paper.cone_slack_weight is None and paper.friction_margin == 0.0, "the paper's choices are the defaults"


@pytest.mark.slow
def test_the_paper_agent_slips_at_half_the_friction_it_is_told() -> None:
    info, agent = _episode(QPAgent(calibration=QUIET), task="light", perturbation={"friction": 0.5})
    assert info["failure"] == "edge_slipped" and not info["is_success"]


@pytest.mark.slow
@pytest.mark.parametrize("env_kwargs", [
    {"task": "light", "perturbation": {"friction": 0.4}},
    {"task": "light", "finger_offset": 0.00768, "tilt_direction": "ccw", "perturbation": {"friction": 0.4}},
    {"task": "light", "finger_offset": 0.01536, "perturbation": {"friction": 1.0}},
    {"task": "heavy", "perturbation": {"friction": 0.4}},
])
def test_the_robust_agent_tilts_at_low_friction(env_kwargs: dict) -> None:
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET), **env_kwargs)
    assert info["failure"] is None and info["is_success"], info["failure"]
    assert np.rad2deg(info["object_angle"]) == pytest.approx(60.0, abs=1.5)
    assert agent.degradations["hold"] == 0
    assert agent.info["friction"] == pytest.approx(0.4 * 0.85), "it solved with the told friction less its margin"
