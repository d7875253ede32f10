"""The QP agent under a real rig's variations (issue 12): low friction, F/T bias, targets, table errors.

Item 1: the paper's agent slips at low friction, the robust preset tilts at every finger
offset. Item 2: a constant F/T bias at the rig's level, removed with the free-space
reading the start's tare records (not the simulator's bias). Item 3: targets 20-80 deg
and table errors of +-3 mm.

The tests read the environment's truth to judge the agent; the agents get the nominal
task, their calibration data and observations only (not the true friction).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp.agent import QPAgent
from agents.qp.config import QPAgentConfig, load_agent_config
from agents.registry import make_agent
from suction_gym.config import ConfigError

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"progress": False}
#: the agent before the stiffness learnt at rest (the arms that pin what an earlier switch buys)
MODEL_STIFFNESS = {"estimator": {"preload_stiffness": False}}


def _run(env: gym.Env, agent: QPAgent, seed: int) -> tuple[dict, list[float]]:
    """One episode on ``env`` (closed after it): the last info and the agent's estimate at each step (deg)."""
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    terminated = truncated = False
    estimates = []
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        estimates.append(float(np.rad2deg(agent.info.get("estimated_angle", np.nan))))
    env.close()
    return info, estimates


def _episode(agent: QPAgent, seed: int = 0, **env_kwargs) -> tuple[dict, QPAgent]:
    info, _ = _run(gym.make(ENV_ID, **env_kwargs), agent, seed)
    return info, agent


def _heavy_suite_episode(seed: int, **overrides) -> tuple[dict, QPAgent, list[float]]:
    """The robust suite's heavy scenario at ``seed`` with ``qp_robust`` (``overrides`` on its config)."""
    from agents.experiments.robust import make_env, robust_suite

    heavy = {s.name: s for s in robust_suite()}["heavy"]
    agent = make_agent("qp_robust", calibration=QUIET, **overrides)
    info, estimates = _run(make_env(heavy), agent, seed)
    return info, agent, estimates


def test_the_robust_preset_moves_only_named_switches_off_the_paper() -> None:
    robust, paper = load_agent_config("qp_robust").controller, QPAgentConfig().controller
    changed = {f for f in robust.__dataclass_fields__ if getattr(robust, f) != getattr(paper, f)}
    assert changed == {"friction", "friction_margin", "normal_force", "late_normal_force", "threshold_relaxation",
                       "step_fractions", "preload_weight", "displacement_step", "preload_displacement_step",
                       "max_goal_step_deg", "displacement_step_relaxation", "cone_slack_weight",
                       "cone_slack_angle_deg", "drop_unliftable_margin"}
    assert paper.threshold_relaxation == () and paper.step_fractions == () and paper.preload_weight is None
    assert paper.cone_slack_weight is None and paper.friction_margin == 0.0, "the paper's choices are the defaults"
    assert not paper.drop_unliftable_margin
    assert paper.displacement_step is None and paper.displacement_step_relaxation == ()
    assert paper.max_goal_step_deg == 1.0, "the paper's reference: 1 deg per step"
    assert QPAgentConfig().tare == "none" and load_agent_config("qp_robust").tare == "free_space"
    robust_est, paper_est = load_agent_config("qp_robust").estimator, QPAgentConfig().estimator
    assert {f for f in robust_est.__dataclass_fields__
            if getattr(robust_est, f) != getattr(paper_est, f)} == {"start_height", "pad_range", "max_rate_deg",
                                                                   "table_lean", "preload_stiffness",
                                                                   "rest_angle_deg"}
    assert paper_est.start_height == "none", "the paper's estimator believes the nominal top"
    assert not paper_est.preload_stiffness, "the paper's agent: the calibrated cup model's stiffness"
    assert paper_est.max_rate_deg is None and paper_est.table_lean == 0.0 and paper.cone_slack_angle_deg == 0.0
    qp = load_agent_config("qp")
    assert dataclasses.replace(qp.controller, friction=None) == paper and qp.controller.friction == 1.0, \
        "the qp preset is the paper's agent: only the paper's friction of 1.0 written out"
    assert qp.tare == "none" and qp.estimator == paper_est


@pytest.mark.slow
def test_the_paper_agent_slips_at_half_the_friction_it_is_told() -> None:
    info, agent = _episode(QPAgent(calibration=QUIET), task="light", perturbation={"friction": 0.5})
    assert info["failure"] == "edge_slipped" and not info["is_success"]


