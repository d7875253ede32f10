"""The whole compiled step (agents/qp/whole_step.py) against the per-call step it replaces: bit for bit."""

from __future__ import annotations

import daqp
import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp import step_kernels as k
from agents.qp import whole_step as ws
from agents.qp.agent import QPAgent

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"calibration": {"progress": False}}
pytestmark = pytest.mark.skipif(not k.COMPILED, reason="numba is not installed: no compiled step")
#: info entries that are times (they differ between any two runs)
TIMES = {"estimate_time", "control_time", "controller_solve_time", "act_time", "estimator_solve_time"}


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape \
            and np.array_equal(a, b)
    return a == b or (a is None and b is None)


#: qp_robust as the whole step covers it: without the stiffness learnt at rest (estimator.preload_stiffness, which
#: the per-call step takes: the whole step's kernel writes eq. 14 with the model's slope)
MODEL_STIFFNESS = {"estimator": {"preload_stiffness": False}}


def _light_start_with_a_per_call_reference() -> tuple[gym.Env, np.ndarray, QPAgent, QPAgent]:
    """The light block's start (seed 0) and two ``qp`` agents reset on it: the default and one on the per-call step."""
    env = gym.make(ENV_ID, task="light")
    agent, reference = QPAgent("qp", **QUIET), QPAgent("qp", **QUIET)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    reference.reset(env)
    reference.effector_qp.fused.whole(False)
    return env, obs, agent, reference


def _whole_and_per_call(preset: str, task: str, seed: int, check_daqp: bool = False, **overrides) -> dict:
    """A closed loop on the whole step; its observations replayed through the per-call step (whole off)."""
    env = gym.make(ENV_ID, task=task)
    whole = QPAgent(preset, **QUIET, **overrides)
    per_call = QPAgent(preset, **QUIET, **overrides)
    obs, _ = env.reset(seed=seed)
    whole.reset(env)
    fused = whole.effector_qp.fused
    assert fused is not None and fused.whole_on
    observations, actions, infos, took = [], [], [], []
    daqp_checks = 0
    terminated = truncated = False
    while not (terminated or truncated):
        observations.append(obs)
        before = fused.whole_steps
        actions.append(whole.act(obs))
        took.append(fused.whole_steps > before)
        infos.append(dict(whole.info))
        if check_daqp and fused._whole is not None:  # the last condensed problem (a retry's too): both DAQP calls
            solver, b = whole.controller.qp.condensed, fused._whole
            z, _, flag, _ = daqp.solve(solver.H, solver.f, solver.A, solver.upper, solver.lower, solver.sense)
            assert ws.solve_daqp(b.floats, b.ints) == flag
            np.testing.assert_array_equal(b.solution(), z)
            daqp_checks += 1
        obs, _, terminated, truncated, _ = env.step(actions[-1])
    env.reset(seed=seed)
    per_call.reset(env)
    per_call.effector_qp.fused.whole(False)
    replayed = []
    for obs in observations:
        replayed.append((per_call.act(obs), dict(per_call.info)))
    assert per_call.effector_qp.fused.whole_steps == 0
    env.close()
    return {"actions": actions, "infos": infos, "took": took, "replayed": replayed, "fused": fused,
            "daqp_checks": daqp_checks}


@pytest.mark.parametrize("preset, task, overrides", [
    ("qp", "light", {}), ("qp", "heavy", {}), ("qp_robust", "light", MODEL_STIFFNESS),
    ("qp_robust", "heavy", MODEL_STIFFNESS), ("qp_robust", "heavy", {})],
    ids=["qp-light", "qp-heavy", "robust-light", "robust-heavy", "robust-heavy-learnt-stiffness"])
def test_whole_episodes_are_the_per_call_steps_bit_for_bit(preset: str, task: str, overrides: dict) -> None:
    """Every action and every entry of info (but the times) is the per-call step's, bit for bit; the steps
    whose first control problem is infeasible take the controller's retries and report their degradation;
    with the stiffness learnt at rest (the preset's default), eq. 14 scaled by it."""
    run = _whole_and_per_call(preset, task, seed=0, check_daqp=True, **overrides)
    steps = len(run["actions"])
    assert steps >= 40
    for step, (action, info, (want_action, want)) in enumerate(zip(run["actions"], run["infos"], run["replayed"],
                                                                    strict=True)):
        assert action.dtype == np.float32 and np.array_equal(action, want_action), step
        assert set(info) == set(want), step
        for key, value in want.items():
            if key not in TIMES:
                assert _same(info[key], value), (step, key, info[key], value)
    took = np.array(run["took"])
    degraded = np.array([info["degradation"] != "none" for info in run["infos"]])
    assert not np.any(took & degraded), "a degraded plan is the retries', never the whole step's"
    if preset == "qp":
        assert took[1:].all(), "qp's first problems are all feasible: every step but an agent's checked first one"
    else:
        assert took.sum() >= steps // 3 and degraded.sum() > 0, "qp_robust: whole steps and retried ones"
    assert run["daqp_checks"] >= steps - 1 or not overrides and preset == "qp_robust"
    if preset == "qp_robust" and not overrides:
        assert run["infos"][-1]["stiffness_scale"] != 1.0, "the heavy block's stiffness is learnt at rest"
    assert run["fused"]._daqp_in_kernel is ws.DAQP_IN_KERNEL


