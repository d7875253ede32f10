"""Collect a cup calibration data set on the simulated rig (paper Sec. 7.2).

Examples::

    python scripts/calibrate.py --samples 2000 --seed 0 --out outputs/calibration/rig.npz
    python scripts/calibrate.py --samples 500 --task heavy --rig-config my_rig.yaml
    python scripts/calibrate.py --samples 500 --cup-law my_cup_law.json   # a cup of your own on the simulated rig

Writes a :class:`~suction_gym.calibration.dataset.CalibrationDataset` (``.npz``) and
prints the acceptance counts.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path

from suction_gym.cli import UsageError, run


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=2000, help="accepted samples to collect")
    p.add_argument("--seed", type=int, default=0, help="seeds the pose sampling and sensor noise")
    p.add_argument("--out", type=Path, default=Path("outputs/calibration/rig.npz"), help="output .npz")
    p.add_argument("--task", default="light", help="task preset whose cup, seal and sensor to use")
    p.add_argument("--rig-config", type=Path, default=None, help="YAML of RigConfig fields")
    p.add_argument("--cup-law", type=Path, default=None,
                   help="the simulated cup's law file (scripts/fit_cup_law.py --out); default: the shipped law")
    p.add_argument("--cup-stiffness-scale", type=float, default=None,
                   help="every stiffness of the cup law times this (a perturbed cup)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Collect and write; raises on bad input (see :func:`cli`)."""
    from suction_gym.calibration.rig import CalibrationRig, RigConfig
    from suction_gym.sim.cup_law import resolve_cup_law

    args = parser().parse_args(argv)
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    base = RigConfig.from_yaml(args.rig_config) if args.rig_config else RigConfig()
    law = resolve_cup_law(args.cup_law)
    if args.cup_stiffness_scale is not None:
        if not args.cup_stiffness_scale > 0.0:
            raise UsageError(f"--cup-stiffness-scale must be > 0, got {args.cup_stiffness_scale}")
        law = law.stiffness_scaled(args.cup_stiffness_scale)
    rig = CalibrationRig(args.task, law, config=dataclasses.replace(base, n_samples=args.samples, seed=args.seed))
    dataset = rig.collect(progress=not args.no_progress)
    path = dataset.save(args.out)
    meta = dataset.metadata
    print(
        f"wrote {len(dataset)} samples to {path} in {meta['wall_time_s']:.1f} s: "
        f"{meta['n_attempts']} attempts, {meta['n_discarded_slip']} slips, "
        f"{meta['n_discarded_seal']} seal breaks (fingerprint {meta['fingerprint']})"
    )
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-calibrate`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
