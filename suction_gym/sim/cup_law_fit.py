"""Fit the simulated cup's force–deformation law (fixed-tendon springs) to the real data.

For every real sample the displacement X gives joint positions ``q`` and the measured
wrench ``W`` (cup on object, contact frame). The measured wrench is the cup's plus the
rig's (:mod:`suction_gym.sim.cup_law_rig`: an F/T offset per recording session and a
torque-reference lever), and the law is

    qfrc_passive(q) = sum_j k_j (f_j(q) - f_j(0)) - K q - k_t az e_az,

``f_j(q) = -c_j phi_j(c_j · q)`` a dead-band spring from a fixed basis (bottoming-out of
the cup along z and at rim points, see ``_basis``), ``K`` a symmetric PSD linear part
and ``k_t`` the torsion spring. Subtracting ``f_j(0)`` makes ``q = 0`` (the data's
neutral, pz = -8.9 mm) the rest point; the constant it removes is carried by the
rest lengths of the linear tendons. The stiffnesses and the rig's parameters enter
linearly, so the fit is one convex least squares (``k_j >= 0``, ``K`` PSD, rig terms
free) in wrench space, ``W = J(q)^-T qfrc_passive(q) + rig``, each axis scaled by its
standard deviation once the neutral checks' session offsets are removed, with a small
ridge; a pruning loop keeps at most ``budget`` dead-band tendons.

:func:`fit_cup_law` scores the procedure on two hold-outs (a random 20 % and every
third compression level) before and after removing the rig's share, beside one global
affine fit, a local k-NN fit and (optionally) the previous procedure without rig
terms, refits on all data and returns the law with its record; the command line
(``python scripts/fit_cup_law.py``, :mod:`suction_gym.cli.fit_cup_law`) prints the
tables and writes the law's JSON.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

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
from suction_gym.sim.cup_law_engagement import EngagementEffects
from suction_gym.sim.cup_law_rig import RigBias, find_sessions, level_split, neutral_checks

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
#: (lateral share alpha, radius r) of the rim springs engaged in compression and in extension.
RIM_COMPRESSION_SHAPES = (
    (1.0, 0.0), (0.0, 12 * MM), (1.0, 12 * MM), (0.5, 12 * MM), (1.0, 6 * MM),
    (1.0, 3 * MM), (1.0, 9 * MM), (2.0, 12 * MM), (0.0, 6 * MM),
)
RIM_EXTENSION_SHAPES = ((1.0, 12 * MM), (0.0, 12 * MM), (1.0, 0.0), (1.0, 6 * MM), (1.0, 9 * MM))
#: The shapes of the law fitted without rig terms, before the rig's share was separated (levers 6–24 mm).
PREVIOUS_SHAPES = (RIM_COMPRESSION_SHAPES[:5], RIM_EXTENSION_SHAPES[:3])
#: Wrench axes that carry a per-session rig offset. Not Fz: at a neutral check the cup's
#: own normal force is not zero, so a session's Fz offset cannot be told from the law.
RIG_OFFSET_AXES = (True, True, False, True, True, True)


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
    offsets: NDArray[np.float64] | None = None  # (sessions, 6) rig offsets, N and N·m; None: no rig terms
    lever: NDArray[np.float64] | None = None  # (3,) torque-reference lever of the rig, m


def _basis(
    compression_shapes: tuple[tuple[float, float], ...] = RIM_COMPRESSION_SHAPES,
    extension_shapes: tuple[tuple[float, float], ...] = RIM_EXTENSION_SHAPES,
) -> list[Term]:
    """Candidate dead-band springs.

    - z bottoming-out: ``sz`` stiffens below a threshold (compression side) and, far
      out, above one (the bellows fully stretched);
    - rim points: ``sz + alpha (u · s_xy) + r (u x e_z) · (ax, ay)`` for a rim direction
      ``u`` is the lip's normal motion at radius r plus a lateral share alpha; such a
      spring engages when that side of the lip is compressed (or stretched) past a
      threshold, so bending, lateral and z stiffness all grow in compression and
      shear couples to bending, as the data show. The ratio ``r / alpha`` is the
      lever of that coupling (torque per lateral force); the shapes span 3 to 24 mm.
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

    for alpha, radius in compression_shapes:
        for a in (-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0):
            for ux, uy in RIM_DIRECTIONS:
                kind = f"rim-compression(a={alpha},r={radius / MM:.0f}mm,u=({ux:+.0f},{uy:+.0f}))<{a:+.1f}mm"
                terms.append(Term(rim(alpha, radius, ux, uy), a * MM, UNBOUNDED, kind))
    for alpha, radius in extension_shapes:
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
    rig: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Convex least squares: k >= 0 for the dead-band columns, K_s PSD for the linear part.

    ``curvature[i, j]`` is column i's stiffness along joint j per unit k; the sum with
    every spring engaged plus K's diagonal is kept below ``caps`` (stable simulation).
    ``rig`` holds the columns of the rig's free parameters (offsets, lever), fitted
    jointly; their values are the third result.
    """
    k = cp.Variable(columns.shape[1], nonneg=True)
    K_excess = cp.Variable((6, 6), PSD=True)
    K = K_excess + np.diag(LINEAR_FLOOR * JOINT_SCALE**2)
    residual = columns @ k + linear @ cp.vec(K, order="C") - target
    b = None
    if rig is not None and rig.shape[1]:
        b = cp.Variable(rig.shape[1])
        residual = residual + rig @ b
    objective = cp.sum_squares(residual) / target.size + ridge * cp.sum_squares(k)
    if b is not None:  # a whisper of ridge: a session without samples gets a zero offset
        objective += 1e-9 * cp.sum_squares(b)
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
    return np.maximum(k.value, 0.0), K_value, (np.zeros(0) if b is None else np.asarray(b.value))


def _rig_columns(session: NDArray[np.int64], W: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrench-space columns (n * 6, S * 5 + 3) of the rig: one offset per session and axis, the lever.

    The lever's torque ``lever x F`` uses the measured force (its noise, 0.04 N, is
    negligible beside the forces of 1–20 N it multiplies).
    """
    n, sessions = len(W), int(session.max()) + 1
    columns = []
    for s in range(sessions):
        for axis in np.flatnonzero(RIG_OFFSET_AXES):
            column = np.zeros((n, 6))
            column[session == s, axis] = 1.0
            columns.append(column.ravel())
    for unit in np.eye(3):
        column = np.zeros((n, 6))
        column[:, 3:] = np.cross(unit, W[:, :3])
        columns.append(column.ravel())
    return np.stack(columns, axis=1)


