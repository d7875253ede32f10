"""Each engagement's own cup (per-session affine corrections): recovery, shrinkage, the record, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from suction_gym.sim.cup_law_engagement import EngagementEffects


def _sessions(rng: np.random.Generator, maps: np.ndarray, per_session: int, noise: float):
    session = np.repeat(np.arange(len(maps)), per_session)
    X = rng.normal(size=(len(session), 6)) * [2e-3, 2e-3, 4e-3, 0.1, 0.1, 0.02]
    scale = X.std(axis=0)
    design = np.hstack([X / scale, np.ones((len(X), 1))])
    residual = np.einsum("ni,nij->nj", design, maps[session]) + rng.normal(scale=noise, size=(len(X), 6))
    return X, residual, session


def test_recovers_each_sessions_affine_map() -> None:
    """Residuals made by a known per-session map: the fit finds each session's map and predicts new samples."""
    rng = np.random.default_rng(0)
    maps = rng.normal(size=(3, 7, 6))
    X, residual, session = _sessions(rng, maps, 200, noise=0.01)
    effects = EngagementEffects.fit(X, residual, session)
    assert effects.sessions == 3 and effects.ridge == min(effects.cv_error)  # little noise: the least shrinkage
    X_new, clean, session_new = _sessions(rng, maps, 20, noise=0.0)
    predicted = effects.correction(X_new, session_new)
    assert np.max(np.abs(predicted - clean)) < 0.05 * np.max(np.abs(clean))
    # another session's map does not predict this one's
    assert np.max(np.abs(effects.correction(X_new, (session_new + 1) % 3) - clean)) > 0.5


def test_pure_noise_is_shrunk_towards_the_law() -> None:
    """No session structure in the residual: cross-validation picks the strongest shrinkage of the grid."""
    rng = np.random.default_rng(1)
    X, _, session = _sessions(rng, np.zeros((4, 7, 6)), 30, noise=0.0)
    residual = rng.normal(size=X.shape)
    effects = EngagementEffects.fit(X, residual, session)
    assert effects.ridge == max(effects.cv_error)
    slopes = effects.maps[:, :6, :]
    assert np.sqrt(np.mean(slopes**2)) < 0.2  # near zero beside the residual's unit spread


def test_record_round_trip_and_bad_input() -> None:
    rng = np.random.default_rng(2)
    X, residual, session = _sessions(rng, rng.normal(size=(2, 7, 6)), 40, noise=0.1)
    effects = EngagementEffects.fit(X, residual, session)
    again = EngagementEffects.from_dict(effects.to_dict())
    np.testing.assert_array_equal(again.correction(X, session), effects.correction(X, session))
    bad_X = X.copy()
    bad_X[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        EngagementEffects.fit(bad_X, residual, session)
    with pytest.raises(ValueError, match="session"):
        EngagementEffects.fit(X, residual, session[:-1])
    with pytest.raises(ValueError, match="ridges"):
        EngagementEffects.fit(X, residual, session, ridges=(0.1, -1.0))
    with pytest.raises(ValueError, match=r"\[0, 2\)"):
        effects.correction(X[:2], np.array([0, 2]))
    with pytest.raises(ValueError, match="maps"):
        EngagementEffects.from_dict({**effects.to_dict(), "maps": [[0.0] * 6]})
