"""Issue 12's evaluation: the QP agent under everything a real rig varies at once (``evaluate --suite robust``).

``ROBUST_DISTRIBUTION`` is the published distribution (``docs/robust_qp.md``): table
+-3 mm, a foam pad of 0-8 mm, block mass 0.7-1.5x, block-table friction 0.4-1.0, cup
stiffness 0.6-1.5x, a constant F/T bias within the real rig's (0.3 N per force axis,
15 N mm per torque axis) and the preset's sensor noise, drawn per episode from the
episode's seed by the environment (``randomize=``). :func:`run_robust_suite` runs the
given agents on the same episodes (the same seeds draw the same perturbations), sorts
each episode's outcome into a failure kind (:func:`failure_kind`) and writes
``results.json`` and ``results.md``.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp.statics import least_push_to_hold
from agents.registry import make_agent
from suction_gym.cli import progress_bar
from suction_gym.evaluation import markdown_table, run_episode, run_episodes, strip_traces, summarise_episodes
from suction_gym.evaluation.provenance import run_record

ENV_ID = "suction_gym/BlockTilt-v0"
#: The real rig's F/T bias level (docs/cup_law.md, the rig's share): per force axis (N), per torque axis (N m).
RIG_FORCE_BIAS = 0.3
RIG_TORQUE_BIAS = 0.015
#: Issue 12 item 4: every key drawn uniformly per episode (``randomize=``); the preset's noise stays on.
ROBUST_DISTRIBUTION: dict[str, list[Any]] = {
    "table_z_offset": [-0.003, 0.003],
    "pad_thickness": [0.0, 0.008],
    "mass_scale": [0.7, 1.5],
    "friction": [0.4, 1.0],
    "cup_stiffness_scale": [0.6, 1.5],
    "ft_bias": [[-RIG_FORCE_BIAS] * 3 + [-RIG_TORQUE_BIAS] * 3, [RIG_FORCE_BIAS] * 3 + [RIG_TORQUE_BIAS] * 3],
}
#: The agents the suite compares by default: the paper's (every switch at the paper's choice) and the robust one.
DEFAULT_AGENTS = ("qp", "qp_robust")


@dataclass(frozen=True)
class RobustScenario:
    """One row of the suite: a task set-up on which every agent runs the distribution's episodes."""

    name: str
    env_kwargs: dict[str, Any]


def robust_suite() -> list[RobustScenario]:
    """The suite's rows: each block at its preset's finger position, tilted to 60 deg.

    One tilt direction: the task frame makes ``"ccw"`` the same episode turned about the
    vertical (the paper suite's cw and ccw rows agree to the digit).
    """
    return [RobustScenario(task, {"task": task}) for task in ("light", "heavy")]


def make_env(scenario: RobustScenario, target_angle_deg: float = 60.0) -> gym.Env:
    """The scenario's environment with the distribution randomised per episode."""
    return gym.make(ENV_ID, target_angle_deg=target_angle_deg, randomize=ROBUST_DISTRIBUTION,
                    **scenario.env_kwargs)


def failure_kind(episode: dict[str, Any]) -> str:
    """What went wrong in an episode: ``"success"``, the env's failure, or why a finished one is no success.

    A finished episode that is no success is ``"off_target"`` (the reference ended with the
    angle outside the tolerance), ``"slip"`` (the edge slid beyond the success limit, less
    than the failure's) or ``"lift"``; the env's failures keep their names
    (``edge_slipped``, ``seal_broken``, ``block_lifted``, ``block_fell``).
    """
    if episode["success"]:
        return "success"
    if episode["failure"] is not None:
        return str(episode["failure"])
    reasons = episode.get("failure_reasons") or []
    if "edge_slipped" in reasons:
        return "slip"
    if "block_lifted" in reasons:
        return "lift"
    if "seal_broken" in reasons:
        return "seal_broken"
    return "off_target"


class EpisodeDiagnostics:
    """A :func:`~suction_gym.evaluation.run_episode` callback: what a failure looks like from the episode's info.

    Keeps the episode's perturbation, the last ``failure_reasons``, the agent's degradation
    counts and the smallest told-friction margin the plan left at the edge.
    """

    def __call__(self, step: dict[str, Any]) -> None:
        trace, info = step["trace"], step["info"]
        trace["failure_reasons"] = list(info.get("failure_reasons", []))
        trace["max_edge_lift"] = [float(info.get("max_edge_lift", 0.0))]
        agent_info = getattr(step["agent"], "info", {})
        if "degradations" in agent_info:
            trace["degradations"] = dict(agent_info["degradations"])
        if step["step"] == 0:
            p = step["env"].unwrapped.perturbation
            trace["perturbation"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(p).items()}

    def episode_summary(self, trace: dict[str, Any]) -> dict[str, Any]:
        """The episode's perturbation, failure reasons and degradations."""
        return {"perturbation": trace.get("perturbation"), "failure_reasons": trace.get("failure_reasons", []),
                "degradations": trace.get("degradations", {}), "max_edge_lift_mm": 1e3 * trace["max_edge_lift"][0]}


