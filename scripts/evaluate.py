"""Evaluate an agent on the block-tilt task and write the results.

The README's main job. Examples::

    python scripts/evaluate.py                                # default agent on the light block
    python scripts/evaluate.py --agent scripted --task heavy --episodes 5
    python scripts/evaluate.py --set table_z_offset=0.002 --set friction=0.7 --json out.json
    python scripts/evaluate.py --agent qp --suite paper --episodes 1   # the paper's experiments + figures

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

DEFAULT_AGENT = "qp"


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
    true_before_act = [info["object_angle"]]  # the state an agent's estimate at act() refers to
    while not (terminated or truncated):
        start = time.perf_counter()
        action = agent.act(obs)
        trace["act_time"].append(time.perf_counter() - start)
        obs, reward, terminated, truncated, info = env.step(action)
        total_reward += reward
        trace["angle"].append(info["object_angle"])
        true_before_act.append(info["object_angle"])
        trace["reference"].append(info["reference_angle"])
        trace["seal_wrench"].append(info["seal_wrench"].tolist())
        trace["edge_normal_forces"].append(info["edge_normal_forces"].tolist())
        trace["seal_margin"].append(info["seal_margin"])
        trace["edge_slip"].append(info["edge_slip"])
        for key in ("estimated_angle",):
            if key in getattr(agent, "info", {}):
                trace.setdefault(key, []).append(agent.info[key])
    act_times = np.array(trace["act_time"])
    estimation = {}
    if "estimated_angle" in trace:
        # the estimate made at act(obs_t) against the true angle at t
        error = np.rad2deg(np.abs(np.array(trace["estimated_angle"]) - np.array(true_before_act[:-1])))
        estimation = {"estimation_error_final_deg": float(error[-1]), "estimation_error_max_deg": float(error.max())}
    return {
        **estimation,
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
        "estimation_error_final_deg": _mean_or_none(episodes, "estimation_error_final_deg"),
        "estimation_error_max_deg": _max_or_none(episodes, "estimation_error_max_deg"),
    }


def _mean_or_none(episodes: list[dict[str, Any]], key: str) -> float | None:
    values = [e[key] for e in episodes if key in e]
    return float(np.mean(values)) if values else None


def _max_or_none(episodes: list[dict[str, Any]], key: str) -> float | None:
    values = [e[key] for e in episodes if key in e]
    return float(np.max(values)) if values else None


def _format_estimation(row: dict[str, Any]) -> str:
    if row.get("estimation_error_final_deg") is None:
        return "–"
    return f"{row['estimation_error_final_deg']:.2f} / {row['estimation_error_max_deg']:.2f}"


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The results as a Markdown table."""
    header = ("| scenario | episodes | success | final angle (°) | estimation error final / max (°) "
              "| max force (N) | min edge N (N) | min seal margin | max slip (mm) | act median / p95 (ms) |\n"
              "|---|---|---|---|---|---|---|---|---|---|\n")
    lines = [
        f"| {r['scenario']} | {r['episodes']} | {r['success_rate']:.0%} | "
        f"{r['final_angle_mean_deg']:.2f} ± {r['final_angle_std_deg']:.2f} | {_format_estimation(r)} | "
        f"{r['max_contact_force_N']:.2f} | "
        f"{r['min_edge_normal_force_N']:.2f} | {r['min_seal_margin']:.2f} | {r['max_edge_slip_mm']:.2f} | "
        f"{r['act_time_median_ms']:.3f} / {r['act_time_p95_ms']:.3f} |"
        for r in rows
    ]
    return header + "\n".join(lines) + "\n"


#: The paper's experiments (Sec. 7.4): (scenario name, env kwargs). Light and heavy blocks
#: to 60 deg; the calibration errors of Fig. 4 (table +-1, +-2 mm, an 8 mm foam pad); the
#: seven finger positions of the video for both tilt directions.
PAPER_FINGER_OFFSETS = (0.02304, 0.01536, 0.00768, 0.0, -0.00768, -0.01536, -0.02304)
PAPER_CALIBRATION_ERRORS = {
    "table +1 mm": {"table_z_offset": 0.001},
    "table -1 mm": {"table_z_offset": -0.001},
    "table +2 mm": {"table_z_offset": 0.002},
    "table -2 mm": {"table_z_offset": -0.002},
    "pad 8 mm": {"pad_thickness": 0.008},
}


