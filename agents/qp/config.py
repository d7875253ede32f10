"""The QP agent's configuration, frozen and strict; its presets ship in ``agents/presets`` (``qp.yaml``...)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from suction_gym.config import ConfigError, find_preset, load_preset_config, preset_names

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

#: Where the agent presets are shipped: ``agents/presets/*.yaml`` (package data).
AGENT_PRESETS = ("agents", "presets")
#: The QP agent's default preset.
DEFAULT_PRESET = "qp"
#: Backends: the fast path, and cvxpy solvers through ``prob.solve``.
BACKENDS = ("daqp", "clarabel", "cvxopt", "osqp")
#: What the estimator makes of the block top's height at the start (``EstimatorConfig.start_height``).
START_HEIGHTS = ("none", "table", "contact")


@dataclass(frozen=True)
class CalibrationConfig:
    """Where the cup model's data come from.

    Attributes:
        n_samples, seed: the rig run (collected once, then cached on disk).
        cache_dir: cache folder; None: ``$SUCTION_GYM_CACHE`` or ``~/.cache/suction_gym``.
        dataset: a data-set file (``.npz``) to use instead of the rig.
        rig: overrides of :class:`suction_gym.calibration.rig.RigConfig` fields.
        progress: show the rig's progress bar when collecting.
    """

    n_samples: int = 2000
    seed: int = 0
    cache_dir: str | None = None
    dataset: str | None = None
    rig: dict[str, Any] = field(default_factory=dict)
    progress: bool = True


@dataclass(frozen=True)
class ModelConfig:
    """Options of :class:`agents.qp.cup_model.LocallyLinearCupModel` (method, k, ridges...)."""

    method: str = "llr"
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EstimatorConfig:
    """State estimation (paper Sec. 5).

    Attributes:
        regularization: diagonal of ``Q_v`` (eq. 7) on the block's (v, w), J/m^2 and J/rad^2.
        inverse: how the measured wrench gives the cup's displacement: ``"model"``
            (the cup model's inverse query) or ``"newton"`` (one Newton step of the
            forward model from the predicted displacement).
        iterations: QP solves per step, relinearising at the new estimate.
        max_angle_deg: the estimate's upper bound.
        max_rate_deg: None (the paper's: none) or the most the estimated tilt changes in one
            step (deg). The block turns with the wrist and the cup's bend, a degree or two
            per step; the measured wrench is expressed at the estimate, so an estimate a few
            degrees off reads a wrench that throws it further (a limit cycle of 0 -> 76 deg
            with the block at rest at 9 deg was seen): the bound damps that loop.
        slope: the cup model's slope used for the energy Hessian and eq. 14:
            ``"jacobian"`` (its raw local fit) or ``"stiffness"`` (the paper's symmetric
            positive-definite K); see :mod:`agents.qp.local_model`.
        linearise_at: where the cup model is linearised: ``"measured"`` (the displacement
            for the measured wrench) or ``"predicted"`` (the previous estimate's, with
            the current wrist pose).
        estimate_contact_offset: also estimate the contact frame's offset along the
            face normal (Sec. 3.3: contact locations are estimated), within
            ``max_contact_offset`` (m); ``offset_regularization`` (J/m^2) weighs its change.
        start_height: what the estimator makes of where the block's top is at the start
            (:meth:`agents.qp.estimator.TiltEstimator.start_offset`: the wrist's pose and
            the F/T reading at the first observation against the believed geometry and the
            cup model's displacement for that reading): ``"none"`` (the believed top, the
            paper's choice), ``"table"`` (the table is higher than believed: the pivot edge
            and the block move with it; a pad is left to the estimated contact offset) or
            ``"contact"`` (all of it the lip's offset, where the estimated contact offset
            starts). The start sees only the sum of table and pad: with ``"table"``, the
            table's share is the one nearest the believed table that the rig's tolerances
            allow, the table within ``table_range`` and a pad within ``pad_range`` (m)
            (:func:`agents.qp.agent.table_share`; ``pad_range (0, 0)`` gives the table all
            of it, within its range), and a share within ``start_resolution`` (m, the
            start's own error: the cup's compression at the preload is known only as well
            as its stiffness) leaves the believed table.
        table_lean: with ``"table"``, a top above the believed one that a pad could explain
            leaves the table this share of the way from that nearest table to the highest the
            tolerances allow (0: the nearest, the previous rule). The start cannot tell a
            high table from a pad; the estimator takes a high table for a pad and the block
            ends past the goal (0.76 deg per mm on the heavy block), and it ends short of the
            goal by itself (about 0.6 deg): leaning towards the high table balances the two
            errors over the tolerances' interval, where the nearest table spends all the
            tolerance on one side.
        preload_stiffness: learn the cup's effective stiffness while the block rests: over the steps whose
            plan was the flat block's (the block held still, so the cup's displacement follows from the
            wrist alone), the measured change of the cup's bending torques (about the lip's x and y) against
            the cup model's for the wrist's change (least squares of one scale; the forces' normal share is
            the pad's in series as much as the cup's); eq. 14's slope in the control QP is scaled by it
            from then on. A cup stiffer than calibrated (or softer, or a pad in series) otherwise realises
            a larger (smaller) wrench change than planned, and on a heavy block the plans at lift-off break
            the seal. False: the model's stiffness, the paper's choice. Taken within ``stiffness_range``,
            from ``stiffness_min_steps`` increments on.
        rest_angle_deg: the rest's estimate (``preload_stiffness``) is taken until the estimate first passes
            this tilt (deg): the block has lifted.
    """

    regularization: tuple[float, ...] = (1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4)
    inverse: str = "model"
    iterations: int = 1
    max_angle_deg: float = 120.0
    max_rate_deg: float | None = None
    slope: str = "stiffness"
    linearise_at: str = "predicted"
    estimate_contact_offset: bool = True
    max_contact_offset: float = 0.012
    offset_regularization: float = 10.0
    start_height: str = "none"
    table_range: tuple[float, float] = (-0.003, 0.003)
    pad_range: tuple[float, float] = (0.0, 0.0)
    start_resolution: float = 0.0005
    table_lean: float = 0.0
    preload_stiffness: bool = False
    rest_angle_deg: float = 2.0
    stiffness_range: tuple[float, float] = (0.5, 3.0)
    stiffness_min_steps: int = 2


@dataclass(frozen=True)
class ControlQPConfig:
    """The control QP (paper Sec. 6), weights in J per unit squared (SI).

    Not to be confused with :class:`suction_gym.tasks.ControlConfig`, the environment's
    control period and per-step bounds.

    Attributes:
        friction: the block-table friction coefficient the agent is told, the cones'
            (eq. 9); None: the task's nominal. The QP never solves with another.
        friction_margin: the cones use ``(1 - friction_margin) * friction``: the plan's
            forces are realised through a cup model with errors, and a plan on the cone's
            edge slips when the true friction is the told one. The paper's choice: 0.
        preload_weight: while the block is flat (estimate below ``preload_angle_deg``)
            and the tilt's QP is infeasible, solve the flat block's QP instead: the block
            rests on both bottom edges (a second contact mode, eq. 9 at all four ends,
            eq. 13 with both), does not move, and this weight (J/N) on the far edge's
            normal forces makes the wrist shape the cup's wrench to unload it, so that
            the tilt starts within the cones. None: no such QP, the paper's choice (its
            block always rides on the pivot edge alone).
        preload_angle_deg: see ``preload_weight``.
        threshold_relaxation: when the QP is infeasible, it is solved again with the
            normal-force threshold (eq. 10) scaled by each factor in turn (not below
            ``min_normal_force``). The paper's choice: () (no retry).
        min_normal_force: the floor of a relaxed threshold, N.
        step_fractions: then, still infeasible, solved again with the tilt goal (eq. 1)
            scaled by each fraction in turn, at the most relaxed threshold; a fraction 0
            asks only to hold the tilt while the forces move back within their limits.
            The paper's choice: () (no retry).
        cone_slack_weight: then, still infeasible, solved once more with the edge's cones
            (eq. 9) softened: a slack of at most ``max_cone_slack`` (N) on each end's cone,
            penalised by this weight (J/N), so that the plan violates them least and
            moves the forces back within them (on a flat block the table's face holds it
            meanwhile). None: no slack in the QP, the paper's choice. Still infeasible:
            the agent holds.
        max_cone_slack: see ``cone_slack_weight``, N.
        cone_slack_angle_deg: the softened cones only once the estimate is past this tilt
            (deg): they free a tilted block held where the true friction carries more than the
            told; on a block still flat (the estimate drifts by a degree or two while the cup
            pulls) the wrench they ask for is the flat block's QP's, in one step.
        displacement_step: (m, rad) bounds on the planned change of the cup's displacement
            per step, ``|J_X v| <= (d_t, d_t, d_t, d_r, d_r, d_r)``: eq. 14's local model
            (its K) holds near the displacement it was taken at, and a plan that moves the
            cup far from it realises other forces (a foam pad in series, a softer or
            stiffer cup than calibrated). The flat block then builds its wrench over a few
            steps (the preload QP) instead of in one. None: no bound, the paper's choice.
        preload_displacement_step: the largest bound in the flat block's QP
            (``preload_weight``), where both bottom edges hold the block while its wrench
            is shaped: its first step uses ``displacement_step``, each further one in a row
            ``preload_step_growth`` times the last, up to this. A block that needs a large
            wrench change before it tilts (the cup behind its centre) gets there in a few
            steps; one that needs a small change makes it with the tight bound. None: the
            same as ``displacement_step``; unused without ``displacement_step``.
        preload_step_growth: see ``preload_displacement_step`` (> 1).
        preload_friction_margin: the flat block's QP's cones at ``(1 - this) * friction``
            at all four edge ends; None: ``friction_margin``. While the block is flat its
            wrench is being reshaped in large steps through the cup model, and a cone on
            its edge lets the block slide on its face.
        displacement_step_relaxation: when every retry above is still infeasible, the
            bound is widened by each factor (> 1) in turn and the tilt goal, then its
            ``step_fractions``, tried again (counted as ``trust``): a bound that only
            forbids the move back within the forces' limits must not hold the agent in
            place for good.
        drop_unliftable_margin: at the episode's start, the least push that lifts the believed
            block off its far edge within the margin's cones and the seal's planning limits
            (eq. 8 less ``seal_margin``; statics alone, :func:`agents.qp.statics.least_push_to_hold`)
            is compared with the largest push in the cup's calibration data: when the lift asks for
            more (a push the cup model has never seen) but the told friction's cones do not, the
            cones are at the told friction itself for the episode, ``friction_margin`` dropped
            (counted once as ``cone_margin``; ``info["friction"]`` says so every step). The heavy
            block with the cup 5 mm off its centre needs 86 N of push at 0.85 x 0.4, 4 N at 0.4:
            within the margin it is held flat for good. False: the paper's choice (its margin is 0).
        normal_force / late_normal_force: the pivot-edge normal-force threshold per
            end (eq. 10), N, before and after ``late_angle_deg`` of tilt.
        seal_margin: share of the seal's limits kept in reserve (eq. 8: A W <= (1 - m) b).
        velocity_bound_fraction: share of the action scale the wrist may use (eq. 12).
        max_goal_step_deg: clip of the tilt goal per step (eq. 1).
        rotation_weight / rotation_gain / rotation_follow: Q_w of eq. 15, the share of the
            wrist's rotation away from its start to undo per step, and the share of the
            block's planned rotation the wrist is expected to follow; together the
            expected w_r.
        force_change_weight: Q_dlambda of eq. 16 on the edge forces and on the cup wrench
            (force, torque).
        velocity_weight: Q_vc of eq. 17 on the wrist's linear and angular velocity.
        force_weight: Q_lambda of eq. 17 on the edge forces and on the cup wrench (force, torque).
        max_push_force: an upper bound on the cup's push ``F_z`` (N; None: none). With a strong
            C_rot it makes the wrist turn when the bend needs more push than this.
        planar_wrist: keep the wrist in the tilt's plane (no y motion, no rotation about x
            or z): the tilt is planar, and at large bends the cup model's sparse
            out-of-plane data would otherwise steer the wrist sideways.
        fixed_torsion: keep the cup's twist about the contact normal (the paper's cup is
            5-D compliant; the rig's data hardly span that axis).
        linearise_at: the cup model's linearisation for eq. 6 and 14: ``"shared"``
            (the estimator's; with ``estimator.linearise_at: predicted`` that is the
            displacement predicted from the last estimate and the current wrist pose) or
            ``"estimate"`` (at the new estimated displacement; one more model query).
    """

    friction: float | None = None
    friction_margin: float = 0.0
    preload_weight: float | None = None
    preload_angle_deg: float = 1.0
    threshold_relaxation: tuple[float, ...] = ()
    min_normal_force: float = 0.5
    step_fractions: tuple[float, ...] = ()
    cone_slack_weight: float | None = None
    max_cone_slack: float = 5.0
    cone_slack_angle_deg: float = 0.0
    displacement_step: tuple[float, float] | None = None
    preload_displacement_step: tuple[float, float] | None = None
    preload_step_growth: float = 1.5
    preload_friction_margin: float | None = None
    displacement_step_relaxation: tuple[float, ...] = ()
    drop_unliftable_margin: bool = False
    normal_force: float = 4.0
    late_normal_force: float = 1.5
    late_angle_deg: float = 40.0
    seal_margin: float = 0.2
    velocity_bound_fraction: float = 0.95
    max_goal_step_deg: float = 1.0
    rotation_weight: float = 0.3
    rotation_gain: float = 0.0
    rotation_follow: float = 0.7
    force_change_weight: tuple[float, ...] = (1e-4, 1e-3, 1.0)
    velocity_weight: tuple[float, ...] = (10.0, 0.05)
    force_weight: tuple[float, ...] = (1e-6, 1e-6, 1e-4)
    max_push_force: float | None = None
    planar_wrist: bool = False
    fixed_torsion: bool = True
    linearise_at: str = "shared"


@dataclass(frozen=True)
class PointFingerConfig:
    """The controller's point-finger contact (``effector: point_finger``, Sec. 7.4's comparison).

    In place of the seal's bounds the finger's contact is unilateral: a normal force of
    at least ``min_normal_force`` (eq. 10, >= 0: push only) within an octagonal friction
    cone (eq. 9). The finger is rigid: its contact point moves with the wrist, up to the
    tip's stiff deflection, which eq. 14 models as ``K = stiffness * I``.

    Attributes:
        friction: the finger cone's coefficient; None: ``friction_scale`` times the task's.
        friction_scale: share of the task's finger friction the cone uses (a margin).
        min_normal_force: eq. 10 at the finger, N.
        stiffness: eq. 14's tip stiffness, N/m; None: the task's.
        contact_force: N; below this measured normal force the finger is taken to be off
            the block and the estimate holds its last value.
        preload_tolerance: while the measured finger force differs from the last planned one
            by more than this share of it, the tilt goal is 0 (the finger presses first):
            the quasi-static plan assumes the block already rides on its edge, which a
            flat block resting on its face, or one the finger has not yet loaded, does
            not. Until the estimate passes ``preload_angle_deg``; then ``reload_tolerance``.
        preload_angle_deg / reload_tolerance: see ``preload_tolerance``.
    """

    friction: float | None = None
    friction_scale: float = 0.9
    min_normal_force: float = 0.0
    stiffness: float | None = None
    contact_force: float = 0.2
    preload_tolerance: float = 0.05
    preload_angle_deg: float = 0.5
    reload_tolerance: float = 0.5


@dataclass(frozen=True)
class QPAgentConfig:
    """The QP agent.

    Attributes:
        backend: ``"daqp"`` (the compiled problem's matrices, solved directly) or a cvxpy
            solver through ``prob.solve``: ``"clarabel"``, ``"cvxopt"``, ``"osqp"``.
        fallback: backend tried when the first fails (None: none).
        crosscheck: also solve every control QP with the fallback and record the gap.
        effector: the effector the agent is set up for, ``"suction_cup"`` or
            ``"point_finger"``; None: whatever the task says. A task with another
            effector is refused at ``reset``.
        point_finger: the point-finger contact's settings.
        tare: how the F/T reading is biased before use: ``"none"`` (as read, the paper's
            choice) or ``"free_space"`` (less the rig's free-space reading at the start's
            tare, ``env.unwrapped.free_space_reading``, as a rig operator biases the
            sensor before contact; an env without one leaves the reading as read and
            ``info["tared"]`` says so).
        kernels: the suction cup's step: ``"auto"`` (the compiled kernels of
            :mod:`agents.qp.fused_step` when numba is installed, else numpy), ``"compiled"``
            (those, numba required) or ``"numpy"`` (the reference path the kernels are tested against).
    """

    backend: str = "daqp"
    fallback: str | None = "clarabel"
    crosscheck: bool = False
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    controller: ControlQPConfig = field(default_factory=ControlQPConfig)
    effector: str | None = None
    point_finger: PointFingerConfig = field(default_factory=PointFingerConfig)
    tare: str = "none"
    kernels: str = "auto"

    def __post_init__(self) -> None:
        if self.kernels not in ("auto", "compiled", "numpy"):
            raise ConfigError(f"qp agent kernels must be 'auto', 'compiled' or 'numpy', got {self.kernels!r}")
        if self.tare not in ("none", "free_space"):
            raise ConfigError(f"qp agent tare must be 'none' or 'free_space', got {self.tare!r}")
        if self.effector is not None and self.effector not in ("suction_cup", "point_finger"):
            raise ConfigError(f"qp agent effector must be 'suction_cup', 'point_finger' or null, got {self.effector!r}")
        f = self.point_finger
        if f.min_normal_force < 0.0:
            raise ConfigError(f"point_finger.min_normal_force must be >= 0 (push only), got {f.min_normal_force}")
        if not 0.0 < f.friction_scale <= 1.0:
            raise ConfigError(f"point_finger.friction_scale must lie in (0, 1], got {f.friction_scale}")
        if self.estimator.linearise_at not in ("measured", "predicted"):
            raise ConfigError(f"estimator.linearise_at must be 'measured' or 'predicted', "
                              f"got {self.estimator.linearise_at!r}")
        if self.estimator.start_height not in START_HEIGHTS:
            raise ConfigError(f"estimator.start_height must be one of {START_HEIGHTS}, "
                              f"got {self.estimator.start_height!r}")
        if self.estimator.max_rate_deg is not None and not self.estimator.max_rate_deg > 0.0:
            raise ConfigError(f"estimator.max_rate_deg must be positive or null, got {self.estimator.max_rate_deg}")
        if not self.estimator.rest_angle_deg > 0.0:
            raise ConfigError(f"estimator.rest_angle_deg must be positive, "
                              f"got {self.estimator.rest_angle_deg}")
        low, high = self.estimator.stiffness_range
        if not 0.0 < low <= 1.0 <= high:
            raise ConfigError(f"estimator.stiffness_range must be (low, high) with 0 < low <= 1 <= high, "
                              f"got {self.estimator.stiffness_range}")
        if not self.estimator.stiffness_min_steps >= 1:
            raise ConfigError(f"estimator.stiffness_min_steps must be >= 1, got {self.estimator.stiffness_min_steps}")
        if not self.estimator.start_resolution >= 0.0:
            raise ConfigError(f"estimator.start_resolution must be >= 0, got {self.estimator.start_resolution}")
        if not 0.0 <= self.estimator.table_lean <= 1.0:
            raise ConfigError(f"estimator.table_lean must lie in [0, 1], got {self.estimator.table_lean}")
        for name in ("table_range", "pad_range"):
            low, high = getattr(self.estimator, name)
            if not low <= high:
                raise ConfigError(f"estimator.{name} must be (low, high) with low <= high, got ({low}, {high})")
        if self.estimator.slope not in ("jacobian", "stiffness"):
            raise ConfigError(f"estimator.slope must be 'jacobian' or 'stiffness', got {self.estimator.slope!r}")
        if self.controller.linearise_at not in ("shared", "estimate"):
            raise ConfigError(f"controller.linearise_at must be 'shared' or 'estimate', "
                              f"got {self.controller.linearise_at!r}")
        for name in ("backend", "fallback"):
            value = getattr(self, name)
            if value is not None and value not in BACKENDS:
                raise ConfigError(f"qp agent {name} must be one of {BACKENDS}, got {value!r}")
        if self.estimator.inverse not in ("model", "newton"):
            raise ConfigError(f"estimator.inverse must be 'model' or 'newton', got {self.estimator.inverse!r}")
        if len(self.estimator.regularization) != 6:
            raise ConfigError("estimator.regularization needs 6 values")
        c = self.controller
        if len(c.force_change_weight) != 3 or len(c.force_weight) != 3 or len(c.velocity_weight) != 2:
            raise ConfigError("controller force weights need 3 values (edge, cup force, cup torque), "
                              "velocity_weight 2 (linear, angular)")
        if c.friction is not None and c.friction <= 0.0:
            raise ConfigError(f"controller.friction must be positive, got {c.friction}")
        if not 0.0 <= c.friction_margin < 1.0:
            raise ConfigError(f"controller.friction_margin must lie in [0, 1), got {c.friction_margin}")
        if c.preload_weight is not None and c.preload_weight <= 0.0:
            raise ConfigError(f"controller.preload_weight must be positive or null, got {c.preload_weight}")
        if any(not 0.0 < f < 1.0 for f in c.threshold_relaxation):
            raise ConfigError(f"controller.threshold_relaxation factors must lie in (0, 1), "
                              f"got {c.threshold_relaxation}")
        if any(not 0.0 <= f < 1.0 for f in c.step_fractions):
            raise ConfigError(f"controller.step_fractions must lie in [0, 1), got {c.step_fractions}")
        if c.cone_slack_weight is not None and c.cone_slack_weight <= 0.0:
            raise ConfigError(f"controller.cone_slack_weight must be positive or null, got {c.cone_slack_weight}")
        if c.displacement_step is not None and (len(c.displacement_step) != 2
                                                or not all(v > 0.0 for v in c.displacement_step)):
            raise ConfigError(f"controller.displacement_step must be two positive values (m, rad) or null, "
                              f"got {c.displacement_step}")
        if c.preload_displacement_step is not None and (
                len(c.preload_displacement_step) != 2 or not all(v > 0.0 for v in c.preload_displacement_step)):
            raise ConfigError(f"controller.preload_displacement_step must be two positive values (m, rad) or null, "
                              f"got {c.preload_displacement_step}")
        if c.preload_friction_margin is not None and not 0.0 <= c.preload_friction_margin < 1.0:
            raise ConfigError(f"controller.preload_friction_margin must lie in [0, 1), got {c.preload_friction_margin}")
        if not c.preload_step_growth > 1.0:
            raise ConfigError(f"controller.preload_step_growth must exceed 1, got {c.preload_step_growth}")
        if any(not f > 1.0 for f in c.displacement_step_relaxation):
            raise ConfigError(f"controller.displacement_step_relaxation factors must exceed 1, "
                              f"got {c.displacement_step_relaxation}")
        if not c.cone_slack_angle_deg >= 0.0:
            raise ConfigError(f"controller.cone_slack_angle_deg must be >= 0, got {c.cone_slack_angle_deg}")
        if c.max_cone_slack <= 0.0:
            raise ConfigError(f"controller.max_cone_slack must be positive, got {c.max_cone_slack}")
        if c.min_normal_force < 0.0:
            raise ConfigError(f"controller.min_normal_force must be >= 0, got {c.min_normal_force}")
        if not 0.0 <= c.seal_margin < 1.0:
            raise ConfigError(f"controller.seal_margin must lie in [0, 1), got {c.seal_margin}")
        if not 0.0 < c.velocity_bound_fraction <= 1.0:
            raise ConfigError(f"controller.velocity_bound_fraction must lie in (0, 1], got {c.velocity_bound_fraction}")


def available_agent_presets() -> list[str]:
    """Names of the shipped agent presets (``agents/presets/*.yaml``)."""
    return preset_names(*AGENT_PRESETS)


def agent_preset(name: str) -> Traversable:
    """The shipped agent preset ``name`` (``"qp"``, ``"qp_point_finger"``...); an error listing them if unknown."""
    return find_preset(*AGENT_PRESETS, name, "agent preset")


def load_agent_config(source: str | Path | QPAgentConfig | dict[str, Any] | None = None,
                      **overrides: Any) -> QPAgentConfig:
    """The config from a YAML path, a preset name, a mapping or the ``qp`` preset, with nested ``overrides``.

    A YAML (preset or file) holds what differs from :class:`QPAgentConfig`'s defaults.
    """
    return load_preset_config(QPAgentConfig, source, overrides, preset=agent_preset, default=DEFAULT_PRESET,
                              label="qp agent config")
