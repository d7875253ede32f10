"""Quasi-static mechanics of tilting a block with a push-only point finger (``docs/point_finger.md``).

The planar problem in the task frame (x towards the pivot edge, z up, tilt theta about
+y about the edge ``x = a/2``): a point finger on the top face at ``d`` from the centre
towards the pivot edge pushes with a normal force ``N >= 0`` and a tangential force
``T`` (along the face, towards the pivot edge) within its friction cone
``|T| <= mu_f N``; the table holds the pivot edge with ``E = (E_x, E_z)`` within its
cone ``|E_x| <= mu_e E_z``; gravity ``m g`` acts at the centre. With ``l = a/2 - d`` the
finger's distance to the pivot edge along the face, the moment balance about the edge
fixes the tangential force for a given normal force (eq. 13 projected):

    h T - l N = M(theta) = m g (a/2 cos theta - h/2 sin theta),

so the whole problem has one unknown, N. The force balance then gives the edge force

    E_z = T sin theta + N cos theta + m g,     E_x = N sin theta - T cos theta,

linear in N, and the edge's cone and normal-force threshold (eq. 9, 10) bound N to an
interval. The friction the finger needs is ``|T| / N = |M / N + l| / h``, monotone in
1/N, hence smallest at an end of that interval (or zero where ``N = -M / l`` lies in it).
A quasi-static tilt to theta_max exists iff the needed friction stays within ``mu_f`` for
every angle on the way. Before the balance angle (M > 0) the finger must drag the top
face towards the edge; the needed friction exceeds ``l / h`` and tends to it for a hard
press, so no offset with ``l >= mu_f h`` can start the tilt: ``d > a/2 - mu_f h``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PointFingerMechanics:
    """The planar block-tilt statics for a push-only point finger (see the module docstring).

    Attributes:
        a, h: block size along the tilt direction and height, m.
        weight: m g, N.
        finger_friction: mu_f at the finger.
        edge_friction: mu_e at the pivot edge.
        edge_normal_min: smallest total normal force on the pivot edge, N (eq. 10;
            the QP agent asks its threshold per edge end, so twice it here).
        late_edge_normal_min / late_angle: the threshold from ``late_angle`` (rad) on
            (None: no change), as the QP agent lowers it late in the tilt.
        finger_normal_min: smallest finger normal force, N (0: push only).
        finger_normal_max: largest finger normal force, N (inf: unbounded).
    """

    a: float
    h: float
    weight: float
    finger_friction: float
    edge_friction: float
    edge_normal_min: float = 0.0
    late_edge_normal_min: float | None = None
    late_angle: float = math.inf
    finger_normal_min: float = 0.0
    finger_normal_max: float = math.inf

    @classmethod
    def from_task(cls, task, edge_friction: float | None = None, **margins: float) -> PointFingerMechanics:
        """The nominal task's block, weight and frictions (a point-finger task gives its mu_f)."""
        a, _, h = (float(v) for v in task.block_size)
        mu_f = margins.pop("finger_friction", None)
        if mu_f is None:
            mu_f = task.finger_friction if task.finger_friction > 0 else 0.5
        return cls(a=a, h=h, weight=float(task.block_mass * task.gravity), finger_friction=float(mu_f),
                   edge_friction=float(task.friction if edge_friction is None else edge_friction), **margins)

    def critical_offset(self) -> float:
        """Smallest finger offset that can start the tilt (theta = 0, unbounded press): ``a/2 - mu_f h``."""
        return self.a / 2.0 - self.finger_friction * self.h

    def moment(self, theta: float) -> float:
        """M(theta): the moment about the edge the finger must supply against gravity, N m."""
        return self.weight * (self.a / 2.0 * math.cos(theta) - self.h / 2.0 * math.sin(theta))

    def edge_threshold(self, theta: float) -> float:
        """The total edge normal-force threshold at theta (eq. 10)."""
        if self.late_edge_normal_min is not None and theta >= self.late_angle:
            return self.late_edge_normal_min
        return self.edge_normal_min

    def normal_interval(self, theta: float, offset: float) -> tuple[float, float]:
        """The finger normal forces N that the edge's cone and threshold allow (lo > hi: none)."""
        s, c = math.sin(theta), math.cos(theta)
        ell, h, M = self.a / 2.0 - offset, self.h, self.moment(theta)
        lo, hi = self.finger_normal_min, self.finger_normal_max
        # each constraint: alpha + beta N >= 0
        ez = (M * s / h + self.weight, ell * s / h + c)
        ex = (-M * c / h, s - ell * c / h)
        mu = self.edge_friction
        rows = [
            (ez[0] - self.edge_threshold(theta), ez[1]),  # eq. 10 at the edge
            (mu * ez[0] - ex[0], mu * ez[1] - ex[1]),  # eq. 9: E_x <= mu E_z
            (mu * ez[0] + ex[0], mu * ez[1] + ex[1]),  # eq. 9: -E_x <= mu E_z
        ]
        for alpha, beta in rows:
            if abs(beta) < 1e-15:
                if alpha < 0.0:
                    return math.inf, -math.inf
            elif beta > 0.0:
                lo = max(lo, -alpha / beta)
            else:
                hi = min(hi, -alpha / beta)
        return lo, hi

    def required_friction(self, theta: float, offset: float) -> float:
        """The smallest finger friction coefficient that balances the block at theta (inf: none does)."""
        lo, hi = self.normal_interval(theta, offset)
        if lo > hi:
            return math.inf
        ell, h, M = self.a / 2.0 - offset, self.h, self.moment(theta)
        if ell > 0.0 and lo <= -M / ell <= hi:
            return 0.0  # a pure push balances it
        candidates = [n for n in (lo, hi) if math.isfinite(n) and n > 0.0]
        ratios = [abs(M / n + ell) / h for n in candidates]
        if math.isinf(hi):
            ratios.append(abs(ell) / h)  # the limit of a hard press
        return min(ratios) if ratios else math.inf

    def feasible(self, theta: float, offset: float, strict: bool = False) -> bool:
        """Whether the block can be held at theta; ``strict`` excludes reaching the limit only as N -> inf."""
        needed = self.required_friction(theta, offset)
        if strict:
            return needed < self.finger_friction - 1e-12
        return needed <= self.finger_friction + 1e-12

    def max_angle(self, offset: float, up_to: float = math.pi / 2.0,
                  step: float = math.radians(0.1)) -> float | None:
        """Largest theta (on a ``step`` grid) with every angle in [0, theta] feasible; None: not even theta = 0."""
        reached = None
        for theta in np.arange(0.0, up_to + 0.5 * step, step):
            if not self.feasible(float(theta), offset, strict=True):
                break
            reached = float(theta)
        return reached

    def can_tilt(self, offset: float, target: float) -> bool:
        """Whether a quasi-static tilt from flat to ``target`` exists."""
        reached = self.max_angle(offset, up_to=target)
        return reached is not None and reached >= target - 1e-9
