"""Evaluate an agent on the block-tilt task and write the results.

The README's main job. Examples::

    python scripts/evaluate.py                                # default agent on the light block
    python scripts/evaluate.py --agent scripted --task heavy --episodes 5
    python scripts/evaluate.py --set table_z_offset=0.002 --set friction=0.7 --json out.json
    python scripts/evaluate.py --agent qp --suite paper --episodes 1   # the paper's experiments + figures
    python scripts/evaluate.py --suite paper --only "open loop|point finger"  # some rows only
    python scripts/evaluate.py --agent qp --calibration real_cup_calibration.json  # the agent's cup model from a file
    python scripts/evaluate.py --suite paper --ray --workers 2     # on a Ray started here, 2 CPUs
    python scripts/evaluate.py --suite paper --ray HEAD:6379       # on a running Ray cluster
    python scripts/evaluate.py --suite robust --episodes 100 --only light   # issue 12's distribution

Writes ``results.json`` and ``results.md`` into ``--out`` (default ``outputs/evaluate``).
``--suite paper`` also runs the paper's comparisons (Sec. 7.4) with their own agents:
the open-loop baseline under the same calibration errors, the point finger at the
offsets the mechanics pick (``docs/point_finger.md``) and the large-deformation run
(:mod:`agents.experiments.paper`).

``--calibration PATH`` hands the agent (``qp``, its variants with a cup model, or
``open_loop``) a calibration data set instead of the simulated rig's: a ``.npz`` of
``scripts/calibrate.py`` (simulated or real rig) or the real rig's JSON layout
(``real_cup_calibration.json``), in simulation or with ``--env real``. With
``--suite paper`` the suite's main rows keep the simulated rig's model and the
scenarios are run a second time on the given data, with a table of the two side by side.
``--suite robust`` runs ``--agents`` (default the paper's agent and ``qp_robust``) side by
side on the same draws of issue 12's distribution (:mod:`agents.experiments.robust`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

import suction_gym  # noqa: F401  (registers the environments)
from agents.registry import AGENTS, make_agent
from suction_gym.calibration.dataset import load_calibration
from suction_gym.cli import UsageError, parse_sets, progress_bar, run
from suction_gym.evaluation import markdown_table, run_episodes, strip_traces, summarise_episodes
from suction_gym.evaluation.provenance import run_record
from suction_gym.hardware.config import load_rig_config
from suction_gym.hardware.first_contact import explained_connection_errors

DEFAULT_AGENT = "qp"
DEFAULT_RIG = "twin"
EFFECTORS = ("suction_cup", "point_finger")
#: The agents that build a cup model from calibration data (``--calibration``).
CALIBRATED_AGENTS = ("qp", "qp_keep_orientation", "qp_robust", "open_loop")


def needed_effector(agent: Any) -> str | None:
    """The effector an agent is set up for (a QP agent's config says), None when it takes any."""
    needed = getattr(agent, "required_effector", None)
    if needed is None:
        needed = getattr(getattr(agent, "config", None), "effector", None)
    return needed if isinstance(needed, str) else None


def build_agent(name: str, model: str | None, calibration: Any = None) -> Any:
    """The registry's agent ``name`` (handed ``calibration`` when given); a bad name or model is the user's error."""
    kwargs = {} if calibration is None else {"calibration": calibration}
    try:
        return make_agent(name, model, **kwargs)
    except ValueError as error:
        if isinstance(error, UsageError):
            raise
        raise UsageError(f"--agent {name}: {error}") from error


def make_real_env(rig_name: str, twin: bool, agent: Any, dry_run: bool = False) -> tuple[gym.Env, Any]:
    """The real-hardware env for a rig config; with ``twin``, its loopback twin too.

    The block's angle in the real env's info comes from the agent's estimator when it has
    one (the QP agent's ``info["estimated_angle"]``): a real rig does not measure it.
    """
    from suction_gym.hardware.config import load_rig_config

    # a dry run switches nothing: the twin's controller starts as an operator leaves it (motors on, RAPID running)
    rig = load_rig_config(rig_name, {"twin": {"motors_on": True, "rapid_running": True}} if twin and dry_run else None)
    server, overrides = None, None
    if twin:
        from suction_gym.hardware.twin import TwinProcess

        server = TwinProcess(rig).start()  # its own process, as a rig's controller is its own computer
        overrides = server.rig_overrides()

    def estimator(obs: Any) -> float | None:
        return getattr(agent, "info", {}).get("estimated_angle")

    env = gym.make("suction_gym/BlockTiltReal-v0", config=rig, overrides=overrides, angle_estimator=estimator,
                   dry_run=True if dry_run else None)
    return env, server


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agent", default=DEFAULT_AGENT, choices=sorted(AGENTS))
    p.add_argument("--model", default=None, help="saved model for learned agents")
    p.add_argument("--task", default="light")
    p.add_argument("--finger-offset", type=float, default=None, help="m, towards the pivot edge")
    p.add_argument("--tilt-direction", default="cw", choices=["cw", "ccw"])
    p.add_argument("--effector", default=None, choices=EFFECTORS,
                   help="what the wrist carries (default: the one the agent is set up for, e.g. point_finger for "
                        "qp_point_finger; else suction_cup)")
    p.add_argument("--target-angle", type=float, default=60.0, help="deg")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a perturbation, e.g. table_z_offset=0.002 (repeatable)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="outputs/evaluate")
    p.add_argument("--json", default=None, help="also write the results JSON here")
    p.add_argument("--calibration", type=Path, default=None, metavar="PATH",
                   help="the agent's calibration data: a .npz of scripts/calibrate.py or the real rig's JSON layout "
                        f"(agents {', '.join(CALIBRATED_AGENTS)}); with --suite paper, a second run beside the "
                        "simulated rig's model")
    p.add_argument("--env", default="sim", choices=["sim", "real"],
                   help="sim: BlockTilt-v0; real: BlockTiltReal-v0 on the rig of --config")
    p.add_argument("--config", default=None,
                   help=f"with --env real: rig preset name or a YAML path (default {DEFAULT_RIG})")
    p.add_argument("--twin", action="store_true",
                   help="with --env real: serve the rig's loopback digital twin in this process")
    p.add_argument("--dry-run", action="store_true",
                   help="with --env real: connect and observe, never move or switch anything (whatever the config)")
    p.add_argument("--cup-law", type=Path, default=None, metavar="PATH",
                   help="with --env sim: the simulated cup's law file (scripts/fit_cup_law.py --out)")
    p.add_argument("--suite", default=None, choices=["paper", "robust"],
                   help="run a scenario suite instead of one scenario (paper: Sec. 7.4's experiments; robust: "
                        "everything a real rig varies at once, issue 12)")
    p.add_argument("--agents", default=None, metavar="A,B",
                   help="with --suite robust: the agents compared on the same episodes (default qp,qp_robust)")
    p.add_argument("--only", default=None, metavar="REGEX",
                   help="with --suite: run only the scenarios whose name matches")
    p.add_argument("--no-baselines", action="store_true",
                   help="with --suite paper: leave out the comparison rows (open loop, point finger, large bend)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray tasks (pip install -e \".[cluster]\"): alone, on a Ray started on "
                        "this machine; with ADDRESS (HOST:PORT or auto), on that running cluster. Same results as "
                        "without")
    p.add_argument("--workers", type=int, default=None,
                   help="with --ray (local): the local Ray's CPUs, one episode each (default: all of this machine's)")
    return p


