"""Per-episode perturbations: the paper's calibration errors (Sec. 7.4) and more.

A :class:`Perturbation` holds the true values that differ from the nominal task. The
environment takes one fixed set (``perturbation={...}``), one per reset
(``reset(options={"perturbation": {...}})``) and ranges to draw from per episode
(``randomize={key: [low, high]}``); unknown keys are refused by name, values outside a
key's physical range with the range.

Each key is declared once, as a field of :class:`Perturbation` made by :func:`_key`:
its default, unit, physical range, documentation and how it acts on the simulated
scene (:class:`~suction_gym.sim.scene.Scene`) and on the F/T sensor
(:class:`~suction_gym.sim.sensor.ForceTorqueSensor`). The scene, the sensor and the
hardware twin all read this one declaration (:data:`PERTURBATION_SPECS`); adding a key
is adding one field here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from suction_gym.config import ConfigError


@dataclass(frozen=True)
class PerturbationSpec:
    """One perturbation key: what it means and how it acts.

    Attributes:
        name: the key.
        doc: what the true value is.
        unit: SI unit of the value (or of each component).
        low / high: physical range, inclusive, of the value (or of each component).
        size: 0 for a scalar, else the vector's length.
        nullable: None is allowed and keeps the preset's value.
        scene: ``scene(scene, value)`` writes the value into the simulated scene, from
            the nominal model (the scene calls it at every reset).
        sensor: ``sensor(ft_sensor, value)`` sets the F/T sensor's reading model.
    """

    name: str
    doc: str
    unit: str
    low: float
    high: float
    size: int = 0
    nullable: bool = False
    scene: Callable[[Any, Any], None] | None = None
    sensor: Callable[[Any, Any], None] | None = None

    def check(self, value: Any) -> None:
        """Raise a :class:`ConfigError` naming the key and its range if ``value`` is outside it."""
        if value is None:
            if not self.nullable:
                raise ConfigError(f"perturbation {self.name} must not be None")
            return
        array = np.asarray(value, dtype=np.float64)
        shape = (self.size,) if self.size else ()
        if array.shape != shape:
            raise ConfigError(f"perturbation {self.name} must be {self.size or 'a'} value(s), got {value!r}")
        if not np.all(np.isfinite(array)):
            raise ConfigError(f"perturbation {self.name} must be finite, got {value!r}")
        if np.any(array < self.low) or np.any(array > self.high):
            raise ConfigError(
                f"perturbation {self.name}={value!r} is out of its physical range "
                f"[{self.low:g}, {self.high:g}] {self.unit}".rstrip()
            )


def _key(default: Any, doc: str, unit: str, low: float, high: float, *, size: int = 0, nullable: bool = False,
         scene: Callable[[Any, Any], None] | None = None, sensor: Callable[[Any, Any], None] | None = None) -> Any:
    """A :class:`Perturbation` field carrying its :class:`PerturbationSpec` (the name is filled in below)."""
    spec = PerturbationSpec("", doc, unit, low, high, size, nullable, scene, sensor)
    return dataclasses.field(default=default, metadata={"spec": spec})


@dataclass(frozen=True)
class Perturbation:
    """True values that the agent does not know; see :data:`PERTURBATION_SPECS` for each key."""

    table_z_offset: float = _key(
        0.0, "true minus nominal table height (the paper: +-1, +-2 mm)", "m", -0.01, 0.01,
        scene=lambda scene, v: scene.set_table_offset(v))
    pad_thickness: float = _key(
        0.0, "a compliant foam pad glued on the block's top (the paper: 8 mm)", "m", 0.0, 0.02,
        scene=lambda scene, v: scene.set_pad(v))
    mass_scale: float = _key(
        1.0, "true block mass (and inertia) over nominal", "", 0.05, 20.0,
        scene=lambda scene, v: scene.scale_block_mass(v))
    friction: float | None = _key(
        None, "true block-table friction coefficient; None keeps the nominal", "", 1e-9, 3.0, nullable=True,
        scene=lambda scene, v: scene.set_friction(v))
    cup_stiffness_scale: float = _key(
        1.0, "true effector stiffness over nominal (the cup's fitted law, the finger's tip springs)", "", 0.1, 10.0,
        scene=lambda scene, v: scene.effector.scale_stiffness(v))
    ft_bias: tuple[float, ...] = _key(
        (0.0,) * 6, "F/T bias (Fx, Fy, Fz, Tx, Ty, Tz) added to every reading", "N, N m", -100.0, 100.0, size=6,
        sensor=lambda sensor, v: sensor.set_bias(v))
    ft_noise_std: tuple[float, ...] | None = _key(
        None, "F/T noise std (force, torque); None keeps the preset's", "N, N m", 0.0, 10.0, size=2, nullable=True,
        sensor=lambda sensor, v: sensor.set_noise_std(v))

    def __post_init__(self) -> None:
        for spec in PERTURBATION_SPECS.values():
            spec.check(getattr(self, spec.name))


def _specs() -> dict[str, PerturbationSpec]:
    specs = {}
    for f in dataclasses.fields(Perturbation):
        specs[f.name] = dataclasses.replace(f.metadata["spec"], name=f.name)
    return specs


#: Every key's declaration, in the field order (which fixes the order of random draws).
PERTURBATION_SPECS: dict[str, PerturbationSpec] = _specs()
PERTURBATION_KEYS = tuple(PERTURBATION_SPECS)


def describe_perturbations() -> str:
    """A markdown table of the keys, their units, ranges and meaning (for docs and ``--help``)."""
    rows = ["| key | unit | range | default | meaning |", "|---|---|---|---|---|"]
    defaults = Perturbation()
    for spec in PERTURBATION_SPECS.values():
        rows.append(f"| `{spec.name}` | {spec.unit} | [{spec.low:g}, {spec.high:g}] | "
                    f"{getattr(defaults, spec.name)!r} | {spec.doc} |")
    return "\n".join(rows)


def _check_keys(mapping: Mapping[str, Any], where: str) -> None:
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where}: expected a mapping of perturbation keys, got {type(mapping).__name__}")
    unknown = sorted(set(mapping) - set(PERTURBATION_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys are {list(PERTURBATION_KEYS)}")


def _normalise(key: str, value: Any) -> Any:
    spec = PERTURBATION_SPECS[key]
    if value is None:
        return None
    if spec.size:
        try:
            array = np.broadcast_to(np.asarray(value, dtype=np.float64), (spec.size,))
        except (ValueError, TypeError) as error:
            raise ConfigError(f"perturbation {key} must be {spec.size} values (or one), got {value!r}") from error
        return tuple(float(v) for v in array)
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
