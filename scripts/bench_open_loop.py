"""Time the open-loop baseline's offline planner (Sec. 7.4: about a minute in MATLAB, here <= 2 s).

Builds the planner for a task once (the cup model loaded from the cached calibration),
then plans ``--repeats`` times and reports the convex program's time (build,
canonicalise, solve), the cup model's queries and poses, and the whole; the
program's size and its constraint residuals. Examples::

    python scripts/bench_open_loop.py
    python scripts/bench_open_loop.py --task heavy --repeats 5 --json outputs/bench_open_loop.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)
from agents.baselines.open_loop import OpenLoopAgent, OpenLoopPlanner

#: The paper's figure: the open-loop optimisation took about a minute in MATLAB.
PAPER_SECONDS = 60.0
#: The budget of the issue: one convex program over the horizon in at most 2 s.
BUDGET_SECONDS = 2.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="light")
    parser.add_argument("--target-angle", type=float, default=60.0, help="deg")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", default=None, help="also write the timings here")
    args = parser.parse_args(argv)

    env = gym.make("suction_gym/BlockTilt-v0", task=args.task, target_angle_deg=args.target_angle)
    env.reset(seed=0)
    agent = OpenLoopAgent()
    start = time.perf_counter()
    agent.reset(env)  # loads the cup model (cached calibration) and plans once
    first = time.perf_counter() - start
    task = env.unwrapped.task
    planner = OpenLoopPlanner(task, agent.model, agent.config, agent.wrench_range)
    solve, model, total = [], [], []
    plan = agent.plan
    for _ in range(args.repeats):
        start = time.perf_counter()
        plan = planner.plan()
        total.append(time.perf_counter() - start)
        solve.append(plan.solve_time)
        model.append(plan.model_time)
    env.close()
    n = len(plan.angles)
    result = {
        "task": args.task,
        "steps": n,
        "variables": 13 * n,
        "status": plan.status,
        "residuals": plan.residuals,
        "first_reset_s": first,
        "program_s_median": float(np.median(solve)),
        "model_s_median": float(np.median(model)),
        "planning_s_median": float(np.median(total)),
        "planning_s_max": float(np.max(total)),
        "budget_s": BUDGET_SECONDS,
        "paper_s": PAPER_SECONDS,
    }
    print(f"open-loop planner, {args.task} block, {n} steps ({13 * n} variables), status {plan.status}")
    print(f"  convex program (build + canonicalise + solve): {1e3 * result['program_s_median']:.1f} ms median")
    print(f"  cup model queries and wrist poses:             {1e3 * result['model_s_median']:.1f} ms median")
    print(f"  whole plan: {1e3 * result['planning_s_median']:.1f} ms median, {1e3 * result['planning_s_max']:.1f} ms "
          f"max over {args.repeats} (budget {BUDGET_SECONDS:.0f} s; the paper: about {PAPER_SECONDS:.0f} s in MATLAB)")
    print(f"  first reset (cup model + plan): {first:.2f} s")
    print(f"  residuals: force balance {plan.residuals['force_balance']:.1e}, limits {plan.residuals['limits']:.1e}, "
          f"smallest margin {plan.residuals['min_margin']:.2f} N")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0 if result["planning_s_max"] <= BUDGET_SECONDS else 1


if __name__ == "__main__":
    raise SystemExit(main())
