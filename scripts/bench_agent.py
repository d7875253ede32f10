"""Time the QP agent's act() on one recorded episode with each QP backend.

Records one closed-loop episode with the fast backend (DAQP on the compiled problems'
matrices), then replays its observations through fresh agents that solve both QPs
with DAQP, with Clarabel through ``prob.solve`` and with CVXOPT through
``prob.solve``, and reports the median and 95th percentile of act() and of each QP,
with ratios to the fast path. Examples::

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


def record_episode(task: str, seed: int) -> tuple[gym.Env, list[np.ndarray], float]:
    """One closed-loop episode with the fast backend: the observations and the final angle."""
    env = gym.make("suction_gym/BlockTilt-v0", task=task)
    agent = QPAgent(backend="daqp", calibration={"progress": True})
    obs, _ = env.reset(seed=seed)
    agent.reset(env)
    observations = [obs]
    terminated = truncated = False
    info: dict = {}
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        observations.append(obs)
    return env, observations[:-1], float(np.rad2deg(info["object_angle"]))


def time_backend(env: gym.Env, observations: list[np.ndarray], backend: str, repeats: int) -> dict[str, float]:
    """Replay the observations through an agent on ``backend``; timing statistics in ms."""
    agent = QPAgent(backend=backend, fallback=None, calibration={"progress": False})
    act, estimation, control, failures = [], [], [], 0
    for _ in range(repeats):
        env.reset(seed=0)
        agent.reset(env)
        for obs in observations:
            agent.act(obs)
            act.append(agent.info["act_time"])
            estimation.append(agent.info["estimator_solve_time"])
            control.append(agent.info["controller_solve_time"])
        failures += agent.failures
    ms = 1e3
    return {
        "act_median_ms": float(np.median(act) * ms),
        "act_p95_ms": float(np.percentile(act, 95) * ms),
        "estimation_qp_median_ms": float(np.median(estimation) * ms),
        "control_qp_median_ms": float(np.median(control) * ms),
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
    env, observations, final = record_episode(args.task, args.seed)
    print(f"recorded {len(observations)} steps on {args.task!r} (final angle {final:.2f} deg)")
    results = {backend: time_backend(env, observations, backend, args.repeats) for backend in args.backends}
    base = results[args.backends[0]]["act_median_ms"]
    header = (f"{'backend':10s} {'act median':>11s} {'act p95':>9s} {'ratio':>7s} {'est. QP':>9s} "
              f"{'ctrl QP':>9s} {'failed':>6s}")
    print(header)
    for backend, r in results.items():
        r["ratio_to_first"] = r["act_median_ms"] / base
        print(f"{backend:10s} {r['act_median_ms']:9.3f}ms {r['act_p95_ms']:7.3f}ms {r['ratio_to_first']:6.1f}x "
              f"{r['estimation_qp_median_ms']:7.3f}ms {r['control_qp_median_ms']:7.3f}ms {r['failed_qps']:6d}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"task": args.task, "steps": len(observations), "final_angle_deg": final,
                                         "results": results}, indent=2))
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
