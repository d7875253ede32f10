"""The calibration rig's share of the real cup data: recording sessions, wrench offsets, torque lever.

The real calibration file mixes what the cup does with what the rig adds. The rig
recorded in sessions: each sweeps the compression levels from the least compressed
down, and begins every level with a *neutral check* (the cup only compressed, no shear
or bend), where a symmetric cup exerts no lateral force and no torque. What the
neutral checks read is therefore the rig's: an offset of the F/T sensor that changes
from session to session (Tx and Ty by tens of N·mm). A second, constant rig effect
shows in the coupling of shear and bending: the measured torque per unit lateral
shift is 1.3–1.5 times the lateral force per unit bend, which no conservative cup can
produce; both agree once the torques are referred to a point a few millimetres along
the cup axis (a torque-reference lever, ``tau_rig = tau_cup + lever x F``).

:class:`RigBias` holds these nuisance parameters, fitted jointly with the cup law
(:mod:`suction_gym.sim.cup_law_fit`), and removes them from measured wrenches, so the
law is fitted to — and judged on — the cup alone. :func:`find_sessions` reads the
sessions off the sample order; :func:`level_split` is the held-out-compression split.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Wrench axes, in the order of the offsets.
AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")


def neutral_checks(X: ArrayLike, tolerance: float = 1e-9) -> NDArray[np.bool_]:
    """Samples at a neutral pose: no lateral shift, no rotation (only compression)."""
    X = _displacements(X)
    return np.all(np.abs(X[:, [0, 1, 3, 4, 5]]) <= tolerance, axis=1)


def find_sessions(X: ArrayLike, rise: float = 0.25e-3, min_size: int = 40) -> NDArray[np.int64]:
    """Session index of every sample, read off the sample order of a calibration file.

    A session is a sweep of compression levels: it starts at a neutral check whose
    ``pz`` lies more than ``rise`` (m) above the previous neutral check's (the rig went
    back up to start a new sweep). A session shorter than ``min_size`` samples is
    merged with the next one (the last, with the one before).
    """
    X = _displacements(X)
    if rise <= 0.0 or min_size < 1:
        raise ValueError(f"rise must be > 0 and min_size >= 1, got {rise} and {min_size}")
    checks = np.flatnonzero(neutral_checks(X))
    starts = [0] + [int(b) for a, b in zip(checks[:-1], checks[1:], strict=True) if X[b, 2] > X[a, 2] + rise]
    starts = sorted(set(starts))
    bounds = [*starts, len(X)]
    kept: list[int] = []
    pending: int | None = None
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        start = a if pending is None else pending
        if b - start < min_size:
            pending = start
            continue
        kept.append(start)
        pending = None
    if not kept:
        kept = [0]
    session = np.zeros(len(X), dtype=np.int64)
    for i, start in enumerate(kept):
        session[start:] = i
    return session


def level_split(
    X: ArrayLike, step: float = 0.5e-3, every: int = 3
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(train, test) indices holding out every ``every``-th compression level (pz on a ``step`` grid).

    The test samples lie at compressions the training set never saw, so a model must
    interpolate between levels (the split of ``scripts/validate_model.py``).
    """
    X = _displacements(X)
    levels = np.round(X[:, 2] / step).astype(np.int64)
    held = np.isin(levels, np.unique(levels)[1::every])
    return np.flatnonzero(~held), np.flatnonzero(held)


