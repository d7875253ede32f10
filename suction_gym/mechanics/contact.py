"""Contact conventions shared by the simulator, the calibration rig and the agents.

* :func:`octagon_directions`: the eight unit directions of the paper's inscribed
  octagons (eq. 9), used for friction cones and for the seal's disc limits.
* :func:`tool_wrench_to_contact`: a tool-frame F/T reading at cup displacement ``X``
  turned into the cup's wrench on the object in the contact frame, the conversion by
  which the rig stores its samples and the agents read their feedback, so that model
  and feedback agree.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.mechanics.rotations import cross, rotvec_to_matrix

Array = NDArray[np.float64]


def octagon_directions() -> Array:
    """The eight ``d_k = (sin(k pi/4), cos(k pi/4))``, k = 1..8, of eq. 9 (8 x 2)."""
    k = np.arange(1, 9)
    return np.stack([np.sin(k * np.pi / 4.0), np.cos(k * np.pi / 4.0)], axis=1)


def tool_wrench_to_contact(reading: ArrayLike, X: ArrayLike, tool_from_rigid_end: ArrayLike) -> Array:
    """Contact-frame wrench on the object from a tool-frame F/T reading at displacement X.

    The reading is the cup's wrench on the robot about the tool origin; the cup's wrench
    on the object is its negative, moved to the rigid end (``tau_re = tau - t x f``,
    ``t = tool_from_rigid_end``, axes equal) and expressed about the lip centre in the
    contact frame: ``f_c = R f``, ``tau_c = R tau_re + p x (R f)``, ``(R, p)`` the rigid
    end's pose X in the contact frame.
    """
    w = np.asarray(reading, dtype=np.float64)
    x = np.asarray(X, dtype=np.float64)
    force = -w[:3]
    torque_re = -w[3:] - cross(np.asarray(tool_from_rigid_end, dtype=np.float64), force)
    contact_from_rigid_end = rotvec_to_matrix(x[3:])
    force_c = contact_from_rigid_end @ force
    return np.concatenate([force_c, contact_from_rigid_end @ torque_re + cross(x[:3], force_c)])