def paper_suite() -> list[tuple[str, dict[str, Any]]]:
    """The scenarios of ``--suite paper``."""
    scenarios: list[tuple[str, dict[str, Any]]] = [("light", {"task": "light"}), ("heavy", {"task": "heavy"})]
    for name, perturbation in PAPER_CALIBRATION_ERRORS.items():
        scenarios.append((f"light, {name}", {"task": "light", "perturbation": perturbation}))
    for direction in ("cw", "ccw"):
        for offset in PAPER_FINGER_OFFSETS:
            scenarios.append((f"light, finger {1e3 * offset:+.2f} mm {direction}",
                              {"task": "light", "finger_offset": offset, "tilt_direction": direction}))
    return scenarios


def suite_figures(out: Path, episodes: dict[str, list[dict[str, Any]]]) -> list[Path]:
    """Fig. 3 (angles per step), Fig. 4 (contact wrenches under calibration errors), step times."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    nominal = episodes.get("light", [])
    if nominal:
        fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(10, 3.6))

        def aligned(e: dict[str, Any]) -> dict[str, np.ndarray]:
            # act() estimates the angle at the observation it gets, i.e. before the step
            actual = np.rad2deg(np.asarray(e["trace"]["angle"]))
            out = {"actual": actual, "desired": np.rad2deg(np.asarray(e["trace"]["reference"]))}
            if "estimated_angle" in e["trace"]:
                before = np.concatenate([[0.0], actual[:-1]])
                out["estimated"] = np.rad2deg(np.asarray(e["trace"]["estimated_angle"]))
                out["estimation error"] = before - out["estimated"]
            out["execution error"] = actual - out["desired"]
            return out

        series = [aligned(e) for e in nominal]
        n = min(len(v["actual"]) for v in series)
        for label in ("actual", "estimated", "desired"):
            if all(label in v for v in series):
                steps = np.arange(n) - (1 if label == "estimated" else 0)  # estimates: before the step
                ax.plot(steps, np.mean([v[label][:n] for v in series], axis=0), label=label)
        ax.set(xlabel="time step", ylabel="angle (deg)", title="light block: mean over episodes")
        ax.legend()
        for label in ("estimation error", "execution error"):
            if all(label in v for v in series):
                ax_err.plot(np.mean([v[label][:n] for v in series], axis=0), label=label)
        ax_err.set(xlabel="time step", ylabel="actual - estimated / desired (deg)", title="errors")
        ax_err.legend()
        fig.tight_layout()
        written.append(out / "fig3_angles.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    wrench_runs = {"nominal": nominal, **{name: episodes.get(f"light, {name}", [])
                                          for name in PAPER_CALIBRATION_ERRORS}}
    if any(wrench_runs.values()):
        fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
        labels = ("Fx (N)", "Fy (N)", "Fz (N)", "Tx (N mm)", "Ty (N mm)", "Tz (N mm)")
        for name, runs in wrench_runs.items():
            if not runs:
                continue
            wrench = np.array(runs[0]["trace"]["seal_wrench"])
            wrench[:, 3:] *= 1e3
            for k, axis in enumerate(axes.flat):
                axis.plot(wrench[:, k], label=name)
        for k, axis in enumerate(axes.flat):
            axis.set(ylabel=labels[k], xlabel="time step" if k >= 3 else None)
        axes.flat[-1].legend(fontsize=8)
        fig.suptitle("finger contact wrench under calibration errors (light block)")
        fig.tight_layout()
        written.append(out / "fig4_contact_wrenches.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    times = [1e3 * t for runs in episodes.values() for e in runs for t in e["trace"]["act_time"]]
    if times:
        fig, ax = plt.subplots(figsize=(5, 3.4))
        ax.hist(times, bins=60)
        ax.axvline(float(np.median(times)), color="k", linestyle="--",
                   label=f"median {np.median(times):.3f} ms")
        ax.set(xlabel="act() time (ms)", ylabel="steps", title="controller step time")
        ax.legend()
        fig.tight_layout()
        written.append(out / "step_times.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    return written


#: The paper's reported figures (Sec. 7.4) and the suite scenarios they pool.
PAPER_FIGURES = (
    ("heavy block, final angle (°)", "62.19 ± 2.11 (10 runs)", ("heavy",)),
    ("all calibration-error runs, final angle (°)", "63.36 ± 0.86",
     ("light, table +1 mm", "light, table -1 mm", "light, table +2 mm", "light, table -2 mm", "light, pad 8 mm")),
)


def paper_comparison(episodes: dict[str, list[dict[str, Any]]]) -> str:
    """The paper's figures beside ours, pooled over the same scenarios."""
    lines = ["| quantity | paper | ours |", "|---|---|---|"]
    for label, paper, names in PAPER_FIGURES:
        finals = [e["final_angle_deg"] for name in names for e in episodes.get(name, [])]
        if finals:
            lines.append(f"| {label} | {paper} | {np.mean(finals):.2f} ± {np.std(finals):.2f} ({len(finals)} runs) |")
    act = [e["act_time_median_ms"] for runs in episodes.values() for e in runs]
    if act:
        lines.append(f"| time per step, both QPs (ms) | ≈ 10 (CVXOPT, 2.2 GHz) | {np.median(act):.2f} (whole act()) |")
    return "\n".join(lines) + "\n"


