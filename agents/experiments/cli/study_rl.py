"""RL study: residual SAC variants and SAC from scratch against the base agent (:mod:`agents.experiments.rl_study`).

Writes the raw results (``rl_study_raw/``: the manifest with the commit and the configs'
hash, every run's evaluation episodes, the times) and, from them, ``rl_study.json``,
``rl_study.md`` and ``rl_study.png`` into ``--out`` (default ``outputs/rl_study``);
``--docs`` writes the committed study in ``docs/`` instead. The study refuses a checkout
with uncommitted or untracked files unless ``--allow-dirty`` (then it records the diff).
Examples::

    python scripts/study_rl.py                      # base qp (the paper's agent)
    python scripts/study_rl.py --base scripted --ray --workers 2   # on a Ray started here, 2 CPUs
    python scripts/study_rl.py --base qp_robust --distribution low_friction --workers 2   # 2 local processes
    python scripts/study_rl.py --ray HEAD:6379                     # on a running Ray cluster
    python scripts/study_rl.py --render docs/rl_study_raw --docs   # regenerate docs/ from the raw results
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.experiments.rl_study import (
    DEFAULT_GATE,
    DEFAULT_METHODS,
    DISTRIBUTIONS,
    EVAL_SEED,
    METHODS,
    NOMINAL_FRACTION,
    DirtyTreeError,
    render,
    run_study,
    study_settings,
)
from agents.registry import BASE_AGENTS
from suction_gym.cli import UsageError, run
from suction_gym.evaluation.parallel import ray_available

#: Where the committed study lives (``--docs``).
DOCS_DIR = Path("docs")


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="study_rl", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--base", default="qp", choices=list(BASE_AGENTS), help="the base agent")
    p.add_argument("--distribution", default="study", choices=sorted(DISTRIBUTIONS),
                   help="the task distribution of training and evaluation (agents.experiments.rl_study.DISTRIBUTIONS)")
    p.add_argument("--no-start-eval", action="store_true",
                   help="do not evaluate the residual runs before training: their step-0 point is the base agent's "
                        "episodes, which the zero-initialised residual reproduces bit for bit (saves an evaluation)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--residual-steps", type=int, default=12_000)
    p.add_argument("--scratch-steps", type=int, default=36_000)
    p.add_argument("--eval-every", type=int, default=3_000)
    p.add_argument("--eval-episodes", type=int, default=30)
    p.add_argument("--eval-seed", type=int, default=EVAL_SEED, help="first seed of the evaluation episodes")
    p.add_argument("--nominal-episodes", type=int, default=5)
    p.add_argument("--alpha", type=float, default=0.1)
    p.add_argument("--gate-alpha", type=float, default=None,
                   help="the gated residual's scale (residual_gated; default: --alpha)")
    p.add_argument("--reference-alpha", type=float, default=None,
                   help="the reference residual's scale (residual_reference): shifts of the base's reference of up "
                        "to this x 0.1 rad (default 0.5)")
    p.add_argument("--gate-open-on", nargs="+", default=None, metavar="DEGRADATION",
                   help="the base's relaxations that open residual_gated's gate (default: step trust soft_cone hold)")
    p.add_argument("--burn-in-steps", type=int, default=2_000)
    p.add_argument("--learning-starts", type=int, default=500)
    p.add_argument("--net-arch", default="64,64", help="hidden layer sizes, comma-separated")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--n-envs", type=int, default=1,
                   help="training envs per run, each a subprocess with its own base agent")
    p.add_argument("--train-freq", type=int, default=None, help="env steps (per env) between updates (config's: 1)")
    p.add_argument("--gradient-steps", type=int, default=None,
                   help="gradient steps per update (config's: 1; with --n-envs N, N keeps one per env step)")
    p.add_argument("--residual-config", default=None, help="residual SAC config (configs/train/residual_sac.yaml)")
    p.add_argument("--scratch-config", default=None, help="from-scratch SAC config (configs/train/sac.yaml)")
    p.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), choices=list(METHODS),
                   help="residual_nominal: residual SAC trained on a mixture that keeps the nominal task; "
                        "residual_gated: a residual acting only where the base's confidence gate opens "
                        "(agents.rl.gate); residual_reference: a residual shifting the reference the base agent "
                        "is given (agents.rl.residual)")
    p.add_argument("--base-only", action="store_true",
                   help="run the base agent alone on the distribution and the nominal task (no training runs)")
    p.add_argument("--nominal-fraction", type=float, default=NOMINAL_FRACTION,
                   help="share of nominal episodes in residual_nominal's training")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the study's runs as Ray tasks (pip install -e \".[cluster]\"): alone, on a Ray started on "
                        "this machine; with ADDRESS (HOST:PORT or auto), on that running cluster. Same results as "
                        "without")
    p.add_argument("--workers", type=int, default=None,
                   help="with --ray (local): the local Ray's CPUs, one run each (default: all of this machine's); "
                        "without --ray: that many processes of this machine, one run each (default 1: serial)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", default=None, help="folder of rl_study.{json,md,png} (default outputs/rl_study)")
    where.add_argument("--docs", action="store_true",
                       help=f"regenerate the committed study: write into {DOCS_DIR}/ instead of --out")
    p.add_argument("--runs-dir", default="outputs/rl_study", help="the runs' folders (models, logs)")
    p.add_argument("--progress", action="store_true", help="progress bars of the training runs (without --ray)")
    p.add_argument("--note", action="append", default=[], help="a paragraph for the page's Notes (repeatable)")
    p.add_argument("--allow-dirty", action="store_true",
                   help="run from a checkout with uncommitted or untracked files (the diff is recorded)")
    p.add_argument("--render", default=None, metavar="RAW_DIR",
                   help="only regenerate rl_study.{json,md,png} into the output folder from a raw results folder "
                        "(rl_study_raw/ of an earlier study)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study; raises on bad input (see :func:`cli`)."""
    args = parser().parse_args(argv)
    out = DOCS_DIR if args.docs else Path(args.out or "outputs/rl_study")
    if args.render:
        try:
            files = render(args.render, out)
        except (ValueError, KeyError) as error:
            raise UsageError(f"--render {args.render}: not a raw results folder of this version ({error})") from error
        print(f"wrote {', '.join(str(f) for f in files)}")
        return 0
    try:
        net_arch = [int(n) for n in args.net_arch.split(",")]
    except ValueError as error:
        raise UsageError(f"--net-arch expects comma-separated layer sizes, got {args.net_arch!r}") from error
    if not 0.0 <= args.nominal_fraction < 1.0:
        raise UsageError(f"--nominal-fraction must be in [0, 1), got {args.nominal_fraction}")
    if args.n_envs < 1:
        raise UsageError(f"--n-envs must be at least 1, got {args.n_envs}")
    if args.workers is not None and args.ray not in (None, "local"):
        raise UsageError("--workers sets the CPUs of a local Ray or the number of local processes: a Ray cluster "
                         f"({args.ray}) has its own")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.ray is not None and not ray_available():
        raise UsageError('--ray needs the ray package: pip install -e ".[cluster]"')
    try:
        settings = study_settings(
            base=args.base, seeds=args.seeds, residual_steps=args.residual_steps, scratch_steps=args.scratch_steps,
            eval_every=args.eval_every, eval_episodes=args.eval_episodes, eval_seed=args.eval_seed,
            nominal_episodes=args.nominal_episodes, alpha=args.alpha, burn_in_steps=args.burn_in_steps,
            learning_starts=args.learning_starts, net_arch=net_arch, batch_size=args.batch_size, workers=args.workers,
            runs_dir=args.runs_dir, progress=args.progress, residual_config=args.residual_config,
            scratch_config=args.scratch_config, ray=args.ray, n_envs=args.n_envs, train_freq=args.train_freq,
            gradient_steps=args.gradient_steps, nominal_fraction=args.nominal_fraction,
            distribution=args.distribution, start_eval=not args.no_start_eval,
            gate=None if args.gate_open_on is None else {**DEFAULT_GATE, "open_on": args.gate_open_on},
            gate_alpha=args.gate_alpha, reference_alpha=args.reference_alpha)
    except ValueError as error:
        raise UsageError(str(error)) from error
    command = " ".join(argv if argv is not None else sys.argv[1:])
    try:
        files = run_study(settings, out, [] if args.base_only else args.methods, args.note, command,
                          allow_dirty=args.allow_dirty)
    except DirtyTreeError as error:
        raise UsageError(str(error)) from error
    print((out / "rl_study.md").read_text())
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-study-rl`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