def kinds_of(runs: Sequence[dict[str, Any]]) -> dict[str, int]:
    """How many episodes ended in each kind (:func:`failure_kind`)."""
    return dict(Counter(failure_kind(e) for e in runs))


@dataclass
class RobustReport:
    """What :func:`run_robust_suite` wrote."""

    results: dict[str, Any]
    table: str
    files: list[Path] = field(default_factory=list)


def side_by_side(rows: list[dict[str, Any]]) -> str:
    """One line per agent and scenario: success, final error, kinds of failure, degradations, act() time."""
    lines = ["| agent | scenario | episodes | success | final error (°), median / max of successes | kinds | "
             "degradations (episodes using each) | act() median (ms) |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(r["kinds"].items(), key=lambda kv: -kv[1]))
        used = ", ".join(f"{k} {n}" for k, n in r["degradation_episodes"].items() if n) or "–"
        err = r["success_error_deg"]
        error = "–" if err is None else f"{err[0]:.2f} / {err[1]:.2f}"
        lines.append(f"| {r['agent']} | {r['scenario']} | {r['episodes']} | {r['success_rate']:.0%} | {error} | "
                     f"{kinds} | {used} | {r['act_time_median_ms']:.2f} |")
    return "\n".join(lines) + "\n"


def _row(agent: str, scenario: str, runs: list[dict[str, Any]]) -> dict[str, Any]:
    row = summarise_episodes(runs, f"{agent}: {scenario}")
    errors = [e["final_error_deg"] for e in runs if e["success"]]
    degradations: Counter[str] = Counter()
    for e in runs:
        degradations.update({k: 1 for k, n in e.get("degradations", {}).items() if n})
    row.update({"agent": agent, "scenario": scenario, "kinds": kinds_of(runs),
                "success_error_deg": [float(np.median(errors)), float(np.max(errors))] if errors else None,
                "degradation_episodes": dict(degradations),
                "act_time_median_ms": float(np.median([e["act_time_median_ms"] for e in runs]))})
    return row


def run_robust_suite(out: Path, episodes: int = 50, seed: int = 0, agents: Sequence[str] = DEFAULT_AGENTS,
                     target_angle_deg: float = 60.0, only: Any | None = None,
                     json_path: Path | None = None) -> RobustReport:
    """Every agent on every scenario's episodes (seeds ``seed...``): ``results.json`` and ``results.md`` in ``out``.

    ``only`` (a compiled pattern) keeps the scenarios whose name it matches.
    """
    scenarios = [s for s in robust_suite() if only is None or only.search(s.name)]
    if not scenarios:
        raise ValueError(f"no scenario of the robust suite matches {only.pattern if only else None!r}")
    built = {name: make_agent(name) for name in agents}
    # where the results come from, taken before anything runs: commit, checkout state, command, configs
    record = run_record({"suite": "robust", "distribution": ROBUST_DISTRIBUTION, "episodes": episodes, "seed": seed,
                         "target_angle_deg": target_angle_deg, "only": only.pattern if only else None,
                         "agents": {name: getattr(agent, "config", None) for name, agent in built.items()},
                         "scenarios": scenarios})
    out.mkdir(parents=True, exist_ok=True)
    rows, all_runs = [], {}
    seeds = range(seed, seed + episodes)
    diagnostics = EpisodeDiagnostics()
    with progress_bar(len(agents) * len(scenarios) * episodes, "suite robust", "episode") as bar:
        for agent_name, agent in built.items():
            for scenario in scenarios:
                env = make_env(scenario, target_angle_deg)
                try:
                    runs = run_episodes(env, agent, seeds, diagnostics, bar)
                finally:
                    env.close()
                all_runs[f"{agent_name}: {scenario.name}"] = runs
                rows.append(_row(agent_name, scenario.name, runs))
    totals = []
    for agent_name in agents:
        runs = [e for name, r in all_runs.items() if name.startswith(f"{agent_name}: ") for e in r]
        totals.append(_row(agent_name, "all", runs))
    results = {"suite": "robust", "provenance": record, "distribution": ROBUST_DISTRIBUTION,
               "target_angle_deg": target_angle_deg,
               "seeds": [seed, seed + episodes - 1], "rows": rows, "totals": totals,
               "episodes": {name: strip_traces(runs) for name, runs in all_runs.items()}}
    table = side_by_side(totals + rows)
    text = ("# Suite robust (issue 12, item 4)\n\nDistribution, drawn per episode: "
            + ", ".join(f"`{k}` {v}" for k, v in ROBUST_DISTRIBUTION.items())
            + "; the preset's F/T noise on. The same seeds (so the same draws) for every agent.\n\n" + table
            + "\nPer scenario, the env's summary:\n\n" + markdown_table(rows) + _failures(all_runs))
    (out / "results.json").write_text(json.dumps(results, indent=2, default=_json_default))
    (out / "results.md").write_text(text)
    files = [out / "results.json", out / "results.md"]
    if json_path is not None:
        json_path.write_text(json.dumps(results, indent=2, default=_json_default))
        files.append(json_path)
    return RobustReport(results, table, files)


def _failures(all_runs: dict[str, list[dict[str, Any]]]) -> str:
    """Every failed episode: its seed, kind and the perturbation it drew."""
    lines = ["\nFailed episodes (seed: kind; table mm, pad mm, mass x, friction, stiffness x, bias Fz N, Ty N mm):\n"]
    for name, runs in all_runs.items():
        failed = [e for e in runs if not e["success"]]
        if not failed:
            continue
        lines.append(f"- {name}: " + "; ".join(_describe(e) for e in failed))
    return "\n".join(lines) + "\n"


def _describe(e: dict[str, Any]) -> str:
    p = e.get("perturbation") or {}
    bias = p.get("ft_bias") or [math.nan] * 6
    return (f"{e['seed']}: {failure_kind(e)} ({1e3 * p.get('table_z_offset', math.nan):+.1f}, "
            f"{1e3 * p.get('pad_thickness', math.nan):.1f}, {p.get('mass_scale', math.nan):.2f}, "
            f"{p.get('friction') or math.nan:.2f}, {p.get('cup_stiffness_scale', math.nan):.2f}, "
            f"{bias[2]:+.2f}, {1e3 * bias[4]:+.1f})")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


#: Issue 12 item 1's grid: true friction (the agent told its preset's), every finger offset of each block (m).
GRID_FRICTIONS = (0.4, 0.5, 0.6, 0.8, 1.0)
GRID_OFFSETS = {"light": (0.02304, 0.01536, 0.00768, 0.0, -0.00768, -0.01536, -0.02304), "heavy": (0.01, 0.005)}
#: Issue 12 item 3: targets (deg) at the task's friction, and table errors (m) at the 60 deg target.
GRID_TARGETS = (20.0, 45.0, 70.0, 80.0)
GRID_TABLES = (-0.003, 0.003)


def grid_cells() -> list[dict[str, Any]]:
    """Every episode of items 1 and 3's grids as env kwargs (seed 0 each), with its item."""
    cells: list[dict[str, Any]] = []
    for task, offsets in GRID_OFFSETS.items():
        for offset in offsets:
            for direction in ("cw", "ccw"):
                for mu in GRID_FRICTIONS:
                    cells.append({"item": 1, "task": task, "finger_offset": offset, "tilt_direction": direction,
                                  "perturbation": {"friction": mu}})
    for task in GRID_OFFSETS:
        for target in GRID_TARGETS:
            cells.append({"item": 3, "task": task, "target_angle_deg": target})
        for table in GRID_TABLES:
            for mu in (None, 0.4):
                perturbation = {"table_z_offset": table} if mu is None else {"table_z_offset": table, "friction": mu}
                cells.append({"item": 3, "task": task, "perturbation": perturbation})
    return cells


def run_grids(out: Path, agent_name: str = "qp_robust", seed: int = 0) -> dict[str, Any]:
    """Items 1 and 3's grids (:func:`grid_cells`) with one agent: ``results.json`` and ``results.md`` in ``out``."""
    agent = make_agent(agent_name)
    cells = grid_cells()
    record = run_record({"grids": "robust items 1 and 3", "agent": agent_name, "seed": seed,
                         "config": getattr(agent, "config", None)})
    rows = []
    with progress_bar(len(cells), "robust grids", "episode") as bar:
        for cell in cells:
            kwargs = {k: v for k, v in cell.items() if k != "item"}
            env = gym.make(ENV_ID, **kwargs)
            try:
                episode = run_episode(env, agent, seed, EpisodeDiagnostics())
            finally:
                env.close()
            bar.update(1)
            rows.append({**cell, "kind": failure_kind(episode), "success": episode["success"],
                         "final_angle_deg": episode["final_angle_deg"], "max_edge_slip_mm": episode["max_edge_slip_mm"],
                         "min_seal_margin": episode["min_seal_margin"],
                         "degradations": episode.get("degradations", {})})
    results = {"provenance": record, "agent": agent_name, "seed": seed, "cells": rows}
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2, default=_json_default))
    (out / "results.md").write_text(grid_markdown(rows, agent_name))
    return results


