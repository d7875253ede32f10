"""The simulated suction cup's force–deformation law, applied natively by MuJoCo.

The law is a sum of MuJoCo fixed-tendon springs over the cup's six joints
``q = (sx, sy, sz, ax, ay, az)`` (see :mod:`suction_gym.mechanics.cup_kinematics`). Tendon
``i`` has length ``L_i = c_i · q``, stiffness ``k_i >= 0`` and a dead-band spring
length ``[lo_i, hi_i]``; MuJoCo adds the passive generalized force

    qfrc_passive(q) = -sum_i c_i k_i phi_i(c_i · q),
    phi_i(L) = L - hi_i if L > hi_i,  L - lo_i if L < lo_i,  0 otherwise,

at every physics step with no Python in the loop. Each term is the gradient of
``-k_i phi_i^2 / 2``, so the law is conservative, passive and piecewise linear. The
cup is in equilibrium with the object when ``qfrc_passive(q) = J(q)^T W``, ``W`` the
wrench the cup exerts on the object (contact frame, ``Fz > 0`` pushes), which is how
:meth:`CupLaw.contact_wrench` turns a displacement into a wrench.

The numbers live in ``cup_law_params.json`` beside this module, written by
``scripts/fit_cup_law.py`` from the real calibration data (``docs/cup_law.md``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.mechanics.cup_kinematics import displacement_to_joints, wrench_from_joint_forces

#: The committed law, written by ``scripts/fit_cup_law.py``.
DEFAULT_PARAMS_PATH = Path(__file__).with_name("cup_law_params.json")

#: Joint order of the coefficient vectors, as in :mod:`suction_gym.mechanics.cup_kinematics`.
JOINT_ORDER = ("sx", "sy", "sz", "ax", "ay", "az")

_TOP_KEYS = {"format", "neutral_length", "torsion", "tendons", "metadata"}
_TENDON_KEYS = {"coef", "stiffness", "springlength", "kind"}
_TORSION_KEYS = {"stiffness", "note"}
_FORMAT = "suction_gym.cup_law/1"


@dataclass(frozen=True)
class CupTendon:
    """One fixed-tendon spring: length ``coef · q``, stiffness, dead band ``[lo, hi]``."""

    coef: tuple[float, float, float, float, float, float]
    stiffness: float
    springlength: tuple[float, float]
    kind: str = ""

    def __post_init__(self) -> None:
        coef = tuple(float(c) for c in self.coef)
        lo, hi = (float(v) for v in self.springlength)
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "springlength", (lo, hi))
        object.__setattr__(self, "stiffness", float(self.stiffness))
        if len(coef) != 6 or not all(math.isfinite(c) for c in coef):
            raise ValueError(f"tendon coef must be 6 finite numbers, got {self.coef}")
        if not any(coef):
            raise ValueError("tendon coef is all zero: the tendon would act on no joint")
        if not (math.isfinite(self.stiffness) and self.stiffness >= 0.0):
            raise ValueError(f"tendon stiffness must be finite and >= 0, got {self.stiffness}")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"tendon springlength must be finite with lo <= hi, got {self.springlength}")
        if lo == hi == -1.0:
            # MuJoCo reads springlength (-1, -1) as "use the length at qpos_spring".
            raise ValueError("tendon springlength (-1, -1) is MuJoCo's sentinel for 'rest length at qpos0'")


def _tendon_forces(tendons: Sequence[CupTendon], q: NDArray[np.float64]) -> NDArray[np.float64]:
    coef = np.array([t.coef for t in tendons])  # (m, 6)
    stiffness = np.array([t.stiffness for t in tendons])
    lo = np.array([t.springlength[0] for t in tendons])
    hi = np.array([t.springlength[1] for t in tendons])
    length = q @ coef.T  # (n, m)
    stretch = np.where(length > hi, length - hi, np.where(length < lo, length - lo, 0.0))
    return -(stretch * stiffness) @ coef


@dataclass(frozen=True)
class CupLaw:
    """The cup's ground-truth force–deformation law as fixed-tendon springs.

    Args:
        tendons: the fitted springs (linear and dead-band terms).
        torsion_stiffness: linear spring on the torsion hinge ``az``, N·m/rad; added as
            one more tendon.
        neutral_length: distance from the rigid end to the lip at ``q = 0``, m; the law
            exerts no wrench there.
        metadata: provenance and fit figures, carried along unchanged.
    """

    tendons: tuple[CupTendon, ...]
    torsion_stiffness: float
    neutral_length: float
    metadata: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tendons", tuple(self.tendons))
        if not self.tendons:
            raise ValueError("a cup law needs at least one tendon")
        if not all(isinstance(t, CupTendon) for t in self.tendons):
            raise ValueError("tendons must be CupTendon instances")
        if not (math.isfinite(self.torsion_stiffness) and self.torsion_stiffness >= 0.0):
            raise ValueError(f"torsion stiffness must be finite and >= 0, got {self.torsion_stiffness}")
        if not (math.isfinite(self.neutral_length) and self.neutral_length > 0.0):
            raise ValueError(f"neutral length must be finite and > 0, got {self.neutral_length}")

    # ------------------------------------------------------------------ loading
    @classmethod
    def default(cls) -> CupLaw:
        """The committed law fitted to the real cup (``cup_law_params.json``)."""
        return cls.from_json(DEFAULT_PARAMS_PATH)

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> CupLaw:
        """Load and validate a law file; ValueError names the problem."""
        path = Path(path)
        try:
            raw = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(f"cannot read cup law file {path}: {error}") from error
        try:
            return cls.from_dict(raw)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from error

    @classmethod
    def from_dict(cls, raw: Any) -> CupLaw:
        """Build a law from the JSON layout written by ``scripts/fit_cup_law.py``."""
        if not isinstance(raw, dict):
            raise ValueError("cup law must be a JSON object")
        unknown = set(raw) - _TOP_KEYS
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)}; expected {sorted(_TOP_KEYS)}")
        missing = {"format", "neutral_length", "torsion", "tendons"} - set(raw)
        if missing:
            raise ValueError(f"missing keys {sorted(missing)}")
        if raw["format"] != _FORMAT:
            raise ValueError(f"format is {raw['format']!r}, expected {_FORMAT!r}")
        torsion = raw["torsion"]
        if not isinstance(torsion, dict) or "stiffness" not in torsion:
            raise ValueError("'torsion' must be an object with a 'stiffness'")
        if set(torsion) - _TORSION_KEYS:
            raise ValueError(f"unknown keys {sorted(set(torsion) - _TORSION_KEYS)} in 'torsion'")
        if not isinstance(raw["tendons"], list):
            raise ValueError("'tendons' must be a list")
        tendons = []
        for i, entry in enumerate(raw["tendons"]):
            if not isinstance(entry, dict):
                raise ValueError(f"tendon {i} must be an object")
            if set(entry) - _TENDON_KEYS:
                raise ValueError(f"tendon {i}: unknown keys {sorted(set(entry) - _TENDON_KEYS)}")
            if {"coef", "stiffness", "springlength"} - set(entry):
                raise ValueError(f"tendon {i}: needs 'coef', 'stiffness' and 'springlength'")
            coef, springlength = entry["coef"], entry["springlength"]
            if not (isinstance(coef, list) and len(coef) == 6):
                raise ValueError(f"tendon {i}: 'coef' must be a list of 6 numbers")
            if not (isinstance(springlength, list) and len(springlength) == 2):
                raise ValueError(f"tendon {i}: 'springlength' must be a list [lo, hi]")
            try:
                tendons.append(
                    CupTendon(
                        coef=tuple(_number(c) for c in coef),
                        stiffness=_number(entry["stiffness"]),
                        springlength=(_number(springlength[0]), _number(springlength[1])),
                        kind=str(entry.get("kind", "")),
                    )
                )
            except ValueError as error:
                raise ValueError(f"tendon {i}: {error}") from error
        metadata = raw.get("metadata", {})
        if not isinstance(metadata, dict):
            raise ValueError("'metadata' must be an object")
        return cls(
            tendons=tuple(tendons),
            torsion_stiffness=_number(torsion["stiffness"], "torsion stiffness"),
            neutral_length=_number(raw["neutral_length"], "neutral_length"),
            metadata=dict(metadata),
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON layout that :meth:`from_dict` reads."""
        return {
            "format": _FORMAT,
            "neutral_length": self.neutral_length,
            "torsion": {
                "stiffness": self.torsion_stiffness,
                "note": "linear spring on the az hinge, N*m/rad, springlength [0, 0]",
            },
            "tendons": [
                {
                    "coef": list(t.coef),
                    "stiffness": t.stiffness,
                    "springlength": list(t.springlength),
                    "kind": t.kind,
                }
                for t in self.tendons
            ],
            "metadata": dict(self.metadata),
        }

    # --------------------------------------------------------------- evaluation
    @property
    def all_tendons(self) -> tuple[CupTendon, ...]:
        """The fitted tendons plus the torsion spring, in the order MuJoCo gets them."""
        torsion = CupTendon((0.0, 0.0, 0.0, 0.0, 0.0, 1.0), self.torsion_stiffness, (0.0, 0.0), "torsion")
        return (*self.tendons, torsion)

    def joint_forces(self, q: ArrayLike) -> NDArray[np.float64]:
        """MuJoCo's ``qfrc_passive`` from the tendons at joint positions q, (6,) or (N, 6)."""
        joints, single = _batch(q, "q")
        forces = _tendon_forces(self.all_tendons, joints)
        return forces[0] if single else forces

    def stiffness_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """Local stiffness ``-d qfrc_passive / dq`` (6 x 6 or N x 6 x 6), symmetric PSD."""
        joints, single = _batch(q, "q")
        tendons = self.all_tendons
        coef = np.array([t.coef for t in tendons])
        stiffness = np.array([t.stiffness for t in tendons])
        lo = np.array([t.springlength[0] for t in tendons])
        hi = np.array([t.springlength[1] for t in tendons])
        length = joints @ coef.T
        active = ((length > hi) | (length < lo) | (lo == hi)) * stiffness  # (n, m)
        hessian = np.einsum("nm,mi,mj->nij", active, coef, coef)
        return hessian[0] if single else hessian

    def contact_wrench(self, X: ArrayLike) -> NDArray[np.float64]:
        """Wrench (F in N, tau in N·m, contact frame) the cup exerts on the object at displacement X."""
        q = displacement_to_joints(X, self.neutral_length)
        return wrench_from_joint_forces(q, self.joint_forces(q))

    def stiffness_scaled(self, scale: float) -> CupLaw:
        """A copy with every stiffness times ``scale`` (same rest point): a perturbation."""
        if not (math.isfinite(scale) and scale >= 0.0):
            raise ValueError(f"stiffness scale must be finite and >= 0, got {scale}")
        tendons = tuple(dataclasses.replace(t, stiffness=t.stiffness * scale) for t in self.tendons)
        return dataclasses.replace(self, tendons=tendons, torsion_stiffness=self.torsion_stiffness * scale)

    # ------------------------------------------------------------------- MuJoCo
    def add_to_spec(self, spec: Any, joint_names: Sequence[str], name_prefix: str = "cup") -> list[str]:
        """Add the law's tendons to a ``mujoco.MjSpec``; returns the tendon names.

        Args:
            spec: the model spec that already holds the cup's six joints.
            joint_names: names of the joints in the order sx, sy, sz, ax, ay, az.
            name_prefix: tendon names are ``f"{name_prefix}_law{i}"`` and
                ``f"{name_prefix}_torsion"``.
        """
        joint_names = list(joint_names)
        if len(joint_names) != 6:
            raise ValueError(f"need 6 joint names ({', '.join(JOINT_ORDER)}), got {joint_names}")
        for name in joint_names:
            if spec.joint(name) is None:
                raise ValueError(f"spec has no joint named {name!r}")
        names = []
        for i, tendon in enumerate(self.all_tendons):
            name = f"{name_prefix}_torsion" if tendon.kind == "torsion" else f"{name_prefix}_law{i}"
            element = spec.add_tendon()
            element.name = name
            element.stiffness = [tendon.stiffness, 0.0, 0.0]  # linear term only, no polynomial
            element.springlength = list(tendon.springlength)
            element.springyield = 0.0  # elastic: MuJoCo must not move the rest length
            element.damping = [0.0, 0.0, 0.0]
            for joint, coef in zip(joint_names, tendon.coef, strict=True):
                if coef != 0.0:
                    element.wrap_joint(joint, coef)
            names.append(name)
        return names


