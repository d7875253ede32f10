"""Evaluate an agent on the block-tilt task and write the results.

The README's main job. Examples::

    python scripts/evaluate.py                                # default agent on the light block
    python scripts/evaluate.py --agent scripted --task heavy --episodes 5
    python scripts/evaluate.py --set table_z_offset=0.002 --set friction=0.7 --json out.json
    python scripts/evaluate.py --agent qp --suite paper --episodes 1   # the paper's experiments + figures
    python scripts/evaluate.py --suite paper --only "open loop|point finger"  # some rows only

Writes ``results.json`` and ``results.md`` into ``--out`` (default ``outputs/evaluate``).
``--suite paper`` also runs the paper's comparisons (Sec. 7.4) with their own agents:
the open-loop baseline under the same calibration errors, the point finger at the
offsets the mechanics pick (``docs/point_finger.md``) and the large-deformation run.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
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


def run_episode(env: gym.Env, agent: Any, seed: int, extra: bool = False) -> dict[str, Any]:
    """One episode; returns its summary and per-step trace.

    ``extra`` also records what the baseline rows report: the cup's push, the point
    finger's planned normal force, and the cup's bend from the agent's estimated
    displacement and from the simulated cup's joints (the truth, read by this script).
    """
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
        if extra:
            _record_extra(env, agent, trace)
    act_times = np.array(trace["act_time"])
    estimation = {}
    if "estimated_angle" in trace:
        # the estimate made at act(obs_t) against the true angle at t
        error = np.rad2deg(np.abs(np.array(trace["estimated_angle"]) - np.array(true_before_act[:-1])))
        estimation = {"estimation_error_final_deg": float(error[-1]), "estimation_error_max_deg": float(error.max())}
    summary_extra = _summarise_extra(trace) if extra else {}
    return {
        **estimation,
        **summary_extra,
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


def _record_extra(env: gym.Env, agent: Any, trace: dict[str, list[Any]]) -> None:
    """The baseline rows' per-step quantities (see :func:`run_episode`)."""
    from suction_gym.mechanics.cup_kinematics import joints_to_displacement

    info = getattr(agent, "info", {})
    force = info.get("planned_finger_force")
    if "planned_finger_force" in info:
        trace.setdefault("planned_finger_normal", []).append(math.nan if force is None else float(force[2]))
    X = info.get("estimated_displacement")
    if X is not None:
        trace.setdefault("bend_estimated_deg", []).append(float(np.rad2deg(np.linalg.norm(X[3:5]))))
    u = env.unwrapped
    if u.task.effector == "suction_cup":
        q = u.data.qpos[u.ids.effector_qpos:u.ids.effector_qpos + 6]
        X_true = joints_to_displacement(q, u.task.cup_neutral_length)
        trace.setdefault("bend_true_deg", []).append(float(np.rad2deg(np.linalg.norm(X_true[3:5]))))