def _cell_text(row: dict[str, Any]) -> str:
    if row["success"]:
        return f"ok ({row['final_angle_deg']:.1f}°, {row['max_edge_slip_mm']:.1f} mm)"
    return f"**{row['kind']}** ({row['final_angle_deg']:.1f}°)"


def grid_markdown(rows: list[dict[str, Any]], agent_name: str) -> str:
    """Item 1 as a block x offset x direction by friction table; item 3 as one line per episode."""
    lines = [f"# Issue 12's grids with `{agent_name}` (seed 0 per cell)\n",
             "Item 1: the true friction per column, the agent told its preset's; each cell: the outcome "
             "(final angle, largest edge slip).\n",
             "| block, finger offset, direction | " + " | ".join(f"μ = {mu}" for mu in GRID_FRICTIONS) + " |",
             "|---|" + "---|" * len(GRID_FRICTIONS)]
    item1 = [r for r in rows if r["item"] == 1]
    keys = list(dict.fromkeys((r["task"], r["finger_offset"], r["tilt_direction"]) for r in item1))
    for task, offset, direction in keys:
        cells = {r["perturbation"]["friction"]: r for r in item1
                 if (r["task"], r["finger_offset"], r["tilt_direction"]) == (task, offset, direction)}
        lines.append(f"| {task}, {1e3 * offset:+.2f} mm, {direction} | "
                     + " | ".join(_cell_text(cells[mu]) for mu in GRID_FRICTIONS) + " |")
    ok = sum(r["success"] for r in item1)
    lines += ["", f"Item 1: {ok} of {len(item1)} cells succeed.", "",
              "Item 3: targets at the task's friction; the table ±3 mm at the 60° target, at the task's friction "
              "and at μ 0.4.\n", "| block | target (°) | perturbation | outcome |", "|---|---|---|---|"]
    for r in (r for r in rows if r["item"] == 3):
        lines.append(f"| {r['task']} | {r.get('target_angle_deg', 60.0):.0f} | {r.get('perturbation', {})} | "
                     f"{_cell_text(r)} |")
    return "\n".join(lines) + "\n"


