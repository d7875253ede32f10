"""Collect a cup calibration data set on the simulated rig (paper Sec. 7.2).

Examples::

    python scripts/calibrate.py --samples 2000 --seed 0 --out outputs/calibration/rig.npz
    python scripts/calibrate.py --samples 500 --task heavy --rig-config my_rig.yaml

Writes a :class:`~suction_gym.calibration.dataset.CalibrationDataset` (``.npz``) and
prints the acceptance counts.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from suction_gym.calibration.rig import CalibrationRig, RigConfig  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=2000, help="accepted samples to collect")
    parser.add_argument("--seed", type=int, default=0, help="seeds the pose sampling and sensor noise")
    parser.add_argument("--out", type=Path, default=Path("outputs/calibration/rig.npz"), help="output .npz")
    parser.add_argument("--task", default="light", help="task preset whose cup, seal and sensor to use")
    parser.add_argument("--rig-config", type=Path, default=None, help="YAML of RigConfig fields")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.samples < 1:
        parser.error(f"--samples must be >= 1, got {args.samples}")
    base = RigConfig.from_yaml(args.rig_config) if args.rig_config else RigConfig()
    rig = CalibrationRig(args.task, config=dataclasses.replace(base, n_samples=args.samples, seed=args.seed))
    dataset = rig.collect(progress=not args.no_progress)
    path = dataset.save(args.out)
    meta = dataset.metadata
    print(
        f"wrote {len(dataset)} samples to {path} in {meta['wall_time_s']:.1f} s: "
        f"{meta['n_attempts']} attempts, {meta['n_discarded_slip']} slips, "
        f"{meta['n_discarded_seal']} seal breaks (fingerprint {meta['fingerprint']})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
