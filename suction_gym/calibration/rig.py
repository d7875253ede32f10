"""The simulated calibration rig (paper Sec. 7.2): self-supervised cup data collection.

The cup's lip is welded (the ``seal`` equality) to a pad fixed on the table at a
calibrated point; the robot's wrist (a mocap body) is commanded to poses that put the
cup's rigid end at sampled displacements ``X`` in the contact frame, moving smoothly
and settling before the wrist force-torque sensor is read. Like the real rig, it knows
only the *commanded* poses and the sensor's readings: a sample is the commanded ``X``
and the reading turned into the contact-frame wrench ``W`` (``f_c = R f``,
``tau_c = R tau + p x (R f)`` with ``(R, p)`` the commanded rigid-end pose in the
contact frame, the stored wrench the negative of the reading).

Before and after each move the wrist goes back to a neutral pose (a pure stretch
along the contact z axis, so that a detached lip reads differently) and the wrenches
there are compared against slip thresholds; a slip discards the sample and the cup is
re-engaged. The seal breaks physically, as in the environment, when the lip's wrench
leaves the ring-of-contacts limits (:meth:`SealLimits.holds`); the rig notices (a real
rig's vacuum switch does), discards the sample and re-engages too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.calibration.dataset import CalibrationDataset
from suction_gym.config import ConfigError, from_dict, load_yaml
from suction_gym.mechanics.contact import tool_wrench_to_contact
from suction_gym.mechanics.cup_kinematics import CUP_NEUTRAL_LENGTH
from suction_gym.sim.cup_law import CupLaw, resolve_cup_law
from suction_gym.sim.effectors import SuctionCup
from suction_gym.sim.scene import Scene
from suction_gym.tasks import Task, TaskConfig, load_task_config, make_task

#: Format of the rig's data-set metadata (bumped when the sampling or physics changes).
RIG_VERSION = 2


@dataclass(frozen=True)
class RigConfig:
    """How the rig samples, moves, settles, reads and checks for slip (SI units).

    Attributes:
        n_samples: accepted samples to collect.
        seed: seeds the pose sampling and the sensor noise.
        pz_range: rigid-end z in the contact frame (m); the real data's range
            (``docs/simulation.md``).
        lateral_max: |px|, |py| bound (m), uniform.
        max_bend_deg: largest bend, about a random horizontal axis of the contact
            frame (through the lip centre), uniform in angle.
        max_twist: |rz| bound (rad): the cup is nearly torsion-stiff, as on the real rig.
        translation_only_fraction: share of pure translations (the real data's share:
            ``docs/simulation.md``).
        move_time: s for each smooth move (smoothstep in X).
        settle_time: s of stillness before a reading.
        average_samples: consecutive 1 kHz readings averaged per measurement.
        neutral_pz: rigid-end z at the neutral pose (m): a stretch, so that a lip
            that let go reads differently from a sealed one (``docs/simulation.md``).
        slip_force_threshold / slip_torque_threshold: per-axis limits (N, N m) on the
            change of the neutral wrench across a move.
        rig_point: the pad's position on the table (m, world).
        interpolate_every: physics steps between wrist set-points while moving.
        seal_check_every: physics steps between seal checks.
        max_attempts_factor: give up after this many attempts per requested sample.
    """

    n_samples: int = 2000
    seed: int = 0
    pz_range: tuple[float, ...] = (-0.02175, -0.007)
    lateral_max: float = 0.003
    max_bend_deg: float = 40.0
    max_twist: float = 0.02
    translation_only_fraction: float = 0.35
    move_time: float = 0.06
    settle_time: float = 0.04
    average_samples: int = 10
    neutral_pz: float = -0.011
    slip_force_threshold: tuple[float, ...] = (0.5, 0.5, 2.0)
    slip_torque_threshold: tuple[float, ...] = (0.08, 0.08, 0.03)
    rig_point: tuple[float, ...] = (0.0, 0.0, 0.0)
    interpolate_every: int = 5
    seal_check_every: int = 10
    max_attempts_factor: float = 6.0

    def __post_init__(self) -> None:
        if self.n_samples < 1:
            raise ConfigError(f"rig n_samples must be >= 1, got {self.n_samples}")
        if len(self.pz_range) != 2 or not self.pz_range[0] < self.pz_range[1] < 0.0:
            raise ConfigError(f"rig pz_range must be [low, high] with low < high < 0, got {self.pz_range}")
        if len(self.rig_point) != 3:
            raise ConfigError(f"rig rig_point must have 3 values, got {self.rig_point}")
        if len(self.slip_force_threshold) != 3 or len(self.slip_torque_threshold) != 3:
            raise ConfigError("rig slip thresholds need 3 values each (x, y, z)")
        for name in ("lateral_max", "max_bend_deg", "max_twist", "move_time", "settle_time"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"rig {name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.translation_only_fraction <= 1.0:
            raise ConfigError(f"rig translation_only_fraction must lie in [0, 1], got {self.translation_only_fraction}")
        if self.average_samples < 1 or self.interpolate_every < 1 or self.seal_check_every < 1:
            raise ConfigError("rig average_samples, interpolate_every and seal_check_every must be >= 1")

    @classmethod
    def from_yaml(cls, path: str | Path) -> RigConfig:
        """Load from a YAML mapping (unknown keys are refused by name)."""
        return from_dict(cls, load_yaml(path), where=str(path))


def sample_displacements(config: RigConfig, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` displacements X (rigid end in the contact frame: m, rotation vector rad).

    pz uniform in ``pz_range``, px and py uniform in ``+-lateral_max``; a share
    ``translation_only_fraction`` is pure translation, the rest bends by an angle
    uniform in ``[0, max_bend_deg]`` about a horizontal axis of uniform direction and
    twists by up to ``max_twist`` about the contact z axis.
    """
    low, high = config.pz_range
    pz = rng.uniform(low, high, n)
    pxy = rng.uniform(-config.lateral_max, config.lateral_max, (n, 2))
    bend = rng.uniform(0.0, np.deg2rad(config.max_bend_deg), n)
    direction = rng.uniform(0.0, 2.0 * np.pi, n)
    twist = rng.uniform(-config.max_twist, config.max_twist, n)
    rotation = np.column_stack([bend * np.cos(direction), bend * np.sin(direction), twist])
    rotation[rng.random(n) < config.translation_only_fraction] = 0.0
    return np.column_stack([pxy, pz, rotation])


