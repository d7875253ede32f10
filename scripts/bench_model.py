"""Time the cup model's query pair (one ``stiffness`` + one ``displacement``): today's numpy path beside the new one.

For each data set size (``--n``, default 2,000 and 20,000 samples) the same process builds
the default model twice: with ``search="numpy"`` (the numpy path that was the default before
the compiled kernels: brute force on up to 10,000 unique points, else ``cKDTree``) and with
``search="auto"`` (the default: the numba kernels of ``agents/qp/cup_kernels.py`` on their KD
tree, or the numpy path when numba is absent). It prints, per size, each query's median time
on both paths and their ratio (new / old), the largest difference between their answers, then
the new path's growth with the data size beside the data's growth.

The data set is the real one resampled to n samples (a bootstrap with a small jitter of 2 %
of each axis' spread on the displacements, except the exact neutral-pose repeats, which stay
repeats, and on all wrenches, so that both search spaces hold about n distinct points) when the
file is on this machine, else the synthetic law. Every timed call gets a fresh query (a
displacement and a wrench drawn near the data), so the model's last-query cache never hits.
Old and new calls are timed in interleaved rounds, so that a change in the machine's load
hits both; medians of the calling thread's CPU time over ``--repeats`` calls each. The machine
is shared: ratios hold better than times.

Example::

    python scripts/bench_model.py --n 2000 20000 --repeats 3000
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from agents.qp import cup_kernels
from agents.qp.cup_model import LocallyLinearCupModel
from suction_gym.calibration.dataset import CalibrationDataset, synthetic_dataset
from suction_gym.calibration.real_data import default_real_data_path, real_data_missing_message
from suction_gym.cli import UsageError, run

#: The timed queries: name → call(model, x, w).
QUERIES: dict[str, Callable[[LocallyLinearCupModel, np.ndarray, np.ndarray], object]] = {
    "stiffness + displacement": lambda m, x, w: (m.stiffness(x), m.displacement(w)),
    "stiffness alone": lambda m, x, w: m.stiffness(x),
    "displacement alone": lambda m, x, w: m.displacement(w),
    "wrench alone": lambda m, x, w: m.wrench(x),
}


def bench_dataset(n: int, seed: int) -> CalibrationDataset:
    """The real data set resampled to n samples, or the synthetic law when it is absent."""
    path = default_real_data_path()
    if path is None:
        print(f"{real_data_missing_message()}; timing on the synthetic law instead")
        return synthetic_dataset(n=n, seed=seed)
    real = CalibrationDataset.from_real_file(path)
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(real), size=n)
    X, W = real.X[pick].copy(), real.W[pick].copy()
    moved = np.linalg.norm(X[:, 3:], axis=1) > 0  # jitter all but the exact neutral repeats
    X[moved] += rng.normal(size=(int(moved.sum()), 6)) * 0.02 * real.X.std(axis=0)
    W += rng.normal(size=W.shape) * 0.02 * real.W.std(axis=0)
    return CalibrationDataset(X, W, {"source": "real, resampled", "n": n, "seed": seed})


def interleaved_medians(calls: dict[str, Callable[[int], object]], repeats: int, rounds: int = 10) -> dict[str, float]:
    """Median CPU time (this thread's) in µs of each ``call(i)``, i = 0..repeats-1, timed in interleaved rounds."""
    for call in calls.values():  # warm-up (and, for the compiled path, loading or compiling the kernels)
        for i in range(min(50, repeats)):
            call(i)
    times = {name: np.empty(repeats) for name in calls}
    clock = time.thread_time_ns  # CPU time: a shared machine's other processes do not count (about 1 µs per read)
    bounds = np.linspace(0, repeats, rounds + 1).astype(int)
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        for name, call in calls.items():
            out = times[name]
            for i in range(start, stop):
                begin = clock()
                call(i)
                out[i] = clock() - begin
    return {name: float(np.median(values) / 1e3) for name, values in times.items()}


def bench_size(n: int, repeats: int, seed: int) -> dict[str, tuple[float, float]]:
    """(old µs, new µs) per query for a data set of n samples; prints the table for this size."""
    dataset = bench_dataset(n, seed)
    rng = np.random.default_rng(seed + 1)
    rows = rng.integers(0, len(dataset), size=repeats)
    x_queries = dataset.X[rows] + rng.normal(size=(rows.size, 6)) * 0.05 * dataset.X.std(axis=0)
    w_queries = dataset.W[rows] + rng.normal(size=(rows.size, 6)) * 0.05 * dataset.W.std(axis=0)
    old = LocallyLinearCupModel.from_dataset(dataset, search="numpy")
    new = LocallyLinearCupModel.from_dataset(dataset)
    path = "compiled (numba)" if new.compiled else "numpy (numba not installed)"
    distinct_x, distinct_w = old.distinct_samples
    print(f"data: {dataset.metadata['source']}, {len(dataset)} samples ({distinct_x} distinct "
          f"displacements, {distinct_w} distinct wrenches); new path: {path}; {repeats} calls per query")

    # the answers first: the largest difference over the timed queries, in units of each axis' scale
    worst_k = worst_x = 0.0
    for x, w in zip(x_queries[:500], w_queries[:500], strict=True):
        k_old = old.stiffness(x)
        worst_k = max(worst_k, float(np.abs(new.stiffness(x) - k_old).max() / np.abs(k_old).max()))
        worst_x = max(worst_x, float(np.max(np.abs(new.displacement(w) - old.displacement(w)) / old.x_scale)))

    results: dict[str, tuple[float, float]] = {}
    for name, query in QUERIES.items():
        medians = interleaved_medians({
            "old": lambda i, q=query: q(old, x_queries[i], w_queries[i]),
            "new": lambda i, q=query: q(new, x_queries[i], w_queries[i]),
        }, repeats)
        results[name] = (medians["old"], medians["new"])
    width = max(len(name) for name in results)
    print(f"{'query':<{width}}  {'old µs':>8}  {'new µs':>8}  new / old")
    for name, (t_old, t_new) in results.items():
        print(f"{name:<{width}}  {t_old:8.1f}  {t_new:8.1f}  {t_new / t_old:9.2f}")
    print(f"largest difference new - old over {min(500, repeats)} queries: stiffness {worst_k:.1e} of its largest "
          f"entry, displacement {worst_x:.1e} of the axis scales\n")
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[2000, 20000], help="data set sizes")
    parser.add_argument("--repeats", type=int, default=3000, help="timed calls per query and path")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if min(args.n) < 100 or args.repeats < 1:
        raise UsageError("--n must be at least 100 and --repeats at least 1")
    if not cup_kernels.COMPILED:
        print("numba is not installed: the new path is the numpy path, the ratios are 1 up to noise\n")

    by_size = {n: bench_size(n, args.repeats, args.seed) for n in args.n}
    if len(by_size) > 1:
        sizes = sorted(by_size)
        small, large = sizes[0], sizes[-1]
        pair = "stiffness + displacement"
        old_growth = by_size[large][pair][0] / by_size[small][pair][0]
        new_growth = by_size[large][pair][1] / by_size[small][pair][1]
        print(f"query pair, {large} / {small} samples (data x{large / small:.0f}): old x{old_growth:.2f}, "
              f"new x{new_growth:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
