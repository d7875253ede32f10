"""The compiled kernels of the cup model: exact neighbours by both searches, pure-Python bodies = compiled ones."""

from __future__ import annotations

import numpy as np
import pytest

from agents.qp import cup_kernels
from agents.qp.cup_kernels import KDTree

needs_numba = pytest.mark.skipif(not cup_kernels.COMPILED, reason="numba is not installed")


def _points(n: int, seed: int, grid: bool = False) -> np.ndarray:
    """Anisotropic Gaussian points; ``grid`` rounds two axes to a few levels (many ties, like the rig's pz)."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 6)) * [1.0, 2.0, 0.5, 1.0, 0.1, 3.0]
    if grid:
        points[:, 2] = np.round(points[:, 2] * 4) / 4
        points[:, 4] = 0.0
    return points


def _brute(points: np.ndarray, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    d2 = ((points - q) ** 2).sum(axis=1)
    order = np.argsort(d2, kind="stable")
    return d2[order[:k]], order


@pytest.mark.parametrize("scan_max", [0, 10**9], ids=["tree", "scan"])
@pytest.mark.parametrize("n,k,grid", [(1, 1, False), (40, 40, False), (500, 61, False), (3000, 61, True),
                                      (700, 5, True)])
def test_search_finds_the_exact_neighbours(scan_max: int, n: int, k: int, grid: bool) -> None:
    points = _points(n, seed=n + k, grid=grid)
    tree = KDTree(points, leaf_size=8, scan_max=scan_max)
    rng = np.random.default_rng(1)
    queries = np.vstack([points[rng.integers(0, n, 30)] + rng.normal(size=(30, 6)) * 0.1,
                         rng.normal(size=(10, 6)) * 20.0, points[:5]])
    for q in queries:
        d2, idx = tree.query(q, k)
        ref_d2, order = _brute(points, q, k)
        np.testing.assert_allclose(d2, ref_d2, rtol=1e-12, atol=1e-12)
        assert np.all(np.diff(d2) >= 0.0)
        np.testing.assert_allclose(((points[idx] - q) ** 2).sum(axis=1), d2, rtol=1e-12, atol=1e-12)
        assert len(set(idx.tolist())) == k
        # the set is exact up to ties at the k-th distance
        inside = set(order[: np.searchsorted(ref_d2, ref_d2[-1], side="left")].tolist())
        assert inside <= set(idx.tolist())


def test_tree_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="shape"):
        KDTree(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="finite"):
        KDTree(np.full((10, 6), np.nan))
    tree = KDTree(_points(20, seed=0))
    with pytest.raises(ValueError, match="k must"):
        tree.query(np.zeros(6), 21)
    with pytest.raises(ValueError, match="six finite"):
        tree.query(np.zeros(5), 3)
    with pytest.raises(ValueError, match="six finite"):
        tree.query(np.array([0.0, 0.0, np.nan, 0.0, 0.0, 0.0]), 3)


def test_select_keeps_the_k_smallest() -> None:
    rng = np.random.default_rng(2)
    for trial in range(300):
        n = int(rng.integers(1, 150))
        k = int(rng.integers(1, n + 1))
        d2 = rng.integers(0, 12, n).astype(np.float64) if trial % 2 else rng.random(n)  # with and without ties
        idx = np.arange(n)
        work = d2.copy()
        largest = cup_kernels.select(work, idx, n, k)
        assert np.array_equal(np.sort(work[:k]), np.sort(d2)[:k])
        assert largest == np.sort(d2)[k - 1]
        assert np.array_equal(d2[idx], work)  # the indices moved with the distances


@needs_numba
def test_pure_python_bodies_match_the_compiled_kernels() -> None:
    """Each kernel's Python body (numba's ``py_func``, the code without numba) gives the compiled answer."""
    points = _points(300, seed=3)
    rng = np.random.default_rng(4)
    k = 12
    for scan_max in (0, 10**9):
        tree = KDTree(points, leaf_size=8, scan_max=scan_max)
        for q in points[:6] + rng.normal(size=(6, 6)) * 0.2:
            for kernel in (cup_kernels.knn, cup_kernels.knn_scan, cup_kernels.search):
                args = tree.args if kernel is not cup_kernels.knn else (tree.points, *tree.args[2:])
                if kernel is cup_kernels.knn_scan and scan_max == 0:
                    args = (tree.points, np.ascontiguousarray(tree.points.T), *tree.args[2:])
                compiled = kernel(*args, q, k)
                python = kernel.py_func(*args, q, k)
                assert set(compiled[1].tolist()) == set(python[1].tolist())
                np.testing.assert_allclose(np.sort(compiled[0]), np.sort(python[0]), rtol=1e-14, atol=0)

    # the llr kernels on random but well-posed data
    counts = rng.integers(1, 3, 300).astype(np.float64)
    sym = rng.normal(size=(300, 6, 6))
    field = np.ascontiguousarray((sym + np.swapaxes(sym, 1, 2)).reshape(300, 36))
    moment_rows = rng.normal(size=(300, 91))
    moment_rows[:, :91].reshape(300, 7, 13)[:, :, :7] = np.eye(7)  # a positive-definite system
    reg = np.zeros((7, 13))
    tree = KDTree(points)
    x, inv_scale = points[7] * 1.01, np.ones(6)
    outputs = {}
    for name, function in (("compiled", cup_kernels.neighbourhood), ("python", cup_kernels.neighbourhood.py_func)):
        q, weights, idx = np.empty(6), np.empty(k), np.empty(k, dtype=np.int64)
        function(x, inv_scale, k, 1.0 + 1e-6, *tree.args, q, weights, idx)
        K = np.empty((6, 6))
        (cup_kernels.blend if name == "compiled" else cup_kernels.blend.py_func)(weights, idx, counts, field, K)
        moments, prediction, beta = np.empty((7, 13)), np.empty(6), np.empty((7, 6))
        fit = cup_kernels.affine_fit if name == "compiled" else cup_kernels.affine_fit.py_func
        assert fit(weights, idx, moment_rows, reg, q, moments, prediction, beta)
        outputs[name] = (q, weights[np.argsort(idx)], np.sort(idx), K, moments, prediction, beta)
    for compiled, python in zip(outputs["compiled"], outputs["python"], strict=True):
        np.testing.assert_allclose(compiled, python, rtol=1e-12, atol=1e-12)
    K = outputs["compiled"][3]
    assert np.array_equal(K, K.T)
    # the fit is the Cholesky solution of the regularised system
    system = outputs["compiled"][4] + reg
    np.testing.assert_allclose(outputs["compiled"][6], np.linalg.solve(system[:, :7], system[:, 7:]), rtol=1e-9)


def _scan_before(points_t: np.ndarray, nodes: np.ndarray, boxes: np.ndarray, index: np.ndarray, q: np.ndarray,
                 k: int) -> tuple[np.ndarray, np.ndarray]:
    """knn_scan as it was until session 7 (the kept list first, then its histogram), in numpy around the compiled
    quickselect: the reference the faster scan must equal bit for bit (the neighbours and their order)."""
    node = 0
    while nodes[node, 2] >= 0:
        children = nodes[node, 2:4]
        gaps = [np.maximum(np.maximum(boxes[c, :6] - q, q - boxes[c, 6:]), 0.0) for c in children]
        sums = []
        for gap in gaps:  # the same sums in the same order as the kernel
            total = 0.0
            for g in gap:
                if g > 0.0:
                    total += g * g
            sums.append(total)
        child = children[0] if sums[0] <= sums[1] else children[1]
        if nodes[child, 1] - nodes[child, 0] < 2 * k:
            break
        node = child
    d2 = np.zeros(points_t.shape[1])
    for j in range(6):
        diff = points_t[j] - q[j]
        d2 += diff * diff
    start, end = nodes[node, 0], nodes[node, 1]
    seed_d, seed_i = d2[start:end].copy(), np.arange(end - start)
    bound = cup_kernels.select(seed_d, seed_i, end - start, k) if end - start > k else np.inf
    kept = np.flatnonzero(d2 <= bound)
    kept_d = d2[kept]
    if kept.size > 2 * k and bound > 0.0:
        bins = (kept_d * (64.0 / bound)).astype(np.int64)
        top = int(np.searchsorted(np.cumsum(np.bincount(bins, minlength=65)), k))
        kept, kept_d = kept[bins <= top], kept_d[bins <= top]
    kept, kept_d = kept.copy(), kept_d.copy()
    if kept.size > k:
        cup_kernels.select(kept_d, kept, kept.size, k)
    return kept_d[:k], index[kept[:k]]


@needs_numba
@pytest.mark.parametrize("grid", [False, True])
def test_scan_is_the_previous_scan_bit_for_bit(grid: bool) -> None:
    """The scan's answers, their order included (llr's sums run in it), are those of the previous algorithm."""
    points = _points(2000, seed=11, grid=grid)
    tree = KDTree(points)
    rng = np.random.default_rng(12)
    queries = np.vstack([points[rng.integers(0, 2000, 150)] + rng.normal(size=(150, 6)) * 0.05,
                         rng.normal(size=(40, 6)) * 3.0, points[:10]])
    for k in (61, 5):
        for q in queries:
            d2, idx = cup_kernels.knn_scan(*tree.args, q, k)
            ref_d2, ref_idx = _scan_before(tree.points_t, tree.nodes, tree.boxes, tree.index, q, k)
            assert np.array_equal(d2, ref_d2) and np.array_equal(idx, ref_idx)
