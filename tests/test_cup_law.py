"""The cup law: MuJoCo applies exactly the numpy law; sign, nonlinearity, coupling, passivity; real data."""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from suction_gym.calibration.real_data import default_real_data_path, load_real_calibration
from suction_gym.mechanics.cup_kinematics import CUP_NEUTRAL_LENGTH, joints_to_displacement
from suction_gym.sim.cup_law import DEFAULT_PARAMS_PATH, CupLaw, holdout_split, nrmse
from suction_gym.sim.cup_law_rig import AXES, RigBias, find_sessions

MM = 1e-3
JOINTS = ("cup_sx", "cup_sy", "cup_sz", "cup_ax", "cup_ay", "cup_az")
#: Stated bounds on the real data's 20 % hold-out (seed 0), per-axis NRMSE, against the
#: measured forces (as before the rig's share was separated: forces no worse).
RAW_FORCE_BOUNDS = {"Fx": 0.45, "Fy": 0.40, "Fz": 0.22}
#: Stated bounds against the wrenches less the rig's share (docs/cup_law.md): per-axis
#: NRMSE, their mean, and the torques' RMSE in N·mm. The hold-outs reach Tx 0.456/0.475,
#: Ty 0.552/0.595, 3.1–3.8 N·mm (random / compression levels); the law without rig terms
#: was at 9.6 and 16.9 N·mm.
BIAS_REMOVED_BOUNDS = {"Fx": 0.42, "Fy": 0.38, "Fz": 0.20, "Tx": 0.48, "Ty": 0.60, "Tz": 0.40}
BIAS_REMOVED_MEAN_BOUND = 0.42
TORQUE_RMSE_BOUND = 3.8  # N·mm, Tx and Ty


@pytest.fixture(scope="module")
def law() -> CupLaw:
    return CupLaw.default()


def _cup_spec() -> mujoco.MjSpec:
    """A fixed mount and a lip body with slides x, y, z then hinges x, y, z at the lip centre."""
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, 0.0, 0.0]
    mount = spec.worldbody.add_body(name="mount")
    lip = mount.add_body(name="lip", pos=[0.0, 0.0, CUP_NEUTRAL_LENGTH])
    lip.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.005, 0.0, 0.0], mass=0.01)
    axes = np.eye(3)
    for i, name in enumerate(JOINTS):
        kind = mujoco.mjtJoint.mjJNT_SLIDE if i < 3 else mujoco.mjtJoint.mjJNT_HINGE
        lip.add_joint(name=name, type=kind, axis=axes[i % 3])
    return spec


def _random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    """Joint positions over and beyond the data's range, through every dead band."""
    low = np.array([-6 * MM, -6 * MM, -3 * MM, -0.6, -0.6, -0.15])
    high = np.array([6 * MM, 6 * MM, 14 * MM, 0.6, 0.6, 0.15])
    return rng.uniform(low, high, size=(n, 6))


def test_mujoco_applies_the_law(law: CupLaw) -> None:
    spec = _cup_spec()
    names = law.add_to_spec(spec, list(JOINTS))
    model = spec.compile()
    data = mujoco.MjData(model)
    assert model.ntendon == len(names) == len(law.all_tendons) <= 40
    assert np.all(model.tendon_stiffnesspoly == 0.0) and np.all(model.tendon_springyield == 0.0)
    rng = np.random.default_rng(1)
    for q in _random_q(rng, 200):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qfrc_passive, law.joint_forces(q), rtol=0.0, atol=1e-9)
    data.qpos[:] = 0.0
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_passive, 0.0, atol=1e-9)


