"""The paper's QP agent: kinematics, compiled QPs, estimation, control and whole episodes.

The tests may read the environment's ground truth (``info``) to judge the agent; the
agent itself only gets the nominal task, its calibration data and observations.
"""

from __future__ import annotations

from types import SimpleNamespace

import cvxpy as cp
import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp.agent import QPAgent, calibration_dataset
from agents.qp.config import QPAgentConfig, load_agent_config
from agents.qp.fast_qp import CompiledQP
from agents.qp.kinematics import BlockTiltKinematics
from agents.scripted import ScriptedTiltAgent
from suction_gym.config import ConfigError
from suction_gym.mechanics.rotations import matrix_to_rotvec, quat_to_matrix, rotvec_to_matrix
from suction_gym.spaces import OBS_SLICES
from suction_gym.tasks import load_task_config, make_task

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"calibration": {"progress": False}}


@pytest.fixture(scope="module")
def dataset():
    """The rig's calibration data (collected once into the cache, ~25 s the first time)."""
    return calibration_dataset(load_agent_config(**QUIET))


@pytest.fixture(scope="module")
def light_episode(dataset):
    """One closed-loop episode of the QP agent on the light block, with the truth."""
    env = gym.make(ENV_ID, task="light")
    agent = QPAgent(**QUIET)
    obs, info = env.reset(seed=0)
    agent.reset(env)
    trace = {"angle": [], "estimate": [], "info": [], "params": []}
    terminated = truncated = False
    while not (terminated or truncated):
        action = agent.act(obs)
        assert action.dtype == np.float32 and action.shape == (6,)
        assert np.all(np.abs(action) <= 1.0)
        trace["estimate"].append(agent.info["estimated_angle"])
        trace["info"].append(dict(agent.info))
        trace["params"].append(agent.controller.qp.parameter_vector.copy())
        obs, _, terminated, truncated, info = env.step(action)
        trace["angle"].append(info["object_angle"])
    trace["final"] = info
    trace["agent"] = agent
    env.close()
    return trace


# ---------------------------------------------------------------------- config and API
def test_qp_agent_is_exported() -> None:
    from agents import QPAgent as Exported

    assert Exported is QPAgent


def test_config_file_loads_and_refuses_unknown_keys() -> None:
    config = load_agent_config()
    assert isinstance(config, QPAgentConfig)
    assert config.controller.normal_force == pytest.approx(4.0)
    with pytest.raises(ConfigError, match="unknown key"):
        load_agent_config(controller={"normal_forces": 3.0})
    with pytest.raises(ConfigError, match="backend"):
        load_agent_config(backend="gurobi")
    with pytest.raises(ConfigError):
        load_agent_config({"estimator": {"slope": "secant"}})


# ---------------------------------------------------------------------- kinematics
def test_displacement_jacobian_matches_finite_differences() -> None:
    kin = BlockTiltKinematics(make_task(load_task_config("light")))
    wrist_R = rotvec_to_matrix([0.05, 0.3, -0.02])
    wrist_p = np.array([0.035, 0.001, 0.105])
    s = kin.state(0.35, wrist_p, wrist_R, 0.001)
    J_X, _ = kin.displacement_jacobians(s)
    eps = 1e-7
    for i in range(12):
        dv = np.zeros(12)
        dv[i] = eps
        R_o = rotvec_to_matrix(dv[3:6]) @ s.object_rotation
        p_o = s.object_position + dv[0:3]
        R_c = R_o @ kin.contact_rotation_object
        p_c = p_o + R_o @ (kin.contact_point_object + 0.001 * kin.contact_normal_object)
        R_w = rotvec_to_matrix(dv[9:12]) @ wrist_R
        p_re = wrist_p + dv[6:9] + R_w @ kin.tool_from_rigid_end
        X = np.concatenate([R_c.T @ (p_re - p_c), matrix_to_rotvec(R_c.T @ R_w)])
        np.testing.assert_allclose((X - s.X) / eps, J_X[:, i], atol=2e-6)


def test_edge_rows_allow_exactly_the_tilt() -> None:
    kin = BlockTiltKinematics(make_task(load_task_config("heavy")))
    s = kin.state(0.6, np.zeros(3), np.eye(3))
    E = kin.edge_velocity_rows(s)
    assert E.shape == (5, 6) and np.linalg.matrix_rank(E) == 5, "eq. 11 keeps independent rows only"
    tilt = np.zeros(6)
    tilt[4] = 1.0
    tilt[0:3] = np.cross(tilt[3:6], s.object_position - s.edge_points[0])
    np.testing.assert_allclose(E @ tilt, 0.0, atol=1e-12)


