"""Each engagement's own cup: a per-session affine correction of the law, for judging the law on real data.

The real data's recording sessions (:func:`~suction_gym.sim.cup_law_rig.find_sessions`)
are separate engagements of the cup: the robot went back up, and the lip sealed again
a little differently. What the law (one cup, the same for every engagement) leaves in
the cup's share of the data is, to within noise, specific to the session: a k-NN fit
of the law's residual improves the torques only with neighbours from the query's own
session (``docs/cup_law.md``, "The torques against the k-NN").

:class:`EngagementEffects` models that directly, as a random-effects model would:
per session an affine map from the displacement to a wrench correction, ridge-shrunk
towards zero (the law), the ridge chosen by cross-validation on the training samples
only. ``law + engagement`` then uses exactly what a local k-NN fit uses — the
session's own training samples — and so is the fair yardstick beside it. The
simulator applies the law alone: an affine correction need not be conservative, so it
is no passive spring, and a simulated engagement is the mean one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Ridges tried by the cross-validation (per sample, in units of the scaled displacement).
RIDGE_GRID = (1e-3, 1e-2, 1e-1, 1.0)


def _checked(X: ArrayLike, residual: ArrayLike, session: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    X, residual, session = np.asarray(X, np.float64), np.asarray(residual, np.float64), np.asarray(session)
    if X.ndim != 2 or X.shape[1] != 6 or residual.shape != X.shape:
        raise ValueError(f"X and residual must both be (n, 6), got {X.shape} and {residual.shape}")
    if session.shape != (len(X),) or not np.issubdtype(session.dtype, np.integer) or np.any(session < 0):
        raise ValueError(f"session must be (n,) non-negative integers, got shape {session.shape}, {session.dtype}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(residual))):
        raise ValueError("X and residual must be finite")
    return X, residual, session.astype(np.int64)


def _design(X: NDArray[np.float64], scale: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.hstack([X / scale, np.ones((len(X), 1))])


def _fit_maps(X: NDArray, residual: NDArray, session: NDArray, scale: NDArray, ridge: float,
              sessions: int) -> NDArray[np.float64]:
    """Per session the ridge affine map (7 x 6); a session without samples gets zeros (the law)."""
    maps = np.zeros((sessions, 7, 6))
    for s in np.unique(session):
        here = session == s
        design = _design(X[here], scale)
        regular = ridge * here.sum() * np.eye(7)
        regular[-1, -1] = 0.0  # the intercept is not shrunk
        maps[s] = np.linalg.solve(design.T @ design + regular + 1e-12 * np.eye(7), design.T @ residual[here])
    return maps


@dataclass(frozen=True)
class EngagementEffects:
    """Per-session affine wrench corrections ``maps[s]`` (7 x 6) on displacements scaled by ``scale`` (m, rad)."""

    maps: NDArray[np.float64]  # (sessions, 7, 6): 6 slopes and an intercept per axis, N and N·m
    scale: NDArray[np.float64]  # (6,) the displacement's scale, m and rad
    ridge: float
    cv_error: dict[float, float]  # ridge -> cross-validated mean squared error (weighted units)

    @classmethod
    def fit(cls, X: ArrayLike, residual: ArrayLike, session: ArrayLike, weight: ArrayLike | None = None,
            ridges: Sequence[float] = RIDGE_GRID, folds: int = 5, seed: int = 0) -> EngagementEffects:
        """Fit on (X, the law's residual, session); the ridge by ``folds``-fold cross-validation.

        ``weight`` (per axis, e.g. 1/std of the cup's share) weighs the axes in the
        cross-validated error; the maps themselves are per axis and do not depend on it.
        """
        X, residual, session = _checked(X, residual, session)
        if not ridges or any(not (np.isfinite(r) and r > 0.0) for r in ridges):
            raise ValueError(f"ridges must be positive numbers, got {list(ridges)}")
        if not 2 <= folds <= len(X):
            raise ValueError(f"folds must be between 2 and the number of samples, got {folds}")
        w = np.ones(6) if weight is None else np.asarray(weight, np.float64)
        scale = X.std(axis=0)
        scale[scale == 0.0] = 1.0
        sessions = int(session.max()) + 1
        fold = np.random.default_rng(seed).permutation(len(X)) % folds
        cv_error = {}
        for ridge in ridges:
            squared = 0.0
            for f in range(folds):
                train, test = fold != f, fold == f
                maps = _fit_maps(X[train], residual[train], session[train], scale, ridge, sessions)
                predicted = np.einsum("ni,nij->nj", _design(X[test], scale), maps[session[test]])
                squared += float(np.sum(((predicted - residual[test]) * w) ** 2))
            cv_error[float(ridge)] = squared / residual.size
        best = min(cv_error, key=cv_error.get)
        return cls(_fit_maps(X, residual, session, scale, best, sessions), scale, best, cv_error)

    @property
    def sessions(self) -> int:
        return len(self.maps)

    def correction(self, X: ArrayLike, session: ArrayLike) -> NDArray[np.float64]:
        """The wrench correction (n, 6) of each sample's engagement; the law's prediction plus it is the model."""
        X, session = np.asarray(X, np.float64), np.asarray(session)
        if X.ndim != 2 or X.shape[1] != 6 or session.shape != (len(X),):
            raise ValueError(f"X must be (n, 6) with session (n,), got {X.shape} and {session.shape}")
        if np.any(session < 0) or np.any(session >= self.sessions):
            raise ValueError(f"session indices must lie in [0, {self.sessions}), got {session.min()}..{session.max()}")
        return np.einsum("ni,nij->nj", _design(X, self.scale), self.maps[session.astype(np.int64)])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (the law's metadata)."""
        return {
            "model": "per session s: correction = maps[s].T @ [X / scale, 1] (N, N*m), ridge-shrunk towards the law",
            "ridge": self.ridge,
            "cv_error": {str(k): round(v, 6) for k, v in self.cv_error.items()},
            "scale": self.scale.tolist(),
            "maps": self.maps.tolist(),
        }

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any]) -> EngagementEffects:
        """Rebuild from :meth:`to_dict`'s record, checking its shapes."""
        maps, scale = np.asarray(raw["maps"], np.float64), np.asarray(raw["scale"], np.float64)
        if maps.ndim != 3 or maps.shape[1:] != (7, 6) or scale.shape != (6,) or np.any(scale <= 0.0):
            raise ValueError(f"engagement record: maps must be (sessions, 7, 6) and scale (6,) > 0, "
                             f"got {maps.shape} and {scale.shape}")
        cv = {float(k): float(v) for k, v in raw.get("cv_error", {}).items()}
        return cls(maps, scale, float(raw["ridge"]), cv)
