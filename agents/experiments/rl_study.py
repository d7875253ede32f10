"""RL study: pure SAC from scratch, the base agent, and residual SAC on a mis-modelled task distribution.

The task distribution is one where the base agent's model is wrong (the light block):
cup stiffness 0.5-1.5x the fitted law, table height +-3 mm, block mass 0.1-1.2 kg,
friction 0.5-1.0, F/T bias up to 0.3 N and 5 N mm per axis. For several seeds, pure
SAC (from scratch) and residual SAC (on the base agent, zero-initialised actor, critic
burn-in) train on it; every ``eval_every`` env steps the current policy runs
deterministically on the same fixed evaluation episodes (same seeds, so the same drawn
perturbations for every method and point). The base agent runs on the same episodes,
and at the end the final policies and the base agent run on the nominal task (no
perturbation, F/T noise only).

Reproducible by construction:

- at its start the study records the commit and a hash of every run's resolved
  training config with the evaluation settings (:func:`provenance`), and refuses a tree
  with uncommitted or untracked files (the whole repository) unless ``allow_dirty``,
  which records the diff instead;
- every run writes its raw results, every evaluation episode's seed and outcome at
  every point, to ``<out>/rl_study_raw/<method>_s<seed>.json`` (the base agent's to
  ``base.json``); times go to ``timing.json`` and the provenance to ``manifest.json``;
- :func:`render` makes ``rl_study.json`` (the summary, a function of the raw results
  alone: the same runs give the same bytes), ``rl_study.md`` and ``rl_study.png`` from
  that folder, so ``python scripts/study_rl.py --render docs/rl_study_raw --docs``
  regenerates the committed page; a hand-written ``commentary.md`` and the benchmarks'
  ``measurements.json`` in that folder (:func:`record_measurement`) are shown on it as such.

The summary's statistics pair every comparison on the same episodes: per seed the
exact sign test (McNemar) of the final policy against the base agent, a bootstrap
confidence interval of the success difference over episodes, and the seed spread
(t interval) of each learning-curve point.
The command line is :mod:`agents.experiments.cli.study_rl` (``python scripts/study_rl.py``).
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from suction_gym.evaluation import run_episodes
from suction_gym.evaluation.parallel import describe, run_tasks
from suction_gym.evaluation.provenance import DirtyTreeError, checkout_state  # noqa: F401  (the study's error)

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
#: The study's distributions by name (``--distribution``): "study", the one above; "low_friction", the same
#: with the block-table friction down to 0.2, below what the robust agent assumes (0.4, cones at 0.34: its
#: ``friction`` and ``friction_margin``), where it slips (docs/rl_study.md); "table_high", the same as "study"
#: with the table 3-7 mm higher than the agent believes (a systematic model error, one sign: the robust agent
#: tilts the block past the target, by about 0.6 deg per mm, and ends off target, docs/rl_study_table_high/).
DISTRIBUTIONS: dict[str, dict[str, Any]] = {
    "study": STUDY_RANGES,
    "low_friction": {**STUDY_RANGES, "friction": [0.2, 0.5]},
    "table_high": {**STUDY_RANGES, "table_z_offset": [0.003, 0.007]},
}
EVAL_SEED = 700_000  # evaluation episodes: seeds EVAL_SEED + i (training envs use the run seed); --eval-seed
NOMINAL_SEED = 800_000
#: Share of nominal episodes in the training of the methods on a nominal mixture.
NOMINAL_FRACTION = 0.25
METHODS = ("scratch", "residual", "residual_nominal", "residual_gated", "residual_reference",
           "residual_reference_nominal")
#: The methods a study runs unless told otherwise.
DEFAULT_METHODS = ("scratch", "residual")
#: Residual methods: the base agent under a learned correction.
RESIDUAL_METHODS = ("residual", "residual_nominal", "residual_gated", "residual_reference",
                    "residual_reference_nominal")
#: Residual methods that correct the base agent's action (the others correct the reference it is given).
ACTION_RESIDUAL_METHODS = ("residual", "residual_nominal", "residual_gated")
#: The methods whose residual shifts the base agent's reference, and those trained on a nominal mixture.
REFERENCE_METHODS = ("residual_reference", "residual_reference_nominal")
NOMINAL_MIXTURE_METHODS = ("residual_nominal", "residual_reference_nominal")
#: The reference residual's scale unless told otherwise: shifts of up to 0.5 x 0.1 rad (2.9 deg).
REFERENCE_ALPHA = 0.5
#: The residual_gated method's gate unless told otherwise (agents.rl.gate): closed until the base agent's control QP
#: needs a relaxation the nominal task does not (a shorter step, a widened displacement bound, soft cones, the hold)
#: while the reference runs.
DEFAULT_GATE: dict[str, Any] = {"kind": "degradation", "open_on": ["step", "trust", "soft_cone", "hold"],
                                "while_reference": True}
#: The shipped training configs, in the checkout (``configs/train``; not part of the installed package).
TRAIN_CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "train"
LABELS = {"scratch": "SAC from scratch", "residual": "residual SAC",
          "residual_nominal": "residual SAC, nominal mixture", "residual_gated": "gated residual SAC",
          "residual_reference": "reference residual SAC",
          "residual_reference_nominal": "reference residual SAC, nominal mixture",
          "base": "base agent"}
RAW_DIR = "rl_study_raw"
#: The raw-results format this module writes and reads.
RAW_FORMAT = 3
#: The raw-results formats :func:`read_raw` reads: 2 lacks the episodes' non-terminal failure reasons.
READABLE_FORMATS = (2, 3)
#: Settings that say how the study runs, not what it computes: left out of the config hash.
RUNTIME_KEYS = ("workers", "runs_dir", "progress", "ray")
#: How a perturbation key reads on the page: label, unit shown, scale from SI.
RANGE_LABELS: dict[str, tuple[str, str, float]] = {
    "cup_stiffness_scale": ("cup stiffness", "x", 1.0), "table_z_offset": ("table height", " mm", 1e3),
    "pad_thickness": ("foam pad", " mm", 1e3), "mass_scale": ("block mass", " kg", LIGHT_MASS),
    "friction": ("friction", "", 1.0)}
#: What an evaluation episode's raw record keeps (all of it deterministic; act() times are not): besides the
#: terminal ``failure``, ``failure_reasons`` (what stood against a success at the end, also without a termination:
#: a slip of 2-5 mm, a lift over 1 mm, off target) and the episode's largest edge slip and lift.
EPISODE_KEYS = ("seed", "success", "failure", "failure_reasons", "final_angle_deg", "final_error_deg",
                "max_edge_slip_mm", "max_edge_lift_mm", "return", "steps")
#: A gated agent's episodes also keep the step its gate opened at (None: closed throughout).
GATE_KEY = "gate_opened_at"
BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = 0


# ---------------------------------------------------------------------- evaluation
def episode_record(episode: dict[str, Any]) -> dict[str, Any]:
    """The deterministic part of an episode's summary: its seed and outcome (and a gated agent's gate)."""
    keys = EPISODE_KEYS + ((GATE_KEY,) if GATE_KEY in episode else ())
    return {key: episode[key] for key in keys}


class _EpisodeEnd:
    """A run_episode callback keeping what the summary lacks: the last step's failure reasons and largest lift,
    and, for a gated agent, the step its gate opened at."""

    def __init__(self) -> None:
        self.info: dict[str, Any] = {}
        self.gate: Any = None

    def __call__(self, step: dict[str, Any]) -> None:
        self.info = step["info"]
        self.gate = getattr(step["agent"], "gate", None)

    def episode_summary(self, trace: dict[str, Any]) -> dict[str, Any]:
        info = self.info
        extra = {"failure_reasons": list(info["failure_reasons"]),
                 "max_edge_lift_mm": float(1e3 * max(info["max_edge_lift"], 0.0))}
        if self.gate is not None:
            extra[GATE_KEY] = self.gate.opened_at
        return extra


def evaluate(agent: Any, env: Any, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Deterministic episodes of ``agent`` on ``env``, one per seed, as raw records."""
    return [episode_record(e) for e in run_episodes(env, agent, seeds, callback=_EpisodeEnd())]


