"""The paper's experiments (Sec. 7.4): scenario lists, baseline suites, the paper's numbers, the figures.

``run_paper_suite`` is ``evaluate --suite paper``: the QP agent (or any registry agent)
on the light and heavy blocks, under the calibration errors of Fig. 4 and at the seven
finger positions of the paper's video for both tilt directions; then the comparison
rows, each with its own agent: the open-loop baseline under the same calibration
errors, the point finger at the offsets the mechanics pick (``docs/point_finger.md``)
and the large-deformation run. It writes ``results.json``, ``results.md`` and the
figures (:mod:`agents.experiments.figures`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)
from agents.registry import make_agent
from suction_gym.evaluation import markdown_table, run_episode, run_episodes, strip_traces, summarise_episodes
from suction_gym.evaluation.parallel import run_tasks
from suction_gym.evaluation.provenance import run_record
from suction_gym.evaluation.summary import format_failures
from suction_gym.tasks import load_task_config

ENV_ID = "suction_gym/BlockTilt-v0"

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


def open_loop_trace(table_z_offset: float, replay: str = "absolute", force_weight: float = 0.1,
                    terminate: bool = False, seed: int = 0) -> list[dict[str, float]]:
    """The open loop's episode on the light block under a table error, step by step (what its failure looks like).

    With ``terminate`` False the env's failure limits (edge slip, lift, fall) are lifted so
    that the run shows what the physics does after the failure point. Each row: step,
    true and planned angle (deg), edge slip and lift (mm), the cup's delivered and planned
    push Fz (N) and the table's normal force on each end of the pivot edge (N).
    """
    from agents.baselines.open_loop import OpenLoopAgent

    task = load_task_config("light")
    if not terminate:
        task = dataclasses.replace(task, failure=dataclasses.replace(
            task.failure, edge_slip=1.0, lift_height=1.0, fall_angle_margin_deg=170.0, off_axis_deg=170.0))
    env = gym.make("suction_gym/BlockTilt-v0", task=task, perturbation={"table_z_offset": table_z_offset})
    rows: list[dict[str, float]] = []

    def record(step: dict[str, Any]) -> None:
        info, planned = step["info"], step["agent"].info
        ends = info["edge_normal_forces"]
        rows.append({"step": step["step"], "angle_deg": math.degrees(info["object_angle"]),
                     "planned_angle_deg": math.degrees(planned["planned_angle"]),
                     "edge_slip_mm": 1e3 * info["edge_slip"], "edge_lift_mm": 1e3 * info["edge_lift"],
                     "push_n": float(info["contact_wrench"][2]),
                     "planned_push_n": float(planned["planned_forces"][8]),
                     "edge_normal_1_n": float(ends[0]), "edge_normal_2_n": float(ends[1]),
                     "failure": info["failure"] or ""})

    try:
        run_episode(env, OpenLoopAgent(replay=replay, force_weight=force_weight), seed, callback=record)
    finally:
        env.close()
    return rows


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



class BaselineRecorder:
    """The comparison rows' per-step quantities, as a :func:`~suction_gym.evaluation.run_episode` callback.

    Records the point finger's planned normal force (the agent's ``planned_finger_force``),
    the cup's bend from the agent's estimated displacement and the true bend the env
    reports (``info["cup_bend"]``, rad); its episode summary adds the cup's largest push.
    """

    def __call__(self, step: dict[str, Any]) -> None:
        trace, info = step["trace"], getattr(step["agent"], "info", {})
        force = info.get("planned_finger_force")
        if "planned_finger_force" in info:
            trace.setdefault("planned_finger_normal", []).append(math.nan if force is None else float(force[2]))
        X = info.get("estimated_displacement")
        if X is not None:
            trace.setdefault("bend_estimated_deg", []).append(float(np.rad2deg(np.linalg.norm(X[3:5]))))
        bend = _true_bend(step)
        if bend is not None:
            trace.setdefault("bend_true_deg", []).append(float(np.rad2deg(bend)))

    def episode_summary(self, trace: dict[str, list[Any]]) -> dict[str, Any]:
        """The largest push, the smallest planned finger force, plan failures and the largest bends."""
        out: dict[str, Any] = {"max_push_N": float(np.max(np.array(trace["contact_wrench"])[:, 2]))}
        if "planned_finger_normal" in trace:
            planned = np.array(trace["planned_finger_normal"])
            out["min_planned_finger_normal_N"] = float(np.nanmin(planned)) if np.isfinite(planned).any() else None
            out["plan_failures"] = int(np.sum(~np.isfinite(planned)))
        for key in ("bend_estimated_deg", "bend_true_deg"):
            if key in trace:
                out[f"max_{key}"] = float(np.max(trace[key]))
        return out


def _true_bend(step: dict[str, Any]) -> float | None:
    """The cup's true bend (rad) as the env reports it (``info["cup_bend"]``); None for an effector without a cup."""
    if step["env"].unwrapped.task.effector != "suction_cup":
        return None
    return float(step["info"]["cup_bend"])


