"""The paper's figures from a suite's episodes: Fig. 3 (angles), Fig. 4 and 5 (contact wrenches), step times.

Each function takes the episodes (with their traces) of :func:`agents.experiments.paper.run_paper_suite`
by scenario name and writes PNGs (matplotlib's Agg backend, no display needed).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from agents.experiments.paper import PAPER_CALIBRATION_ERRORS


def _save(fig: Any, path: Path, tight: bool = False) -> Path:
    """Write ``fig`` to ``path`` (120 dpi) and close it; ``tight``: lay it out tightly first."""
    import matplotlib.pyplot as plt

    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _legend_below(fig: Any, axis: Any) -> None:
    """One legend for a grid of panels, below them, where it covers no curve; then the layout (title above)."""
    handles, labels = axis.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 0.95))  # room for the legend below and the title above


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
            wrench = np.array(episode_runs[0]["trace"]["contact_wrench"])
            wrench[:, 3:] *= 1e3
            color = "tab:blue" if "-2 mm" in name else "tab:red"
            for k, axis in enumerate(axes.flat):
                axis.plot(wrench[:, k], styles[name.split()[0]], color=color, label=name)
        for k, axis in enumerate(axes.flat):
            axis.set(ylabel=labels[k], xlabel="time step" if k >= 3 else None)
        _legend_below(fig, axes.flat[0])
        fig.suptitle("contact wrench, closed loop (QP agent) against open loop (light block; "
                     "the paper's -2 mm is our table +2 mm)")
        written.append(_save(fig, out / "fig5_open_loop_wrenches.png"))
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
        written.append(_save(fig, out / "point_finger_mechanics.png", tight=True))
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
        # the three angles nearly coincide: each its own line style, marker and width so all stay visible
        styles = {"desired": {"color": "k", "linestyle": ":", "linewidth": 2.5},
                  "actual": {"color": "tab:blue", "linestyle": "-", "linewidth": 1.2},
                  "estimated": {"color": "tab:orange", "linestyle": "--", "marker": "o", "markersize": 3,
                                "markevery": 5, "linewidth": 1.0}}
        for label in ("desired", "actual", "estimated"):
            if all(label in v for v in series):
                steps = np.arange(n) - (1 if label == "estimated" else 0)  # estimates: before the step
                ax.plot(steps, np.mean([v[label][:n] for v in series], axis=0), label=label, **styles[label])
        ax.set(xlabel="time step", ylabel="angle (deg)", title="light block: mean over episodes")
        ax.legend()
        error_labels = {"estimation error": ("actual - estimated", "-", "tab:orange"),
                        "execution error": ("actual - desired", "--", "tab:blue")}
        for label, (meaning, style, color) in error_labels.items():
            if all(label in v for v in series):
                ax_err.plot(np.mean([v[label][:n] for v in series], axis=0), style, color=color,
                            label=f"{label} ({meaning})")
        ax_err.axhline(0.0, color="0.6", linewidth=0.8)
        ax_err.set(xlabel="time step", ylabel="angle error (deg)", title="errors (mean over episodes)")
        ax_err.legend(fontsize=8)
        written.append(_save(fig, out / "fig3_angles.png", tight=True))
    wrench_runs = {"nominal": nominal, **{name: episodes.get(f"light, {name}", [])
                                          for name in PAPER_CALIBRATION_ERRORS}}
    if any(wrench_runs.values()):
        fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
        labels = ("Fx (N)", "Fy (N)", "Fz (N)", "Tx (N mm)", "Ty (N mm)", "Tz (N mm)")
        for name, runs in wrench_runs.items():
            if not runs:
                continue
            wrench = np.array(runs[0]["trace"]["contact_wrench"])
            wrench[:, 3:] *= 1e3
            for k, axis in enumerate(axes.flat):
                axis.plot(wrench[:, k], label=name)
        for k, axis in enumerate(axes.flat):
            axis.set(ylabel=labels[k], xlabel="time step" if k >= 3 else None)
        _legend_below(fig, axes.flat[0])
        fig.suptitle("the cup's contact wrench on the block under calibration errors (light block, QP agent)")
        written.append(_save(fig, out / "fig4_contact_wrenches.png"))
    times = np.array([1e3 * t for runs in episodes.values() for e in runs for t in e["trace"]["act_time"]])
    if times.size:
        # a few slow steps (the machine's load) reach tens of ms: log bins and a log axis keep the bulk readable
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        low, high = max(float(times.min()), 1e-3), max(float(times.max()), 2e-3)
        ax.hist(times, bins=np.geomspace(low, high * 1.0001, 60))
        ax.set_xscale("log")
        for q, style in ((50, "--"), (95, ":")):
            value = float(np.percentile(times, q))
            ax.axvline(value, color="k", linestyle=style, label=f"{'median' if q == 50 else 'p95'} {value:.3f} ms")
        ax.set(xlabel="act() time (ms, log scale)", ylabel="steps",
               title=f"controller step time ({times.size} steps, max {high:.1f} ms)")
        ax.legend(fontsize=8)
        written.append(_save(fig, out / "step_times.png", tight=True))
    return written


