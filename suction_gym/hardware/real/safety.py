"""Safety checks of the real env, pure functions of poses, wrenches and times (no I/O).

- a workspace box for the wrist (tool frame origin) and a tilt cone for the tool's z
  axis about the tool-down direction, in the task frame, on commanded poses (refused)
  and on measured poses (with a margin; a violation is a fault);
- motion limits per env step (the commanded increment is scaled down to them) and
  per EGM cycle (the streamed set-point moves at most so far per 4 ms);
- wrench limits: beyond the hold level the robot stops, beyond the retreat level it
  backs off along the tool's -z; either ends the episode;
- timeouts for the EGM stream, the F/T stream and the env's own commands.

The EGM worker and the env import these, so the checks are the same on both sides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.hardware.drivers.egm_cycle import COMMAND_TOLERANCE, EGM_CYCLE
from suction_gym.hardware.geometry import (
    quat_mul,
    quat_normalize,
    quat_to_matrix,
    quat_to_rotvec,
    rotvec_to_quat,
)

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SafetyConfig:
    """Limits, in the task frame and SI units (angles in degrees where named so)."""

    workspace_min: tuple[float, ...] = (-0.10, -0.08, 0.02)  # wrist position, m
    workspace_max: tuple[float, ...] = (0.20, 0.08, 0.25)
    tilt_cone_deg: float = 80.0  # tool z from straight down
    measured_margin: float = 0.005  # m a measured pose may exceed the box by
    measured_margin_deg: float = 3.0  # deg a measured pose may exceed the cone by
    max_step_translation: float = 0.009  # m per env step (norm of the increment)
    max_step_rotation: float = 0.18  # rad per env step
    # per EGM cycle: a full step streams within the 40 ms window (10 cycles; see streaming_lag)
    max_cycle_translation: float = 0.001  # m per EGM cycle: 0.25 m/s at 4 ms
    max_cycle_rotation: float = 0.02  # rad per EGM cycle: 5 rad/s
    force_hold: float = 25.0  # N, norm of the compensated force
    torque_hold: float = 1.0  # N m
    force_retreat: float = 40.0
    torque_retreat: float = 2.0
    hold_observe_time: float = 0.1  # s a wrench hold keeps watching for the retreat level
    retreat_distance: float = 0.01  # m along the tool's -z
    retreat_speed: float = 0.02  # m/s
    egm_timeout: float = 0.1  # s without an EgmRobot
    ft_timeout: float = 0.05  # s without a fresh F/T record
    command_timeout: float = 0.5  # s without the env's heartbeat: the EGM worker holds

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_min), np.asarray(self.workspace_max)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise ValueError(f"safety workspace_min {self.workspace_min} must be below workspace_max "
                             f"{self.workspace_max}, 3 values each")
        if not 0.0 < self.tilt_cone_deg <= 180.0:
            raise ValueError(f"safety.tilt_cone_deg must be in (0, 180], got {self.tilt_cone_deg}")
        positive = ("max_step_translation", "max_step_rotation", "max_cycle_translation", "max_cycle_rotation",
                    "force_hold", "torque_hold", "egm_timeout", "ft_timeout", "command_timeout", "retreat_speed")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"safety.{name} must be positive, got {getattr(self, name)}")
        if self.force_retreat < self.force_hold or self.torque_retreat < self.torque_hold:
            raise ValueError("safety retreat levels must not be below the hold levels")


def tilt_angle(quat_task: ArrayLike) -> float:
    """Angle between the tool's z axis and straight down (the tool-down pose's), rad."""
    z_axis = quat_to_matrix(quat_task)[:, 2]
    return math.acos(max(-1.0, min(1.0, -float(z_axis[2]))))


def check_pose(config: SafetyConfig, position: ArrayLike, quat: ArrayLike, measured: bool = False) -> str | None:
    """None if the wrist pose (task frame) is inside the box and the cone, else the reason."""
    p = np.asarray(position, dtype=np.float64)
    q = np.asarray(quat, dtype=np.float64)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        return "pose is not finite"
    margin = config.measured_margin if measured else COMMAND_TOLERANCE
    lo = np.asarray(config.workspace_min) - margin
    hi = np.asarray(config.workspace_max) + margin
    if np.any(p < lo) or np.any(p > hi):
        return f"wrist position {np.round(p, 4).tolist()} m outside the workspace box [{lo.tolist()}, {hi.tolist()}]"
    cone = config.tilt_cone_deg + (config.measured_margin_deg if measured else math.degrees(COMMAND_TOLERANCE))
    tilt = math.degrees(tilt_angle(q))
    if tilt > cone:
        return f"tool tilt {tilt:.1f} deg outside the {cone:.1f} deg cone"
    return None


def streaming_lag(config: SafetyConfig, window: float, cycle: float = EGM_CYCLE) -> str | None:
    """Why a full step cannot be streamed within ``window`` s at the per-cycle limits, or None if it can.

    A step's motion is streamed over ``window`` (the control period times the motion fraction);
    at ``max_cycle_*`` per EGM cycle the set-point then covers at most ``cycles * max_cycle_*``,
    and a step allowed up to ``max_step_*`` arrives late, unlike in the simulation.
    """
    cycles = max(1, math.floor(window / cycle + 1e-9))
    problems = []
    if config.max_step_translation > cycles * config.max_cycle_translation + 1e-12:
        problems.append(f"safety.max_step_translation {config.max_step_translation} m needs max_cycle_translation "
                        f">= {config.max_step_translation / cycles:.6g} m to stream within {window * 1e3:.0f} ms "
                        f"({cycles} cycles), it is {config.max_cycle_translation}")
    if config.max_step_rotation > cycles * config.max_cycle_rotation + 1e-12:
        problems.append(f"safety.max_step_rotation {config.max_step_rotation} rad needs max_cycle_rotation "
                        f">= {config.max_step_rotation / cycles:.6g} rad to stream within {window * 1e3:.0f} ms "
                        f"({cycles} cycles), it is {config.max_cycle_rotation}")
    return "; ".join(problems) or None


def limit_step(config: SafetyConfig, translation: ArrayLike, rotation: ArrayLike) -> tuple[Array, Array, bool]:
    """Scale a step's increment (m, rotation vector) down to the per-step limits; True if it was."""
    dp = np.asarray(translation, dtype=np.float64)
    dr = np.asarray(rotation, dtype=np.float64)
    scale = 1.0
    n_p, n_r = float(np.linalg.norm(dp)), float(np.linalg.norm(dr))
    if n_p > config.max_step_translation:
        scale = min(scale, config.max_step_translation / n_p)
    if n_r > config.max_step_rotation:
        scale = min(scale, config.max_step_rotation / n_r)
    return dp * scale, dr * scale, scale < 1.0


