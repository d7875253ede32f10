"""The simulated calibration rig (paper Sec. 7.2): poses, wrench conversion, slips, data sets."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from suction_gym.calibration.dataset import CalibrationDataset
from suction_gym.calibration.rig import (
    CalibrationRig,
    RigConfig,
    collect_calibration,
    sample_displacements,
)
from suction_gym.config import ConfigError, from_dict
from suction_gym.mechanics.contact import tool_wrench_to_contact


@pytest.fixture(scope="module")
def rig() -> CalibrationRig:
    return CalibrationRig("light")


def test_sampled_displacements_stay_in_range() -> None:
    config = RigConfig()
    X = sample_displacements(config, 4000, np.random.default_rng(0))
    assert X.shape == (4000, 6)
    assert np.all((X[:, 2] >= config.pz_range[0]) & (X[:, 2] <= config.pz_range[1]))
    assert np.all(np.abs(X[:, :2]) <= config.lateral_max)
    bend = np.linalg.norm(X[:, 3:5], axis=1)
    assert bend.max() <= np.deg2rad(config.max_bend_deg) + 1e-12
    assert np.all(np.abs(X[:, 5]) <= config.max_twist)
    pure = np.all(X[:, 3:] == 0.0, axis=1).mean()
    assert abs(pure - config.translation_only_fraction) < 0.05


def test_wrist_pose_puts_the_rigid_end_at_the_commanded_displacement(rig: CalibrationRig) -> None:
    X = np.array([0.002, -0.001, -0.012, 0.25, -0.15, 0.01])
    position, quat = rig.wrist_pose(X)
    rotation = np.zeros(9)
    import mujoco

    mujoco.mju_quat2Mat(rotation, quat)
    rotation = rotation.reshape(3, 3)
    rigid_end = position + rotation @ rig.task.tool_from_rigid_end
    contact_rotation = rig.task.world_from_task @ np.diag([1.0, -1.0, -1.0])
    p = contact_rotation.T @ (rigid_end - np.asarray(rig.config.rig_point))
    from scipy.spatial.transform import Rotation

    r = Rotation.from_matrix(contact_rotation.T @ rotation).as_rotvec()
    np.testing.assert_allclose(np.concatenate([p, r]), X, atol=1e-12)


def test_converted_reading_matches_the_lip_wrench() -> None:
    """f_c = R f, tau_c = R tau + p x (R f) on the negated reading gives the seal's wrench."""
    # moves of 0.2 s: a 14 degree bend in the default 60 ms loads the lip with ~30 N·mm of
    # joint damping, which breaks the seal on the way (docs/cup_law.md)
    rig = CalibrationRig("light", config=RigConfig(move_time=0.2))
    rig.engage()
    for X in ([0.002, -0.001, -0.008, 0.2, -0.1, 0.01], [0.0, 0.0, -0.014, 0.0, 0.0, 0.0],
              [-0.0015, 0.002, -0.0095, -0.1, 0.25, 0.0]):
        X = np.asarray(X)
        assert rig.move_to(X), "the seal broke at a moderate displacement"
        reading = rig.sensor.true_wrench(rig.data, rig.ids)
        W = tool_wrench_to_contact(reading, X, rig.task.tool_from_rigid_end)
        truth = rig.true_contact_wrench()
        np.testing.assert_allclose(W[:3], truth[:3], atol=0.02)  # N
        np.testing.assert_allclose(W[3:], truth[3:], atol=5e-4)  # N m
        # the rig knows only the commanded pose; the soft seal lets the lip deviate a little
        error = rig.true_displacement() - X
        assert np.abs(error[:3]).max() < 2e-4 and np.abs(error[3:]).max() < np.deg2rad(1.0)


def test_pushing_reads_positive_normal_force(rig: CalibrationRig) -> None:
    rig.engage()
    assert rig.move_to([0.0, 0.0, -0.0075, 0.0, 0.0, 0.0])
    W = tool_wrench_to_contact(rig.sensor.true_wrench(rig.data, rig.ids), [0, 0, -0.0075, 0, 0, 0],
                               rig.task.tool_from_rigid_end)
    assert W[2] > 1.0  # compressed beyond the 8.9 mm neutral length: the cup pushes (Fz > 0)
    assert rig.move_to([0.0, 0.0, -0.014, 0.0, 0.0, 0.0])
    W = tool_wrench_to_contact(rig.sensor.true_wrench(rig.data, rig.ids), [0, 0, -0.014, 0, 0, 0],
                               rig.task.tool_from_rigid_end)
    assert W[2] < -1.0  # stretched: it pulls