def feasibility_table(frictions: Sequence[float] = (0.34, 0.4, 0.6, 1.0),
                      angles_deg: Sequence[float] = (0.0, 2.0, 5.0, 15.0, 30.0, 45.0, 60.0)) -> str:
    """:func:`least_push_to_hold` for the heavy block at finger +5 mm and at its preset's +10 mm, as markdown:
    within the seal's real limits and within the 80 % the agent plans with; 0.34 is ``qp_robust``'s cones
    (told 0.4, less its 15 % margin)."""
    lines = ["| heavy, finger | friction | seal | " + " | ".join(f"{a:.0f}°" for a in angles_deg) + " |",
             "|---|---|---|" + "---|" * len(angles_deg)]
    for offset in (0.005, 0.01):
        env = gym.make(ENV_ID, task="heavy", finger_offset=offset)
        task = env.unwrapped.task
        env.close()
        for mu in frictions:
            for reserve, label in ((0.0, "limits"), (0.2, "80 %")):
                pushes = [least_push_to_hold(task, mu, a, reserve) for a in angles_deg]
                lines.append(f"| +{offset * 1e3:.0f} mm | {mu:.2f} | {label} | "
                             + " | ".join(f"{p:.1f} N" for p in pushes) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="Issue 12's grids (items 1 and 3) with one agent.")
    parser.add_argument("--out", type=Path, help="where the grids' results go")
    parser.add_argument("--agent", default="qp_robust")
    parser.add_argument("--feasibility", action="store_true",
                        help="print instead the least push that holds the heavy block tilted within the seal (statics)")
    args = parser.parse_args()
    if args.feasibility:
        print(feasibility_table())
    elif args.out is None:
        parser.error("--out is required for the grids")
    else:
        print(grid_markdown(run_grids(args.out, args.agent)["cells"], args.agent))