@dataclass
class RigCounts:
    """What happened during a collection run."""

    attempts: int = 0
    accepted: int = 0
    discarded_slip: int = 0
    discarded_seal: int = 0
    reengagements: int = 0


class CalibrationRig:
    """A MuJoCo calibration rig for the task's cup (see the module docstring).

    Args:
        task_config: the preset whose cup, seal and sensor the rig uses (its timestep: 1 ms, ``RIG_TIMESTEP``).
        cup_law: the simulated cup's force law, or its file (the environment's by default).
        config: sampling and procedure settings.
    """

    def __init__(
        self,
        task_config: str | TaskConfig = "light",
        cup_law: CupLaw | str | Path | None = None,
        config: RigConfig | None = None,
    ) -> None:
        self.task_config = load_task_config(task_config)
        self.config = config or RigConfig()
        self.task: Task = make_task(self.task_config)
        self.cup_law = resolve_cup_law(cup_law)
        self.cup = SuctionCup(self.task_config, self.task, self.cup_law)
        #: the rig's simulated truth: the pad on the table, the cup, the seal and the F/T sensor
        self.scene = Scene(self.task_config, self.task, self.cup, rig=True, rig_point=tuple(self.config.rig_point),
                           seal_check_every=self.config.seal_check_every)
        self._spec = self.scene.spec
        self.model, self.data, self.ids = self.scene.model, self.scene.data, self.scene.ids
        self.sensor = self.scene.sensor
        self._world_from_contact = np.asarray(self.task.world_from_task) @ np.diag([1.0, -1.0, -1.0])
        self._contact_in_world = np.asarray(self.config.rig_point, dtype=np.float64)
        self._tool_from_rigid_end = np.asarray(self.task.tool_from_rigid_end)
        self.neutral = np.array([0.0, 0.0, self.config.neutral_pz, 0.0, 0.0, 0.0])
        self.rest = np.array([0.0, 0.0, -self.task.cup_neutral_length, 0.0, 0.0, 0.0])
        dt = self.model.opt.timestep
        self._move_steps = max(1, int(round(self.config.move_time / dt)))
        self._settle_steps = int(round(self.config.settle_time / dt))
        self._quat_x = np.zeros(4)
        self._world_from_contact_quat = np.zeros(4)
        mujoco.mju_mat2Quat(self._world_from_contact_quat, np.ascontiguousarray(self._world_from_contact).ravel())
        self._commanded = self.rest.copy()
        self._seal_broken = False

    # ------------------------------------------------------------------ identity
    def fingerprint(self) -> str:
        """A hash of everything that determines the data: the rig model, cup law and settings."""
        payload = {
            "rig_version": RIG_VERSION,
            "model_xml": self._spec.to_xml(),
            "rig": dataclasses.asdict(self.config),
            "sensor": dataclasses.asdict(self.task_config.sensor),
            "seal": dataclasses.asdict(self.task_config.seal),
            "cup": dataclasses.asdict(self.task_config.cup),
        }
        text = json.dumps(payload, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ------------------------------------------------------------------ wrist poses
    def wrist_pose(self, X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World position and quaternion of the wrist (tool frame) for displacement X.

        Rigid end: ``R_re = R_c R_X``, ``p_re = p_c + R_c p_X``; the tool frame shares its
        axes and sits at ``p_re - R_re t`` (``t`` the rigid end in the tool frame).
        """
        x = np.asarray(X, dtype=np.float64)
        angle = float(np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5]))
        quat_x = self._quat_x
        if angle > 1e-12:
            mujoco.mju_axisAngle2Quat(quat_x, x[3:] / angle, angle)
        else:
            quat_x[:] = (1.0, 0.0, 0.0, 0.0)
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, self._world_from_contact_quat, quat_x)
        position_re = self._contact_in_world + self._world_from_contact @ x[:3]
        offset = np.empty(3)
        mujoco.mju_rotVecQuat(offset, self._tool_from_rigid_end, quat)
        return position_re - offset, quat

    def _command(self, X: NDArray[np.float64]) -> None:
        position, quat = self.wrist_pose(X)
        mocap = self.ids.wrist_mocap
        self.data.mocap_pos[mocap] = position
        self.data.mocap_quat[mocap] = quat
        self._commanded = X

    # ------------------------------------------------------------------ physics
    def true_contact_wrench(self) -> NDArray[np.float64]:
        """The wrench the cup exerts on the pad (lip frame, about the lip centre), as the env reads it."""
        return self.scene.contact_wrench()

    def _check_seal(self) -> None:
        """Break the weld once the lip wrench leaves ``A W <= b`` (the scene's check, as in the environment)."""
        if self.scene.check_seal():
            self._seal_broken = True

    def _run(self, n_steps: int) -> None:
        every = self.config.seal_check_every
        while n_steps > 0:
            chunk = min(every, n_steps)
            mujoco.mj_step(self.model, self.data, nstep=chunk)
            n_steps -= chunk
            self._check_seal()

    def move_to(self, X: ArrayLike) -> bool:
        """Move the wrist smoothly (smoothstep in X) to displacement X, then settle.

        Returns False, stopping at once, when the seal breaks on the way (a real rig's
        vacuum switch reports it).
        """
        start = self._commanded.copy()
        goal = np.asarray(X, dtype=np.float64)
        step_every = self.config.interpolate_every
        done = 0
        while done < self._move_steps:
            chunk = min(step_every, self._move_steps - done)
            done += chunk
            s = done / self._move_steps
            self._command(start + (s * s * (3.0 - 2.0 * s)) * (goal - start))
            self._run(chunk)
            if self._seal_broken:
                return False
        self._command(goal)
        self._run(self._settle_steps)
        return not self._seal_broken

    def measure(self, rng: np.random.Generator) -> NDArray[np.float64]:
        """The tool-frame F/T reading averaged over ``average_samples`` physics steps."""
        total = np.zeros(6)
        n = self.config.average_samples
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            total += self.sensor.read(self.data, self.ids, rng)
        self._check_seal()
        return total / n

    def engage(self) -> None:
        """(Re-)engage the cup at the neutral pose: relaxed cup set there, seal on, settle."""
        d, m = self.data, self.model
        self._command(self.neutral)
        d.qpos[:] = m.qpos0
        self.cup.set_displacement(d.qpos, self.neutral)
        d.qvel[:] = 0.0
        self.cup.engage(True)
        self._seal_broken = False
        mujoco.mj_forward(m, d)
        self._run(self._settle_steps)

    def true_displacement(self) -> NDArray[np.float64]:
        """The lip's actual pose from the cup's joints (the soft weld lets it deviate)."""
        return self.scene.cup_displacement()

    # ------------------------------------------------------------------ collection
    def _slipped(self, before: NDArray[np.float64], after: NDArray[np.float64]) -> bool:
        change = np.abs(after - before)
        return bool((change[:3] > np.asarray(self.config.slip_force_threshold)).any()
                    or (change[3:] > np.asarray(self.config.slip_torque_threshold)).any())

    def collect(self, n_samples: int | None = None, seed: int | None = None,
                progress: bool = True) -> CalibrationDataset:
        """Collect a data set of ``n_samples`` accepted (X, W) pairs.

        Raises:
            RuntimeError: more than ``max_attempts_factor`` attempts per sample failed.
        """
        from tqdm.auto import tqdm

        cfg = self.config
        n = cfg.n_samples if n_samples is None else int(n_samples)
        seed = cfg.seed if seed is None else int(seed)
        if n < 1:
            raise ValueError(f"n_samples must be >= 1, got {n}")
        pose_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        counts = RigCounts()
        X_out = np.empty((n, 6))
        W_out = np.empty((n, 6))
        max_attempts = int(np.ceil(cfg.max_attempts_factor * n)) + 10
        started = time.perf_counter()
        self.engage()
        before = self.measure(noise_rng)
        bar = tqdm(total=n, desc="calibration rig", unit="sample", disable=not progress, leave=False)
        try:
            while counts.accepted < n:
                if counts.attempts >= max_attempts:
                    raise RuntimeError(
                        f"calibration rig: {counts.attempts} attempts gave only {counts.accepted} of {n} samples "
                        f"({counts.discarded_slip} slips, {counts.discarded_seal} seal breaks)"
                    )
                counts.attempts += 1
                X = sample_displacements(cfg, 1, pose_rng)[0]
                reading = after = before
                sealed = self.move_to(X)
                if sealed:
                    reading = self.measure(noise_rng)
                    sealed = self.move_to(self.neutral)
                if sealed:
                    after = self.measure(noise_rng)
                    sealed = not self._seal_broken
                if not sealed or self._slipped(before, after):
                    if not sealed:
                        counts.discarded_seal += 1
                    else:
                        counts.discarded_slip += 1
                    counts.reengagements += 1
                    self.engage()
                    before = self.measure(noise_rng)
                    continue
                X_out[counts.accepted] = X
                W_out[counts.accepted] = tool_wrench_to_contact(reading, X, self._tool_from_rigid_end)
                counts.accepted += 1
                bar.update(1)
                before = after
        finally:
            bar.close()
        return CalibrationDataset(X_out, W_out, self._metadata(n, seed, counts, time.perf_counter() - started))

    def _metadata(self, n: int, seed: int, counts: RigCounts, seconds: float) -> dict[str, Any]:
        cfg = self.config
        sensor = self.task_config.sensor
        return {
            "source": "simulated_rig",
            "rig_version": RIG_VERSION,
            "fingerprint": self.fingerprint(),
            "task_preset": self.task_config.name,
            "seed": seed,
            "n_samples": n,
            "n_attempts": counts.attempts,
            "n_discarded": counts.discarded_slip + counts.discarded_seal,
            "n_discarded_slip": counts.discarded_slip,
            "n_discarded_seal": counts.discarded_seal,
            "n_reengagements": counts.reengagements,
            "ranges": {
                "pz_m": list(cfg.pz_range),
                "lateral_max_m": cfg.lateral_max,
                "max_bend_rad": float(np.deg2rad(cfg.max_bend_deg)),
                "max_twist_rad": cfg.max_twist,
                "translation_only_fraction": cfg.translation_only_fraction,
            },
            "noise": {
                "force_std_N": sensor.force_noise_std,
                "torque_std_Nm": sensor.torque_noise_std,
                "bias": list(sensor.bias),
                "average_samples": cfg.average_samples,
            },
            "rig": {
                **{k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("n_samples", "seed")},
                "timestep_s": float(self.model.opt.timestep),
                "tool_from_rigid_end_m": self._tool_from_rigid_end.tolist(),
                "cup_neutral_length_m": float(self.task.cup_neutral_length),
                "vacuum_force_N": self.task_config.seal.vacuum_force,
                "neutral_length_default_m": CUP_NEUTRAL_LENGTH,
            },
            "wall_time_s": round(seconds, 3),
        }


def collect_calibration(
    n_samples: int = 2000,
    seed: int = 0,
    task_config: str | TaskConfig = "light",
    cup_law: CupLaw | None = None,
    config: RigConfig | None = None,
    out: str | Path | None = None,
    progress: bool = True,
) -> CalibrationDataset:
    """Run the rig once and optionally save the data set (``.npz``) to ``out``."""
    base = config or RigConfig()
    rig = CalibrationRig(task_config, cup_law, dataclasses.replace(base, n_samples=n_samples, seed=seed))
    dataset = rig.collect(progress=progress)
    if out is not None:
        dataset.save(out)
    return dataset
