"""LocallyLinearCupModel: exact on linear data, PSD always, single = batch, accurate on real data."""

from __future__ import annotations

import numpy as np
import pytest

from agents.qp import cup_kernels
from agents.qp.cup_model import METHODS, LocallyLinearCupModel
from suction_gym.calibration.dataset import CalibrationDataset, synthetic_dataset
from suction_gym.calibration.real_data import default_real_data_path

needs_numba = pytest.mark.skipif(not cup_kernels.COMPILED, reason="numba is not installed")

#: every method plus the llr variants
CONFIGS = [{"method": m} for m in METHODS] + [
    {"stiffness_mode": "blend"},
    {"stiffness_mode": "refit"},
    {"inverse": "newton", "newton_damping": 1e-6, "newton_steps": 3},  # undamped: exact on linear data
    {"search": "numpy"},
    {"search": "kdtree"},
    {"search": "brute"},
]
IDS = [",".join(f"{k}={v}" for k, v in c.items()) for c in CONFIGS]


def _linear_law(seed: int = 1, n: int = 500) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Samples spread like the real data set, wrenches from an affine law with a random SPD stiffness."""
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-3e-3, 3e-3, (n, 2)), rng.uniform(-0.021, -0.007, n),
                         rng.uniform(-0.4, 0.4, (n, 2)), rng.uniform(-0.03, 0.03, n)])
    scale = np.array([1e-3, 1e-3, 1e-3, 0.05, 0.05, 0.05])  # 1 mm ~ 0.05 rad
    A = rng.normal(size=(6, 6))
    K = (A @ A.T + np.eye(6)) / np.outer(scale, scale) * 1e-3  # ≈ 1e3 N/m, ≈ 0.4 N·m/rad
    c = rng.normal(size=6)
    return X, c + X @ K.T, K, c


def _assert_close_spd(estimate: np.ndarray, K: np.ndarray, tol: float) -> None:
    """|ΔK_ij| ≤ tol · sqrt(K_ii K_jj): relative error in the matrix's own scaling."""
    norm = np.sqrt(np.outer(np.diag(K), np.diag(K)))
    assert np.max(np.abs(estimate - K) / norm) < tol


def _assert_psd(K: np.ndarray) -> None:
    K = np.atleast_3d(K) if K.ndim == 2 else K
    K = K.reshape(-1, 6, 6)
    assert np.all(np.isfinite(K))
    assert np.array_equal(K, np.swapaxes(K, 1, 2)), "stiffness must be exactly symmetric"
    assert np.linalg.eigvalsh(K).min() >= -1e-12


@pytest.mark.parametrize("options", CONFIGS, ids=IDS)
def test_linear_law_is_recovered(options: dict) -> None:
    X, W, K, c = _linear_law()
    model = LocallyLinearCupModel(X, W, **options)
    rng = np.random.default_rng(2)
    queries = X[rng.integers(0, len(X), 20)] + rng.normal(size=(20, 6)) * [2e-4, 2e-4, 2e-4, 0.01, 0.01, 0.0]
    wrenches = c + queries @ K.T
    for q, w in zip(queries[:3], wrenches[:3], strict=True):
        _assert_close_spd(model.stiffness(q), K, 1e-6)
        _assert_close_spd(model.jacobian(q), K, 1e-6)
        assert np.abs(model.wrench(q) - w).max() < 1e-6 * np.abs(w).max()
        assert np.all(np.abs(model.displacement(w) - q) < 1e-6 * np.abs(queries).max(axis=0))
    stiff = model.stiffness(queries)
    for k in stiff:
        _assert_close_spd(k, K, 1e-6)
    np.testing.assert_allclose(model.wrench(queries), wrenches, rtol=0, atol=1e-6 * np.abs(wrenches).max())
    error = np.abs(model.displacement(wrenches) - queries) / np.abs(queries).max(axis=0)
    assert error.max() < 1e-6


def _stress_queries(dataset: CalibrationDataset, seed: int = 0) -> np.ndarray:
    """Training points, small and large perturbations, pure translations and far extrapolations."""
    rng = np.random.default_rng(seed)
    X = dataset.X
    spread = X.std(axis=0) + np.array([1e-3] * 3 + [0.05] * 3) * 1e-3
    picks = X[rng.integers(0, len(X), 40)]
    near = picks + rng.normal(size=picks.shape) * 0.05 * spread
    far = X.mean(axis=0) + rng.normal(size=(20, 6)) * 4.0 * spread
    translations = picks.copy()
    translations[:, 3:] = 0.0
    return np.vstack([picks, near, far, translations])


