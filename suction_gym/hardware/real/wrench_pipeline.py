"""From the box's wrench in the sensor frame to the observation's: the cup's wrench on the robot.

The simulated observation (``suction_gym.sim.sensor``) is the wrench the cup exerts on
the robot, in the tool frame, about the tool origin, with the weight of what hangs
below the sensor (the cup's mount and lip) removed, in N and N m. On the rig the same
quantity takes four steps, each configurable:

1. static offset: subtract a calibrated sensor offset (sensor frame, SI);
2. sensor -> tool: ``F_t = R F_s``, ``tau_t = R tau_s + p x F_t`` with (p, R) the
   sensor frame's pose in the tool frame, and a sign flip for a sensor that reports
   the opposite action;
3. bias: subtract the commanded bias (tool frame), see :meth:`WrenchPipeline.bias_from`;
4. gravity: subtract the tool's weight ``m g`` at its centre of mass ``c``, both
   expressed in the tool frame from the measured tool orientation:
   ``F -= m g_t``, ``tau -= c x m g_t`` with ``g_t = R_tool^T g``.

The result of N samples is averaged (the original rig averaged 10 at 1 kHz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.hardware.geometry import Pose, quat_to_matrix

Array = NDArray[np.float64]


@dataclass(frozen=True)
class WrenchConfig:
    """The pipeline's parameters (SI units).

    Attributes:
        sensor_in_tool: pose of the sensor frame in the tool frame: x, y, z (m), qw, qx, qy, qz.
        invert: the sensor reports the wrench of the robot on the tool (flip the sign).
        tool_mass: mass below the sensor to compensate, kg.
        tool_com: its centre of mass in the tool frame, m.
        gravity: m/s^2.
        up_in_task: the direction opposite to gravity in the task frame.
        sensor_offset: calibrated offset of the sensor, subtracted first (sensor frame, N, N m).
        average_samples: samples averaged per observation.
        bias_mode: "host" (average samples and subtract) or "box" (the RDT software bias command).
        bias_samples: samples averaged by a host bias.
    """

    sensor_in_tool: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    invert: bool = False
    tool_mass: float = 0.0
    tool_com: tuple[float, ...] = (0.0, 0.0, 0.0)
    gravity: float = 9.81
    up_in_task: tuple[float, ...] = (0.0, 0.0, 1.0)
    sensor_offset: tuple[float, ...] = (0.0,) * 6
    average_samples: int = 10
    bias_mode: str = "host"
    bias_samples: int = 50

    def __post_init__(self) -> None:
        if len(self.sensor_in_tool) != 7:
            raise ValueError(f"wrench.sensor_in_tool needs 7 values (x y z qw qx qy qz), got {self.sensor_in_tool}")
        if len(self.tool_com) != 3 or len(self.up_in_task) != 3 or len(self.sensor_offset) != 6:
            raise ValueError("wrench.tool_com and up_in_task need 3 values, sensor_offset 6")
        if self.tool_mass < 0 or self.average_samples < 1 or self.bias_samples < 1:
            raise ValueError("wrench.tool_mass must be >= 0, average_samples and bias_samples >= 1")
        if self.bias_mode not in ("host", "box"):
            raise ValueError(f"wrench.bias_mode must be 'host' or 'box', got {self.bias_mode!r}")


class WrenchPipeline:
    """Sensor-frame samples to the compensated tool-frame wrench (see the module docstring)."""

    def __init__(self, config: WrenchConfig) -> None:
        self.config = config
        pose = Pose.from_values(config.sensor_in_tool)
        self._R = pose.rotation
        self._p = pose.position
        self._sign = -1.0 if config.invert else 1.0
        self._com = np.asarray(config.tool_com, dtype=np.float64)
        up = np.asarray(config.up_in_task, dtype=np.float64)
        self._gravity_task = -config.gravity * up / np.linalg.norm(up)
        self._offset = np.asarray(config.sensor_offset, dtype=np.float64)
        self.bias = np.zeros(6)  # tool frame; set only by a commanded bias

    def to_tool(self, samples: ArrayLike) -> Array:
        """Sensor-frame samples (6 or N x 6) to the tool frame, offset removed, uncompensated."""
        w = np.atleast_2d(np.asarray(samples, dtype=np.float64)) - self._offset
        force = self._sign * w[:, :3] @ self._R.T
        torque = self._sign * w[:, 3:] @ self._R.T + np.cross(self._p, force)
        return np.hstack([force, torque])

    def gravity_wrench(self, tool_quat_task: ArrayLike) -> Array:
        """The tool's weight on the robot in the tool frame at this orientation (task frame)."""
        g_tool = quat_to_matrix(tool_quat_task).T @ self._gravity_task
        weight = self.config.tool_mass * g_tool
        return np.concatenate([weight, np.cross(self._com, weight)])

    def compensate(self, samples: ArrayLike, tool_quat_task: ArrayLike) -> Array:
        """Compensated wrenches (N x 6) of sensor-frame samples at a tool orientation."""
        return self.to_tool(samples) - self.bias - self.gravity_wrench(tool_quat_task)

    def wrench(self, samples: ArrayLike, tool_quat_task: ArrayLike) -> Array:
        """The observation's wrench: the mean of the compensated samples."""
        samples = np.atleast_2d(np.asarray(samples, dtype=np.float64))
        if samples.shape[0] == 0:
            raise ValueError("no F/T samples to average")
        return self.compensate(samples, tool_quat_task).mean(axis=0)

    def bias_from(self, samples: ArrayLike, tool_quat_task: ArrayLike) -> Array:
        """Host bias: with the tool free, the mean reading beyond its own weight becomes the bias."""
        self.bias = self.to_tool(samples).mean(axis=0) - self.gravity_wrench(tool_quat_task)
        return self.bias.copy()

    def bias_after_box_zeroing(self, tool_quat_task: ArrayLike) -> Array:
        """Box bias: the box zeroed its output with the tool free here, so the weight must come back.

        The box's zero also took out the sensor's offset, so the static offset is dropped.
        """
        self._offset = np.zeros(6)
        self.bias = -self.gravity_wrench(tool_quat_task)
        return self.bias.copy()

    def clear_bias(self) -> None:
        """Back to the configured offset and no bias (a box's own zero stays in the box)."""
        self._offset = np.asarray(self.config.sensor_offset, dtype=np.float64)
        self.bias = np.zeros(6)