@pytest.mark.slow
@pytest.mark.parametrize("env_kwargs", [
    {"task": "light", "perturbation": {"friction": 0.4}},
    {"task": "light", "finger_offset": 0.00768, "tilt_direction": "ccw", "perturbation": {"friction": 0.4}},
    {"task": "light", "finger_offset": 0.01536, "perturbation": {"friction": 1.0}},
    {"task": "light", "finger_offset": 0.0, "perturbation": {"friction": 0.6}},
    {"task": "light", "finger_offset": -0.01536, "tilt_direction": "ccw", "perturbation": {"friction": 0.4}},
    {"task": "light", "finger_offset": -0.02304, "perturbation": {"friction": 0.4}},
    {"task": "light", "finger_offset": -0.02304, "perturbation": {"friction": 1.0}},
    {"task": "heavy", "perturbation": {"friction": 0.4}},
])
def test_the_robust_agent_tilts_at_low_friction(env_kwargs: dict) -> None:
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET), **env_kwargs)
    assert info["failure"] is None and info["is_success"], info["failure"]
    assert np.rad2deg(info["object_angle"]) == pytest.approx(60.0, abs=1.5)
    assert agent.degradations["hold"] == 0
    assert agent.info["friction"] == pytest.approx(0.4 * 0.85), "it solved with the told friction less its margin"


#: A constant bias at the real rig's level (0.3 N per force axis, 15 N mm per torque axis).
RIG_BIAS = (0.3, -0.3, 0.3, 0.015, -0.015, 0.015)


def test_the_free_space_reading_is_the_bias_the_start_tares() -> None:
    """The approach records what the sensor reads in free space; the observations keep the bias."""
    env = gym.make(ENV_ID, task="light", perturbation={"ft_bias": RIG_BIAS})
    plain = gym.make(ENV_ID, task="light")
    obs, _ = env.reset(seed=3)
    obs_plain, _ = plain.reset(seed=3)
    reading = env.unwrapped.free_space_reading
    std = env.unwrapped.scene.sensor.noise_std / np.sqrt(env.unwrapped.config.start.tare_samples)
    assert np.all(np.abs(reading - np.asarray(RIG_BIAS)) < 5.0 * std + 1e-4), "bias plus averaged noise"
    assert np.all(np.abs(plain.unwrapped.free_space_reading) < 5.0 * std + 1e-4)
    np.testing.assert_allclose(obs[7:13] - obs_plain[7:13], RIG_BIAS, atol=1e-9,
                               err_msg="the observation is not biased with it (the noise draws are the same)")
    instant = gym.make(ENV_ID, task="light", start={"procedure": "instant"})
    instant.reset(seed=0)
    assert instant.unwrapped.free_space_reading is None
    for e in (env, plain, instant):
        e.close()


def test_the_agent_tares_with_the_free_space_reading_only() -> None:
    """The tare subtracts the env's free-space reading (a measurement); without one the reading stays as read."""
    env = gym.make(ENV_ID, task="light", perturbation={"ft_bias": RIG_BIAS})
    agent = make_agent("qp_robust", calibration=QUIET)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    agent.act(obs)
    assert agent.info["tared"]
    np.testing.assert_array_equal(agent._tare, env.unwrapped.free_space_reading)
    instant = gym.make(ENV_ID, task="light", start={"procedure": "instant"})
    obs, _ = instant.reset(seed=0)
    agent.reset(instant)
    agent.act(obs)
    assert not agent.info["tared"]
    np.testing.assert_array_equal(agent._tare, np.zeros(6))
    env.close()
    instant.close()


@pytest.mark.slow
def test_the_robust_agent_tilts_under_the_rigs_bias_and_the_untared_one_does_not() -> None:
    """At the rig's bias level and low friction the tared agent succeeds; the same agent untared fails.

    (Untared, the learnt stiffness rescues this episode too: the untared arm is the agent before it.)
    """
    kwargs = {"task": "light", "perturbation": {"ft_bias": RIG_BIAS, "friction": 0.5, "pad_thickness": 0.004}}
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET), **kwargs)
    assert info["is_success"], info["failure_reasons"]
    assert agent.info["tared"] and agent.degradations["hold"] == 0
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET, tare="none", **MODEL_STIFFNESS), **kwargs)
    assert not info["is_success"] and not agent.info["tared"]