def _summarise_extra(trace: dict[str, list[Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"max_push_N": float(np.max(np.array(trace["seal_wrench"])[:, 2]))}
    if "planned_finger_normal" in trace:
        planned = np.array(trace["planned_finger_normal"])
        out["min_planned_finger_normal_N"] = float(np.nanmin(planned)) if np.isfinite(planned).any() else None
        out["plan_failures"] = int(np.sum(~np.isfinite(planned)))
    for key in ("bend_estimated_deg", "bend_true_deg"):
        if key in trace:
            out[f"max_{key}"] = float(np.max(trace[key]))
    return out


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


#: The offsets of the paper's video (PAPER_FINGER_OFFSETS) are where the point finger runs; the
#: mechanics (agents.baselines.point_finger_mechanics) labels each feasible or not.
POINT_FINGER_OFFSETS = PAPER_FINGER_OFFSETS


@dataclass(frozen=True)
class BaselineScenario:
    """One comparison row of ``--suite paper``: its own agent and environment."""

    name: str
    agent: str  # a registry name, or a label for ``factory``
    env_kwargs: dict[str, Any]
    factory: Callable[[], Any] | None = None
    note: str = ""


def _point_finger_mu1() -> Any:
    """The point-finger QP agent told a finger friction of 1 (twice the true 0.5): it plans what mechanics forbids."""
    from agents.qp.agent import QPAgent

    return QPAgent("qp_point_finger", point_finger={"friction": 1.0})


def _open_loop_pressing_less() -> Any:
    """The open-loop baseline with three times the force weight: it presses about as lightly as the QP agent."""
    from agents.baselines.open_loop import OpenLoopAgent

    return OpenLoopAgent(force_weight=OPEN_LOOP_LIGHT_WEIGHT)


#: The force weight of the second open-loop variant (the default config's is 0.1).
OPEN_LOOP_LIGHT_WEIGHT = 0.3


def point_finger_analysis(offset: float, target_angle_deg: float = 60.0) -> dict[str, Any]:
    """What the mechanics says of a point-finger tilt at ``offset``: physically and within the QP's margins."""
    from agents.baselines.point_finger_mechanics import PointFingerMechanics
    from agents.qp.config import load_agent_config
    from suction_gym.tasks import load_task_config, make_task

    task = make_task(load_task_config("light"), offset, effector="point_finger", target_angle_deg=target_angle_deg)
    physics = PointFingerMechanics.from_task(task)
    cfg = load_agent_config("qp_point_finger")
    c = cfg.controller
    margins = PointFingerMechanics.from_task(
        task, edge_friction=c.friction, finger_friction=cfg.point_finger.friction_scale * task.finger_friction,
        edge_normal_min=2.0 * c.normal_force, late_edge_normal_min=2.0 * c.late_normal_force,
        late_angle=math.radians(c.late_angle_deg), finger_normal_min=cfg.point_finger.min_normal_force)
    target = task.target_angle

    def degrees(angle: float | None) -> float | None:
        return None if angle is None else math.degrees(angle)

    return {
        "required_friction_at_0": physics.required_friction(0.0, offset),
        "feasible": physics.can_tilt(offset, target),
        "max_angle_deg": degrees(physics.max_angle(offset)),
        "feasible_with_margins": margins.can_tilt(offset, target),
        "max_angle_with_margins_deg": degrees(margins.max_angle(offset)),
    }


def baseline_suite(target_angle_deg: float = 60.0) -> list[BaselineScenario]:
    """The comparison rows of ``--suite paper`` (Sec. 7.4), after the QP agent's rows."""
    rows = []
    light = f"open loop (force weight {OPEN_LOOP_LIGHT_WEIGHT:g})"
    for prefix, agent, factory, note in (
            ("open loop", "open_loop", None, "margins first (force weight 0.1)"),
            (light, light, _open_loop_pressing_less, "presses about as lightly as the QP agent")):
        rows.append(BaselineScenario(f"{prefix}, light", agent, {"task": "light"}, factory=factory, note=note))
        for name, perturbation in PAPER_CALIBRATION_ERRORS.items():
            rows.append(BaselineScenario(f"{prefix}, light, {name}", agent,
                                         {"task": "light", "perturbation": perturbation}, factory=factory, note=note))
    for offset in POINT_FINGER_OFFSETS:
        a = point_finger_analysis(offset, target_angle_deg)
        verdict = "feasible" if a["feasible_with_margins"] else "infeasible"
        reach = "none" if a["max_angle_with_margins_deg"] is None else f"to {a['max_angle_with_margins_deg']:.1f} deg"
        rows.append(BaselineScenario(
            f"point finger, finger {1e3 * offset:+.2f} mm ({verdict})", "qp_point_finger",
            {"task": "light", "effector": "point_finger", "finger_offset": offset},
            note=f"needs mu_f >= {a['required_friction_at_0']:.2f} to start; within the QP's margins: {reach}"))
    for offset in (0.0, -0.01536):
        rows.append(BaselineScenario(
            f"point finger, finger {1e3 * offset:+.2f} mm, planner told mu_f = 1", "qp_point_finger (mu_f 1)",
            {"task": "light", "effector": "point_finger", "finger_offset": offset}, factory=_point_finger_mu1,
            note="the plan asks for friction the finger lacks"))
    rows.append(BaselineScenario("heavy, keep orientation (large bend)", "qp_keep_orientation", {"task": "heavy"},
                                 note="strong C_rot (eq. 15) towards the start: the cup bends instead"))
    return rows


def run_baselines(args: argparse.Namespace, scenarios: list[BaselineScenario], bar: Any
                  ) -> tuple[list[dict[str, Any]], dict[str, list[dict[str, Any]]]]:
    """Every comparison row with its own agent (each agent built once, reused across its rows)."""
    agents: dict[str, Any] = {}
    rows, episodes = [], {}
    for scenario in scenarios:
        if scenario.agent not in agents:
            agents[scenario.agent] = scenario.factory() if scenario.factory else make_agent(scenario.agent)
        agent = agents[scenario.agent]
        env = gym.make("suction_gym/BlockTilt-v0", target_angle_deg=args.target_angle, **scenario.env_kwargs)
        runs = []
        for i in range(args.episodes):
            runs.append(run_episode(env, agent, args.seed + i, extra=True))
            bar.update(1)
        env.close()
        episodes[scenario.name] = runs
        row = summarise(scenario.name, runs)
        row.update(_baseline_row_extra(scenario, runs, agent))
        rows.append(row)
    return rows, episodes


def _baseline_row_extra(scenario: BaselineScenario, runs: list[dict[str, Any]], agent: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"agent": scenario.agent, "note": scenario.note,
                           "max_push_N": float(max(e["max_push_N"] for e in runs))}
    for key in ("min_planned_finger_normal_N", "max_bend_estimated_deg", "max_bend_true_deg"):
        values = [e[key] for e in runs if e.get(key) is not None]
        if values:
            out[key] = float(min(values) if key.startswith("min") else max(values))
    if any("plan_failures" in e for e in runs):
        out["plan_failures"] = int(sum(e.get("plan_failures", 0) for e in runs))
    plan = getattr(agent, "plan", None)
    if plan is not None and hasattr(plan, "planning_time"):
        out["planning_time_s"] = float(plan.planning_time)
    return out


def baseline_table(rows: list[dict[str, Any]]) -> str:
    """The comparison rows as a Markdown table (cup push Fz > 0; the paper's F/T sign is the opposite)."""

    def fmt(value: Any, spec: str = ".2f") -> str:
        return "–" if value is None else format(value, spec)

    header = ("| scenario | agent | episodes | success | final angle (°) | failures | max force (N) | max push Fz (N) "
              "| min planned finger N (N) | max bend est / sim (°) | note |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        bend = "–" if r.get("max_bend_true_deg") is None else \
            f"{fmt(r.get('max_bend_estimated_deg'), '.1f')} / {r['max_bend_true_deg']:.1f}"
        lines.append(
            f"| {r['scenario']} | {r['agent']} | {r['episodes']} | {r['success_rate']:.0%} | "
            f"{r['final_angle_mean_deg']:.2f} ± {r['final_angle_std_deg']:.2f} | {', '.join(r['failures']) or '–'} | "
            f"{r['max_contact_force_N']:.2f} | {r['max_push_N']:.2f} | {fmt(r.get('min_planned_finger_normal_N'))} | "
            f"{bend} | {r.get('note', '')} |")
    return header + "\n".join(lines) + "\n"


#: The paper's open-loop figures (Sec. 7.4) against ours. Its world-origin error of +1 mm puts the true
#: table 1 mm below the belief, our ``table -1 mm`` (the cup stretched: the block lifted); its -2 mm is
#: our ``table +2 mm`` (the cup pressed: large forces). Its F/T sign reads pushing as Fz < 0.
BASELINE_FIGURES = tuple(
    (label.format(w=OPEN_LOOP_LIGHT_WEIGHT), paper, f"light{error}",
     (f"open loop, light{error}", f"open loop (force weight {OPEN_LOOP_LIGHT_WEIGHT:g}), light{error}"), key)
    for label, paper, error, key in (
        ("final angle, no error, closed / open loop / open loop pressing less (°)", "–", "",
         "final_angle_deg"),
        ("largest push, no error, closed / open / open pressing less (N)", "–", "", "max_push_N"),
        ("final angle at the paper's +1 mm (ours: table -1 mm), closed / open / open pressing less (°)",
         "63 / 40 (object lifted)", ", table -1 mm", "final_angle_deg"),
        ("largest push at the paper's -2 mm (ours: table +2 mm), closed / open / open pressing less (N)",
         "≈ 7 / ≈ 48", ", table +2 mm", "max_push_N"),
        ("final angle at table +2 mm, closed / open / open pressing less (°)", "–", ", table +2 mm",
         "final_angle_deg"),
        ("largest push at table -2 mm, closed / open / open pressing less (N)", "–", ", table -2 mm", "max_push_N"),
    ))


def baseline_comparison(episodes: dict[str, list[dict[str, Any]]], baseline_rows: list[dict[str, Any]]) -> str:
    """The paper's open-loop figures beside ours, and the planner's time."""
    lines = ["| quantity | paper | ours |", "|---|---|---|"]
    for label, paper, closed, opens, key in BASELINE_FIGURES:
        names = [closed, *opens]
        if all(episodes.get(name) for name in names):
            values = " / ".join(f"{_mean_of(episodes[name], key):.2f}" for name in names)
            lines.append(f"| {label} | {paper} | {values} |")
    times = [r["planning_time_s"] for r in baseline_rows if "planning_time_s" in r]
    if times:
        lines.append(f"| open-loop planning time (s) | ≈ 60 (MATLAB) | {max(times):.3f} (cvxpy + Clarabel) |")
    return "\n".join(lines) + "\n"


def _mean_of(runs: list[dict[str, Any]], key: str) -> float:
    """Mean of an episode quantity; the cup's largest push from the trace when not summarised."""
    if key == "max_push_N":
        return float(np.mean([np.max(np.array(e["trace"]["seal_wrench"])[:, 2]) for e in runs]))
    return float(np.mean([e[key] for e in runs]))


def baseline_figures(out: Path, episodes: dict[str, list[dict[str, Any]]],
                     baseline_rows: list[dict[str, Any]]) -> list[Path]:
    """Fig. 5 (contact wrenches, closed against open loop, at -2 mm and +2 mm) and the point finger's map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    runs = {f"{loop} loop, table {err}": episodes.get(name, [])
            for err in ("-2 mm", "+2 mm")
            for loop, name in (("closed", f"light, table {err}"), ("open", f"open loop, light, table {err}"))}
    if any(runs.values()):
        fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
        labels = ("Fx (N)", "Fy (N)", "Fz (N, push > 0)", "Tx (N mm)", "Ty (N mm)", "Tz (N mm)")
        styles = {"closed": "-", "open": "--"}
        for name, episode_runs in runs.items():
            if not episode_runs:
                continue
            wrench = np.array(episode_runs[0]["trace"]["seal_wrench"])
            wrench[:, 3:] *= 1e3
            color = "tab:blue" if "-2 mm" in name else "tab:red"
            for k, axis in enumerate(axes.flat):
                axis.plot(wrench[:, k], styles[name.split()[0]], color=color, label=name)
        for k, axis in enumerate(axes.flat):
            axis.set(ylabel=labels[k], xlabel="time step" if k >= 3 else None)
        axes.flat[-1].legend(fontsize=8)
        fig.suptitle("contact wrench, closed loop (QP agent) against open loop (light block; "
                     "the paper's -2 mm is our table +2 mm)")
        fig.tight_layout()
        written.append(out / "fig5_open_loop_wrenches.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    finger = [r for r in baseline_rows
              if r["scenario"].startswith("point finger, finger") and "told" not in r["scenario"]]
    if finger:
        from agents.baselines.point_finger_mechanics import PointFingerMechanics
        from suction_gym.tasks import load_task_config, make_task

        task = make_task(load_task_config("light"), effector="point_finger")
        mech = PointFingerMechanics.from_task(task)
        a = float(task.block_size[0])
        offsets = np.linspace(-(a / 2 - 0.01245), a / 2 - 0.01245, 121)
        fig, ax = plt.subplots(figsize=(6, 3.8))
        ax.plot(1e3 * offsets, [mech.required_friction(0.0, d) for d in offsets],
                label="friction needed to start (θ = 0)")
        ax.axhline(task.finger_friction, color="k", linestyle="--", label=f"finger friction {task.finger_friction:g}")
        for r in finger:
            offset = float(re.search(r"finger ([-+0-9.]+) mm", r["scenario"]).group(1)) * 1e-3
            ok = r["success_rate"] > 0.5
            ax.plot(1e3 * offset, mech.required_friction(0.0, offset), "o" if ok else "x",
                    color="tab:green" if ok else "tab:red", markersize=8)
        ax.plot([], [], "o", color="tab:green", label="point finger tilted it (sim)")
        ax.plot([], [], "x", color="tab:red", label="point finger failed (sim)")
        ax.set(xlabel="finger offset towards the pivot edge (mm)", ylabel="μ_f needed",
               title="push-only point finger, light block (docs/point_finger.md)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        written.append(out / "point_finger_mechanics.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    return written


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
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, episodes = [], {}
    selected = re.compile(args.only) if args.only else None
    scenarios = [(n, k) for n, k in paper_suite() if selected is None or selected.search(n)]
    baselines = [] if args.no_baselines else [
        b for b in baseline_suite(args.target_angle) if selected is None or selected.search(b.name)]
    agent = make_agent(args.agent, args.model) if scenarios else None
    bar = tqdm(total=(len(scenarios) + len(baselines)) * args.episodes, desc=f"suite paper ({args.agent})",
               unit="episode")
    for name, kwargs in scenarios:
        env = gym.make("suction_gym/BlockTilt-v0", target_angle_deg=args.target_angle, **kwargs)
        runs = []
        for i in range(args.episodes):
            runs.append(run_episode(env, agent, args.seed + i))
            bar.update(1)
        env.close()
        episodes[name] = runs
        rows.append(summarise(name, runs))
    baseline_rows, baseline_episodes = run_baselines(args, baselines, bar)
    bar.close()
    results = {"suite": "paper", "agent": args.agent, "rows": rows,
               "episodes": {name: [{k: v for k, v in e.items() if k != "trace"} for e in runs]
                            for name, runs in episodes.items()}}
    if baselines:
        results["baseline_rows"] = baseline_rows
        results["baseline_episodes"] = {name: [{k: v for k, v in e.items() if k != "trace"} for e in runs]
                                        for name, runs in baseline_episodes.items()}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    comparison = paper_comparison(episodes)
    text = markdown_table(rows) + "\nThe paper's figures beside ours:\n\n" + comparison
    all_episodes = {**episodes, **baseline_episodes}
    if baselines:
        text += ("\nThe paper's comparisons (Sec. 7.4): open loop, point finger, large deformation "
                 "(`docs/baselines.md`, `docs/point_finger.md`):\n\n" + baseline_table(baseline_rows)
                 + "\nThe open loop beside the paper's:\n\n" + baseline_comparison(all_episodes, baseline_rows))
    (out / "results.md").write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    figures = suite_figures(out, episodes) + (baseline_figures(out, all_episodes, baseline_rows) if baselines else [])
    print(comparison)
    print(markdown_table(rows))
    if baselines:
        print(baseline_table(baseline_rows))
        print(baseline_comparison(all_episodes, baseline_rows))
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {', '.join(str(f) for f in figures)}")
    return 0


def make_real_env(args: argparse.Namespace, agent: Any) -> tuple[gym.Env, Any]:
    """The real-hardware env for ``--env real --config RIG``; with ``--twin``, its loopback twin too.

    The block's angle in the real env's info comes from the agent's estimator when it has
    one (the QP agent's ``info["estimated_angle"]``): a real rig does not measure it.
    """
    from suction_gym.hardware.config import load_rig_config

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
    parser.add_argument("--config", default="twin", help="rig preset name or YAML path for --env real")
    parser.add_argument("--twin", action="store_true",
                        help="with --env real: serve the rig's loopback digital twin in this process")
    parser.add_argument("--suite", default=None, choices=["paper"],
                        help="run a scenario suite instead of one scenario (paper: Sec. 7.4's experiments)")
    parser.add_argument("--only", default=None, metavar="REGEX",
                        help="with --suite: run only the scenarios whose name matches")
    parser.add_argument("--no-baselines", action="store_true",
                        help="with --suite paper: leave out the comparison rows (open loop, point finger, large bend)")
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
