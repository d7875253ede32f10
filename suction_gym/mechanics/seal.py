"""Linear limits of the suction seal on the contact wrench (ring-of-contacts model).

The seal is modelled, as in the paper's refs [11, 13], as a ring of lip contacts of
radius ``r`` preloaded by the vacuum force ``F_vac``. With ``W = (F, tau)`` the wrench
the cup exerts on the object in the contact frame (z into the object, Fz > 0 pushes),
the ring carries the normal load ``N = Fz + F_vac``; the seal holds while

* the ring stays pressed, ``N >= 0`` (the vacuum bounds the pull, ``-Fz <= F_vac``);
* no lip point lifts under bending, ``|(tau_x, tau_y)| <= r N / 2`` (a linear load
  distribution around the ring goes negative beyond that);
* the lip does not slide, ``|(F_x, F_y)| <= mu N`` and ``|tau_z| <= mu r N``;

the two disc limits are replaced by inscribed octagons, as the paper does for friction
cones (eq. 9), so that all limits are linear: ``A W <= b``. Each row is scaled so that
``b`` is the vacuum force: ``(b - A W) / F_vac`` is then a unitless margin, 1 when the
seal is unloaded, 0 where it breaks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.mechanics.contact import octagon_directions


@dataclass(frozen=True)
class SealLimits:
    """The seal's linear wrench constraints ``A @ W <= b`` and where they come from."""

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    vacuum_force: float
    lip_radius: float
    friction: float

    def margin(self, wrench: ArrayLike) -> float:
        """Smallest normalised slack over the constraints: 1 unloaded, < 0 broken."""
        slack = self.b - self.A @ np.asarray(wrench, dtype=np.float64)
        return float(np.min(slack) / self.vacuum_force)

    def holds(self, wrench: ArrayLike) -> bool:
        """Whether the seal survives the contact wrench."""
        return self.margin(wrench) >= 0.0


def ring_seal_limits(vacuum_force: float, lip_radius: float, friction: float) -> SealLimits:
    """Build the ring-of-contacts seal limits (see the module docstring)."""
    if vacuum_force <= 0 or lip_radius <= 0 or friction <= 0:
        raise ValueError(
            f"seal parameters must be positive: vacuum_force={vacuum_force}, "
            f"lip_radius={lip_radius}, friction={friction}"
        )
    # The octagon inscribed in the unit circle has apothem cos(pi/8): scale so that the
    # octagon's faces touch the disc (conservative, inside the true limit).
    apothem = np.cos(np.pi / 8.0)
    rows: list[NDArray[np.float64]] = []
    # pull limit: -Fz <= F_vac
    rows.append(np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0]))
    for d in octagon_directions():
        # shear: d . (Fx, Fy) / apothem <= mu (Fz + F_vac)  ->  d.F/(mu apothem) - Fz <= F_vac
        rows.append(np.array([d[0] / (friction * apothem), d[1] / (friction * apothem), -1.0, 0, 0, 0]))
    for d in octagon_directions():
        # bending: d . (tx, ty) / apothem <= r (Fz + F_vac) / 2
        scale = 2.0 / (lip_radius * apothem)
        rows.append(np.array([0.0, 0.0, -1.0, d[0] * scale, d[1] * scale, 0.0]))
    for sign in (1.0, -1.0):
        # torsion: |tz| <= mu r (Fz + F_vac)
        rows.append(np.array([0.0, 0.0, -1.0, 0.0, 0.0, sign / (friction * lip_radius)]))
    A = np.vstack(rows)
    b = np.full(A.shape[0], float(vacuum_force))
    A.setflags(write=False)
    b.setflags(write=False)
    return SealLimits(A=A, b=b, vacuum_force=float(vacuum_force), lip_radius=float(lip_radius),
                      friction=float(friction))
