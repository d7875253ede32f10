"""Time the QP agent's act(): the floor (its two QP solves), today's numpy path and the compiled step, side by side.

In one process, on one task and agent preset:

1. **live**: closed-loop episodes, alternating an agent on the numpy path (``kernels: numpy``,
   the implementation before the compiled step, kept as the reference) and one on the
   compiled step (``kernels: compiled``, :mod:`agents.qp.fused_step`); act() is timed inside
   the rollout, between physics steps, as a rollout sees it;
2. **replayed**: the first episode's observations replayed through both agents, interleaved
   (warm caches);
3. the **floor**: the step's two DAQP solves alone (estimation + control, ``daqp.solve`` on
   the data act() just solved), re-solved right after each act().

Times are the calling thread's CPU time (``time.thread_time_ns``): the machine is shared, and
ratios taken in the same run hold better than times. It prints the medians, their ratios
(new / today, each / floor), the largest difference between the two paths' planned
velocities, and the load average. Then, as before, the replay through every QP backend
(DAQP on the compiled problems, Clarabel and CVXOPT through ``prob.solve``; wall times of
``info``). Examples::

    nice -n 15 python scripts/bench_agent.py
    nice -n 15 python scripts/bench_agent.py --preset qp_robust --task heavy --episodes 3 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import daqp
import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp import step_kernels
from agents.qp.agent import QPAgent

BACKENDS = ("daqp", "clarabel", "cvxopt")
PATHS = ("numpy", "compiled")
QUIET = {"progress": False}


def floor_ns(agent: QPAgent) -> int:
    """CPU time of the step's two DAQP solves alone, on the data act() just solved."""
    total = 0
    for qp in (agent.estimator.qp, agent.controller.qp):
        problem = qp.daqp_problem()
        begin = time.thread_time_ns()
        daqp.solve(*problem)
        total += time.thread_time_ns() - begin
    return total


def timed_act(agent: QPAgent, obs: np.ndarray, out: dict[str, list]) -> np.ndarray:
    begin = time.thread_time_ns()
    action = agent.act(obs)
    out["act"].append(time.thread_time_ns() - begin)
    out["floor"].append(floor_ns(agent))
    v = agent.info["planned_velocity"]
    out["velocity"].append(np.full(12, np.nan) if v is None else v)
    return action


def live_and_replayed(preset: str, task: str, seed: int, episodes: int, repeats: int) -> dict:
    """act() and floor CPU times (ns) per path, live and replayed; the episode's observations and outcome."""
    env = gym.make("suction_gym/BlockTilt-v0", task=task)
    agents = {path: QPAgent(preset, calibration=QUIET, kernels=path) for path in PATHS}
    live = {path: {"act": [], "floor": [], "velocity": []} for path in PATHS}
    observations: list[np.ndarray] = []
    final = float("nan")
    for episode in range(episodes):
        for path, agent in agents.items():
            obs, _ = env.reset(seed=seed)
            agent.reset(env)
            terminated = truncated = False
            info: dict = {}
            while not (terminated or truncated):
                if episode == 0 and path == PATHS[0]:
                    observations.append(obs)
                obs, _, terminated, truncated, info = env.step(timed_act(agent, obs, live[path]))
            final = float(np.rad2deg(info["object_angle"]))
    replayed = {path: {"act": [], "floor": [], "velocity": []} for path in PATHS}
    for _ in range(repeats):
        for path, agent in agents.items():
            env.reset(seed=seed)
            agent.reset(env)
            for obs in observations:
                timed_act(agent, obs, replayed[path])
    env.close()
    return {"live": live, "replayed": replayed, "observations": observations, "final_angle_deg": final}


def summary(runs: dict[str, dict[str, list]]) -> dict[str, float]:
    """Medians (µs) and ratios of one mode (live or replayed)."""
    us = {path: float(np.median(runs[path]["act"]) / 1e3) for path in PATHS}
    floor = float(np.median(runs[PATHS[1]]["floor"] + runs[PATHS[0]]["floor"]) / 1e3)
    gap = float(np.nanmax(np.abs(np.array(runs["compiled"]["velocity"]) - np.array(runs["numpy"]["velocity"]))))
    return {"floor_us": floor, "numpy_us": us["numpy"], "compiled_us": us["compiled"],
            "compiled_over_numpy": us["compiled"] / us["numpy"], "numpy_over_floor": us["numpy"] / floor,
            "compiled_over_floor": us["compiled"] / floor, "steps": len(runs["numpy"]["act"]),
            "largest_velocity_gap": gap}


