"""The QP agent's step on the compiled kernels against its numpy path: pieces, pure-Python bodies, whole episodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp import step_kernels as k
from agents.qp.agent import QPAgent, calibration_dataset
from agents.qp.config import load_agent_config
from agents.qp.cup_model import LocallyLinearCupModel
from agents.qp.kinematics import BlockTiltKinematics, wrist_twist
from agents.qp.local_model import linearise
from suction_gym.config import ConfigError
from suction_gym.mechanics.contact import tool_wrench_to_contact
from suction_gym.mechanics.rotations import quat_to_matrix, rotvec_to_matrix
from suction_gym.tasks import load_task_config, make_task

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"calibration": {"progress": False}}
needs_numba = pytest.mark.skipif(not k.COMPILED, reason="numba is not installed")


@pytest.fixture(scope="module")
def dataset():
    """The rig's calibration data (collected once into the cache)."""
    return calibration_dataset(load_agent_config(**QUIET))


def _poses(seed: int, n: int = 20):
    """Random tilts, contact offsets, wrist poses near the task's start and F/T readings."""
    task = make_task(load_task_config("light"))
    rng = np.random.default_rng(seed)
    start = quat_to_matrix(task.initial_wrist_quat)
    for _ in range(n):
        angle = float(rng.uniform(0.0, 1.2))
        offset = float(rng.uniform(-0.01, 0.01))
        position = np.asarray(task.initial_wrist_position) + rng.normal(size=3) * 0.01
        rotation = rotvec_to_matrix(rng.normal(size=3) * 0.3) @ start
        reading = rng.normal(size=6) * [5.0, 5.0, 10.0, 0.2, 0.2, 0.05]
        yield task, angle, offset, position, rotation, reading


def test_state_wrench_and_jacobians_match_the_numpy_kinematics() -> None:
    for task, angle, offset, position, rotation, reading in _poses(0):
        kin = BlockTiltKinematics(task)
        s = kin.state(angle, position, rotation, offset)
        state, W = np.empty(k.STATE_SIZE), np.empty(6)
        k.observe(k.geometry_vector(kin), angle, offset, position, rotation, reading, state, W)
        for got, want in ((state[k.R_O:k.R_O + 9], s.object_rotation), (state[k.P_O:k.P_O + 3], s.object_position),
                          (state[k.R_C:k.R_C + 9], s.contact_rotation), (state[k.P_C:k.P_C + 3], s.contact_position),
                          (state[k.P_RE:k.P_RE + 3], s.rigid_end_position), (state[k.EDGES:k.EDGES + 6], s.edge_points),
                          (state[k.X_AT:], s.X)):
            np.testing.assert_allclose(got, np.ravel(want), rtol=0, atol=1e-15)
        np.testing.assert_allclose(W, tool_wrench_to_contact(reading, s.X, kin.tool_from_rigid_end), rtol=1e-14,
                                   atol=1e-14)
        J_X, J_xi = np.empty((6, 12)), np.empty((6, 12))
        k.jacobians(state, J_X, J_xi)
        ref_X, ref_xi = kin.displacement_jacobians(s)
        np.testing.assert_allclose(J_X, ref_X, rtol=0, atol=1e-14)
        np.testing.assert_allclose(J_xi, ref_xi, rtol=0, atol=1e-14)
        twist = np.empty(6)
        k.wrist_twist(position, rotation, position[::-1].copy(), rotation.T.copy(), twist)
        np.testing.assert_allclose(twist, wrist_twist(position, rotation, position[::-1], rotation.T), atol=1e-15)


