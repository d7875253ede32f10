"""Environment speed beside raw physics, measured in the same run.

Prints env steps per second and the ratio of one ``env.step`` to the ``frame_skip``
raw ``mj_step`` calls it contains (the same model and data, stepped by
``mj_step(m, d, nstep=frame_skip)``). The goal: the environment adds at most 30 %.

    python scripts/bench_env.py [--steps 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import gymnasium as gym
import mujoco
import numpy as np

import suction_gym  # noqa: F401
from suction_gym.tasks import load_task_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--task", default="light")
    parser.add_argument("--interpolate-every", type=int, default=None,
                        help="physics steps between wrist set-points (default: the preset's)")
    parser.add_argument("--seal-check-every", type=int, default=None,
                        help="physics steps between seal checks (default: the preset's)")
    args = parser.parse_args()

    config = load_task_config(args.task)
    control = config.control
    if args.interpolate_every:
        control = dataclasses.replace(control, interpolate_every=args.interpolate_every)
    if args.seal_check_every:
        control = dataclasses.replace(control, seal_check_every=args.seal_check_every)
    env = gym.make("suction_gym/BlockTilt-v0", task=dataclasses.replace(config, control=control))
    u = env.unwrapped
    model, data = u.model, u.data
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, size=(args.steps, 6))
    env_times, raw_times = [], []
    for _ in range(args.repeats):  # interleaved: both see the same machine load
        env.reset(seed=0)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = u.step(action)
            if terminated or truncated:
                u.reset(seed=0)
        env_times.append((time.perf_counter() - start) / args.steps)
        env.reset(seed=0)
        start = time.perf_counter()
        for _ in range(args.steps):
            mujoco.mj_step(model, data, nstep=u.frame_skip)
        raw_times.append((time.perf_counter() - start) / args.steps)
    env_step = float(np.median(env_times))
    raw = float(np.median(raw_times))
    print(f"task {args.task}: frame_skip {u.frame_skip}, timestep {model.opt.timestep * 1e3:.1f} ms, "
          f"wrist set-point every {control.interpolate_every}, seal check every {control.seal_check_every} steps")
    print(f"env.step            {env_step * 1e6:8.1f} us   {1.0 / env_step:8.0f} steps/s")
    print(f"{u.frame_skip} x raw mj_step   {raw * 1e6:8.1f} us   {1.0 / raw:8.0f} steps/s "
          f"({u.frame_skip / raw:.0f} physics steps/s)")
    print(f"ratio env/raw       {env_step / raw:8.3f}   (goal <= 1.30)")


if __name__ == "__main__":
    main()
