"""Time one ``stiffness`` + one ``displacement`` query of the cup model on a 2,000-sample set.

The data set is the real one resampled to ``--n`` samples (a bootstrap with a small
jitter, so poses stay distinct, and the neutral-pose repeats stay repeats) when the
file is on this machine, else the synthetic law. Every timed call gets a fresh query
(a displacement and a wrench drawn near the data), so the model's last-query cache
never hits. Printed beside each other, from the same run:

* the model's default configuration (``search="auto"``);
* the same model with ``search="kdtree"`` (``cKDTree.query`` for every query) and with
  ``search="brute"``;
* the bare neighbour searches: ``cKDTree.query``, the naive brute force
  ``argpartition(((Z - q)**2).sum(1))`` over all points, and the brute force the model
  uses (``|z|² - 2 z·q``, then ``argpartition``);

with the ratios of the brute-force and KD-tree paths. Medians over ``--repeats``
calls; the machine is shared, so ratios hold better than times.

Example::

    python scripts/bench_model.py --n 2000 --repeats 3000
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from agents.qp.cup_model import LocallyLinearCupModel
from suction_gym.calibration.dataset import CalibrationDataset, synthetic_dataset
from suction_gym.calibration.real_data import default_real_data_path, real_data_missing_message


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
    return CalibrationDataset(X, W, {"source": "real, resampled", "n": n, "seed": seed})


def median_us(call: Callable[[int], object], repeats: int) -> float:
    """Median wall time in µs of ``call(i)`` over ``repeats`` calls (after a short warm-up)."""
    for i in range(min(50, repeats)):
        call(i)
    times = np.empty(repeats)
    clock = time.perf_counter
    for i in range(repeats):
        start = clock()
        call(i)
        times[i] = clock() - start
    return float(np.median(times) * 1e6)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=2000, help="data set size")
    parser.add_argument("--repeats", type=int, default=3000, help="timed calls per measurement")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    dataset = bench_dataset(args.n, args.seed)
    rng = np.random.default_rng(args.seed + 1)
    rows = rng.integers(0, len(dataset), size=args.repeats + 50)
    x_queries = dataset.X[rows] + rng.normal(size=(rows.size, 6)) * 0.05 * dataset.X.std(axis=0)
    w_queries = dataset.W[rows] + rng.normal(size=(rows.size, 6)) * 0.05 * dataset.W.std(axis=0)
    print(f"data: {dataset.metadata['source']}, {len(dataset)} samples; {args.repeats} calls per line\n")

    results: dict[str, float] = {}
    for search in ("auto", "kdtree", "brute"):
        model = LocallyLinearCupModel.from_dataset(dataset, search=search)

        def pair(i: int, model: LocallyLinearCupModel = model) -> None:
            model.stiffness(x_queries[i])
            model.displacement(w_queries[i])

        results[f"model stiffness + displacement, search={search}"] = median_us(pair, args.repeats)
        if search == "auto":
            results["model stiffness alone"] = median_us(lambda i, m=model: m.stiffness(x_queries[i]),
                                                         args.repeats)
            results["model displacement alone"] = median_us(lambda i, m=model: m.displacement(w_queries[i]),
                                                            args.repeats)
            results["model wrench alone"] = median_us(lambda i, m=model: m.wrench(x_queries[i]), args.repeats)

    model = LocallyLinearCupModel.from_dataset(dataset, search="kdtree")
    side = model._fwd
    k1 = model.k + 1
    points = side.zt2.T / 2.0
    scaled = x_queries / model.x_scale
    results["search: cKDTree.query"] = median_us(lambda i: side.tree.query(scaled[i], k1), args.repeats)
    results["search: naive brute force"] = median_us(
        lambda i: np.argpartition(((points - scaled[i]) ** 2).sum(axis=1), k1 - 1)[:k1], args.repeats)
    results["search: brute force as in the model"] = median_us(
        lambda i: np.argpartition(side.sq_norms - scaled[i] @ side.zt2, k1 - 1)[:k1], args.repeats)

    width = max(len(name) for name in results)
    for name, value in results.items():
        print(f"{name:<{width}}  {value:8.1f} µs")
    kd = results["model stiffness + displacement, search=kdtree"]
    print()
    print(f"query pair, brute / kdtree: {results['model stiffness + displacement, search=brute'] / kd:.2f}")
    print(f"query pair, auto (default) / kdtree: {results['model stiffness + displacement, search=auto'] / kd:.2f}")
    kd_search = results["search: cKDTree.query"]
    print(f"search, naive brute / cKDTree: {results['search: naive brute force'] / kd_search:.2f}")
    print(f"search, model's brute / cKDTree: {results['search: brute force as in the model'] / kd_search:.2f}")


if __name__ == "__main__":
    main()