def _env(randomize: dict[str, Any] | None) -> Any:
    import gymnasium as gym

    import suction_gym  # noqa: F401  (registers the environments)

    return gym.make(ENV_ID, task="light", randomize=randomize or None)


def _study_eval_callback(make_agent: Callable[[Any], Any], seeds: Sequence[int], every: int, label: str,
                         ranges: dict[str, Any] | None = None, at_start: bool = True) -> Any:
    """An SB3 callback evaluating the current policy on the fixed episodes every ``every`` steps.

    ``ranges`` is the distribution (default :data:`STUDY_RANGES`); ``at_start`` False skips the
    evaluation before training (a zero-initialised residual's is its base agent's, by construction)
    and, at a later point, wherever the actor's last layer is still exactly zero (the critic burn-in
    freezes the actor): such a point is recorded as ``{"steps": n, "base_by_construction": True}``.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.rl.policies import actor_is_zero

    class StudyEval(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.env = _env(STUDY_RANGES if ranges is None else ranges)
            self.curve: list[dict[str, Any]] = []
            self.eval_time = 0.0
            self._next = 0

        def _evaluate(self) -> None:
            if self.curve and self.curve[-1]["steps"] == self.num_timesteps:
                return
            if not at_start and actor_is_zero(self.model):
                self.curve.append({"steps": int(self.num_timesteps), "base_by_construction": True})
                print(f"{label} step {self.num_timesteps}: the actor is still zero: the base agent's episodes",
                      flush=True)
                return
            start = time.perf_counter()
            episodes = evaluate(make_agent(self.model), self.env, seeds)
            self.eval_time += time.perf_counter() - start
            self.curve.append({"steps": int(self.num_timesteps), "episodes": episodes})
            success = np.mean([e["success"] for e in episodes])
            error = np.mean([e["final_error_deg"] for e in episodes])
            print(f"{label} step {self.num_timesteps}: success {success:.0%}, final error {error:.2f} deg",
                  flush=True)

        def _on_training_start(self) -> None:
            if at_start:
                self._evaluate()
            self._next = (self.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self._next:  # also with several envs, whose steps come in n_envs
                self._evaluate()
                self._next = (self.num_timesteps // every + 1) * every
            return True

        def _on_training_end(self) -> None:
            self._evaluate()

    return StudyEval()


# ---------------------------------------------------------------------- jobs
def study_config(method: str, seed: int, settings: dict[str, Any]) -> Any:
    """The training config of one run: the shipped YAML with the study's overrides."""
    from agents.rl.train import train_config_from_dict
    from suction_gym.config import load_yaml, merge

    residual = method in RESIDUAL_METHODS
    default = TRAIN_CONFIGS / ("residual_sac.yaml" if residual else "sac.yaml")
    data = load_yaml(settings["residual_config" if residual else "scratch_config"] or default)
    steps = settings["residual_steps"] if residual else settings["scratch_steps"]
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
    # throughput settings (agents.rl.train): several subprocess envs, each with its own base agent, and how
    # many gradient steps follow how many env steps; absent from studies recorded before they existed
    n_envs = settings.get("n_envs", 1)
    if n_envs > 1:
        override |= {"n_envs": n_envs, "vec_env": "subproc"}
    for key in ("train_freq", "gradient_steps"):
        if settings.get(key) is not None:
            override["hyperparams"][key] = settings[key]
    data = merge(data, override)
    data["env"] = {"id": ENV_ID, "kwargs": {"task": "light"}, "randomize": settings.get("ranges", STUDY_RANGES)}
    if method in NOMINAL_MIXTURE_METHODS:  # the training mixture keeps the nominal task (agents.rl.mixture)
        data["env"]["nominal_fraction"] = settings.get("nominal_fraction", NOMINAL_FRACTION)
    if residual:
        data["residual"] = {**data.get("residual", {}), "base": settings["base"],
                            "alpha": method_alpha(settings, method), "burn_in_steps": settings["burn_in_steps"]}
    if residual:  # only the gated method has a gate, whatever the residual config says
        data["residual"]["gate"] = (settings.get("gate") or DEFAULT_GATE) if method == "residual_gated" else None
        data["residual"]["target"] = "reference" if method in REFERENCE_METHODS else "action"
    return train_config_from_dict(data, where=f"study {method}")


