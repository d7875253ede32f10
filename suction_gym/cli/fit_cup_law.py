"""Fit the simulated cup's force-deformation law to the real data (:mod:`suction_gym.sim.cup_law_fit`).

Prints the per-axis hold-out table (train 80 %, test 20 %, fixed seed) beside one
global affine fit, refits on all data and writes the law's JSON to ``--output``
(default ``outputs/cup_law/cup_law_params.json``); ``--ship`` replaces the law the
package ships (``suction_gym/sim/cup_law_params.json``) instead.

    python scripts/fit_cup_law.py [--data PATH] [--output PATH | --ship] [--budget 28] [--dry-run]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from suction_gym.calibration.real_data import default_real_data_path, load_real_calibration, real_data_missing_message
from suction_gym.cli import UsageError, run
from suction_gym.sim.cup_law import DEFAULT_PARAMS_PATH, JOINT_ORDER
from suction_gym.sim.cup_law_fit import AXES, UNITS, fit_cup_law

DEFAULT_OUTPUT = Path("outputs/cup_law/cup_law_params.json")


def _table(rows: dict[str, NDArray[np.float64]], rmse: NDArray[np.float64]) -> str:
    head = f"{'axis':<6}" + "".join(f"{name:>22}" for name in rows) + f"{'law RMSE':>16}"
    lines = [head]
    for i, axis in enumerate(AXES):
        line = f"{axis:<6}" + "".join(f"{values[i]:>22.3f}" for values in rows.values())
        lines.append(line + f"{rmse[i]:>11.3f} {UNITS[i]:<4}")
    lines.append(f"{'mean':<6}" + "".join(f"{values.mean():>22.3f}" for values in rows.values()))
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="fit_cup_law", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=None, help="real calibration file (default: found)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--output", type=Path, default=None, help=f"law JSON to write (default {DEFAULT_OUTPUT})")
    where.add_argument("--ship", action="store_true", help="replace the package's law (cup_law_params.json)")
    p.add_argument("--budget", type=int, default=28, help="maximum number of dead-band tendons")
    p.add_argument("--seed", type=int, default=0, help="seed of the random hold-out")
    p.add_argument("--holdout", type=float, default=0.2, help="hold-out fraction")
    p.add_argument("--dry-run", action="store_true", help="print the tables, write nothing")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Fit, print and write; raises on bad input (see :func:`cli`)."""
    args = parser().parse_args(argv)
    if args.budget < 1:
        raise UsageError(f"--budget must be at least 1, got {args.budget}")
    if not 0.0 < args.holdout < 1.0:
        raise UsageError(f"--holdout must be a fraction in (0, 1), got {args.holdout}")
    path = args.data or default_real_data_path()
    if path is None:
        raise UsageError(f"{real_data_missing_message()}; or pass --data FILE")
    try:
        X, W = load_real_calibration(path)
    except ValueError as error:  # the file is missing, not JSON, or not a calibration data set
        raise UsageError(str(error)) from error
    record = {
        "command": " ".join(["python scripts/fit_cup_law.py", *(sys.argv[1:] if argv is None else argv)]),
        "data_file": Path(path).name,
        "data_sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
    }
    report = fit_cup_law(X, W, args.budget, args.holdout, args.seed, record)
    torsion, torsion_se, torsion_n = report.torsion
    print(f"{report.samples} samples from {path}")
    print(f"torsion from {torsion_n} near-straight twisted samples: {torsion:.4f} ± {torsion_se:.4f} N·m/rad")
    print(
        f"\nhold-out ({report.holdout_test} test / {report.holdout_train} train, seed {args.seed}), "
        f"NRMSE = RMSE / test std; {report.holdout_tendons} tendons"
    )
    print(_table(report.holdout_nrmse, report.holdout_rmse))
    print(
        f"\nrefit on all {report.samples} samples: {len(report.law.all_tendons)} tendons, NRMSE "
        + " ".join(f"{a} {v:.3f}" for a, v in zip(AXES, report.all_data_nrmse, strict=True))
        + f", mean {report.all_data_nrmse.mean():.3f}"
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
