"""Evaluate an agent on the block-tilt task and write the results.

The README's main job. Examples::

    python scripts/evaluate.py                                # default agent on the light block
    python scripts/evaluate.py --agent scripted --task heavy --episodes 5
    python scripts/evaluate.py --set table_z_offset=0.002 --set friction=0.7 --json out.json

Writes ``results.json`` and ``results.md`` into ``--out`` (default ``outputs/evaluate``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import suction_gym  # noqa: E402, F401  (registers the environments)
from agents.registry import AGENTS, make_agent  # noqa: E402

DEFAULT_AGENT = "scripted"


def parse_sets(pairs: list[str]) -> dict[str, Any]:
    """``key=value`` pairs (values in YAML syntax) into a perturbation mapping."""
    values: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"--set expects key=value, got {pair!r}")
        key, raw = pair.split("=", 1)
        values[key.strip()] = yaml.safe_load(raw)
    return values


def run_episode(env: gym.Env, agent: Any, seed: int) -> dict[str, Any]:
    """One episode; returns its summary and per-step trace."""
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    trace: dict[str, list[Any]] = {"angle": [], "reference": [], "seal_wrench": [], "act_time": [],
                                   "edge_normal_forces": [], "seal_margin": [], "edge_slip": []}
    total_reward = 0.0
    terminated = truncated = False
    while not (terminated or truncated):
        start = time.perf_counter()
        action = agent.act(obs)
        trace["act_time"].append(time.perf_counter() - start)
        obs, reward, terminated, truncated, info = env.step(action)
        total_reward += reward
        trace["angle"].append(info["object_angle"])
        trace["reference"].append(info["reference_angle"])
        trace["seal_wrench"].append(info["seal_wrench"].tolist())
        trace["edge_normal_forces"].append(info["edge_normal_forces"].tolist())
        trace["seal_margin"].append(info["seal_margin"])
        trace["edge_slip"].append(info["edge_slip"])
        for key in ("estimated_angle",):
            if key in getattr(agent, "info", {}):
                trace.setdefault(key, []).append(agent.info[key])
    act_times = np.array(trace["act_time"])
    return {
        "seed": seed,
        "success": bool(info["is_success"]),
        "failure": info["failure"],
        "final_angle_deg": float(np.rad2deg(info["object_angle"])),
        "steps": len(trace["angle"]),
        "return": total_reward,
        "max_contact_force": float(np.max(np.linalg.norm(np.array(trace["seal_wrench"])[:, :3], axis=1))),
        "min_edge_normal_force": float(np.min(trace["edge_normal_forces"])),
        "min_seal_margin": float(np.min(trace["seal_margin"])),
        "max_edge_slip_mm": float(1e3 * np.max(trace["edge_slip"])),
        "act_time_median_ms": float(1e3 * np.median(act_times)),
        "act_time_p95_ms": float(1e3 * np.percentile(act_times, 95)),
        "trace": trace,
    }


def summarise(name: str, episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """One scenario's row of the results table."""
    finals = np.array([e["final_angle_deg"] for e in episodes])
    return {
        "scenario": name,
        "episodes": len(episodes),
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "final_angle_mean_deg": float(finals.mean()),
        "final_angle_std_deg": float(finals.std()),
        "failures": sorted({e["failure"] for e in episodes if e["failure"]}),
        "max_contact_force_N": float(max(e["max_contact_force"] for e in episodes)),
        "min_edge_normal_force_N": float(min(e["min_edge_normal_force"] for e in episodes)),
        "min_seal_margin": float(min(e["min_seal_margin"] for e in episodes)),
        "max_edge_slip_mm": float(max(e["max_edge_slip_mm"] for e in episodes)),
        "act_time_median_ms": float(np.median([e["act_time_median_ms"] for e in episodes])),
        "act_time_p95_ms": float(np.max([e["act_time_p95_ms"] for e in episodes])),
    }


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The results as a Markdown table."""
    header = ("| scenario | episodes | success | final angle (°) | max force (N) | min edge N (N) "
              "| min seal margin | max slip (mm) | act median / p95 (ms) |\n"
              "|---|---|---|---|---|---|---|---|---|\n")
    lines = [
        f"| {r['scenario']} | {r['episodes']} | {r['success_rate']:.0%} | "
        f"{r['final_angle_mean_deg']:.2f} ± {r['final_angle_std_deg']:.2f} | {r['max_contact_force_N']:.2f} | "
        f"{r['min_edge_normal_force_N']:.2f} | {r['min_seal_margin']:.2f} | {r['max_edge_slip_mm']:.2f} | "
        f"{r['act_time_median_ms']:.3f} / {r['act_time_p95_ms']:.3f} |"
        for r in rows
    ]
    return header + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agent", default=DEFAULT_AGENT, choices=sorted(AGENTS))
    parser.add_argument("--model", default=None, help="saved model for learned agents")
    parser.add_argument("--task", default="light")
    parser.add_argument("--finger-offset", type=float, default=None, help="m, towards the pivot edge")
    parser.add_argument("--tilt-direction", default="cw", choices=["cw", "ccw"])
    parser.add_argument("--target-angle", type=float, default=60.0, help="deg")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a perturbation, e.g. table_z_offset=0.002 (repeatable)")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/evaluate")
    parser.add_argument("--json", default=None, help="also write the results JSON here")
    args = parser.parse_args(argv)

    perturbation = parse_sets(args.set)
    env = gym.make("suction_gym/BlockTilt-v0", task=args.task, finger_offset=args.finger_offset,
                   tilt_direction=args.tilt_direction, target_angle_deg=args.target_angle,
                   perturbation=perturbation)
    agent = make_agent(args.agent, args.model)
    name = f"{args.agent}:{args.task}" + "".join(f" {k}={v}" for k, v in perturbation.items())
    episodes = [run_episode(env, agent, args.seed + i)
                for i in tqdm(range(args.episodes), desc=name, unit="episode")]
    env.close()
    row = summarise(name, episodes)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"rows": [row], "episodes": {name: [{k: v for k, v in e.items() if k != "trace"}
                                                   for e in episodes]}}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "results.md").write_text(markdown_table([row]))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    print(markdown_table([row]))
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
