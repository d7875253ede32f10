"""Fit the simulated cup's force–deformation law (fixed-tendon springs) to the real data.

For every real sample the displacement X gives joint positions ``q`` and the measured
wrench ``W`` (cup on object, contact frame). The law is

    qfrc_passive(q) = sum_j k_j (f_j(q) - f_j(0)) - K q - k_t az e_az,

``f_j(q) = -c_j phi_j(c_j · q)`` a dead-band spring from a fixed basis (bottoming-out of
the cup along z and at rim points, see ``_basis``), ``K`` a symmetric PSD linear part
and ``k_t`` the torsion spring. Subtracting ``f_j(0)`` makes ``q = 0`` (the data's
neutral, pz = -8.9 mm) the rest point; the constant it removes is carried by the
rest lengths of the linear tendons. The stiffnesses enter linearly, so the fit is a
convex least squares (``k_j >= 0``, ``K`` PSD) in wrench space,
``W_law = J(q)^-T qfrc_passive(q)``, each axis scaled by its standard deviation,
with a small ridge; a pruning loop keeps at most ``budget`` dead-band tendons.

:func:`fit_cup_law` scores the procedure on a hold-out (train 80 %, test 20 %, fixed
seed) beside one global affine fit, refits on all data and returns the law with its
record; the command line (``python scripts/fit_cup_law.py``,
:mod:`suction_gym.cli.fit_cup_law`) prints the tables and writes the law's JSON.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from suction_gym.mechanics.cup_kinematics import (
    CUP_NEUTRAL_LENGTH,
    displacement_to_joints,
    joint_forces_from_wrench,
    joint_jacobian,
)
from suction_gym.sim.cup_law import (
    JOINT_ORDER,
    CupLaw,
    CupTendon,
    holdout_split,
    nrmse,
)

AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
UNITS = ("N", "N", "N", "N·mm", "N·mm", "N·mm")
UNIT_SCALE = np.array([1.0, 1.0, 1.0, 1e3, 1e3, 1e3])  # N·m -> N·mm for the table
MM = 1e-3
#: A spring length no tendon reaches: a one-sided dead band.
UNBOUNDED = 1.0e3
#: Scale of each joint coordinate (m, rad) for the PSD linear part's conditioning.
JOINT_SCALE = np.array([2 * MM, 2 * MM, 4 * MM, 0.1, 0.1, 0.02])
#: Smallest linear stiffness along each joint (N/m, N·m/rad): keeps the linear part
#: well conditioned, so the rest-length offsets that put the rest point at q = 0 stay small.
LINEAR_FLOOR = np.array([5.0, 5.0, 5.0, 1e-3, 1e-3, 1e-3])
#: Most stiffness along one joint with every spring engaged (N/m, N·m/rad): keeps a
#: 2 ms step with a ~0.1 kg block stable.
STIFFNESS_CAP = np.array([2e4, 2e4, 2e4, 2.0, 2.0, 2.0])
#: Rim directions: unit vectors in the lip plane (x, y, -x, -y).
RIM_DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


@dataclass(frozen=True)
class Term:
    """A candidate dead-band spring: length ``coef · q``, band ``[lo, hi]``."""

    coef: NDArray[np.float64]
    lo: float
    hi: float
    kind: str


@dataclass(frozen=True)
class Fit:
    """Result of one fit: chosen terms and stiffnesses, PSD linear part, torsion."""

    terms: list[Term]
    stiffness: NDArray[np.float64]
    linear: NDArray[np.float64]  # K, physical units (6 x 6)
    torsion: float


def _basis() -> list[Term]:
    """Candidate dead-band springs.

    - z bottoming-out: ``sz`` stiffens below a threshold (compression side) and, far
      out, above one (the bellows fully stretched);
    - rim points: ``sz + alpha (u · s_xy) + r (u x e_z) · (ax, ay)`` for a rim direction
      ``u`` is the lip's normal motion at radius r plus a lateral share alpha; such a
      spring engages when that side of the lip is compressed (or stretched) past a
      threshold, so bending, lateral and z stiffness all grow in compression and
      shear couples to bending, as the data show.
    """
    terms: list[Term] = []
    e = np.eye(6)
    for a in (-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0):
        terms.append(Term(e[2], a * MM, UNBOUNDED, f"z-compression<{a:+.1f}mm"))
    for a in (6.0, 9.0, 11.0):
        terms.append(Term(e[2], -UNBOUNDED, a * MM, f"z-extension>{a:+.1f}mm"))

    def rim(alpha: float, radius: float, ux: float, uy: float) -> NDArray[np.float64]:
        # rim point at radius*(ux, uy): its normal motion under (ax, ay) is radius*(uy ax - ux ay)
        return e[2] + alpha * (ux * e[0] + uy * e[1]) + radius * (uy * e[3] - ux * e[4])

    for alpha, radius in ((1.0, 0.0), (0.0, 12 * MM), (1.0, 12 * MM), (0.5, 12 * MM), (1.0, 6 * MM)):
        for a in (-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0):
            for ux, uy in RIM_DIRECTIONS:
                kind = f"rim-compression(a={alpha},r={radius / MM:.0f}mm,u=({ux:+.0f},{uy:+.0f}))<{a:+.1f}mm"
                terms.append(Term(rim(alpha, radius, ux, uy), a * MM, UNBOUNDED, kind))
    for alpha, radius in ((1.0, 12 * MM), (0.0, 12 * MM), (1.0, 0.0)):
        for a in (2.0, 4.0, 6.0, 8.0, 10.0):
            for ux, uy in RIM_DIRECTIONS:
                kind = f"rim-extension(a={alpha},r={radius / MM:.0f}mm,u=({ux:+.0f},{uy:+.0f}))>{a:+.1f}mm"
                terms.append(Term(rim(alpha, radius, ux, uy), -UNBOUNDED, a * MM, kind))
    return terms


def _stretch(length: NDArray[np.float64], lo: float, hi: float) -> NDArray[np.float64]:
    return np.where(length > hi, length - hi, np.where(length < lo, length - lo, 0.0))


def _term_forces(term: Term, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Generalized force per unit stiffness, zero at q = 0: f(q) - f(0)."""
    stretch = _stretch(q @ term.coef, term.lo, term.hi) - _stretch(np.zeros(1), term.lo, term.hi)
    return -np.outer(stretch, term.coef)


