"""Fit the simulated cup's force-deformation law to a calibration data set (:mod:`suction_gym.sim.cup_law_fit`).

The data are the real cup's by default (``real_cup_calibration.json``, found as the
README's Data section says) or any calibration data set (``--data``): a ``.npz`` of
``scripts/calibrate.py`` from the simulated or the real rig, or a file in the real rig's
JSON layout. ``gym.make("suction_gym/BlockTilt-v0", cup_law=PATH)`` then simulates that cup.

Prints the hold-out tables (a random 20 % and every third compression level held out;
against the measured wrenches and against them less the calibration rig's share) beside
a global affine fit and a local k-NN fit, the rig's session offsets and torque lever,
refits on all data and writes the law's JSON to ``--out``
(default ``outputs/cup_law/cup_law_params.json``); only ``--ship`` replaces the law the
package ships (``suction_gym/sim/cup_law_params.json``), and ``--out`` naming that file
without ``--ship`` is refused.

    python scripts/fit_cup_law.py [--data PATH] [--out PATH | --ship] [--budget 28] [--compare-previous]
                                  [--torque-weight 1] [--dry-run]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from suction_gym.calibration.dataset import load_calibration
from suction_gym.calibration.real_data import default_real_data_path, real_data_missing_message
from suction_gym.cli import UsageError, run
from suction_gym.sim.cup_law import DEFAULT_PARAMS_PATH, JOINT_ORDER
from suction_gym.sim.cup_law_fit import AXES, fit_cup_law

DEFAULT_OUTPUT = Path("outputs/cup_law/cup_law_params.json")


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="fit_cup_law", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=None,
                   help="calibration data: a .npz of scripts/calibrate.py or the real rig's JSON layout "
                        "(default: the real cup's file, found)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", "--output", dest="output", type=Path, default=None,
                       help=f"law JSON to write (default {DEFAULT_OUTPUT})")
    where.add_argument("--ship", action="store_true", help="replace the package's law (cup_law_params.json)")
    p.add_argument("--budget", type=int, default=28, help="maximum number of dead-band tendons")
    p.add_argument("--seed", type=int, default=0, help="seed of the random hold-out")
    p.add_argument("--holdout", type=float, default=0.2, help="hold-out fraction")
    p.add_argument("--compare-previous", action="store_true",
                   help="also score the previous procedure (no rig terms, the previous basis)")
    p.add_argument("--torque-weight", type=float, default=1.0,
                   help="weight of Tx and Ty in the fit, times their bias-free spread's (default 1)")
    p.add_argument("--dry-run", action="store_true", help="print the tables, write nothing")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Fit, print and write; raises on bad input (see :func:`cli`)."""
    args = parser().parse_args(argv)
    if args.budget < 1:
        raise UsageError(f"--budget must be at least 1, got {args.budget}")
    if not 0.0 < args.holdout < 1.0:
        raise UsageError(f"--holdout must be a fraction in (0, 1), got {args.holdout}")
    if not args.torque_weight > 0.0:
        raise UsageError(f"--torque-weight must be positive, got {args.torque_weight}")
    path = args.data or default_real_data_path()
    if path is None:
        raise UsageError(f"{real_data_missing_message()}; or pass --data FILE")
    if args.output is not None and not args.ship and args.output.resolve() == DEFAULT_PARAMS_PATH.resolve():
        raise UsageError(f"--out {args.output} is the law the package ships; replace it with --ship only")
    dataset = load_calibration(path)  # a missing or malformed file is a CalibrationDataError: one line
    X, W = dataset.X, dataset.W
    record = {
        "command": " ".join(["python scripts/fit_cup_law.py", *(sys.argv[1:] if argv is None else argv)]),
        "data_file": Path(path).name,
        "data_source": dataset.metadata.get("source", "unknown"),
        "data_sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
    }
    report = fit_cup_law(X, W, args.budget, args.holdout, args.seed, record, args.compare_previous,
                         args.torque_weight)
    torsion, torsion_se, torsion_n = report.torsion
    print(f"{report.samples} samples from {path}, {report.rig.sessions} sessions")
    print(f"torsion from {torsion_n} near-straight twisted samples (one intercept per session): "
          f"{torsion:.4f} ± {torsion_se:.4f} N·m/rad")
    print(report.tables())
    print(
        f"\nrefit on all {report.samples} samples: {len(report.law.all_tendons)} tendons, NRMSE with the rig's "
        "share removed " + " ".join(f"{a} {v:.3f}" for a, v in zip(AXES, report.all_data_nrmse, strict=True))
    )
    print("max local stiffness along each joint over the data (N/m for slides, N·m/rad for hinges):")
    print("  " + "  ".join(f"{j} {v:.4g}" for j, v in zip(JOINT_ORDER, report.max_local_stiffness, strict=True)))
    print(
        "  upper bound with every tendon engaged: "
        + "  ".join(f"{j} {v:.4g}" for j, v in zip(JOINT_ORDER, report.all_engaged_stiffness, strict=True))
    )
    if args.dry_run:
        return 0
    output = DEFAULT_PARAMS_PATH if args.ship else (args.output or DEFAULT_OUTPUT)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(report.law.to_dict(), indent=1) + "\n")
    print(f"\nwrote {output}")
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-fit-cup-law`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