def _check(args: argparse.Namespace) -> re.Pattern[str] | None:
    """Options that argparse cannot check alone; the compiled ``--only``."""
    if args.episodes < 1:
        raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
    if args.env != "real" and (args.config is not None or args.twin or args.dry_run):
        raise UsageError("--config, --twin and --dry-run apply to --env real only")
    if args.env == "real" and args.cup_law is not None:
        raise UsageError("--cup-law applies to --env sim only (a real rig has its own cup)")
    if args.suite is None and (args.only is not None or args.no_baselines):
        raise UsageError("--only and --no-baselines apply to --suite only")
    if args.suite is not None and args.env == "real":
        raise UsageError("--suite runs in simulation only; leave out --env real")
    if args.ray is not None and args.env == "real":
        raise UsageError("--ray runs simulated episodes only; leave out --env real")
    if args.workers is not None and args.ray != "local":
        raise UsageError("--workers sets the CPUs of a local Ray: use it with --ray alone (a cluster has its own)")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.ray is not None:
        from suction_gym.evaluation.parallel import ray_available

        if not ray_available():
            raise UsageError('--ray needs the ray package: pip install -e ".[cluster]"')
    if args.suite is not None and args.effector not in (None, "suction_cup"):
        raise UsageError("--suite paper runs the suction cup (its point-finger rows bring their own agent); "
                         "leave out --effector")
    if args.calibration is not None and args.agent not in CALIBRATED_AGENTS:
        raise UsageError(f"--calibration applies to the agents with a cup model ({', '.join(CALIBRATED_AGENTS)}), "
                         f"not --agent {args.agent}")
    if args.agents is not None and args.suite != "robust":
        raise UsageError("--agents applies to --suite robust only")
    if args.suite == "robust" and args.ray is not None:
        raise UsageError("--suite robust runs its episodes in this process; leave out --ray")
    if args.suite == "robust" and (args.calibration is not None or args.cup_law is not None):
        raise UsageError("--suite robust runs each agent on its own calibration and the shipped cup law; "
                         "leave out --calibration and --cup-law")
    if args.only is None:
        return None
    try:
        return re.compile(args.only)
    except re.error as error:
        raise UsageError(f"--only {args.only!r} is not a regular expression: {error}") from error


