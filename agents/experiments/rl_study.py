"""RL study: pure SAC from scratch, the base agent, and residual SAC on a mis-modelled task distribution.

The task distribution is one where the base agent's model is wrong (the light block):
cup stiffness 0.5-1.5x the fitted law, table height +-3 mm, block mass 0.1-1.2 kg,
friction 0.5-1.0, F/T bias up to 0.3 N and 5 N mm per axis. For several seeds, pure
SAC (from scratch) and residual SAC (on the base agent, zero-initialised actor, critic
burn-in) train on it; every ``--eval-every`` env steps the current policy runs
deterministically on the same fixed evaluation episodes (same seeds, so the same drawn
perturbations for every method and point) and the success rate and final angle error
are recorded against env steps. The base agent runs on the same episodes. At the end
the final policies and the base agent also run on the nominal task (no perturbation,
F/T noise only).

The study writes ``<out>/rl_study.json`` (all numbers and settings), ``rl_study.md`` (tables
and the summary) and ``rl_study.png`` (curves). The defaults run in under an hour on
the 2-core machine; scale up with ``--seeds``, ``--residual-steps``, ``--scratch-steps``,
``--eval-episodes`` and ``--net-arch 256,256`` (the shipped training configs' size).
The command line is :mod:`agents.experiments.cli.study_rl` (``python scripts/study_rl.py``).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import platform
import shutil
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from suction_gym.evaluation import run_episodes, strip_traces, summarise_episodes

ENV_ID = "suction_gym/BlockTilt-v0"
LIGHT_MASS = 0.108  # kg, the light block's nominal mass
#: The mis-modelled distribution (perturbation keys of suction_gym.Perturbation).
STUDY_RANGES: dict[str, Any] = {
    "cup_stiffness_scale": [0.5, 1.5],
    "table_z_offset": [-0.003, 0.003],
    "mass_scale": [round(0.1 / LIGHT_MASS, 4), round(1.2 / LIGHT_MASS, 4)],
    "friction": [0.5, 1.0],
    "ft_bias": [[-0.3, -0.3, -0.3, -0.005, -0.005, -0.005], [0.3, 0.3, 0.3, 0.005, 0.005, 0.005]],
}
EVAL_SEED = 700_000  # evaluation episodes: seeds EVAL_SEED + i (training envs use the run seed); --eval-seed
NOMINAL_SEED = 800_000
METHODS = ("scratch", "residual")
#: The shipped training configs, in the checkout (``configs/train``; not part of the installed package).
TRAIN_CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "train"
LABELS = {"scratch": "SAC from scratch", "residual": "residual SAC", "base": "base agent"}



# ---------------------------------------------------------------------- evaluation
def evaluate(agent: Any, env: Any, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Deterministic episodes of ``agent`` on ``env``, one per seed, without their traces."""
    return strip_traces(run_episodes(env, agent, seeds))

def _env(randomize: dict[str, Any] | None) -> Any:
    import gymnasium as gym

    import suction_gym  # noqa: F401  (registers the environments)

    return gym.make(ENV_ID, task="light", randomize=randomize or None)


