"""Scalar pose math for the EGM worker's 4 ms cycle: plain floats and tuples, no numpy.

On 3- and 4-vectors plain floats are several times faster than numpy, and the worker
does this every cycle. The checks are the same as :mod:`suction_gym.hardware.real.safety`'s
(a test compares them on random poses). Quaternions (w, x, y, z), positions in m.
"""

from __future__ import annotations

import math
from typing import Protocol


class CycleLimits(Protocol):
    """What the worker checks every cycle (the real env's ``SafetyConfig`` is one); task frame, SI units.

    The worker refuses a set-point outside the workspace box or the tilt cone, faults on
    a measured pose outside them by more than the margins, moves the set-point at most
    ``max_cycle_*`` per cycle, and holds a motion whose commands stopped for
    ``command_timeout``.
    """

    workspace_min: tuple[float, ...]
    workspace_max: tuple[float, ...]
    tilt_cone_deg: float
    measured_margin: float
    measured_margin_deg: float
    max_cycle_translation: float
    max_cycle_rotation: float
    command_timeout: float
    ft_timeout: float


#: s between EgmRobot datagrams, the controller's default
EGM_CYCLE = 0.004

Vec = tuple[float, float, float]
Quat = tuple[float, float, float, float]

#: m and rad by which a commanded pose may pass the box or the cone: the round-off of a pose that went
#: through the task -> EGM -> task transforms (1e-17 m), not a margin. Without it a set-point read back
#: on the box's edge was "outside", and the move back into the box was refused (issue 13, item 5).
COMMAND_TOLERANCE = 1e-9


def qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def qrot(q: Quat, v: Vec) -> Vec:
    w, x, y, z = q
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


def qnormalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def qdelta(a: Quat, b: Quat) -> tuple[Quat, float, Vec]:
    """b (same hemisphere as a), the angle of b a^-1 and its unit axis."""
    if a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] < 0.0:
        b = (-b[0], -b[1], -b[2], -b[3])
    d = qmul(b, (a[0], -a[1], -a[2], -a[3]))
    s = math.sqrt(d[1] * d[1] + d[2] * d[2] + d[3] * d[3])
    if s < 1e-15:
        return b, 0.0, (1.0, 0.0, 0.0)
    return b, 2.0 * math.atan2(s, d[0]), (d[1] / s, d[2] / s, d[3] / s)


def qturn(axis: Vec, angle: float, q: Quat) -> Quat:
    h = 0.5 * angle
    sh = math.sin(h)
    return qnormalize(qmul((math.cos(h), axis[0] * sh, axis[1] * sh, axis[2] * sh), q))


def qangle(a: Quat, b: Quat) -> float:
    """Angle of the rotation between two unit quaternions, rad."""
    dot = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, dot))


def slerp(a: Quat, b: Quat, s: float) -> Quat:
    b, angle, axis = qdelta(a, b)
    return qturn(axis, s * angle, a)


def rate_limit(p: Vec, q: Quat, gp: Vec, gq: Quat, max_t: float, max_r: float) -> tuple[Vec, Quat, bool]:
    dx, dy, dz = gp[0] - p[0], gp[1] - p[1], gp[2] - p[2]
    gq, angle, axis = qdelta(q, gq)
    n_p = math.sqrt(dx * dx + dy * dy + dz * dz)
    scale = 1.0
    if n_p > max_t:
        scale = max_t / n_p
    if angle > max_r:
        scale = min(scale, max_r / angle)
    if scale >= 1.0:
        return gp, qnormalize(gq), False
    return (p[0] + scale * dx, p[1] + scale * dy, p[2] + scale * dz), qturn(axis, scale * angle, q), True


class PoseLimits:
    """The workspace box and tilt cone as floats, for commanded and measured poses."""

    def __init__(self, safety: CycleLimits) -> None:
        self.lo = tuple(float(v) for v in safety.workspace_min)
        self.hi = tuple(float(v) for v in safety.workspace_max)
        self.margin = float(safety.measured_margin)
        self.cos_cone = math.cos(min(math.pi, math.radians(safety.tilt_cone_deg) + COMMAND_TOLERANCE))
        self.cos_cone_measured = math.cos(math.radians(min(180.0, safety.tilt_cone_deg + safety.measured_margin_deg)))

    def ok(self, p: Vec, q: Quat, measured: bool = False) -> bool:
        m = self.margin if measured else COMMAND_TOLERANCE
        lo, hi = self.lo, self.hi
        if not (lo[0] - m <= p[0] <= hi[0] + m and lo[1] - m <= p[1] <= hi[1] + m and lo[2] - m <= p[2] <= hi[2] + m):
            return False
        _, x, y, _ = q
        down = -(1.0 - 2.0 * (x * x + y * y))  # -(tool z axis . task z) = cos(tilt)
        return down >= (self.cos_cone_measured if measured else self.cos_cone)