def test_linearisation_matches_the_numpy_one(dataset) -> None:
    """Same slope, same clipped energy Hessian (L^T L) and G; its clip is active on this data."""
    model = LocallyLinearCupModel.from_dataset(dataset)
    rng = np.random.default_rng(1)
    for x in dataset.X[rng.integers(0, len(dataset), 20)] + rng.normal(size=(20, 6)) * 1e-4:
        ref = linearise(model, x, "stiffness")
        L, G, H = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
        k.linearise(model.stiffness(x), x, 0.01, 0.05, L, G, H)
        scale = np.abs(ref.hessian).max()
        np.testing.assert_allclose(H, ref.hessian, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(L.T @ L, ref.cholesky.T @ ref.cholesky, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(G, ref.twist_from_displacement, rtol=0, atol=1e-15)


@needs_numba
def test_pure_python_bodies_give_the_compiled_answers(dataset) -> None:
    """Each kernel's Python body (numba's ``py_func``, the code without numba) gives the compiled answer."""
    model = LocallyLinearCupModel.from_dataset(dataset)
    for task, angle, offset, position, rotation, reading in _poses(2, 5):
        geometry = k.geometry_vector(BlockTiltKinematics(task))
        out = {}
        for name in ("compiled", "python"):
            def run(kernel, *args, name=name):
                return (kernel if name == "compiled" else kernel.py_func)(*args)
            state, W, twist = np.empty(k.STATE_SIZE), np.empty(6), np.empty(6)
            run(k.observe, geometry, angle, offset, position, rotation, reading, state, W)
            run(k.wrist_twist, position, rotation, position + 0.001, rotation.T.copy(), twist)
            slope = model.stiffness(state[k.X_AT:].copy())
            L, G, H = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
            run(k.linearise, slope, state[k.X_AT:].copy(), 0.01, 0.05, L, G, H)
            est, ctl = np.zeros(200), np.zeros(600)
            run(k.estimator_parameters, geometry, state, W, twist, state[k.X_AT:] * 0.9, L, G, angle, offset, 0.01,
                est, np.arange(9, dtype=np.int64) * 20)
            run(k.controller_parameters, state, W, L, slope, 3.0, 0.01, np.arange(12.0), np.ones(12), np.ones(6),
                np.ones(3), 4.0, 0.8, ctl, np.arange(15, dtype=np.int64) * 40)
            out[name] = np.concatenate([state, W, twist, L.ravel(), G.ravel(), H.ravel(), est, ctl])
        np.testing.assert_allclose(out["python"], out["compiled"], rtol=1e-13, atol=1e-13)


@needs_numba
def test_qp_data_kernel_builds_the_scipy_data(dataset) -> None:
    """The compiled scatter builds the QP data (and DAQP's bounds) scipy's product does, bit for bit."""
    env = gym.make(ENV_ID, task="light")
    agent = QPAgent(kernels="numpy", **QUIET)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    for _ in range(5):
        obs, *_ = env.step(agent.act(obs))
    for qp in (agent.estimator.qp, agent.controller.qp):
        reference = [m.copy() for m in qp.matrices()]
        qp.solve_daqp()
        bounds = qp._upper.copy(), qp._lower.copy()
        qp.use_kernels()
        for got, want in zip(qp.matrices(), reference, strict=True):
            np.testing.assert_array_equal(got, want)
        qp.solve_daqp()
        np.testing.assert_array_equal(qp._upper, bounds[0])
        np.testing.assert_array_equal(qp._lower, bounds[1])
    env.close()


def _episode_pair(preset: str, task: str, seed: int, **overrides) -> tuple[list[dict], list[dict]]:
    """One closed loop on the compiled step, its observations replayed through the numpy path: both infos."""
    env = gym.make(ENV_ID, task=task)
    fused = QPAgent(preset, kernels="compiled", **QUIET, **overrides)
    reference = QPAgent(preset, kernels="numpy", **QUIET, **overrides)
    obs, _ = env.reset(seed=seed)
    fused.reset(env)
    assert fused.effector_qp.fused is not None
    observations, infos, actions = [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        observations.append(obs)
        actions.append(fused.act(obs))
        infos.append(dict(fused.info))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
    env.reset(seed=seed)
    reference.reset(env)
    assert reference.effector_qp.fused is None
    replayed = []
    for obs, action in zip(observations, actions, strict=True):
        np.testing.assert_allclose(reference.act(obs), action, rtol=0, atol=1e-6)
        replayed.append(dict(reference.info))
    env.close()
    return infos, replayed


@needs_numba
@pytest.mark.parametrize("preset, task, overrides", [
    ("qp", "light", {}), ("qp", "heavy", {}), ("qp_robust", "light", {}),
    # the heavy block's episode before the learnt stiffness, and with it capped at 1.3x (the nominal heavy block
    # reads 1.62x; then one step's control QP, step 32, is so flat in the forces that DAQP's full and condensed
    # solves differ by 2e-3 N with the parameters equal to 1e-16; the light block's episode learns none)
    ("qp_robust", "heavy", {"estimator": {"preload_stiffness": False}}),
    ("qp_robust", "heavy", {"estimator": {"stiffness_range": (0.5, 1.3)}}),
    # the other branches of the compiled step: eq. 15's rotation back, the controller's own linearisation,
    # the estimator linearised at the measured displacement on the raw slope, two iterations
    ("qp", "light", {"controller": {"rotation_gain": 0.5, "linearise_at": "estimate"}}),
    ("qp", "light", {"estimator": {"linearise_at": "measured", "slope": "jacobian", "iterations": 2}}),
    # the estimate's rate bound where it binds
    ("qp_robust", "light", {"estimator": {"max_rate_deg": 0.5}}),
], ids=["qp-light", "qp-heavy", "robust-light", "robust-heavy", "robust-heavy-stiffness",
         "rotation-gain", "measured-jacobian", "rate-bound"])
def test_whole_episodes_plan_what_the_numpy_path_plans(dataset, preset: str, task: str, overrides: dict) -> None:
    """Every step's estimate, plan, forces and degradation agree with the numpy path to 1e-9."""
    fused, reference = _episode_pair(preset, task, seed=0, **overrides)
    assert len(fused) >= 10  # (the measured-jacobian variant's episode ends after 11)
    for step, (a, b) in enumerate(zip(fused, reference, strict=True)):
        for key in ("degradation", "hold", "controller_status", "estimator_status", "goal", "normal_threshold"):
            assert a[key] == b[key] or (isinstance(a[key], float) and abs(a[key] - b[key]) <= 1e-9), (step, key)
        assert a["estimated_angle"] == pytest.approx(b["estimated_angle"], abs=1e-9)
        assert a["estimated_contact_offset"] == pytest.approx(b["estimated_contact_offset"], abs=1e-9)
        for key in ("estimated_displacement", "measured_displacement", "contact_wrench", "planned_velocity",
                    "planned_forces", "estimated_object_position"):
            if b[key] is None:
                assert a[key] is None, (step, key)
                continue
            scale = max(1.0, float(np.abs(b[key]).max()))
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-9 * scale, err_msg=f"step {step}, {key}")


def test_kernels_setting_is_checked_and_numpy_keeps_the_numpy_path(dataset) -> None:
    with pytest.raises(ConfigError, match="kernels"):
        load_agent_config(kernels="fast")
    env = gym.make(ENV_ID, task="light")
    env.reset(seed=0)
    agent = QPAgent(kernels="numpy", **QUIET)
    agent.reset(env)
    assert agent.effector_qp.fused is None
    auto = QPAgent(**QUIET)
    auto.reset(env)
    assert (auto.effector_qp.fused is not None) == k.COMPILED
    newton = QPAgent(estimator={"inverse": "newton"}, **QUIET)  # not covered: auto keeps the numpy path
    newton.reset(env)
    assert newton.effector_qp.fused is None
    with pytest.raises(ConfigError, match="newton"):
        QPAgent(kernels="compiled", estimator={"inverse": "newton"}, **QUIET).reset(env)
    env.close()


@pytest.mark.skipif(not k.COMPILED, reason="numba is not installed: no kernels to compile")
@pytest.mark.parametrize("preset", ["qp", "qp_robust"])
def test_the_warm_up_compiles_at_the_reset_and_leaves_the_episode_as_without_it(
        preset: str, dataset, monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernels compile in reset(), not in the episode's first act(); the actions are bitwise an unwarmed agent's."""
    from agents.qp import agent as agent_module

    env = gym.make(ENV_ID, task="light")
    runs = []
    for warm in (True, False):
        monkeypatch.setattr(agent_module, "_KERNELS_WARM", not warm)  # False: reset() warms up
        agent = QPAgent(preset, calibration=dataset)
        obs, _ = env.reset(seed=3)
        agent.reset(env)
        assert agent_module._KERNELS_WARM, "reset() leaves the kernels compiled"
        assert agent.steps == 0 and agent.failures == 0 and agent.info == {}
        actions = []
        for _ in range(40):
            action = agent.act(obs)
            actions.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        runs.append(np.array(actions))
    env.close()
    np.testing.assert_array_equal(runs[0], runs[1])