def _study_eval_callback(make_agent: Callable[[Any], Any], seeds: Sequence[int], every: int, label: str) -> Any:
    """An SB3 callback evaluating the current policy on the fixed episodes every ``every`` steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StudyEval(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.env = _env(STUDY_RANGES)
            self.curve: list[dict[str, Any]] = []
            self.eval_time = 0.0

        def _evaluate(self) -> None:
            if self.curve and self.curve[-1]["steps"] == self.num_timesteps:
                return
            start = time.perf_counter()
            episodes = evaluate(make_agent(self.model), self.env, seeds)
            self.eval_time += time.perf_counter() - start
            self.curve.append({"steps": int(self.num_timesteps), **summarise_episodes(episodes),
                               "successes": [e["success"] for e in episodes]})
            point = self.curve[-1]
            print(f"{label} step {self.num_timesteps}: success {point['success_rate']:.0%}, "
                  f"final error {point['final_error_deg_mean']:.2f} deg", flush=True)

        def _on_training_start(self) -> None:
            self._evaluate()

        def _on_step(self) -> bool:
            if self.num_timesteps % every == 0:
                self._evaluate()
            return True

        def _on_training_end(self) -> None:
            self._evaluate()

    return StudyEval()


# ---------------------------------------------------------------------- jobs
def study_config(method: str, seed: int, settings: dict[str, Any]) -> Any:
    """The training config of one run: the shipped YAML with the study's overrides."""
    from agents.rl.train import train_config_from_dict
    from suction_gym.config import load_yaml, merge

    default = TRAIN_CONFIGS / ("residual_sac.yaml" if method == "residual" else "sac.yaml")
    data = load_yaml(settings[f"{method}_config"] or default)
    steps = settings["residual_steps"] if method == "residual" else settings["scratch_steps"]
    override: dict[str, Any] = {
        "n_timesteps": steps,
        "seed": seed,
        "eval": {"freq": 0},
        "checkpoint_freq": 0,
        "log_interval": 1000,
        "policy_kwargs": {"net_arch": settings["net_arch"]},
        "hyperparams": {"buffer_size": max(steps, 1000), "batch_size": settings["batch_size"],
                        "learning_starts": settings["learning_starts"]},
    }
    data = merge(data, override)
    data["env"] = {"id": ENV_ID, "kwargs": {"task": "light"}, "randomize": STUDY_RANGES}
    if method == "residual":
        data["residual"] = {**data.get("residual", {}), "base": settings["base"], "alpha": settings["alpha"],
                            "burn_in_steps": settings["burn_in_steps"]}
    return train_config_from_dict(data, where=f"study {method}")


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One run of the study (a process of its own when --workers > 1)."""
    import torch as th

    th.set_num_threads(1)
    from agents.rl.policy_agent import PolicyAgent
    from agents.rl.residual import make_base_agent
    from agents.rl.train import train

    settings, method, seed = job["settings"], job["method"], job["seed"]
    eval_seeds = [settings["eval_seed"] + i for i in range(settings["eval_episodes"])]
    nominal_seeds = [NOMINAL_SEED + i for i in range(settings["nominal_episodes"])]
    start = time.perf_counter()
    if method == "base":
        base = make_base_agent(settings["base"])
        dist = evaluate(base, _env(STUDY_RANGES), eval_seeds)
        nominal = evaluate(base, _env(None), nominal_seeds)
        return {"method": "base", "seed": None, "distribution": summarise_episodes(dist),
                "nominal": summarise_episodes(nominal), "episodes": dist, "nominal_episodes": nominal,
                "time_s": time.perf_counter() - start}

    config = study_config(method, seed, settings)
    run_dir = Path(settings["runs_dir"]) / f"{method}_s{seed}"
    if run_dir.exists():
        shutil.rmtree(run_dir)  # the study's own run from before
    eval_base = make_base_agent(settings["base"]) if method == "residual" else None
    alpha = settings["alpha"] if method == "residual" else 0.0

    def make_agent(model: Any) -> PolicyAgent:
        return PolicyAgent(model, model.get_vec_normalize_env(), base=eval_base, alpha=alpha, name=method)

    callback = _study_eval_callback(make_agent, eval_seeds, settings["eval_every"], f"{method} seed {seed}")
    model = train(config, run_dir, progress=settings["progress"], callbacks=[callback])
    final_agent = make_agent(model)
    nominal = evaluate(final_agent, _env(None), nominal_seeds)
    total = time.perf_counter() - start
    return {"method": method, "seed": seed, "curve": callback.curve, "nominal": summarise_episodes(nominal),
            "nominal_episodes": nominal, "time_s": total, "eval_time_s": callback.eval_time,
            "train_steps_per_s": model.num_timesteps / max(total - callback.eval_time, 1e-9),
            "run_dir": str(run_dir)}


# ---------------------------------------------------------------------- aggregation and report
def aggregate(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Seed means and spreads of each method's curve, at the common evaluation steps."""
    out: dict[str, Any] = {}
    for method in METHODS:
        runs = [r for r in results if r["method"] == method]
        if not runs:
            continue
        steps = sorted(set.intersection(*[{p["steps"] for p in r["curve"]} for r in runs]))
        rows = []
        for s in steps:
            points = [next(p for p in r["curve"] if p["steps"] == s) for r in runs]
            success = np.array([p["success_rate"] for p in points])
            error = np.array([p["final_error_deg_mean"] for p in points])
            rows.append({"steps": s, "success_mean": float(success.mean()), "success_std": float(success.std()),
                         "success_min": float(success.min()), "success_max": float(success.max()),
                         "error_mean": float(error.mean()), "error_std": float(error.std()),
                         "error_min": float(error.min()), "error_max": float(error.max())})
        nominal = np.array([r["nominal"]["success_rate"] for r in runs])
        nominal_error = np.array([r["nominal"]["final_error_deg_mean"] for r in runs])
        out[method] = {"seeds": [r["seed"] for r in runs], "curve": rows,
                       "nominal_success_mean": float(nominal.mean()), "nominal_success_min": float(nominal.min()),
                       "nominal_error_mean": float(nominal_error.mean()),
                       "steps_per_s": float(np.mean([r["train_steps_per_s"] for r in runs]))}
    return out


