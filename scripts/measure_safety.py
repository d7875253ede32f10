"""How fast the real env's safety reacts, measured against the loopback twin (for docs/safety.md).

Each hazard is injected through the twin's faults while the env is idle between steps
(the agent thinking) or inside a step, and the time from the injection to the robot
holding is taken: the EGM worker latching its fault (it freezes the set-point in the
same cycle) or the step returning with the fault. Loopback only; the twin runs in its
own process (``TwinProcess``), and a loaded machine still shows in the tail. Example::

    python scripts/measure_safety.py --trials 10
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the envs)
from suction_gym.hardware import REAL_ENV_ID
from suction_gym.hardware.real.env import HardwareError
from suction_gym.hardware.twin import TwinProcess, loopback_rig_config

# the tests' watchdogs: 150 ms for each stream
RIG = {"safety": {"egm_timeout": 0.15, "ft_timeout": 0.15},
       "episode": {"approach_speed": 0.05, "settle_time": 0.1, "sigint_handler": False}}


def _until_fault(env: Any, name: str, timeout: float = 2.0) -> float:
    """Seconds until the EGM worker reports fault ``name`` (polled every 0.5 ms); inf on timeout."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if env.egm.status().fault == name:
            return time.monotonic() - start
        time.sleep(0.0005)
    return float("inf")


def _between_steps(twin: TwinProcess, env: gym.Env, faults: dict[str, Any], name: str) -> float:
    env.reset(seed=0)
    env.step(np.zeros(6))
    twin.faults.update(**faults)
    try:
        return _until_fault(env.unwrapped, name)
    finally:
        twin.reset_faults()


def _in_step(twin: TwinProcess, env: gym.Env, faults: dict[str, Any], prefix: str) -> float:
    env.reset(seed=0)
    env.step(np.zeros(6))
    twin.faults.update(**faults)
    start = time.monotonic()
    try:
        for _ in range(20):
            _, _, terminated, _, info = env.step(np.zeros(6))
            if terminated:
                return time.monotonic() - start if str(info["fault"]).startswith(prefix) else float("nan")
        return float("inf")
    finally:
        twin.reset_faults()


def _silent_main_thread(trials: int) -> list[float]:
    """A motion still under way (slow per-cycle limit) and the main thread silent: time from the step's return."""
    rig = loopback_rig_config("twin", {**RIG, "safety": {**RIG["safety"], "max_cycle_translation": 0.00002}})
    out = []
    with TwinProcess(rig) as twin:
        env = gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides())
        try:
            for _ in range(trials):
                env.reset(seed=0)
                env.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
                out.append(_until_fault(env.unwrapped, "command_timeout"))
        finally:
            env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=5)
    args = parser.parse_args(argv)
    cases: list[tuple[str, Callable[[TwinProcess, gym.Env], float]]] = [
        ("wrench beyond the hold level, between steps",
         lambda t, e: _between_steps(t, e, {"wrench_offset": (0.0, 0.0, -30.0, 0.0, 0.0, 0.0)}, "wrench_hold")),
        ("F/T stream silent, between steps", lambda t, e: _between_steps(t, e, {"rdt_silence": True}, "ft_timeout")),
        ("one F/T record with an error bit, between steps",
         lambda t, e: _between_steps(t, e, {"rdt_status_once": 1 << 3}, "ft_status")),
        ("EGM stream silent, inside a step", lambda t, e: _in_step(t, e, {"egm_silence": True}, "egm_timeout")),
    ]
    rows = []
    with TwinProcess(loopback_rig_config("twin", RIG)) as twin:
        env = gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides())
        try:
            for name, case in cases:
                times = []
                for _ in range(args.trials):
                    try:
                        times.append(case(twin, env))
                    except HardwareError as error:  # a reset that failed (a loaded machine): a new env
                        print(f"# {name}: {error}"[:200])
                        env.close()
                        twin.reset_faults()
                        env = gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides())
                rows.append((name, times or [float("nan")]))
        finally:
            env.close()
    rows.append(("main thread silent, a motion under way", _silent_main_thread(args.trials)))
    print("| hazard | trials | median ms | max ms |")
    print("|---|---|---|---|")
    for name, times in rows:
        ms = [1e3 * t for t in times]
        print(f"| {name} | {len(ms)} | {statistics.median(ms):.1f} | {max(ms):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
