"""The effectors a wrist can carry, as classes chosen by a factory (robosuite's grippers).

An :class:`Effector` adds its bodies, joints, constraints and contact sensor to the
scene's ``MjSpec`` below the F/T sensor's mount, binds to the compiled model, applies
the perturbations that concern it (its stiffness, a pad under it), places itself at a
reset and reports the wrench it exerts on the object. The scene, the model builder and
:class:`~suction_gym.sim.model_builder.SceneIds` only talk to this interface; a new
effector is one subclass here plus its entry in :data:`EFFECTORS`.

* :class:`SuctionCup`: the compliant cup on 3 slide + 3 hinge joints at the lip,
  held by the fitted cup law (MuJoCo fixed tendons), welded to the pad by the seal, a
  soft weld that breaks for good once the lip wrench leaves the ring-of-contacts limits.
* :class:`PointFinger`: the rigid point finger of the paper's comparison (Sec. 7.4):
  a hemispherical tip on 3 stiff slides, push only, Coulomb friction on the block.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from suction_gym.config import ConfigError
from suction_gym.mechanics.cup_kinematics import displacement_to_joints, joints_to_displacement
from suction_gym.mechanics.seal import ring_seal_limits
from suction_gym.sim.cup_law import CupLaw
from suction_gym.sim.kernels import cup_bend
from suction_gym.tasks import Task, TaskConfig

if TYPE_CHECKING:
    from suction_gym.perturbations import Perturbation
    from suction_gym.sim.scene import Scene

Array = NDArray[np.float64]


def add_wrench_sensors(spec: mujoco.MjSpec, prefix: str, site: str) -> None:
    """A force and a torque sensor (``{prefix}_force``, ``{prefix}_torque``) at a site."""
    spec.add_sensor(name=f"{prefix}_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname=site)
    spec.add_sensor(name=f"{prefix}_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname=site)


class Effector(ABC):
    """What the wrist carries below its F/T sensor (see the module docstring).

    Class attributes name the model elements the scene looks up once compiled: the
    body at the lip's place (``body``), the first of its joints (``first_joint``; the
    effector's coordinates are contiguous from there) and the prefix of its contact
    wrench sensors (``contact_sensor``: ``{prefix}_force`` and ``{prefix}_torque`` at
    its contact point, reading what its joints pass on to it).
    """

    name: ClassVar[str]
    body: ClassVar[str]
    joints: ClassVar[tuple[str, ...]]
    contact_sensor: ClassVar[str]
    has_seal: ClassVar[bool] = False
    supports_pad: ClassVar[bool] = False
    #: the effector acts between physics steps at a set-point jump (:meth:`begin_setpoint`): the
    #: scene then steps in Python chunk by chunk instead of handing a whole period to MuJoCo
    setpoint_hooks: ClassVar[bool] = False

    def __init__(self, config: TaskConfig, task: Task) -> None:
        self.config = config
        self.task = task
        self.scene: Scene | None = None
        self._lip_weight = -config.cup.lip_mass * config.gravity

    @property
    def first_joint(self) -> str:
        return self.joints[0]

    # ------------------------------------------------------------------ building
    @abstractmethod
    def add_to_spec(self, spec: mujoco.MjSpec, mount: mujoco.MjsBody) -> None:
        """Add the effector's bodies, joints and constraints below the mount (tool frame)."""

    @abstractmethod
    def add_sensors(self, spec: mujoco.MjSpec) -> None:
        """Add the contact wrench sensors (after the F/T sensor: the model's sensor order)."""

    def add_step_sensors(self, spec: mujoco.MjSpec) -> None:
        """Add the sensors :meth:`seal_exceeded` reads from a recorded period (the environment's scene only).

        Nothing by default. The calibration rig's scene is built without them: its model,
        and with it the fingerprint its cached data sets are keyed on, stays as it was.
        """
        return None

    #: :meth:`seal_exceeded` can judge recorded sensor rows (the step sensors are in the model)
    records_seal: bool = True

    def bind(self, scene: Scene) -> None:
        """Look up what the effector reads every step, once the model is compiled."""
        self.scene = scene
        ids = scene.ids
        adr = ids.contact_sensor_adr
        self._contact = scene.data.sensordata[adr:adr + 6]  # views bound once for the hot loop
        self._world_z = scene.data.xmat[ids.effector_body, 6:9]
        first = int(np.flatnonzero(scene.model.jnt_qposadr == ids.effector_qpos)[0])
        self.joint_ids = list(range(first, first + len(self.joints)))

    @property
    def interpolate_every(self) -> int:
        """Physics steps between wrist set-points while the wrist moves."""
        return max(1, self.config.control.interpolate_every)

    # ------------------------------------------------------------------ perturbations
    @abstractmethod
    def scale_stiffness(self, scale: float) -> None:
        """Scale the effector's stiffness from its nominal (``cup_stiffness_scale``)."""

    def validate(self, perturbation: Perturbation) -> None:
        """Refuse a perturbation the effector cannot model (a pad, unless ``supports_pad``), naming it."""
        if perturbation.pad_thickness != 0.0 and not self.supports_pad:
            raise ConfigError(f"perturbation pad_thickness: the {self.name} has no pad model (effector={self.name!r})")

    def set_pad(self, thickness: float) -> None:
        """React to a foam pad of ``thickness`` under the contact (nothing by default)."""
        return None

    def after_set_const(self) -> None:
        """Undo what ``mj_setConst`` re-derived that the effector must keep (nothing by default)."""
        return None

    # ------------------------------------------------------------------ reset
    @abstractmethod
    def place(self, qpos: Array, table_z_offset: float, loaded: bool) -> None:
        """Write the effector's coordinates into ``qpos`` for a reset.

        ``loaded``: the robot believes the nominal table, so a table higher than believed
        compresses the effector (the instant start); otherwise at rest.
        """

    def engage(self, on: bool) -> None:
        """Switch the effector's hold on the object (the cup's vacuum) on or off."""
        return None

    def on_approach(self) -> None:
        """Called at every physics step of the start's approach (the cup seals on touching)."""
        return None

    # ------------------------------------------------------------------ stepping
    def begin_setpoint(self) -> Any:
        """Called before the wrist jumps to a new set-point; the token goes to :meth:`end_setpoint`."""
        return None

    def end_setpoint(self, token: Any) -> None:
        """Called after the wrist jumped to a new set-point."""
        return None

    #: the hold broke since the last placement (set by :meth:`check_seal`)
    seal_broke: bool = False

    def check_seal(self) -> bool:
        """Break the hold once its limits are exceeded (and set :attr:`seal_broke`); True when it broke now."""
        return False

    def seal_signals(self) -> tuple[int, NDArray[np.uint8], Array, Array, Array, Array, Array]:
        """What a compiled seal check reads (:func:`~suction_gym.sim.kernels.step_period`), views bound once.

        ``(seal equality or -1, eq_active, contact wrench sensor, the lip's world z in its axes,
        A, A_weight, b)``: the seal breaks where ``A contact + A_weight z > b`` in a row. No hold: -1.
        """
        return (-1, self.scene.data.eq_active, self._contact, self._world_z, np.zeros((0, 6)), np.zeros((0, 3)),
                np.zeros(0))

    def seal_exceeded(self, sensordata: Array) -> bool:
        """Whether any row of recorded ``sensordata`` (steps x nsensordata) leaves the hold's limits.

        The same test as :meth:`check_seal` on recorded rows (batched: equal to rounding),
        changing nothing: the scene runs a period in one MuJoCo call and re-runs it chunk
        by chunk only when this says that the seal broke within it. No hold: False.
        """
        return False

    # ------------------------------------------------------------------ truth
    def contact_wrench(self) -> Array:
        """Wrench the effector exerts on the object at its contact point, its own axes (Fz > 0 pushes).

        The contact sensor reads the wrench the effector's joints exert on its contact
        body; that body (nearly massless) passes it on to the object together with its
        own weight. The weight's 0.15 N mm moment about the contact centre is left out.
        """
        wrench = self._contact.copy()
        wrench[:3] += self._lip_weight * self._world_z
        return wrench

    def sealed(self) -> bool:
        """Whether the effector holds the object by suction."""
        return False

    def seal_margin(self, wrench: Array) -> float:
        """Normalised slack of the seal limits (1 unloaded, 0 at the break); ``-inf`` unsealed."""
        return -math.inf

    def displacement(self) -> Array | None:
        """The cup's true displacement X (rigid end in the contact frame); None without a cup."""
        return None

    def bend(self) -> float:
        """The cup's true bend, rad: the norm of X's rotation-vector x, y part (0 without a cup)."""
        return 0.0


