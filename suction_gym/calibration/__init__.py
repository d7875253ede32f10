"""Calibration of the cup (paper Sec. 7.2): the data-set type, the simulated rig, the real rig's data.

:func:`calibration_for_task` is what an agent is handed: a task preset's data set,
cached on disk or freshly collected on the simulated rig.
"""

from suction_gym.calibration.cache import calibration_for_task, default_cache_dir
from suction_gym.calibration.dataset import CalibrationDataset, load_calibration

__all__ = ["CalibrationDataset", "calibration_for_task", "default_cache_dir", "load_calibration"]
