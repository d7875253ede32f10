"""The rig's share of the calibration data: sessions from the sample order, offsets and lever, the joint fit."""

from __future__ import annotations

import numpy as np
import pytest

from suction_gym.calibration.real_data import default_real_data_path, load_real_calibration
from suction_gym.sim.cup_law import CupLaw
from suction_gym.sim.cup_law_rig import RigBias, find_sessions, level_split, neutral_checks

MM = 1e-3


def _sweeps(levels_per_sweep: list[list[float]], per_level: int, seed: int = 0) -> np.ndarray:
    """Displacements recorded as the rig does: per level a neutral check, then sheared/bent poses."""
    rng = np.random.default_rng(seed)
    rows = []
    for sweep in levels_per_sweep:
        for pz in sweep:
            rows.append([0.0, 0.0, pz * MM, 0.0, 0.0, 0.0])
            for _ in range(per_level):
                rows.append([*rng.uniform(-1e-3, 1e-3, 2), pz * MM, *rng.uniform(-0.1, 0.1, 3)])
    return np.array(rows)


def test_sessions_are_the_sweeps() -> None:
    down = [-8.0, -10.0, -12.0, -14.0, -16.0]
    X = _sweeps([down, down, [-9.0, -11.0, -13.0, -15.0]], per_level=9)
    session = find_sessions(X)
    # 50 samples per full sweep, 40 in the last; a new session where pz goes back up
    assert list(np.flatnonzero(np.diff(session)) + 1) == [50, 100]
    assert session[0] == 0 and session[-1] == 2
    assert neutral_checks(X).sum() == 14
    # a short sweep is merged with the next one
    X_short = _sweeps([down, [-8.0, -10.0], down], per_level=9)
    assert list(np.flatnonzero(np.diff(find_sessions(X_short))) + 1) == [50]
    with pytest.raises(ValueError, match="shape"):
        find_sessions(np.zeros((4, 5)))


def test_level_split_holds_out_whole_levels() -> None:
    X = _sweeps([[-8.0, -8.5, -9.0, -9.5, -10.0, -10.5, -11.0]], per_level=3)
    train, test = level_split(X)
    assert len(np.intersect1d(train, test)) == 0 and len(train) + len(test) == len(X)
    held = set(np.round(X[test, 2] / MM, 3))
    assert held == {-10.5, -9.0}  # every 3rd level, from the second lowest
    assert not held & set(np.round(X[train, 2] / MM, 3))


def test_rig_bias_adds_removes_and_round_trips() -> None:
    rng = np.random.default_rng(1)
    offsets = rng.normal(size=(3, 6)) * [0.1, 0.1, 0.0, 0.02, 0.02, 0.005]
    lever = np.array([0.2e-3, -0.3e-3, -3.0e-3])
    session = np.repeat([0, 1, 2], [5, 7, 4])
    rig = RigBias.from_sessions(session, offsets, lever)
    assert rig.session_starts == (0, 5, 12) and rig.sessions == 3
    np.testing.assert_array_equal(rig.session_of(16), session)
    W = rng.normal(size=(16, 6)) * [1, 1, 5, 0.01, 0.01, 0.002]
    share = rig.rig_wrench(W)
    np.testing.assert_allclose(share[:, :3], offsets[session][:, :3])
    np.testing.assert_allclose(share[:, 3:], offsets[session][:, 3:] + np.cross(lever, W[:, :3]))
    np.testing.assert_allclose(rig.remove(W) + share, W, atol=1e-15)
    assert RigBias.from_dict(rig.to_dict()) == rig


def test_rig_bias_rejects_bad_records() -> None:
    good = {"session_starts": [0, 4], "offsets": [[0.0] * 6, [0.0] * 6], "lever": [0.0, 0.0, 0.0]}
    cases = {
        "start at 0": {**good, "session_starts": [1, 4]},
        "one per session": {**good, "offsets": [[0.0] * 6]},
        "3 numbers": {**good, "lever": [0.0, 0.0]},
        "finite": {**good, "lever": [0.0, float("nan"), 0.0]},
        "lacks": {k: v for k, v in good.items() if k != "lever"},
    }
    for message, raw in cases.items():
        with pytest.raises(ValueError, match=message):
            RigBias.from_dict(raw)
    rig = RigBias.from_dict(good)
    with pytest.raises(ValueError, match="last session starts"):
        rig.session_of(3)
    with pytest.raises(ValueError, match="shape"):
        rig.remove(np.zeros((6, 5)))


def test_knn_can_keep_its_neighbours_out_of_the_query_session() -> None:
    """The session-aware k-NN: neighbours from other sessions only, so a session's own bias stays unseen."""
    from suction_gym.sim.cup_law_fit import knn_local_linear

    rng = np.random.default_rng(3)
    group = np.repeat(np.arange(4), 100)
    X = np.zeros((400, 6))
    X[:, 2] = group + rng.uniform(0.0, 1.0, 400)  # each session sweeps its own compressions, as the rig did
    bias = np.array([0.0, 0.0, 0.0, 5.0])[group]  # session 3 reads 5 more, whatever the pose
    W = np.column_stack([2.0 * X[:, 2] + bias])
    train, test = np.arange(0, 400, 2), np.arange(1, 400, 2)
    shared = knn_local_linear(X[train], W[train], X[test], k=30)
    apart = knn_local_linear(X[train], W[train], X[test], k=30, group_train=group[train], group_test=group[test])
    in_three = group[test] == 3
    assert np.median(shared[in_three, 0] - (W[test][in_three, 0] - 5.0)) > 4.0  # same-session neighbours carry it
    assert np.abs(np.median(apart[in_three, 0] - (W[test][in_three, 0] - 5.0))) < 0.5  # other sessions' do not
    with pytest.raises(ValueError, match="both"):
        knn_local_linear(X[train], W[train], X[test], group_train=group[train])
    with pytest.raises(ValueError, match="outside group"):
        knn_local_linear(X[:40], W[:40], X[40:42], k=30, group_train=np.arange(40) % 2, group_test=np.ones(2))


requires_data = pytest.mark.skipif(
    default_real_data_path() is None, reason="real cup data not on this machine"
)


@requires_data
@pytest.mark.slow
def test_joint_fit_recovers_a_known_rig() -> None:
    """Wrenches made by the committed law plus a known rig share: the joint fit finds that share."""
    from suction_gym.sim import cup_law_fit

    X, _ = load_real_calibration(default_real_data_path())
    session = find_sessions(X)
    rng = np.random.default_rng(7)
    offsets = rng.normal(size=(session.max() + 1, 6)) * [0.1, 0.1, 0.0, 0.015, 0.015, 0.002]
    lever = np.array([0.3e-3, -0.2e-3, -3.0e-3])
    cup = CupLaw.default().contact_wrench(X)
    rig = RigBias.from_sessions(session, offsets, lever)
    measured = cup + offsets[session]
    measured[:, 3:] += np.cross(lever, measured[:, :3])
    q = cup_law_fit.displacement_to_joints(X, cup_law_fit.CUP_NEUTRAL_LENGTH)
    fit = cup_law_fit.fit_law(q, measured, CupLaw.default().torsion_stiffness, budget=28, session=session)
    found = RigBias.from_sessions(session, fit.offsets, fit.lever)
    np.testing.assert_allclose(found.lever, lever, atol=0.3e-3)
    axes = [0, 1, 3, 4, 5]
    error = np.abs(np.asarray(found.offsets)[:, axes] - offsets[:, axes])
    assert np.all(error <= [0.03, 0.03, 2e-3, 2e-3, 1e-3]), error
    assert rig.sessions == found.sessions
