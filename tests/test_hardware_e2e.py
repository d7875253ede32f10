"""End to end: an agent tilts the light block through the whole hardware stack against the twin.

Every layer is the real one: the agent's actions go through the real env, its EGM worker
(protobuf over UDP, 4 ms cycle), RWS over HTTP with Digest auth (motors, RAPID, vacuum),
the Net F/T client (RDT over UDP, counts from ``/netftapi2.xml``) and the wrench pipeline
(sensor frame rotated 45 deg, box offset removed by a host bias above the block, tool
weight compensated), to the twin's MuJoCo scene and back.
"""

from __future__ import annotations

import gc
import math

import gymnasium as gym
import numpy as np
import pytest

from agents.scripted import ScriptedTiltAgent
from suction_gym.hardware import REAL_ENV_ID
from suction_gym.hardware.twin import TwinProcess, loopback_rig_config

# Real-time loopback runs against the twin: deselected by default (pyproject, docs/safety.md).
pytestmark = [pytest.mark.realtime, pytest.mark.usefixtures("realtime_scheduling")]

RIG = {"safety": {"egm_timeout": 0.15, "ft_timeout": 0.15}, "episode": {"sigint_handler": False}}


@pytest.fixture()
def twin():
    gc.collect()
    gc.freeze()  # keep the env's collector pauses short
    twin = TwinProcess(loopback_rig_config("twin", RIG)).start()
    yield twin
    twin.stop()
    gc.unfreeze()


def _run(env: gym.Env, agent, twin: TwinProcess) -> tuple[dict, list[float]]:
    if hasattr(agent, "prepare"):
        agent.prepare(env)  # an empty numba cache compiles here, before the streams run (else: ft_timeout)
    obs, info = env.reset(seed=0)
    agent.reset(env)
    errors = []
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(agent.act(obs))
        assert np.isfinite(reward)
        errors.append(float(np.abs(obs[7:10] - twin.true_wrench()[:3]).max()))
        done = terminated or truncated
    return info, errors


def test_scripted_agent_tilts_the_light_block_through_the_hardware_stack(twin: TwinProcess) -> None:
    env = gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides())
    try:
        info, errors = _run(env, ScriptedTiltAgent(), twin)
    finally:
        env.close()
    angle = math.degrees(twin.object_angle())
    assert info["fault"] is None and info["step"] == env.unwrapped.max_episode_steps
    assert angle > 50.0, f"the block reached only {angle:.1f} deg"
    assert twin.sealed or not twin.vacuum_on  # vacuum released on close
    # the observed force is the simulated one where the wrist stands still (the reference's hold steps)
    assert np.median(errors[-10:]) < 0.05, errors[-10:]
    assert info["egm"]["malformed"] == 0 and info["netft"]["malformed"] == 0
    stats = twin.stats()
    assert stats["egm_replies"] >= 0.99 * stats["egm_sent"]


@pytest.mark.slow
def test_qp_agent_tilts_the_light_block_through_the_hardware_stack(twin: TwinProcess) -> None:
    qp = pytest.importorskip("agents.qp.agent")
    agent = qp.QPAgent()
    env = gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides(),
                   angle_estimator=lambda obs: agent.info.get("estimated_angle"))
    try:
        info, _ = _run(env, agent, twin)
    finally:
        env.close()
    assert info["fault"] is None
    assert math.degrees(twin.object_angle()) > 50.0
    assert not math.isnan(info["object_angle"])
    latency = twin.stats()["latency_p99_ms"]
    assert latency < 4.0  # within the cycle even with the twin in this process
