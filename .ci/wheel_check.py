"""The installed wheel works on its own: run from outside the source tree, in a venv holding the wheel.

Checks that ``suction_gym`` and ``agents`` are imported from the venv (not from a checkout),
that the presets are found as package data, that ``gym.make`` builds the default task and that
the default QP agent (its preset found inside ``agents``) runs one episode to its end.
Exits non-zero with the reason otherwise.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import gymnasium as gym
import numpy as np

import agents
import suction_gym
from agents.qp.agent import QPAgent
from agents.qp.config import available_agent_presets
from suction_gym.hardware.config import available_rigs, load_rig_config
from suction_gym.tasks import available_tasks


def main() -> int:
    """Run the checks; print one line per check."""
    source_tree = Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else None
    own_site = Path(sysconfig.get_paths()["purelib"]).resolve()
    for module in (suction_gym, agents):
        where = Path(module.__file__).resolve()
        if source_tree is not None and source_tree in where.parents:
            print(f"FAIL: {module.__name__} imported from the source tree ({where})")
            return 1
        if own_site not in where.parents:
            print(f"FAIL: {module.__name__} not imported from this venv's site-packages {own_site} ({where})")
            return 1
        print(f"ok: {module.__name__} from {where.parent}")
    print(f"ok: task presets {available_tasks()}, agent presets {available_agent_presets()}, rigs {available_rigs()}")
    if "light" not in available_tasks() or "qp" not in available_agent_presets() or "twin" not in available_rigs():
        print("FAIL: a shipped preset is missing from the installed package")
        return 1
    load_rig_config("twin")

    env = gym.make("suction_gym/BlockTilt-v0")
    agent = QPAgent()
    obs, info = env.reset(seed=0)
    agent.reset(env)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        steps += 1
    env.close()
    angle = float(np.rad2deg(info["object_angle"]))
    print(f"ok: gym.make('suction_gym/BlockTilt-v0') task {env.unwrapped.task.name!r}; one QP-agent episode: "
          f"{steps} steps, final angle {angle:.1f} deg, success {info['is_success']}, failure {info['failure']!r}")
    if not info["is_success"]:
        print("FAIL: the default QP agent did not tilt the default task's block")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
