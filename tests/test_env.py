"""Behaviour of suction_gym/BlockTilt-v0: API, determinism, bad input, seal, sensor."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.config import ConfigError
from suction_gym.mechanics.cup_kinematics import joints_to_displacement
from suction_gym.spaces import OBS_SLICES

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"ft_noise_std": [0.0, 0.0]}


def _state(env: gym.Env) -> tuple[np.ndarray, ...]:
    d = env.unwrapped.data
    return d.qpos.copy(), d.qvel.copy(), d.mocap_pos.copy(), d.mocap_quat.copy(), np.array([d.time])


def _hold_still(env: gym.Env, steps: int) -> tuple[np.ndarray, dict]:
    obs, info = None, {}
    for _ in range(steps):
        obs, _, terminated, _, info = env.step(np.zeros(6))
        if terminated:
            break
    return obs, info


def test_gymnasium_and_sb3_env_checkers_pass() -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_make_exposes_mujoco_env_and_frozen_task() -> None:
    env = gym.make(ENV_ID, task="heavy", finger_offset=0.005, tilt_direction="ccw", target_angle_deg=45)
    u = env.unwrapped
    assert isinstance(u.model, mujoco.MjModel) and isinstance(u.data, mujoco.MjData)
    assert u.frame_skip * u.model.opt.timestep == pytest.approx(u.task.control_period)
    assert u.task.block_mass == pytest.approx(0.978)
    assert u.task.finger_offset == pytest.approx(0.005)
    assert u.task.target_angle == pytest.approx(np.deg2rad(45))
    assert u.task.max_episode_steps == 45 + 20
    with pytest.raises(dataclasses.FrozenInstanceError):
        u.task.block_mass = 1.0
    with pytest.raises(ValueError):
        u.task.reference_angles[0] = 1.0
    env.close()


def test_same_seed_gives_bitwise_identical_observations() -> None:
    def rollout() -> np.ndarray:
        env = gym.make(ENV_ID, randomize={"table_z_offset": [-0.001, 0.001], "mass_scale": [0.9, 1.1]})
        env.action_space.seed(3)
        observations = [env.reset(seed=7)[0]]
        for _ in range(15):
            observations.append(env.step(env.action_space.sample() * 0.3)[0])
        env.close()
        return np.array(observations)

    first, second = rollout(), rollout()
    assert np.array_equal(first, second)


def test_different_seeds_differ_through_noise_and_randomisation() -> None:
    env = gym.make(ENV_ID, randomize={"table_z_offset": [-0.002, 0.002]})
    env.reset(seed=1)
    first = env.unwrapped.perturbation.table_z_offset
    env.reset(seed=2)
    assert env.unwrapped.perturbation.table_z_offset != first


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise_before_touching_the_simulation(bad: float) -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    before = _state(env)
    action = np.zeros(6)
    action[2] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(action)
    for a, b in zip(before, _state(env), strict=True):
        assert np.array_equal(a, b)


def test_wrong_action_shape_is_refused() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.unwrapped.step(np.zeros(5))


def test_out_of_range_actions_are_clipped() -> None:
    results, starts = [], []
    for scale in (1.0, 7.0):
        env = gym.make(ENV_ID, perturbation=QUIET)
        starts.append(env.reset(seed=0)[0])
        action = np.array([0.0, 0.0, 1.0, 0.0, -1.0, 0.0]) * scale
        results.append(env.step(action)[0])
        env.close()
    assert np.array_equal(results[0], results[1])
    assert results[0][2] - starts[0][2] == pytest.approx(0.005, abs=1e-9)


def test_unknown_arguments_and_keys_are_named() -> None:
    with pytest.raises(TypeError, match="bogus"):
        gym.make(ENV_ID, bogus=1)
    with pytest.raises(ConfigError, match="table_offset"):
        gym.make(ENV_ID, perturbation={"table_offset": 0.001})
    with pytest.raises(ConfigError, match="wobble"):
        gym.make(ENV_ID, randomize={"wobble": [0, 1]})
    with pytest.raises(ConfigError, match="unknown task"):
        gym.make(ENV_ID, task="granite")
    env = gym.make(ENV_ID)
    with pytest.raises(ConfigError, match="perturb"):
        env.reset(options={"perturb": {}})
    with pytest.raises(ValueError, match="tilt_direction"):
        gym.make(ENV_ID, tilt_direction="up")
    with pytest.raises(ValueError, match="finger_offset"):
        gym.make(ENV_ID, finger_offset=0.05)


def test_unknown_preset_keys_are_named(tmp_path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\nblock:\n  size: [0.05, 0.05, 0.05]\n  colour: red\n")
    with pytest.raises(ConfigError, match="colour"):
        gym.make(ENV_ID, task=str(path))


def test_observation_layout_and_true_values_stay_hidden() -> None:
    env = gym.make(ENV_ID, perturbation={"table_z_offset": 0.002, **QUIET})
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    task = u.task
    # only what a rig measures: the wrist above the believed contact point, tool down; the
    # approach found the true table 2 mm higher (the wrist stopped higher, less the cup's
    # compression under the preload), which the observation shows only through the wrist's z
    assert np.allclose(obs[OBS_SLICES["wrist_pos"]][:2], task.initial_wrist_position[:2])
    assert np.allclose(obs[OBS_SLICES["wrist_quat"]], [0.0, 1.0, 0.0, 0.0])
    assert 0.0 < obs[OBS_SLICES["wrist_pos"]][2] - task.initial_wrist_position[2] < 0.002
    assert obs[OBS_SLICES["reference"]][0] == pytest.approx(np.deg2rad(1.0))
    # the cup pushes the robot back with the preload (Fz < 0)
    assert obs[OBS_SLICES["force"]][2] == pytest.approx(-u.config.start.preload, abs=1.0)
    assert abs(info["object_angle"]) < np.deg2rad(1.0)


def _lift(task: str, finger_offset: float, steps: int = 15):
    """Raise the wrist 2 mm per step, driving the simulation past the termination."""
    env = gym.make(ENV_ID, task=task, finger_offset=finger_offset)
    env.reset(seed=0)
    u = env.unwrapped
    info = {}
    for _ in range(steps):
        _, _, _, _, info = u.step(np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.0]))
    return u, info


def test_seal_holds_the_light_block_when_lifted() -> None:
    u, info = _lift("light", 0.02304)
    assert info["sealed"] and info["failure"] == "block_lifted"
    # the whole block hangs in the air, 30 mm of wrist travel minus the cup's stretch
    assert u.data.xpos[u.ids.block_body][2] - u.task.block_size[2] / 2 > 0.015


@pytest.mark.parametrize("finger_offset", [0.012, 0.008])
def test_seal_breaks_when_the_heavy_block_is_lifted(finger_offset: float) -> None:
    u, info = _lift("heavy", finger_offset)
    assert not info["sealed"]
    assert info["seal_margin"] == -np.inf


def test_a_centred_heavy_block_hangs_near_the_pull_limit() -> None:
    """Lifted at its centre the 0.978 kg block (9.6 N) hangs from the 12 N vacuum, with little margin."""
    u, info = _lift("heavy", 0.0)
    assert info["sealed"] and info["failure"] == "block_lifted"
    assert 0.0 < info["seal_margin"] < 0.25
    assert u.data.xpos[u.ids.block_body][2] - u.task.block_size[2] / 2 > 0.01


def test_with_the_seal_broken_the_block_is_free() -> None:
    u, info = _lift("heavy", 0.012)
    assert not u.data.eq_active[u.ids.seal_eq]
    # the wrist and the cup rose 30 mm; the block fell back and rests flat on the table
    for _ in range(5):
        u.step(np.zeros(6))
    block_z = u.data.xpos[u.ids.block_body][2]
    lip_z = u.data.xpos[u.ids.effector_body][2]
    assert block_z == pytest.approx(u.task.block_size[2] / 2, abs=1e-3)
    assert abs(u.object_angle()) < np.deg2rad(2.0)
    assert lip_z - (block_z + u.task.block_size[2] / 2) > 0.02


def _predicted_reading(env: gym.Env) -> np.ndarray:
    """The F/T reading the cup law predicts from the simulated cup deformation."""
    u = env.unwrapped
    q = u.data.qpos[u.ids.effector_qpos:u.ids.effector_qpos + 6]
    X = joints_to_displacement(q, u.task.cup_neutral_length)
    W = u.cup_law.contact_wrench(X)
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_rotvec(X[3:]).as_matrix()  # rigid end in the contact frame
    p = X[:3]
    # wrench at the rigid end, rigid-end frame: f = R^T f_c, tau = R^T (tau_c - p x f_c)
    force = rotation.T @ W[:3]
    torque = rotation.T @ (W[3:] - np.cross(p, W[:3]))
    r = u.task.tool_from_rigid_end
    torque_tool = torque + np.cross(r, force)
    return -np.concatenate([force, torque_tool])


@pytest.mark.parametrize("action", [
    np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0]),    # press 1 mm
    np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]),     # shear 1.5 mm
    np.array([0.0, 0.0, 0.0, 0.0, 0.2, 0.0]),     # bend 0.02 rad about y
    np.array([0.0, 0.2, 0.4, 0.3, 0.0, 0.0]),     # lift, shear and bend together
])
def test_force_torque_reading_matches_the_cup_law(action: np.ndarray) -> None:
    env = gym.make(ENV_ID, perturbation=QUIET)
    env.reset(seed=0)
    env.step(action)
    obs, _ = _hold_still(env, 3)
    reading = obs[OBS_SLICES["wrench"]]
    predicted = _predicted_reading(env)
    assert np.abs(reading[:3] - predicted[:3]).max() < 0.15
    assert np.abs(reading[3:] - predicted[3:]).max() < 0.005


def test_sensor_noise_and_bias_follow_the_perturbation() -> None:
    bias = [0.5, -0.2, 1.0, 0.01, 0.0, -0.02]
    env = gym.make(ENV_ID, perturbation={"ft_bias": bias, "ft_noise_std": [0.0, 0.0]})
    quiet, _ = env.reset(seed=0)
    env_nominal = gym.make(ENV_ID, perturbation=QUIET)
    nominal, _ = env_nominal.reset(seed=0)
    assert np.allclose(quiet[OBS_SLICES["wrench"]] - nominal[OBS_SLICES["wrench"]], bias, atol=1e-9)
    noisy_env = gym.make(ENV_ID)
    readings = [noisy_env.reset(seed=s)[0][OBS_SLICES["wrench"]] for s in range(30)]
    std = np.std(readings, axis=0)
    assert 0.02 < std[:3].mean() < 0.07
    assert 0.0007 < std[3:].mean() < 0.003


def test_episode_truncates_at_max_episode_steps() -> None:
    env = gym.make(ENV_ID, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_info_carries_the_documented_keys() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(6))
    for key in ("object_angle", "target_angle", "reference_angle", "edge_slip", "edge_normal_forces",
                "seal_wrench", "seal_margin", "is_success", "failure", "reward_terms"):
        assert key in info
    assert info["edge_normal_forces"].shape == (2,) and info["seal_wrench"].shape == (6,)
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    # flat block, the cup pressed with the start's preload: the pivot edge carries part of the
    # block's weight and the push; the push presses the ring, so the margin exceeds the unloaded 1
    assert info["edge_normal_forces"].min() > 0.1
    preload = env.unwrapped.config.start.preload
    assert 1.0 < info["seal_margin"] <= 1.05 + preload / env.unwrapped.config.seal.vacuum_force


def _scripted_angles(steps: int, **kwargs) -> list[float]:
    from agents.scripted import ScriptedTiltAgent

    env = gym.make(ENV_ID, **kwargs)
    agent = ScriptedTiltAgent()
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    angles = []
    for _ in range(steps):
        obs, _, terminated, _, info = env.step(agent.act(obs))
        angles.append(info["object_angle"])
        assert not terminated, info["failure"]
    return angles


def test_tilt_directions_are_mirror_images_in_the_task_frame() -> None:
    cw = _scripted_angles(15, tilt_direction="cw", perturbation=QUIET)
    ccw = _scripted_angles(15, tilt_direction="ccw", perturbation=QUIET)
    assert cw[-1] > np.deg2rad(10.0)
    assert np.allclose(cw, ccw, atol=np.deg2rad(0.2))


def test_ccw_observation_is_expressed_in_the_task_frame() -> None:
    env = gym.make(ENV_ID, tilt_direction="ccw", perturbation=QUIET)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    assert np.allclose(obs[OBS_SLICES["wrist_pos"]][:2], u.task.initial_wrist_position[:2])
    assert abs(obs[OBS_SLICES["wrist_pos"]][2] - u.task.initial_wrist_position[2]) < 0.0015  # the preload
    assert np.allclose(obs[OBS_SLICES["wrist_quat"]], [0.0, 1.0, 0.0, 0.0])
    # in the world the cup sits on the -x side of the block, the pivot edge is at -x
    assert u.data.mocap_pos[0][0] == pytest.approx(-u.task.finger_offset)
    obs, *_ = env.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert obs[0] - u.task.initial_wrist_position[0] == pytest.approx(0.005)
    assert u.data.mocap_pos[0][0] == pytest.approx(-u.task.finger_offset - 0.005)


def test_foam_pad_raises_the_contact_and_the_block_still_tilts() -> None:
    angles = _scripted_angles(20, perturbation={"pad_thickness": 0.008, **QUIET})
    z = {}
    for pad in (0.0, 0.008):
        obs, _ = gym.make(ENV_ID, perturbation={"pad_thickness": pad, **QUIET}).reset(seed=0)
        z[pad] = obs[OBS_SLICES["wrist_pos"]][2]
    # the approach finds the pad's top 8 mm higher; its foam yields a little under the preload
    assert 0.005 < z[0.008] - z[0.0] < 0.008
    assert angles[-1] > np.deg2rad(12.0)


def test_perturbations_are_drawn_within_their_ranges_and_reset_options_override() -> None:
    env = gym.make(ENV_ID, randomize={"mass_scale": [0.5, 0.6], "ft_bias": [-0.1, 0.1]})
    for seed in range(3):
        env.reset(seed=seed)
        p = env.unwrapped.perturbation
        assert 0.5 <= p.mass_scale <= 0.6
        assert all(-0.1 <= b <= 0.1 for b in p.ft_bias)
    nominal_mass = env.unwrapped.task.block_mass
    assert env.unwrapped.model.body_mass[env.unwrapped.ids.block_body] == pytest.approx(nominal_mass * p.mass_scale)
    env.reset(seed=0, options={"perturbation": {"table_z_offset": 0.001}})
    assert env.unwrapped.perturbation.table_z_offset == 0.001
    env.reset(seed=0)
    assert env.unwrapped.perturbation.table_z_offset == 0.0


def test_rgb_array_render_headless() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as error:  # no GL backend on this machine (tests/conftest.py picks EGL)
        pytest.skip(f"headless rendering unavailable: {error}")
    finally:
        env.close()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # not a blank image


@pytest.mark.parametrize("task", ["light", "heavy"])
def test_the_pivot_edge_sticks_through_a_kinematic_tilt(task: str) -> None:
    from agents.scripted import ScriptedTiltAgent

    env = gym.make(ENV_ID, task=task, perturbation=QUIET)
    agent = ScriptedTiltAgent()
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    slips = []
    for _ in range(40):
        obs, _, terminated, _, info = env.step(agent.act(obs))
        slips.append(info["edge_slip"])
        assert not terminated
    assert info["object_angle"] == pytest.approx(np.deg2rad(40.0), abs=np.deg2rad(1.5))
    assert max(slips) < 1e-4  # 0.1 mm: impratio 10, noslip 5 and a stiff contact hold it
    assert info["edge_lift"] < 1e-4
