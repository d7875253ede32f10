"""Hold-out accuracy of the cup model's methods on a calibration data set.

Prints, for every method beside the global baseline, the per-axis NRMSE (RMSE divided
by the hold-out's standard deviation) and RMSE in SI of the forward query
(``wrench(x)``) and the inverse query (``displacement(w)``), on two hold-outs:

* a random hold-out of ``--holdout`` of the samples (``--repeats`` seeds from ``--seed``);
* a compression-level hold-out: pz is rounded to its grid (``--level-step``, 0.5 mm on
  the real rig) and every ``--level-every``-th level is held out whole, to test
  interpolation between levels.

Also printed ("eq.2"): the wrench predicted by eq. 2 from the nearest training sample
with the returned PSD stiffness, ``W_i + K(x)(x - x_i)``, against the same step with the
raw fitted slope: what the QPs lose by the symmetric-PSD constraint.

Examples::

    python scripts/validate_model.py --real
    python scripts/validate_model.py --data path/to/real_cup_calibration.json
    python scripts/validate_model.py --data rig_run.npz --holdout 0.2 --seed 3
    python scripts/validate_model.py --synthetic --n 2000
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agents.qp.cup_model import CHARACTERISTIC_W, CHARACTERISTIC_X, LocallyLinearCupModel, axis_scales
from suction_gym.calibration.dataset import CalibrationDataset, synthetic_dataset
from suction_gym.calibration.real_data import default_real_data_path, real_data_missing_message
from suction_gym.cli import run

#: (label, constructor options) of the compared configurations; global first (baseline).
CONFIGS: tuple[tuple[str, dict], ...] = (
    ("global", {"method": "global"}),
    ("paper k=30", {"method": "paper", "k": 30}),
    ("lstsq k=30", {"method": "lstsq", "k": 30}),
    ("llr (default)", {}),
    ("llr, characteristic metric", {"x_scale": "characteristic", "w_scale": "characteristic"}),
    ("llr, refitted stiffness", {"stiffness_mode": "refit"}),
    ("llr, newton inverse", {"inverse": "newton"}),
)


def _scaled_std(which: str, translation: float, rotation: float):
    """Option value: the training set's std scales of X or W, times a factor per block."""
    factors = np.array([translation] * 3 + [rotation] * 3)

    def scale(X: NDArray, W: NDArray) -> NDArray:
        values, fallback = (X, CHARACTERISTIC_X) if which == "x" else (W, CHARACTERISTIC_W)
        return axis_scales(values, fallback=fallback) * factors

    return scale


#: llr variants of ``--sweep``: the metric, k and the ridges around the defaults.
SWEEP: tuple[tuple[str, dict], ...] = (
    ("llr (default)", {}),
    ("x characteristic", {"x_scale": "characteristic"}),
    ("w characteristic", {"w_scale": "characteristic"}),
    ("w torques x0.5 (heavier)", {"w_scale": _scaled_std("w", 1.0, 0.5)}),
    ("w torques x2 (lighter)", {"w_scale": _scaled_std("w", 1.0, 2.0)}),
    ("w torques x4 (lighter)", {"w_scale": _scaled_std("w", 1.0, 4.0)}),
    ("x rotations x0.5", {"x_scale": _scaled_std("x", 1.0, 0.5)}),
    ("x rotations x2", {"x_scale": _scaled_std("x", 1.0, 2.0)}),
    ("k=30", {"k": 30}),
    ("k=100", {"k": 100}),
    ("ridge 0.003", {"ridge": 0.003}),
    ("ridge 0.3", {"ridge": 0.3}),
    ("stiffness_ridge 0.03", {"stiffness_ridge": 0.03}),
    ("stiffness refit at the query", {"stiffness_mode": "refit"}),
    ("stiffness = projected raw slope", {"stiffness_mode": "project"}),
    ("inverse: nearest wrench sample", {"inverse": "newton", "newton_steps": 0}),
    ("inverse: newton, damping 1", {"inverse": "newton"}),
    ("inverse: newton, damping 0.1", {"inverse": "newton", "newton_damping": 0.1}),
    ("inverse: newton, damping 1e-3", {"inverse": "newton", "newton_damping": 1e-3}),
)
X_AXES = ("px", "py", "pz", "rx", "ry", "rz")
W_AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")