def main(argv: Sequence[str] | None = None) -> int:
    """Evaluate; raises on bad input (see :func:`cli`)."""
    args = parser().parse_args(argv)
    only = _check(args)
    if args.suite == "paper":
        return _suite(args, only)
    if args.suite == "robust":
        return _robust_suite(args, only)

    perturbation = parse_sets(args.set)
    calibration = None if args.calibration is None else load_calibration(args.calibration)
    agent = build_agent(args.agent, args.model, calibration)
    needed = needed_effector(agent)
    effector = args.effector or needed or "suction_cup"
    if needed is not None and effector != needed:
        raise UsageError(f"--agent {args.agent} is set up for --effector {needed}, not {effector}")
    twin = None
    if args.env == "real":
        if effector != "suction_cup":
            raise UsageError(f"--env real carries the suction cup; --agent {args.agent} needs --effector {effector}")
        rig = args.config or DEFAULT_RIG
        with explained_connection_errors(load_rig_config(rig)):
            env, twin = make_real_env(rig, args.twin, agent, args.dry_run)
        name = f"{args.agent}:real:{Path(rig).stem}"
    else:
        env = gym.make("suction_gym/BlockTilt-v0", task=args.task, finger_offset=args.finger_offset,
                       tilt_direction=args.tilt_direction, target_angle_deg=args.target_angle,
                       perturbation=perturbation, effector=effector, cup_law=args.cup_law)
        name = f"{args.agent}:{args.task}" + (f" {effector}" if effector != "suction_cup" else "") \
            + "".join(f" {k}={v}" for k, v in perturbation.items())
    # where the results come from, taken before any episode: commit, checkout state, command, configs
    record = run_record({"arguments": vars(args), "perturbation": perturbation,
                         "agent_config": getattr(agent, "config", None),
                         "task": getattr(env.unwrapped, "config", None) if args.env == "sim" else None,
                         "rig": getattr(env.unwrapped, "rig", None)})
    try:
        seeds = range(args.seed, args.seed + args.episodes)
        if args.ray is not None:
            from agents.experiments.paper import EpisodeTask, run_episode_task
            from suction_gym.evaluation.parallel import run_tasks

            kwargs = {"task": args.task, "finger_offset": args.finger_offset, "tilt_direction": args.tilt_direction,
                      "perturbation": perturbation, "effector": effector}
            tasks = [EpisodeTask(name, args.agent, kwargs, s, args.target_angle, model=args.model,
                                 calibration=calibration,
                                 calibration_label=None if calibration is None else str(args.calibration))
                     for s in seeds]
            episodes = run_tasks(run_episode_task, tasks, ray=args.ray, workers=args.workers, desc=name,
                                 unit="episode")
        else:
            with progress_bar(args.episodes, name, "episode") as bar, contextlib.ExitStack() as stack:
                if args.env == "real":  # a rig that does not answer: which device, host and port, what to check
                    stack.enter_context(explained_connection_errors(env.unwrapped.rig))
                episodes = run_episodes(env, agent, seeds, bar=bar)
    finally:
        env.close()
        if twin is not None:
            twin.stop()
    row = summarise_episodes(episodes, name)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"provenance": record, "rows": [row], "episodes": {name: strip_traces(episodes)}}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "results.md").write_text(markdown_table([row]))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    print(markdown_table([row]))
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return 0