def _stress(dataset: CalibrationDataset) -> None:
    queries = _stress_queries(dataset)
    for options in CONFIGS:
        model = LocallyLinearCupModel.from_dataset(dataset, **options)
        _assert_psd(model.stiffness(queries))
        for q in queries[::7]:
            _assert_psd(model.stiffness(q))


def test_stiffness_psd_on_translation_only_data() -> None:
    _stress(synthetic_dataset(400, seed=5, translation_only_fraction=1.0))


def test_stiffness_psd_on_mixed_synthetic_data() -> None:
    _stress(synthetic_dataset(600, seed=6))


def test_stiffness_psd_on_real_data() -> None:
    path = default_real_data_path()
    if path is None:
        pytest.skip("real calibration data not on this machine")
    _stress(CalibrationDataset.from_real_file(path))


@pytest.mark.parametrize("options", CONFIGS, ids=IDS)
def test_single_and_batch_queries_agree(options: dict) -> None:
    dataset = synthetic_dataset(500, seed=7)
    model = LocallyLinearCupModel.from_dataset(dataset, **options)
    rng = np.random.default_rng(8)
    xs = dataset.X[rng.integers(0, 500, 12)] + rng.normal(size=(12, 6)) * 0.1 * dataset.X.std(axis=0)
    ws = dataset.W[rng.integers(0, 500, 12)] + rng.normal(size=(12, 6)) * 0.1 * dataset.W.std(axis=0)
    batch = {name: getattr(model, name)(xs) for name in ("wrench", "stiffness", "jacobian")}
    batch["displacement"] = model.displacement(ws)
    for i in range(len(xs)):
        for name in ("wrench", "stiffness", "jacobian"):
            single = getattr(model, name)(xs[i])
            np.testing.assert_allclose(single, batch[name][i], rtol=1e-8, atol=1e-10 * np.abs(batch[name]).max(),
                                       err_msg=name)
        np.testing.assert_allclose(model.displacement(ws[i]), batch["displacement"][i], rtol=1e-8,
                                   atol=1e-10 * np.abs(batch["displacement"]).max())


def test_last_query_cache_is_keyed_on_the_query() -> None:
    dataset = synthetic_dataset(400, seed=9)
    model = LocallyLinearCupModel.from_dataset(dataset)
    fresh = LocallyLinearCupModel.from_dataset(dataset)
    a, b = dataset.X[3] + 1e-4, dataset.X[200] - 1e-4
    first = model.stiffness(a).copy()
    model.wrench(b)
    np.testing.assert_array_equal(model.stiffness(a), first)
    x = a.copy()
    model.stiffness(x)
    x[2] += 1e-3  # mutate the caller's array in place: a new query, not a cache hit
    np.testing.assert_array_equal(model.stiffness(x), fresh.stiffness(x))
    np.testing.assert_array_equal(model.wrench(x), fresh.wrench(x))


