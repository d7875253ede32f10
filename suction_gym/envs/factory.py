"""``gym.make`` entry points that name an unknown keyword and list the valid ones.

Python's own ``TypeError: __init__() got an unexpected keyword argument`` names the
argument but not what the environment accepts; these factories check the keywords
against the class's signature first and raise a :class:`~suction_gym.config.ConfigError`
listing every valid one.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from suction_gym.config import ConfigError


class UnknownArgumentError(ConfigError, TypeError):
    """An unknown ``gym.make`` keyword: a :class:`ConfigError`, and a ``TypeError`` as Python's own would be."""


def _build(target: str, kwargs: dict[str, Any]) -> Any:
    module_name, class_name = target.split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    parameters = inspect.signature(cls.__init__).parameters
    valid = sorted(name for name in parameters if name != "self")
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise UnknownArgumentError(f"{class_name}: unknown argument(s) {unknown}; valid arguments are {valid}")
    return cls(**kwargs)


def make_block_tilt(**kwargs: Any) -> Any:
    """``suction_gym/BlockTilt-v0``: :class:`~suction_gym.envs.block_tilt_v0.BlockTiltEnv`."""
    return _build("suction_gym.envs.block_tilt_v0:BlockTiltEnv", kwargs)


def make_block_tilt_real(**kwargs: Any) -> Any:
    """``suction_gym/BlockTiltReal-v0``: :class:`~suction_gym.hardware.real.env.BlockTiltRealEnv`."""
    return _build("suction_gym.hardware.real.env:BlockTiltRealEnv", kwargs)