def test_equilibrium_with_the_contact_wrench(law: CupLaw) -> None:
    """The object's wrench -W on the lip balances the tendons: qfrc_passive = J^T W."""
    spec = _cup_spec()
    law.add_to_spec(spec, list(JOINTS))
    model = spec.compile()
    data = mujoco.MjData(model)
    lip = model.body("lip").id
    rng = np.random.default_rng(2)
    for q in _random_q(rng, 50):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        rotation = data.xmat[lip].reshape(3, 3)
        np.testing.assert_allclose(rotation, Rotation.from_euler("XYZ", q[3:]).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(data.xpos[lip], q[:3] + [0.0, 0.0, CUP_NEUTRAL_LENGTH], atol=1e-12)
        wrench = law.contact_wrench(joints_to_displacement(q))
        applied = np.zeros(model.nv)
        mujoco.mj_applyFT(
            model, data, -rotation @ wrench[:3], -rotation @ wrench[3:], data.xpos[lip], lip, applied
        )
        np.testing.assert_allclose(data.qfrc_passive + applied, 0.0, atol=1e-9)


def _axial(law: CupLaw, pz: float) -> np.ndarray:
    return law.contact_wrench(np.array([0.0, 0.0, pz, 0.0, 0.0, 0.0]))


def test_rest_compression_and_extension(law: CupLaw) -> None:
    np.testing.assert_allclose(_axial(law, -law.neutral_length), 0.0, atol=1e-12)
    np.testing.assert_allclose(law.joint_forces(np.zeros(6)), 0.0, atol=1e-12)
    for pz in (-7.0 * MM, -8.0 * MM):  # compressed: the cup pushes the object
        assert _axial(law, pz)[2] > 1.0
    for pz in (-10.0 * MM, -15.0 * MM, -21.0 * MM):  # stretched: it pulls
        assert _axial(law, pz)[2] < -1.0
    # the data's shape: about +16.8 N at -7 mm, +4.9 at -8, -2.6 at -10, -9.9 at -22
    assert 10.0 < _axial(law, -7.0 * MM)[2] < 22.0
    assert -4.0 < _axial(law, -10.0 * MM)[2] < -1.5


def test_nonlinear_bottoming_out(law: CupLaw) -> None:
    q_compressed = np.array([0.0, 0.0, -1.5 * MM, 0.0, 0.0, 0.0])
    q_extended = np.array([0.0, 0.0, 8.0 * MM, 0.0, 0.0, 0.0])
    k_compressed = law.stiffness_matrix(q_compressed)[2, 2]
    k_extended = law.stiffness_matrix(q_extended)[2, 2]
    assert k_compressed > 2.0 * k_extended
    # the same from finite differences of the force
    step = 0.1 * MM
    dz = np.array([0.0, 0.0, step, 0.0, 0.0, 0.0])
    fd = [
        -(law.joint_forces(q + dz)[2] - law.joint_forces(q - dz)[2]) / (2 * step)
        for q in (q_compressed, q_extended)
    ]
    assert fd[0] > 2.0 * fd[1] > 0.0


def test_shear_and_bending_are_coupled(law: CupLaw) -> None:
    shift = law.joint_forces(np.array([1.0 * MM, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert abs(shift[4]) > 1e-3  # a 1 mm lateral shift of the lip loads the y hinge (N·m)
    stiffness = law.stiffness_matrix(np.zeros(6))
    correlation = stiffness[0, 4] / np.sqrt(stiffness[0, 0] * stiffness[4, 4])
    assert abs(correlation) > 0.1
    # and the coupling changes with compression: the law is not a sum of 1-D springs
    compressed = law.stiffness_matrix(np.array([0.0, 0.0, -1.5 * MM, 0.0, 0.0, 0.0]))
    assert compressed[4, 4] > 2.0 * stiffness[4, 4]


def test_passive_and_conservative(law: CupLaw) -> None:
    assert all(t.stiffness >= 0.0 for t in law.all_tendons)
    rng = np.random.default_rng(3)
    for hessian in law.stiffness_matrix(_random_q(rng, 100)):
        assert np.linalg.eigvalsh(hessian).min() > -1e-9
    # work around a closed loop through the nonlinear region vanishes
    corners = _random_q(rng, 6)
    loop = np.vstack([corners, corners[:1]])
    path = np.concatenate(
        [np.linspace(a, b, 4000, endpoint=False) for a, b in zip(loop[:-1], loop[1:], strict=True)]
    )
    path = np.vstack([path, path[:1]])
    forces = law.joint_forces(path)
    segments = np.diff(path, axis=0)
    work = np.sum(0.5 * (forces[1:] + forces[:-1]) * segments)
    scale = np.sum(np.abs(forces[1:] * segments))
    assert abs(work) < 1e-3 * scale


def test_stiffness_scaled(law: CupLaw) -> None:
    q = _random_q(np.random.default_rng(4), 20)
    softer = law.stiffness_scaled(0.7)
    np.testing.assert_allclose(softer.joint_forces(q), 0.7 * law.joint_forces(q), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(softer.joint_forces(np.zeros(6)), 0.0, atol=1e-12)
    assert softer.torsion_stiffness == pytest.approx(0.7 * law.torsion_stiffness)
    with pytest.raises(ValueError, match="scale"):
        law.stiffness_scaled(-1.0)


def test_single_and_batch_agree(law: CupLaw) -> None:
    q = _random_q(np.random.default_rng(5), 5)
    batch = law.joint_forces(q)
    for row, expected in zip(q, batch, strict=True):
        np.testing.assert_allclose(law.joint_forces(row), expected, rtol=1e-12, atol=1e-15)
    X = joints_to_displacement(q)
    np.testing.assert_allclose(law.contact_wrench(X)[2], law.contact_wrench(X[2]), atol=1e-15)
    with pytest.raises(ValueError, match="shape"):
        law.joint_forces(np.zeros(5))


def test_json_round_trip_and_validation(law: CupLaw, tmp_path: Path) -> None:
    raw = json.loads(DEFAULT_PARAMS_PATH.read_text())
    assert CupLaw.from_dict(raw) == law
    assert CupLaw.from_dict(law.to_dict()) == law

    def broken(edit) -> dict:
        bad = copy.deepcopy(raw)
        edit(bad)
        return bad

    cases = {
        "missing keys": lambda r: r.pop("tendons"),
        "unknown keys": lambda r: r.update(extra=1),
        "stiffness must be finite and >= 0": lambda r: r["tendons"][0].update(stiffness=-1.0),
        "list of 6 numbers": lambda r: r["tendons"][0].update(coef=[1.0, 0.0]),
        "lo <= hi": lambda r: r["tendons"][0].update(springlength=[0.01, 0.0]),
        "sentinel": lambda r: r["tendons"][0].update(springlength=[-1.0, -1.0]),
        "must be a number": lambda r: r["tendons"][1].update(stiffness="stiff"),
        "neutral length": lambda r: r.update(neutral_length=0.0),
        "format": lambda r: r.update(format="other"),
    }
    for message, edit in cases.items():
        with pytest.raises(ValueError, match=message):
            CupLaw.from_dict(broken(edit))
    path = tmp_path / "law.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="cannot read cup law file"):
        CupLaw.from_json(path)


def test_add_to_spec_checks_joints(law: CupLaw) -> None:
    with pytest.raises(ValueError, match="6 joint names"):
        law.add_to_spec(_cup_spec(), list(JOINTS[:5]))
    with pytest.raises(ValueError, match="no joint named"):
        law.add_to_spec(_cup_spec(), [*JOINTS[:5], "missing"])


def test_stiffness_stays_simulable(law: CupLaw) -> None:
    """Along any joint, stiffness with every tendon engaged: <= 2e4 N/m and <= 2 N·m/rad."""
    bound = np.sum([t.stiffness * np.square(t.coef) for t in law.all_tendons], axis=0)
    assert np.all(bound[:3] <= 2e4) and np.all(bound[3:] <= 2.0)


requires_data = pytest.mark.skipif(
    default_real_data_path() is None, reason="real cup data not on this machine"
)


def _real_data_and_rig(law: CupLaw) -> tuple[np.ndarray, np.ndarray, RigBias]:
    path = default_real_data_path()
    assert law.metadata["data_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    X, W = load_real_calibration(path)
    rig = RigBias.from_dict(law.metadata["rig"])
    # the law was fitted with the sessions that the file's sample order shows
    starts = (0, *(int(i) for i in np.flatnonzero(np.diff(find_sessions(X))) + 1))
    assert rig.session_starts == starts
    return X, W, rig


@requires_data
def test_reproduces_the_real_data(law: CupLaw) -> None:
    """Forces against the measured data; everything against the data less the rig's share."""
    X, W, rig = _real_data_and_rig(law)
    _, test = holdout_split(len(X), 0.2, 0)
    predicted = law.contact_wrench(X[test])
    raw = dict(zip(AXES, nrmse(predicted, W[test]), strict=True))
    for axis, bound in RAW_FORCE_BOUNDS.items():
        assert raw[axis] < bound, f"{axis}: NRMSE {raw[axis]:.3f} >= {bound} against the measured wrenches"
    cup = rig.remove(W)[test]
    removed = dict(zip(AXES, nrmse(predicted, cup), strict=True))
    for axis, bound in BIAS_REMOVED_BOUNDS.items():
        assert removed[axis] < bound, f"{axis}: NRMSE {removed[axis]:.3f} >= {bound} with the rig's share removed"
    assert np.mean(list(removed.values())) < BIAS_REMOVED_MEAN_BOUND
    # the honest figures, fitted on the training part and scored on the rest, as the fit recorded them
    for split in ("holdout", "holdout_levels"):
        record = law.metadata[split]
        scores, rmse = record["nrmse_bias_removed"], record["rmse_bias_removed"]["tendon law"]
        for axis, bound in BIAS_REMOVED_BOUNDS.items():
            assert scores["tendon law"][axis] < bound, f"{split} {axis}: {scores['tendon law'][axis]} >= {bound}"
        assert rmse["Tx"] < TORQUE_RMSE_BOUND and rmse["Ty"] < TORQUE_RMSE_BOUND
        law_mean = np.mean(list(scores["tendon law"].values()))
        assert law_mean < np.mean(list(scores["global affine"].values())) - 0.1
        for axis in ("Fx", "Fy", "Fz"):
            assert record["nrmse_raw"]["tendon law"][axis] < RAW_FORCE_BOUNDS[axis]
        # the session-aware comparison: the law explains the torques better than a k-NN whose
        # neighbours come from other sessions, and such a k-NN finds nothing left in its residual
        others = scores["k-NN (k=30), other sessions"]
        residual_others = scores["law + k-NN of its residual, other sessions"]
        for axis in ("Tx", "Ty"):
            assert scores["tendon law"][axis] < others[axis] - 0.05, f"{split} {axis}"
            assert residual_others[axis] > scores["tendon law"][axis] - 0.01, f"{split} {axis}"
        # with the k-NN's own information (the session's training samples), the law plus each engagement's
        # affine correction explains the torques at least as well as the k-NN, and the forces no worse than the law
        engaged = scores["law + engagement (per-session affine)"]
        for axis in ("Tx", "Ty"):
            assert engaged[axis] <= scores["k-NN (k=30)"][axis], f"{split} {axis}: {engaged[axis]}"
        for axis in ("Fx", "Fy", "Fz"):
            assert engaged[axis] <= scores["tendon law"][axis], f"{split} {axis}: {engaged[axis]}"
    # the committed engagement record: applied to the whole file it explains the cup's torques better than the law
    from suction_gym.sim.cup_law_engagement import EngagementEffects

    engagement = EngagementEffects.from_dict(law.metadata["engagement"])
    session = find_sessions(X)
    assert engagement.sessions == rig.sessions
    cup_all = rig.remove(W)
    alone = nrmse(law.contact_wrench(X), cup_all)
    corrected = nrmse(law.contact_wrench(X) + engagement.correction(X, session), cup_all)
    assert np.all(corrected[3:5] < alone[3:5] - 0.03)


@requires_data
@pytest.mark.slow
def test_fit_holdout() -> None:
    """Refit law and rig on 80 % with the fit's procedure and score the untouched 20 %."""
    from suction_gym.mechanics.cup_kinematics import displacement_to_joints, joint_forces_from_wrench
    from suction_gym.sim import cup_law_fit

    X, W = load_real_calibration(default_real_data_path())
    q = displacement_to_joints(X)
    session = find_sessions(X)
    torsion, _, _ = cup_law_fit.estimate_torsion(q, joint_forces_from_wrench(q, W), session)
    train, test = holdout_split(len(X), 0.2, 0)
    scale = cup_law_fit.bias_free_scale(X[train], W[train], session[train])
    fit = cup_law_fit.fit_law(q[train], W[train], torsion, budget=28, session=session[train], scale=scale)
    fitted = cup_law_fit.to_cup_law(fit, {})
    cup = RigBias.from_sessions(session, fit.offsets, fit.lever).remove(W)
    errors = dict(zip(AXES, nrmse(fitted.contact_wrench(X[test]), cup[test]), strict=True))
    for axis, bound in BIAS_REMOVED_BOUNDS.items():
        assert errors[axis] < bound, f"{axis}: NRMSE {errors[axis]:.3f} >= {bound}"
    raw = dict(zip(AXES, nrmse(fitted.contact_wrench(X[test]), W[test]), strict=True))
    for axis, bound in RAW_FORCE_BOUNDS.items():
        assert raw[axis] < bound
    assert len(fitted.all_tendons) <= 40