class _Problem:
    """Design matrices of the fit on a set of samples (wrench space, per-axis scaled)."""

    def __init__(self, q: NDArray[np.float64], W: NDArray[np.float64], terms: list[Term], torsion: float):
        self.q, self.W, self.terms, self.torsion = q, W, terms, torsion
        jac = joint_jacobian(q)
        self.to_wrench = np.linalg.inv(np.transpose(jac, (0, 2, 1)))  # W = J^-T tau
        self.scale = 1.0 / W.std(axis=0)

    def _wrench(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.einsum("nij,nj->ni", self.to_wrench, tau)

    def term_columns(self, terms: list[Term]) -> NDArray[np.float64]:
        return np.stack([self._wrench(_term_forces(t, self.q)).ravel() for t in terms], axis=1)

    def linear_columns(self) -> NDArray[np.float64]:
        """Columns for the 36 entries of K_s (K = S^-1 K_s S^-1, S = diag(JOINT_SCALE))."""
        q_scaled = self.q / JOINT_SCALE
        cols = -np.einsum("nab,b,nc->nabc", self.to_wrench, 1.0 / JOINT_SCALE, q_scaled)
        return cols.reshape(len(self.q) * 6, 36)

    def torsion_column(self) -> NDArray[np.float64]:
        tau = np.zeros_like(self.q)
        tau[:, 5] = -self.torsion * self.q[:, 5]
        return self._wrench(tau).ravel()

    def predict(self, fit: Fit) -> NDArray[np.float64]:
        tau = -self.q @ fit.linear.T
        tau[:, 5] -= fit.torsion * self.q[:, 5]
        for term, k in zip(fit.terms, fit.stiffness, strict=True):
            tau += k * _term_forces(term, self.q)
        return self._wrench(tau)


def _solve(
    columns: NDArray[np.float64],
    linear: NDArray[np.float64],
    target: NDArray[np.float64],
    ridge: float,
    curvature: NDArray[np.float64],
    caps: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Convex least squares: k >= 0 for the dead-band columns, K_s PSD for the linear part.

    ``curvature[i, j]`` is column i's stiffness along joint j per unit k; the sum with
    every spring engaged plus K's diagonal is kept below ``caps`` (stable simulation).
    """
    k = cp.Variable(columns.shape[1], nonneg=True)
    K_excess = cp.Variable((6, 6), PSD=True)
    K = K_excess + np.diag(LINEAR_FLOOR * JOINT_SCALE**2)
    residual = columns @ k + linear @ cp.vec(K, order="C") - target
    objective = cp.sum_squares(residual) / target.size + ridge * cp.sum_squares(k)
    objective += 1e-6 * cp.sum_squares(cp.vec(K, order="C"))
    engaged = curvature.T @ k + cp.multiply(cp.diag(K), 1.0 / JOINT_SCALE**2)
    problem = cp.Problem(cp.Minimize(objective), [engaged <= caps])
    problem.solve(solver=cp.CLARABEL)
    if problem.status not in ("optimal", "optimal_inaccurate") or k.value is None:
        raise RuntimeError(f"the fit did not converge: {problem.status}")
    K_value = 0.5 * (K.value + K.value.T)
    K_value = K_value - np.diag(LINEAR_FLOOR * JOINT_SCALE**2)
    eigval, eigvec = np.linalg.eigh(K_value)
    K_value = (eigvec * np.maximum(eigval, 0.0)) @ eigvec.T + np.diag(LINEAR_FLOOR * JOINT_SCALE**2)
    return np.maximum(k.value, 0.0), K_value


def fit_law(
    q: NDArray[np.float64], W: NDArray[np.float64], torsion: float, budget: int, ridge: float = 1e-5
) -> Fit:
    """Fit the law on samples (q, W), keeping at most ``budget`` dead-band tendons."""
    basis = _basis()
    problem = _Problem(q, W, basis, torsion)
    row_scale = np.tile(problem.scale, len(q))
    columns = problem.term_columns(basis) * row_scale[:, None]
    norms = np.sqrt(np.mean(columns**2, axis=0))
    norms[norms == 0.0] = 1.0
    columns /= norms
    linear = problem.linear_columns() * row_scale[:, None]
    target = (W.ravel() - problem.torsion_column()) * row_scale
    curvature = np.array([t.coef**2 for t in basis]) / norms[:, None]
    caps = STIFFNESS_CAP - np.array([0.0, 0.0, 0.0, 0.0, 0.0, torsion])
    support = np.arange(len(basis))
    while True:
        k, _ = _solve(columns[:, support], linear, target, ridge, curvature[support], caps)
        active = k > 1e-6 * max(k.max(), 1e-300)
        support, k = support[active], k[active]
        if len(support) <= budget:
            break
        drop = np.argsort(k)[: max(1, len(support) // 10)]  # weakest tenth
        support = np.delete(support, drop)
    k, K_scaled = _solve(columns[:, support], linear, target, ridge, curvature[support], caps)
    keep = k > 1e-6 * max(k.max(), 1e-300)
    support, k = support[keep], k[keep]
    K = K_scaled / np.outer(JOINT_SCALE, JOINT_SCALE)
    return Fit([basis[i] for i in support], k / norms[support], K, torsion)


def estimate_torsion(q: NDArray[np.float64], tau: NDArray[np.float64]) -> tuple[float, float, int]:
    """Torsion stiffness from near-straight samples with a twist: tau_az = -k az + c.

    Returns (k, standard error, samples used), N·m/rad.
    """
    bend = np.linalg.norm(q[:, 3:5], axis=1)
    mask = (bend < 0.05) & (np.abs(q[:, 5]) > 1e-6)
    design = np.column_stack([q[mask, 5], np.ones(mask.sum())])
    coef, *_ = np.linalg.lstsq(design, tau[mask, 5], rcond=None)
    residual = tau[mask, 5] - design @ coef
    variance = residual @ residual / (mask.sum() - 2)
    stderr = float(np.sqrt(variance * np.linalg.inv(design.T @ design)[0, 0]))
    return float(-coef[0]), stderr, int(mask.sum())


def to_cup_law(fit: Fit, metadata: dict) -> CupLaw:
    """Tendons for a fit: dead-band terms as they are, K as eigen-springs with rest lengths.

    The constant ``-sum_j f_j(0)`` that keeps q = 0 the rest point is produced by
    the linear springs' rest offset q0 with ``K q0 = sum_j k_j c_j phi_j(0)``.
    """
    tendons = [
        CupTendon(tuple(t.coef), k, (t.lo, t.hi), t.kind)
        for t, k in zip(fit.terms, fit.stiffness, strict=True)
    ]
    offset = np.zeros(6)
    for term, k in zip(fit.terms, fit.stiffness, strict=True):
        offset += k * term.coef * float(_stretch(np.zeros(1), term.lo, term.hi)[0])
    K_scaled = fit.linear * np.outer(JOINT_SCALE, JOINT_SCALE)
    eigval, eigvec = np.linalg.eigh(K_scaled)
    offset_scaled = offset * JOINT_SCALE  # K_s (q0 / S) = S offset
    usable = eigval > 1e-12 * eigval.max()
    projection = eigvec.T @ offset_scaled
    if np.any(np.abs(projection[~usable]) > 1e-9 * (np.abs(projection).max() + 1e-300)):
        raise RuntimeError("the linear part is singular along the rest-point offset; cannot place q = 0")
    for value, vector, along in zip(eigval[usable], eigvec[:, usable].T, projection[usable], strict=True):
        coef = vector / JOINT_SCALE
        peak = np.abs(coef).max()
        coef = coef / peak
        rest = float(along / value / peak)  # = coef . q0, without cancellation
        tendons.append(CupTendon(tuple(coef), float(value * peak**2), (rest, rest), "linear"))
    return CupLaw(tuple(tendons), fit.torsion, CUP_NEUTRAL_LENGTH, metadata)


def _affine(X_train, W_train, X_test) -> NDArray[np.float64]:
    design = np.hstack([X_train, np.ones((len(X_train), 1))])
    coef, *_ = np.linalg.lstsq(design, W_train, rcond=None)
    return np.hstack([X_test, np.ones((len(X_test), 1))]) @ coef



@dataclass(frozen=True)
class CupLawFitReport:
    """What :func:`fit_cup_law` found: the law fitted on all data and the figures that judge it.

    NRMSE values are per axis (``AXES``), RMSE / std of the scored set; ``holdout_rmse``
    is in N and N·mm (``UNITS``).
    """

    law: CupLaw
    samples: int
    torsion: tuple[float, float, int]  # stiffness (N·m/rad), its standard error, samples used
    holdout_train: int
    holdout_test: int
    holdout_tendons: int
    holdout_nrmse: dict[str, NDArray[np.float64]]  # global affine, tendon law, law (train), law + const offset
    holdout_rmse: NDArray[np.float64]
    all_data_nrmse: NDArray[np.float64]
    max_local_stiffness: NDArray[np.float64]  # per joint over the data (N/m, N·m/rad)
    all_engaged_stiffness: NDArray[np.float64]  # per joint with every tendon engaged


def fit_cup_law(X: NDArray[np.float64], W: NDArray[np.float64], budget: int = 28, holdout: float = 0.2,
                seed: int = 0, record: dict[str, Any] | None = None) -> CupLawFitReport:
    """Fit the law to real samples (displacements ``X``, wrenches ``W``, SI), score it, refit on all.

    Scores the procedure on a random hold-out (``holdout`` of the samples, ``seed``)
    beside one global affine fit, then refits on every sample. ``record`` (e.g. the
    command and the data file's name and hash) leads the law's metadata.
    """
    q = displacement_to_joints(X, CUP_NEUTRAL_LENGTH)
    tau = joint_forces_from_wrench(q, W)
    # In equilibrium qfrc_passive = J^T W: compressing the cup (sz < 0) must push (Fz > 0).
    compressed = q[:, 2] < -1.0 * MM
    if not np.median(W[compressed, 2]) > 0.0:
        raise ValueError("sign check failed: compression should give Fz > 0 (cup on object, contact frame)")

    torsion, torsion_se, torsion_n = estimate_torsion(q, tau)
    train, test = holdout_split(len(X), holdout, seed)
    fit = fit_law(q[train], W[train], torsion, budget)
    holdout_law = to_cup_law(fit, {})
    pred_test = holdout_law.contact_wrench(X[test])
    pred_train = holdout_law.contact_wrench(X[train])
    check = _Problem(q[test], W[test], fit.terms, torsion).predict(fit)
    if not np.allclose(pred_test, check, rtol=1e-7, atol=1e-9):
        raise RuntimeError("the tendon law and the fit disagree")
    affine = nrmse(_affine(X[train], W[train], X[test]), W[test])
    law = nrmse(pred_test, W[test])
    law_train = nrmse(pred_train, W[train])
    bias = (W[train] - pred_train).mean(axis=0)  # diagnostic only: a constant sensor offset
    law_bias = nrmse(pred_test + bias, W[test])
    rmse = np.sqrt(np.mean((pred_test - W[test]) ** 2, axis=0)) * UNIT_SCALE

    fit_all = fit_law(q, W, torsion, budget)
    provisional = to_cup_law(fit_all, {})
    pred_all = provisional.contact_wrench(X)
    all_nrmse = nrmse(pred_all, W)
    rest = provisional.joint_forces(np.zeros(6))
    if np.abs(rest).max() >= 1e-9:
        raise RuntimeError(f"the law is not at rest at q = 0: {rest}")
    local = provisional.stiffness_matrix(q)
    max_local = np.max(np.diagonal(local, axis1=1, axis2=2), axis=0)
    all_active = np.sum([t.stiffness * np.square(t.coef) for t in provisional.all_tendons], axis=0)

    def per_axis(values: NDArray[np.float64]) -> dict[str, float]:
        return {a: round(float(v), 4) for a, v in zip(AXES, values, strict=True)}

    metadata = {
        **(record or {}),
        "samples": len(X),
        "law": "qfrc_passive = -sum_i coef_i * k_i * deadband(coef_i . q, springlength_i); q = (sx, sy, sz, "
        "ax, ay, az) in m and rad; W = J(q)^-T qfrc_passive (cup on object, contact frame)",
        "fit": "convex least squares in wrench space (axes scaled by their std), k >= 0, PSD linear part, "
        f"ridge 1e-5, pruned to <= {budget} dead-band tendons; cvxpy + Clarabel",
        "torsion_estimate": {
            "stiffness": round(torsion, 5),
            "stderr": round(torsion_se, 5),
            "samples": torsion_n,
            "units": "N*m/rad",
        },
        "holdout": {
            "fraction": holdout,
            "seed": seed,
            "test": len(test),
            "train": len(train),
            "nrmse_global_affine": per_axis(affine),
            "nrmse_law": per_axis(law),
            "nrmse_law_mean": round(float(law.mean()), 4),
            "nrmse_global_affine_mean": round(float(affine.mean()), 4),
            "nrmse_law_plus_constant_offset": per_axis(law_bias),
            "rmse_law": {a: round(float(v), 4) for a, v in zip(AXES, rmse, strict=True)},
            "rmse_units": dict(zip(AXES, UNITS, strict=True)),
        },
        "all_data_nrmse": per_axis(all_nrmse),
        "max_local_stiffness_over_data": dict(
            zip(JOINT_ORDER, (round(float(v), 4) for v in max_local), strict=True)
        ),
        "stiffness_units": "N/m for sx, sy, sz; N*m/rad for ax, ay, az",
    }
    law_all = CupLaw(provisional.tendons, provisional.torsion_stiffness, provisional.neutral_length, metadata)
    return CupLawFitReport(
        law=law_all, samples=len(X), torsion=(torsion, torsion_se, torsion_n), holdout_train=len(train),
        holdout_test=len(test), holdout_tendons=len(holdout_law.all_tendons),
        holdout_nrmse={"global affine": affine, "tendon law": law, "law (train)": law_train,
                       "law + const offset": law_bias},
        holdout_rmse=rmse, all_data_nrmse=all_nrmse, max_local_stiffness=max_local,
        all_engaged_stiffness=all_active)
