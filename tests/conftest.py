"""Test-wide set-up: headless rendering through EGL unless the caller chose a backend."""

from __future__ import annotations

import gc
import os
from collections.abc import Callable
from typing import Any

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def first_actions() -> Callable[..., Any]:
    """``first_actions(agent, env, n)``: the agent's first ``n`` actions from ``env.reset(seed=0)`` (n x 6).

    Compares two agents action for action on the same start.
    """
    import numpy as np

    def run(agent: Any, env: Any, n: int = 5) -> Any:
        obs, _ = env.reset(seed=0)
        agent.reset(env)
        actions = []
        for _ in range(n):
            action = agent.act(obs)
            actions.append(action)
            obs, *_ = env.step(action)
        return np.array(actions)

    return run


@pytest.fixture(scope="session")
def light_episode() -> Callable[..., Any]:
    """``light_episode(agent, seed, randomize=None)``: one whole light-block episode of ``agent``.

    Returns its actions, the block's tilt after each step and the last ``info``: what the residual
    tests compare a residual agent's episode with its base agent's by.
    """
    import gymnasium as gym
    import numpy as np

    def run(agent: Any, seed: int, randomize: Any = None) -> tuple[list[Any], list[float], dict[str, Any]]:
        env = gym.make("suction_gym/BlockTilt-v0", task="light", randomize=randomize)
        obs, _ = env.reset(seed=seed)
        agent.reset(env)
        actions, angles, done, info = [], [], False, {}
        while not done:
            action = agent.act(obs)
            obs, _, terminated, truncated, info = env.step(action)
            actions.append(np.asarray(action))
            angles.append(info["object_angle"])
            done = terminated or truncated
        env.close()
        return actions, angles, info

    return run


@pytest.fixture(scope="module")
def realtime_scheduling():
    """Run this test process at SCHED_FIFO 5 for a module, as a rig's control PC runs the env.

    The real-time twin tests time an env against devices on the same machine; a shared,
    loaded machine would otherwise stall the env's F/T receiver thread and fail them for
    the machine's sake. Where the OS refuses, the module runs at normal scheduling.
    """
    import os

    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        # threads started from here inherit it (the env's F/T receiver); child processes start at normal
        # scheduling and ask for their own (suction_gym.hardware.drivers.netutil.starting_child)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
    except (AttributeError, OSError):
        yield "normal"
        return
    try:
        yield "SCHED_FIFO 5"
    finally:
        os.sched_setscheduler(0, before[0], before[1])


@pytest.fixture(scope="module")
def frozen_collector():
    """Objects made so far frozen out of the garbage collector for a module: shorter collector pauses in real time."""
    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()


@pytest.fixture(scope="session")
def make_real_env() -> Callable[..., Any]:
    """``make_real_env(twin, **kwargs)``: the real env pointed at a (possibly ephemeral-port) twin."""
    import gymnasium as gym

    from suction_gym.hardware import REAL_ENV_ID

    def make(twin: Any, **kwargs: Any) -> Any:
        return gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides(), **kwargs)

    return make


@pytest.fixture(scope="module")
def twin(request: pytest.FixtureRequest):
    """A twin (its own process) shared by a real-time module, built from the module's ``SHARED_TWIN_RIG`` overrides."""
    from suction_gym.hardware.twin import TwinProcess, loopback_rig_config

    twin = TwinProcess(loopback_rig_config("twin", request.module.SHARED_TWIN_RIG)).start()
    yield twin
    twin.stop()


@pytest.fixture(scope="module")
def env(make_real_env: Callable[..., Any], twin: Any):
    """The real env on the module's shared twin."""
    env = make_real_env(twin)
    yield env
    env.close()


@pytest.fixture()
def fresh(twin: Any, env: Any):
    """The module's env reset, every twin fault off before and after."""
    twin.reset_faults()
    twin.set_motors(True)
    env.reset(seed=0)
    yield env
    twin.reset_faults()
    twin.set_motors(True)