@pytest.mark.slow
@pytest.mark.parametrize("target, perturbation", [
    (20.0, {}), (45.0, {}), (80.0, {}),
    (60.0, {"table_z_offset": 0.003}), (60.0, {"table_z_offset": -0.003}),
])
def test_the_robust_agent_reaches_targets_and_survives_table_errors(target: float, perturbation: dict) -> None:
    """Targets 20-80 deg at the task's friction and the table 3 mm off, within the task's tolerance, sealed."""
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET), task="light", target_angle_deg=target,
                           perturbation=perturbation)
    assert info["is_success"] and info["failure"] is None and info["sealed"], info["failure_reasons"]
    assert abs(np.rad2deg(info["object_angle"]) - target) <= 3.0


# ---------------------------------------------------------------- the block top's height from the start (item 3)
def test_the_table_share_is_the_middle_of_what_the_tolerances_allow() -> None:
    from agents.qp.agent import table_share

    table, no_pad, pad = (-0.003, 0.003), (0.0, 0.0), (0.0, 0.008)
    assert table_share(0.002, table, no_pad) == pytest.approx(0.002), "no pad: the table is all of it"
    assert table_share(0.005, table, no_pad) == pytest.approx(0.003), "within the table's range"
    assert table_share(-0.005, table, no_pad) == pytest.approx(-0.003)
    assert table_share(-0.0025, table, pad) == pytest.approx(-0.0025), "the top below: no pad can explain it"
    assert table_share(0.009, table, pad) == pytest.approx(0.001), "above the thickest pad: the table is high"
    assert table_share(0.003, table, pad) == 0.0, "a pad explains it: the table stays where it was believed"
    assert table_share(0.02, table, pad) == pytest.approx(0.003) and table_share(-0.01, table, pad) == -0.003
    # table_lean: a top above the believed one that a pad explains leans towards the highest table allowed
    assert table_share(0.002, table, pad, lean=0.25) == pytest.approx(0.0005), "a quarter of the way to 2 mm"
    assert table_share(0.006, table, pad, lean=0.25) == pytest.approx(0.00075), "a quarter of the way to 3 mm"
    assert table_share(0.009, table, pad, lean=0.25) == pytest.approx(0.0015), "from 1 mm a quarter of the way to 3"
    assert table_share(-0.0025, table, pad, lean=0.25) == pytest.approx(-0.0025), "a top below: no lean"
    assert table_share(0.002, table, no_pad, lean=0.25) == pytest.approx(0.002), "no pad: nothing to lean over"


def _first_act(agent: QPAgent, **env_kwargs) -> QPAgent:
    env = gym.make(ENV_ID, **env_kwargs)
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    agent.act(obs)
    env.close()
    return agent


@pytest.mark.parametrize("env_kwargs, top", [
    ({"task": "heavy", "perturbation": {"table_z_offset": 0.0025}}, 0.0025),
    ({"task": "heavy", "perturbation": {"table_z_offset": -0.002}}, -0.002),
    ({"task": "heavy", "perturbation": {"pad_thickness": 0.004}}, 0.004),
    ({"task": "light", "perturbation": {}}, 0.0),
    # the instant start puts the wrist at the believed start (as the real env's reset does): the force differs instead
    ({"task": "light", "perturbation": {"table_z_offset": 0.0015}, "start": {"procedure": "instant"}}, 0.0015),
])
def test_the_start_says_where_the_block_top_is(env_kwargs: dict, top: float) -> None:
    """The wrist's pose and the F/T at the first observation put the top within 0.5 mm of the truth (pad included)."""
    agent = _first_act(make_agent("qp_robust", calibration=QUIET, estimator={"pad_range": [0.0, 0.0]}), **env_kwargs)
    assert agent.effector_qp.start_offset == pytest.approx(top, abs=5e-4)
    table = float(np.clip(agent.effector_qp.start_offset, -0.003, 0.003))
    if abs(table) <= 5e-4:
        table = 0.0  # within the start's resolution: the believed table stands
    assert agent.info["table_offset"] == pytest.approx(table), "no pad told: the table takes it, within its range"
    paper = _first_act(QPAgent(calibration=QUIET), **env_kwargs)
    assert paper.effector_qp.start_offset is None and paper.info["table_offset"] == 0.0, "the paper's: the nominal top"


