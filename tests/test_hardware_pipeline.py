"""The wrench pipeline means what the simulation's observation means; safety checks; rig configs."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the simulated env)
from suction_gym.config import ConfigError
from suction_gym.hardware.config import available_rigs, load_rig_config
from suction_gym.hardware.geometry import Pose, quat_normalize, rotvec_to_quat
from suction_gym.hardware.real.safety import (
    SafetyConfig,
    check_pose,
    limit_step,
    rate_limit,
    tilt_angle,
    wrench_level,
)
from suction_gym.hardware.real.wrench_pipeline import WrenchConfig, WrenchPipeline

SENSOR_IN_TOOL = (0.001, -0.002, 0.004, *rotvec_to_quat([0.0, 0.0, math.radians(45)]).tolist())
OFFSET = (0.35, -0.2, 0.5, 0.012, -0.008, 0.003)


def _to_sensor(tool_wrench: np.ndarray, sensor_in_tool: Pose) -> np.ndarray:
    """What a sensor mounted at sensor_in_tool reads for a tool-frame wrench (the inverse transform)."""
    R, p = sensor_in_tool.rotation, sensor_in_tool.position
    return np.concatenate([R.T @ tool_wrench[:3], R.T @ (tool_wrench[3:] - np.cross(p, tool_wrench[:3]))])


@pytest.fixture(scope="module")
def tilted_sim():
    """The simulated env a few steps into a tilt (a non-trivial wrench and orientation)."""
    env = gym.make("suction_gym/BlockTilt-v0", perturbation={"ft_noise_std": [0.0, 0.0]})
    env.reset(seed=0)
    for _ in range(12):
        env.step(np.array([0.3, 0.0, -0.1, 0.0, 0.4, 0.0]))
    yield env.unwrapped
    env.close()


def test_pipeline_reproduces_the_simulated_observation(tilted_sim) -> None:
    sim = tilted_sim
    cfg = sim.config.cup
    com_z = (cfg.mount_mass * cfg.adaptor_length / 2
             + cfg.lip_mass * (cfg.adaptor_length + cfg.neutral_length - 0.0015)) / (cfg.mount_mass + cfg.lip_mass)
    pipeline = WrenchPipeline(WrenchConfig(sensor_in_tool=SENSOR_IN_TOOL, tool_mass=cfg.mount_mass + cfg.lip_mass,
                                           tool_com=(0.0, 0.0, com_z), sensor_offset=OFFSET))
    raw_tool = -sim.data.sensordata[sim.ids.ft_sensor_adr:sim.ids.ft_sensor_adr + 6]
    reading = _to_sensor(raw_tool, Pose.from_values(SENSOR_IN_TOOL)) + np.array(OFFSET)
    _, quat = sim.scene.wrist_pose_task()
    expected = sim.scene.ft_wrench()
    assert np.linalg.norm(expected[:3]) > 0.5  # a real load, not a trivial zero
    np.testing.assert_allclose(pipeline.wrench(np.tile(reading, (10, 1)), quat), expected, atol=1e-9)


def test_host_bias_removes_an_offset_and_keeps_the_weight_compensated() -> None:
    rng = np.random.default_rng(0)
    cfg = WrenchConfig(sensor_in_tool=SENSOR_IN_TOOL, tool_mass=0.05, tool_com=(0.0, 0.0, 0.02))
    pipeline = WrenchPipeline(cfg)
    sensor = Pose.from_values(SENSOR_IN_TOOL)
    offset = np.array(OFFSET)
    tool_down = np.array([0.0, 1.0, 0.0, 0.0])
    tilted = quat_normalize([0.2, 0.95, 0.1, 0.05])

    def free_reading(quat: np.ndarray, n: int) -> np.ndarray:
        weight = pipeline.gravity_wrench(quat)  # the free tool reads its own weight
        return _to_sensor(weight, sensor) + offset + rng.normal(0, 1e-4, (n, 6))

    assert np.abs(pipeline.wrench(free_reading(tilted, 50), tilted)).max() > 0.1  # uncompensated offset
    pipeline.bias_from(free_reading(tool_down, 200), tool_down)
    np.testing.assert_allclose(pipeline.wrench(free_reading(tilted, 200), tilted), 0.0, atol=1e-4)
    # the box's own zeroing, taken tool-down: the weight comes back from the model
    pipeline.clear_bias()
    box_zero = free_reading(tool_down, 1).mean(axis=0)
    pipeline.bias_after_box_zeroing(tool_down)
    np.testing.assert_allclose(pipeline.wrench(free_reading(tilted, 200) - box_zero, tilted), 0.0, atol=1e-3)


def test_pipeline_rejects_bad_config() -> None:
    with pytest.raises(ValueError):
        WrenchConfig(sensor_in_tool=(0, 0, 0))
    with pytest.raises(ValueError):
        WrenchConfig(bias_mode="psychic")
    with pytest.raises(ValueError):
        WrenchPipeline(WrenchConfig()).wrench(np.zeros((0, 6)), [1, 0, 0, 0])


def test_workspace_box_and_tilt_cone() -> None:
    cfg = SafetyConfig(workspace_min=(-0.1, -0.1, 0.02), workspace_max=(0.2, 0.1, 0.25), tilt_cone_deg=60.0)
    down = np.array([0.0, 1.0, 0.0, 0.0])
    assert check_pose(cfg, [0.0, 0.0, 0.1], down) is None
    assert "box" in check_pose(cfg, [0.0, 0.0, 0.01], down)
    assert check_pose(cfg, [0.0, 0.0, 0.017], down, measured=True) is None  # the margin for measured poses
    tilted = rotvec_to_quat([0.0, math.radians(59), 0.0])
    assert check_pose(cfg, [0, 0, 0.1], _q(tilted, down)) is None
    assert math.degrees(tilt_angle(_q(rotvec_to_quat([0, math.radians(61), 0]), down))) == pytest.approx(61)
    assert "cone" in check_pose(cfg, [0, 0, 0.1], _q(rotvec_to_quat([math.radians(61), 0, 0]), down))
    assert "finite" in check_pose(cfg, [np.nan, 0, 0.1], down)


def _q(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from suction_gym.hardware.geometry import quat_mul

    return quat_mul(a, b)


def test_step_and_cycle_limits_scale_motion_down() -> None:
    cfg = SafetyConfig(max_step_translation=0.004, max_step_rotation=0.05, max_cycle_translation=0.001,
                       max_cycle_rotation=0.01)
    dp, dr, clamped = limit_step(cfg, [0.003, 0.0, 0.0], [0.0, 0.02, 0.0])
    assert not clamped and np.allclose(dp, [0.003, 0, 0])
    dp, dr, clamped = limit_step(cfg, [0.005, 0.005, 0.0], [0.0, 0.02, 0.0])
    assert clamped and np.linalg.norm(dp) == pytest.approx(0.004) and np.allclose(dr / np.linalg.norm(dr), [0, 1, 0])
    p, q, limited = rate_limit(cfg, [0, 0, 0], [1, 0, 0, 0], [0.01, 0, 0], rotvec_to_quat([0, 0, 0.001]))
    assert limited and np.linalg.norm(p) == pytest.approx(0.001)


def test_wrench_levels() -> None:
    cfg = SafetyConfig(force_hold=10, torque_hold=1, force_retreat=20, torque_retreat=2)
    assert wrench_level(cfg, [1, 2, 3, 0.1, 0, 0]) is None
    assert wrench_level(cfg, [0, 0, -12, 0, 0, 0]) == "hold"
    assert wrench_level(cfg, [0, 0, 0, 0, 1.5, 0]) == "hold"
    assert wrench_level(cfg, [0, 0, 25, 0, 0, 0]) == "retreat"
    assert wrench_level(cfg, [np.nan] * 6) == "hold"
    with pytest.raises(ValueError):
        SafetyConfig(force_hold=30, force_retreat=20)


def test_rig_configs_load_and_refuse_unknown_keys() -> None:
    assert "twin" in available_rigs()
    for name in available_rigs():
        rig = load_rig_config(name)
        assert rig.name == name
    template = Path(__file__).resolve().parent.parent / "configs" / "real" / "irb120.yaml"
    assert load_rig_config(template).name == "irb120"
    with pytest.raises(ConfigError, match="unknown key"):
        load_rig_config("twin", {"safety": {"workspace_mni": [0, 0, 0]}})
    with pytest.raises(ConfigError, match="unknown rig"):
        load_rig_config("no_such_rig")
    rig = load_rig_config("twin", {"egm": {"port": 7000}})
    assert rig.egm.port == 7000 and load_rig_config(rig, {"egm": {"port": 7001}}).egm.port == 7001