def rate_limit(config: SafetyConfig, position: ArrayLike, quat: ArrayLike, goal_position: ArrayLike,
               goal_quat: ArrayLike) -> tuple[Array, Array, bool]:
    """One cycle's set-point towards the goal within the per-cycle limits; True if limited."""
    p = np.asarray(position, dtype=np.float64)
    q = np.asarray(quat, dtype=np.float64)
    dp = np.asarray(goal_position, dtype=np.float64) - p
    goal_q = np.asarray(goal_quat, dtype=np.float64)
    if np.dot(goal_q, q) < 0:
        goal_q = -goal_q
    dr = quat_to_rotvec(quat_mul(goal_q, np.array([q[0], -q[1], -q[2], -q[3]])))
    n_p, n_r = float(np.linalg.norm(dp)), float(np.linalg.norm(dr))
    scale = 1.0
    if n_p > config.max_cycle_translation:
        scale = min(scale, config.max_cycle_translation / n_p)
    if n_r > config.max_cycle_rotation:
        scale = min(scale, config.max_cycle_rotation / n_r)
    if scale >= 1.0:
        return p + dp, quat_normalize(goal_q), False
    return p + scale * dp, quat_normalize(quat_mul(rotvec_to_quat(scale * dr), q)), True


def wrench_level(config: SafetyConfig, wrench: ArrayLike) -> str | None:
    """``"retreat"``, ``"hold"`` or None for a compensated wrench (N, N m)."""
    w = np.asarray(wrench, dtype=np.float64)
    if not np.all(np.isfinite(w)):
        return "hold"
    force, torque = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
    if force > config.force_retreat or torque > config.torque_retreat:
        return "retreat"
    if force > config.force_hold or torque > config.torque_hold:
        return "hold"
    return None