#: Agents built in this process, by their spec: a worker reuses them across its tasks, as a serial run does.
_AGENTS: dict[tuple[str, str | None, str | None], Any] = {}


def _agent(agent: str, model: str | None, factory: Callable[[], Any] | None, calibration: Any = None,
           calibration_label: str | None = None) -> Any:
    """The agent of a task: the registry's ``agent`` (with ``model``, and its cup model from
    ``calibration`` when given) or ``factory()``, built once per process."""
    key = (agent, model, calibration_label if calibration is not None else None)
    if key not in _AGENTS:
        if factory is not None:
            _AGENTS[key] = factory()
        elif calibration is not None:
            _AGENTS[key] = make_agent(agent, model, calibration=calibration)
        else:
            _AGENTS[key] = make_agent(agent, model)
    return _AGENTS[key]


@dataclass(frozen=True)
class EpisodeTask:
    """One episode of one scenario of the suite: everything it needs, so it runs alike in any process."""

    scenario: str
    agent: str
    env_kwargs: dict[str, Any]
    seed: int
    target_angle_deg: float
    model: str | None = None
    factory: Callable[[], Any] | None = None
    baseline: bool = False  # record the comparison rows' quantities (BaselineRecorder)
    calibration: Any = None  # the data the agent's cup model is built from (None: its default)
    calibration_label: str | None = None


def run_episode_task(task: EpisodeTask) -> dict[str, Any]:
    """The episode of ``task`` (with its trace); a comparison row's also says its agent's planning time."""
    agent = _agent(task.agent, task.model, task.factory, task.calibration, task.calibration_label)
    env = gym.make(ENV_ID, target_angle_deg=task.target_angle_deg, **task.env_kwargs)
    try:
        episode = run_episodes(env, agent, [task.seed], BaselineRecorder() if task.baseline else None)[0]
    finally:
        env.close()
    plan = getattr(agent, "plan", None)
    if task.baseline and plan is not None and hasattr(plan, "planning_time"):
        episode["planning_time_s"] = float(plan.planning_time)
    return episode


def suite_tasks(scenarios: list[tuple[str, dict[str, Any]]], baselines: list[BaselineScenario], agent_name: str,
                model: str | None, episodes: int, seed: int, target_angle_deg: float) -> list[EpisodeTask]:
    """One task per scenario and episode seed: the agent's scenarios, then the comparison rows."""
    seeds = range(seed, seed + episodes)
    tasks = [EpisodeTask(name, agent_name, kwargs, s, target_angle_deg, model=model)
             for name, kwargs in scenarios for s in seeds]
    tasks += [EpisodeTask(b.name, b.agent, b.env_kwargs, s, target_angle_deg, factory=b.factory, baseline=True)
              for b in baselines for s in seeds]
    return tasks