def method_alpha(settings: dict[str, Any], method: str) -> float:
    """A residual method's scale: ``gate_alpha`` for the gated residual when set, ``reference_alpha`` for the
    reference residual, else ``alpha``."""
    if method == "residual_gated" and settings.get("gate_alpha") is not None:
        return float(settings["gate_alpha"])
    if method in REFERENCE_METHODS:
        return float(settings.get("reference_alpha") or REFERENCE_ALPHA)
    return float(settings["alpha"])


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One run of the study: ``{"raw": its raw results, "timing": its times}``.

    Runs in a process of its own when the study runs in parallel; everything it returns
    under ``raw`` is a function of the job alone.
    """
    import torch as th

    th.set_num_threads(1)
    from agents.rl.gate import make_gate
    from agents.rl.policy_agent import PolicyAgent
    from agents.rl.residual import make_base_agent
    from agents.rl.train import train

    settings, method, seed = job["settings"], job["method"], job["seed"]
    eval_seeds = [settings["eval_seed"] + i for i in range(settings["eval_episodes"])]
    nominal_seeds = [NOMINAL_SEED + i for i in range(settings["nominal_episodes"])]
    ranges = settings.get("ranges", STUDY_RANGES)
    start = time.perf_counter()
    if method == "base":
        base = make_base_agent(settings["base"])
        dist = evaluate(base, _env(ranges), eval_seeds)
        nominal = evaluate(base, _env(None), nominal_seeds)
        raw = {"format": RAW_FORMAT, "method": "base", "seed": None, "episodes": dist, "nominal": nominal}
        return {"raw": raw, "timing": {"time_s": time.perf_counter() - start}}

    config = study_config(method, seed, settings)
    run_dir = Path(settings["runs_dir"]) / f"{method}_s{seed}"
    if run_dir.exists():
        shutil.rmtree(run_dir)  # the study's own run from before
    eval_base = make_base_agent(settings["base"]) if method in RESIDUAL_METHODS else None
    alpha = method_alpha(settings, method) if method in RESIDUAL_METHODS else 0.0
    gate_spec = config.residual.gate if config.residual is not None else None

    def make_agent(model: Any) -> PolicyAgent:
        return PolicyAgent(model, model.get_vec_normalize_env(), base=eval_base, alpha=alpha, name=method,
                           gate=make_gate(gate_spec), target=config.residual.target if config.residual else "action")

    # a zero-initialised residual's start is its base agent's episodes (the step-0 point is then the base's)
    start_is_base = method in RESIDUAL_METHODS and not settings.get("start_eval", True)
    callback = _study_eval_callback(make_agent, eval_seeds, settings["eval_every"], f"{method} seed {seed}",
                                    ranges, at_start=not start_is_base)
    model = train(config, run_dir, progress=settings["progress"], callbacks=[callback])
    nominal = evaluate(make_agent(model), _env(None), nominal_seeds)
    total = time.perf_counter() - start
    raw = {"format": RAW_FORMAT, "method": method, "seed": seed, "config": config.to_dict(),
           "curve": callback.curve, "nominal": nominal}
    if start_is_base:
        raw["start_is_base"] = True
    timing = {"time_s": total, "eval_time_s": callback.eval_time, "train_steps": int(model.num_timesteps),
              "train_steps_per_s": model.num_timesteps / max(total - callback.eval_time, 1e-9)}
    return {"raw": raw, "timing": timing}


# ---------------------------------------------------------------------- provenance
def provenance(allow_dirty: bool = False) -> dict[str, Any]:
    """The commit the study runs at and the state of the whole checkout (:func:`checkout_state`)."""
    return checkout_state(allow_dirty)


def hashed_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """The settings that decide the study's results (not how it runs: workers, folders, progress)."""
    return {k: v for k, v in settings.items() if k not in RUNTIME_KEYS}


def resolved_configs(settings: dict[str, Any], methods: Sequence[str]) -> dict[str, Any]:
    """Every run's resolved training config, by ``<method>_s<seed>``."""
    return {f"{m}_s{s}": study_config(m, s, settings).to_dict() for m in methods for s in settings["seeds"]}


def config_hash(settings: dict[str, Any], methods: Sequence[str]) -> str:
    """SHA-256 of the study's settings and every run's resolved training config (canonical JSON)."""
    data = {"settings": hashed_settings(settings), "methods": list(methods),
            "configs": resolved_configs(settings, methods)}
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------- statistics
def _t_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The t interval of the mean of ``values`` (the mean twice for fewer than two values)."""
    from scipy.special import stdtrit

    mean = float(values.mean())
    if len(values) < 2:
        return mean, mean
    half = float(stdtrit(len(values) - 1, 0.5 + level / 2) * values.std(ddof=1) / np.sqrt(len(values)))
    return mean - half, mean + half


def paired_bootstrap(diffs: np.ndarray, samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED,
                     level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean paired difference, resampling episodes.

    ``diffs`` is (episodes,) or (seeds, episodes): the same resampled episodes for every
    seed (the episodes are shared), the statistic the mean over seeds and episodes.
    """
    diffs = np.atleast_2d(np.asarray(diffs, dtype=float))
    rng = np.random.default_rng(seed)
    index = rng.integers(0, diffs.shape[1], size=(samples, diffs.shape[1]))
    means = diffs[:, index].mean(axis=(0, 2))
    return float(np.quantile(means, (1 - level) / 2)), float(np.quantile(means, (1 + level) / 2))


def sign_test(method_success: Sequence[bool], base_success: Sequence[bool]) -> dict[str, Any]:
    """Exact two-sided sign test (McNemar) of paired successes: the discordant episodes decide.

    Under the null each discordant episode is a win with probability 1/2, so the two-sided
    p is twice the smaller binomial tail (at most 1).
    """
    a, b = np.asarray(method_success, dtype=bool), np.asarray(base_success, dtype=bool)
    wins, losses = int(np.sum(a & ~b)), int(np.sum(~a & b))
    n = wins + losses
    tail = sum(math.comb(n, k) for k in range(min(wins, losses) + 1)) / 2.0**n
    return {"wins": wins, "losses": losses, "p_value": min(1.0, 2.0 * tail)}