def first_reaching(curve: list[dict[str, Any]], level: float) -> int | None:
    """The first evaluated step at which the seed-mean success reaches ``level``."""
    for row in curve:
        if row["success_mean"] >= level - 1e-12:
            return int(row["steps"])
    return None


def verdicts(agg: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """The study's questions, answered from the numbers."""
    v: dict[str, Any] = {}
    base_success = base["distribution"]["success_rate"]
    res, scratch = agg.get("residual"), agg.get("scratch")
    if res:
        start, end = res["curve"][0], res["curve"][-1]
        v["residual_start_success"] = start["success_mean"]
        v["residual_start_equals_base"] = abs(start["success_mean"] - base_success) < 1e-12 and \
            abs(start["error_mean"] - base["distribution"]["final_error_deg_mean"]) < 1e-9
        v["residual_final_success"] = end["success_mean"]
        v["residual_final_min_over_seeds"] = end["success_min"]
        v["residual_above_base"] = end["success_mean"] > base_success
        v["residual_every_seed_above_base"] = end["success_min"] > base_success
        v["residual_nominal_not_below_base"] = res["nominal_success_min"] >= base["nominal"]["success_rate"]
        v["residual_steps"] = end["steps"]
    if scratch:
        v["scratch_final_success"] = scratch["curve"][-1]["success_mean"]
        v["scratch_steps"] = scratch["curve"][-1]["steps"]
        v["scratch_steps_to_base_level"] = first_reaching(scratch["curve"], base_success)
    if res and scratch:
        target = res["curve"][-1]["success_mean"]
        res_steps = first_reaching(res["curve"], target)
        scratch_steps = first_reaching(scratch["curve"], target)
        v["residual_level"] = target
        v["residual_steps_to_its_level"] = res_steps
        v["scratch_steps_to_residual_level"] = scratch_steps
        if res_steps and scratch_steps:
            v["step_ratio"] = scratch_steps / res_steps
        elif res_steps and scratch_steps is None:
            v["step_ratio_lower_bound"] = v["scratch_steps"] / res_steps
    return v


def plot(agg: dict[str, Any], base: dict[str, Any], path: Path, title: str) -> None:
    """Success rate and final angle error against env steps; seed mean and min-max band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {"scratch": "tab:red", "residual": "tab:blue"}
    for method, data in agg.items():
        steps = np.array([r["steps"] for r in data["curve"]]) / 1000.0
        for ax, key, scale in ((axes[0], "success", 100.0), (axes[1], "error", 1.0)):
            mean = np.array([r[f"{key}_mean"] for r in data["curve"]]) * scale
            low = np.array([r[f"{key}_min"] for r in data["curve"]]) * scale
            high = np.array([r[f"{key}_max"] for r in data["curve"]]) * scale
            ax.plot(steps, mean, "o-", color=colors[method], ms=3,
                    label=f"{LABELS[method]} ({len(data['seeds'])} seeds)")
            ax.fill_between(steps, low, high, color=colors[method], alpha=0.15)
    axes[0].axhline(100.0 * base["distribution"]["success_rate"], color="k", ls="--", label=LABELS["base"])
    axes[1].axhline(base["distribution"]["final_error_deg_mean"], color="k", ls="--", label=LABELS["base"])
    axes[0].set_ylabel("success rate (%)")
    axes[0].set_ylim(-3, 103)
    axes[1].set_ylabel("mean |final angle - 60°| (°)")
    axes[1].set_yscale("log")
    for ax in axes:
        ax.set_xlabel("training env steps (thousands)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fmt_steps(steps: int | None) -> str:
    return "never" if steps is None else f"{steps:,}"


def markdown(report: dict[str, Any]) -> str:
    """The study's Markdown page."""
    s, agg, base, v = report["settings"], report["aggregate"], report["base"], report["verdicts"]
    command = report["command"]
    for note in report.get("notes", []):
        command = command.replace(note, "...")
    lines = ["# RL study: residual SAC against SAC from scratch and the base agent", ""]
    if s["base"] != "qp":
        lines += [f"> **Base agent: `{s['base']}`, not the paper's QP agent.** "
                  f"{report.get('base_note', '')}", ""]
    ranges = STUDY_RANGES
    lines += [
        f"Generated by `python scripts/study_rl.py {command}` on {report['date']} at commit "
        f"`{(report['git'].get('commit') or 'unknown')[:10]}` "
        f"({report['wall_time_min']:.1f} min wall time, {s['workers']} worker process(es), "
        f"2 shared cores). Raw numbers: [`rl_study.json`](rl_study.json).",
        "",
        "**Task distribution** (light block, 76.8 mm, 0.108 kg nominal; the base agent knows only the nominal "
        f"task): cup stiffness {ranges['cup_stiffness_scale'][0]}-{ranges['cup_stiffness_scale'][1]}x, "
        f"table height ±{1e3 * ranges['table_z_offset'][1]:.0f} mm, block mass "
        f"{LIGHT_MASS * ranges['mass_scale'][0]:.2f}-{LIGHT_MASS * ranges['mass_scale'][1]:.2f} kg, friction "
        f"{ranges['friction'][0]}-{ranges['friction'][1]}, F/T bias up to ±{ranges['ft_bias'][1][0]} N and "
        f"±{1e3 * ranges['ft_bias'][1][3]:.0f} N mm per axis, all drawn uniformly per episode.",
        "",
        f"**Methods**: base agent `{s['base']}`; SAC from scratch (`configs/train/sac.yaml`); residual SAC "
        f"(`configs/train/residual_sac.yaml`: action clip(a_base + {s['alpha']} a_res, -1, 1), base action in "
        f"the observation, zero-initialised actor, {s['burn_in_steps']:,}-step critic burn-in on "
        + ("transitions of the base agent plus the untrained residual's zero-mean exploration"
           if report.get("burn_in_explore") else "transitions of the base agent alone")
        + f"). Both SAC variants with net_arch {s['net_arch']}, batch {s['batch_size']}, one gradient "
        f"step per env step, observation normalisation, learning_starts {s['learning_starts']}; seeds "
        f"{s['seeds']}. Every {s['eval_every']:,} env steps the current policy runs deterministically on the "
        f"same {s['eval_episodes']} evaluation episodes (fixed seeds, so the same drawn perturbations for every "
        f"method, seed and point); the base agent runs on the same episodes. Success: the reference finished, "
        "final angle within 3° of 60°, no failure. Final angle error: |final angle - 60°|, failed episodes "
        "included (a block that slipped flat counts ~60°).",
        "",
        "![RL study](rl_study.png)",
        "",
        "## Summary",
        "",
    ]
    bd = base["distribution"]
    lines.append(f"- Base agent on the distribution: **{bd['success_rate']:.0%}** success, mean final error "
                 f"{bd['final_error_deg_mean']:.1f}° (median {bd['final_error_deg_median']:.2f}°); failures "
                 f"{bd['failures'] or 'none'}.")
    if "residual_final_success" in v:
        lines.append(
            f"- Residual SAC starts at the base agent's level (step 0: {v['residual_start_success']:.0%}; "
            f"identical episodes: {'yes' if v['residual_start_equals_base'] else 'NO'}) and ends at "
            f"**{v['residual_final_success']:.0%}** after {v['residual_steps']:,} steps (worst seed "
            f"{v['residual_final_min_over_seeds']:.0%}): "
            + ("above the base agent on every seed." if v["residual_every_seed_above_base"] else
               "above the base agent on the seed mean, not on every seed." if v["residual_above_base"] else
               "**not above the base agent**."))
        lines.append(
            f"- Nominal task (no perturbation, F/T noise only, {s['nominal_episodes']} episodes): base "
            f"{base['nominal']['success_rate']:.0%}, residual SAC {agg['residual']['nominal_success_mean']:.0%} "
            f"(worst seed {agg['residual']['nominal_success_min']:.0%}): "
            + ("never below the base agent." if v["residual_nominal_not_below_base"] else
               "**below the base agent on some seed**."))
    if "scratch_final_success" in v:
        lines.append(
            f"- SAC from scratch: {v['scratch_final_success']:.0%} after {v['scratch_steps']:,} steps; "
            f"reaches the base agent's level: {_fmt_steps(v['scratch_steps_to_base_level'])}"
            + (" steps." if v["scratch_steps_to_base_level"] else f" within {v['scratch_steps']:,} steps."))
    if "step_ratio" in v:
        lines.append(f"- Steps to the residual agent's final level ({v['residual_level']:.0%}): residual "
                     f"{v['residual_steps_to_its_level']:,}, from scratch {v['scratch_steps_to_residual_level']:,}: "
                     f"ratio **{v['step_ratio']:.1f}x**.")
    elif v.get("residual_steps_to_its_level") == 0:
        lines.append(f"- The residual agent's final level ({v['residual_level']:.0%}) is its starting (the base "
                     f"agent's) level: no step ratio; from scratch reaches it at "
                     f"{_fmt_steps(v['scratch_steps_to_residual_level'])} steps.")
    elif "step_ratio_lower_bound" in v:
        lines.append(f"- Steps to the residual agent's final level ({v['residual_level']:.0%}): residual "
                     f"{v['residual_steps_to_its_level']:,}, from scratch not within {v['scratch_steps']:,}: "
                     f"ratio **> {v['step_ratio_lower_bound']:.1f}x** (a lower bound: the from-scratch budget "
                     "ran out).")
    lines += ["", "## Learning curves (seed mean ± std; worst seed in brackets)", "",
              "| method | env steps | success | final angle error (°) |", "|---|---:|---:|---:|",
              f"| base agent | - | {bd['success_rate']:.0%} | {bd['final_error_deg_mean']:.2f} |"]
    for method in METHODS:
        if method not in agg:
            continue
        for row in agg[method]["curve"]:
            lines.append(f"| {LABELS[method]} | {row['steps']:,} | {row['success_mean']:.0%} ± "
                         f"{row['success_std']:.0%} [{row['success_min']:.0%}] | {row['error_mean']:.2f} ± "
                         f"{row['error_std']:.2f} |")
    lines += ["", "## Nominal task (final policies)", "",
              "| method | success (mean over seeds) | worst seed | final angle error (°) |", "|---|---:|---:|---:|",
              f"| base agent | {base['nominal']['success_rate']:.0%} | - | "
              f"{base['nominal']['final_error_deg_mean']:.2f} |"]
    for method in METHODS:
        if method in agg:
            a = agg[method]
            lines.append(f"| {LABELS[method]} | {a['nominal_success_mean']:.0%} | {a['nominal_success_min']:.0%} | "
                         f"{a['nominal_error_mean']:.2f} |")
    if report.get("reused"):
        check = ("identical" if report.get("reused_base_episodes_identical") else
                 "**different: the reused runs may be out of date**")
        lines += ["", f"Runs taken from an earlier study with the same settings (`--reuse`, their time not in the "
                      f"wall time above): {', '.join(report['reused'])}. The base agent's {s['eval_episodes']} "
                      f"evaluation episodes in both studies: {check}."]
    if report.get("notes"):
        lines += ["", "## Notes", ""] + [f"- {note}" for note in report["notes"]]
    lines += ["", "## Cost and scaling", ""]
    for method in METHODS:
        if method in agg:
            lines.append(f"- {LABELS[method]}: {agg[method]['steps_per_s']:.0f} training env steps/s per process "
                         "(environment, base agent and one SAC gradient step per env step).")
    lines += [
        f"- Whole study: {report['wall_time_min']:.1f} min with {s['workers']} worker(s).",
        "- To scale up: more seeds (`--seeds 0 1 2 3 4`), longer runs (`--residual-steps`, `--scratch-steps`; "
        "the shipped configs train 100 k residual and 300 k from-scratch steps), more evaluation episodes "
        "(`--eval-episodes 100`), the configs' 256x256 networks (`--net-arch 256,256`, about 4x the gradient "
        "cost here) and more worker processes on a larger machine (`--workers`). Cost is linear in each.",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------- main
#: The evaluation settings a run's curve depends on, besides its resolved training config.
_EVAL_KEYS = ("eval_every", "eval_episodes", "eval_seed", "nominal_episodes", "ranges")


def _reusable(earlier: dict[str, Any], method: str, seed: int | None,
              settings: dict[str, Any]) -> dict[str, Any] | None:
    """A run of an earlier report with the same method, seed, evaluation and resolved training config.

    The earlier report's ``<method>_config`` is resolved for its first seed, so the
    current config is resolved for that seed too before comparing; the base agent
    always reruns (and is compared, see ``reused_base_episodes_identical``).
    """
    if method not in METHODS or f"{method}_config" not in earlier:
        return None
    old = earlier.get("settings", {})
    if any(json.dumps(old.get(k)) != json.dumps(settings.get(k)) for k in _EVAL_KEYS):
        return None
    current = study_config(method, old["seeds"][0], settings).to_dict()
    if json.dumps(current, sort_keys=True, default=str) != json.dumps(earlier[f"{method}_config"], sort_keys=True,
                                                                      default=str):
        return None
    return next((r for r in earlier.get("runs", []) if r["method"] == method and r["seed"] == seed), None)


def _git_state() -> dict[str, Any]:
    """The checkout's commit and whether the agents' files differ from it (for the record)."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "agents", "suction_gym", "configs"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None}
    return {"commit": commit, "changed": [line[3:] for line in dirty if line.strip()]}



# ---------------------------------------------------------------------- the study
def study_settings(base: str = "qp", seeds: Sequence[int] = (0, 1, 2), residual_steps: int = 12_000,
                   scratch_steps: int = 36_000, eval_every: int = 3_000, eval_episodes: int = 30,
                   eval_seed: int = EVAL_SEED, nominal_episodes: int = 5, alpha: float = 0.1,
                   burn_in_steps: int = 2_000, learning_starts: int = 500, net_arch: Sequence[int] = (64, 64),
                   batch_size: int = 128, workers: int = 1, runs_dir: str = "outputs/rl_study",
                   progress: bool = False, residual_config: str | None = None,
                   scratch_config: str | None = None) -> dict[str, Any]:
    """The study's settings (recorded in its report; the command line's defaults)."""
    return {
        "base": base, "seeds": list(seeds), "residual_steps": residual_steps,
        "scratch_steps": scratch_steps, "eval_every": eval_every, "eval_episodes": eval_episodes,
        "eval_seed": eval_seed,
        "nominal_episodes": nominal_episodes, "alpha": alpha, "burn_in_steps": burn_in_steps,
        "learning_starts": learning_starts, "net_arch": [int(n) for n in net_arch],
        "batch_size": batch_size, "workers": workers, "runs_dir": runs_dir,
        "progress": progress and workers == 1, "ranges": STUDY_RANGES,
        "residual_config": residual_config, "scratch_config": scratch_config,
    }


def run_study(settings: dict[str, Any], methods: Sequence[str] = METHODS, reuse: str | Path | None = None,
              notes: Sequence[str] = (), command: str = "") -> dict[str, Any]:
    """Every run of the study (``settings`` of :func:`study_settings`) and the base agent: the report.

    ``reuse`` is an earlier ``rl_study.json`` whose finished runs with the same settings
    are taken instead of rerun; ``notes`` go into the page's Notes; ``command`` is the
    command line recorded on the page.
    """
    from agents.rl.residual import make_base_agent

    make_base_agent(settings["base"])  # fail now, with the clear message, if the base is missing
    jobs = [{"settings": settings, "method": m, "seed": s} for m in methods for s in settings["seeds"]]
    jobs.sort(key=lambda j: -(settings["scratch_steps"] if j["method"] == "scratch" else settings["residual_steps"]))
    jobs.append({"settings": settings, "method": "base", "seed": None})
    start = time.perf_counter()
    load_start = list(os.getloadavg())
    results: list[dict[str, Any]] = []
    reused: list[str] = []
    earlier: dict[str, Any] = {}
    if reuse:
        earlier = json.loads(Path(reuse).read_text())
        for job in list(jobs):
            run = _reusable(earlier, job["method"], job["seed"], settings)
            if run is not None:
                jobs.remove(job)
                results.append({**run, "reused_from": str(reuse)})
                reused.append(f"{job['method']} seed {job['seed']}")
        print(f"reusing {reused or 'nothing'} from {reuse}", flush=True)
    if settings["workers"] > 1:
        with multiprocessing.get_context("spawn").Pool(settings["workers"], maxtasksperchild=1) as pool:
            for result in pool.imap_unordered(run_job, jobs):
                results.append(result)
                print(f"done: {result['method']} seed {result['seed']} in {result['time_s'] / 60:.1f} min", flush=True)
    else:
        for job in jobs:
            results.append(run_job(job))
            print(f"done: {job['method']} seed {job['seed']} in {results[-1]['time_s'] / 60:.1f} min", flush=True)
    wall = time.perf_counter() - start
    base = next(r for r in results if r["method"] == "base")
    runs = sorted((r for r in results if r["method"] != "base"), key=lambda r: (r["method"], r["seed"]))
    agg = aggregate(runs)
    report = {
        "command": command,
        "date": time.strftime("%Y-%m-%d"),
        "git": _git_state(),
        "machine": {"cpus": multiprocessing.cpu_count(), "python": platform.python_version(),
                    "load_average_start": load_start, "load_average_end": list(os.getloadavg())},
        "wall_time_min": wall / 60.0,
        "settings": {k: v for k, v in settings.items() if k != "progress"},
        "base": base,
        "aggregate": agg,
        "verdicts": verdicts(agg, base),
        "runs": runs,
        "reused": reused,
        "notes": list(notes),
    }
    if reused:
        same = [e["final_angle_deg"] for e in earlier["base"]["episodes"]] == \
            [e["final_angle_deg"] for e in base["episodes"]]
        report["reused_base_episodes_identical"] = same
        if not same:
            print("warning: the base agent's episodes differ from the earlier study's: the reused runs may be "
                  "out of date", flush=True)
    if "residual" in methods:
        residual_config = study_config("residual", settings["seeds"][0], settings)
        report["residual_config"] = residual_config.to_dict()
        report["burn_in_explore"] = bool(residual_config.residual and residual_config.residual.burn_in_explore)
    if "scratch" in methods:
        report["scratch_config"] = study_config("scratch", settings["seeds"][0], settings).to_dict()
    if settings["base"] != "qp":
        report["base_note"] = ("The study ran on the scripted rigid-cup agent (agents/scripted.py) as the base, "
                               "because the QP agent was not ready when it ran; rerun with `--base qp`.")
    return report


def write_report(report: dict[str, Any], out: Path) -> list[Path]:
    """``rl_study.json``, ``rl_study.md`` and ``rl_study.png`` of a report into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "rl_study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    write_pages(report, out)
    return [out / "rl_study.json", out / "rl_study.md", out / "rl_study.png"]


def write_pages(report: dict[str, Any], out: Path) -> None:
    """``rl_study.md`` and ``rl_study.png`` from a report."""
    out.mkdir(parents=True, exist_ok=True)
    s = report["settings"]
    title = (f"BlockTilt-v0, mis-modelled light block: base {s['base']}, {len(s['seeds'])} seeds, "
             f"{s['eval_episodes']} fixed evaluation episodes")
    plot(report["aggregate"], report["base"], out / "rl_study.png", title)
    (out / "rl_study.md").write_text(markdown(report))

