"""A task preset's calibration data set, from the disk cache or freshly collected on the simulated rig.

Agents are handed their calibration data (paper Sec. 7.2) rather than running the
simulator themselves: :func:`calibration_for_task` returns the data set the simulated
rig (:class:`~suction_gym.calibration.rig.CalibrationRig`) gives for a task preset and
caches it on disk, keyed on everything the data depend on: the rig's fingerprint (its
model, the cup law, the cup, seal and sensor settings, the rig's own settings), the
sample count and the seed. A changed cup law or rig collects afresh. The cache lives
in ``$SUCTION_GYM_CACHE`` (default ``~/.cache/suction_gym``), under ``calibration/``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from suction_gym.calibration.dataset import CalibrationDataset
from suction_gym.tasks import TaskConfig, load_task_config

#: Environment variable that moves the cache.
CACHE_ENV_VAR = "SUCTION_GYM_CACHE"


def default_cache_dir() -> Path:
    """``$SUCTION_GYM_CACHE`` or ``~/.cache/suction_gym``."""
    root = os.environ.get(CACHE_ENV_VAR)
    return Path(root) if root else Path.home() / ".cache" / "suction_gym"


def calibration_cache_path(task_config: str | TaskConfig, n_samples: int = 2000, seed: int = 0,
                           rig: Mapping[str, Any] | None = None, cache_dir: str | Path | None = None) -> Path:
    """Where :func:`calibration_for_task` keeps this preset's data set (the file may not exist yet)."""
    return _cache_path(_rig(task_config, n_samples, seed, rig), n_samples, seed, cache_dir)


def calibration_for_task(task_config: str | TaskConfig, n_samples: int = 2000, seed: int = 0,
                         rig: Mapping[str, Any] | None = None, cache_dir: str | Path | None = None,
                         progress: bool = True) -> CalibrationDataset:
    """The simulated rig's calibration data set for a task preset: cached, or collected now and cached.

    Args:
        task_config: a preset name (``"light"``, ``"heavy"``), a task YAML or a
            :class:`~suction_gym.tasks.TaskConfig`: its cup, seal and sensor are calibrated.
        n_samples, seed: the rig run's accepted samples and seed.
        rig: overrides of :class:`~suction_gym.calibration.rig.RigConfig`'s fields
            (e.g. ``{"max_bend_deg": 60.0}``).
        cache_dir: the cache folder; None: :func:`default_cache_dir`.
        progress: show the rig's progress bar when collecting.

    Raises:
        ConfigError: for an unknown preset or rig setting, naming it.
    """
    calibration_rig = _rig(task_config, n_samples, seed, rig)
    path = _cache_path(calibration_rig, n_samples, seed, cache_dir)
    if path.is_file():
        return CalibrationDataset.load(path)
    dataset = calibration_rig.collect(progress=progress)
    dataset.save(path)
    return dataset


def _rig(task_config: str | TaskConfig, n_samples: int, seed: int, rig: Mapping[str, Any] | None) -> Any:
    from suction_gym.calibration.rig import CalibrationRig, RigConfig
    from suction_gym.config import ConfigError, from_dict

    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 1:
        raise ConfigError(f"calibration n_samples must be a positive integer, got {n_samples!r}")
    overrides = dict(rig or {})
    for key in ("n_samples", "seed"):
        if key in overrides:
            raise ConfigError(f"calibration rig: give {key} as its own argument, not among the rig's settings")
    config = load_task_config(task_config)
    rig_config = from_dict(RigConfig, {**overrides, "n_samples": n_samples, "seed": seed},
                           where="calibration rig")
    return CalibrationRig(config, config=rig_config)


def _cache_path(calibration_rig: Any, n_samples: int, seed: int, cache_dir: str | Path | None) -> Path:
    folder = Path(cache_dir) if cache_dir else default_cache_dir()
    name = calibration_rig.task_config.name
    return folder / "calibration" / f"rig_{name}_{calibration_rig.fingerprint()}_n{n_samples}_s{seed}.npz"


__all__ = ["CACHE_ENV_VAR", "calibration_cache_path", "calibration_for_task", "default_cache_dir"]
