"""Build the MuJoCo model of the block-tilt scene with ``mujoco.MjSpec``.

Bodies (world coordinates; the task frame is the world turned about z for "ccw"):

* ``table``: a plane whose height a perturbation shifts (``table_z_offset``);
* ``block``: a free box on the table, its frame at its centre, axes of the task frame;
* ``pad``: the seal surface on the block's top at the cup's attachment point; the
  ``pad_thickness`` perturbation raises it and softens the seal weld (the foam);
* ``wrist``: the robot's wrist, a mocap body (the tool frame, z pointing down);
* ``cup_mount``: the F/T sensor's tool side and the rigid adaptor, fixed to the wrist;
* ``cup_lip``: the cup's lip on 3 slide + 3 hinge joints about the lip centre
  (:mod:`suction_gym.sim.cup_kinematics`), held by the fitted cup law
  (:mod:`suction_gym.sim.cup_law`, fixed tendons that MuJoCo applies at every physics
  step), and welded to the pad by the seal (a soft weld the environment deactivates
  when the seal's limits are exceeded).

With ``task.effector == "point_finger"`` the cup is replaced by a rigid point finger:

* ``finger``: a body where the cup's lip would be, on 3 stiff slide joints (the tip's
  deflection, ``FingerConfig.stiffness`` per axis, no rotation), carrying a
  hemispherical tip (a sphere geom touching the lip plane) that collides with the
  block only, through an explicit contact pair with the finger's friction. No seal, no
  cup law: it can push and rub but not pull. The F/T sensor sits where it sits for the
  cup, and the finger carries the lip's mass at the lip's place, so the sensor's
  weight compensation is the same.

In the calibration rig (``rig=True``) the pad is fixed to the table at a calibrated
point and there is no block.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from suction_gym.sim.cup_law import CupLaw
from suction_gym.tasks import Task, TaskConfig

CUP_JOINTS = ("cup_sx", "cup_sy", "cup_sz", "cup_ax", "cup_ay", "cup_az")
FINGER_JOINTS = ("finger_sx", "finger_sy", "finger_sz")
SENSORS = ("ft_force", "ft_torque", "lip_force", "lip_torque")
FINGER_SENSORS = ("ft_force", "ft_torque", "tip_force", "tip_torque")


@dataclass(frozen=True)
class SceneIds:
    """Indices into the compiled model that the environment reads every step."""

    block_body: int
    block_geom: int
    table_geom: int
    pad_body: int
    pad_geom: int
    wrist_mocap: int
    lip_body: int
    mount_body: int
    seal_eq: int
    block_qpos: int
    block_qvel: int
    cup_qpos: int
    cup_qvel: int
    ft_sensor_adr: int
    lip_sensor_adr: int
    cup_tendons: tuple[int, ...]
    effector: str = "suction_cup"
    finger_pair: int = -1

    @classmethod
    def from_model(cls, model: mujoco.MjModel, rig: bool = False) -> SceneIds:
        """Look the names up once, after compiling."""

        def body(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

        def joint_adr(name: str) -> tuple[int, int]:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            return int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])

        def sensor_adr(name: str) -> int:
            return int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)])

        block_qpos, block_qvel = (-1, -1) if rig else joint_adr("block_free")
        finger = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "finger") >= 0
        # the point finger's slides take the cup joints' place (its first three)
        cup_qpos, cup_qvel = joint_adr(FINGER_JOINTS[0] if finger else CUP_JOINTS[0])
        tendons = tuple(
            i for i in range(model.ntendon)
            if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TENDON, i).startswith("cup")
        )
        return cls(
            block_body=body("block") if not rig else -1,
            block_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "block_geom") if not rig else -1,
            table_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table"),
            pad_body=body("pad"),
            pad_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pad_geom"),
            wrist_mocap=int(model.body_mocapid[body("wrist")]),
            lip_body=body("finger" if finger else "cup_lip"),
            mount_body=body("cup_mount"),
            seal_eq=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "seal"),
            block_qpos=block_qpos,
            block_qvel=block_qvel,
            cup_qpos=cup_qpos,
            cup_qvel=cup_qvel,
            ft_sensor_adr=sensor_adr("ft_force"),
            lip_sensor_adr=sensor_adr("tip_force" if finger else "lip_force"),
            cup_tendons=tendons,
            effector="point_finger" if finger else "suction_cup",
            finger_pair=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PAIR, "finger_block") if finger else -1,
        )


def _quat_from_matrix(rotation: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=np.float64).ravel())
    return quat


def build_spec(
    config: TaskConfig,
    task: Task,
    cup_law: CupLaw,
    rig: bool = False,
    rig_point: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> mujoco.MjSpec:
    """The scene's ``MjSpec`` for a preset and its nominal task (see the module docstring)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"suction_gym_{config.name}" + ("_rig" if rig else "")
    opt = spec.option
    opt.timestep = config.control.timestep
    opt.gravity = [0.0, 0.0, -config.gravity]
    opt.impratio = config.control.impratio
    opt.noslip_iterations = config.control.noslip_iterations
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480

    world_from_task = np.asarray(task.world_from_task)
    task_quat = _quat_from_matrix(world_from_task)
    a, b, h = task.block_size
    world = spec.worldbody

    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.85, 0.85, 0.85], rgb2=[0.75, 0.75, 0.78], width=256, height=256)
    spec.add_material(name="table_mat", textures=["", "grid"], texrepeat=[8, 8], reflectance=0.05)
    world.add_light(pos=[0.0, -0.4, 0.8], dir=[0.0, 0.5, -1.0], diffuse=[0.8, 0.8, 0.8])
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.3, 0.3, 0.01],
                   material="table_mat", friction=[config.table_friction, 0.005, 0.0001], condim=3,
                   solref=list(config.contact_solref), solimp=list(config.contact_solimp))
    world.add_camera(name="front", pos=[0.0, -0.42, 0.09], xyaxes=[1, 0, 0, 0, 0.2, 1], fovy=35)

    if rig:
        pad_parent = world
        pad_pos = np.asarray(rig_point, dtype=np.float64)
        pad_quat = task_quat
    else:
        block = world.add_body(name="block", pos=[0.0, 0.0, h / 2.0], quat=task_quat)
        block.add_freejoint(name="block_free")
        block.add_geom(name="block_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[a / 2, b / 2, h / 2],
                       mass=config.block.mass, rgba=list(config.block.rgba),
                       friction=[config.table_friction, 0.005, 0.0001], condim=3,
                   solref=list(config.contact_solref), solimp=list(config.contact_solimp))
        block.add_site(name="block_center", size=[0.002] * 3)
        pad_parent = block
        pad_pos = np.asarray(task.contact_point_object)
        pad_quat = np.array([1.0, 0.0, 0.0, 0.0])

    # the pad: fixed to the block at the cup's attachment point, its top (the seal
    # surface) at the body origin; a pad perturbation raises it and softens the seal weld
    pad = pad_parent.add_body(name="pad", pos=pad_pos, quat=pad_quat)
    pad.add_geom(name="pad_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[config.cup.lip_radius * 1.15, 1e-4, 0],
                 pos=[0, 0, -1e-4], mass=0.0, rgba=[0.95, 0.85, 0.3, 1.0], contype=0, conaffinity=0)

    # the robot's wrist (tool frame) and the cup
    wrist_world = world_from_task @ np.asarray(task.initial_wrist_position)
    if rig:
        wrist_world = np.asarray(rig_point) + np.array([0.0, 0.0, task.contact_to_tool_distance])
    tool_rotation = world_from_task @ np.diag([1.0, -1.0, -1.0])
    wrist = world.add_body(name="wrist", mocap=True, pos=wrist_world, quat=_quat_from_matrix(tool_rotation))
    wrist.add_geom(name="flange", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.02, 0.01, 0], pos=[0, 0, -0.01],
                   rgba=[0.9, 0.5, 0.1, 1.0], contype=0, conaffinity=0)
    mount = wrist.add_body(name="cup_mount")
    cup = config.cup
    mount.add_geom(name="adaptor", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.008, cup.adaptor_length / 2, 0],
                   pos=[0, 0, cup.adaptor_length / 2], mass=cup.mount_mass, rgba=[0.3, 0.3, 0.35, 1.0],
                   contype=0, conaffinity=0)
    mount.add_site(name="ft_site", size=[0.003] * 3)
    if task.effector == "point_finger" and not rig:
        _add_point_finger(spec, config, task, mount)
        return spec
    lip = mount.add_body(name="cup_lip", pos=[0.0, 0.0, cup.adaptor_length + cup.neutral_length])
    for name, kind, axis in (
        ("cup_sx", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
        ("cup_sy", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
        ("cup_sz", mujoco.mjtJoint.mjJNT_SLIDE, [0, 0, 1]),
        ("cup_ax", mujoco.mjtJoint.mjJNT_HINGE, [1, 0, 0]),
        ("cup_ay", mujoco.mjtJoint.mjJNT_HINGE, [0, 1, 0]),
        ("cup_az", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1]),
    ):
        is_slide = kind == mujoco.mjtJoint.mjJNT_SLIDE
        lip.add_joint(name=name, type=kind, axis=axis,
                      damping=cup.linear_damping if is_slide else cup.angular_damping,
                      armature=cup.linear_armature if is_slide else cup.angular_armature)
    lip.add_geom(name="lip", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[cup.lip_radius, 0.0015, 0],
                 pos=[0, 0, -0.0015], mass=cup.lip_mass, rgba=[0.15, 0.45, 0.85, 1.0], contype=0, conaffinity=0)
    lip.add_geom(name="bellows", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                 size=[cup.lip_radius * 0.75, cup.neutral_length / 2, 0], pos=[0, 0, -cup.neutral_length / 2],
                 mass=0.0, rgba=[0.2, 0.55, 0.9, 0.8], contype=0, conaffinity=0)
    lip.add_site(name="lip_site", size=[0.002] * 3)
    cup_law.add_to_spec(spec, list(CUP_JOINTS), name_prefix="cup")

    # the seal: a soft weld of the lip onto the pad, the contact frame's z into the object
    spec.add_equality(name="seal", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                      name1="cup_lip", name2="pad", solref=list(config.seal.solref),
                      # anchor at the pad's origin; relative pose zero: take it from qpos0 (engaged)
                      data=np.array([0.0] * 10 + [1.0, 0.0]),
                      solimp=list(config.seal.solimp))

    _add_wrench_sensors(spec, "ft", "ft_site")
    _add_wrench_sensors(spec, "lip", "lip_site")
    return spec


def _add_wrench_sensors(spec: mujoco.MjSpec, prefix: str, site: str) -> None:
    """A force and a torque sensor (``{prefix}_force``, ``{prefix}_torque``) at a site."""
    spec.add_sensor(name=f"{prefix}_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname=site)
    spec.add_sensor(name=f"{prefix}_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname=site)


def _add_point_finger(spec: mujoco.MjSpec, config: TaskConfig, task: Task, mount: mujoco.MjsBody) -> None:
    """The rigid point finger in the cup's place (see the module docstring), and its sensors."""
    cup, finger = config.cup, config.finger
    # the tip's frame where the lip's would be: the tip touches the lip plane at its origin
    tip = mount.add_body(name="finger", pos=[0.0, 0.0, cup.adaptor_length + cup.neutral_length])
    for name, axis in zip(FINGER_JOINTS, ([1, 0, 0], [0, 1, 0], [0, 0, 1]), strict=True):
        tip.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, stiffness=[finger.stiffness, 0.0, 0.0],
                      damping=finger.damping, armature=finger.armature)
    tip.add_geom(name="finger_tip", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[finger.radius, 0, 0],
                 pos=[0.0, 0.0, -finger.radius], mass=0.0, rgba=[0.75, 0.2, 0.2, 1.0], contype=0, conaffinity=0)
    # the lip's mass at the lip's place: the F/T sensor's weight compensation holds unchanged
    tip.add_geom(name="finger_mass", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.0015, 0, 0],
                 pos=[0.0, 0.0, -0.0015], mass=cup.lip_mass, rgba=[0.75, 0.2, 0.2, 1.0], contype=0, conaffinity=0)
    tip.add_site(name="tip_site", size=[0.002] * 3)
    mu = task.finger_friction
    spec.add_pair(name="finger_block", geomname1="finger_tip", geomname2="block_geom", condim=3,
                  friction=[mu, mu, 0.005, 0.0001, 0.0001], solref=list(finger.solref), solimp=list(finger.solimp))
    _add_wrench_sensors(spec, "ft", "ft_site")
    _add_wrench_sensors(spec, "tip", "tip_site")
