"""The scene that owns the simulated truth, the effectors as classes and the self-applying perturbations."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.calibration.rig import CalibrationRig
from suction_gym.config import ConfigError
from suction_gym.mechanics.cup_kinematics import joints_to_displacement
from suction_gym.perturbations import PERTURBATION_KEYS, PERTURBATION_SPECS, Perturbation, describe_perturbations
from suction_gym.sim.effectors import EFFECTORS, PointFinger, SuctionCup, make_effector
from suction_gym.sim.scene import Scene
from suction_gym.tasks import load_task_config, make_task

ENV_ID = "suction_gym/BlockTilt-v0"


def test_every_perturbation_key_is_declared_once_with_range_and_documentation() -> None:
    assert set(PERTURBATION_SPECS) == {f.name for f in dataclasses.fields(Perturbation)}
    table = describe_perturbations()
    for key, spec in PERTURBATION_SPECS.items():
        assert spec.name == key and spec.doc and spec.low <= spec.high
        assert (spec.scene is None) != (spec.sensor is None), f"{key} must act on the scene or on the sensor"
        assert f"`{key}`" in table
    assert PERTURBATION_KEYS == tuple(PERTURBATION_SPECS)


@pytest.mark.parametrize(("key", "value", "shown"), [
    ("table_z_offset", 0.02, "[-0.01, 0.01] m"),
    ("mass_scale", 30.0, "[0.05, 20]"),
    ("pad_thickness", -0.001, "[0, 0.02] m"),
    ("ft_noise_std", (0.1, -1.0), "[0, 10]"),
])
def test_out_of_range_values_state_the_range(key: str, value: object, shown: str) -> None:
    with pytest.raises(ConfigError, match=key) as error:
        gym.make(ENV_ID, perturbation={key: value})
    assert shown in str(error.value)


def test_effector_factory_builds_each_class_and_refuses_unknown_names() -> None:
    config = load_task_config("light")
    assert EFFECTORS == {"suction_cup": SuctionCup, "point_finger": PointFinger}
    cup = make_effector("suction_cup", config, make_task(config))
    finger = make_effector("point_finger", config, make_task(config, effector="point_finger"))
    assert isinstance(cup, SuctionCup) and isinstance(finger, PointFinger)
    with pytest.raises(ValueError, match="effector must be one of"):
        make_effector("gripper", config, make_task(config))


def test_info_carries_the_contact_wrench_its_alias_and_the_true_cup_bend() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    u = env.unwrapped
    for _ in range(12):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, 0.0, 0.4, 0.0]))  # rotate the wrist: bend the cup
    assert info["seal_wrench"] is info["contact_wrench"]
    adr = u.ids.effector_qpos
    X = joints_to_displacement(u.data.qpos[adr:adr + 6], u.task.cup_neutral_length)
    assert info["cup_bend"] == pytest.approx(float(np.linalg.norm(X[3:5])), abs=1e-9)
    assert info["cup_bend"] > np.deg2rad(5.0)
    np.testing.assert_allclose(u.scene.cup_displacement(), X)
    finger = gym.make(ENV_ID, effector="point_finger")
    _, info = finger.reset(seed=0)
    assert info["cup_bend"] == 0.0 and finger.unwrapped.scene.cup_displacement() is None


def test_scene_place_without_engaging_leaves_the_block_flat_and_the_seal_off() -> None:
    env = gym.make(ENV_ID, perturbation={"table_z_offset": 0.002})
    env.reset(seed=0)
    scene: Scene = env.unwrapped.scene
    for _ in range(4):  # lift the light block by the sealed cup: it hangs off the table
        env.step(np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.0]))
    assert scene.edge_lift(scene.edge_points_world().tolist()) > 0.002
    wrist_before = scene.wrist_pose_task()[0]
    scene.place(wrist=False, engage=False)
    assert not scene.sealed() and abs(scene.object_angle()) < 1e-12
    edge = scene.edge_points_world().tolist()
    assert scene.edge_lift(edge) == pytest.approx(0.0, abs=1e-12) and scene.edge_slip(edge) == 0.0
    np.testing.assert_array_equal(scene.wrist_pose_task()[0], wrist_before)


def test_the_rig_and_the_env_share_the_scene_and_its_seal_check() -> None:
    rig = CalibrationRig("light")
    assert isinstance(rig.scene.effector, SuctionCup) and rig.scene.rig
    rig.engage()
    assert rig.scene.sealed()
    np.testing.assert_array_equal(rig.true_contact_wrench(), rig.scene.contact_wrench())
    # pulling far beyond the vacuum breaks the seal through the scene's check
    assert not rig.move_to(np.array([0.0, 0.0, -0.05, 0.0, 0.0, 0.0]))
    assert not rig.scene.sealed() and rig.scene.seal_broke


def test_the_point_finger_refuses_a_pad_before_changing_the_model() -> None:
    env = gym.make(ENV_ID, effector="point_finger")
    env.reset(seed=0)
    u = env.unwrapped
    table = u.model.geom_pos[u.ids.table_geom].copy()
    with pytest.raises(ConfigError, match="pad"):
        env.reset(options={"perturbation": {"pad_thickness": 0.004, "table_z_offset": 0.002}})
    np.testing.assert_array_equal(u.model.geom_pos[u.ids.table_geom], table)
