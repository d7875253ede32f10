"""YAML configs loaded into frozen dataclasses that refuse unknown keys by name, and the shipped presets.

Presets (task presets, agent defaults, the loopback twin's rig) are package data, found
through :mod:`importlib.resources` as Gymnasium finds its assets, so that they are there
after a plain (non-editable) ``pip install``. A preset YAML holds only what differs from
its dataclass's defaults.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import yaml

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

T = TypeVar("T")


class ConfigError(ValueError):
    """A config has unknown or missing keys or values of the wrong type."""


def _convert(value: Any, annotation: Any, where: str) -> Any:
    origin = typing.get_origin(annotation)
    if dataclasses.is_dataclass(annotation):
        return from_dict(annotation, value, where)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, options[0], where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        args = typing.get_args(annotation)
        item_type = args[0] if args else Any
        return tuple(_convert(v, item_type, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is dict or annotation is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        return dict(value)
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: Mapping[str, Any] | None, where: str = "config") -> T:
    """Build the frozen dataclass ``cls`` from a mapping, refusing unknown keys by name."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys are {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, field in fields.items():
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f"{where}.{name}")
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key {name!r}")
    return cls(**kwargs)


def preset_folder(package: str, folder: str) -> Traversable:
    """The folder of presets ``folder`` (``"presets/tasks"``) shipped inside ``package``."""
    return files(package).joinpath(folder)


def preset_names(package: str, folder: str) -> list[str]:
    """Names (file stems) of the YAML presets in ``package``'s ``folder``."""
    root = preset_folder(package, folder)
    if not root.is_dir():
        return []
    return sorted(entry.name[: -len(".yaml")] for entry in root.iterdir() if entry.name.endswith(".yaml"))


def find_preset(package: str, folder: str, name: str, kind: str) -> Traversable:
    """The preset file ``name`` in ``package``'s ``folder``; an error listing the presets if there is none."""
    entry = preset_folder(package, folder).joinpath(f"{name}.yaml")
    if not entry.is_file():
        raise ConfigError(f"unknown {kind} {name!r}; available presets: {preset_names(package, folder)}")
    return entry


def is_yaml_path(source: str | Path) -> bool:
    """Whether ``source`` names a YAML file (by its suffix) rather than a preset."""
    return Path(source).suffix in (".yaml", ".yml")


def load_yaml(path: str | Path | Traversable) -> dict[str, Any]:
    """Read a YAML mapping (a file path or a packaged preset), with an error naming the file when it is not one."""
    if isinstance(path, str):
        path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ConfigError(f"cannot read config {path}: {error}") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a YAML mapping at the top level")
    return data


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: mappings merge key by key, everything else is replaced."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def load_preset_config(cls: type[T], source: str | Path | T | Mapping[str, Any] | None,
                       overrides: Mapping[str, Any], *, preset: Callable[[str], Traversable], default: str,
                       label: str) -> T:
    """The dataclass ``cls`` from a YAML path, a preset name, a mapping, a built ``cls`` or the ``default`` preset.

    ``overrides`` merge into what the source holds (nested, key by key); a YAML holds what
    differs from ``cls``'s defaults. ``preset`` finds a shipped preset by name; ``label``
    names a mapping source in errors (``"qp agent config"``).
    """
    if isinstance(source, cls) and not overrides:
        return source
    if isinstance(source, cls):
        raise ConfigError(f"overrides need a YAML path or mapping, not a built {cls.__name__}")
    if isinstance(source, Mapping):
        data, where = dict(source), label
    else:
        path = Path(source) if source is not None and is_yaml_path(source) else preset(
            default if source is None else str(source))
        data, where = load_yaml(path), str(path)
    return from_dict(cls, merge(data, overrides), where=where)