def test_a_large_pull_breaks_the_seal_and_engage_restores_it(rig: CalibrationRig) -> None:
    rig.engage()
    assert not rig.move_to([0.0, 0.0, -0.035, 0.0, 0.0, 0.0]), "26 mm of stretch should break the seal"
    assert rig._seal_broken and not rig.data.eq_active[rig.ids.seal_eq]
    rig.engage()
    assert not rig._seal_broken and rig.data.eq_active[rig.ids.seal_eq]
    assert rig.move_to(rig.neutral)


def test_slip_check_uses_the_per_axis_thresholds(rig: CalibrationRig) -> None:
    before = np.zeros(6)
    assert not rig._slipped(before, np.array([0.4, -0.4, 1.9, 0.07, -0.07, 0.02]))
    assert rig._slipped(before, np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert rig._slipped(before, np.array([0.0, 0.0, 2.1, 0.0, 0.0, 0.0]))
    assert rig._slipped(before, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.031]))


def test_collect_counts_and_determinism() -> None:
    config = RigConfig(n_samples=30, seed=3)
    first = CalibrationRig("light", config=config).collect(progress=False)
    second = CalibrationRig("light", config=config).collect(progress=False)
    assert len(first) == 30
    assert np.array_equal(first.X, second.X) and np.array_equal(first.W, second.W), \
        "the rig must be deterministic under a seed"
    assert {k: v for k, v in first.metadata.items() if k != "wall_time_s"} == \
        {k: v for k, v in second.metadata.items() if k != "wall_time_s"}
    meta = first.metadata
    assert meta["n_attempts"] == meta["n_samples"] + meta["n_discarded"]
    assert meta["n_discarded"] == meta["n_discarded_slip"] + meta["n_discarded_seal"]
    assert meta["seed"] == 3 and meta["source"] == "simulated_rig"
    assert meta["noise"]["force_std_N"] == pytest.approx(0.04)
    assert set(meta["ranges"]) >= {"pz_m", "lateral_max_m", "max_bend_rad"}
    # the stored X are commanded displacements from the sampling ranges
    assert np.all((first.X[:, 2] >= config.pz_range[0]) & (first.X[:, 2] <= config.pz_range[1]))
    other = CalibrationRig("light", config=dataclasses.replace(config, seed=4)).collect(progress=False)
    assert not np.array_equal(first.X, other.X)


def test_collected_wrenches_follow_the_cup_law() -> None:
    """The data set's W, from noisy averaged readings, match the simulated cup's law."""
    from suction_gym.sim.cup_law import CupLaw

    dataset = CalibrationRig("light", config=RigConfig(n_samples=40, seed=1)).collect(progress=False)
    law = CupLaw.default().contact_wrench(dataset.X)
    error = np.abs(dataset.W - law)
    assert np.median(error[:, :3]) < 0.15  # N
    assert np.median(error[:, 3:]) < 2e-3  # N m


def test_saved_data_set_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "rig.npz"
    dataset = collect_calibration(n_samples=10, seed=2, out=path, progress=False)
    assert CalibrationDataset.load(path) == dataset


def test_rig_config_refuses_unknown_keys_and_bad_values() -> None:
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(RigConfig, {"n_sample": 10})
    with pytest.raises(ConfigError):
        RigConfig(pz_range=(-0.007, -0.02))
    with pytest.raises(ConfigError):
        RigConfig(n_samples=0)


def test_calibrate_script_writes_a_data_set(tmp_path: Path) -> None:
    from suction_gym.cli.calibrate import main

    out = tmp_path / "cal.npz"
    assert main(["--samples", "8", "--seed", "5", "--out", str(out), "--no-progress"]) == 0
    dataset = CalibrationDataset.load(out)
    assert len(dataset) == 8 and dataset.metadata["seed"] == 5


@pytest.mark.slow
def test_two_thousand_samples() -> None:
    """The paper's data set size in one run: every sample finite (the rig's speed: scripts/calibrate.py prints it)."""
    dataset = CalibrationRig("light", config=RigConfig(n_samples=2000, seed=0)).collect(progress=False)
    assert len(dataset) == 2000
    assert np.all(np.isfinite(dataset.X)) and np.all(np.isfinite(dataset.W))
