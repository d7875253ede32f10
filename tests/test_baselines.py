"""The paper's comparisons (Sec. 7.4): the open-loop baseline, the point finger, the large bend.

The tests may read the environment's ground truth to judge an agent; the agents
themselves only get the nominal task, their calibration data and observations.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import linprog

import suction_gym  # noqa: F401  (registers the environments)
from agents.baselines.open_loop import OpenLoopAgent, OpenLoopPlanner
from agents.baselines.point_finger_mechanics import PointFingerMechanics
from agents.qp.agent import QPAgent
from agents.qp.kinematics import BlockTiltKinematics
from agents.registry import make_agent
from suction_gym.config import ConfigError
from suction_gym.mechanics.contact import octagon_directions
from suction_gym.mechanics.rotations import quat_to_matrix, rotvec_to_matrix
from suction_gym.spaces import OBS_SLICES
from suction_gym.tasks import load_task_config, make_task

ENV_ID = "suction_gym/BlockTilt-v0"
POINT_FINGER_CONFIG = "qp_point_finger"  # the shipped agent preset
QUIET = {"ft_noise_std": [0.0, 0.0]}


@pytest.fixture(scope="module")
def open_loop() -> tuple[OpenLoopAgent, gym.Env]:
    """The open-loop agent planned for the light block (the cup model from the cached calibration)."""
    env = gym.make(ENV_ID, task="light")
    env.reset(seed=0)
    agent = OpenLoopAgent()
    agent.reset(env)
    return agent, env


def _episode(env: gym.Env, agent, seed: int = 0) -> tuple[dict, list[dict]]:
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    infos = []
    terminated = truncated = False
    while not (terminated or truncated):
        action = agent.act(obs)
        infos.append(dict(agent.info))
        obs, _, terminated, truncated, info = env.step(action)
    return info, infos


# ---------------------------------------------------------------------- open loop
def test_open_loop_plan_satisfies_its_constraints(open_loop) -> None:
    """Force balance (eq. 13), edge cones and thresholds (eq. 9, 10), seal (eq. 8), push limit, to 1e-6."""
    agent, env = open_loop
    plan, task, config = agent.plan, env.unwrapped.task, agent.config
    kin = BlockTiltKinematics(task)
    D = octagon_directions()
    seal_A, seal_b = np.asarray(task.seal.A), np.asarray(task.seal.b)
    mu = config.edge_friction
    assert plan.status == "optimal"
    assert len(plan.angles) == len(task.reference_angles)
    for angle, lam in zip(plan.angles, plan.forces, strict=True):
        s = kin.state(float(angle), task.initial_wrist_position, np.eye(3))
        balance = kin.object_wrench_map(s) @ lam + kin.gravity_wrench()
        assert np.max(np.abs(balance)) <= 1e-6, f"eq. 13 at {np.rad2deg(angle):.0f} deg: {balance}"
        threshold = config.late_normal_force if angle >= np.deg2rad(config.late_angle_deg) else config.normal_force
        for end in (0, 1):
            f = lam[3 * end:3 * end + 3]
            assert np.min(mu * f[2] - D @ f[:2]) >= -1e-6, "eq. 9: edge friction cone"
            assert f[2] >= threshold - 1e-6, "eq. 10: edge normal-force threshold"
        W = lam[6:12]
        assert np.max(seal_A @ W - seal_b) <= 1e-6, "eq. 8: the seal's limits"
        assert W[2] <= config.max_push_force + 1e-6
        assert abs(W[5]) <= 1e-6, "fixed torsion"
        low, high = agent.wrench_range
        assert np.all(W >= low - 1e-6) and np.all(W <= high + 1e-6), "the cup's calibrated range"
    assert np.all(plan.margins >= -1e-9)
    assert plan.residuals["force_balance"] <= 1e-6 and plan.residuals["limits"] <= 1e-6


def test_open_loop_wrist_poses_follow_from_the_cup_model(open_loop) -> None:
    """Wrist pose = contact frame at the planned angle, then X(W) of the cup model, then the tool offset."""
    agent, env = open_loop
    plan, task = agent.plan, env.unwrapped.task
    kin = BlockTiltKinematics(task)
    for k in (0, 25, len(plan.angles) - 1):
        X = agent.model.displacement(plan.forces[k, 6:12])
        np.testing.assert_allclose(plan.displacements[k], X, atol=1e-12)
        s = kin.state(float(plan.angles[k]), plan.wrist_positions[k], plan.wrist_rotations[k])
        np.testing.assert_allclose(s.X, X, atol=1e-9)  # the planned pose reproduces X in the contact frame


def test_open_loop_plan_reports_its_planning_time(open_loop) -> None:
    """The plan is one solved convex program and says what it cost (timed in scripts/bench_open_loop.py)."""
    agent, env = open_loop
    planner = OpenLoopPlanner(env.unwrapped.task, agent.model, agent.config, agent.wrench_range)
    plan = planner.plan()
    assert plan.status in ("optimal", "optimal_inaccurate")
    assert np.isfinite(plan.solve_time) and plan.solve_time > 0.0
    assert np.isfinite(plan.model_time) and plan.model_time > 0.0
    assert plan.planning_time == plan.solve_time + plan.model_time


def test_open_loop_ignores_the_observation_and_replays_its_plan(open_loop) -> None:
    agent, env = open_loop
    task = env.unwrapped.task
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    rng = np.random.default_rng(0)
    actions = [agent.act(obs)]  # replay "absolute": the wrist pose read at the first step is where it starts
    for _ in range(9):
        actions.append(agent.act(rng.normal(size=obs.shape)))  # garbage in: the same plan out
    agent.reset(env)
    again = [agent.act(obs)] + [agent.act(np.zeros_like(obs)) for _ in range(9)]
    np.testing.assert_array_equal(np.array(actions), np.array(again))
    # integrate the actions as the environment applies them from the sealed start: the planned poses are reached
    position = np.asarray(obs[OBS_SLICES["wrist_pos"]], dtype=np.float64)
    rotation = quat_to_matrix(obs[OBS_SLICES["wrist_quat"]])
    scale = np.asarray(task.action_scale)
    for action in again:
        twist = np.asarray(action, dtype=np.float64) * scale
        position, rotation = position + twist[:3], rotvec_to_matrix(twist[3:]) @ rotation
    np.testing.assert_allclose(position, agent.plan.wrist_positions[9], atol=1e-6)
    np.testing.assert_allclose(rotation, agent.plan.wrist_rotations[9], atol=1e-5)


def test_open_loop_refuses_the_point_finger() -> None:
    env = gym.make(ENV_ID, effector="point_finger")
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="suction cup"):
        OpenLoopAgent().reset(env)


def test_registry_builds_the_baselines() -> None:
    assert isinstance(make_agent("open_loop"), OpenLoopAgent)
    agent = make_agent("qp_point_finger")
    assert isinstance(agent, QPAgent) and agent.config.effector == "point_finger"
    assert make_agent("qp_keep_orientation").config.controller.rotation_weight >= 10.0


def test_open_loop_under_the_papers_calibration_error_fails_where_the_closed_loop_holds() -> None:
    """The paper's +1 mm (our table 1 mm below the belief): replayed as planned in the believed frame, the
    relaxed cup delivers too little push and the pivot edge slides at once; replayed as increments from the
    sealed start (``replay: relative``), the approach absorbs the error and it does not."""
    outcomes = {}
    for replay in ("absolute", "relative"):
        env = gym.make(ENV_ID, task="light", perturbation={"table_z_offset": -0.001})
        agent = OpenLoopAgent(replay=replay)
        obs, info = env.reset(seed=0)
        agent.reset(env)
        for _ in range(10):
            obs, _, terminated, _, info = env.step(agent.act(obs))
            if terminated:
                break
        outcomes[replay] = (info["failure"], info["max_edge_slip"])
        env.close()
    assert outcomes["absolute"][0] == "edge_slipped", outcomes
    assert outcomes["relative"][0] is None and outcomes["relative"][1] < 0.002, outcomes
    with pytest.raises(ConfigError, match="replay"):
        OpenLoopAgent(replay="sideways")


@pytest.mark.slow
def test_open_loop_nominal_tilts_and_table_errors_hurt_it(open_loop) -> None:
    """As the paper found: nominal it tilts the block; a 2 mm higher table (the paper's -2 mm) crushes it."""
    agent, _ = open_loop
    push = {}
    for offset in (0.0, 0.002):
        env = gym.make(ENV_ID, task="light", perturbation={"table_z_offset": offset})
        obs, info = env.reset(seed=0)
        agent.reset(env)
        forces = []
        terminated = truncated = False
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = env.step(agent.act(obs))
            forces.append(info["seal_wrench"][2])
        push[offset] = max(forces)
        if offset == 0.0:
            assert info["is_success"], info["failure"]
        else:
            assert not info["is_success"]
        env.close()
    assert push[0.002] > 25.0 and push[0.002] > 1.5 * push[0.0]


# ---------------------------------------------------------------------- point-finger environment
def test_point_finger_env_has_no_seal_and_cannot_pull() -> None:
    """Pressed, then lifted: the finger leaves the block on the table, the sensor reads nothing."""
    env = gym.make(ENV_ID, effector="point_finger", perturbation=QUIET)
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert u.ids.seal_eq < 0 and u.scene.effector.name == "point_finger" and u.model.neq == 0
    assert not info["sealed"] and info["seal_margin"] == -np.inf
    for _ in range(3):
        obs, _, _, _, info = env.step(np.array([0.0, 0.0, -0.04, 0.0, 0.0, 0.0]))  # press 0.2 mm a step
    assert info["seal_wrench"][2] > 2.0 and obs[OBS_SLICES["wrench"]][2] < -2.0  # it pushes
    block_z = u.data.xpos[u.ids.block_body][2]
    for _ in range(6):
        obs, _, _, _, info = env.step(np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.0]))  # lift 2 mm a step
    assert np.all(np.abs(obs[OBS_SLICES["wrench"]]) < 1e-6)
    assert abs(u.data.xpos[u.ids.block_body][2] - block_z) < 2e-4, "the block stays on the table"
    assert abs(u.object_angle()) < np.deg2rad(0.1) and info["failure"] is None
    tip = u.data.xpos[u.ids.effector_body][2]
    assert tip - (block_z + u.task.block_size[2] / 2) > 0.01, "the finger rose off the block"


