"""Evaluation as a library (suction_gym.evaluation): the episode runner, its callback, summaries, tables."""

from __future__ import annotations

import math
import subprocess
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.scripted import ScriptedTiltAgent
from suction_gym.evaluation import markdown_table, run_episode, run_episodes, strip_traces, summarise_episodes

ENV_ID = "suction_gym/BlockTilt-v0"


class _Recorder:
    """A step callback that keeps what it saw and adds a series of its own to the trace."""

    def __init__(self) -> None:
        self.steps: list[int] = []
        self.angles: list[float] = []

    def __call__(self, step: dict[str, Any]) -> None:
        self.steps.append(step["step"])
        self.angles.append(step["info"]["object_angle"])
        step["trace"].setdefault("doubled_angle", []).append(2.0 * step["info"]["object_angle"])

    def episode_summary(self, trace: dict[str, list[Any]]) -> dict[str, Any]:
        return {"max_doubled_angle": float(np.max(trace["doubled_angle"]))}


@pytest.fixture(scope="module")
def episode() -> tuple[dict[str, Any], _Recorder]:
    env = gym.make(ENV_ID, task="light")
    recorder = _Recorder()
    try:
        result = run_episode(env, ScriptedTiltAgent(), seed=3, callback=recorder)
    finally:
        env.close()
    return result, recorder


def test_the_callback_sees_every_step_and_adds_to_the_trace(episode: tuple[dict[str, Any], _Recorder]) -> None:
    result, recorder = episode
    trace = result["trace"]
    assert result["steps"] == len(trace["angle"]) > 10
    assert recorder.steps == list(range(result["steps"]))
    assert recorder.angles == trace["angle"]
    assert trace["doubled_angle"] == [2.0 * a for a in trace["angle"]]
    assert result["max_doubled_angle"] == pytest.approx(2.0 * max(trace["angle"]))


def test_the_episode_summary_comes_from_the_trace(episode: tuple[dict[str, Any], _Recorder]) -> None:
    result, _ = episode
    trace = result["trace"]
    assert result["seed"] == 3
    assert result["final_angle_deg"] == pytest.approx(math.degrees(trace["angle"][-1]))
    assert result["final_error_deg"] == pytest.approx(abs(result["final_angle_deg"] - 60.0))
    wrench = np.array(trace["contact_wrench"])
    assert wrench.shape == (result["steps"], 6)
    assert result["max_contact_force"] == pytest.approx(np.linalg.norm(wrench[:, :3], axis=1).max())
    assert result["max_edge_slip_mm"] == pytest.approx(1e3 * max(trace["edge_slip"]))
    assert "estimation_error_final_deg" not in result  # the scripted agent estimates nothing
    assert "trace" not in strip_traces([result])[0]


def test_seeds_give_the_same_episodes() -> None:
    env = gym.make(ENV_ID, task="light", randomize={"table_z_offset": [-0.002, 0.002]})
    try:
        first = run_episodes(env, ScriptedTiltAgent(), [5, 6])
        again = run_episodes(env, ScriptedTiltAgent(), [6])
    finally:
        env.close()
    assert again[0]["trace"]["angle"] == first[1]["trace"]["angle"]
    assert first[0]["trace"]["angle"] != first[1]["trace"]["angle"]


def _fake(success: bool, failure: str | None, final: float) -> dict[str, Any]:
    return {"success": success, "failure": failure, "final_angle_deg": final, "final_error_deg": abs(final - 60.0),
            "return": 1.0, "max_contact_force": 2.0, "min_edge_normal_force": 0.5, "min_seal_margin": 0.1,
            "max_edge_slip_mm": 0.2, "act_time_median_ms": 1.0, "act_time_p95_ms": 2.0}


def test_summary_counts_failures_by_reason_and_the_table_shows_them() -> None:
    episodes = [_fake(True, None, 60.5), _fake(False, "edge_slipped", 20.0), _fake(False, "edge_slipped", 10.0),
                _fake(False, "seal_broken", 5.0), _fake(False, None, 52.0)]
    row = summarise_episodes(episodes, "mixed")
    assert row["scenario"] == "mixed" and row["episodes"] == 5
    assert row["success_rate"] == 0.2
    assert row["failures"] == {"edge_slipped": 2, "off_target": 1, "seal_broken": 1}
    assert row["final_error_deg_median"] == pytest.approx(40.0)
    assert row["estimation_error_final_deg"] is None
    table = markdown_table([row, summarise_episodes(episodes[:1], "clean")])
    header, _, mixed, clean = table.strip().split("\n")
    assert "failures" in header.split("|")[4]
    assert mixed.split("|")[4].strip() == "edge_slipped ×2, off_target ×1, seal_broken ×1"
    assert clean.split("|")[4].strip() == "–"
    with pytest.raises(ValueError, match="no episodes"):
        summarise_episodes([])


def test_the_library_imports_no_agent() -> None:
    code = ("import sys, suction_gym.evaluation, suction_gym.cli; "
            "print(sorted(m for m in sys.modules if m == 'agents' or m.startswith('agents.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
