"""Soak test: many random-action steps, watching for NaN and MuJoCo warnings.

    python scripts/soak_env.py [--steps 100000] [--seed 0]

Episodes reset on termination or truncation; prints the number of steps, episodes,
non-finite observations and MuJoCo warnings (``data.warning`` counters).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import mujoco
import numpy as np
from tqdm import tqdm

import suction_gym  # noqa: F401


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--task", default="light")
    args = parser.parse_args()
    env = gym.make("suction_gym/BlockTilt-v0", task=args.task,
                   randomize={"table_z_offset": [-0.002, 0.002], "mass_scale": [0.5, 2.0],
                              "friction": [0.5, 1.0], "cup_stiffness_scale": [0.5, 1.5],
                              "pad_thickness": [0.0, 0.008]})
    env.action_space.seed(args.seed)
    u = env.unwrapped
    obs, _ = env.reset(seed=args.seed)
    episodes, non_finite = 1, 0
    names = [n for n in mujoco.mjtWarning.__members__ if n != "mjNWARNING"]
    warnings = np.zeros(len(names), dtype=np.int64)
    failures: dict[str, int] = {}
    for _ in tqdm(range(args.steps), desc="soak", unit="step", mininterval=1.0):
        obs, _, terminated, truncated, info = u.step(env.action_space.sample())
        non_finite += int(not np.all(np.isfinite(obs)))
        if terminated or truncated:
            warnings += np.array([w.number for w in u.data.warning])
            if info["failure"]:
                failures[info["failure"]] = failures.get(info["failure"], 0) + 1
            obs, _ = u.reset()
            episodes += 1
    warnings += np.array([w.number for w in u.data.warning])
    print(f"steps {args.steps}, episodes {episodes}, non-finite observations {non_finite}")
    print("MuJoCo warnings:", {n: int(c) for n, c in zip(names, warnings, strict=True) if c} or "none")
    print("episode failures:", failures)


if __name__ == "__main__":
    main()
