"""Task presets (YAML shipped in ``suction_gym/presets/tasks``) and the nominal task an agent may know.

A preset is a :class:`TaskConfig`: the block, the cup, the seal, the sensor, the control
timing, the reference, the reward weights and the failure limits, each a frozen
dataclass that refuses unknown keys by name. :func:`make_task` turns a preset plus the
environment's arguments into a :class:`Task`, the nominal geometry in the task frame,
which is what ``env.unwrapped.task`` exposes and what the agents read. The true,
perturbed values live only in the simulation.

Task frame: origin on the nominal table top below the block's centre, z up, x pointing
from the block's centre towards the pivot edge, so that the tilt is always a positive
rotation about +y about the edge ``x = +a/2`` whatever the tilt direction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from suction_gym.config import ConfigError, find_preset, from_dict, is_yaml_path, load_yaml, preset_names
from suction_gym.mechanics.cup_kinematics import CUP_NEUTRAL_LENGTH
from suction_gym.mechanics.seal import SealLimits, ring_seal_limits

#: Where the task presets are shipped: ``suction_gym/presets/tasks/*.yaml`` (package data).
TASK_PRESETS = ("suction_gym", "presets/tasks")


@dataclass(frozen=True)
class BlockConfig:
    """The block: size along (tilt direction, pivot edge, height) in m, mass in kg."""

    size: tuple[float, ...] = (0.0768, 0.0768, 0.0768)
    mass: float = 0.108
    default_finger_offset: float = 0.02304
    rgba: tuple[float, ...] = (0.72, 0.53, 0.32, 1.0)


@dataclass(frozen=True)
class CupConfig:
    """The suction cup: geometry, the masses around it and its damping."""

    neutral_length: float = CUP_NEUTRAL_LENGTH
    adaptor_length: float = 0.025  # tool frame (F/T sensor) to the cup's rigid end, m
    lip_radius: float = 0.01245  # 0.98 in diameter
    lip_mass: float = 0.01
    mount_mass: float = 0.03
    linear_damping: float = 15.0  # N s / m on the cup's slide joints
    angular_damping: float = 0.004  # N m s / rad on its hinges
    linear_armature: float = 0.05  # kg: stabilises the free lip, stiffens the seal weld
    angular_armature: float = 5e-5  # kg m^2
    # rigid end to lip with the bellows solid (docs/cup_law.md, "Compression stop"), m: beyond it the
    # rigid mount bears on the object through the collapsed rubber
    solid_length: float = 0.005
    stop_solref: tuple[float, ...] = (0.002, 1.0)  # the stop: as stiff as 1 ms allows (the env: 2 dt),
    stop_solimp: tuple[float, ...] = (0.99, 0.9999, 0.0002, 0.5, 2.0)  # and hard: 0.15 mm past it at 1 kN


@dataclass(frozen=True)
class SealConfig:
    """The vacuum seal (ring-of-contacts limits) and its weld's softness."""

    vacuum_force: float = 12.0
    friction: float = 0.8
    solref: tuple[float, ...] = (0.002, 1.0)  # as stiff as the rig's 1 ms allows; MuJoCo takes 2 dt = 4 ms in the env
    solimp: tuple[float, ...] = (0.95, 0.99, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class PadConfig:
    """The compliant foam pad that a perturbation may glue on the block's top (``docs/simulation.md``).

    A linear-elastic layer of thickness ``t`` (the ``pad_thickness`` perturbation) bonded
    under the cup's lip, loaded over the lip's disc (radius ``r``, area ``A = pi r^2``,
    ``I = pi r^4 / 4``): normal stiffness ``E A / t``, shear stiffness ``G A / t`` with
    ``G = E / (2 (1 + nu))`` along x and y, bending stiffness ``E I / t`` about x and y;
    torsion is left rigid (the paper's cup is 5-D). Thinner or stiffer foam is stiffer;
    below ``min_thickness`` the layer counts as that thick. The joints carry a numerical
    inertia (``omega dt = 0.5``) and ``damping_ratio`` of critical damping.
    """

    modulus: float = 3.0e5  # Pa: a soft packaging foam (PU / PE foams: 0.1 to 1 MPa)
    poisson: float = 0.3
    damping_ratio: float = 1.0
    min_thickness: float = 0.001  # m


@dataclass(frozen=True)
class FingerConfig:
    """The rigid point finger, the alternative effector (``effector="point_finger"``).

    A hemispherical tip of ``radius`` at the same distance from the tool frame as the
    cup's lip, with Coulomb friction ``friction`` on the block; no suction, push only.
    It is rigid against rotation and stiff in translation (``stiffness`` per axis, N/m,
    the deflection of a fingertip and its sensor): a perfectly rigid position-controlled
    finger against a rigid block would make the squeeze between finger and pivot edge
    depend on micrometre position errors.
    """

    radius: float = 0.005
    friction: float = 0.5
    stiffness: float = 5.0e4  # N/m per axis: 1 N per 0.02 mm
    damping: float = 100.0  # N s/m, about critical with the armature
    armature: float = 0.05  # kg, as the cup's slides: keeps the stiff spring stable at 1 ms
    solref: tuple[float, ...] = (0.004, 1.0)  # finger-block contact, as stiff as the block-table one
    solimp: tuple[float, ...] = (0.95, 0.99, 0.001, 0.5, 2.0)
    interpolate_every: int = 1  # physics steps between wrist set-points while moving (the cup's: 5)


@dataclass(frozen=True)
class SensorConfig:
    """The wrist force-torque sensor's noise (std per reading) and bias."""

    force_noise_std: float = 0.04
    torque_noise_std: float = 0.0015
    bias: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ControlConfig:
    """Control timing and the per-step bounds of the wrist's twist increment.

    The physics ``timestep`` is 2 ms, the largest that keeps the behaviour of 1 ms
    (``docs/simulation.md``, "The timestep"); set-points and seal checks every 10 ms.
    """

    timestep: float = 0.002
    period: float = 0.05
    motion_fraction: float = 1.0  # share of the period the wrist moves; then it holds
    motion_profile: str = "linear"  # "linear": constant velocity; "smoothstep": rest to rest
    seal_check_every: int = 5  # physics steps between seal checks (10 ms)
    interpolate_every: int = 5  # physics steps between wrist set-points while moving (10 ms)
    max_step_translation: float = 0.005
    max_step_rotation: float = 0.1
    impratio: float = 10.0
    noslip_iterations: int = 5
    settle_time: float = 0.2  # s of physics at reset, wrist still


@dataclass(frozen=True)
class StartConfig:
    """How an episode starts (``docs/simulation.md``, "The start").

    ``"approach"`` is the real rig's start: the wrist waits above the block at the pose
    the robot believes (the nominal task's start, raised by ``clearance``), the F/T
    sensor is tared there, the wrist moves down at ``approach_speed`` until the sensor
    reads a push of ``preload``, the vacuum seals the cup as its lip touches the
    surface, and the scene settles with the wrist still. Table and pad errors then act
    through what the robot believes against where the contact really is. The
    ``preload`` default is the push of the real rig's start (its closed-loop runs
    began 1 mm below the believed contact: about 5 N on the real cup's data).

    At the tare the rig records the free-space reading, the mean of ``tare_samples``
    readings with the wrist still (the bias a rig operator would subtract); the
    environment exposes it as ``free_space_reading`` and, unlike a rig biased in its
    driver, does not subtract it: the observation keeps the sensor's bias.

    ``"instant"`` is the former, non-physical start: the cup placed sealed on the block
    with its compression written from the table error, the wrist at the believed start.
    """

    procedure: str = "approach"  # "approach" (the rig's) or "instant" (non-physical)
    preload: float = 5.0  # N: the push the tared F/T reads when the approach stops
    approach_speed: float = 0.01  # m/s, the rig's slow approach (RAPID speed 10 mm/s)
    clearance: float = 0.005  # m: the slow approach starts this far above the believed surface
    max_travel: float = 0.02  # m beyond the touch: the approach gives up (an error) past this
    tare_samples: int = 50  # readings averaged into the free-space reading at the tare (the rig's host bias)

    def __post_init__(self) -> None:
        if self.procedure not in ("approach", "instant"):
            raise ConfigError(f"start.procedure must be 'approach' or 'instant', got {self.procedure!r}")
        if isinstance(self.tare_samples, bool) or not isinstance(self.tare_samples, int) or self.tare_samples < 1:
            raise ConfigError(f"start.tare_samples must be a positive integer, got {self.tare_samples!r}")
        for name in ("preload", "approach_speed", "clearance", "max_travel"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ConfigError(f"start.{name} must be positive, got {value!r}")


@dataclass(frozen=True)
class ReferenceConfig:
    """The reference trajectory: ``step_deg`` per control step up to the target."""

    step_deg: float = 1.0
    hold_steps: int = 20


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the dense reward terms."""

    tracking_scale_deg: float = 5.0
    max_contact_force: float = 20.0
    force_weight: float = 0.5
    slip_weight: float = 1.0
    slip_scale: float = 0.001
    liftoff_weight: float = 0.5
    failure_penalty: float = 20.0


@dataclass(frozen=True)
class FailureConfig:
    """Limits beyond which an episode fails (terminates), and what a success must stay within.

    Termination: the pivot edge slid ``edge_slip`` or left the table by ``lift_height``
    (m), the block tilted ``fall_angle_margin_deg`` past the target or ``off_axis_deg``
    about another axis, or the seal broke. Success (``info["is_success"]``): the
    reference finished with the final angle within ``success_tolerance_deg`` of the
    target, the seal never broke, and over the whole episode the edge slid at most
    ``success_edge_slip`` and lifted at most ``success_edge_lift`` (m).
    """

    edge_slip: float = 0.005
    lift_height: float = 0.003
    fall_angle_margin_deg: float = 35.0
    off_axis_deg: float = 20.0
    success_tolerance_deg: float = 3.0
    success_edge_slip: float = 0.002
    success_edge_lift: float = 0.001


@dataclass(frozen=True)
class TaskConfig:
    """A task preset: everything the simulation is built from."""

    name: str = "light"
    block: BlockConfig = field(default_factory=BlockConfig)
    table_friction: float = 1.0
    contact_solref: tuple[float, ...] = (0.004, 1.0)  # block-table: stiff, so the edge barely sinks
    contact_solimp: tuple[float, ...] = (0.95, 0.99, 0.001, 0.5, 2.0)
    gravity: float = 9.81
    cup: CupConfig = field(default_factory=CupConfig)
    seal: SealConfig = field(default_factory=SealConfig)
    pad: PadConfig = field(default_factory=PadConfig)
    finger: FingerConfig = field(default_factory=FingerConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    start: StartConfig = field(default_factory=StartConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    failure: FailureConfig = field(default_factory=FailureConfig)


def available_tasks() -> list[str]:
    """Names of the shipped task presets."""
    return preset_names(*TASK_PRESETS)


def load_task_config(task: str | Path | TaskConfig) -> TaskConfig:
    """A preset by name (``"light"``, ``"heavy"``), by YAML path, or as given.

    A YAML (preset or file) holds what differs from :class:`TaskConfig`'s defaults.
    """
    if isinstance(task, TaskConfig):
        return task
    source = Path(task) if is_yaml_path(task) else find_preset(*TASK_PRESETS, str(task), "task")
    return from_dict(TaskConfig, load_yaml(source), where=str(source))


@dataclass(frozen=True)
class Task:
    """The nominal task: what a controller may know, in the task frame, SI units.

    Attributes:
        name: the preset's name.
        block_size: (a, b, h), along the tilt direction, along the pivot edge, height.
        block_mass: nominal mass, kg.
        gravity: m/s^2, acting along -z.
        friction: nominal block-table friction coefficient.
        table_height: nominal table-top height (0: the task frame's origin is on it).
        tilt_direction: "cw" or "ccw" in the world; the task frame makes both a
            rotation about +y.
        world_from_task: 3 x 3 rotation of the task frame in the MuJoCo world.
        finger_offset: where the cup is sealed on the top face, from the centre towards
            the pivot edge, m.
        contact_point_object: cup lip centre in the object frame (block centre, axes of
            the task frame when flat), m.
        contact_rotation_object: 3 x 3 rotation of the contact frame in the object frame
            (contact z points into the object).
        edge_points_object: (2, 3) the two ends of the pivot edge in the object frame.
        tool_from_rigid_end: offset of the cup's rigid end in the tool frame, m (the
            tool frame's axes are the contact frame's at rest).
        cup_neutral_length: rigid end to lip at rest, m.
        cup_mass: what the F/T compensation removed (mount and lip), kg.
        seal: the seal's linear wrench limits ``A W <= b`` (contact frame).
        initial_wrist_position / initial_wrist_quat: nominal start of the wrist (tool
            frame) in the task frame; quaternion scalar first.
        reference_angles: reference tilt angle after each control step, rad.
        target_angle: final tilt, rad.
        control_period: s per env step.
        max_step_translation / max_step_rotation: action scale per step, m and rad.
        max_episode_steps: the episode's length.
        effector: ``"suction_cup"`` (sealed, compliant, can pull) or ``"point_finger"``
            (a rigid hemispherical tip, push only, friction ``finger_friction``).
        finger_radius / finger_friction / finger_stiffness: the point finger's nominal
            tip radius (m), friction coefficient on the block and translational
            stiffness (N/m); zero for the suction cup.
    """

    name: str
    block_size: NDArray[np.float64]
    block_mass: float
    gravity: float
    friction: float
    table_height: float
    tilt_direction: str
    world_from_task: NDArray[np.float64]
    finger_offset: float
    contact_point_object: NDArray[np.float64]
    contact_rotation_object: NDArray[np.float64]
    edge_points_object: NDArray[np.float64]
    tool_from_rigid_end: NDArray[np.float64]
    cup_neutral_length: float
    cup_mass: float
    seal: SealLimits
    initial_wrist_position: NDArray[np.float64]
    initial_wrist_quat: NDArray[np.float64]
    reference_angles: NDArray[np.float64]
    target_angle: float
    control_period: float
    max_step_translation: float
    max_step_rotation: float
    max_episode_steps: int
    effector: str = "suction_cup"
    finger_radius: float = 0.0
    finger_friction: float = 0.0
    finger_stiffness: float = 0.0

    @property
    def action_scale(self) -> NDArray[np.float64]:
        """Per-axis scale from a unit action to a twist increment (m, m, m, rad, rad, rad)."""
        return np.array([self.max_step_translation] * 3 + [self.max_step_rotation] * 3)

    def reference_angle(self, step: int) -> float:
        """Reference tilt after ``step`` control steps (holds at the target)."""
        if step <= 0:
            return 0.0
        return float(self.reference_angles[min(step, len(self.reference_angles)) - 1])

    @property
    def contact_to_tool_distance(self) -> float:
        """Distance from the lip to the tool frame at rest along the contact z axis, m."""
        return float(self.tool_from_rigid_end[2] + self.cup_neutral_length)


def _frozen(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


#: Tool (and contact) frame at rest in the task frame: z pointing down (180 deg about x).
TOOL_DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])

#: The effectors the environment can mount on the wrist.
EFFECTORS = ("suction_cup", "point_finger")


def make_task(
    config: TaskConfig,
    finger_offset: float | None = None,
    tilt_direction: str = "cw",
    target_angle_deg: float = 60.0,
    effector: str = "suction_cup",
    finger_friction: float | None = None,
) -> Task:
    """The nominal :class:`Task` for a preset and the environment's arguments."""
    if effector not in EFFECTORS:
        raise ValueError(f"effector must be one of {EFFECTORS}, got {effector!r}")
    if finger_friction is not None and effector != "point_finger":
        raise ValueError("finger_friction applies to effector='point_finger' only")
    finger = effector == "point_finger"
    mu_finger = config.finger.friction if finger_friction is None else float(finger_friction)
    if finger and not (np.isfinite(mu_finger) and 0.0 < mu_finger <= 3.0):
        raise ValueError(f"finger_friction must lie in (0, 3], got {mu_finger}")
    if tilt_direction not in ("cw", "ccw"):
        raise ValueError(f"tilt_direction must be 'cw' or 'ccw', got {tilt_direction!r}")
    if not np.isfinite(target_angle_deg) or not 0.0 < target_angle_deg <= 90.0:
        raise ValueError(f"target_angle_deg must lie in (0, 90], got {target_angle_deg}")
    a, b, h = config.block.size
    offset = config.block.default_finger_offset if finger_offset is None else float(finger_offset)
    reach = a / 2.0 - config.cup.lip_radius
    if not np.isfinite(offset) or abs(offset) > reach + 1e-12:
        raise ValueError(
            f"finger_offset {offset} m puts the cup lip off the top face; |offset| must be <= {reach:.5f} m"
        )
    world_from_task = np.eye(3) if tilt_direction == "cw" else np.diag([-1.0, -1.0, 1.0])
    step = np.deg2rad(config.reference.step_deg)
    target = np.deg2rad(target_angle_deg)
    n_steps = int(np.ceil(target / step - 1e-9))
    reference = np.minimum(step * np.arange(1, n_steps + 1), target)
    contact_point = np.array([offset, 0.0, h / 2.0])
    tool_from_rigid_end = np.array([0.0, 0.0, config.cup.adaptor_length])
    distance = config.cup.adaptor_length + config.cup.neutral_length
    wrist_position = np.array([offset, 0.0, h + distance])
    return Task(
        name=config.name,
        block_size=_frozen(config.block.size),
        block_mass=config.block.mass,
        gravity=config.gravity,
        friction=config.table_friction,
        table_height=0.0,
        tilt_direction=tilt_direction,
        world_from_task=_frozen(world_from_task),
        finger_offset=offset,
        contact_point_object=_frozen(contact_point),
        contact_rotation_object=_frozen(np.diag([1.0, -1.0, -1.0])),
        edge_points_object=_frozen([[a / 2.0, -b / 2.0, -h / 2.0], [a / 2.0, b / 2.0, -h / 2.0]]),
        tool_from_rigid_end=_frozen(tool_from_rigid_end),
        cup_neutral_length=config.cup.neutral_length,
        cup_mass=config.cup.lip_mass + config.cup.mount_mass,
        seal=ring_seal_limits(config.seal.vacuum_force, config.cup.lip_radius, config.seal.friction),
        initial_wrist_position=_frozen(wrist_position),
        initial_wrist_quat=_frozen(TOOL_DOWN_QUAT),
        reference_angles=_frozen(reference),
        target_angle=float(target),
        control_period=config.control.period,
        max_step_translation=config.control.max_step_translation,
        max_step_rotation=config.control.max_step_rotation,
        max_episode_steps=n_steps + config.reference.hold_steps,
        effector=effector,
        finger_radius=config.finger.radius if finger else 0.0,
        finger_friction=mu_finger if finger else 0.0,
        finger_stiffness=config.finger.stiffness if finger else 0.0,
    )
