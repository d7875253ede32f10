"""Build the MuJoCo model of the block-tilt scene with ``mujoco.MjSpec``.

Bodies (world coordinates; the task frame is the world turned about z for "ccw"):

* ``table``: a plane whose height a perturbation shifts (``table_z_offset``);
* ``block``: a free box on the table, its frame at its centre, axes of the task frame;
* ``pad``: the seal surface on the block's top at the cup's attachment point; the
  ``pad_thickness`` perturbation raises it (and the cup softens its seal weld: the foam);
* ``wrist``: the robot's wrist, a mocap body (the tool frame, z pointing down);
* ``cup_mount``: the F/T sensor's tool side and the rigid adaptor, fixed to the wrist,
  with the F/T sensor (``ft_force``, ``ft_torque``) at its origin;
* the effector below the mount, added by its class (:mod:`suction_gym.sim.effectors`):
  the suction cup's lip on its six joints, held by the fitted cup law and welded to
  the pad by the seal, or the rigid point finger.

In the calibration rig (``rig=True``) the pad is fixed to the table at a calibrated
point and there is no block.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from suction_gym.sim.effectors import Effector, add_wrench_sensors
from suction_gym.tasks import Task, TaskConfig

#: The calibration rig's physics timestep, s, whatever the task's: its F/T readings are 1 kHz samples
#: (``RigConfig.average_samples``), and its model (the fingerprint of its cached data sets) does not follow
#: the environment's timestep.
RIG_TIMESTEP = 0.001


@dataclass(frozen=True)
class SceneIds:
    """Indices into the compiled model that the scene reads every step.

    ``effector_body`` is the effector's contact body (the cup's lip, the finger's tip),
    ``effector_qpos`` / ``effector_qvel`` the address of its first joint, and
    ``contact_sensor_adr`` that of its contact wrench sensors; ``seal_eq`` is the seal
    weld, -1 when the effector has none; ``block_*`` are -1 in the calibration rig.
    """

    block_body: int
    block_geom: int
    table_geom: int
    pad_body: int
    pad_geom: int
    wrist_mocap: int
    effector_body: int
    mount_body: int
    seal_eq: int
    block_qpos: int
    block_qvel: int
    effector_qpos: int
    effector_qvel: int
    ft_sensor_adr: int
    contact_sensor_adr: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel, effector: Effector, rig: bool = False) -> SceneIds:
        """Look the names up once, after compiling."""

        def body(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

        def joint_adr(name: str) -> tuple[int, int]:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            return int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])

        def sensor_adr(name: str) -> int:
            return int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)])

        block_qpos, block_qvel = (-1, -1) if rig else joint_adr("block_free")
        effector_qpos, effector_qvel = joint_adr(effector.first_joint)
        return cls(
            block_body=body("block") if not rig else -1,
            block_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "block_geom") if not rig else -1,
            table_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table"),
            pad_body=body("pad"),
            pad_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pad_geom"),
            wrist_mocap=int(model.body_mocapid[body("wrist")]),
            effector_body=body(effector.body),
            mount_body=body("cup_mount"),
            seal_eq=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "seal"),
            block_qpos=block_qpos,
            block_qvel=block_qvel,
            effector_qpos=effector_qpos,
            effector_qvel=effector_qvel,
            ft_sensor_adr=sensor_adr("ft_force"),
            contact_sensor_adr=sensor_adr(f"{effector.contact_sensor}_force"),
        )


#: The compliant pad's joints at its top: shear x, y, normal z, bending about x, y (torsion rigid).
PAD_JOINTS = (
    ("pad_sx", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
    ("pad_sy", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
    ("pad_sz", mujoco.mjtJoint.mjJNT_SLIDE, [0, 0, 1]),
    ("pad_ax", mujoco.mjtJoint.mjJNT_HINGE, [1, 0, 0]),
    ("pad_ay", mujoco.mjtJoint.mjJNT_HINGE, [0, 1, 0]),
)


def _quat_from_matrix(rotation: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=np.float64).ravel())
    return quat


def build_spec(
    config: TaskConfig,
    task: Task,
    effector: Effector,
    rig: bool = False,
    rig_point: tuple[float, float, float] = (0.0, 0.0, 0.0),
    compliant_pad: bool = False,
) -> mujoco.MjSpec:
    """The scene's ``MjSpec`` for a preset and its nominal task (see the module docstring)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"suction_gym_{config.name}" + ("_rig" if rig else "")
    opt = spec.option
    opt.timestep = RIG_TIMESTEP if rig else config.control.timestep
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
    if compliant_pad and not rig:  # the foam layer's compliance (PadConfig), set per episode by the scene
        for name, kind, axis in PAD_JOINTS:
            pad.add_joint(name=name, type=kind, axis=axis)
        pad.add_geom(name="pad_foam", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.002, 0, 0], mass=0.001,
                     rgba=[0.95, 0.85, 0.3, 0.0], contype=0, conaffinity=0)  # the moving foam's gram
    pad.add_geom(name="pad_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[config.cup.lip_radius * 1.15, 1e-4, 0],
                 pos=[0, 0, -1e-4], mass=0.0, rgba=[0.95, 0.85, 0.3, 1.0], contype=0, conaffinity=0)

    # the robot's wrist (tool frame) and the cup
    wrist_world = world_from_task @ np.asarray(task.initial_wrist_position)
    if rig:
        wrist_world = np.asarray(rig_point) + np.array([0.0, 0.0, task.contact_to_tool_distance])
    world_from_tool = world_from_task @ np.diag([1.0, -1.0, -1.0])
    wrist = world.add_body(name="wrist", mocap=True, pos=wrist_world, quat=_quat_from_matrix(world_from_tool))
    wrist.add_geom(name="flange", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.02, 0.01, 0], pos=[0, 0, -0.01],
                   rgba=[0.9, 0.5, 0.1, 1.0], contype=0, conaffinity=0)
    mount = wrist.add_body(name="cup_mount")
    cup = config.cup
    mount.add_geom(name="adaptor", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.008, cup.adaptor_length / 2, 0],
                   pos=[0, 0, cup.adaptor_length / 2], mass=cup.mount_mass, rgba=[0.3, 0.3, 0.35, 1.0],
                   contype=0, conaffinity=0)
    mount.add_site(name="ft_site", size=[0.003] * 3)
    effector.add_to_spec(spec, mount)
    add_wrench_sensors(spec, "ft", "ft_site")
    effector.add_sensors(spec)
    if not rig:  # the rig's model (its data sets' cache key) stays without the stepping's sensors
        effector.add_step_sensors(spec)
    return spec
