"""Train an SB3 agent (SAC, TD3, PPO; pure or residual) on suction_gym/BlockTilt-v0.

Examples::

    python scripts/train.py --config configs/train/residual_sac.yaml
    python scripts/train.py --config configs/train/sac.yaml --timesteps 20000 --seed 1 --out outputs/train/sac_short
    python scripts/train.py --config configs/train/sac.yaml --out outputs/train/sac_short --save-replay-buffer
    python scripts/train.py --config configs/train/sac.yaml --out outputs/train/sac_short --resume --timesteps 40000
    python scripts/evaluate.py --agent residual --model outputs/train/residual_sac_s0/best/best_model.zip

The run folder (default ``outputs/train/<config name>_s<seed>``) holds the resolved
config, logs (TensorBoard if installed), checkpoints, the best model of the evaluation
and the final model; see :mod:`agents.rl.train`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from suction_gym.cli import UsageError, run

#: Where runs go by default (git-ignored, like every default output).
DEFAULT_ROOT = Path("outputs/train")


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="training config YAML (configs/train/*.yaml)")
    p.add_argument("--timesteps", type=int, default=None, help="override n_timesteps")
    p.add_argument("--seed", type=int, default=None, help="override seed")
    p.add_argument("--out", default=None, help=f"run folder (default {DEFAULT_ROOT}/<config name>_s<seed>)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its latest save (SAC/TD3: with its replay buffer if the run "
                        "saved one with --save-replay-buffer, else with an empty buffer)")
    p.add_argument("--save-replay-buffer", action="store_true",
                   help="SAC/TD3: save the replay buffer with the latest checkpoint and the final model (as large "
                        "as buffer_size transitions, tens of MB) so that a later --resume continues with it")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Train; raises on bad input (see :func:`cli`)."""
    from agents.rl.train import default_run_dir, load_train_config, tensorboard_available, train

    args = parser().parse_args(argv)
    if args.timesteps is not None and args.timesteps < 1:
        raise UsageError(f"--timesteps must be at least 1, got {args.timesteps}")
    overrides = {}
    if args.timesteps is not None:
        overrides["n_timesteps"] = args.timesteps
    if args.seed is not None:
        overrides["seed"] = args.seed
    config = load_train_config(args.config, overrides)
    run_dir = Path(args.out) if args.out else default_run_dir(args.config, config.seed, DEFAULT_ROOT)
    if not tensorboard_available():
        print("tensorboard is not installed: logging CSV only (pip install tensorboard)")
    if args.resume and not run_dir.is_dir():
        raise UsageError(f"--resume: no run folder {run_dir}")
    try:
        model = train(config, run_dir, resume=args.resume, progress=not args.no_progress,
                      save_replay_buffer=args.save_replay_buffer)
    except FileExistsError as error:  # a finished run in the folder
        raise UsageError(str(error)) from error
    print(f"trained {config.algo} to {model.num_timesteps} steps; run folder {run_dir}")
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-train`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
