"""The condensed QPs (agents/qp/condensed.py) against DAQP on the full problems, their guards and Python bodies."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp import condensed
from agents.qp import step_kernels as k
from agents.qp.agent import QPAgent

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"calibration": {"progress": False}}
pytestmark = pytest.mark.skipif(not k.COMPILED, reason="numba is not installed: no compiled step to condense")


def _close(got: np.ndarray, want: np.ndarray, tol: float = 1e-9) -> None:
    scale = max(1.0, float(np.max(np.abs(want))))
    np.testing.assert_allclose(got, want, rtol=0, atol=tol * scale)


def _episode_problems(preset: str, task: str, steps: int = 80, **overrides):
    """A compiled agent's closed loop; after each act() its two problems' parameters, as the last solve left them."""
    env = gym.make(ENV_ID, task=task)
    agent = QPAgent(preset, kernels="compiled", **QUIET, **overrides)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(agent.act(obs))
        yield agent
        if terminated or truncated:
            break
    env.close()


# qp_robust on the heavy block: the episode before the learnt stiffness, and with it capped at 1.3x (the nominal
# heavy block reads 1.62x; then one step's control problem is so flat that the two solutions differ by 6e-7 in v)
@pytest.mark.parametrize("preset, task, overrides", [
    ("qp", "light", {}), ("qp_robust", "heavy", {"estimator": {"preload_stiffness": False}}),
    ("qp_robust", "heavy", {"estimator": {"stiffness_range": (0.5, 1.3)}})],
    ids=["qp-light", "qp_robust-heavy", "qp_robust-heavy-stiffness"])
def test_condensed_solves_are_the_full_problems_solutions(preset: str, task: str, overrides: dict) -> None:
    """Over a whole episode, each step's two problems: the condensed solution is DAQP's on the full problem."""
    steps = 0
    for agent in _episode_problems(preset, task, **overrides):
        fused, est, ctl = agent.effector_qp.fused, agent.estimator, agent.controller
        assert fused._est_condensed is True and ctl.qp.condensed is not None and ctl.qp.condensed.checked is True
        x = np.empty(14)
        assert condensed.estimation_solve(est.qp.parameter_vector, fused._est_at, fused._est_q_v,
                                          est.config.offset_regularization, x)
        full = est.qp.solve_daqp()
        assert full.ok
        _close(x[:12], full.values["v"])
        assert x[12] == pytest.approx(float(full.values["offset_rate"]), abs=1e-9)
        assert x[13] == pytest.approx(full.objective, rel=1e-9, abs=1e-12)
        mine, full = ctl.qp.condensed.solve(ctl.qp), ctl.qp.solve_daqp(condensed=False)
        assert mine is not None and mine.status == full.status
        if full.ok:
            for name in full.values:
                _close(mine.values[name], full.values[name])
            assert mine.objective == pytest.approx(full.objective, rel=1e-8, abs=1e-10)
        steps += 1
    assert steps >= 40 and ctl.qp.condensed.condensed_solves > steps
    assert fused.one_call_steps >= steps - 1, "each step but the checked first one estimated in one kernel call"


def test_an_infeasible_control_problem_is_infeasible_condensed_too() -> None:
    """The controller's retries read DAQP's certificate: a threshold no edge can carry is infeasible either way."""
    for agent in _episode_problems("qp_robust", "light", steps=5):
        qp = agent.controller.qp
        qp.set(agent.controller.p_threshold, 1e4)  # N per edge end: more than the seal can press
        mine, full = qp.condensed.solve(qp), qp.solve_daqp(condensed=False)
        assert full.status == "daqp_exitflag_-1" and mine is not None and mine.status == full.status
        assert not mine.ok and mine.values is None


def test_the_guards_turn_condensing_off_for_another_problem(recwarn: pytest.WarningsChecker) -> None:
    """A problem with another constraint is not condensed; a condensed solve that disagrees turns itself off."""
    import cvxpy as cp

    from agents.qp.fused_step import _control_condensable

    agent = next(_episode_problems("qp", "light", steps=1))
    controller = agent.controller
    assert _control_condensable(controller)
    original = controller.problem
    controller.problem = cp.Problem(original.objective, [*original.constraints, controller.v[6] <= 0.01])
    assert not _control_condensable(controller), "an extra constraint: the condensed problem is not this one"
    controller.problem = original
    assert condensed.estimation_signature(agent.estimator.problem) == condensed.ESTIMATION_STRUCTURE
    # a condensed problem that is not the controller's (another eq. 15 weight) fails its first check
    solver = condensed.CondensedControl(controller, agent.effector_qp.fused._ctl_at)
    solver.const[46] *= 50.0
    assert solver.solve(controller.qp) is None and solver.checked is False
    assert any("disagrees" in str(w.message) for w in recwarn.list)
    assert solver.solve(controller.qp) is None, "turned off: the full problem is solved"


def test_pure_python_bodies_give_the_compiled_answers() -> None:
    """The condensing kernels' Python bodies (numba's ``py_func``) give the compiled answers."""
    agent = next(_episode_problems("qp_robust", "heavy", steps=3))
    fused, est, ctl = agent.effector_qp.fused, agent.estimator, agent.controller
    x, y = np.empty(14), np.empty(14)
    args = (est.qp.parameter_vector, fused._est_at, fused._est_q_v, est.config.offset_regularization)
    assert condensed.estimation_solve(*args, x) and condensed.estimation_solve.py_func(*args, y)
    np.testing.assert_allclose(y, x, rtol=1e-13, atol=1e-15)
    solver = ctl.qp.condensed
    assert condensed.control_condense(ctl.qp.parameter_vector, solver.at, solver.const, solver.work, solver.rows)
    compiled = solver.work.copy()
    solver.work[:] = 0.0
    assert condensed.control_condense.py_func(ctl.qp.parameter_vector, solver.at, solver.const, solver.work,
                                              solver.rows)
    np.testing.assert_allclose(solver.work, compiled, rtol=1e-12, atol=1e-14)
    buf, LG = fused._buf.copy(), np.random.default_rng(1).normal(size=(3, 6, 6))
    pose = (agent.task.initial_wrist_position, np.eye(3), np.arange(6.0))
    outs = []
    for kernel in (condensed.estimation_step, condensed.estimation_step.py_func):
        mine, vec, final = buf.copy(), est.qp.parameter_vector.copy(), np.empty(k.STATE_SIZE + 6)
        assert kernel(fused.geometry, mine, buf[condensed.STEP_X:condensed.STEP_X + 6].copy(), LG, vec, fused._est_at,
                      *pose, final)
        outs.append(np.concatenate([mine, vec, final]))
    np.testing.assert_allclose(outs[1], outs[0], rtol=1e-12, atol=1e-14)
    n = np.empty(6)
    E = np.random.default_rng(0).normal(size=(5, 6))
    assert condensed.edge_null_vector.py_func(E, n)
    assert np.abs(E @ n).max() < 1e-12 and np.linalg.norm(n) == pytest.approx(1.0) and n[4] > 0