def test_point_finger_arguments_are_checked() -> None:
    env = gym.make(ENV_ID, effector="point_finger", finger_friction=0.8)
    u = env.unwrapped
    assert u.task.effector == "point_finger" and u.task.finger_friction == pytest.approx(0.8)
    assert u.model.pair_friction[u.scene.effector.pair][0] == pytest.approx(0.8)
    with pytest.raises(ValueError, match="effector"):
        gym.make(ENV_ID, effector="gripper")
    with pytest.raises(ValueError, match="point_finger"):
        gym.make(ENV_ID, finger_friction=0.5)
    with pytest.raises(ConfigError, match="pad"):
        env.reset(options={"perturbation": {"pad_thickness": 0.004}})
    assert gym.make(ENV_ID).unwrapped.task.effector == "suction_cup"


# ---------------------------------------------------------------------- the mechanics
def _lp_feasible(m: PointFingerMechanics, theta: float, offset: float) -> bool:
    """The planar statics as a linear feasibility problem over (N, T, E_x, E_z): the analysis's cross-check."""
    s, c = math.sin(theta), math.cos(theta)
    ell, h = m.a / 2.0 - offset, m.h
    # finger force in the world: T t - N n, t = (c, -s), n = (s, c); E + F + (0, -m g) = 0
    A_eq = [[-s, c, 1.0, 0.0], [-c, -s, 0.0, 1.0], [-ell, h, 0.0, 0.0]]
    b_eq = [0.0, m.weight, m.moment(theta)]
    mu_f, mu_e = m.finger_friction, m.edge_friction
    A_ub = [[-mu_f, 1.0, 0, 0], [-mu_f, -1.0, 0, 0], [0, 0, 1.0, -mu_e], [0, 0, -1.0, -mu_e], [0, 0, 0, -1.0]]
    b_ub = [0.0, 0.0, 0.0, 0.0, -m.edge_threshold(theta)]
    result = linprog(np.zeros(4), A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq,
                     bounds=[(m.finger_normal_min, None), (None, None), (None, None), (None, None)], method="highs")
    return result.status == 0