def load_dataset(args: argparse.Namespace) -> CalibrationDataset:
    """The data set named by the command line: synthetic, the real file, or a file path."""
    if args.synthetic:
        return synthetic_dataset(n=args.n, seed=args.seed)
    path = args.data
    if args.real or path is None:
        path = default_real_data_path()
        if path is None:
            sys.exit(f"{real_data_missing_message()}; or pass --data FILE or --synthetic")
    path = Path(path)
    if path.suffix.lower() == ".json":
        return CalibrationDataset.from_real_file(path)
    return CalibrationDataset.load(path)


def level_holdout(dataset: CalibrationDataset, step: float, every: int) -> tuple[NDArray, NDArray]:
    """(train, hold-out) indices holding out every ``every``-th pz level (levels on a ``step`` grid)."""
    levels = np.round(dataset.X[:, 2] / step).astype(np.int64)
    unique = np.unique(levels)
    held = np.isin(levels, unique[1::every])
    return np.flatnonzero(~held), np.flatnonzero(held)


def random_holdout(n: int, fraction: float, seed: int) -> tuple[NDArray, NDArray]:
    """(train, hold-out) indices of a random hold-out (the split of ``CalibrationDataset.split``)."""
    order = np.random.default_rng(seed).permutation(n)
    n_hold = int(round(fraction * n))
    return np.sort(order[n_hold:]), np.sort(order[:n_hold])


def evaluate(dataset: CalibrationDataset, train: NDArray, hold: NDArray, options: dict) -> dict[str, NDArray]:
    """Forward/inverse NRMSE and RMSE per axis, and the eq. 2 step errors, of one configuration."""
    X, W = dataset.X, dataset.W
    resolved = {key: value(X[train], W[train]) if callable(value) else value for key, value in options.items()}
    model = LocallyLinearCupModel(X[train], W[train], **resolved)
    x_test, w_test = X[hold], W[hold]
    w_pred = model.wrench(x_test)
    x_pred = model.displacement(w_test)
    # eq. 2 from the nearest training sample (in the model's metric): W_i + K (x - x_i)
    scaled = X[train] / model.x_scale
    nearest = np.argmin(((scaled[None, :, :] - (x_test / model.x_scale)[:, None, :]) ** 2).sum(-1), axis=1)
    step = x_test - X[train][nearest]
    base = W[train][nearest]
    w_eq2_k = base + np.einsum("mij,mj->mi", model.stiffness(x_test), step)
    w_eq2_j = base + np.einsum("mij,mj->mi", model.jacobian(x_test), step)
    w_std, x_std = w_test.std(axis=0), x_test.std(axis=0)

    def rmse(pred: NDArray, true: NDArray) -> NDArray:
        return np.sqrt(((pred - true) ** 2).mean(axis=0))

    return {
        "fwd_rmse": rmse(w_pred, w_test), "fwd_nrmse": rmse(w_pred, w_test) / w_std,
        "inv_rmse": rmse(x_pred, x_test), "inv_nrmse": rmse(x_pred, x_test) / x_std,
        "eq2_k": rmse(w_eq2_k, w_test) / w_std, "eq2_j": rmse(w_eq2_j, w_test) / w_std,
    }


def _header(columns: tuple[str, ...] | list[str], mean: bool = True) -> str:
    names = ["method", *columns, *(["mean"] if mean else [])]
    return "| " + " | ".join(names) + " |\n|---" + "|---:" * (len(names) - 1) + "|"


def _row(label: str, values: NDArray) -> str:
    return f"| {label} | " + " | ".join(f"{v:.3f}" for v in values) + f" | **{np.mean(values):.3f}** |"


