"""Train an SB3 agent (SAC, TD3, PPO; pure or residual) on suction_gym/BlockTilt-v0.

Examples::

    python scripts/train.py --config configs/train/residual_sac.yaml
    python scripts/train.py --config configs/train/sac.yaml --timesteps 20000 --seed 1 --out runs/sac_short
    python scripts/train.py --config configs/train/sac.yaml --out runs/sac_short --resume --timesteps 40000
    python scripts/evaluate.py --agent residual --model runs/residual_sac_s0/best/best_model.zip

The run folder (default ``runs/<config name>_s<seed>``) holds the resolved config,
logs (TensorBoard if installed), checkpoints, the best model of the evaluation and the
final model; see :mod:`agents.rl.train`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from suction_gym.cli import run


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="training config YAML (configs/train/*.yaml)")
    p.add_argument("--timesteps", type=int, default=None, help="override n_timesteps")
    p.add_argument("--seed", type=int, default=None, help="override seed")
    p.add_argument("--out", default=None, help="run folder (default runs/<config name>_s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its latest save")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Train; raises on bad input (see :func:`cli`)."""
    from agents.rl.train import default_run_dir, load_train_config, tensorboard_available, train

    args = parser().parse_args(argv)
    overrides = {}
    if args.timesteps is not None:
        overrides["n_timesteps"] = args.timesteps
    if args.seed is not None:
        overrides["seed"] = args.seed
    config = load_train_config(args.config, overrides)
    run_dir = Path(args.out) if args.out else default_run_dir(args.config, config.seed)
    if not tensorboard_available():
        print("tensorboard is not installed: logging CSV only (pip install tensorboard)")
    model = train(config, run_dir, resume=args.resume, progress=not args.no_progress)
    print(f"trained {config.algo} to {model.num_timesteps} steps; run folder {run_dir}")
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-train`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