@pytest.mark.slow
def test_the_heavy_block_on_a_high_table_overshoots_unless_the_start_height_is_believed() -> None:
    """Table +2.5 mm: believing the nominal table the heavy block ends ~3 deg past 60; the start's: within 1.5."""
    kwargs = {"task": "heavy", "perturbation": {"table_z_offset": 0.0025}}
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET, estimator={"pad_range": [0.0, 0.0]}), **kwargs)
    assert info["is_success"] and abs(np.rad2deg(info["object_angle"]) - 60.0) <= 1.5, np.rad2deg(info["object_angle"])
    assert agent.info["table_offset"] == pytest.approx(0.0025, abs=5e-4)
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET, estimator={"start_height": "none"}), **kwargs)
    assert np.rad2deg(info["object_angle"]) - 60.0 > 2.5, "the nominal table's belief overshoots"
    assert agent.info["table_offset"] == 0.0


@pytest.mark.slow
def test_the_robust_preset_believes_a_low_table_from_the_start() -> None:
    """Table -2.5 mm: no pad can put the top below the believed one; the preset lowers the table, ends near 60 deg."""
    kwargs = {"task": "heavy", "perturbation": {"table_z_offset": -0.0025}}
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET), **kwargs)
    assert info["is_success"] and abs(np.rad2deg(info["object_angle"]) - 60.0) <= 1.5, np.rad2deg(info["object_angle"])
    assert agent.info["table_offset"] == pytest.approx(-0.0025, abs=5e-4)
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET, estimator={"start_height": "none"}), **kwargs)
    assert np.rad2deg(info["object_angle"]) < 59.0, "the nominal table's belief stops short"


@pytest.mark.slow
def test_the_softened_cones_free_the_heavy_block_held_at_eight_degrees() -> None:
    """Robust suite, heavy, seed 26 (true mu 0.83): past 7 deg every problem within the told cones is infeasible.

    Without the softened cones the agent holds there for good; with them it plans the least violation and ends
    at 60 deg without slipping (the true friction carries it). Both arms are the agent before the learnt
    stiffness, which reaches 60 deg there without softened cones.
    """
    info, agent, _ = _heavy_suite_episode(26)
    assert info["is_success"], info["failure_reasons"]
    for overrides, success in ((MODEL_STIFFNESS, True),
                               ({**MODEL_STIFFNESS, "controller": {"cone_slack_weight": None}}, False)):
        info, agent, _ = _heavy_suite_episode(26, **overrides)
        assert info["is_success"] == success, (overrides, np.rad2deg(info["object_angle"]), info["failure_reasons"])
        if success:
            assert agent.degradations["soft_cone"] > 0 and info["max_edge_slip"] < 1e-3
        else:
            assert np.rad2deg(info["object_angle"]) < 10.0 and agent.degradations["hold"] > 50


# ---------------------------------------------------------------- a block not liftable within the margin
@pytest.mark.parametrize("friction", [0.4, pytest.param(1.0, marks=pytest.mark.slow)])
def test_the_heavy_block_at_five_mm_tilts_at_the_told_friction_and_is_held_flat_within_the_margin(
        friction: float) -> None:
    """Heavy block, finger +5 mm: within the margin's cones (0.85 x 0.4) its lift-off asks for 86 N of push,
    beyond the cup's calibration data, so the plans hold it flat for good (sealed: the safe failure). The robust
    agent sees that from the statics at the start and plans at the told 0.4 itself: it tilts to the target at
    a true friction of 0.4 (the told one) and 1.0, the edge hardly slipping. Softened cones on the flat block
    (``cone_slack_angle_deg`` 0) instead ask for the wrench change that breaks the seal."""
    kwargs = {"task": "heavy", "finger_offset": 0.005, "perturbation": {"friction": friction}}
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET), **kwargs)
    assert info["is_success"], (np.rad2deg(info["object_angle"]), info["failure_reasons"])
    assert info["max_edge_slip"] < 1e-3 and agent.degradations["cone_margin"] == 1
    assert agent.info["friction"] == pytest.approx(0.4), "the cones at the told friction, not below, not above"
    within_margin = {"controller": {"drop_unliftable_margin": False}}
    info, agent = _episode(make_agent("qp_robust", calibration=QUIET, **within_margin), **kwargs)
    assert not info["is_success"] and np.rad2deg(abs(info["object_angle"])) < 1.0, "held flat"
    assert info["sealed"] and not info["seal_broken"] and agent.degradations["hold"] > 40
    assert agent.degradations["cone_margin"] == 0 and agent.info["friction"] == pytest.approx(0.34)
    if friction == 0.4:
        soft = {"controller": {"drop_unliftable_margin": False, "cone_slack_angle_deg": 0.0}}
        info, _ = _episode(make_agent("qp_robust", calibration=QUIET, **soft), **kwargs)
        assert info["failure"] == "seal_broken", "the softened cones on the flat block break the seal"


