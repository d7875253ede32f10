"""What the block's statics alone ask of the cup (any controller): the least push that lifts or holds it.

The control QP (:mod:`agents.qp.controller`) plans within friction cones narrowed by a margin; a block
that cannot be lifted within those cones and the seal's limits with a push the cup's model has data for
is held flat for good. :func:`least_push_to_hold` says what a tilt asks; the agent's
``controller.drop_unliftable_margin`` uses it at the episode's start, and ``python -m agents.experiments.robust
--feasibility`` prints it for the heavy block.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import linprog

from agents.qp.kinematics import BlockTiltKinematics
from suction_gym.mechanics.contact import octagon_directions


def least_push_to_hold(task: Any, friction: float, angle_deg: float, reserve: float = 0.0) -> float:
    """The least push (N, the cup's ``F_z`` on the block; negative: a pull) with which any cup wrench holds
    the block tilted by ``angle_deg`` within the seal's limits less ``reserve``; ``inf`` where none does.

    Statics alone, for any controller: the block rides on its pivot edge (the far edge unloaded: at 0 deg
    that is lift-off), the table's force at each edge end within its friction cone (the controller's
    octagon at ``friction``, inside the circular cone), the cup's wrench ``W`` balancing weight and edge
    forces (eq. 13) within eq. 8's ring of contacts, ``A W <= (1 - reserve) b``. The ring's load is the
    vacuum's plus the push, so a push widens every limit: the least push says what the tilt asks of the cup.
    """
    kin = BlockTiltKinematics(task)
    s = kin.state(math.radians(angle_deg), task.initial_wrist_position, np.eye(3))
    A, b = np.asarray(task.seal.A, dtype=np.float64), np.asarray(task.seal.b, dtype=np.float64)
    rows = []
    for end in (0, 1):  # eq. 9: d_k . (f_x, f_y) <= mu f_z
        for d in octagon_directions():
            row = np.zeros(12)
            row[3 * end:3 * end + 2], row[3 * end + 2] = d, -friction
            rows.append(row)
    seal = np.zeros((len(b), 12))
    seal[:, 6:12] = A
    cost = np.zeros(12)
    cost[8] = 1.0  # the push F_z
    bounds: list[tuple[float | None, float | None]] = [(None, None)] * 12
    bounds[2] = bounds[5] = (0.0, None)  # the table presses, or lets go
    result = linprog(cost, A_ub=np.vstack([np.array(rows), seal]),
                     b_ub=np.concatenate([np.zeros(len(rows)), (1.0 - reserve) * b]),
                     A_eq=kin.object_wrench_map(s), b_eq=-kin.gravity_wrench(), bounds=bounds, method="highs")
    return float(result.x[8]) if result.status == 0 else math.inf


def liftable(task: Any, friction: float, reserve: float, max_push: float) -> bool:
    """Whether the block lifts off its far edge (0 deg) within cones at ``friction`` and the seal's limits less
    ``reserve`` with a push of at most ``max_push`` (N)."""
    return least_push_to_hold(task, friction, 0.0, reserve) <= max_push