def _suite(args: argparse.Namespace, only: re.Pattern[str] | None) -> int:
    """``--suite paper``: every scenario, results.json, results.md and the figures."""
    from agents.experiments.paper import run_paper_suite, select_scenarios

    scenarios, rows = select_scenarios(only, not args.no_baselines, args.target_angle)
    if not scenarios and not rows:
        raise UsageError(f"--only {args.only!r} matches no scenario of the paper suite")
    if scenarios:
        needed = needed_effector(build_agent(args.agent, args.model))
        if needed not in (None, "suction_cup"):
            raise UsageError(f"--suite paper runs the suction cup; --agent {args.agent} needs the {needed} "
                             "(the suite's point-finger rows run it: --only 'point finger')")
    calibration = None if args.calibration is None else load_calibration(args.calibration)
    report = run_paper_suite(args.agent, Path(args.out), args.episodes, args.seed, args.target_angle, only,
                             not args.no_baselines, args.model, Path(args.json) if args.json else None,
                             calibration=calibration, calibration_label=None if calibration is None
                             else args.calibration.name, ray=args.ray, workers=args.workers)
    print(report.comparison)
    print(report.table)
    if report.calibration_table:
        print(report.calibration_table)
    if report.baseline_table:
        print(report.baseline_table)
        print(report.baseline_comparison)
    print(f"wrote {', '.join(str(f) for f in report.files)}")
    return 0


def _robust_suite(args: argparse.Namespace, only: re.Pattern[str] | None) -> int:
    """``--suite robust``: the agents side by side on the distribution's episodes; results.json and results.md."""
    from agents.experiments.robust import DEFAULT_AGENTS, robust_suite, run_robust_suite

    agents = DEFAULT_AGENTS if args.agents is None else tuple(a.strip() for a in args.agents.split(",") if a.strip())
    unknown = sorted(set(agents) - set(AGENTS))
    if not agents or unknown:
        raise UsageError(f"--agents {args.agents!r}: unknown agent(s) {unknown}; known: {sorted(AGENTS)}")
    if only is not None and not any(only.search(s.name) for s in robust_suite()):
        raise UsageError(f"--only {args.only!r} matches no scenario of the robust suite "
                         f"({', '.join(s.name for s in robust_suite())})")
    report = run_robust_suite(Path(args.out), args.episodes, args.seed, agents, args.target_angle, only,
                              Path(args.json) if args.json else None)
    print(report.table)
    print(f"wrote {', '.join(str(f) for f in report.files)}")
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-evaluate`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