def run_suite(args: argparse.Namespace) -> int:
    """``--suite paper``: every scenario, results.json, results.md and the figures."""
    agent = make_agent(args.agent, args.model)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, episodes = [], {}
    scenarios = paper_suite()
    bar = tqdm(total=len(scenarios) * args.episodes, desc=f"suite paper ({args.agent})", unit="episode")
    for name, kwargs in scenarios:
        env = gym.make("suction_gym/BlockTilt-v0", target_angle_deg=args.target_angle, **kwargs)
        runs = []
        for i in range(args.episodes):
            runs.append(run_episode(env, agent, args.seed + i))
            bar.update(1)
        env.close()
        episodes[name] = runs
        rows.append(summarise(name, runs))
    bar.close()
    results = {"suite": "paper", "agent": args.agent, "rows": rows,
               "episodes": {name: [{k: v for k, v in e.items() if k != "trace"} for e in runs]
                            for name, runs in episodes.items()}}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    comparison = paper_comparison(episodes)
    (out / "results.md").write_text(markdown_table(rows) + "\nThe paper's figures beside ours:\n\n" + comparison)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    figures = suite_figures(out, episodes)
    print(comparison)
    print(markdown_table(rows))
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {', '.join(str(f) for f in figures)}")
    return 0


def make_real_env(args: argparse.Namespace, agent: Any) -> tuple[gym.Env, Any]:
    """The real-hardware env for ``--env real --config RIG``; with ``--twin``, its loopback twin too.

    The block's angle in the real env's info comes from the agent's estimator when it has
    one (the QP agent's ``info["estimated_angle"]``): a real rig does not measure it.
    """
    from suction_gym.hardware import register_real
    from suction_gym.hardware.config import load_rig_config

    register_real()
    rig = load_rig_config(args.config)
    twin, overrides = None, None
    if args.twin:
        from suction_gym.hardware.twin import Twin

        twin = Twin(rig).start()
        overrides = twin.rig_overrides()

    def estimator(obs: Any) -> float | None:
        return getattr(agent, "info", {}).get("estimated_angle")

    env = gym.make("suction_gym/BlockTiltReal-v0", config=rig, overrides=overrides, angle_estimator=estimator)
    return env, twin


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
    parser.add_argument("--env", default="sim", choices=["sim", "real"],
                        help="sim: BlockTilt-v0; real: BlockTiltReal-v0 on the rig of --config")
    parser.add_argument("--config", default="configs/real/twin.yaml", help="rig config for --env real")
    parser.add_argument("--twin", action="store_true",
                        help="with --env real: serve the rig's loopback digital twin in this process")
    parser.add_argument("--suite", default=None, choices=["paper"],
                        help="run a scenario suite instead of one scenario (paper: Sec. 7.4's experiments)")
    args = parser.parse_args(argv)
    if args.suite == "paper":
        return run_suite(args)

    perturbation = parse_sets(args.set)
    agent = make_agent(args.agent, args.model)
    twin = None
    if args.env == "real":
        env, twin = make_real_env(args, agent)
        name = f"{args.agent}:real:{Path(args.config).stem}"
    else:
        env = gym.make("suction_gym/BlockTilt-v0", task=args.task, finger_offset=args.finger_offset,
                       tilt_direction=args.tilt_direction, target_angle_deg=args.target_angle,
                       perturbation=perturbation)
        name = f"{args.agent}:{args.task}" + "".join(f" {k}={v}" for k, v in perturbation.items())
    try:
        episodes = [run_episode(env, agent, args.seed + i)
                    for i in tqdm(range(args.episodes), desc=name, unit="episode")]
    finally:
        env.close()
        if twin is not None:
            twin.stop()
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