@dataclass(frozen=True)
class RigBias:
    """Per-session wrench offsets and a torque-reference lever: the rig's share of a measured wrench.

    ``measured = cup + offsets[session] + (0, lever x F_measured)``, all in the contact
    frame (N, N·m, m).

    Args:
        session_starts: index of each session's first sample (sorted, starting at 0).
        offsets: (S, 6) constant wrench offset of each session.
        lever: (3,) torque-reference lever, m.
    """

    session_starts: tuple[int, ...]
    offsets: tuple[tuple[float, ...], ...]
    lever: tuple[float, float, float]

    def __post_init__(self) -> None:
        starts = tuple(int(s) for s in self.session_starts)
        offsets = tuple(tuple(float(v) for v in row) for row in self.offsets)
        lever = tuple(float(v) for v in self.lever)
        object.__setattr__(self, "session_starts", starts)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "lever", lever)
        if not starts or starts[0] != 0 or any(b <= a for a, b in zip(starts[:-1], starts[1:], strict=True)):
            raise ValueError(f"session_starts must start at 0 and increase, got {starts}")
        if len(offsets) != len(starts) or any(len(row) != 6 for row in offsets):
            raise ValueError(f"offsets must be {len(starts)} rows of 6 numbers (one per session)")
        if len(lever) != 3:
            raise ValueError(f"lever must be 3 numbers (m), got {self.lever}")
        if not all(math.isfinite(v) for v in (*lever, *(v for row in offsets for v in row))):
            raise ValueError("rig offsets and lever must be finite")

    @classmethod
    def from_sessions(cls, session: ArrayLike, offsets: ArrayLike, lever: ArrayLike) -> RigBias:
        """From a per-sample session index (as :func:`find_sessions` returns it)."""
        session = np.asarray(session, dtype=np.int64)
        starts = [0] + [int(i) for i in np.flatnonzero(np.diff(session)) + 1]
        return cls(tuple(starts), tuple(map(tuple, np.asarray(offsets, dtype=np.float64))), tuple(lever))

    @property
    def sessions(self) -> int:
        """Number of sessions."""
        return len(self.session_starts)

    def session_of(self, n: int) -> NDArray[np.int64]:
        """Session index of each of ``n`` samples in file order."""
        if n < self.session_starts[-1] + 1:
            raise ValueError(f"{n} samples, but the last session starts at sample {self.session_starts[-1]}")
        session = np.zeros(n, dtype=np.int64)
        for i, start in enumerate(self.session_starts):
            session[start:] = i
        return session

    def rig_wrench(self, W: ArrayLike) -> NDArray[np.float64]:
        """The rig's share of each measured wrench (N, 6), samples in file order."""
        W = _wrenches(W)
        share = np.asarray(self.offsets)[self.session_of(len(W))]
        share[:, 3:] += np.cross(np.asarray(self.lever), W[:, :3])
        return share

    def remove(self, W: ArrayLike) -> NDArray[np.float64]:
        """The cup's wrench: measured wrenches (file order) less the rig's share."""
        W = _wrenches(W)
        return W - self.rig_wrench(W)

    def to_dict(self) -> dict[str, Any]:
        """JSON layout (SI), as stored in the law's metadata."""
        return {
            "session_starts": list(self.session_starts),
            "offsets": [list(row) for row in self.offsets],
            "offset_axes": list(AXES),
            "lever": list(self.lever),
            "units": "offsets N and N*m, lever m; measured = cup + offsets[session] + (0, lever x F)",
        }

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any]) -> RigBias:
        """Inverse of :meth:`to_dict`; ValueError names a missing key."""
        try:
            return cls(tuple(raw["session_starts"]), tuple(map(tuple, raw["offsets"])), tuple(raw["lever"]))
        except KeyError as error:
            raise ValueError(f"rig bias record lacks {error}") from error
        except TypeError as error:
            raise ValueError(f"rig bias record malformed: {error}") from error


def _displacements(X: ArrayLike) -> NDArray[np.float64]:
    array = np.asarray(X, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 6:
        raise ValueError(f"displacements must have shape (N, 6), got {np.shape(X)}")
    return array


def _wrenches(W: ArrayLike) -> NDArray[np.float64]:
    array = np.asarray(W, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 6:
        raise ValueError(f"wrenches must have shape (N, 6), got {np.shape(W)}")
    return array


__all__: Sequence[str] = ("AXES", "RigBias", "find_sessions", "level_split", "neutral_checks")
