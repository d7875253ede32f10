"""Per-episode perturbations: the paper's calibration errors (Sec. 7.4) and more.

A :class:`Perturbation` holds the true values that differ from the nominal task. The
environment takes one fixed set (``perturbation={...}``), one per reset
(``reset(options={"perturbation": {...}})``) and ranges to draw from per episode
(``randomize={key: [low, high]}``); unknown keys are refused by name.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from suction_gym.config import ConfigError


@dataclass(frozen=True)
class Perturbation:
    """True values that the agent does not know.

    Attributes:
        table_z_offset: true minus nominal table height, m (the paper: +-1, +-2 mm).
        pad_thickness: a compliant foam pad glued on the block's top, m (paper: 8 mm).
        mass_scale: true block mass over nominal.
        friction: true block-table friction coefficient; None keeps the nominal.
        cup_stiffness_scale: true cup stiffness over the fitted law.
        ft_bias: F/T bias (Fx, Fy, Fz in N, Tx, Ty, Tz in N m), added to every reading.
        ft_noise_std: F/T noise std (force N, torque N m); None keeps the preset's.
    """

    table_z_offset: float = 0.0
    pad_thickness: float = 0.0
    mass_scale: float = 1.0
    friction: float | None = None
    cup_stiffness_scale: float = 1.0
    ft_bias: tuple[float, ...] = (0.0,) * 6
    ft_noise_std: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        checks = {
            "table_z_offset": abs(self.table_z_offset) <= 0.01,
            "pad_thickness": 0.0 <= self.pad_thickness <= 0.02,
            "mass_scale": 0.05 <= self.mass_scale <= 20.0,
            "friction": self.friction is None or 0.0 < self.friction <= 3.0,
            "cup_stiffness_scale": 0.1 <= self.cup_stiffness_scale <= 10.0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if value is not None and not np.all(np.isfinite(value)):
                raise ConfigError(f"perturbation {name} must be finite, got {value!r}")
            if not ok:
                raise ConfigError(f"perturbation {name}={value!r} is out of its physical range")
        if len(self.ft_bias) != 6 or not np.all(np.isfinite(self.ft_bias)):
            raise ConfigError(f"perturbation ft_bias must be 6 finite values, got {self.ft_bias!r}")
        if self.ft_noise_std is not None and (
            len(self.ft_noise_std) != 2 or not np.all(np.isfinite(self.ft_noise_std))
            or min(self.ft_noise_std) < 0
        ):
            raise ConfigError(f"perturbation ft_noise_std must be 2 values >= 0, got {self.ft_noise_std!r}")


PERTURBATION_KEYS = tuple(f.name for f in dataclasses.fields(Perturbation))
_VECTOR_SIZES = {"ft_bias": 6, "ft_noise_std": 2}


def _check_keys(mapping: Mapping[str, Any], where: str) -> None:
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where}: expected a mapping of perturbation keys, got {type(mapping).__name__}")
    unknown = sorted(set(mapping) - set(PERTURBATION_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys are {list(PERTURBATION_KEYS)}")


def _normalise(key: str, value: Any) -> Any:
    if key in _VECTOR_SIZES:
        if value is None:
            return None
        array = np.broadcast_to(np.asarray(value, dtype=np.float64), (_VECTOR_SIZES[key],))
        return tuple(float(v) for v in array)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"perturbation {key} must be a number, got {value!r}")
    return float(value)


def make_perturbation(values: Mapping[str, Any] | None = None, base: Perturbation | None = None) -> Perturbation:
    """A :class:`Perturbation` from a mapping, on top of ``base`` (the nominal if None)."""
    values = values or {}
    _check_keys(values, "perturbation")
    fields = dataclasses.asdict(base or Perturbation())
    for key, value in values.items():
        fields[key] = _normalise(key, value)
    return Perturbation(**fields)


def validate_ranges(ranges: Mapping[str, Any] | None) -> dict[str, tuple[Any, Any]]:
    """Check ``randomize={key: [low, high]}`` once, at construction."""
    if not ranges:
        return {}
    _check_keys(ranges, "randomize")
    checked: dict[str, tuple[Any, Any]] = {}
    for key, bounds in ranges.items():
        if not isinstance(bounds, (list, tuple)) or len(bounds) != 2:
            raise ConfigError(f"randomize {key} must be [low, high], got {bounds!r}")
        low, high = (_normalise(key, b) for b in bounds)
        if low is None or high is None or np.any(np.asarray(low) > np.asarray(high)):
            raise ConfigError(f"randomize {key}: need low <= high, got {bounds!r}")
        checked[key] = (low, high)
    make_perturbation({k: v[0] for k, v in checked.items()})  # physical ranges
    make_perturbation({k: v[1] for k, v in checked.items()})
    return checked


def sample_perturbation(
    ranges: Mapping[str, tuple[Any, Any]], rng: np.random.Generator, base: Perturbation
) -> Perturbation:
    """Draw each randomised key uniformly from its range, on top of ``base``."""
    drawn = {}
    for key in PERTURBATION_KEYS:  # fixed order: reproducible under a seed
        if key not in ranges:
            continue
        low, high = ranges[key]
        value = rng.uniform(np.asarray(low), np.asarray(high))
        drawn[key] = value.tolist() if np.ndim(value) else float(value)
    return make_perturbation(drawn, base)