def test_mechanics_agree_with_a_linear_program() -> None:
    task = make_task(load_task_config("light"), effector="point_finger")
    rng = np.random.default_rng(0)
    for mech in (PointFingerMechanics.from_task(task),
                 PointFingerMechanics.from_task(task, finger_friction=0.45, edge_normal_min=8.0)):
        for _ in range(200):
            theta, offset = rng.uniform(0.0, np.deg2rad(80.0)), rng.uniform(-0.0259, 0.0259)
            needed = mech.required_friction(theta, offset)
            if abs(needed - mech.finger_friction) < 1e-3:
                continue  # on the boundary
            assert mech.feasible(theta, offset) == _lp_feasible(mech, theta, offset), (theta, offset, needed)


def test_mechanics_match_the_paper_statement() -> None:
    """Push only, mu_f = 0.5 on the 76.8 mm cube: the near half can start the tilt, the far half cannot."""
    task = make_task(load_task_config("light"), effector="point_finger")
    mech = PointFingerMechanics.from_task(task)
    a, _, h = task.block_size
    assert mech.critical_offset() == pytest.approx(a / 2 - 0.5 * h)
    assert mech.critical_offset() == pytest.approx(0.0, abs=1e-12)
    for offset in (0.02304, 0.01536, 0.00768):
        assert mech.can_tilt(offset, task.target_angle)
    for offset in (0.0, -0.00768, -0.01536, -0.02304):
        assert not mech.can_tilt(offset, task.target_angle)
        assert mech.required_friction(0.0, offset) >= 0.5
    # more friction moves the boundary away from the pivot: a/2 - mu_f h
    assert PointFingerMechanics.from_task(task, finger_friction=1.0).can_tilt(-0.02304, task.target_angle)