def time_backend(env: gym.Env, observations: list[np.ndarray], preset: str, backend: str,
                 repeats: int) -> dict[str, float]:
    """Replay the observations through an agent on ``backend``; timing statistics (wall, ms) from ``info``."""
    agent = QPAgent(preset, backend=backend, fallback=None, calibration=QUIET)
    act, estimation, control, floor, failures = [], [], [], [], 0
    for _ in range(repeats):
        env.reset(seed=0)
        agent.reset(env)
        for obs in observations:
            agent.act(obs)
            act.append(agent.info["act_time"])
            estimation.append(agent.info["estimator_solve_time"])
            control.append(agent.info["controller_solve_time"])
            floor.append(estimation[-1] + control[-1])  # the two solves of this step
        failures += agent.failures
    ms = 1e3
    return {
        "act_median_ms": float(np.median(act) * ms),
        "act_p95_ms": float(np.percentile(act, 95) * ms),
        "estimation_qp_median_ms": float(np.median(estimation) * ms),
        "control_qp_median_ms": float(np.median(control) * ms),
        "floor_median_ms": float(np.median(floor) * ms),
        "steps": len(act),
        "failed_qps": failures,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="light")
    parser.add_argument("--preset", default="qp", help="agent preset (qp, qp_robust...)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=3, help="live episodes per path")
    parser.add_argument("--repeats", type=int, default=3, help="replays per path (and per backend)")
    parser.add_argument("--backends", nargs="*", default=list(BACKENDS), choices=["daqp", "clarabel", "cvxopt", "osqp"],
                        help="backends to replay through afterwards (none: skip)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if not step_kernels.COMPILED:
        raise SystemExit("numba is not installed: there is no compiled step to time (pip install numba)")
    load_before = os.getloadavg()
    runs = live_and_replayed(args.preset, args.task, args.seed, args.episodes, args.repeats)
    load_after = os.getloadavg()
    observations = runs["observations"]
    print(f"{args.preset} on {args.task!r}: {len(observations)} steps (final angle {runs['final_angle_deg']:.2f} deg), "
          f"{args.episodes} live episodes and {args.repeats} replays per path; CPU time per call; load average "
          f"{load_before[0]:.1f} before, {load_after[0]:.1f} after (2 cores)")
    results = {mode: summary(runs[mode]) for mode in ("live", "replayed")}
    print(f"{'':34s} {'live':>9s} {'replayed':>9s}")
    rows = [("floor: the two DAQP solves", "floor_us", "{:7.0f}us"),
            ("act(), numpy path (today's)", "numpy_us", "{:7.0f}us"),
            ("act(), compiled step (new)", "compiled_us", "{:7.0f}us"),
            ("new / today", "compiled_over_numpy", "{:8.2f}x"),
            ("today / floor", "numpy_over_floor", "{:8.1f}x"),
            ("new / floor", "compiled_over_floor", "{:8.1f}x")]
    for label, key, fmt in rows:
        print(f"{label:34s} {fmt.format(results['live'][key])} {fmt.format(results['replayed'][key])}")
    gap = max(results["live"]["largest_velocity_gap"], results["replayed"]["largest_velocity_gap"])
    print(f"largest difference between the two paths' planned velocities: {gap:.1e} (goal: act() <= 150 us live)")

    backends = {}
    if args.backends:
        env = gym.make("suction_gym/BlockTilt-v0", task=args.task)
        backends = {b: time_backend(env, observations, args.preset, b, args.repeats) for b in args.backends}
        env.close()
        base = backends[args.backends[0]]["act_median_ms"]
        print(f"\nevery backend, replayed (wall time from info; DAQP on the default path):\n"
              f"{'backend':10s} {'act median':>11s} {'act p95':>9s} {'ratio':>7s} {'est. QP':>9s} "
              f"{'ctrl QP':>9s} {'floor':>9s} {'act/floor':>9s} {'failed':>6s}")
        for backend, r in backends.items():
            r["ratio_to_first"] = r["act_median_ms"] / base
            print(f"{backend:10s} {r['act_median_ms']:9.3f}ms {r['act_p95_ms']:7.3f}ms {r['ratio_to_first']:6.1f}x "
                  f"{r['estimation_qp_median_ms']:7.3f}ms {r['control_qp_median_ms']:7.3f}ms "
                  f"{r['floor_median_ms']:7.3f}ms {r['act_median_ms'] / r['floor_median_ms']:8.1f}x "
                  f"{r['failed_qps']:6d}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"task": args.task, "preset": args.preset, "steps": len(observations),
                                         "final_angle_deg": runs["final_angle_deg"], "load_average": [
                                             load_before[0], load_after[0]], "paths": results,
                                         "backends": backends}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