def resolve_cup_law(cup_law: CupLaw | str | os.PathLike[str] | None) -> CupLaw:
    """A cup law given as a :class:`CupLaw`, a law file (JSON of ``scripts/fit_cup_law.py``) or None (the shipped law).

    Raises:
        ConfigError: the file is missing or not a cup law (the message names it), or the
            value is of another type.
    """
    from suction_gym.config import ConfigError

    if cup_law is None:
        return CupLaw.default()
    if isinstance(cup_law, CupLaw):
        return cup_law
    if isinstance(cup_law, (str, os.PathLike)):
        path = Path(cup_law)
        if not path.is_file():
            raise ConfigError(f"cup_law: {str(path)!r} is not a file (a law JSON written by scripts/fit_cup_law.py)")
        try:
            return CupLaw.from_json(path)
        except ValueError as error:
            raise ConfigError(f"cup_law: {error}") from error
    raise ConfigError(f"cup_law must be a CupLaw, a law file's path or None, got {type(cup_law).__name__}")


def holdout_split(
    n: int, fraction: float = 0.2, seed: int = 0
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Sorted (train, test) indices of a random hold-out, as ``scripts/fit_cup_law.py`` draws it."""
    order = np.random.default_rng(seed).permutation(n)
    n_test = int(round(fraction * n))
    return np.sort(order[n_test:]), np.sort(order[:n_test])


def nrmse(predicted: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """Per-axis RMSE divided by the target's standard deviation."""
    predicted, target = np.asarray(predicted), np.asarray(target)
    return np.sqrt(np.mean((predicted - target) ** 2, axis=0)) / np.std(target, axis=0)


def _number(value: Any, what: str = "value") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value}")
    return value


def _batch(q: ArrayLike, name: str) -> tuple[NDArray[np.float64], bool]:
    array = np.asarray(q, dtype=np.float64)
    single = array.ndim == 1
    array = np.atleast_2d(array)
    if array.ndim != 2 or array.shape[1] != 6:
        raise ValueError(f"{name} must have shape (6,) or (N, 6), got {np.shape(q)}")
    return array, single