def test_the_kernel_calls_daqp_only_where_its_layout_is_known(recwarn: pytest.WarningsChecker) -> None:
    """DAQP in the kernel for the daqp release whose structs it lays out; a disagreeing call warns and turns
    itself off, and the steps go on bit for bit with DAQP called from Python."""
    from importlib.metadata import version

    assert ws.DAQP_IN_KERNEL == (version("daqp") == ws.DAQP_LAYOUT_VERSION)
    env, obs, agent, reference = _light_start_with_a_per_call_reference()
    fused = agent.effector_qp.fused
    for step in range(12):
        if step == 4 and ws.DAQP_IN_KERNEL:  # a call that disagrees (a wrong z): warned, then DAQP from Python
            solver = agent.controller.qp.condensed
            z, _, flag, _ = daqp.solve(solver.H, solver.f, solver.A, solver.upper, solver.lower, solver.sense)
            fused._check_daqp_call(fused._whole, z + 1.0, flag)
            assert fused._daqp_in_kernel is False
            assert any("disagrees with daqp.solve" in str(w.message) for w in recwarn.list)
        before = fused.whole_steps
        action = agent.act(obs)
        assert step == 0 or fused.whole_steps == before + 1  # (an agent's first step may check the condensed QPs)
        assert np.array_equal(action, reference.act(obs)), step
        obs, *_ = env.step(action)
    env.close()


def test_the_step_hands_over_to_the_per_call_step_and_back_bit_for_bit() -> None:
    """Steps taken by the per-call step amid whole ones (the wrist pose and the forces handed over both ways)
    give the per-call step's actions; a step the kernel refuses (a reading that is not finite) changes nothing
    and hands the last wrist pose to the per-call step."""
    env, obs, agent, reference = _light_start_with_a_per_call_reference()
    fused = agent.effector_qp.fused
    for step in range(14):
        fused.whole(step not in (4, 5, 9))
        before = fused.whole_steps
        action = agent.act(obs)
        assert step == 0 or fused.whole_steps == before + fused.whole_on, step  # (0: warmed or checked)
        assert np.array_equal(action, reference.act(obs)), step
        assert agent.info["estimated_angle"] == reference.info["estimated_angle"], step
        obs, *_ = env.step(action)
    env.close()
    b = fused._whole
    kept = b.floats.copy(), agent.estimator.angle, agent.controller.previous_forces
    seen = np.asarray(obs, dtype=np.float64).copy()
    seen[7] = np.nan  # the F/T's x force: the cup model's queries refuse it
    assert fused.whole_step(seen, agent._tare, agent._action_scale) is None
    assert agent.estimator.angle == kept[1] and agent.controller.previous_forces is kept[2]
    changed = b.floats != kept[0]
    assert not changed[ws.F_PREV_POS:ws.F_HAS_PREV + 1].any(), "the last wrist pose kept"
    assert not changed[ws.F_PREV_FORCES:ws.F_HAS_PREV_FORCES + 1].any(), "the last forces kept"
    position, rotation = fused._previous_wrist
    np.testing.assert_array_equal(position, kept[0][ws.F_PREV_POS:ws.F_PREV_POS + 3])
    np.testing.assert_array_equal(rotation.ravel(), kept[0][ws.F_PREV_ROT:ws.F_PREV_ROT + 9])


def test_pure_python_bodies_give_the_compiled_answers() -> None:
    """The whole step's kernels' Python bodies (numba's ``py_func``) give the compiled answers."""
    env = gym.make(ENV_ID, task="heavy")
    agent = QPAgent("qp_robust", **QUIET, **MODEL_STIFFNESS)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    fused = agent.effector_qp.fused
    est_vec, ctl_vec = agent.estimator.qp.parameter_vector, agent.controller.qp.parameter_vector
    solver = agent.controller.qp.condensed
    for _ in range(60):  # the block tilted, until a step's first control problem is feasible
        obs, *_ = env.step(agent.act(obs))
        b = fused._whole
        seen = np.asarray(obs, dtype=np.float64)
        if b is None or agent.info["estimated_angle"] < 0.1:
            continue
        kept = b.floats.copy(), b.ints.copy(), est_vec.copy(), ctl_vec.copy(), b.work.copy()
        assert ws.prepare(seen, b.floats, b.ints, est_vec, ctl_vec, b.work) == ws.READY  # the agent's own buffers
        z, _, flag, _ = daqp.solve(solver.H, solver.f, solver.A, solver.upper, solver.lower, solver.sense)
        if flag in (1, 2):
            break
    env.close()
    assert flag in (1, 2)
    floats, ints, e, c, work = kept
    assert ws.prepare.py_func(seen, floats, ints, e, c, work) == ws.READY
    np.testing.assert_allclose(floats, b.floats, rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(ints, b.ints)
    for got, want in ((e, est_vec), (c, ctl_vec), (work, b.work)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)
    results = []
    for kernel in (ws.finish, ws.finish.py_func):
        floats, work, action = b.floats.copy(), b.work.copy(), np.empty(6, dtype=np.float32)
        assert kernel(z, floats, b.ints, work, action)
        results.append(np.concatenate([floats, work, action]))
    np.testing.assert_allclose(results[1], results[0], rtol=1e-12, atol=1e-13)
