"""The wrist force-torque sensor: MuJoCo's reading, cup weight compensated, noise and bias."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from suction_gym.tasks import Task, TaskConfig

if TYPE_CHECKING:
    from suction_gym.sim.model_builder import SceneIds


class ForceTorqueSensor:
    """A 6-axis F/T sensor between the wrist and the cup, reading in the tool frame.

    The reading is the wrench the cup exerts on the robot about the tool origin, as an
    ATI sensor reports it after tool-weight compensation: the nominal weight of the
    mount and the lip (at their rest positions) is removed, then the bias is added and
    Gaussian noise drawn from the environment's generator. The ``ft_bias`` and
    ``ft_noise_std`` perturbations set the last two (:mod:`suction_gym.perturbations`).
    """

    def __init__(self, config: TaskConfig, task: Task) -> None:
        cup = config.cup
        self._mass = cup.mount_mass + cup.lip_mass
        # centre of mass of mount + lip at rest, tool frame
        com_z = (cup.mount_mass * cup.adaptor_length / 2.0
                 + cup.lip_mass * (cup.adaptor_length + cup.neutral_length - 0.0015)) / self._mass
        self._com = np.array([0.0, 0.0, com_z])
        self._gravity = np.array([0.0, 0.0, -config.gravity])
        self._weight_z = float(self._mass * self._gravity[2])  # N along world z
        self._com_z = float(com_z)
        self._default_std = np.array([config.sensor.force_noise_std] * 3 + [config.sensor.torque_noise_std] * 3)
        self._default_bias = np.asarray(config.sensor.bias, dtype=np.float64)
        self._std = self._default_std.copy()
        self._bias = self._default_bias.copy()

    def set_bias(self, offset: tuple[float, ...]) -> None:
        """Add the episode's bias ``offset`` (N, N m) to the preset's (``ft_bias``); written in place."""
        self._bias[:] = self._default_bias + np.asarray(offset)

    def set_noise_std(self, std: tuple[float, ...] | None) -> None:
        """The episode's noise std (force N, torque N m); None keeps the preset's (``ft_noise_std``)."""
        if std is None:
            self._std[:] = self._default_std
        else:
            self._std[:] = np.repeat(np.asarray(std, dtype=np.float64), 3)

    @property
    def noise_std(self) -> NDArray[np.float64]:
        """Per-axis noise std of one reading (Fx, Fy, Fz in N, Tx, Ty, Tz in N m)."""
        return self._std.copy()

    def true_wrench(self, data: mujoco.MjData, ids: SceneIds) -> NDArray[np.float64]:
        """Noise-free compensated reading: the cup's wrench on the robot, tool frame."""
        adr = ids.ft_sensor_adr
        # MuJoCo reports the wrench the wrist exerts on the mount subtree; the cup's wrench on
        # the robot is its negative.
        compensated = -data.sensordata[adr:adr + 6]
        # the weight's pull on the robot in the tool frame, world_from_tool.T @ (m g): gravity is along world z,
        # so it is m g times the tool frame's row 2 (bitwise the same product, without the 3 x 3 one)
        weight = data.xmat[ids.mount_body, 6:9] * self._weight_z
        compensated[:3] -= weight
        # torque of the weight about the tool origin, com x weight with com = (0, 0, z)
        wx, wy, _ = weight.tolist()
        z = self._com_z
        compensated[3] += z * wy
        compensated[4] -= z * wx
        return compensated

    def signals(self, data: mujoco.MjData, ids: SceneIds) -> tuple[NDArray[np.float64], NDArray[np.float64], float,
                                                                   float, NDArray[np.float64], NDArray[np.float64]]:
        """What a compiled reading reads (:func:`~suction_gym.sim.kernels.wrist_and_reading`), views bound once.

        ``(the sensor's sensordata, the mount's world z row in its axes, weight along z, N, the
        centre of mass's z, m, bias, noise std)``; bias and std are updated in place by the setters.
        """
        adr = ids.ft_sensor_adr
        return (data.sensordata[adr:adr + 6], data.xmat[ids.mount_body, 6:9], self._weight_z, self._com_z,
                self._bias, self._std)

    def mean_reading(self, wrench: NDArray[np.float64], n_samples: int, rng: np.random.Generator
                     ) -> NDArray[np.float64]:
        """The mean of ``n_samples`` readings of a still ``wrench``: bias plus noise shrunk by the averaging."""
        return wrench + self._bias + rng.normal(0.0, 1.0, 6) * self._std / np.sqrt(n_samples)

    def read(self, data: mujoco.MjData, ids: SceneIds, rng: np.random.Generator) -> NDArray[np.float64]:
        """One reading: compensated wrench plus bias plus noise."""
        reading = self.true_wrench(data, ids)
        reading += self._bias
        reading += rng.normal(0.0, 1.0, 6) * self._std
        return reading
