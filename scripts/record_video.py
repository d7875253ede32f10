"""Record one episode of an agent as a video (headless: set MUJOCO_GL=egl).

    MUJOCO_GL=egl python scripts/record_video.py --agent scripted --out outputs/tilt.mp4
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import imageio.v2 as imageio
from tqdm import tqdm

import suction_gym  # noqa: F401
from agents.registry import AGENTS, make_agent
from suction_gym.cli import parse_sets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agent", default="scripted", choices=sorted(AGENTS))
    parser.add_argument("--model", default=None)
    parser.add_argument("--task", default="light")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/tilt.mp4")
    parser.add_argument("--frame", default=None, help="also save the last frame as a PNG here")
    args = parser.parse_args()
    env = gym.make("suction_gym/BlockTilt-v0", task=args.task, perturbation=parse_sets(args.set),
                   render_mode="rgb_array")
    agent = make_agent(args.agent, args.model)
    obs, _ = env.reset(seed=args.seed)
    agent.reset(env)
    frames = [env.render()]
    done = False
    with tqdm(total=env.unwrapped.max_episode_steps, desc="recording", unit="step") as bar:
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act(obs))
            frames.append(env.render())
            done = terminated or truncated
            bar.update()
    env.close()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fps = env.unwrapped.metadata["render_fps"]
    imageio.mimsave(out, frames, fps=fps)
    if args.frame:
        imageio.imwrite(args.frame, frames[-1])
    print(f"wrote {out} ({len(frames)} frames at {fps} fps); final angle "
          f"{info['object_angle'] * 57.29578:.1f} deg, failure {info['failure']}")


if __name__ == "__main__":
    main()