class SuctionCup(Effector):
    """The compliant suction cup (see :mod:`suction_gym.sim.model_builder` and the module docstring).

    Args:
        config, task: the preset and its nominal task.
        cup_law: the cup's force law (the committed fit by default).
    """

    name = "suction_cup"
    body = "cup_lip"
    joints = ("cup_sx", "cup_sy", "cup_sz", "cup_ax", "cup_ay", "cup_az")
    contact_sensor = "lip"
    has_seal = True
    supports_pad = True

    def __init__(self, config: TaskConfig, task: Task, cup_law: CupLaw | None = None) -> None:
        super().__init__(config, task)
        if not 0.0 < config.cup.solid_length < config.cup.neutral_length:
            raise ConfigError(f"cup.solid_length must lie in (0, neutral_length = {config.cup.neutral_length} m), "
                              f"got {config.cup.solid_length}")
        self.cup_law = cup_law or CupLaw.default()
        self.limits = ring_seal_limits(config.seal.vacuum_force, config.cup.lip_radius, config.seal.friction)
        self._seal_A = np.asarray(self.limits.A)
        self._seal_b = np.asarray(self.limits.b)
        # A W <= b with W = sensor + lip weight, folded: A_s s + A_z z <= b, z the lip's world z in lip axes
        self._seal_A_weight = self._seal_A[:, :3] * self._lip_weight
        # the same on rows of recorded sensors (lip wrench, then the lip's world z): one product
        self._seal_A_signal_t = np.ascontiguousarray(np.hstack([self._seal_A, self._seal_A_weight]).T)

    def add_to_spec(self, spec: mujoco.MjSpec, mount: mujoco.MjsBody) -> None:
        cup = self.config.cup
        lip = mount.add_body(name="cup_lip", pos=[0.0, 0.0, cup.adaptor_length + cup.neutral_length])
        for name, kind, axis in zip(self.joints, [mujoco.mjtJoint.mjJNT_SLIDE] * 3 + [mujoco.mjtJoint.mjJNT_HINGE] * 3,
                                    ([1, 0, 0], [0, 1, 0], [0, 0, 1]) * 2, strict=True):
            is_slide = kind == mujoco.mjtJoint.mjJNT_SLIDE
            joint = lip.add_joint(name=name, type=kind, axis=list(axis),
                                  damping=cup.linear_damping if is_slide else cup.angular_damping,
                                  armature=cup.linear_armature if is_slide else cup.angular_armature)
            if name == "cup_sz":  # the compression stop: the bellows solid, the mount on the object
                joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
                joint.range = [-(cup.neutral_length - cup.solid_length), 1.0]
                joint.solref_limit = list(cup.stop_solref)
                joint.solimp_limit = list(cup.stop_solimp)
        lip.add_geom(name="lip", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[cup.lip_radius, 0.0015, 0],
                     pos=[0, 0, -0.0015], mass=cup.lip_mass, rgba=[0.15, 0.45, 0.85, 1.0], contype=0, conaffinity=0)
        lip.add_geom(name="bellows", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                     size=[cup.lip_radius * 0.75, cup.neutral_length / 2, 0], pos=[0, 0, -cup.neutral_length / 2],
                     mass=0.0, rgba=[0.2, 0.55, 0.9, 0.8], contype=0, conaffinity=0)
        lip.add_site(name="lip_site", size=[0.002] * 3)
        self.cup_law.add_to_spec(spec, list(self.joints), name_prefix="cup")
        # the seal: a soft weld of the lip onto the pad, the contact frame's z into the object
        spec.add_equality(name="seal", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                          name1="cup_lip", name2="pad", solref=list(self.config.seal.solref),
                          # anchor at the pad's origin; relative pose zero: take it from qpos0 (engaged)
                          data=np.array([0.0] * 10 + [1.0, 0.0]),
                          solimp=list(self.config.seal.solimp))

    def add_sensors(self, spec: mujoco.MjSpec) -> None:
        add_wrench_sensors(spec, "lip", "lip_site")

    def add_step_sensors(self, spec: mujoco.MjSpec) -> None:
        # the world's z axis in the lip's axes (row 2 of the lip's xmat, the same numbers), right after the
        # lip's wrench: what the seal check reads, also in the sensordata MuJoCo records over a period
        spec.add_sensor(name="lip_world_z", type=mujoco.mjtSensor.mjSENS_FRAMEZAXIS,
                        objtype=mujoco.mjtObj.mjOBJ_XBODY, objname="world",
                        reftype=mujoco.mjtObj.mjOBJ_XBODY, refname="cup_lip")

    def bind(self, scene: Scene) -> None:
        super().bind(scene)
        model = scene.model
        adr = scene.ids.contact_sensor_adr
        z_sensor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "lip_world_z")
        self.records_seal = z_sensor >= 0
        if self.records_seal and int(model.sensor_adr[z_sensor]) != adr + 6:
            raise RuntimeError("the lip's world-z sensor must follow its wrench sensors in sensordata")
        self._seal_signal_columns = slice(adr, adr + 9)
        self.seal_eq = scene.ids.seal_eq
        self.tendons = [
            i for i in range(model.ntendon)
            if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TENDON, i).startswith("cup")
        ]
        self._nominal_stiffness = model.tendon_stiffness[self.tendons].copy()
        self._nominal_stiffnesspoly = model.tendon_stiffnesspoly[self.tendons].copy()
        self._nominal_seal_data = model.eq_data[self.seal_eq].copy()
        self._eq_active = scene.data.eq_active
        self._qpos_adr = scene.ids.effector_qpos

    def scale_stiffness(self, scale: float) -> None:
        model = self.scene.model
        model.tendon_stiffness[self.tendons] = self._nominal_stiffness * scale
        model.tendon_stiffnesspoly[self.tendons] = self._nominal_stiffnesspoly * scale

    def after_set_const(self) -> None:
        # mj_setConst re-derives the weld's relative pose from the current state: restore the engaged one
        self.scene.model.eq_data[self.seal_eq] = self._nominal_seal_data

    def place(self, qpos: Array, table_z_offset: float, loaded: bool) -> None:
        adr = self._qpos_adr
        qpos[adr:adr + 6] = 0.0
        if loaded:  # a higher table than believed compresses the cup, a lower one stretches it
            qpos[adr + 2] = -table_z_offset

    def set_displacement(self, qpos: Array, X: Array) -> None:
        """Write the cup's joints for displacement X into ``qpos`` (the calibration rig's engagement)."""
        adr = self._qpos_adr
        qpos[adr:adr + 6] = displacement_to_joints(X, self.task.cup_neutral_length)

    def engage(self, on: bool) -> None:
        self._eq_active[self.seal_eq] = on
        self.seal_broke = False

    def on_approach(self) -> None:
        """The vacuum seals the cup once its lip reaches the seal surface (the pad's top)."""
        if not self._eq_active[self.seal_eq] and self.scene.contact_gap() <= 0.0:
            self._eq_active[self.seal_eq] = True

    def check_seal(self) -> bool:
        """Break the seal for good once the lip wrench leaves the true limits ``A W <= b``."""
        eq_active, seal = self._eq_active, self.seal_eq
        if not eq_active[seal]:
            return False
        if (self._seal_A @ self._contact + self._seal_A_weight @ self._world_z > self._seal_b).any():
            eq_active[seal] = False
            self.seal_broke = True
            return True
        return False

    def seal_signals(self) -> tuple[int, NDArray[np.uint8], Array, Array, Array, Array, Array]:
        return (self.seal_eq, self._eq_active, self._contact, self._world_z, np.ascontiguousarray(self._seal_A),
                np.ascontiguousarray(self._seal_A_weight), np.ascontiguousarray(self._seal_b))

    def seal_exceeded(self, sensordata: Array) -> bool:
        if not self._eq_active[self.seal_eq]:
            return False
        return bool((sensordata[:, self._seal_signal_columns] @ self._seal_A_signal_t > self._seal_b).any())

    def sealed(self) -> bool:
        return bool(self._eq_active[self.seal_eq])

    def seal_margin(self, wrench: Array) -> float:
        if not self._eq_active[self.seal_eq]:
            return -math.inf
        return float((self._seal_b - self._seal_A @ wrench).min() / self._seal_b[0])

    def displacement(self) -> Array:
        adr = self._qpos_adr
        return joints_to_displacement(self.scene.data.qpos[adr:adr + 6], self.task.cup_neutral_length)

    def bend(self) -> float:
        # the lip's rotation in the rigid end's frame from its hinges (mechanics.cup_kinematics)
        adr = self._qpos_adr + 3
        ax, ay, az = self.scene.data.qpos[adr:adr + 3].tolist()
        return float(cup_bend(ax, ay, az))