def test_the_margin_goes_only_where_the_block_cannot_be_lifted_within_it() -> None:
    """The start's decision is the believed task's statics against the cup's data: the heavy block at +5 mm
    drops the margin, at its preset's +10 mm (7.8 N of push within the margin) and the light block keep it;
    the paper's agent never decides (its margin is 0); the decision is counted once per episode."""
    from agents.qp.statics import least_push_to_hold

    dropped = {}
    for task, offset in (("heavy", 0.005), ("heavy", 0.01), ("light", 0.0)):
        env = gym.make(ENV_ID, task=task, finger_offset=offset)
        agent = make_agent("qp_robust", calibration=QUIET)
        env.reset(seed=0)
        agent.reset(env)
        dropped[task, offset] = agent.degradations["cone_margin"]
        qp = agent.effector_qp
        lift = least_push_to_hold(env.unwrapped.task, 0.34, 0.0, reserve=0.2)
        assert dropped[task, offset] == int(lift > qp.model.max_push), (task, offset, lift, qp.model.max_push)
        assert qp.controller.friction == pytest.approx(0.4 if dropped[task, offset] else 0.34)
        env.reset(seed=1)
        agent.reset(env)
        assert agent.degradations["cone_margin"] == dropped[task, offset], "decided again at every episode's start"
        env.close()
    assert dropped == {("heavy", 0.005): 1, ("heavy", 0.01): 0, ("light", 0.0): 0}
    env = gym.make(ENV_ID, task="heavy", finger_offset=0.005)
    paper = make_agent("qp", calibration=QUIET, controller={"drop_unliftable_margin": True})
    env.reset(seed=0)
    paper.reset(env)
    assert paper.degradations["cone_margin"] == 0, "no margin to drop"
    env.close()


@pytest.mark.slow
def test_the_bounded_estimate_rate_frees_the_heavy_block_held_at_nine_degrees() -> None:
    """Robust suite, heavy, seed 38: at 9 deg the unbounded estimate swings between 0 and 76 deg, the block at rest.

    The measured wrench is expressed at the estimate, so an estimate a few degrees off reads a wrench that
    throws it further; every plan at those estimates is infeasible and the agent holds for good. With the
    estimate's change bounded per step (``estimator.max_rate_deg``) it follows the block to 60 deg. The unbounded
    arm is the agent before the learnt stiffness (with it the unbounded estimate reaches 60 deg there as well).
    """
    for overrides, success in (({}, True), ({"estimator": {"max_rate_deg": None, "preload_stiffness": False}},
                                            False)):
        info, _, estimates = _heavy_suite_episode(38, **overrides)
        assert info["is_success"] == success, (overrides, np.rad2deg(info["object_angle"]), info["failure_reasons"])
        steps = np.abs(np.diff(estimates))
        if success:
            assert np.max(steps) <= 3.0 + 1e-9
        else:
            assert np.rad2deg(info["object_angle"]) < 10.0 and np.max(steps) > 20.0, "the estimate's limit cycle"


