"""Locally linear model of the suction cup (paper Sec. 4), fitted to calibration data.

The paper models the cup by a local stiffness, ``ΔW = K(X) ΔX`` (eq. 2), refitted
around the working point from the k nearest calibration samples (Sec. 4.2). This
module offers that model with four fitting methods, selected by ``method=``:

``"llr"`` (default)
    Local linear regression. The k + 1 nearest samples (repeated poses merged, their
    count kept as a weight) get triweight kernel weights ``(1 - d²/h²)³``, h the
    distance to the farthest of them.

    * Wrench: a weighted affine fit ``W ≈ c + B (X - x)`` about the query x, with a
      ridge ``ridge`` pulling the slope B towards the global affine slope; the
      prediction is the intercept c, the fit evaluated at the query.
    * Stiffness: the best *symmetric* K for weighted data, i.e. least squares
      ``ΔW ≈ K ΔX`` over symmetric K with a ridge ``stiffness_ridge`` towards the
      global symmetric fit: the Lyapunov equation ``K P + P K + 2λK = C + Cᵀ + 2λK_g``
      (P, C the weighted auto- and cross-covariances), solved in closed form in P's
      eigenbasis, then negative eigenvalues clipped. Symmetrising B instead would
      lose much of the slope's accuracy (the cup's displacement and wrench are not
      work-conjugate, so its true slope is asymmetric); the symmetric fit keeps K
      accurate along the directions the data move in. With ``stiffness_mode="refit"``
      this fit is done at the query; by default (``"blend"``) it is done once per
      sample at construction and ``stiffness(x)`` is the kernel-weighted mean of the
      neighbours' matrices: a convex combination, so still PSD, continuous in x,
      2.6 times cheaper per query and 0.01 NRMSE less accurate in eq. 2 steps
      (``docs/cup_model.md``).

    The ridges make both fits well posed where the neighbourhood does not span all six
    axes (half of the small neighbourhoods on the real data hold only translations):
    the missing directions inherit the global stiffness.
``"lstsq"``
    Unconstrained local least squares on the k nearest raw samples,
    ``W ≈ W̄ + B (X - X̄)`` (minimum-norm when singular): the paper's local problem
    without the PSD constraint. A reference: its slope is not symmetric, its stiffness
    is the nearest symmetric PSD matrix to it, which blows up where B is ill-determined.
``"paper"``
    The paper's symmetric-PSD solution of ``K (X_k - X̄_k) = W_k - W̄_k`` (Sec. 4.2):
    ``K = U_P Σ_P⁻¹ U_Q Σ_Q U_Qᵀ Σ_P⁻¹ U_Pᵀ``, the solution of ``K P K = ΔW ΔWᵀ``. It
    ignores the cross-covariance ΔX ΔWᵀ. Regularised by pseudo-samples, one standard
    deviation along each axis answered by the global stiffness (weight
    ``paper_prior``), so that P is never singular.
``"global"``
    One affine fit over all samples (and one affine compliance fit for the inverse).

Every method's ``stiffness`` is exactly symmetric and positive definite: symmetry and
the eigenvalue floor (``eig_floor``, default 1e-7, times the Frobenius norm) are imposed
in "hat" coordinates ``x̂ = x ∘ σ_w / m``, ``ŵ = w / σ_w`` (σ the metric's axis scales,
m the mean of σ_x σ_w). These keep ``ŵᵀx̂ = wᵀx / m``, so K̂ is symmetric (definite)
exactly when K is, and they make the axes commensurate. The floor keeps the SI
matrix, whose axes span about six decades, definite well beyond round-off.

The inverse query ``displacement(w)`` (paper: ``X' = K⁻¹(W' - W̄_k) + X̄_k`` with the
neighbours found in wrench space) is, for ``llr`` and ``lstsq``, the same affine fit
done in wrench space, a local compliance ``X ≈ d + C (W - w)``. On the real data this
beats a Newton solve on the forward model from the nearest wrench sample (option
``inverse="newton"``): the forward slopes of the stiff torsion and the noisy bending
are poorly determined, and inverting them amplifies the noise.

Metric. Neighbours are found by Euclidean distance after dividing each axis by a
scale: by default its standard deviation in the data set, floored at a tenth of the
largest of its block (translation/rotation, force/torque) so that a degenerate axis,
such as the real cup's twist (|rz| < 0.03 rad), cannot dominate; a block that never
varies (translation-only data) takes the characteristic lengths below. On the real
data this weighs 1 mm of lateral travel like 0.16–0.18 rad of bending, and 1 N of
lateral force like 18–20 N·mm of torque. The characteristic lengths (1 mm ≈ 0.05 rad,
1 N ≈ 0.02 N·m, ``x_scale``/``w_scale="characteristic"``) are worse on the real data:
the displacement ones forward (much worse when whole pz levels are held out), the
wrench ones inverse. Weighting torques half as much as their std, to keep their
9–16 N·mm session bias out of the wrench metric, leaves the inverse about where it is
(+0.005 NRMSE on random hold-outs, −0.006 on held-out levels) and a quarter makes it
clearly worse (+0.03): the bending shows only in the torques, and the std metric
already counts the bias as about one unit (``scripts/validate_model.py --sweep``).

Speed. A single ``llr`` query is one neighbour search and the kernel weights; then
``displacement``/``wrench`` take the weighted moments (per-sample moment rows precomputed
at construction) and solve a 7×7 system by Cholesky, and the default ``stiffness`` takes a
weighted mean of 6×6 matrices. By default (``search="auto"`` with numba installed) each
single query is one call into the compiled kernels of :mod:`agents.qp.cup_kernels`, which
search a KD tree of their own (a full scan seeded by the tree on small sets) and write
into scratch arrays. The ``"numpy"`` path (brute force ``|z|² - 2 z·q`` and
``argpartition`` on up to ``brute_max`` unique points, else ``cKDTree``, numpy moments and
LAPACK ``dposv``) runs without numba; it was the only path before the kernels, and the
tests compare the compiled answers with it to 1e-9. Batches always take the numpy path
with ``cKDTree``. All searches give the same neighbour set (a tie at the kernel's edge
carries zero weight). The last forward query's neighbourhood and results are cached on
the exact bytes of x, so ``wrench(x)``, ``stiffness(x)`` and ``jacobian(x)`` at one point
cost one search; any other x is a fresh query. Timings: ``docs/cup_model.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack
from scipy.spatial import cKDTree

from agents.qp import cup_kernels
from suction_gym.calibration.dataset import CalibrationDataset

#: Fitting methods; see the module docstring.
METHODS = ("llr", "lstsq", "paper", "global")
#: Single-query search and evaluation paths of llr; see the constructor.
SEARCHES = ("auto", "compiled", "numpy", "kdtree", "brute")
#: Default neighbourhood size per method (the reference figures use k = 30 for the
#: paper's formula and plain least squares; llr's kernel weights favour a larger k).
DEFAULT_K = {"llr": 60, "lstsq": 30, "paper": 30, "global": 0}
#: Characteristic lengths of the displacement axes (m, rad): 1 mm ≈ 0.05 rad.
CHARACTERISTIC_X = np.array([1e-3, 1e-3, 1e-3, 0.05, 0.05, 0.05])
#: Characteristic sizes of the wrench axes (N, N·m): 1 N ≈ 0.02 N·m.
CHARACTERISTIC_W = np.array([1.0, 1.0, 1.0, 0.02, 0.02, 0.02])

Array = NDArray[np.float64]
_BLOCKS = (slice(0, 3), slice(3, 6))
#: Kernel radius h² as a multiple of the farthest neighbour's squared distance: that
#: neighbour gets a weight of ~1e-18, so the weights never all vanish (equidistant
#: neighbours) and a tie at the edge still contributes nothing measurable.
_EDGE = 1.0 + 1e-6


def axis_scales(values: ArrayLike, floor: float = 0.1, fallback: ArrayLike | None = None) -> Array:
    """Per-axis standard deviation, floored at ``floor`` times the largest of its 3-axis block.

    A block that does not vary at all (translation-only data) takes ``fallback``'s values,
    or raises when there is none.
    """
    scales = np.asarray(values, dtype=np.float64).std(axis=0)
    for block in _BLOCKS:
        top = scales[block].max()
        if top <= 0.0:
            if fallback is None:
                raise ValueError("a whole block of axes (translation/rotation or force/torque) is constant")
            scales[block] = np.asarray(fallback, dtype=np.float64)[block]
            continue
        scales[block] = np.maximum(scales[block], floor * top)
    return scales


def _resolve_scale(option: str | ArrayLike, values: Array, characteristic: Array, name: str) -> Array:
    if isinstance(option, str):
        if option == "std":
            return axis_scales(values, fallback=characteristic)
        if option == "characteristic":
            return characteristic.copy()
        raise ValueError(f"{name} must be 'std', 'characteristic' or six positive numbers, got {option!r}")
    scale = np.asarray(option, dtype=np.float64)
    if scale.shape != (6,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0.0):
        raise ValueError(f"{name} must hold six positive finite numbers, got {option!r}")
    return scale


def _as_queries(values: ArrayLike, name: str) -> tuple[Array, bool]:
    array = np.asarray(values, dtype=np.float64)
    if array.shape == (6,):
        return array[None, :], True
    if array.ndim != 2 or array.shape[1] != 6:
        raise ValueError(f"{name} must have shape (6,) or (M, 6), got {array.shape}")
    return array, False


def _sym(matrix: Array) -> Array:
    return 0.5 * (matrix + np.swapaxes(matrix, -1, -2))


def _clip_batch(S: Array, eig_floor: float) -> Array:
    """Symmetric (M, 6, 6) matrices with eigenvalues clipped at ``eig_floor`` times their norm."""
    floor = eig_floor * np.sqrt(np.einsum("mij,mij->m", S, S)) + 1e-300
    values, vectors = np.linalg.eigh(S)
    out = np.einsum("mij,mj,mkj->mik", vectors, np.maximum(values, floor[:, None]), vectors)
    return _sym(out)


def _clip_single(S: Array, eig_floor: float, eye: Array) -> Array:
    """:func:`_clip_batch` for one matrix; skips the eigensolve when S is definite enough."""
    flat = S.ravel()
    floor = eig_floor * np.sqrt(flat @ flat) + 1e-300
    if lapack.dpotrf(S - floor * eye)[1] == 0:  # S - floor·I is positive definite
        return S
    values, vectors, _ = lapack.dsyev(S)
    out = (vectors * np.maximum(values, floor)) @ vectors.T
    return 0.5 * (out + out.T)


def _lyapunov_batch(P: Array, M: Array, ridge: float) -> Array:
    """Symmetric K solving ``K P + P K + 2 ridge K = M`` (P symmetric PSD, M symmetric), batched."""
    values, V = np.linalg.eigh(P)
    Vt = np.swapaxes(V, -1, -2)
    denominator = values[:, :, None] + values[:, None, :] + 2.0 * ridge
    denominator = np.maximum(denominator, 1e-12 * denominator.max(axis=(1, 2), keepdims=True) + 1e-300)
    return _sym(V @ ((Vt @ M @ V) / denominator) @ Vt)


class _Side:
    """One llr regression direction (inputs → outputs) in scaled coordinates, with its indexes.

    Repeated inputs are merged (outputs averaged, the count kept as a weight) so that
    the neighbour set, and thus the fit, does not depend on how ties are broken. The
    moments are taken about the origin of the scaled coordinates, not the query: the
    fit is the same, and in these units (|z| of a few, neighbourhoods of ~0.2) the
    loss of conditioning is about two digits.
    """

    def __init__(self, inputs: Array, outputs: Array, s_in: Array, s_out: Array, brute_max: int,
                 ridge: float, prior_slope: Array, compiled: bool) -> None:
        self.inv_s_in = 1.0 / s_in
        unique, inverse, counts = np.unique(inputs, axis=0, return_inverse=True, return_counts=True)
        mean_out = np.zeros((unique.shape[0], outputs.shape[1]))
        np.add.at(mean_out, inverse.ravel(), outputs)
        mean_out /= counts[:, None]
        z = unique / s_in
        self.n_unique = z.shape[0]
        self.z = z
        self.counts = counts.astype(np.float64)
        self.tree = cKDTree(z)
        self.zt2 = np.ascontiguousarray(2.0 * z.T)
        self.sq_norms = np.einsum("ij,ij->i", z, z)
        self.use_brute_single = self.n_unique <= brute_max
        # per-sample moment rows: count · φ [φ, y]ᵀ flattened (91), φ = [1, z], so that the
        # weighted moments of a neighbourhood are one product, weights @ rows
        phi = np.hstack([np.ones((z.shape[0], 1)), z])
        right = np.hstack([phi, mean_out])  # outputs in SI: the fit is per output column
        self.moment_rows = np.ascontiguousarray(
            (self.counts[:, None, None] * phi[:, :, None] * right[:, None, :]).reshape(-1, 91)
        )
        # ridge towards the prior slope (scaled, outputs × inputs), added to [Φᵀ w Φ | Φᵀ w Y];
        # with the outputs in SI the prior is too, which leaves each column's solution as in
        # scaled units times that output's scale
        reg = np.zeros((7, 13))
        reg[1:, 1:7] = ridge * np.eye(6)
        reg[1:, 7:] = ridge * (s_out[:, None] * prior_slope).T
        self.reg = reg
        # the compiled path's KD tree, flattened into the kernels' leading arguments
        self.tree_args: tuple[Array, ...] | None = None
        if compiled:
            self.tree_args = cup_kernels.KDTree(z).args


class LocallyLinearCupModel:
    """Contact wrench, local stiffness and inverse of a suction cup from calibration data.

    Args:
        X: (N, 6) displacements of the cup's rigid end in the contact frame (m, rad).
        W: (N, 6) contact wrenches (N, N·m).
        method: ``"llr"`` (default), ``"lstsq"``, ``"paper"`` or ``"global"``.
        k: neighbourhood size; ``None`` takes :data:`DEFAULT_K` for the method.
        ridge: pull of llr's local affine slopes (wrench and compliance fits) towards
            the global ones, in scaled units; 0 disables it.
        stiffness_ridge: pull of llr's symmetric stiffness fit towards the global one.
        stiffness_mode: llr's stiffness: ``"blend"`` (default: kernel mean of symmetric fits
            precomputed at the samples), ``"refit"`` (the symmetric fit at the query) or
            ``"project"`` (nearest symmetric PSD matrix to the raw slope; for comparison).
        paper_prior: weight of the global-stiffness pseudo-samples of the paper method.
        x_scale, w_scale: neighbour metric: ``"std"`` (default), ``"characteristic"`` or
            six positive numbers (m, rad / N, N·m).
        inverse: ``"compliance"`` (default: a local fit in wrench space) or ``"newton"``
            (damped Gauss–Newton on the forward model from the nearest wrench sample).
        newton_steps, newton_damping: iterations and damping (scaled units) of ``"newton"``.
        eig_floor: relative eigenvalue floor of the returned stiffness.
        search: llr's single queries: ``"auto"`` (default: ``"compiled"`` when numba is
            installed, else ``"numpy"``), ``"compiled"`` (one call into the numba kernels of
            :mod:`agents.qp.cup_kernels` per query, on their KD tree), ``"numpy"`` (the numpy
            path: brute force on up to ``brute_max`` unique points, else ``cKDTree``),
            ``"kdtree"`` or ``"brute"`` (the numpy path with that search). Batches always use
            the numpy path with ``cKDTree``.
        brute_max: largest data set searched by brute force on the numpy path.
    """

    def __init__(
        self,
        X: ArrayLike,
        W: ArrayLike,
        *,
        method: str = "llr",
        k: int | None = None,
        ridge: float = 0.03,
        stiffness_ridge: float = 0.003,
        stiffness_mode: str = "blend",
        paper_prior: float = 0.05,
        x_scale: str | ArrayLike = "std",
        w_scale: str | ArrayLike = "std",
        inverse: str = "compliance",
        newton_steps: int = 2,
        newton_damping: float = 1.0,
        eig_floor: float = 1e-7,
        search: str = "auto",
        brute_max: int = 10000,
    ) -> None:
        X = np.array(X, dtype=np.float64)
        W = np.array(W, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 6 or W.shape != X.shape:
            raise ValueError(f"X and W must both have shape (N, 6), got {X.shape} and {W.shape}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(W))):
            raise ValueError("X and W must be finite")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if inverse not in ("compliance", "newton"):
            raise ValueError(f"inverse must be 'compliance' or 'newton', got {inverse!r}")
        if stiffness_mode not in ("blend", "refit", "project"):
            raise ValueError(f"stiffness_mode must be 'blend', 'refit' or 'project', got {stiffness_mode!r}")
        if search not in SEARCHES:
            raise ValueError(f"search must be one of {SEARCHES}, got {search!r}")
        if search == "compiled" and not cup_kernels.COMPILED:
            raise ValueError("search='compiled' needs numba, which is not installed (pip install numba)")
        if min(ridge, stiffness_ridge, paper_prior, eig_floor) < 0.0:
            raise ValueError("ridge, stiffness_ridge, paper_prior and eig_floor must be non-negative")
        self.method = method
        self.k = DEFAULT_K[method] if k is None else int(k)
        if method != "global" and not 2 <= self.k <= X.shape[0] - 1:
            raise ValueError(f"k must lie in [2, N - 1] = [2, {X.shape[0] - 1}], got {self.k}")
        self.options: dict[str, Any] = {
            "method": method, "k": self.k, "ridge": ridge, "stiffness_ridge": stiffness_ridge,
            "stiffness_mode": stiffness_mode,
            "paper_prior": paper_prior, "x_scale": x_scale, "w_scale": w_scale, "inverse": inverse,
            "newton_steps": newton_steps, "newton_damping": newton_damping, "eig_floor": eig_floor,
            "search": search, "brute_max": brute_max,
        }
        self.ridge, self.stiffness_ridge, self.paper_prior = float(ridge), float(stiffness_ridge), float(paper_prior)
        self.inverse, self.eig_floor, self.stiffness_mode = inverse, float(eig_floor), stiffness_mode
        self.newton_steps, self.newton_damping = int(newton_steps), float(newton_damping)
        self.n_samples = X.shape[0]
        #: the largest push in the data (the wrench's F_z, N): beyond it the model extrapolates
        self.max_push = float(np.max(W[:, 2]))
        self.x_scale = _resolve_scale(x_scale, X, CHARACTERISTIC_X, "x_scale")
        self.w_scale = _resolve_scale(w_scale, W, CHARACTERISTIC_W, "w_scale")
        sx, sw = self.x_scale, self.w_scale
        self._eye6 = np.eye(6)

        # Hat coordinates: ŵ = w / sw (= scaled w̃), x̂ = x̃ ∘ g with x̃ = x / sx, g = sx sw / m.
        energy = sx * sw
        self._g = energy / energy.mean()
        self._gg = np.outer(self._g, self._g)
        self._si_from_hat = np.outer(sw, sw) / energy.mean()  # K = K̂ ∘ this
        self._half_si_from_hat = 0.5 * self._si_from_hat
        self._hat_c = self._g[:, None] / sw[None, :]  # C (scaled x × SI w) → hat
        self._hat12 = np.hstack([self._gg, self._hat_c])  # [P | C] → hat units
        self._to_si_slope = sw[:, None] / sx[None, :]  # dW/dX = B̃ ∘ this
        self._inv_sx = 1.0 / sx

        # Global fits in scaled coordinates: W̃ ≈ a + G X̃ and X̃ ≈ b + H W̃; global symmetric K̂_g.
        self._xs, self._ws = X / sx, W / sw
        self._global_fwd = self._affine_fit(self._xs, self._ws)
        self._global_inv = self._affine_fit(self._ws, self._xs)
        xc, wc = self._xs - self._xs.mean(axis=0), self._ws - self._ws.mean(axis=0)
        P_g = (xc * self._g).T @ (xc * self._g) / X.shape[0]
        C_g = (xc * self._g).T @ wc / X.shape[0]
        self._global_k_hat = _clip_batch(_lyapunov_batch(P_g[None], (C_g + C_g.T)[None], 0.0), self.eig_floor)[0]
        self._stiff_prior = 2.0 * self.stiffness_ridge * self._global_k_hat

        if method in ("lstsq", "paper") or inverse == "newton":
            self._x_tree = cKDTree(self._xs)
            self._w_tree = cKDTree(self._ws)
        compiled = method == "llr" and (search == "compiled" or (search == "auto" and cup_kernels.COMPILED))
        self.compiled = compiled
        if method == "llr":
            brute = {"kdtree": -1, "brute": np.iinfo(np.int64).max}.get(search, brute_max)
            self._fwd = _Side(X, W, sx, sw, brute, self.ridge, self._global_fwd[1], compiled)
            self._inv = _Side(W, X, sw, sx, brute, self.ridge, self._global_inv[1], compiled)
            if self.k + 1 > min(self._fwd.n_unique, self._inv.n_unique):
                raise ValueError(f"k = {self.k} needs more than {self.k} distinct samples")
        self._k_field: Array | None = None
        if method == "llr" and stiffness_mode == "blend":
            # refitted stiffness at every distinct sample, averaged at query time with the kernel weights
            field = self._stiffness_batch(self._fwd.z * self.x_scale)
            self._k_field = np.ascontiguousarray(field.reshape(-1, 36))
        # the compiled kernels' arguments after the query (None on the numpy path), ending in scratch
        # arrays the kernels write the neighbourhood into (the forward ones back the last-query cache)
        self._forward_args: tuple[Any, ...] | None = None
        self._stiffness_args: tuple[Any, ...] | None = None
        self._inverse_args: tuple[Any, ...] | None = None
        self._forward_scratch: tuple[Array, Array, NDArray[np.intp]] | None = None
        if compiled:
            fwd, inv, k1 = self._fwd, self._inv, self.k + 1
            self._forward_scratch = (np.empty(6), np.empty(k1), np.empty(k1, dtype=np.int64))
            head = (fwd.inv_s_in, k1, _EDGE, *fwd.tree_args)
            self._forward_args = (*head, *self._forward_scratch)
            if self._k_field is not None:
                self._stiffness_args = (*head, fwd.counts, self._k_field, *self._forward_scratch)
            if inverse == "compliance":
                self._inverse_args = (inv.inv_s_in, k1, _EDGE, *inv.tree_args, inv.moment_rows, inv.reg,
                                      np.empty(6), np.empty(k1), np.empty(k1, dtype=np.int64), np.empty((7, 13)),
                                      np.empty((7, 6)))
        self._cache_key: bytes | None = None
        self._cache: list[Any] = []

    @property
    def distinct_samples(self) -> tuple[int, int]:
        """Distinct (displacements, wrenches) the ``llr`` neighbour searches run over."""
        if self.method != "llr":
            raise AttributeError(f"distinct_samples is defined for method 'llr', not {self.method!r}")
        return self._fwd.n_unique, self._inv.n_unique

    def query_arguments(self) -> tuple[tuple[Any, ...], tuple[Any, ...]] | None:
        """The compiled ``stiffness`` and ``displacement`` queries' arguments after the query (the blended
        stiffness of :func:`agents.qp.cup_kernels.stiffness_query`, the affine fit of
        :func:`agents.qp.cup_kernels.affine_query`, their scratch arrays last), or None where the model does not
        answer both by those kernels. For a caller that runs the queries inside its own kernel."""
        if self._stiffness_args is None or self._inverse_args is None:
            return None
        return self._stiffness_args, self._inverse_args

    @classmethod
    def from_dataset(cls, dataset: CalibrationDataset, **options: Any) -> LocallyLinearCupModel:
        """Build the model from a :class:`CalibrationDataset`; ``options`` as for the constructor."""
        return cls(dataset.X, dataset.W, **options)

    # ------------------------------------------------------------------ public queries
    def wrench(self, x: ArrayLike) -> Array:
        """Predicted contact wrench (N, N·m) at displacement x: (6,) → (6,), (M, 6) → (M, 6)."""
        if self.method == "llr":
            array = np.ascontiguousarray(x, dtype=np.float64)
            if array.shape == (6,):
                return self._llr_affine_cached(array)[0]
        queries, single = _as_queries(x, "x")
        out = self._forward_batch(queries)[0] * self.w_scale
        return out[0] if single else out

    def jacobian(self, x: ArrayLike) -> Array:
        """The fitted local slope dW/dX (SI) at x, not symmetrised: (6, 6) or (M, 6, 6)."""
        if self.method == "llr":
            array = np.ascontiguousarray(x, dtype=np.float64)
            if array.shape == (6,):
                return self._llr_affine_cached(array)[1][1:].T * self._inv_sx
        queries, single = _as_queries(x, "x")
        out = self._forward_batch(queries)[1] * self._to_si_slope
        return out[0] if single else out

    def stiffness(self, x: ArrayLike) -> Array:
        """Local stiffness K(x) of eq. 2, symmetric positive definite: (6, 6) or (M, 6, 6)."""
        if self.method == "llr" and self.stiffness_mode != "project":
            array = np.ascontiguousarray(x, dtype=np.float64)
            if array.shape == (6,):
                return self._llr_stiffness_cached(array)
        queries, single = _as_queries(x, "x")
        out = self._stiffness_batch(queries)
        return out[0] if single else out

    def displacement(self, w: ArrayLike) -> Array:
        """Displacement (m, rad) that produces the measured wrench w: (6,) → (6,), (M, 6) → (M, 6)."""
        if self._inverse_args is not None:
            array = np.ascontiguousarray(w, dtype=np.float64)
            if array.shape == (6,):
                prediction = np.empty(6)
                if cup_kernels.affine_query(array, *self._inverse_args, prediction):
                    return prediction
                # not finite, or not positive definite (no ridge, degenerate neighbourhood): the numpy path
        if self.method == "llr" and self.inverse == "compliance":
            array = np.asarray(w, dtype=np.float64)
            if array.shape == (6,):
                side = self._inv
                q = array * side.inv_s_in
                weights, idx = self._neighbourhood_single(side, q)
                moments = weights @ side.moment_rows.take(idx, axis=0)
                return self._solve_affine(side, moments, q)[0]
        queries, single = _as_queries(w, "w")
        out = self._inverse_batch(queries)
        return out[0] if single else out

    # ------------------------------------------------------------------ shared helpers
    @staticmethod
    def _affine_fit(inputs: Array, outputs: Array) -> tuple[Array, Array]:
        """Least-squares ``outputs ≈ a + G inputs``; returns (a, G) with G outputs × inputs."""
        design = np.hstack([np.ones((inputs.shape[0], 1)), inputs])
        beta = np.linalg.lstsq(design, outputs, rcond=None)[0]
        return beta[0], beta[1:].T

    def _hat_to_si(self, k_hat: Array) -> Array:
        return k_hat * self._si_from_hat

    def _forward_batch(self, X: Array) -> tuple[Array, Array]:
        """Scaled (wrench, slope outputs × inputs) at the queries X (SI), for the configured method."""
        q = X / self.x_scale
        if self.method == "llr":  # the llr fits give SI outputs
            prediction, slope = self._solve_affine_batch(self._fwd, self._llr_moments_batch(self._fwd, q), q)
            return prediction / self.w_scale, slope / self.w_scale[:, None]
        if self.method == "lstsq":
            return self._lstsq_batch(self._x_tree.query(q, self.k)[1], q, self._xs, self._ws)
        if self.method == "paper":
            k_hat, mean_x, mean_w = self._paper_batch(self._x_tree.query(q, self.k)[1])
            slope = k_hat * self._g[None, None, :]  # w̃ = K̂ x̂ = K̂ (x̃ ∘ g)
            # eq. 2 about the neighbours' mean: W = W̄_k + K (X - X̄_k)
            return mean_w + np.einsum("mij,mj->mi", slope, q - mean_x), slope
        a, G = self._global_fwd
        return a + q @ G.T, np.broadcast_to(G, (q.shape[0], 6, 6)).copy()

    def _stiffness_batch(self, X: Array) -> Array:
        """Symmetric PSD stiffness (SI) at the queries X, for the configured method."""
        q = X / self.x_scale
        if self.method == "llr" and self._k_field is not None:
            weights, idx = self._neighbourhood_batch(self._fwd, q)
            weights = weights * self._fwd.counts[idx]
            field = np.einsum("mk,mkj->mj", weights, self._k_field[idx]) / weights.sum(axis=1, keepdims=True)
            return field.reshape(-1, 6, 6)
        if self.method == "llr" and self.stiffness_mode == "project":
            slope = self._forward_batch(X)[1]
            k_hat = _sym(slope / self._g[None, None, :])  # nearest symmetric matrix to the raw slope
        elif self.method == "llr":
            k_hat = self._sym_stiffness_batch(self._llr_moments_batch(self._fwd, q))
        elif self.method == "lstsq":
            slope = self._lstsq_batch(self._x_tree.query(q, self.k)[1], q, self._xs, self._ws)[1]
            k_hat = _sym(slope / self._g[None, None, :])  # nearest symmetric matrix to the raw slope
        elif self.method == "paper":
            k_hat = self._paper_batch(self._x_tree.query(q, self.k)[1])[0]
        else:
            k_hat = np.broadcast_to(self._global_k_hat, (q.shape[0], 6, 6))
        return self._hat_to_si(_clip_batch(k_hat, self.eig_floor))

    def _inverse_batch(self, W: Array) -> Array:
        """Displacements (SI) for wrenches W (SI), for the configured method."""
        if self.inverse == "newton":
            return self._newton_batch(W)
        q = W / self.w_scale
        if self.method == "llr":
            return self._solve_affine_batch(self._inv, self._llr_moments_batch(self._inv, q), q)[0]
        if self.method == "lstsq":
            idx = self._w_tree.query(q, self.k)[1]
            return self._lstsq_batch(idx, q, self._ws, self._xs)[0] * self.x_scale
        if self.method == "paper":
            # neighbours in wrench space (Sec. 4.2), K from the formula, X' = K⁻¹(W' - W̄_k) + X̄_k
            k_hat, mean_x, mean_w = self._paper_batch(self._w_tree.query(q, self.k)[1])
            dx_hat = np.linalg.solve(k_hat, (q - mean_w)[..., None])[..., 0]
            return (mean_x + dx_hat / self._g) * self.x_scale
        b, H = self._global_inv
        return (b + q @ H.T) * self.x_scale

    # ------------------------------------------------------------------ llr
    def _neighbourhood_single(self, side: _Side, q: Array) -> tuple[Array, NDArray[np.intp]]:
        """Kernel weights (triweight, without multiplicity) and indices of the k + 1 neighbours of q."""
        if side.use_brute_single:
            partial = side.sq_norms - q @ side.zt2  # |z - q|² - |q|²
            idx = np.argpartition(partial, self.k)[: self.k + 1]
            qq = q @ q
            h2 = (partial[idx[self.k]] + qq) * _EDGE  # argpartition puts the (k+1)-th nearest at k
            u = (h2 - qq - partial.take(idx)) * (1.0 / h2)  # 1 - |z - q|² / h²
        else:
            dist, idx = side.tree.query(q, self.k + 1)
            d2 = dist * dist
            u = 1.0 - d2 * (1.0 / (d2[-1] * _EDGE))
        return u * u * u, idx

    def _neighbourhood_batch(self, side: _Side, q: Array) -> tuple[Array, NDArray[np.intp]]:
        """:meth:`_neighbourhood_single` for scaled queries q (M, 6)."""
        dist, idx = side.tree.query(q, self.k + 1)
        d2 = dist * dist
        u = 1.0 - d2 / (d2[:, -1:] * _EDGE)
        return u * u * u, idx

    def _llr_moments_batch(self, side: _Side, q: Array, chunk: int = 512) -> Array:
        """Weighted moments [Φᵀ w Φ | Φᵀ w Y] (M, 7, 13) of scaled queries q, Φ = [1, z]."""
        weights, idx = self._neighbourhood_batch(side, q)
        out = np.empty((q.shape[0], 91))
        for start in range(0, q.shape[0], chunk):
            part = slice(start, start + chunk)
            out[part] = np.einsum("mk,mkj->mj", weights[part], side.moment_rows[idx[part]])
        return out.reshape(-1, 7, 13)

    @staticmethod
    def _solve_affine(side: _Side, moments: Array, q: Array) -> tuple[Array, Array]:
        """Ridge-regularised weighted affine fit: (SI prediction at q, beta (7, 6), row 0 at z = 0)."""
        system = moments.reshape(7, 13) + side.reg
        _, beta, info = lapack.dposv(system[:, :7], system[:, 7:])
        if info != 0:  # singular without a ridge: minimum-norm solution
            beta = np.linalg.lstsq(system[:, :7], system[:, 7:], rcond=None)[0]
        return beta[0] + q @ beta[1:], beta

    @staticmethod
    def _solve_affine_batch(side: _Side, moments: Array, q: Array) -> tuple[Array, Array]:
        """:meth:`_solve_affine` for (M, 7, 13) moments: (predictions (M, 6), slopes (M, 6, 6))."""
        system = moments + side.reg
        try:
            beta = np.linalg.solve(system[:, :, :7], system[:, :, 7:])
        except np.linalg.LinAlgError:
            beta = np.linalg.pinv(system[:, :, :7]) @ system[:, :, 7:]
        prediction = beta[:, 0, :] + np.einsum("mi,mij->mj", q, beta[:, 1:, :])
        return prediction, np.swapaxes(beta[:, 1:, :], 1, 2)

    def _centred_hat_moments(self, moments: Array) -> tuple[Array, Array]:
        """Weighted covariances P = Σ w Δx̂ Δx̂ᵀ and M = C + Cᵀ (C = Σ w Δx̂ Δŵᵀ) from moments."""
        total = moments[..., 0:1, 0:1]
        s_z = moments[..., 0:1, 1:7]
        s_y = moments[..., 0:1, 7:]
        P = (moments[..., 1:, 1:7] - np.swapaxes(s_z, -1, -2) * s_z / total) * self._gg
        C = (moments[..., 1:, 7:] - np.swapaxes(s_z, -1, -2) * s_y / total) * self._hat_c
        return P, C + np.swapaxes(C, -1, -2)

    def _sym_stiffness_batch(self, moments: Array) -> Array:
        """Symmetric least-squares K̂ (hat units), not yet clipped, for moments (M, 7, 13).

        Minimises Σ w |Δŵ - K Δx̂|² + ridge |K - K̂_g|² over symmetric K: the Lyapunov
        equation K P + P K + 2 ridge K = C + Cᵀ + 2 ridge K̂_g.
        """
        P, M = self._centred_hat_moments(moments)
        return _lyapunov_batch(P, M + self._stiff_prior, self.stiffness_ridge)

    def _llr_forward_cached(self, x: Array, key: bytes | None = None) -> list[Any]:
        """Forward neighbourhood of one x: [q, weights, indices, moments, (wrench, beta), K] (lazy).

        ``key`` is ``x.tobytes()`` when the caller has it already.
        """
        key = x.tobytes() if key is None else key
        if key != self._cache_key:
            if self._forward_args is not None and cup_kernels.neighbourhood(x, *self._forward_args):
                self._cache = [*self._forward_scratch, None, None, None]
            else:  # the numpy path, also where the kernels refuse a non-finite x
                q = x * self._fwd.inv_s_in
                self._cache = [q, *self._neighbourhood_single(self._fwd, q), None, None, None]
            self._cache_key = key
        return self._cache

    def _llr_affine_cached(self, x: Array) -> tuple[Array, Array]:
        """(scaled wrench, beta (7, 6)) of the affine fit at one x."""
        cache = self._llr_forward_cached(x)
        if cache[4] is None and self._forward_args is not None:
            side = self._fwd
            moments, prediction, beta = np.empty((7, 13)), np.empty(6), np.empty((7, 6))
            if cup_kernels.affine_fit(cache[1], cache[2], side.moment_rows, side.reg, cache[0], moments, prediction,
                                      beta):  # else the numpy path below takes the minimum-norm solution
                cache[3], cache[4] = moments, (prediction, beta)
        if cache[4] is None:
            side = self._fwd
            if cache[3] is None:
                cache[3] = (cache[1] @ side.moment_rows.take(cache[2], axis=0)).reshape(7, 13)
            cache[4] = self._solve_affine(side, cache[3], cache[0])
        return cache[4]

    def _llr_stiffness_cached(self, x: Array) -> Array:
        """Symmetric PSD stiffness (SI) at one x (see :meth:`_sym_stiffness_batch`)."""
        key = x.tobytes()
        if self._stiffness_args is not None and key != self._cache_key:  # one compiled call: search and blend
            stiffness = np.empty((6, 6))
            if cup_kernels.stiffness_query(x, *self._stiffness_args, stiffness):
                self._cache = [*self._forward_scratch, None, None, stiffness]
                self._cache_key = key
                return stiffness
        cache = self._llr_forward_cached(x, key)
        if cache[5] is not None:
            return cache[5]
        side = self._fwd
        if self._stiffness_args is not None:  # blend at a cached neighbourhood
            cache[5] = np.empty((6, 6))
            cup_kernels.blend(cache[1], cache[2], side.counts, self._k_field, cache[5])
            return cache[5]
        if self._k_field is not None:  # blend: kernel average of the precomputed sample stiffnesses
            weights = cache[1] * side.counts.take(cache[2])
            cache[5] = ((weights @ self._k_field.take(cache[2], axis=0)) * (1.0 / weights.sum())).reshape(6, 6)
            return cache[5]
        if cache[3] is None:
            cache[3] = (cache[1] @ side.moment_rows.take(cache[2], axis=0)).reshape(7, 13)
        moments = cache[3]
        # weighted covariances in hat units: P = Σ w Δx̂ Δx̂ᵀ, C = Σ w Δx̂ Δŵᵀ
        row = moments[0]
        cov = (moments[1:, 1:] - (row[1:7, None] * (1.0 / row[0])) * row[1:]) * self._hat12
        C = cov[:, 6:]
        M = C + C.T + self._stiff_prior
        values, V, _ = lapack.dsyev(cov[:, :6])
        shifted = values + self.stiffness_ridge
        denominator = shifted[:, None] + shifted  # λ_i + λ_j + 2 ridge
        if self.stiffness_ridge <= 0.0:
            denominator = np.maximum(denominator, 1e-12 * denominator.max() + 1e-300)
        # Lyapunov K P + P K + 2λK = M in P's eigenbasis: K'_ij = M'_ij / (λ_i + λ_j + 2λ)
        k_hat = V @ ((V.T @ M @ V) / denominator) @ V.T
        k_hat = _clip_single(k_hat, self.eig_floor, self._eye6)
        cache[5] = (k_hat + k_hat.T) * self._half_si_from_hat
        return cache[5]

    # ------------------------------------------------------------------ lstsq
    @staticmethod
    def _lstsq_batch(idx: NDArray[np.intp], q: Array, inputs: Array, outputs: Array) -> tuple[Array, Array]:
        """Unweighted local least squares ``Y ≈ Ȳ + B (Z − Z̄)`` on the neighbours idx (scaled)."""
        zin, yout = inputs[idx], outputs[idx]
        mean_in, mean_out = zin.mean(axis=1), yout.mean(axis=1)
        coef = np.linalg.pinv(zin - mean_in[:, None]) @ (yout - mean_out[:, None])  # minimum norm
        slope = np.swapaxes(coef, 1, 2)
        return mean_out + np.einsum("mij,mj->mi", slope, q - mean_in), slope

    # ------------------------------------------------------------------ paper
    def _paper_batch(self, idx: NDArray[np.intp]) -> tuple[Array, Array, Array]:
        """The paper's symmetric-PSD stiffness from the raw neighbours idx (Sec. 4.2), in hat units.

        Hat coordinates keep ŵᵀx̂ ∝ wᵀx, so K̂ solves the same K P K = ΔW ΔWᵀ as in SI.
        Returns (K̂, mean of X / sx, mean of W / sw) over the neighbours.
        """
        xin, wout = self._xs[idx], self._ws[idx]
        mean_x, mean_w = xin.mean(axis=1), wout.mean(axis=1)
        dx = (xin - mean_x[:, None]) * self._g  # x̂ = x̃ ∘ g
        dw = wout - mean_w[:, None]  # ŵ = w̃
        prior = self.paper_prior * self.k * np.diag(self._g**2)  # one std along each axis, in x̂
        k_g = self._global_k_hat
        P = np.einsum("mki,mkj->mij", dx, dx) + prior  # P = ΔX ΔXᵀ (+ pseudo-samples)
        R = np.einsum("mki,mkj->mij", dw, dw) + k_g @ prior @ k_g  # ΔW ΔWᵀ (+ their K_g answers)
        ev_p, U_P = np.linalg.eigh(P)  # U_P Σ_P² U_Pᵀ = P
        sigma_p = np.sqrt(np.maximum(ev_p, 0.0))
        sigma_p = np.maximum(sigma_p, 1e-12 * sigma_p.max(axis=1, keepdims=True) + 1e-300)
        # Q = Σ_P U_Pᵀ ΔW ΔWᵀ U_P Σ_P
        Q = sigma_p[:, :, None] * (np.swapaxes(U_P, 1, 2) @ R @ U_P) * sigma_p[:, None, :]
        ev_q, U_Q = np.linalg.eigh(_sym(Q))  # U_Q Σ_Q² U_Qᵀ = Q
        sigma_q = np.sqrt(np.maximum(ev_q, 0.0))
        # K = U_P Σ_P⁻¹ U_Q Σ_Q U_Qᵀ Σ_P⁻¹ U_Pᵀ
        middle = np.einsum("mij,mj,mkj->mik", U_Q, sigma_q, U_Q)
        left = U_P / sigma_p[:, None, :]
        return _sym(left @ middle @ np.swapaxes(left, 1, 2)), mean_x, mean_w

    # ------------------------------------------------------------------ newton inverse
    def _newton_batch(self, W: Array) -> Array:
        """Damped Gauss–Newton on the forward model from the nearest wrench sample's displacement."""
        q = W / self.w_scale
        x = self._xs[self._w_tree.query(q, 1)[1]] * self.x_scale
        damping = self.newton_damping * self._eye6
        for _ in range(self.newton_steps):
            predicted, slope = self._forward_batch(x)  # scaled: W / sw and dW̃/dX̃
            residual = q - predicted
            normal = np.einsum("mji,mjk->mik", slope, slope) + damping
            step = np.linalg.solve(normal, np.einsum("mji,mj->mi", slope, residual)[..., None])[..., 0]
            x = x + step * self.x_scale
        return x
