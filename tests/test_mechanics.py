"""The neutral conventions in suction_gym.mechanics: self-contained, and right against independent derivations."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from suction_gym.mechanics.contact import octagon_directions, tool_wrench_to_contact
from suction_gym.mechanics.rotations import (
    matrix_to_quat,
    matrix_to_rotvec,
    quat_mul,
    quat_slerp,
    quat_to_matrix,
    quat_to_rotvec,
    rotvec_to_matrix,
    rotvec_to_quat,
)
from suction_gym.mechanics.seal import ring_seal_limits


def test_mechanics_imports_neither_the_simulator_nor_the_env() -> None:
    code = ("import sys, suction_gym.mechanics.contact, suction_gym.mechanics.seal, "
            "suction_gym.mechanics.cup_kinematics, suction_gym.mechanics.rotations; "
            "bad = [m for m in sys.modules if m.startswith(('suction_gym.sim', 'suction_gym.envs', 'mujoco', "
            "'agents', 'suction_gym.hardware'))]; print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_tasks_no_longer_import_the_simulator() -> None:
    code = "import sys, suction_gym.tasks; bad = [m for m in sys.modules if m.startswith('suction_gym.sim')]; " \
           "print(bad); sys.exit(1 if bad else 0)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_rotation_family_agrees_with_scipy() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        r = rng.normal(size=3) * rng.uniform(0.0, 1.0)
        R = Rotation.from_rotvec(r)
        np.testing.assert_allclose(rotvec_to_matrix(r), R.as_matrix(), atol=1e-12)
        np.testing.assert_allclose(matrix_to_rotvec(R.as_matrix()), r, atol=1e-9)
        x, y, z, w = R.as_quat()
        q = np.array([w, x, y, z])
        np.testing.assert_allclose(quat_to_matrix(q), R.as_matrix(), atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(R.as_matrix())), R.as_matrix(), atol=1e-12)
        np.testing.assert_allclose(quat_to_rotvec(rotvec_to_quat(r)), r, atol=1e-12)
        r2 = rng.normal(size=3)
        product = quat_mul(rotvec_to_quat(r), rotvec_to_quat(r2))
        np.testing.assert_allclose(quat_to_matrix(product), (R * Rotation.from_rotvec(r2)).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(quat_slerp(rotvec_to_quat(np.zeros(3)), rotvec_to_quat(r), 0.5),
                                   rotvec_to_quat(0.5 * r), atol=1e-12)


def test_tool_wrench_to_contact_matches_an_independent_derivation() -> None:
    """Against the rig's former scipy implementation: negate, move to the rigid end, rotate into the contact."""
    rng = np.random.default_rng(1)
    t = np.array([0.0, 0.0, 0.025])
    for _ in range(10):
        reading = rng.normal(size=6)
        X = np.concatenate([rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.3])
        w = -reading
        torque_re = w[3:] - np.cross(t, w[:3])
        R = Rotation.from_rotvec(X[3:]).as_matrix()
        expected = np.concatenate([R @ w[:3], R @ torque_re + np.cross(X[:3], R @ w[:3])])
        np.testing.assert_allclose(tool_wrench_to_contact(reading, X, t), expected, atol=1e-12)


def test_octagon_is_inscribed_and_the_seal_uses_it() -> None:
    D = octagon_directions()
    assert D.shape == (8, 2)
    np.testing.assert_allclose(np.linalg.norm(D, axis=1), 1.0)
    angles = np.sort(np.mod(np.arctan2(D[:, 0], D[:, 1]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(angles), np.pi / 4, atol=1e-12)
    limits = ring_seal_limits(12.0, 0.0125, 0.8)
    # shear rows: directions over (mu cos(pi/8)), in the octagon's order
    np.testing.assert_allclose(limits.A[1:9, :2] * 0.8 * np.cos(np.pi / 8), D, atol=1e-12)