def fit_law(
    q: NDArray[np.float64],
    W: NDArray[np.float64],
    torsion: float,
    budget: int,
    ridge: float = 1e-5,
    session: NDArray[np.int64] | None = None,
    scale: NDArray[np.float64] | None = None,
    shapes: tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]] | None = None,
) -> Fit:
    """Fit the law on samples (q, W), keeping at most ``budget`` dead-band tendons.

    With ``session`` (each sample's session index, :func:`~suction_gym.sim.cup_law_rig.find_sessions`)
    the rig's offsets (``RIG_OFFSET_AXES``) and torque lever are fitted jointly with
    the law, and the law explains what remains: the cup. ``scale`` (per axis, 1/std)
    weighs the axes; by default the samples' own standard deviations. ``shapes``
    (compression, extension rim shapes) replaces the basis's (``PREVIOUS_SHAPES``: the
    law as fitted before the rig's share was separated).
    """
    basis = _basis(*shapes) if shapes is not None else _basis()
    problem = _Problem(q, W, basis, torsion)
    if scale is not None:
        problem.scale = np.asarray(scale, dtype=np.float64)
    row_scale = np.tile(problem.scale, len(q))
    columns = problem.term_columns(basis) * row_scale[:, None]
    norms = np.sqrt(np.mean(columns**2, axis=0))
    norms[norms == 0.0] = 1.0
    columns /= norms
    linear = problem.linear_columns() * row_scale[:, None]
    target = (W.ravel() - problem.torsion_column()) * row_scale
    rig = None if session is None else _rig_columns(np.asarray(session), W) * row_scale[:, None]
    curvature = np.array([t.coef**2 for t in basis]) / norms[:, None]
    caps = STIFFNESS_CAP - np.array([0.0, 0.0, 0.0, 0.0, 0.0, torsion])
    support = np.arange(len(basis))
    while True:
        k, _, _ = _solve(columns[:, support], linear, target, ridge, curvature[support], caps, rig)
        active = k > 1e-6 * max(k.max(), 1e-300)
        support, k = support[active], k[active]
        if len(support) <= budget:
            break
        drop = np.argsort(k)[: max(1, len(support) // 10)]  # weakest tenth
        support = np.delete(support, drop)
    k, K_scaled, b = _solve(columns[:, support], linear, target, ridge, curvature[support], caps, rig)
    keep = k > 1e-6 * max(k.max(), 1e-300)
    if not np.all(keep):  # refit without the vanished terms, so the rig values go with the terms kept
        support = support[keep]
        k, K_scaled, b = _solve(columns[:, support], linear, target, ridge, curvature[support], caps, rig)
    K = K_scaled / np.outer(JOINT_SCALE, JOINT_SCALE)
    if session is None:
        return Fit([basis[i] for i in support], k / norms[support], K, torsion)
    axes = np.flatnonzero(RIG_OFFSET_AXES)
    offsets = np.zeros((int(np.max(session)) + 1, 6))
    offsets[:, axes] = b[: len(offsets) * len(axes)].reshape(len(offsets), len(axes))
    return Fit([basis[i] for i in support], k / norms[support], K, torsion, offsets, b[-3:].copy())


def estimate_torsion(
    q: NDArray[np.float64], tau: NDArray[np.float64], session: NDArray[np.int64] | None = None
) -> tuple[float, float, int]:
    """Torsion stiffness from near-straight samples with a twist: tau_az = -k az + c.

    With ``session``, ``c`` is one intercept per session (the rig's Tz offset).
    Returns (k, standard error, samples used), N·m/rad.
    """
    bend = np.linalg.norm(q[:, 3:5], axis=1)
    mask = (bend < 0.05) & (np.abs(q[:, 5]) > 1e-6)
    if session is None:
        intercepts = np.ones((mask.sum(), 1))
    else:
        present = np.unique(session[mask])
        intercepts = (session[mask][:, None] == present[None, :]).astype(np.float64)
    design = np.column_stack([q[mask, 5], intercepts])
    coef, *_ = np.linalg.lstsq(design, tau[mask, 5], rcond=None)
    residual = tau[mask, 5] - design @ coef
    variance = residual @ residual / (mask.sum() - design.shape[1])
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





def knn_local_linear(
    X_train: NDArray[np.float64], W_train: NDArray[np.float64], X_test: NDArray[np.float64],
    k: int = 30, ridge: float = 0.1,
    group_train: NDArray[np.int64] | None = None, group_test: NDArray[np.int64] | None = None,
) -> NDArray[np.float64]:
    """A local k-NN baseline: affine least squares on the k nearest training samples, at each query.

    Neighbours by Euclidean distance with each axis divided by its training std; the
    slope has a small ridge (in those units) so a neighbourhood of pure translations
    stays well posed. Not passive, not conservative, not simulable: a yardstick.

    With ``group_train`` and ``group_test`` (e.g. each sample's recording session) a
    query's neighbours come only from other groups: what a model of the pose alone can
    know, without the session-specific response that neighbours sharing a session carry.
    """
    if (group_train is None) != (group_test is None):
        raise ValueError("pass both group_train and group_test, or neither")
    scale = X_train.std(axis=0)
    scale[scale == 0.0] = 1.0
    train, test = X_train / scale, X_test / scale
    k = min(k, len(train))
    tree = cKDTree(train)
    if group_train is None:
        _, found = tree.query(test, k=k)
        neighbours = list(np.atleast_2d(found))
    else:
        group_train, group_test = np.asarray(group_train), np.asarray(group_test)
        neighbours = []
        for point, group in zip(test, group_test, strict=True):
            if np.count_nonzero(group_train != group) < k:
                raise ValueError(f"fewer than {k} training samples outside group {group}")
            want = 4 * k  # widen the search until k neighbours from other groups are found
            while True:
                _, near = tree.query(point, k=min(want, len(train)))
                near = near[group_train[near] != group]
                if len(near) >= k:
                    break
                want *= 4
            neighbours.append(near[:k])
    regular = ridge * np.eye(7)
    regular[0, 0] = 0.0
    predicted = np.empty((len(test), W_train.shape[1]))
    for i, rows in enumerate(neighbours):
        design = np.hstack([np.ones((k, 1)), train[rows] - test[i]])
        coef = np.linalg.solve(design.T @ design + regular, design.T @ W_train[rows])
        predicted[i] = coef[0]
    return predicted


def bias_free_scale(X: NDArray[np.float64], W: NDArray[np.float64], session: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-axis 1/std of the wrenches once each session's neutral-check median is removed.

    The raw torque spread is mostly the rig's session offsets (Ty: 18 N·mm raw, 6 N·mm
    without them); weighing the fit by it would leave the cup's torques nearly unweighted.
    Axes that a neutral check cannot read (Fz) keep their raw spread.
    """
    checks = neutral_checks(X) & (X[:, 2] <= -9.0 * MM)  # below the bottoming-out region
    corrected = W.copy()
    for s in np.unique(session):
        here = session == s
        seen = here & checks
        if seen.any():
            offset = np.median(W[seen], axis=0)
            offset[~np.asarray(RIG_OFFSET_AXES)] = 0.0
            corrected[here] -= offset
    return 1.0 / corrected.std(axis=0)


#: Compression bands (sz, m) of :func:`coupling_asymmetry`.
COUPLING_BANDS = ((-2e-3, 0.5e-3), (0.5e-3, 3e-3), (3e-3, 6e-3), (6e-3, 9e-3), (9e-3, 13e-3))


def coupling_asymmetry(X: NDArray[np.float64], W: NDArray[np.float64]) -> list[tuple[float, float, int, NDArray]]:
    """Shear–bend coupling of the data, both ways, per compression band: a conservative cup has them equal.

    In each band of ``sz`` (bends under 0.3 rad), one affine fit of the joint forces
    ``J^T W`` against ``q`` gives a local stiffness ``K = -d tau / d q``. Returns
    (sz low, sz high, samples, [K(ay<-sx), K(sx<-ay), K(ax<-sy), K(sy<-ax)]) per band, N.
    """
    q = displacement_to_joints(X, CUP_NEUTRAL_LENGTH)
    tau = joint_forces_from_wrench(q, W)
    rows = []
    for low, high in COUPLING_BANDS:
        here = (q[:, 2] >= low) & (q[:, 2] < high) & (np.linalg.norm(q[:, 3:5], axis=1) < 0.3)
        design = np.column_stack([np.ones(here.sum()), q[here]])
        coef, *_ = np.linalg.lstsq(design, tau[here], rcond=None)
        K = -coef[1:].T
        rows.append((low, high, int(here.sum()), np.array([K[4, 0], K[0, 4], K[3, 1], K[1, 3]])))
    return rows


#: Row names of the session-aware comparison (:func:`_score_split`).
KNN_OTHER_SESSIONS = "k-NN (k=30), other sessions"
LAW_PLUS_RESIDUAL_KNN = "law + k-NN of its residual"
LAW_PLUS_RESIDUAL_KNN_OTHER = "law + k-NN of its residual, other sessions"
LAW_PLUS_ENGAGEMENT = "law + engagement (per-session affine)"


@dataclass(frozen=True)
class SplitScore:
    """NRMSE (per axis, RMSE / std of the scored targets) of the compared methods on one hold-out."""

    name: str
    train: int
    test: int
    raw: dict[str, NDArray[np.float64]]  # method -> NRMSE against the measured wrenches
    bias_removed: dict[str, NDArray[np.float64]]  # method -> NRMSE against the wrenches less the rig's share
    rmse_bias_removed: dict[str, NDArray[np.float64]]  # method -> RMSE (N, N·mm) against the same
    rig: RigBias
    engagement_ridge: float = float("nan")  # the ridge the engagement effects' cross-validation chose


@dataclass(frozen=True)
class CupLawFitReport:
    """What :func:`fit_cup_law` found: the law fitted on all data and the figures that judge it."""

    law: CupLaw
    rig: RigBias
    samples: int
    torsion: tuple[float, float, int]  # stiffness (N·m/rad), its standard error, samples used
    splits: dict[str, SplitScore]
    holdout_tendons: int
    all_data_nrmse: NDArray[np.float64]  # against the wrenches less the rig's share
    max_local_stiffness: NDArray[np.float64]  # per joint over the data (N/m, N·m/rad)
    all_engaged_stiffness: NDArray[np.float64]  # per joint with every tendon engaged
    coupling: dict[str, list[tuple[float, float, int, NDArray]]] = field(default_factory=dict)
    engagement_rms: NDArray[np.float64] | None = None  # RMS of the engagements' corrections over the data (N, N·m)
    engagement_ridge: float = float("nan")

    def tables(self) -> str:
        """The hold-out tables as plain text (what the command line prints)."""
        lines = []
        for score in self.splits.values():
            for title, rows in (("measured wrenches", score.raw), ("rig's share removed", score.bias_removed)):
                lines.append(f"\n{score.name} ({score.test} test / {score.train} train), {title}: NRMSE")
                lines.append(_table(rows))
            lines.append("RMSE with the rig's share removed (N, N·mm)")
            lines.append(_table(score.rmse_bias_removed, mean=False))
        lines.append(f"\nrig fitted on all data: {self.rig.sessions} sessions, torque lever "
                     + " ".join(f"{v * 1e3:+.2f}" for v in self.rig.lever) + " mm; offsets (N, N·mm):")
        lines.append(f"{'session':>8}{'first':>7}" + "".join(f"{axis:>8}" for axis in AXES))
        for i, (start, row) in enumerate(zip(self.rig.session_starts, self.rig.offsets, strict=True)):
            lines.append(f"{i:>8}{start:>7}" + "".join(f"{v * u:>8.2f}" for v, u in zip(row, UNIT_SCALE, strict=True)))
        if self.engagement_rms is not None:
            lines.append(f"\nengagement effects fitted on all data (ridge {self.engagement_ridge:g}): RMS of the "
                         "per-session corrections over the samples (N, N·mm)")
            lines.append("".join(f"{axis:>8}" for axis in AXES))
            lines.append("".join(f"{v * u:>8.3f}" for v, u in zip(self.engagement_rms, UNIT_SCALE, strict=True)))
        for title, rows in self.coupling.items():
            lines.append(f"\nshear-bend coupling, {title} (N): K(ay<-sx) K(sx<-ay) | K(ax<-sy) K(sy<-ax)")
            for low, high, n, K in rows:
                lines.append(f"  sz {low * 1e3:+5.1f}..{high * 1e3:+5.1f} mm ({n:>3} samples): "
                             f"{K[0]:7.2f} {K[1]:7.2f} | {K[2]:7.2f} {K[3]:7.2f}")
        return "\n".join(lines)


def _table(rows: dict[str, NDArray[np.float64]], mean: bool = True) -> str:
    width = max(len(name) for name in rows) + 2
    lines = [f"{'':<{width}}" + "".join(f"{axis:>8}" for axis in AXES) + (f"{'mean':>8}" if mean else "")]
    for name, values in rows.items():
        line = f"{name:<{width}}" + "".join(f"{v:>8.3f}" for v in values)
        lines.append(line + (f"{values.mean():>8.3f}" if mean else ""))
    return "\n".join(lines)


def _score_split(
    name: str, X: NDArray[np.float64], W: NDArray[np.float64], q: NDArray[np.float64],
    session: NDArray[np.int64], train: NDArray[np.int64], test: NDArray[np.int64],
    torsion: float, budget: int, compare_previous: bool, torsion_previous: float = 0.0,
    weight: NDArray[np.float64] | None = None,
) -> tuple[SplitScore, int]:
    scale = bias_free_scale(X[train], W[train], session[train]) * (1.0 if weight is None else weight)
    fit = fit_law(q[train], W[train], torsion, budget, session=session[train], scale=scale)
    law = to_cup_law(fit, {})
    check = _Problem(q[test], W[test], fit.terms, torsion).predict(fit)
    if not np.allclose(law.contact_wrench(X[test]), check, rtol=1e-7, atol=1e-9):
        raise RuntimeError("the tendon law and the fit disagree")
    rig = RigBias.from_sessions(session, fit.offsets, fit.lever)
    cup = rig.remove(W)
    share = W - cup
    predictions = {
        "global affine": (_affine(X[train], W[train], X[test]), _affine(X[train], cup[train], X[test])),
        "k-NN (k=30)": (knn_local_linear(X[train], W[train], X[test]), knn_local_linear(X[train], cup[train], X[test])),
    }
    others = {"group_train": session[train], "group_test": session[test]}  # neighbours from other sessions only
    predictions[KNN_OTHER_SESSIONS] = (knn_local_linear(X[train], W[train], X[test], **others),
                                       knn_local_linear(X[train], cup[train], X[test], **others))
    if compare_previous:
        previous_fit = fit_law(q[train], W[train], torsion_previous, budget, shapes=PREVIOUS_SHAPES)
        previous = to_cup_law(previous_fit, {}).contact_wrench(X[test])
        predictions["previous law (no rig terms)"] = (previous, previous)
    mine = law.contact_wrench(X[test])
    predictions["tendon law"] = (mine, mine)
    # what a pose model could still add to the law: a k-NN fit of the law's residual (cup's share)
    residual = cup[train] - law.contact_wrench(X[train])
    # each engagement's own cup: what the law plus the session's own training samples explain (the k-NN's information)
    engagement = EngagementEffects.fit(X[train], residual, session[train], weight=scale)
    with_engagement = mine + engagement.correction(X[test], session[test])
    diagnostics = {
        LAW_PLUS_RESIDUAL_KNN: mine + knn_local_linear(X[train], residual, X[test]),
        LAW_PLUS_RESIDUAL_KNN_OTHER: mine + knn_local_linear(X[train], residual, X[test], **others),
        LAW_PLUS_ENGAGEMENT: with_engagement,
    }
    raw = {method: nrmse(pred[0], W[test]) for method, pred in predictions.items()}
    raw["tendon law + rig"] = nrmse(mine + share[test], W[test])
    raw["tendon law + rig + engagement"] = nrmse(with_engagement + share[test], W[test])
    predictions.update({method: (pred, pred) for method, pred in diagnostics.items()})
    removed = {method: nrmse(pred[1], cup[test]) for method, pred in predictions.items()}
    rmse = {
        method: np.sqrt(np.mean((pred[1] - cup[test]) ** 2, axis=0)) * UNIT_SCALE
        for method, pred in predictions.items()
    }
    score = SplitScore(name, len(train), len(test), raw, removed, rmse, rig, engagement.ridge)
    return score, len(law.all_tendons)


def fit_cup_law(X: NDArray[np.float64], W: NDArray[np.float64], budget: int = 28, holdout: float = 0.2,
                seed: int = 0, record: dict[str, Any] | None = None,
                compare_previous: bool = False, torque_weight: float = 1.0) -> CupLawFitReport:
    """Fit the law and the rig's share to real samples (displacements ``X``, wrenches ``W``, SI, file order).

    Scores the procedure on a random hold-out (``holdout`` of the samples, ``seed``)
    and on every third compression level held out, against the measured wrenches and
    against them less the rig's share fitted on the training part, beside a global
    affine fit and a local k-NN fit (and, with ``compare_previous``, the previous
    procedure: no rig terms, ``PREVIOUS_SHAPES``); then refits on every sample. ``record`` (e.g. the command and
    the data file's name and hash) leads the law's metadata. ``torque_weight`` multiplies the weight of
    Tx and Ty in the fit (1: each axis by its bias-free spread).
    """
    if not (np.isfinite(torque_weight) and torque_weight > 0.0):
        raise ValueError(f"torque_weight must be a positive number, got {torque_weight}")
    weight = np.array([1.0, 1.0, 1.0, torque_weight, torque_weight, 1.0])
    q = displacement_to_joints(X, CUP_NEUTRAL_LENGTH)
    tau = joint_forces_from_wrench(q, W)
    # In equilibrium qfrc_passive = J^T W: compressing the cup (sz < 0) must push (Fz > 0).
    compressed = q[:, 2] < -1.0 * MM
    if not np.median(W[compressed, 2]) > 0.0:
        raise ValueError("sign check failed: compression should give Fz > 0 (cup on object, contact frame)")
    session = find_sessions(X)
    torsion, torsion_se, torsion_n = estimate_torsion(q, tau, session)
    torsion_previous = estimate_torsion(q, tau)[0]  # one intercept, as the previous procedure had it

    splits, tendons = {}, 0
    for key, name, (train, test) in (
        ("random", f"random {holdout:.0%} hold-out (seed {seed})", holdout_split(len(X), holdout, seed)),
        ("levels", "every 3rd compression level held out", level_split(X)),
    ):
        splits[key], count = _score_split(name, X, W, q, session, train, test, torsion, budget, compare_previous,
                                          torsion_previous, weight)
        tendons = max(tendons, count)

    fit_all = fit_law(q, W, torsion, budget, session=session, scale=bias_free_scale(X, W, session) * weight)
    provisional = to_cup_law(fit_all, {})
    rig = RigBias.from_sessions(session, fit_all.offsets, fit_all.lever)
    all_nrmse = nrmse(provisional.contact_wrench(X), rig.remove(W))
    engagement = EngagementEffects.fit(X, rig.remove(W) - provisional.contact_wrench(X), session,
                                       weight=bias_free_scale(X, W, session))
    offsets_only = W - np.asarray(rig.offsets)[session]
    coupling = {"session offsets removed": coupling_asymmetry(X, offsets_only),
                "rig share removed (offsets and lever)": coupling_asymmetry(X, rig.remove(W))}
    rest = provisional.joint_forces(np.zeros(6))
    if np.abs(rest).max() >= 1e-9:
        raise RuntimeError(f"the law is not at rest at q = 0: {rest}")
    local = provisional.stiffness_matrix(q)
    max_local = np.max(np.diagonal(local, axis1=1, axis2=2), axis=0)
    all_active = np.sum([t.stiffness * np.square(t.coef) for t in provisional.all_tendons], axis=0)

    def per_axis(values: NDArray[np.float64]) -> dict[str, float]:
        return {a: round(float(v), 4) for a, v in zip(AXES, values, strict=True)}

    def split_record(score: SplitScore) -> dict[str, Any]:
        return {
            "name": score.name, "train": score.train, "test": score.test,
            "nrmse_raw": {method: per_axis(v) for method, v in score.raw.items()},
            "nrmse_bias_removed": {method: per_axis(v) for method, v in score.bias_removed.items()},
            "rmse_bias_removed": {method: per_axis(v) for method, v in score.rmse_bias_removed.items()},
            "rmse_units": dict(zip(AXES, UNITS, strict=True)),
            "engagement_ridge": score.engagement_ridge,
        }

    metadata = {
        **(record or {}),
        "samples": len(X),
        "law": "qfrc_passive = -sum_i coef_i * k_i * deadband(coef_i . q, springlength_i); q = (sx, sy, sz, "
        "ax, ay, az) in m and rad; W = J(q)^-T qfrc_passive (cup on object, contact frame)",
        "fit": "convex least squares in wrench space, measured = law + rig (per-session offsets on Fx Fy Tx Ty "
        "Tz, torque-reference lever), axes scaled by their std less the neutral checks' session offsets, "
        f"k >= 0, PSD linear part, ridge 1e-5, pruned to <= {budget} dead-band tendons; cvxpy + Clarabel",
        **({"torque_weight": torque_weight} if torque_weight != 1.0 else {}),
        "torsion_estimate": {
            "stiffness": round(torsion, 5),
            "stderr": round(torsion_se, 5),
            "samples": torsion_n,
            "units": "N*m/rad",
            "intercepts": "one per session",
        },
        "rig": rig.to_dict(),
        "engagement": engagement.to_dict(),
        "holdout": {**split_record(splits["random"]), "fraction": holdout, "seed": seed},
        "holdout_levels": {**split_record(splits["levels"]), "level_step_m": 0.5e-3, "every": 3},
        "all_data_nrmse_bias_removed": per_axis(all_nrmse),
        "max_local_stiffness_over_data": dict(
            zip(JOINT_ORDER, (round(float(v), 4) for v in max_local), strict=True)
        ),
        "stiffness_units": "N/m for sx, sy, sz; N*m/rad for ax, ay, az",
    }
    law_all = CupLaw(provisional.tendons, provisional.torsion_stiffness, provisional.neutral_length, metadata)
    return CupLawFitReport(
        law=law_all, rig=rig, samples=len(X), torsion=(torsion, torsion_se, torsion_n), splits=splits,
        holdout_tendons=tendons, all_data_nrmse=all_nrmse, max_local_stiffness=max_local,
        all_engaged_stiffness=all_active, coupling=coupling,
        engagement_rms=np.sqrt(np.mean(engagement.correction(X, session) ** 2, axis=0)),
        engagement_ridge=engagement.ridge)