def report(name: str, results: dict[str, dict[str, NDArray]]) -> None:
    """Print markdown tables of one hold-out's results."""
    print(f"\n### {name}\n")
    print("Forward, wrench(x): NRMSE per axis\n")
    print(_header(W_AXES))
    for label, res in results.items():
        print(_row(label, res["fwd_nrmse"]))
    print("\nInverse, displacement(w): NRMSE per axis\n")
    print(_header(X_AXES))
    for label, res in results.items():
        print(_row(label, res["inv_nrmse"]))
    print("\nRMSE in SI: forward (N, N·m), inverse (mm, mrad)\n")
    print(_header([*W_AXES, *X_AXES], mean=False))
    for label, res in results.items():
        values = np.concatenate([res["fwd_rmse"], res["inv_rmse"] * 1e3])
        print(f"| {label} | " + " | ".join(f"{v:.3g}" for v in values) + " |")
    print("\neq. 2 step W_i + K (x - x_i) from the nearest training sample, mean forward NRMSE\n")
    print(_header(["with stiffness() (PSD)", "with jacobian() (raw slope)"], mean=False))
    for label, res in results.items():
        print(f"| {label} | {res['eq2_k'].mean():.3f} | {res['eq2_j'].mean():.3f} |")


def sweep(dataset: CalibrationDataset, args: argparse.Namespace, seeds: list[int]) -> None:
    """Mean NRMSE of llr variants: random hold-outs (averaged over seeds) and the level hold-out."""
    level_split = level_holdout(dataset, args.level_step, args.level_every)
    print(f"\nllr variants, mean NRMSE over the six axes (random {args.holdout:.0%} hold-out, seeds {seeds};"
          f" every {args.level_every}rd pz level held out)\n")
    print(_header(["fwd random", "inv random", "fwd levels", "inv levels", "eq.2 K random"], mean=False))
    for label, options in SWEEP:
        runs = [evaluate(dataset, *random_holdout(len(dataset), args.holdout, s), options) for s in seeds]
        levels = evaluate(dataset, *level_split, options)
        cells = [np.mean([run["fwd_nrmse"].mean() for run in runs]), np.mean([run["inv_nrmse"].mean() for run in runs]),
                 levels["fwd_nrmse"].mean(), levels["inv_nrmse"].mean(), np.mean([run["eq2_k"].mean() for run in runs])]
        print(f"| {label} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--data", help="calibration file: .npz (CalibrationDataset) or .json (real layout)")
    source.add_argument("--real", action="store_true", help="the real data set (default when no --data)")
    source.add_argument("--synthetic", action="store_true", help="draw data from the known synthetic law")
    parser.add_argument("--n", type=int, default=2000, help="samples of --synthetic")
    parser.add_argument("--holdout", type=float, default=0.2, help="random hold-out fraction")
    parser.add_argument("--seed", type=int, default=0, help="first hold-out seed (and --synthetic's seed)")
    parser.add_argument("--repeats", type=int, default=1, help="random hold-outs averaged, seeds seed..")
    parser.add_argument("--level-step", type=float, default=0.0005, help="pz grid of the level hold-out, m")
    parser.add_argument("--level-every", type=int, default=3, help="hold out every n-th pz level")
    parser.add_argument("--sweep", action="store_true", help="only compare llr variants (metric, k, ridges)")
    args = parser.parse_args(argv)

    dataset = load_dataset(args)
    print(f"data: {dataset.metadata.get('source', '?')}, {len(dataset)} samples")
    seeds = list(range(args.seed, args.seed + args.repeats))
    if args.sweep:
        sweep(dataset, args, seeds)
        return 0
    random_results: dict[str, dict[str, NDArray]] = {}
    for label, options in CONFIGS:
        runs = [evaluate(dataset, *random_holdout(len(dataset), args.holdout, s), options) for s in seeds]
        random_results[label] = {key: np.mean([run[key] for run in runs], axis=0) for key in runs[0]}
    report(f"random {args.holdout:.0%} hold-out, seeds {seeds}", random_results)

    train, hold = level_holdout(dataset, args.level_step, args.level_every)
    if len(hold) and len(train) > 100:
        level_results = {label: evaluate(dataset, train, hold, options) for label, options in CONFIGS}
        report(f"every {args.level_every}rd pz level held out ({len(hold)} samples)", level_results)
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