def _rates(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success rate, final-error mean and median, failures by reason of raw episode records."""
    errors = np.array([e["final_error_deg"] for e in episodes])
    failures: dict[str, int] = {}
    for e in episodes:
        if e["success"]:
            continue
        reason = e["failure"]
        if reason is None:  # no termination: what the record says stood against a success (format 3), or off target
            reason = "+".join(e.get("failure_reasons") or ["off_target"])
            if "failure_reasons" in e:
                reason += " (no termination)"
        failures[reason] = failures.get(reason, 0) + 1
    return {"episodes": len(episodes), "success_rate": float(np.mean([e["success"] for e in episodes])),
            "final_error_deg_mean": float(errors.mean()), "final_error_deg_median": float(np.median(errors)),
            "failures": dict(sorted(failures.items()))}


# ---------------------------------------------------------------------- summary from the raw results
def _outcome(episode: dict[str, Any]) -> dict[str, Any]:
    """An episode's record without the gate's step: what the base agent's record of it holds."""
    return {k: v for k, v in episode.items() if k != GATE_KEY}


def identical_episodes(mine: Sequence[dict[str, Any]], base: Sequence[dict[str, Any]]) -> int:
    """How many of the paired episodes have exactly the base agent's record (every float equal)."""
    return sum(_outcome(a) == _outcome(b) for a, b in zip(mine, base, strict=True))


def gate_report(final: Sequence[dict[str, Any]], nominal: Sequence[dict[str, Any]], base: dict[str, Any]) -> dict:
    """A gated run's final policy: where its gate opened, and whether the closed-gate episodes are the base's."""
    opened = [e[GATE_KEY] is not None for e in final]
    closed = [(e, b) for e, b, o in zip(final, base["episodes"], opened, strict=True) if not o]
    wins = sum(e["success"] and not b["success"] for e, b, o in zip(final, base["episodes"], opened, strict=True) if o)
    losses = sum(b["success"] and not e["success"]
                 for e, b, o in zip(final, base["episodes"], opened, strict=True) if o)
    base_failed = [not b["success"] for b in base["episodes"]]
    return {"opened": int(sum(opened)), "closed": len(closed),
            "closed_identical": sum(_outcome(e) == _outcome(b) for e, b in closed),
            "opened_where_base_failed": int(sum(o and f for o, f in zip(opened, base_failed, strict=True))),
            "base_failures": int(sum(base_failed)), "wins_opened": int(wins), "losses_opened": int(losses),
            "opened_at_median": (float(np.median([e[GATE_KEY] for e in final if e[GATE_KEY] is not None]))
                                 if any(opened) else None),
            "nominal_opened": sum(e.get(GATE_KEY) is not None for e in nominal)}


def _with_start(run: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """A run's raw results with its step-0 point: the base agent's episodes for a run that skipped it.

    A residual run with ``start_is_base`` did not evaluate before training: its actor's last
    layer is zero, so its deterministic action is the base agent's, bit for bit
    (``tests/test_rl_study.py`` checks that the evaluated and the skipped start agree). The same
    holds for its points marked ``base_by_construction`` (the actor still zero at the burn-in's end).
    """
    curve = [p if "episodes" in p else {"steps": p["steps"], "episodes": base["episodes"]} for p in run["curve"]]
    if run.get("start_is_base") and not (curve and curve[0]["steps"] == 0):
        curve = [{"steps": 0, "episodes": base["episodes"]}, *curve]
    return {**run, "curve": curve}


def aggregate(runs: list[dict[str, Any]], base: dict[str, Any]) -> dict[str, Any]:
    """Per method: the curve (seed mean, std, min, max, 95 % t interval), the seeds' finals, paired tests."""
    out: dict[str, Any] = {}
    base_success = np.array([e["success"] for e in base["episodes"]], dtype=float)
    base_error = np.array([e["final_error_deg"] for e in base["episodes"]])
    for method in METHODS:
        mine = sorted((r for r in runs if r["method"] == method), key=lambda r: r["seed"])
        if not mine:
            continue
        start_from_base = any(r.get("start_is_base") for r in mine)
        by_construction = sorted({p["steps"] for r in mine for p in r["curve"] if p.get("base_by_construction")})
        mine = [_with_start(r, base) for r in mine]
        steps = sorted(set.intersection(*[{p["steps"] for p in r["curve"]} for r in mine]))
        rows = []
        for s in steps:
            points = [_rates(next(p for p in r["curve"] if p["steps"] == s)["episodes"]) for r in mine]
            row: dict[str, Any] = {"steps": s}
            for key, name in (("success_rate", "success"), ("final_error_deg_mean", "error")):
                values = np.array([p[key] for p in points])
                low, high = _t_interval(values)
                row |= {f"{name}_mean": float(values.mean()), f"{name}_std": float(values.std()),
                        f"{name}_min": float(values.min()), f"{name}_max": float(values.max()),
                        f"{name}_ci95": [low, high]}
            rows.append(row)
        per_seed, success_diffs, error_diffs = [], [], []
        for r in mine:
            final = r["curve"][-1]
            assert [e["seed"] for e in final["episodes"]] == [e["seed"] for e in base["episodes"]], \
                f"{method} seed {r['seed']}: its evaluation episodes are not the base agent's"
            success = np.array([e["success"] for e in final["episodes"]], dtype=float)
            error = np.array([e["final_error_deg"] for e in final["episodes"]])
            success_diffs.append(success - base_success)
            error_diffs.append(error - base_error)
            extra = {}
            if any(GATE_KEY in e for e in final["episodes"]):
                extra["gate"] = gate_report(final["episodes"], r["nominal"], base)
            per_seed.append({"seed": r["seed"], "steps": final["steps"], "distribution": _rates(final["episodes"]),
                             "nominal": _rates(r["nominal"]), **extra,
                             "nominal_identical_to_base": identical_episodes(r["nominal"], base["nominal"]),
                             "vs_base": {**sign_test(success.astype(bool), base_success.astype(bool)),
                                         "success_diff": float(success_diffs[-1].mean()),
                                         "success_diff_ci95": list(paired_bootstrap(success_diffs[-1])),
                                         "error_diff_deg": float(error_diffs[-1].mean()),
                                         "error_diff_ci95": list(paired_bootstrap(error_diffs[-1]))}})
        seed_diffs = np.array([d.mean() for d in success_diffs])
        out[method] = {
            "seeds": [r["seed"] for r in mine], "curve": rows, "per_seed": per_seed,
            **({"start_from_base": True} if start_from_base else {}),
            **({"base_by_construction_at": by_construction} if by_construction else {}),
            "final_vs_base": {"success_diff": float(seed_diffs.mean()),
                              "success_diff_ci95_episodes": list(paired_bootstrap(np.array(success_diffs))),
                              "success_diff_ci95_seeds": list(_t_interval(seed_diffs)),
                              "error_diff_deg": float(np.mean(error_diffs)),
                              "error_diff_ci95_episodes": list(paired_bootstrap(np.array(error_diffs))),
                              "seeds_significantly_better": sum(p["vs_base"]["p_value"] < 0.05 and
                                                                p["vs_base"]["wins"] > p["vs_base"]["losses"]
                                                                for p in per_seed),
                              "seeds_significantly_worse": sum(p["vs_base"]["p_value"] < 0.05 and
                                                               p["vs_base"]["wins"] < p["vs_base"]["losses"]
                                                               for p in per_seed)},
            "nominal_success_mean": float(np.mean([p["nominal"]["success_rate"] for p in per_seed])),
            "nominal_success_min": float(np.min([p["nominal"]["success_rate"] for p in per_seed])),
            "nominal_error_mean": float(np.mean([p["nominal"]["final_error_deg_mean"] for p in per_seed])),
            "nominal_error_max": float(np.max([p["nominal"]["final_error_deg_mean"] for p in per_seed])),
            "nominal_identical_min": int(np.min([p["nominal_identical_to_base"] for p in per_seed])),
        }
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


def read_raw(raw_dir: str | Path) -> dict[str, Any]:
    """A study's raw results folder: manifest, timing, the base agent's and every run's results."""
    raw_dir = Path(raw_dir)
    manifest_file = raw_dir / "manifest.json"
    if not manifest_file.is_file():
        raise FileNotFoundError(2, "no study manifest (a raw results folder holds manifest.json)", str(manifest_file))
    manifest = json.loads(manifest_file.read_text())
    if manifest.get("format") not in READABLE_FORMATS:
        raise ValueError(f"{manifest_file}: raw format {manifest.get('format')!r}, this code reads "
                         f"{list(READABLE_FORMATS)}")
    # a study stopped before its end: the finished runs, the others listed as missing
    runs = [json.loads((raw_dir / f"{name}.json").read_text()) for name in manifest["runs"]
            if (raw_dir / f"{name}.json").is_file()]
    missing = [name for name in manifest["runs"] if not (raw_dir / f"{name}.json").is_file()]
    timing_file = raw_dir / "timing.json"
    timing = json.loads(timing_file.read_text()) if timing_file.is_file() else {}
    measured_file = raw_dir / "measurements.json"
    measured = json.loads(measured_file.read_text()) if measured_file.is_file() else {}
    commentary_file = raw_dir / "commentary.md"
    return {"manifest": manifest, "timing": timing, "base": json.loads((raw_dir / "base.json").read_text()),
            "runs": runs, "missing": missing, "measurements": [measured[k] for k in sorted(measured)],
            "commentary": commentary_file.read_text() if commentary_file.is_file() else ""}


def summary(raw: dict[str, Any]) -> dict[str, Any]:
    """The study's summary (``rl_study.json``): a function of the raw results alone."""
    manifest, base_raw = raw["manifest"], raw["base"]
    base = {"distribution": _rates(base_raw["episodes"]), "nominal": _rates(base_raw["nominal"])}
    agg = aggregate(raw["runs"], base_raw)
    return {"format": manifest["format"], "commit": manifest["provenance"]["commit"],
            "dirty": manifest["provenance"]["dirty"], "config_hash": manifest["config_hash"],
            "settings": manifest["settings"], "methods": manifest["methods"], "base": base, "aggregate": agg,
            "verdicts": verdicts(agg, base), **({"missing_runs": raw["missing"]} if raw.get("missing") else {})}


def _json(data: Any) -> str:
    return json.dumps(data, indent=1, sort_keys=True) + "\n"


# ---------------------------------------------------------------------- plot and page
def plot(agg: dict[str, Any], base: dict[str, Any], path: Path, title: str) -> None:
    """Success rate and final angle error against env steps: seed mean, 95 % t band, each seed's final (x)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {"scratch": "tab:red", "residual": "tab:blue", "residual_nominal": "tab:green",
              "residual_gated": "tab:purple", "residual_reference": "tab:orange",
              "residual_reference_nominal": "tab:brown"}
    for method, data in agg.items():
        steps = np.array([r["steps"] for r in data["curve"]]) / 1000.0
        for ax, key, scale in ((axes[0], "success", 100.0), (axes[1], "error", 1.0)):
            mean = np.array([r[f"{key}_mean"] for r in data["curve"]]) * scale
            band = np.array([r[f"{key}_ci95"] for r in data["curve"]]) * scale
            if key == "success":
                band = np.clip(band, 0.0, 100.0)
            else:
                band = np.maximum(band, 1e-3)
            ax.plot(steps, mean, "o-", color=colors[method], ms=3,
                    label=f"{LABELS[method]} ({len(data['seeds'])} seeds, 95% CI)")
            ax.fill_between(steps, band[:, 0], band[:, 1], color=colors[method], alpha=0.15)
            # every seed's final policy: the seeds' spread, which the band summarises
            finals = np.array([p["distribution"]["success_rate" if key == "success" else "final_error_deg_mean"]
                               for p in data["per_seed"]]) * scale
            ax.plot(np.full(len(finals), np.array([p["steps"] for p in data["per_seed"]]).max() / 1000.0), finals,
                    "x", color=colors[method], ms=5, alpha=0.8)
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


def describe_ranges(ranges: dict[str, Any]) -> str:
    """A distribution's ranges as the page says them (``ft_bias`` as its force and torque bounds)."""
    parts = []
    for key, (low, high) in ranges.items():
        if key == "ft_bias":
            parts.append(f"F/T bias up to ±{high[0]:g} N and ±{1e3 * high[3]:g} N mm per axis")
            continue
        label, unit, scale = RANGE_LABELS.get(key, (key, "", 1.0))
        if key == "table_z_offset" and abs(low + high) < 1e-12:
            parts.append(f"{label} ±{scale * high:g}{unit}")
        else:
            parts.append(f"{label} {scale * low:.3g}-{scale * high:.3g}{unit}")
    return ", ".join(parts)


def _fmt_steps(steps: int | None) -> str:
    return "never" if steps is None else f"{steps:,}"


def _pct_ci(ci: Sequence[float]) -> str:
    return f"[{100 * ci[0]:+.0f}, {100 * ci[1]:+.0f}] pp"


def _title(methods: Sequence[str]) -> str:
    """What the page compares: the methods it ran, then the base agent."""
    names = [LABELS[m] for m in methods]
    if not names:
        return "the base agent"
    listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return f"{listed} against the base agent"


def markdown(report: dict[str, Any], manifest: dict[str, Any], timing: dict[str, Any], raw_dir: str,
             measurements: Sequence[dict[str, Any]] = (), commentary: str = "") -> str:
    """The study's Markdown page from its summary, manifest, timing, benchmark measurements and commentary."""
    s, agg, base, v = report["settings"], report["aggregate"], report["base"], report["verdicts"]
    runtime = manifest.get("runtime", {})
    lines = [f"# RL study: {_title(report['methods'])}", ""]
    if s["base"] != "qp":
        lines += [f"> **Base agent: `{s['base']}`, not the paper's QP agent.**", ""]
    commit = report["commit"] or "unknown"
    dirty = (" **with uncommitted changes (recorded in the manifest's diff)**" if report["dirty"] else
             " (clean tree)")
    wall = timing.get("wall_time_s")
    lines += [
        f"Run as `python scripts/study_rl.py {manifest.get('command', '')}` from {manifest['started']} at commit "
        f"`{commit[:10]}`{dirty}; resolved configs hash `{report['config_hash'][:12]}`"
        + (f"; {wall / 60:.1f} min wall time" if wall else "")
        + f" ({runtime.get('backend', 'serial')}; {manifest.get('machine', {}).get('cpus', '?')} shared cores). "
        f"Raw results (every evaluation episode's seed and outcome, per run): [`{raw_dir}/`]({raw_dir}/); this page, "
        "[`rl_study.json`](rl_study.json) and the plot are regenerated from them by "
        f"`python scripts/study_rl.py --render FOLDER/{raw_dir} --out FOLDER` with FOLDER this page's folder "
        f"(for `docs/`: `python scripts/study_rl.py --render docs/{raw_dir} --docs`).",
        "",
    ]
    if report.get("missing_runs"):
        lines += [f"> **Incomplete study: these runs did not finish and are not in it: "
                  f"{', '.join(report['missing_runs'])}.**", ""]
    lines += [
        f"**Task distribution** (`{s.get('distribution', 'study')}`; light block, 76.8 mm, 0.108 kg nominal; the "
        f"base agent knows only the nominal task): {describe_ranges(s['ranges'])}, all drawn uniformly per episode.",
        "",
        f"**Methods** run here: base agent `{s['base']}`"
        + ("; SAC from scratch (`configs/train/sac.yaml`)" if "scratch" in report["methods"] else "")
        + (f"; residual SAC (`configs/train/residual_sac.yaml`: action clip(a_base + {s['alpha']} a_res, -1, 1), "
           f"base action in the observation, zero-initialised actor, {s['burn_in_steps']:,}-step critic burn-in)"
           if set(ACTION_RESIDUAL_METHODS) & set(report["methods"]) else "")
        + (f"; reference residual SAC (`agents.rl.residual`, target reference: the base agent acts on the "
           f"observation with its reference tilt shifted by {s.get('reference_alpha') or REFERENCE_ALPHA} x 0.1 rad "
           f"x a_res, a_res in [-1, 1] one number; the environment's observation; zero-initialised actor, "
           f"{s['burn_in_steps']:,}-step critic burn-in; the reward still scores the true angle against the "
           "unshifted reference)" if set(REFERENCE_METHODS) & set(report["methods"]) else "")
        + (f"; the reference residual trained on a mixture with {s.get('nominal_fraction', NOMINAL_FRACTION):.0%} "
           "nominal episodes (`agents.rl.mixture`)" if "residual_reference_nominal" in report["methods"] else "")
        + (f"; residual SAC trained on a mixture with {s.get('nominal_fraction', NOMINAL_FRACTION):.0%} nominal "
           "episodes (`agents.rl.mixture`)" if "residual_nominal" in report["methods"] else "")
        + (f"; gated residual SAC (`agents.rl.gate`, scale {s.get('gate_alpha') or s['alpha']}): the residual acts "
           "only from the first step at which the base agent's control QP needed one of the relaxations "
           f"{', '.join((s.get('gate') or DEFAULT_GATE)['open_on'])} while the reference runs, for the rest of "
           "that episode; until then the executed action is the base agent's own"
           if "residual_gated" in report["methods"] else "")
        + (f". SAC with net_arch {s['net_arch']}, batch {s['batch_size']}, observation normalisation, "
           f"learning_starts {s['learning_starts']}, {s.get('n_envs', 1)} training env(s) per run"
           + "".join(f", {key} {s[key]}" for key in ("train_freq", "gradient_steps") if s.get(key) is not None)
           + f"; seeds {s['seeds']}. Every {s['eval_every']:,} env steps the "
           f"current policy runs deterministically on the same {s['eval_episodes']} held-out evaluation episodes "
           f"(seeds {s['eval_seed']}+, never used in training or tuning: the same drawn perturbations for every "
           "method, seed and point); the base agent runs on the same episodes. " if report["methods"] else
           f", alone, on {s['eval_episodes']} held-out evaluation episodes (seeds {s['eval_seed']}+) and "
           f"{s['nominal_episodes']} nominal ones (seeds {NOMINAL_SEED}+). ")
        + "Success: the reference finished, "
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
    for method in METHODS:
        if method not in agg:
            continue
        f = agg[method]["final_vs_base"]
        n = len(agg[method]["seeds"])
        lines.append(
            f"- {LABELS[method]}, final policies against the base agent on the same episodes: success "
            f"{100 * f['success_diff']:+.0f} pp (95% CI over episodes {_pct_ci(f['success_diff_ci95_episodes'])}, "
            f"over seeds {_pct_ci(f['success_diff_ci95_seeds'])}); significantly better (exact sign test, "
            f"p < 0.05) on {f['seeds_significantly_better']} of {n} seeds, significantly worse on "
            f"{f['seeds_significantly_worse']}.")
    if "residual_final_success" in v:
        lines.append(
            f"- Residual SAC starts at the base agent's level (step 0: {v['residual_start_success']:.0%}; "
            "identical episodes: " + ("by construction, not re-evaluated: the zero-initialised actor's action is "
                                      "the base agent's" if agg["residual"].get("start_from_base") else
                                      "yes" if v["residual_start_equals_base"] else "NO") + ") and ends at "
            f"**{v['residual_final_success']:.0%}** after {v['residual_steps']:,} steps (worst seed "
            f"{v['residual_final_min_over_seeds']:.0%}): "
            + ("above the base agent on every seed." if v["residual_every_seed_above_base"] else
               "above the base agent on the seed mean, not on every seed." if v["residual_above_base"] else
               "**not above the base agent**."))
    for method in RESIDUAL_METHODS:
        if method not in agg:
            continue
        a = agg[method]
        lines.append(
            f"- Nominal task (no perturbation, F/T noise only, {s['nominal_episodes']} episodes), {LABELS[method]}: "
            f"{a['nominal_success_mean']:.0%} (worst seed {a['nominal_success_min']:.0%}, mean error up to "
            f"{a['nominal_error_max']:.2f}°) against the base agent's {base['nominal']['success_rate']:.0%} "
            f"({base['nominal']['final_error_deg_mean']:.2f}°): "
            + ("never below the base agent's success" if a["nominal_success_min"] >= base["nominal"]["success_rate"]
               else "**below the base agent on some seed**")
            + f"; episodes identical to the base agent's (every recorded value): {a['nominal_identical_min']} of "
            f"{s['nominal_episodes']} on the worst seed.")
    if "scratch_final_success" in v:
        lines.append(
            f"- SAC from scratch: {v['scratch_final_success']:.0%} after {v['scratch_steps']:,} steps; "
            f"reaches the base agent's level: {_fmt_steps(v['scratch_steps_to_base_level'])}"
            + (" steps." if v["scratch_steps_to_base_level"] else f" within {v['scratch_steps']:,} steps."))
    if "step_ratio" in v:
        lines.append(f"- Steps to the residual agent's final level ({v['residual_level']:.0%}): residual "
                     f"{v['residual_steps_to_its_level']:,}, from scratch {v['scratch_steps_to_residual_level']:,}: "
                     f"ratio **{v['step_ratio']:.1f}x**.")
    elif "step_ratio_lower_bound" in v:
        lines.append(f"- Steps to the residual agent's final level ({v['residual_level']:.0%}): residual "
                     f"{v['residual_steps_to_its_level']:,}, from scratch not within {v['scratch_steps']:,}: "
                     f"ratio **> {v['step_ratio_lower_bound']:.1f}x** (a lower bound: the from-scratch budget "
                     "ran out).")
    lines += ["", "## Learning curves (seed mean ± std, 95% t interval over seeds, worst seed)", "",
              "| method | env steps | success | 95% CI | worst seed | final angle error (°) |",
              "|---|---:|---:|---:|---:|---:|",
              f"| base agent | - | {bd['success_rate']:.0%} | - | - | {bd['final_error_deg_mean']:.2f} |"]
    for method in METHODS:
        for row in agg.get(method, {}).get("curve", []):
            low, high = row["success_ci95"]
            lines.append(f"| {LABELS[method]} | {row['steps']:,} | {row['success_mean']:.0%} ± "
                         f"{row['success_std']:.0%} | [{max(low, 0):.0%}, {min(high, 1):.0%}] | "
                         f"{row['success_min']:.0%} | {row['error_mean']:.2f} ± {row['error_std']:.2f} |")
    for method in METHODS:
        steps = agg.get(method, {}).get("base_by_construction_at")
        if steps:
            lines += ["", f"{LABELS[method]}: the points at {', '.join(f'{n:,}' for n in steps)} env steps are the "
                      "base agent's episodes, not re-evaluated, on the seeds whose actor's last layer was still "
                      "exactly zero there (checked on the weights at that step: the critic burn-in freezes the actor)."]
    lines += ["", "## Final policies per seed, against the base agent on the same episodes", "",
              "Distribution: success, wins / losses against the base agent (episodes only one of them "
              "succeeds), the exact sign test's p, the paired success difference with its bootstrap 95% CI. "
              "Nominal task: success and mean final error.", "",
              "| method | seed | success | wins / losses | p | success diff (95% CI) | nominal success | "
              "nominal error (°) | nominal = base |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
              f"| base agent | - | {bd['success_rate']:.0%} | - | - | - | {base['nominal']['success_rate']:.0%} | "
              f"{base['nominal']['final_error_deg_mean']:.2f} | - |"]
    for method in METHODS:
        for p in agg.get(method, {}).get("per_seed", []):
            vb = p["vs_base"]
            lines.append(f"| {LABELS[method]} | {p['seed']} | {p['distribution']['success_rate']:.0%} | "
                         f"{vb['wins']} / {vb['losses']} | {vb['p_value']:.3g} | "
                         f"{100 * vb['success_diff']:+.0f} pp {_pct_ci(vb['success_diff_ci95'])} | "
                         f"{p['nominal']['success_rate']:.0%} | {p['nominal']['final_error_deg_mean']:.2f} | "
                         f"{p['nominal_identical_to_base']} / {p['nominal']['episodes']} |")
    gated = agg.get("residual_gated", {}).get("per_seed", [])
    if gated:
        lines += ["", "## Where the gate opened (gated residual, final policies)", "",
                  "Per seed: the evaluation episodes whose gate opened (of them, where the base agent failed), the "
                  "median step it opened at, wins / losses against the base agent among them, the closed-gate "
                  "episodes whose record is the base agent's in every value, and the nominal episodes whose gate "
                  "opened.", "",
                  "| seed | opened | of them base failed | opened at (median step) | wins / losses there | "
                  "closed = base | nominal opened |", "|---:|---:|---:|---:|---:|---:|---:|"]
        for p in gated:
            g = p["gate"]
            at = "-" if g["opened_at_median"] is None else f"{g['opened_at_median']:g}"
            lines.append(f"| {p['seed']} | {g['opened']} / {g['opened'] + g['closed']} | "
                         f"{g['opened_where_base_failed']} / {g['base_failures']} | {at} | "
                         f"{g['wins_opened']} / {g['losses_opened']} | {g['closed_identical']} / {g['closed']} | "
                         f"{g['nominal_opened']} / {p['nominal']['episodes']} |")
    if manifest.get("notes"):
        lines += ["", "## Notes", ""] + [f"- {note}" for note in manifest["notes"]]
    lines += ["", "## Cost and scaling", ""]
    runs_timing = timing.get("runs", {})
    for method in METHODS:
        if method not in agg:
            continue
        times = [runs_timing[k] for k in runs_timing if k.startswith(f"{method}_s")]
        steps = s["residual_steps"] if method in RESIDUAL_METHODS else s["scratch_steps"]
        if times:
            lines.append(f"- {LABELS[method]}: {steps:,} env steps per seed; "
                         f"{np.mean([t['time_s'] for t in times]) / 60:.1f} min per seed with its evaluations, "
                         f"{np.mean([t['train_steps_per_s'] for t in times]):.0f} training env steps/s per run.")
        else:
            lines.append(f"- {LABELS[method]}: {steps:,} env steps per seed (no timing recorded).")
    if wall:
        lines.append(f"- Whole study: {wall / 60:.1f} min wall time ({runtime.get('backend', 'serial')}).")
    for item in measurements:
        lines += ["", f"**{item['title']}** (`{item['command']}`, {item['date']}):", "", *item["lines"]]
    if commentary:
        lines += ["", "## Commentary (written after the run, not generated)", "", commentary.strip()]
    lines.append("")
    return "\n".join(lines)


def record_measurement(raw_dir: str | Path, key: str, title: str, command: str, lines: Sequence[str]) -> Path:
    """Add (or replace) a benchmark's printed figures in ``raw_dir/measurements.json``.

    The study's page shows them under "Cost and scaling" when it is rendered: the
    benchmarks (``scripts/bench_ray.py``, ``scripts/bench_train.py``) measure what the
    study's own runs cannot, each in one run of its own.
    """
    path = Path(raw_dir) / "measurements.json"
    data = json.loads(path.read_text()) if path.is_file() else {}
    data[key] = {"title": title, "command": command, "date": time.strftime("%Y-%m-%d", time.gmtime()),
                 "lines": list(lines)}
    path.write_text(_json(data))
    return path


def render(raw_dir: str | Path, out: str | Path) -> list[Path]:
    """``rl_study.json``, ``rl_study.md`` and ``rl_study.png`` in ``out`` from a raw results folder."""
    raw_dir, out = Path(raw_dir), Path(out)
    raw = read_raw(raw_dir)
    report = summary(raw)
    out.mkdir(parents=True, exist_ok=True)
    (out / "rl_study.json").write_text(_json(report))
    s = report["settings"]
    title = (f"BlockTilt-v0, mis-modelled light block: base {s['base']}, {len(s['seeds'])} seeds, "
             f"{s['eval_episodes']} fixed evaluation episodes")
    plot(report["aggregate"], report["base"], out / "rl_study.png", title)
    (out / "rl_study.md").write_text(markdown(report, raw["manifest"], raw["timing"], raw_dir.name,
                                              raw["measurements"], raw["commentary"]))
    return [out / "rl_study.json", out / "rl_study.md", out / "rl_study.png"]


# ---------------------------------------------------------------------- the study
def study_settings(base: str = "qp", seeds: Sequence[int] = (0, 1, 2), residual_steps: int = 12_000,
                   scratch_steps: int = 36_000, eval_every: int = 3_000, eval_episodes: int = 30,
                   eval_seed: int = EVAL_SEED, nominal_episodes: int = 5, alpha: float = 0.1,
                   burn_in_steps: int = 2_000, learning_starts: int = 500, net_arch: Sequence[int] = (64, 64),
                   batch_size: int = 128, workers: int | None = None, runs_dir: str = "outputs/rl_study",
                   progress: bool = False, residual_config: str | None = None,
                   scratch_config: str | None = None, ray: str | None = None, n_envs: int = 1,
                   train_freq: int | None = None, gradient_steps: int | None = None,
                   nominal_fraction: float = NOMINAL_FRACTION, distribution: str = "study",
                   start_eval: bool = True, gate: dict[str, Any] | None = None,
                   gate_alpha: float | None = None, reference_alpha: float | None = None) -> dict[str, Any]:
    """The study's settings (recorded in its manifest; the command line's defaults).

    ``ray`` None runs the runs one after the other in this process; "local" or a cluster
    address runs each as a Ray task (``workers``: CPUs of a local Ray), with the same results.
    ``n_envs`` > 1 trains each run on that many subprocess envs (each with its own base
    agent); ``train_freq`` and ``gradient_steps`` override the configs' (None keeps them):
    with ``n_envs`` envs, ``gradient_steps = n_envs`` keeps one gradient step per env step.
    ``nominal_fraction`` is the share of nominal-task episodes in the ``residual_nominal``
    method's training (:class:`agents.rl.mixture.NominalMixture`). ``distribution`` names the
    task distribution (:data:`DISTRIBUTIONS`). ``start_eval`` False skips the residual runs'
    evaluation before training: their step-0 point is then the base agent's episodes, which a
    zero-initialised residual reproduces bit for bit (it saves one evaluation per run).
    Without ``ray``, ``workers`` > 1 runs the runs in that many processes of this machine.
    ``gate`` is the ``residual_gated`` method's gate (:mod:`agents.rl.gate`; None: :data:`DEFAULT_GATE`),
    ``gate_alpha`` its residual scale (None: ``alpha``); ``reference_alpha`` the ``residual_reference``
    method's scale (None: :data:`REFERENCE_ALPHA`), in units of 0.1 rad of the base's reference.
    """
    from agents.rl.gate import make_gate

    make_gate(gate or DEFAULT_GATE)  # a bad gate fails here, by name, before any run
    if n_envs < 1:
        raise ValueError(f"n_envs must be at least 1, got {n_envs}")
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"unknown distribution {distribution!r}; known: {sorted(DISTRIBUTIONS)}")
    return {
        "base": base, "seeds": list(seeds), "residual_steps": residual_steps,
        "scratch_steps": scratch_steps, "eval_every": eval_every, "eval_episodes": eval_episodes,
        "eval_seed": eval_seed,
        "nominal_episodes": nominal_episodes, "alpha": alpha, "burn_in_steps": burn_in_steps,
        "learning_starts": learning_starts, "net_arch": [int(n) for n in net_arch],
        "batch_size": batch_size, "workers": workers, "runs_dir": runs_dir, "ray": ray,
        "progress": progress and ray is None and (workers or 1) == 1, "distribution": distribution,
        "ranges": DISTRIBUTIONS[distribution], "start_eval": start_eval,
        "residual_config": residual_config, "scratch_config": scratch_config,
        "n_envs": n_envs, "train_freq": train_freq, "gradient_steps": gradient_steps,
        "nominal_fraction": nominal_fraction, "gate": dict(gate or DEFAULT_GATE), "gate_alpha": gate_alpha,
        "reference_alpha": reference_alpha,
    }


def _backend(settings: dict[str, Any]) -> str:
    """Where the runs ran, for the manifest and the page."""
    return describe(settings["ray"], settings["workers"])


def _job_steps(job: dict[str, Any]) -> int:
    """A job's training env steps (its share of the progress bar; the base agent trains none)."""
    s = job["settings"]
    if job["method"] == "base":
        return 0
    return s["residual_steps"] if job["method"] in RESIDUAL_METHODS else s["scratch_steps"]


def run_study(settings: dict[str, Any], out: str | Path, methods: Sequence[str] = DEFAULT_METHODS,
              notes: Sequence[str] = (), command: str = "", allow_dirty: bool = False) -> list[Path]:
    """Every run of the study and the base agent into ``out``: raw results, then the summary and page.

    No ``methods`` runs the base agent alone (its page: the base on the distribution and nominally).
    Checks the checkout and records its commit and the configs' hash before any run
    (:func:`provenance`); writes ``out/rl_study_raw/`` as each run finishes and
    :func:`render` s ``rl_study.{json,md,png}`` from it at the end. Returns the files written.
    """
    from agents.rl.residual import make_base_agent

    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise ValueError(f"methods must be some of {list(METHODS)}, got {list(methods)}")
    record = provenance(allow_dirty)
    make_base_agent(settings["base"])  # fail now, with the clear message, if the base is missing
    out = Path(out)
    raw_dir = out / RAW_DIR
    if raw_dir.exists():
        shutil.rmtree(raw_dir)
    raw_dir.mkdir(parents=True)
    jobs = [{"settings": settings, "method": m, "seed": s} for m in methods for s in settings["seeds"]]
    manifest = {
        "format": RAW_FORMAT, "provenance": record, "config_hash": config_hash(settings, methods),
        "settings": hashed_settings(settings), "methods": list(methods),
        "runtime": {"workers": settings["workers"], "backend": _backend(settings)},
        "runs": [f"{j['method']}_s{j['seed']}" for j in jobs], "command": command, "notes": list(notes),
        "started": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": {"cpus": multiprocessing.cpu_count(), "python": platform.python_version()},
    }
    (raw_dir / "manifest.json").write_text(_json(manifest))
    # the longest runs first; among equal ones seed by seed, so that a study stopped early has every method
    jobs.sort(key=lambda j: (-_job_steps(j), settings["seeds"].index(j["seed"])))
    # the base agent first: a study stopped early still has what its finished runs are compared with
    jobs.insert(0, {"settings": settings, "method": "base", "seed": None})
    start = time.perf_counter()
    timing: dict[str, Any] = {"load_average_start": list(os.getloadavg()), "runs": {}}

    def finished(result: dict[str, Any]) -> None:
        raw = result["raw"]
        name = "base" if raw["method"] == "base" else f"{raw['method']}_s{raw['seed']}"
        (raw_dir / f"{name}.json").write_text(_json(raw))
        timing["runs"][name] = result["timing"]
        print(f"done: {name} in {result['timing']['time_s'] / 60:.1f} min", flush=True)

    run_tasks(run_job, jobs, ray=settings["ray"], workers=settings["workers"], weights=[_job_steps(j) for j in jobs],
              desc="RL study", unit="step", on_result=lambda _, result: finished(result))
    timing["wall_time_s"] = time.perf_counter() - start
    timing["load_average_end"] = list(os.getloadavg())
    (raw_dir / "timing.json").write_text(_json(timing))
    return [*(raw_dir / f"{name}.json" for name in ("manifest", "base", *manifest["runs"], "timing")),
            *render(raw_dir, out)]