# ---------------------------------------------------------------- the cup's stiffness, learnt while the block rests
def test_the_stiffness_learnt_at_rest_follows_the_cup() -> None:
    """Heavy block: the bending stiffness read over the flat block's steps rises with the simulated cup's.

    Against the model's slope at the preload (the calibration hardly spans it) the nominal cup reads about
    1.6: the scale corrects the model where the plans are made, not only the cup. The paper's agent and
    the switch off keep the model's (1.0).
    """
    agent = make_agent("qp_robust", calibration=QUIET)
    learnt = {}
    for scale in (0.7, 1.4):
        info, _ = _episode(agent, task="heavy", perturbation={"cup_stiffness_scale": scale})
        assert info["is_success"], info["failure_reasons"]
        learnt[scale] = agent.info["stiffness_scale"]
    assert 1.6 < learnt[1.4] / learnt[0.7] < 2.4, learnt
    for off in (make_agent("qp", calibration=QUIET),
                make_agent("qp_robust", calibration=QUIET, estimator={"preload_stiffness": False})):
        _episode(off, task="heavy", perturbation={"cup_stiffness_scale": 1.4})
        assert off.info["stiffness_scale"] == 1.0


@pytest.mark.parametrize("seed", [56, pytest.param(31, marks=pytest.mark.slow),
                                  pytest.param(36, marks=pytest.mark.slow)])
def test_the_learnt_stiffness_keeps_the_seal_of_heavy_blocks_at_lift_off(seed: int) -> None:
    """Robust suite, heavy, seeds 56, 31, 36 (blocks 1.24-1.48x the nominal mass, cups 1.09-1.21x as stiff).

    With the model's stiffness the plans at lift-off realise more wrench change than planned and the seal
    breaks within a few steps; with the stiffness learnt on the flat block (``estimator.preload_stiffness``)
    the block tilts to 60 deg.
    """
    info, agent, _ = _heavy_suite_episode(seed)
    assert info["is_success"], (np.rad2deg(info["object_angle"]), info["failure_reasons"])
    assert agent.info["stiffness_scale"] > 1.2
    info, _, _ = _heavy_suite_episode(seed, estimator={"preload_stiffness": False})
    assert info["failure"] == "seal_broken", info["failure_reasons"]


@pytest.mark.parametrize("estimator, name", [({"stiffness_range": (1.2, 2.0)}, "stiffness_range"),
                                             ({"stiffness_min_steps": 0}, "stiffness_min_steps"),
                                             ({"rest_angle_deg": 0.0}, "rest_angle_deg")])
def test_bad_rest_settings_are_refused_by_name(estimator: dict, name: str) -> None:
    with pytest.raises(ConfigError, match=name):
        load_agent_config("qp_robust", estimator=estimator)


def test_the_learnt_stiffness_takes_the_per_call_step_at_rest_then_the_whole_step() -> None:
    """While the block rests each step is the per-call one (it reads the rest); once lifted the whole step
    takes over, eq. 14 scaled by the learnt stiffness (bit for bit the per-call step's:
    tests/test_whole_step.py); the light block learns none."""
    from agents.qp import step_kernels

    if not step_kernels.COMPILED:
        pytest.skip("numba is not installed: no compiled step")
    for task, learns in (("heavy", True), ("light", False)):
        agent = make_agent("qp_robust", calibration=QUIET)
        info, _ = _episode(agent, task=task)
        assert info["is_success"]
        fused = agent.effector_qp.fused
        assert (agent.info["stiffness_scale"] != 1.0) == learns
        assert 0 < fused.whole_steps < agent.steps, fused.whole_steps


def test_the_heavy_block_at_five_mm_is_statically_feasible_from_a_true_friction_of_04() -> None:
    """Statics (any controller): at finger +5 mm the heavy block can be lifted and held at every tilt to 60 deg
    within 80 % of the seal's limits at mu 0.4 and 1.0; at mu 0.2 no cup wrench lifts it; at the robust agent's
    own cones (0.34) the lift-off asks for a push of tens of newtons (held flat, unless the margin is dropped)."""
    from agents.qp.statics import least_push_to_hold

    task = gym.make(ENV_ID, task="heavy", finger_offset=0.005).unwrapped.task
    for mu in (0.4, 1.0):
        pushes = [least_push_to_hold(task, mu, angle, reserve=0.2) for angle in (0.0, 5.0, 30.0, 60.0)]
        assert all(p < 5.0 for p in pushes), (mu, pushes)
    assert least_push_to_hold(task, 0.2, 0.0, reserve=0.2) == float("inf")
    assert least_push_to_hold(task, 0.34, 0.0, reserve=0.2) > 50.0
    assert least_push_to_hold(task, 0.34, 0.0) < least_push_to_hold(task, 0.34, 0.0, reserve=0.2)
