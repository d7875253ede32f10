"""The effector strategy of the QP agent: what differs between the suction cup and the point finger.

:class:`~agents.qp.agent.QPAgent` has one ``act()``; an :class:`EffectorQP` supplies its
estimation, its control QP and its own ``info`` keys. The suction cup's is
:class:`~agents.qp.agent.SuctionCupQP`, the point finger's
:class:`~agents.qp.point_finger.PointFingerQP`. A new effector adds one subclass.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from suction_gym.tasks import Task

Array = NDArray[np.float64]


class EffectorQP(ABC):
    """What differs between effectors in the QP agent: estimation, control and their report.

    :meth:`QPAgent.act` calls :meth:`estimate`, then :meth:`plan` on its result, then
    :meth:`report` for the effector's own ``info`` keys. ``estimator`` and ``controller``
    are the effector's estimator and control QP. An estimate has ``angle`` and ``state``
    (a :class:`~agents.qp.kinematics.BlockState`); a plan has ``velocity`` (v, 12, or
    None: hold), ``forces``, ``goal``, ``normal_force`` and ``result``
    (a :class:`~agents.qp.fast_qp.QPResult`).
    """

    estimator: Any
    controller: Any

    @abstractmethod
    def reset(self, task: Task) -> None:
        """New episode: the block rests flat, the wrist at the task's start."""

    @abstractmethod
    def estimate(self, wrist_position: Array, wrist_rotation: Array, reading: Array) -> Any:
        """The state estimate from the wrist pose and the F/T reading."""

    @abstractmethod
    def plan(self, estimate: Any, reference: float) -> Any:
        """The control QP's plan from the estimate towards ``reference`` (rad); ``velocity`` None: hold."""

    @abstractmethod
    def report(self, estimate: Any, plan: Any) -> dict[str, Any]:
        """The effector's own ``info`` keys for this step."""