def test_rejects_bad_arguments() -> None:
    X, W, _, _ = _linear_law(n=50)
    with pytest.raises(ValueError, match="shape"):
        LocallyLinearCupModel(X[:, :5], W[:, :5])
    with pytest.raises(ValueError, match="method"):
        LocallyLinearCupModel(X, W, method="magic")
    with pytest.raises(ValueError, match="k must"):
        LocallyLinearCupModel(X, W, k=50)
    with pytest.raises(ValueError, match="x_scale"):
        LocallyLinearCupModel(X, W, k=20, x_scale=[1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
    model = LocallyLinearCupModel(X, W, k=20)
    with pytest.raises(ValueError, match="shape"):
        model.wrench(np.zeros(5))


def _real_nrmse(options: dict) -> tuple[float, float]:
    path = default_real_data_path()
    if path is None:
        pytest.skip("real calibration data not on this machine")
    train, hold = CalibrationDataset.from_real_file(path).split(0.2, seed=0)
    model = LocallyLinearCupModel.from_dataset(train, **options)

    def nrmse(pred: np.ndarray, true: np.ndarray) -> float:
        return float(np.mean(np.sqrt(((pred - true) ** 2).mean(axis=0)) / true.std(axis=0)))

    return nrmse(model.wrench(hold.X), hold.W), nrmse(model.displacement(hold.W), hold.X)


def test_real_holdout_default_beats_local_lstsq() -> None:
    forward, inverse = _real_nrmse({})
    lstsq_forward, lstsq_inverse = _real_nrmse({"method": "lstsq", "k": 30})
    assert forward <= lstsq_forward and inverse <= lstsq_inverse, (forward, inverse, lstsq_forward, lstsq_inverse)
    assert forward <= 0.40 and inverse <= 0.40


# ---------------------------------------------------------------------- the compiled single queries
#
# The reference is the numpy path (search="numpy"), which was the implementation of the single
# queries before the compiled kernels: brute force or cKDTree, numpy moments and LAPACK solves.


def _queries(dataset: CalibrationDataset, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Displacements and wrenches near the data (5 % and 50 % of the spread) and far from it (3 spreads)."""
    rng = np.random.default_rng(seed)
    out = []
    for values in (dataset.X, dataset.W):
        spread = values.std(axis=0)
        near = values[rng.integers(0, len(values), n)] + rng.normal(size=(n, 6)) * 0.05 * spread
        wide = values[rng.integers(0, len(values), n // 4)] + rng.normal(size=(n // 4, 6)) * 0.5 * spread
        far = values.mean(axis=0) + rng.normal(size=(n // 8, 6)) * 3.0 * spread
        out.append(np.vstack([near, wide, far, values[:5]]))  # and training points themselves
    return out[0], out[1]


def _assert_matches_reference(model: LocallyLinearCupModel, reference: LocallyLinearCupModel, xs: np.ndarray,
                              ws: np.ndarray) -> None:
    """Each single query of model within 1e-9 of the reference's, in units of each axis' scale."""
    assert model.compiled and not reference.compiled
    k_scale = np.sqrt(np.outer(model.w_scale / model.x_scale, model.w_scale / model.x_scale))
    for x in xs:
        stiffness = model.stiffness(x)
        assert np.array_equal(stiffness, stiffness.T), "stiffness must be exactly symmetric"
        np.testing.assert_allclose(stiffness / k_scale, reference.stiffness(x) / k_scale, rtol=0, atol=1e-9)
        np.testing.assert_allclose(model.wrench(x) / model.w_scale, reference.wrench(x) / model.w_scale,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(model.jacobian(x) / k_scale, reference.jacobian(x) / k_scale, rtol=0, atol=1e-9)
    for w in ws:
        np.testing.assert_allclose(model.displacement(w) / model.x_scale, reference.displacement(w) / model.x_scale,
                                   rtol=0, atol=1e-9)


@needs_numba
@pytest.mark.parametrize("options", [{}, {"stiffness_mode": "refit"}, {"k": 10}, {"k": 120, "ridge": 0.3}], ids=str)
def test_compiled_queries_match_the_numpy_path(options: dict) -> None:
    dataset = synthetic_dataset(800, seed=11)
    model = LocallyLinearCupModel.from_dataset(dataset, **options)
    reference = LocallyLinearCupModel.from_dataset(dataset, search="numpy", **options)
    _assert_matches_reference(model, reference, *_queries(dataset, 200, seed=12))


@needs_numba
def test_compiled_queries_match_the_numpy_path_on_the_tree_descent(monkeypatch: pytest.MonkeyPatch) -> None:
    """Above SCAN_MAX points the kernels descend the tree instead of scanning: the same answers."""
    monkeypatch.setattr(cup_kernels.KDTree.__init__, "__defaults__", (16, 100))  # leaf_size, scan_max
    dataset = synthetic_dataset(800, seed=13)
    model = LocallyLinearCupModel.from_dataset(dataset)
    assert model._fwd.tree_args[1].shape == (6, 0) and model._inv.tree_args[1].shape == (6, 0)
    reference = LocallyLinearCupModel.from_dataset(dataset, search="numpy")
    _assert_matches_reference(model, reference, *_queries(dataset, 200, seed=14))


@needs_numba
def test_compiled_queries_match_the_numpy_path_on_real_data() -> None:
    path = default_real_data_path()
    if path is None:
        pytest.skip("real calibration data not on this machine")
    dataset = CalibrationDataset.from_real_file(path)  # 243 exact repeats of the neutral pose
    model = LocallyLinearCupModel.from_dataset(dataset)
    reference = LocallyLinearCupModel.from_dataset(dataset, search="numpy")
    xs, ws = _queries(dataset, 300, seed=15)
    neutral = dataset.X[np.linalg.norm(dataset.X, axis=1) == np.linalg.norm(dataset.X, axis=1).min()][:1]
    _assert_matches_reference(model, reference, np.vstack([xs, neutral]), ws)


@needs_numba
def test_compiled_fit_falls_back_where_the_system_is_singular() -> None:
    """Translation-only data without a ridge: the forward fit is singular and the numpy path's lstsq answers."""
    dataset = synthetic_dataset(300, seed=18, translation_only_fraction=1.0)
    model = LocallyLinearCupModel.from_dataset(dataset, ridge=0.0)
    reference = LocallyLinearCupModel.from_dataset(dataset, ridge=0.0, search="numpy")
    side = model._fwd
    q = dataset.X[5] * side.inv_s_in
    weights, idx = reference._neighbourhood_single(reference._fwd, q)
    moments, prediction, beta = np.empty((7, 13)), np.empty(6), np.empty((7, 6))
    assert not cup_kernels.affine_fit(weights, idx, side.moment_rows, side.reg, q, moments, prediction, beta)
    xs = dataset.X[:20] + np.array([1e-5, -1e-5, 1e-5, 0.0, 0.0, 0.0])
    for x in xs:
        wrench = model.wrench(x)
        assert np.all(np.isfinite(wrench))
        np.testing.assert_allclose(wrench / model.w_scale, reference.wrench(x) / model.w_scale, rtol=0, atol=1e-9)


@needs_numba
def test_compiled_answers_are_fresh_arrays() -> None:
    """The kernels write into scratch arrays: what a query returned must not change with the next query."""
    dataset = synthetic_dataset(300, seed=16)
    model = LocallyLinearCupModel.from_dataset(dataset)
    fresh = LocallyLinearCupModel.from_dataset(dataset)
    a, b = dataset.X[1] + 1e-4, dataset.X[100] - 1e-4
    k_a, w_a, x_a = model.stiffness(a), model.wrench(a), model.displacement(dataset.W[2])
    saved = k_a.copy(), w_a.copy(), x_a.copy()
    model.stiffness(b)
    model.wrench(b)
    model.displacement(dataset.W[50])
    for kept, copy in zip((k_a, w_a, x_a), saved, strict=True):
        np.testing.assert_array_equal(kept, copy)
    np.testing.assert_array_equal(model.wrench(a), fresh.wrench(a))  # wrench first, then stiffness from the cache
    np.testing.assert_array_equal(model.stiffness(a), fresh.stiffness(a))


@needs_numba
def test_compiled_path_handles_non_finite_queries_as_the_numpy_path() -> None:
    dataset = synthetic_dataset(300, seed=19)
    model = LocallyLinearCupModel.from_dataset(dataset)
    reference = LocallyLinearCupModel.from_dataset(dataset, search="numpy")
    bad = dataset.X[0].copy()
    bad[3] = np.nan
    bad_w = dataset.W[0].copy()
    bad_w[1] = np.inf
    with np.errstate(invalid="ignore"):  # the numpy path's arithmetic on NaN and inf
        for query in ("stiffness", "wrench"):
            np.testing.assert_array_equal(getattr(model, query)(bad), getattr(reference, query)(bad))
        try:
            expected = reference.displacement(bad_w)
        except np.linalg.LinAlgError:
            with pytest.raises(np.linalg.LinAlgError):
                model.displacement(bad_w)
        else:
            np.testing.assert_array_equal(model.displacement(bad_w), expected)
    x = dataset.X[1] + 1e-4  # and the model still answers finite queries as before
    np.testing.assert_allclose(model.stiffness(x), reference.stiffness(x), rtol=1e-9, atol=0)


def test_search_option_without_numba(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without numba the default falls back to the numpy path, and asking for the compiled one fails clearly."""
    dataset = synthetic_dataset(200, seed=17)
    monkeypatch.setattr(cup_kernels, "COMPILED", False)
    model = LocallyLinearCupModel.from_dataset(dataset)
    assert not model.compiled and model._fwd.tree_args is None
    with pytest.raises(ValueError, match="numba"):
        LocallyLinearCupModel.from_dataset(dataset, search="compiled")
    with pytest.raises(ValueError, match="search"):
        LocallyLinearCupModel.from_dataset(dataset, search="fast")
    reference = LocallyLinearCupModel.from_dataset(dataset, search="numpy")
    x, w = dataset.X[3] + 1e-4, dataset.W[4]
    np.testing.assert_array_equal(model.stiffness(x), reference.stiffness(x))
    np.testing.assert_array_equal(model.displacement(w), reference.displacement(w))