class PointFinger(Effector):
    """The rigid point finger in the cup's place (Sec. 7.4's comparison, ``docs/point_finger.md``).

    A body where the cup's lip would be, on 3 stiff slide joints (the tip's deflection,
    ``FingerConfig.stiffness`` per axis, no rotation), carrying a hemispherical tip (a
    sphere geom touching the lip plane) that collides with the block only, through an
    explicit contact pair with the finger's friction. No seal, no cup law: it pushes and
    rubs but cannot pull. It carries the lip's mass at the lip's place, so the F/T
    sensor's weight compensation is the same as with the cup.

    While the wrist moves, the tip is held where it was at each set-point jump, its
    slides taking up the jump, so that its springs then drag it along with a velocity:
    MuJoCo's friction acts on velocities, and a tip teleported with the wrist would
    slide over the block unresisted. The set-point moves every physics step
    (``FingerConfig.interpolate_every``): a 10 ms jump of the stiff tip's spring would
    ask more of the friction than the motion itself.
    """

    name = "point_finger"
    body = "finger"
    joints = ("finger_sx", "finger_sy", "finger_sz")
    contact_sensor = "tip"
    setpoint_hooks = True

    def add_to_spec(self, spec: mujoco.MjSpec, mount: mujoco.MjsBody) -> None:
        cup, finger = self.config.cup, self.config.finger
        # the tip's frame where the lip's would be: the tip touches the lip plane at its origin
        tip = mount.add_body(name="finger", pos=[0.0, 0.0, cup.adaptor_length + cup.neutral_length])
        for name, axis in zip(self.joints, ([1, 0, 0], [0, 1, 0], [0, 0, 1]), strict=True):
            tip.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                          stiffness=[finger.stiffness, 0.0, 0.0], damping=finger.damping, armature=finger.armature)
        tip.add_geom(name="finger_tip", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[finger.radius, 0, 0],
                     pos=[0.0, 0.0, -finger.radius], mass=0.0, rgba=[0.75, 0.2, 0.2, 1.0], contype=0, conaffinity=0)
        # the lip's mass at the lip's place: the F/T sensor's weight compensation holds unchanged
        tip.add_geom(name="finger_mass", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.0015, 0, 0],
                     pos=[0.0, 0.0, -0.0015], mass=cup.lip_mass, rgba=[0.75, 0.2, 0.2, 1.0], contype=0, conaffinity=0)
        tip.add_site(name="tip_site", size=[0.002] * 3)
        mu = self.task.finger_friction
        spec.add_pair(name="finger_block", geomname1="finger_tip", geomname2="block_geom", condim=3,
                      friction=[mu, mu, 0.005, 0.0001, 0.0001], solref=list(finger.solref),
                      solimp=list(finger.solimp))

    def add_sensors(self, spec: mujoco.MjSpec) -> None:
        add_wrench_sensors(spec, "tip", "tip_site")

    def bind(self, scene: Scene) -> None:
        super().bind(scene)
        model = scene.model
        self.pair = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PAIR, "finger_block")
        self._nominal_stiffness = model.jnt_stiffness[self.joint_ids].copy()
        self._offset = model.body_pos[scene.ids.effector_body].copy()
        self._qpos_adr = scene.ids.effector_qpos
        ids = scene.ids
        self._mocap_pos = scene.data.mocap_pos[ids.wrist_mocap]
        self._mocap_quat = scene.data.mocap_quat[ids.wrist_mocap]
        self._rotation = np.zeros(9)

    @property
    def interpolate_every(self) -> int:
        return max(1, self.config.finger.interpolate_every)

    def scale_stiffness(self, scale: float) -> None:
        self.scene.model.jnt_stiffness[self.joint_ids] = self._nominal_stiffness * scale

    def place(self, qpos: Array, table_z_offset: float, loaded: bool) -> None:
        adr = self._qpos_adr
        qpos[adr:adr + 3] = 0.0
        if loaded:  # a higher table than believed pushes the tip in; a lower one leaves it free
            qpos[adr + 2] = -max(table_z_offset, 0.0)

    def begin_setpoint(self) -> Array:
        """The tip (the finger body's origin) in the world, from the wrist pose and the slides."""
        rotation = self._rotation
        mujoco.mju_quat2Mat(rotation, self._mocap_quat)
        adr = self._qpos_adr
        q = self.scene.data.qpos[adr:adr + 3]
        return self._mocap_pos + rotation.reshape(3, 3) @ (self._offset + q)

    def end_setpoint(self, token: Array) -> None:
        """Set the slides so that the tip stays at ``token`` (world) for the new wrist pose."""
        rotation = self._rotation
        mujoco.mju_quat2Mat(rotation, self._mocap_quat)
        adr = self._qpos_adr
        self.scene.data.qpos[adr:adr + 3] = rotation.reshape(3, 3).T @ (token - self._mocap_pos) - self._offset


#: The effectors by name; :func:`make_effector` builds one.
EFFECTORS: dict[str, type[Effector]] = {cls.name: cls for cls in (SuctionCup, PointFinger)}


def make_effector(name: str, config: TaskConfig, task: Task, cup_law: CupLaw | None = None) -> Effector:
    """The effector called ``name`` (``task.effector``), for the preset and its nominal task."""
    if name not in EFFECTORS:
        raise ValueError(f"effector must be one of {tuple(EFFECTORS)}, got {name!r}")
    if name == SuctionCup.name:
        return SuctionCup(config, task, cup_law)
    if cup_law is not None:
        raise ValueError(f"cup_law applies to the suction cup only, not effector={name!r}")
    return EFFECTORS[name](config, task)