# ---------------------------------------------------------------------- compiled QPs
def test_compiled_qp_refuses_non_dpp_and_matches_clarabel() -> None:
    x = cp.Variable(3)
    P = cp.Parameter((3, 3))
    with pytest.raises(AssertionError, match="DPP"):
        CompiledQP(cp.Problem(cp.Minimize(cp.sum_squares(P @ x) * cp.Parameter())), {"x": x})
    q = cp.Parameter(3)
    problem = cp.Problem(cp.Minimize(cp.sum_squares(P @ x) + q @ x + cp.sum_squares(x)),
                         [cp.sum(x) == 1, x >= -0.2])
    qp = CompiledQP(problem, {"x": x})
    rng = np.random.default_rng(1)
    for _ in range(3):
        qp.set(P, rng.normal(size=(3, 3)))
        qp.set(q, rng.normal(size=3))
        fast, reference = qp.solve_daqp(), qp.solve_cvxpy(cp.CLARABEL)
        assert fast.ok and reference.ok
        np.testing.assert_allclose(fast.values["x"], reference.values["x"], atol=1e-6)
        assert fast.objective == pytest.approx(reference.objective, abs=1e-7)


def test_control_qp_constraints_hold_and_backends_agree(light_episode) -> None:
    """On recorded instances: every constraint holds to 1e-6, DAQP matches Clarabel to 1e-5."""
    controller = light_episode["agent"].controller
    qp = controller.qp
    steps = [0, 5, 20, 40, 55, 70]
    for step in steps:
        qp.parameter_vector[:] = light_episode["params"][step]
        fast = qp.solve_daqp()
        reference = qp.solve_cvxpy(cp.CLARABEL)
        assert fast.ok and reference.ok, (step, fast.status, reference.status)
        violation = controller.constraint_violation(fast.values["v"], fast.values["lambda"])
        assert violation <= 1e-6, f"step {step}: constraint violated by {violation}"
        for name in ("v", "lambda"):
            np.testing.assert_allclose(fast.values[name], reference.values[name], atol=1e-5,
                                       err_msg=f"step {step}, {name}")


def test_estimator_qp_matches_clarabel(dataset) -> None:
    env = gym.make(ENV_ID, task="light")
    agent = QPAgent(**QUIET)
    obs, _ = env.reset(seed=1)
    agent.reset(env)
    for _ in range(8):
        obs, *_ = env.step(agent.act(obs))
    qp = agent.estimator.qp
    fast, reference = qp.solve_daqp(), qp.solve_cvxpy(cp.CLARABEL)
    assert fast.ok and reference.ok
    np.testing.assert_allclose(fast.values["v"], reference.values["v"], atol=1e-5)
    env.close()


# ---------------------------------------------------------------------- estimation
def test_estimator_tracks_a_scripted_tilt_within_one_degree(dataset) -> None:
    env = gym.make(ENV_ID, task="light")
    driver = ScriptedTiltAgent()
    agent = QPAgent(**QUIET)
    obs, _ = env.reset(seed=0)
    driver.reset(env)
    agent.reset(env)
    estimates, truths = [], []
    truth = 0.0  # the block rests flat at reset
    terminated = truncated = False
    while not (terminated or truncated):
        estimate = agent.estimator.update(obs[OBS_SLICES["wrist_pos"]], quat_to_matrix(obs[OBS_SLICES["wrist_quat"]]),
                                          obs[OBS_SLICES["wrench"]], agent.model)
        estimates.append(estimate.angle)
        truths.append(truth)  # the truth when the observation was taken
        obs, _, terminated, truncated, info = env.step(driver.act(obs))
        truth = info["object_angle"]
    assert np.rad2deg(truth) > 55.0, "the scripted tilt should reach the target"
    assert np.max(np.abs(np.rad2deg(np.array(estimates) - np.array(truths)))) < 1.0
    env.close()


# ---------------------------------------------------------------------- control
def test_agent_tilts_the_light_block_to_sixty_degrees(light_episode) -> None:
    info = light_episode["final"]
    assert info["failure"] is None
    assert np.rad2deg(info["object_angle"]) == pytest.approx(60.0, abs=2.0)
    assert info["is_success"]
    agent = light_episode["agent"]
    assert agent.failures == 0
    last = light_episode["info"][-1]
    for key in ("estimated_angle", "estimated_displacement", "planned_forces", "estimator_status",
                "controller_status", "estimator_solve_time", "controller_solve_time", "act_time"):
        assert key in last
    estimates = np.array(light_episode["estimate"][1:])
    truths = np.array(light_episode["angle"][:-1])
    assert np.max(np.abs(np.rad2deg(estimates - truths))) < 2.0


def test_infeasible_instance_returns_the_hold_action(dataset) -> None:
    """A 200 N normal-force threshold cannot be met within one 5 mm step: hold, say so, count it."""
    env = gym.make(ENV_ID, task="light")
    agent = QPAgent(controller={"normal_force": 200.0}, **QUIET)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    action = agent.act(obs)
    assert action.dtype == np.float32
    np.testing.assert_array_equal(action, np.zeros(6, dtype=np.float32))
    assert agent.info["hold"] and agent.failures == 1
    assert agent.info["controller_status"] != "optimal"
    assert agent.info["planned_forces"] is None
    env.close()