# ---------------------------------------------------------------------- point-finger QP agent
@pytest.fixture(scope="module")
def point_finger_episode() -> tuple[dict, list[dict], QPAgent]:
    env = gym.make(ENV_ID, task="light", effector="point_finger", finger_offset=0.02304)
    agent = QPAgent(POINT_FINGER_CONFIG)
    info, infos = _episode(env, agent)
    env.close()
    return info, infos, agent


def test_point_finger_qp_never_plans_a_pulling_force(point_finger_episode) -> None:
    info, infos, agent = point_finger_episode
    planned = [i["planned_finger_force"] for i in infos if i["planned_finger_force"] is not None]
    assert len(planned) == len(infos), "every step planned"
    normals = np.array([f[2] for f in planned])
    assert normals.min() >= -1e-9, f"a pulling plan: {normals.min()}"
    mu = agent.controller.finger_friction
    D = octagon_directions()
    for f in planned:
        assert np.min(mu * f[2] - D @ f[:2]) >= -1e-6, "the finger's friction cone (eq. 9)"


def test_point_finger_tilts_where_the_mechanics_allow(point_finger_episode) -> None:
    info, infos, agent = point_finger_episode
    assert info["failure"] is None and info["is_success"]
    assert np.rad2deg(info["object_angle"]) == pytest.approx(60.0, abs=2.0)
    assert agent.failures == 0


def test_point_finger_fails_where_the_mechanics_forbid() -> None:
    """At -15.36 mm (needs mu_f >= 0.7): no quasi-static plan, the agent holds, the block stays down."""
    task = make_task(load_task_config("light"), -0.01536, effector="point_finger")
    assert not PointFingerMechanics.from_task(task).can_tilt(-0.01536, task.target_angle)
    env = gym.make(ENV_ID, task="light", effector="point_finger", finger_offset=-0.01536)
    agent = QPAgent(POINT_FINGER_CONFIG)
    info, infos = _episode(env, agent)
    assert not info["is_success"] and abs(np.rad2deg(info["object_angle"])) < 1.0
    assert all(i["hold"] for i in infos) and agent.failures == len(infos)


def test_point_finger_slides_when_told_more_friction_than_it_has() -> None:
    """The physics, not the planner: a plan for mu_f = 1 at -15.36 mm asks more than 0.5 gives; it fails."""
    env = gym.make(ENV_ID, task="light", effector="point_finger", finger_offset=-0.01536)
    agent = QPAgent(POINT_FINGER_CONFIG, point_finger={"friction": 1.0})
    info, infos = _episode(env, agent)
    assert sum(not i["hold"] for i in infos) > 0.9 * len(infos), "the over-optimistic plans exist"
    assert not info["is_success"] and np.rad2deg(info["object_angle"]) < 5.0


def test_point_finger_agent_refuses_the_cup() -> None:
    env = gym.make(ENV_ID, task="light")
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="point_finger"):
        QPAgent(POINT_FINGER_CONFIG).reset(env)


# ---------------------------------------------------------------------- large deformation
@pytest.mark.slow
def test_keep_orientation_bends_the_cup_past_forty_degrees() -> None:
    """Heavy block, a strong C_rot: it reaches the target while the cup bends past 40 deg (the sim's joints)."""
    from suction_gym.mechanics.cup_kinematics import joints_to_displacement

    env = gym.make(ENV_ID, task="heavy")
    agent = make_agent("qp_keep_orientation")
    obs, info = env.reset(seed=0)
    agent.reset(env)
    u = env.unwrapped
    bends = []
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        X = joints_to_displacement(u.data.qpos[u.ids.effector_qpos:u.ids.effector_qpos + 6], u.task.cup_neutral_length)
        bends.append(np.rad2deg(np.linalg.norm(X[3:5])))
    assert info["is_success"], info["failure"]
    assert max(bends) > 40.0
