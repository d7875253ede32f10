"""The episode runner: any agent on any env, one summary and one trace per episode.

An agent is any object with ``reset(env)`` and ``act(obs) -> action`` (the contract
of ``agents.base.Agent``, which this package does not import); if it has an ``info``
dict (the QP agent's estimates), its ``estimated_angle`` is traced and scored against
the true angle. A per-step callback, as in Stable-Baselines3's
``evaluate_policy(..., callback=...)``, sees every step and may add its own series to
the trace; if it also has an ``episode_summary(trace)`` method, the mapping that
returns goes into the episode's summary.

Everything the runner records comes from the env's ``info`` (the truth it reports) and
the agent's ``info`` (its beliefs); it reads no simulator state.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np

#: Called after every env step with a mapping of ``env``, ``agent``, ``step`` (0-based),
#: ``obs`` (after the step), ``action``, ``reward``, ``terminated``, ``truncated``,
#: ``info`` and ``trace`` (the episode's series so far; the callback may add its own).
StepCallback = Callable[[dict[str, Any]], None]

#: The per-step series every episode's trace holds.
TRACE_KEYS = ("angle", "reference", "contact_wrench", "act_time", "edge_normal_forces", "seal_margin", "edge_slip")


def _contact_wrench(info: dict[str, Any]) -> np.ndarray:
    """The effector's wrench on the object; ``seal_wrench`` is the env's older name for it."""
    return info["contact_wrench"] if "contact_wrench" in info else info["seal_wrench"]


def run_episode(env: gym.Env, agent: Any, seed: int, callback: StepCallback | None = None) -> dict[str, Any]:
    """One episode from ``env.reset(seed=seed)`` to termination or truncation.

    Returns the episode's summary (success, failure, final angle and its error to the
    target, return, extreme forces, margins and slip, act() times, the estimation
    error when the agent estimates the angle) and its per-step ``trace``.
    """
    prepare = getattr(agent, "prepare", None)
    if prepare is not None:  # compiles before the reset engages a rig (agents.qp.agent.QPAgent.prepare)
        prepare(env)
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    trace: dict[str, list[Any]] = {key: [] for key in TRACE_KEYS}
    total_reward = 0.0
    terminated = truncated = False
    true_before_act = [info["object_angle"]]  # the state an agent's estimate at act() refers to
    step = 0
    while not (terminated or truncated):
        start = time.perf_counter()
        action = agent.act(obs)
        trace["act_time"].append(time.perf_counter() - start)
        obs, reward, terminated, truncated, info = env.step(action)
        total_reward += reward
        trace["angle"].append(info["object_angle"])
        true_before_act.append(info["object_angle"])
        trace["reference"].append(info["reference_angle"])
        trace["contact_wrench"].append(_contact_wrench(info).tolist())
        trace["edge_normal_forces"].append(info["edge_normal_forces"].tolist())
        trace["seal_margin"].append(info["seal_margin"])
        trace["edge_slip"].append(info["edge_slip"])
        agent_info = getattr(agent, "info", {})
        if "estimated_angle" in agent_info:
            trace.setdefault("estimated_angle", []).append(agent_info["estimated_angle"])
        if callback is not None:
            callback({"env": env, "agent": agent, "step": step, "obs": obs, "action": action, "reward": reward,
                      "terminated": terminated, "truncated": truncated, "info": info, "trace": trace})
        step += 1
    act_times = np.array(trace["act_time"])
    estimation = {}
    if "estimated_angle" in trace:
        # the estimate made at act(obs_t) against the true angle at t
        error = np.rad2deg(np.abs(np.array(trace["estimated_angle"]) - np.array(true_before_act[:-1])))
        estimation = {"estimation_error_final_deg": float(error[-1]), "estimation_error_max_deg": float(error.max())}
    summary = getattr(callback, "episode_summary", None)
    extra = summary(trace) if summary is not None else {}
    return {
        **estimation,
        **extra,
        "seed": seed,
        "success": bool(info["is_success"]),
        "failure": info["failure"],
        "final_angle_deg": float(np.rad2deg(info["object_angle"])),
        "final_error_deg": abs(math.degrees(info["object_angle"] - info["target_angle"])),
        "steps": len(trace["angle"]),
        "return": float(total_reward),
        "max_contact_force": float(np.max(np.linalg.norm(np.array(trace["contact_wrench"])[:, :3], axis=1))),
        "min_edge_normal_force": float(np.min(trace["edge_normal_forces"])),
        "min_seal_margin": float(np.min(trace["seal_margin"])),
        "max_edge_slip_mm": float(1e3 * np.max(trace["edge_slip"])),
        "act_time_median_ms": float(1e3 * np.median(act_times)),
        "act_time_p95_ms": float(1e3 * np.percentile(act_times, 95)),
        "trace": trace,
    }


def run_episodes(env: gym.Env, agent: Any, seeds: Iterable[int], callback: StepCallback | None = None,
                 bar: Any | None = None) -> list[dict[str, Any]]:
    """One episode per seed (see :func:`run_episode`); ``bar.update(1)`` after each when given."""
    episodes = []
    for seed in seeds:
        episodes.append(run_episode(env, agent, int(seed), callback))
        if bar is not None:
            bar.update(1)
    return episodes


def strip_traces(episodes: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The episodes' summaries without their per-step traces (for JSON)."""
    return [{k: v for k, v in e.items() if k != "trace"} for e in episodes]