def baseline_row(scenario: BaselineScenario, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """A comparison row's summary from its episodes."""
    row = summarise_episodes(runs, scenario.name)
    row.update(_baseline_row_extra(scenario, runs))
    return row


def _baseline_row_extra(scenario: BaselineScenario, runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"agent": scenario.agent, "note": scenario.note,
                           "max_push_N": float(max(e["max_push_N"] for e in runs))}
    for key in ("min_planned_finger_normal_N", "max_bend_estimated_deg", "max_bend_true_deg"):
        values = [e[key] for e in runs if e.get(key) is not None]
        if values:
            out[key] = float(min(values) if key.startswith("min") else max(values))
    if any("plan_failures" in e for e in runs):
        out["plan_failures"] = int(sum(e.get("plan_failures", 0) for e in runs))
    times = [e["planning_time_s"] for e in runs if "planning_time_s" in e]
    if times:
        out["planning_time_s"] = float(times[-1])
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
            f"{r['final_angle_mean_deg']:.2f} ± {r['final_angle_std_deg']:.2f} | {format_failures(r['failures'])} | "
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
        return float(np.mean([np.max(np.array(e["trace"]["contact_wrench"])[:, 2]) for e in runs]))
    return float(np.mean([e[key] for e in runs]))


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




def calibration_comparison(pairs: list[tuple[dict[str, Any], dict[str, Any]]], label: str) -> str:
    """Each scenario's row with the simulated rig's cup model beside its row with the model from ``label``."""
    lines = [f"| scenario | simulated rig: success | final angle (°) | {label}: success | final angle (°) | failures |",
             "|---|---|---|---|---|---|"]
    for sim, given in pairs:
        lines.append(
            f"| {sim['scenario']} | {sim['success_rate']:.0%} | {sim['final_angle_mean_deg']:.2f} ± "
            f"{sim['final_angle_std_deg']:.2f} | {given['success_rate']:.0%} | {given['final_angle_mean_deg']:.2f} ± "
            f"{given['final_angle_std_deg']:.2f} | {format_failures(sim['failures'])} / "
            f"{format_failures(given['failures'])} |")
    return "\n".join(lines) + "\n"


@dataclass
class SuiteReport:
    """What :func:`run_paper_suite` wrote and the tables it holds."""

    results: dict[str, Any]
    table: str
    comparison: str
    baseline_table: str = ""
    baseline_comparison: str = ""
    calibration_table: str = ""
    files: list[Path] = field(default_factory=list)


def select_scenarios(only: re.Pattern[str] | None, baselines: bool = True, target_angle_deg: float = 60.0
                     ) -> tuple[list[tuple[str, dict[str, Any]]], list[BaselineScenario]]:
    """The suite's scenarios and comparison rows whose name ``only`` matches (all without it)."""
    scenarios = [(n, k) for n, k in paper_suite() if only is None or only.search(n)]
    rows = [b for b in baseline_suite(target_angle_deg) if only is None or only.search(b.name)] if baselines else []
    return scenarios, rows


def run_paper_suite(agent_name: str, out: Path, episodes: int = 10, seed: int = 0, target_angle_deg: float = 60.0,
                    only: re.Pattern[str] | None = None, baselines: bool = True, model: str | None = None,
                    json_path: Path | None = None, calibration: Any = None,
                    calibration_label: str | None = None, ray: str | None = None,
                    workers: int | None = None) -> SuiteReport:
    """Every scenario of the suite (and, with ``baselines``, the comparison rows): results, tables, figures.

    Episodes use seeds ``seed, seed + 1, ...``; ``only`` keeps the scenarios and rows
    whose name it matches. Writes ``results.json``, ``results.md`` and the figures into
    ``out`` (and the JSON to ``json_path`` too when given). With ``calibration`` (a
    :class:`~suction_gym.calibration.dataset.CalibrationDataset`, e.g. the real cup's),
    the suite's scenarios run a second time with the agent's cup model built from it,
    as rows ``"<scenario> [cup model: <calibration_label>]"``, and
    :func:`calibration_comparison` tables them beside the simulated rig's model.
    Every episode is a task of its own (:func:`run_episode_task`), run serially or on
    Ray (``ray`` "local" or a cluster address, ``workers`` CPUs of a local Ray;
    :func:`suction_gym.evaluation.parallel.run_tasks`): the results are the same.
    """
    from agents.experiments.figures import baseline_figures, suite_figures

    scenarios, comparison_rows = select_scenarios(only, baselines, target_angle_deg)
    if not scenarios and not comparison_rows:
        raise ValueError(f"no scenario of the paper suite matches {only.pattern if only else None!r}")
    agent = _agent(agent_name, model, None) if scenarios else None  # a bad agent or model fails here, first
    # where the results come from, taken before anything runs: commit, checkout state, command, configs
    record = run_record({"suite": "paper", "agent": agent_name, "model": model,
                         "agent_config": getattr(agent, "config", None), "episodes": episodes, "seed": seed,
                         "target_angle_deg": target_angle_deg, "only": only.pattern if only else None,
                         "baselines": baselines, "calibration": calibration_label if calibration is not None else None,
                         "tasks": {name: load_task_config(name) for name in ("light", "heavy")}})
    out.mkdir(parents=True, exist_ok=True)
    label = calibration_label or "given data"
    with_calibration = calibration is not None and bool(scenarios)
    tasks = suite_tasks(scenarios, comparison_rows, agent_name, model, episodes, seed, target_angle_deg)
    suffix = f" [cup model: {label}]"
    if with_calibration:
        tasks += [dataclasses.replace(t, scenario=t.scenario + suffix, calibration=calibration,
                                      calibration_label=label)
                  for t in suite_tasks(scenarios, [], agent_name, model, episodes, seed, target_angle_deg)]
    episodes_run = run_tasks(run_episode_task, tasks, ray=ray, workers=workers, desc=f"suite paper ({agent_name})",
                             unit="episode")
    grouped: dict[str, list[dict[str, Any]]] = {}
    for task, episode in zip(tasks, episodes_run, strict=True):
        grouped.setdefault(task.scenario, []).append(episode)
    names = [name for name, _ in scenarios] + ([name + suffix for name, _ in scenarios] if with_calibration else [])
    runs_by_name = {name: grouped[name] for name in names}
    rows = [summarise_episodes(runs_by_name[name], name) for name in names]
    baseline_runs = {b.name: grouped[b.name] for b in comparison_rows}
    baseline_rows = [baseline_row(b, baseline_runs[b.name]) for b in comparison_rows]
    calibration_rows: list[tuple[dict[str, Any], dict[str, Any]]] = []
    if with_calibration:
        by_name = {row["scenario"]: row for row in rows}
        calibration_rows = [(by_name[name], by_name[name + suffix]) for name, _ in scenarios]
    results: dict[str, Any] = {"suite": "paper", "agent": agent_name, "provenance": record, "rows": rows,
                               "episodes": {name: strip_traces(runs) for name, runs in runs_by_name.items()}}
    if calibration_rows:
        results["calibration"] = {"label": label, "samples": len(calibration),
                                  "metadata": dict(calibration.metadata)}
    if comparison_rows:
        results["baseline_rows"] = baseline_rows
        results["baseline_episodes"] = {name: strip_traces(runs) for name, runs in baseline_runs.items()}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    main_runs = {name: runs_by_name[name] for name, _ in scenarios}
    report = SuiteReport(results, markdown_table(rows) if rows else "", paper_comparison(main_runs))
    text = report.table + "\nThe paper's figures beside ours:\n\n" + report.comparison
    if calibration_rows:
        report.calibration_table = calibration_comparison(calibration_rows, label)
        text += ("\nThe agent's cup model from the simulated rig beside the one from " + label + ":\n\n"
                 + report.calibration_table)
    all_runs = {**runs_by_name, **baseline_runs}
    if comparison_rows:
        report.baseline_table = baseline_table(baseline_rows)
        report.baseline_comparison = baseline_comparison(all_runs, baseline_rows)
        text += ("\nThe paper's comparisons (Sec. 7.4): open loop, point finger, large deformation "
                 "(`docs/baselines.md`, `docs/point_finger.md`):\n\n" + report.baseline_table
                 + "\nThe open loop beside the paper's:\n\n" + report.baseline_comparison)
    (out / "results.md").write_text(text)
    report.files = [out / "results.json", out / "results.md"]
    if json_path is not None:
        json_path.write_text(json.dumps(results, indent=2))
        report.files.append(json_path)
    report.files += suite_figures(out, main_runs)
    if comparison_rows:
        report.files += baseline_figures(out, all_runs, baseline_rows)
    return report