def test_agent_needs_only_the_task(dataset) -> None:
    """reset() reads env.unwrapped.task and nothing else of the simulator."""
    task = make_task(load_task_config("light"))
    agent = QPAgent(**QUIET)
    agent.reset(SimpleNamespace(unwrapped=SimpleNamespace(task=task)))
    obs = np.zeros(15)
    obs[OBS_SLICES["wrist_pos"]] = task.initial_wrist_position
    obs[OBS_SLICES["wrist_quat"]] = task.initial_wrist_quat
    obs[OBS_SLICES["reference"]] = task.reference_angle(1)
    action = agent.act(obs)
    assert action.shape == (6,) and np.all(np.isfinite(action))


@pytest.mark.slow
@pytest.mark.parametrize("task, kwargs", [
    ("heavy", {}),
    ("light", {"perturbation": {"table_z_offset": 0.001}}),
    ("light", {"perturbation": {"table_z_offset": -0.001}}),
    ("light", {"perturbation": {"table_z_offset": 0.002}}),
    ("light", {"perturbation": {"table_z_offset": -0.002}}),
    ("light", {"perturbation": {"pad_thickness": 0.008}}),
    ("light", {"finger_offset": -0.02304, "tilt_direction": "ccw"}),
])
def test_agent_is_robust_to_calibration_errors(dataset, task: str, kwargs: dict) -> None:
    env = gym.make(ENV_ID, task=task, **kwargs)
    agent = QPAgent(**QUIET)
    obs, info = env.reset(seed=0)
    agent.reset(env)
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
    assert info["failure"] is None
    assert np.rad2deg(info["object_angle"]) == pytest.approx(60.0, abs=3.0)
    env.close()


# ---------------------------------------------------------------------- infeasibility and friction (issue 12)
def _steps(agent: QPAgent, env: gym.Env, n: int, seed: int = 0) -> list[dict]:
    obs, _ = env.reset(seed=seed)
    agent.reset(env)
    infos = []
    for _ in range(n):
        action = agent.act(obs)
        infos.append(dict(agent.info))
        obs, *_ = env.step(action)
    return infos


def test_told_friction_is_the_friction_solved_with(dataset) -> None:
    """Told mu = 0.5 the plans keep the cones at 0.5, with no second try at another mu."""
    from suction_gym.mechanics.contact import octagon_directions

    env = gym.make(ENV_ID, task="light", perturbation={"friction": 0.5})
    agent = QPAgent(controller={"friction": 0.5}, **QUIET)
    infos = _steps(agent, env, 50)
    D = octagon_directions()
    for info in infos:
        assert info["friction"] == pytest.approx(0.5)
        forces = info["planned_forces"]
        if forces is None:
            assert info["hold"] and info["degradation"] == "hold"
            continue
        for end in (0, 1):
            f = forces[3 * end:3 * end + 3]
            assert np.max(D @ f[:2] - 0.5 * f[2]) <= 1e-6, "eq. 9 at the told friction"
    env.close()


def test_relaxed_threshold_is_the_threshold_reported(dataset) -> None:
    """An infeasible 200 N threshold, relaxed to 4 N: the plan says so and keeps the 4 N it reports."""
    env = gym.make(ENV_ID, task="light")
    agent = QPAgent(controller={"normal_force": 200.0, "threshold_relaxation": [0.02], "min_normal_force": 1.0},
                    **QUIET)
    info = _steps(agent, env, 1)[0]
    assert not info["hold"] and info["degradation"] == "threshold"
    assert info["normal_threshold"] == pytest.approx(4.0)
    assert agent.degradations["threshold"] == 1 and info["degradations"]["threshold"] == 1
    forces = info["planned_forces"]
    assert min(forces[2], forces[5]) >= 4.0 - 1e-6
    violation = agent.controller.constraint_violation(info["planned_velocity"], forces)
    assert violation <= 1e-6, "the plan solves the problem it reports"
    env.close()


def test_shorter_steps_then_the_hold_are_counted(dataset) -> None:
    env = gym.make(ENV_ID, task="light")
    agent = QPAgent(controller={"normal_force": 200.0, "threshold_relaxation": [0.5], "step_fractions": [0.5, 0.0]},
                    **QUIET)
    infos = _steps(agent, env, 2)
    assert all(i["hold"] and i["degradation"] == "hold" for i in infos)
    assert agent.degradations == {"preload": 0, "threshold": 0, "step": 0, "trust": 0, "soft_cone": 0, "hold": 2,
                                 "cone_margin": 0}
    assert infos[-1]["goal"] == 0.0 and infos[-1]["normal_threshold"] == pytest.approx(100.0), \
        "the hold reports the last problem tried"
    env.close()


def test_degradation_settings_are_checked() -> None:
    for bad in ({"threshold_relaxation": [1.5]}, {"step_fractions": [1.0]}, {"friction": 0.0},
                {"preload_weight": -1.0}, {"cone_slack_weight": 0.0}, {"min_normal_force": -1.0},
                {"displacement_step": [0.001]}, {"displacement_step": [0.0, 0.01]},
                {"preload_displacement_step": [0.001, -0.03]}, {"displacement_step_relaxation": [0.5]},
                {"preload_step_growth": 1.0}, {"preload_friction_margin": 1.0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            load_agent_config(controller=bad)
    with pytest.raises(ConfigError, match="relaxed_friction"):
        load_agent_config(controller={"relaxed_friction": 1.0})
