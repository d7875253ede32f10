"""Import the real cup's calibration file (the layout of ``real_cup_calibration.json``).

The file (from the paper's rig, public repository ``CaptainCabbage/suctioncup_cal``)
stores three arrays row-major as ``[dimension][sample]``: ``ref_cartesians``
(px, py, pz in mm and a scalar-first quaternion: the cup's rigid end in the contact
frame), ``ref_contact_wrenches`` (Fx, Fy, Fz in N and Tx, Ty, Tz in N·mm, in the
contact frame) and ``ref_wrenches`` (the same wrench at the rigid end, tool frame).
It carries no licence, so it is read from where it lies and never copied here.

Where it lies: ``$SUCTION_GYM_REAL_CUP_DATA`` if set (a set variable that names no file
is an error naming the path, never silently passed over); otherwise, in a source
checkout, ``../shared/data/real_cup_calibration.json`` beside the checkout. Nowhere else.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

#: Environment variable that points at the real calibration file.
REAL_DATA_ENV_VAR = "SUCTION_GYM_REAL_CUP_DATA"
#: The one other place looked at: beside a source checkout (the repository's parent folder).
REAL_DATA_BESIDE_CHECKOUT = Path("..") / "shared" / "data" / "real_cup_calibration.json"


class RealDataNotFoundError(FileNotFoundError):
    """The real calibration file is not where it is looked up; the message says where that is."""

_REQUIRED_KEYS = {"ref_cartesians": 7, "ref_contact_wrenches": 6}


def _checkout_root() -> Path | None:
    """The source checkout this package is imported from, or None for an installed package."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "pyproject.toml").is_file() and (root / "suction_gym").is_dir() else None


def default_real_data_path() -> Path | None:
    """Where the real calibration file lies, or None when it is not on this machine.

    ``$SUCTION_GYM_REAL_CUP_DATA`` when set: it must name a file, else
    :class:`RealDataNotFoundError` names the path. Otherwise, in a source checkout,
    ``../shared/data/real_cup_calibration.json`` beside the checkout if it is there.
    """
    value = os.environ.get(REAL_DATA_ENV_VAR)
    if value:
        path = Path(value).expanduser()
        if not path.is_file():
            raise RealDataNotFoundError(
                f"{REAL_DATA_ENV_VAR} is set to {value!r}, but {path.resolve()} is not a file; "
                f"point it at real_cup_calibration.json or unset it")
        return path
    root = _checkout_root()
    if root is not None and (root / REAL_DATA_BESIDE_CHECKOUT).is_file():
        return (root / REAL_DATA_BESIDE_CHECKOUT).resolve()
    return None


def real_data_missing_message() -> str:
    """What to say when the real calibration file is not on this machine: where it is looked up."""
    root = _checkout_root()
    beside = (f", nor at {(root / REAL_DATA_BESIDE_CHECKOUT).resolve()} (../shared/data beside the checkout)"
              if root is not None else "")
    return (f"the real cup calibration file (real_cup_calibration.json) is not on this machine: "
            f"{REAL_DATA_ENV_VAR} is not set{beside}; set {REAL_DATA_ENV_VAR} to the file (README, Data)")


def require_real_data_path() -> Path:
    """:func:`default_real_data_path`, or :class:`RealDataNotFoundError` saying where it was looked for."""
    path = default_real_data_path()
    if path is None:
        raise RealDataNotFoundError(real_data_missing_message())
    return path


def load_real_calibration(path: str | os.PathLike[str]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read the real data set and convert it to SI.

    Returns:
        X: (N, 6) displacements, translation in m and rotation vector in rad, of the
            cup's rigid end in the contact frame.
        W: (N, 6) contact-frame wrenches in N and N·m (Fz > 0 pushes into the object).

    Raises:
        ValueError: the file is not JSON, lacks a key, or its arrays have the wrong
            shape or non-finite values; the message names the problem.
    """
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"cannot read real calibration file {path}: {error}") from error
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a JSON object with keys {sorted(_REQUIRED_KEYS)}")
    arrays = {}
    for key, rows in _REQUIRED_KEYS.items():
        if key not in raw:
            raise ValueError(f"{path}: missing key {key!r}")
        try:
            array = np.asarray(raw[key], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: {key!r} is not a numeric array: {error}") from error
        if array.ndim != 2 or array.shape[0] != rows:
            raise ValueError(f"{path}: {key!r} must have shape ({rows}, N), got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{path}: {key!r} holds non-finite values")
        arrays[key] = array.T
    poses, wrenches = arrays["ref_cartesians"], arrays["ref_contact_wrenches"]
    if poses.shape[0] != wrenches.shape[0]:
        raise ValueError(
            f"{path}: {poses.shape[0]} poses but {wrenches.shape[0]} wrenches; the arrays must match"
        )
    quat_wxyz = poses[:, 3:]
    norms = np.linalg.norm(quat_wxyz, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise ValueError(f"{path}: ref_cartesians holds quaternions that are not unit length")
    rotvec = Rotation.from_quat(quat_wxyz[:, [1, 2, 3, 0]]).as_rotvec()
    X = np.hstack([poses[:, :3] * 1e-3, rotvec])
    W = np.hstack([wrenches[:, :3], wrenches[:, 3:] * 1e-3])
    return X, W
