"""Time the QP agent's act() on one recorded episode with each QP backend.

Records one closed-loop episode with the fast backend (DAQP on the compiled problems'
matrices), then replays its observations through fresh agents that solve both QPs
with DAQP, with Clarabel through ``prob.solve`` and with CVXOPT through
``prob.solve``, and reports the median and 95th percentile of act() and of each QP,
with ratios to the fast path. Beside act() it prints the floor, the two QP solves alone
(estimation + control, per step), and act() live, timed during the recorded closed-loop
episode itself (the replays run on warm caches; the live figure is what a rollout sees).
Examples::

    python scripts/bench_agent.py
    python scripts/bench_agent.py --task heavy --repeats 3 --json outputs/bench_agent.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp.agent import QPAgent

BACKENDS = ("daqp", "clarabel", "cvxopt")


def record_episode(task: str, seed: int) -> tuple[gym.Env, list[np.ndarray], float, dict[str, float]]:
    """One closed-loop episode with the fast backend: the observations, the final angle, act() live (ms)."""
    env = gym.make("suction_gym/BlockTilt-v0", task=task)
    agent = QPAgent(backend="daqp", calibration={"progress": True})
    obs, _ = env.reset(seed=seed)
    agent.reset(env)
    observations = [obs]
    act, floor = [], []
    terminated = truncated = False
    info: dict = {}
    while not (terminated or truncated):
        action = agent.act(obs)
        act.append(agent.info["act_time"])
        floor.append(agent.info["estimator_solve_time"] + agent.info["controller_solve_time"])
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
    live = {"act_median_ms": float(np.median(act) * 1e3), "floor_median_ms": float(np.median(floor) * 1e3)}
    return env, observations[:-1], float(np.rad2deg(info["object_angle"])), live


def time_backend(env: gym.Env, observations: list[np.ndarray], backend: str, repeats: int) -> dict[str, float]:
    """Replay the observations through an agent on ``backend``; timing statistics in ms."""
    agent = QPAgent(backend=backend, fallback=None, calibration={"progress": False})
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
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2, help="replays per backend")
    parser.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=["daqp", "clarabel", "cvxopt", "osqp"])
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    env, observations, final, live = record_episode(args.task, args.seed)
    print(f"recorded {len(observations)} steps on {args.task!r} (final angle {final:.2f} deg); live on daqp: "
          f"act() median {1e3 * live['act_median_ms']:.0f} us, floor (the two solves) "
          f"{1e3 * live['floor_median_ms']:.0f} us, act/floor {live['act_median_ms'] / live['floor_median_ms']:.1f}x "
          f"(goal: act() <= 150 us live)")
    results = {backend: time_backend(env, observations, backend, args.repeats) for backend in args.backends}
    base = results[args.backends[0]]["act_median_ms"]
    header = (f"{'backend':10s} {'act median':>11s} {'act p95':>9s} {'ratio':>7s} {'est. QP':>9s} "
              f"{'ctrl QP':>9s} {'floor':>9s} {'act/floor':>9s} {'failed':>6s}")
    print(header)
    for backend, r in results.items():
        r["ratio_to_first"] = r["act_median_ms"] / base
        print(f"{backend:10s} {r['act_median_ms']:9.3f}ms {r['act_p95_ms']:7.3f}ms {r['ratio_to_first']:6.1f}x "
              f"{r['estimation_qp_median_ms']:7.3f}ms {r['control_qp_median_ms']:7.3f}ms "
              f"{r['floor_median_ms']:7.3f}ms {r['act_median_ms'] / r['floor_median_ms']:8.1f}x {r['failed_qps']:6d}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"task": args.task, "steps": len(observations), "final_angle_deg": final,
                                         "live": live, "results": results}, indent=2))
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
