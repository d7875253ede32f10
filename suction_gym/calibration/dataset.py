"""Calibration data sets of cup displacements and contact wrenches, and their file format.

A :class:`CalibrationDataset` holds N pairs ``(X, W)`` in SI, as the rest of the project
uses them (SI units, frames as in ``docs/architecture.md``):

* ``X`` (N, 6): pose of the cup's rigid end in the contact frame, translation in m then
  rotation vector in rad;
* ``W`` (N, 6): wrench on the cup in the contact frame about the lip centre, force in N
  then torque in N·m (``Fz > 0`` pushes into the object);
* ``metadata``: a free-form JSON object (seed, sampling ranges, noise, rig parameters,
  sample and discard counts, provenance). It is normalised through JSON on
  construction, so what is held in memory is exactly what a file gives back.

File format (version 1): a NumPy ``.npz`` archive (a zip of ``.npy`` members, no
pickles) with exactly these members:

============ =============== ==================================================
member       dtype, shape    meaning
============ =============== ==================================================
``format``   str, ()         the tag ``"suction_gym.calibration_dataset"``
``version``  int64, ()       the format version, ``1``
``X``        float64, (N, 6) displacements, m and rad
``W``        float64, (N, 6) contact wrenches, N and N·m
``metadata`` str, ()         the metadata as a JSON object (UTF-8 text)
============ =============== ==================================================

:meth:`CalibrationDataset.save` writes atomically (a temporary file in the target's
directory, flushed and fsynced, then ``os.replace``), so a crash never leaves a
half-written data set under the final name. :meth:`CalibrationDataset.load` checks the
tag, version, member set, dtypes, shapes, finiteness and the metadata JSON; every
defect raises :class:`CalibrationDataError` naming the file and the problem.

:func:`synthetic_dataset` draws a data set from a known nonlinear cup law, to exercise
the model and validation code before simulated rig data exist.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.calibration.real_data import load_real_calibration

#: Value of the ``format`` member that identifies a calibration data set file.
FORMAT_TAG = "suction_gym.calibration_dataset"
#: Version of the file layout written by :meth:`CalibrationDataset.save`.
FORMAT_VERSION = 1

_MEMBERS = ("format", "version", "X", "W", "metadata")


class CalibrationDataError(ValueError):
    """A calibration data set (file or arrays) is malformed; the message says where and why."""


def _check_arrays(X: Any, W: Any, where: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate X and W as (N, 6) finite float arrays of equal N and return float64 copies."""
    checked = []
    for name, value in (("X", X), ("W", W)):
        try:
            array = np.array(value, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise CalibrationDataError(f"{where}: {name} is not a numeric array: {error}") from error
        if array.ndim != 2 or array.shape[1] != 6:
            raise CalibrationDataError(f"{where}: {name} must have shape (N, 6), got {array.shape}")
        if array.shape[0] == 0:
            raise CalibrationDataError(f"{where}: {name} holds no samples")
        if not np.all(np.isfinite(array)):
            bad = int(np.count_nonzero(~np.isfinite(array).all(axis=1)))
            raise CalibrationDataError(f"{where}: {name} holds non-finite values in {bad} rows")
        checked.append(array)
    if checked[0].shape[0] != checked[1].shape[0]:
        raise CalibrationDataError(
            f"{where}: X has {checked[0].shape[0]} rows but W has {checked[1].shape[0]}; they must match"
        )
    return checked[0], checked[1]


def _normalise_metadata(metadata: Any, where: str) -> dict[str, Any]:
    """Round-trip metadata through strict JSON so memory and file agree (tuples become lists)."""
    if not isinstance(metadata, dict):
        raise CalibrationDataError(f"{where}: metadata must be a dict, got {type(metadata).__name__}")
    try:
        return json.loads(json.dumps(metadata, allow_nan=False))
    except (TypeError, ValueError) as error:
        raise CalibrationDataError(f"{where}: metadata is not JSON-serialisable: {error}") from error


@dataclass(eq=False)
class CalibrationDataset:
    """Displacement–wrench pairs of a suction cup, in SI, with free-form metadata.

    Args:
        X: (N, 6) displacements of the cup's rigid end in the contact frame (m, rad).
        W: (N, 6) contact-frame wrenches (N, N·m).
        metadata: JSON-able dict describing how the data were made.
    """

    X: NDArray[np.float64]
    W: NDArray[np.float64]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.X, self.W = _check_arrays(self.X, self.W, "CalibrationDataset")
        self.metadata = _normalise_metadata(self.metadata, "CalibrationDataset")

    def __len__(self) -> int:
        return int(self.X.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CalibrationDataset):
            return NotImplemented
        return (
            np.array_equal(self.X, other.X)
            and np.array_equal(self.W, other.W)
            and self.metadata == other.metadata
        )

    # ------------------------------------------------------------------ file I/O
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the data set to ``path`` (conventionally ``*.npz``) atomically; returns the path."""
        path = Path(path)
        directory = path.parent if str(path.parent) else Path(".")
        directory.mkdir(parents=True, exist_ok=True)
        members = {
            "format": np.array(FORMAT_TAG),
            "version": np.array(FORMAT_VERSION, dtype=np.int64),
            "X": self.X,
            "W": self.W,
            "metadata": np.array(json.dumps(self.metadata, allow_nan=False, sort_keys=True)),
        }
        handle, temp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(handle, "wb") as stream:
                np.savez(stream, **members)
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(temp_name, path)
        except BaseException:
            Path(temp_name).unlink(missing_ok=True)
            raise
        try:  # make the rename durable; not every platform can open a directory
            dir_fd = os.open(directory, os.O_RDONLY)
        except OSError:
            return path
        try:
            os.fsync(dir_fd)
        except OSError:
            pass
        finally:
            os.close(dir_fd)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> CalibrationDataset:
        """Read and validate a file written by :meth:`save`.

        Raises:
            CalibrationDataError: the file is missing, not an ``.npz`` archive, truncated,
                has the wrong tag, version or members, or holds bad arrays or metadata.
        """
        path = Path(path)
        if not path.is_file():
            raise CalibrationDataError(f"{path}: no such calibration data file")
        try:
            archive = np.load(path, allow_pickle=False)
        except (zipfile.BadZipFile, EOFError) as error:
            raise CalibrationDataError(f"{path}: truncated or corrupt npz archive: {error}") from error
        except (OSError, ValueError) as error:
            raise CalibrationDataError(f"{path}: not an npz archive: {error}") from error
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise CalibrationDataError(f"{path}: not an npz archive (a bare .npy array)")
        with archive:
            names = set(archive.files)
            missing = [name for name in _MEMBERS if name not in names]
            extra = sorted(names - set(_MEMBERS))
            if missing:
                raise CalibrationDataError(f"{path}: missing members {missing} (found {sorted(names)})")
            if extra:
                raise CalibrationDataError(f"{path}: unexpected members {extra}")
            members = {}
            for name in _MEMBERS:
                try:
                    members[name] = archive[name]
                except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as error:
                    raise CalibrationDataError(f"{path}: member {name!r} is unreadable: {error}") from error
        tag = members["format"]
        if tag.shape != () or tag.dtype.kind != "U" or str(tag) != FORMAT_TAG:
            raise CalibrationDataError(f"{path}: format tag is {tag!r}, expected {FORMAT_TAG!r}")
        version = members["version"]
        if version.shape != () or version.dtype.kind not in "iu":
            raise CalibrationDataError(f"{path}: version must be an integer scalar, got {version!r}")
        if int(version) != FORMAT_VERSION:
            raise CalibrationDataError(
                f"{path}: unsupported format version {int(version)}, this code reads {FORMAT_VERSION}"
            )
        for name in ("X", "W"):
            if members[name].dtype.kind != "f":
                raise CalibrationDataError(f"{path}: {name} has dtype {members[name].dtype}, expected float")
        X, W = _check_arrays(members["X"], members["W"], str(path))
        text = members["metadata"]
        if text.shape != () or text.dtype.kind != "U":
            raise CalibrationDataError(
                f"{path}: metadata must be a JSON string, got {text.dtype} of shape {text.shape}"
            )
        try:
            metadata = json.loads(str(text))
        except json.JSONDecodeError as error:
            raise CalibrationDataError(f"{path}: metadata is not valid JSON: {error}") from error
        if not isinstance(metadata, dict):
            kind = type(metadata).__name__
            raise CalibrationDataError(f"{path}: metadata must be a JSON object, got {kind}")
        return cls(X, W, metadata)

    @classmethod
    def from_real_file(cls, path: str | os.PathLike[str]) -> CalibrationDataset:
        """Import the real rig's JSON file (``real_cup_calibration.json`` layout) in SI."""
        try:
            X, W = load_real_calibration(path)
        except ValueError as error:
            raise CalibrationDataError(str(error)) from error
        metadata = {
            "source": "real",
            "file": str(Path(path).resolve()),
            "n_samples": int(X.shape[0]),
            "rig": "ABB IRB 120, ATI mini-40, Buna-N multi-bellows cup (paper Sec. 7)",
        }
        return cls(X, W, metadata)

    # ------------------------------------------------------------------ subsets
    def subset(self, indices: ArrayLike, note: dict[str, Any] | None = None) -> CalibrationDataset:
        """The samples at ``indices`` with the metadata, plus ``note`` under the key ``"subset"``."""
        index = np.asarray(indices, dtype=np.intp)
        metadata = dict(self.metadata)
        if note is not None:
            metadata["subset"] = note
        return CalibrationDataset(self.X[index], self.W[index], metadata)

    def split(self, fraction: float = 0.2, seed: int = 0) -> tuple[CalibrationDataset, CalibrationDataset]:
        """Random ``(train, holdout)`` split with ``round(fraction * N)`` hold-out samples.

        Used to measure model accuracy on samples the model never saw.
        """
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction must lie in (0, 1), got {fraction}")
        n = len(self)
        n_hold = int(round(fraction * n))
        if n_hold < 1 or n_hold > n - 1:
            raise ValueError(f"fraction {fraction} of {n} samples leaves an empty part")
        order = np.random.default_rng(seed).permutation(n)
        hold, train = np.sort(order[:n_hold]), np.sort(order[n_hold:])
        base = {"fraction": fraction, "seed": seed, "parent_n": n}
        return (
            self.subset(train, {**base, "part": "train"}),
            self.subset(hold, {**base, "part": "holdout"}),
        )


def load_calibration(path: str | os.PathLike[str]) -> CalibrationDataset:
    """A calibration data set from a file in either layout this project reads.

    This project's ``.npz`` (:meth:`CalibrationDataset.save`, from the simulated or the
    real rig) or the JSON layout of the paper's rig (``real_cup_calibration.json``,
    :meth:`CalibrationDataset.from_real_file`). The layout is told by the file's first
    bytes (a zip archive or a JSON object), not by its name.

    Raises:
        CalibrationDataError: the file is missing or in neither layout; the message names it.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationDataError(f"{path}: no such calibration data file")
    try:
        with path.open("rb") as stream:
            head = stream.read(64)
    except OSError as error:
        raise CalibrationDataError(f"{path}: cannot read: {error}") from error
    if head.startswith(b"PK"):
        return CalibrationDataset.load(path)
    if head.lstrip().startswith(b"{"):
        return CalibrationDataset.from_real_file(path)
    raise CalibrationDataError(
        f"{path}: neither a calibration data set (.npz written by scripts/calibrate.py) "
        "nor the real rig's JSON layout (real_cup_calibration.json)")


# ---------------------------------------------------------------------- synthetic law
def synthetic_wrench(X: ArrayLike, neutral_length: float = 0.0089) -> NDArray[np.float64]:
    """Noise-free wrench of a known nonlinear cup law, shaped like the real data set.

    Normal force: linear spring about the neutral length plus an exponential bottom-out
    (≈ −9 N at pz = −22 mm, +10 N at −7 mm); lateral stiffness ≈ 0.9 N/mm softening with
    extension; bending stiffness ≈ 0.05 N·m/rad stiffening cubically; torsion stiff; the
    lateral force acts at the rigid end, so its moment about the lip couples translation
    into torque (an asymmetric, position-dependent stiffness, as on the real cup).
    """
    x = np.atleast_2d(np.asarray(X, dtype=np.float64))
    p, r = x[:, :3], x[:, 3:]
    dz = p[:, 2] + neutral_length  # > 0: compressed beyond neutral
    fz = 700.0 * dz + 0.6 * np.expm1(dz / 0.0007) * (dz > 0)
    k_lat = 900.0 * (1.0 + 40.0 * np.minimum(dz, 0.0))  # softer when stretched
    f_lat = k_lat[:, None] * p[:, :2]
    bend = r[:, :2]
    tau_bend = 0.05 * bend * (1.0 + 2.0 * (bend**2).sum(axis=1, keepdims=True))
    tau_z = 1.0 * r[:, 2]
    force = np.column_stack([f_lat, fz])
    lever = np.cross(p, force)  # moment about the lip of the force applied at the rigid end
    torque = np.column_stack([tau_bend, tau_z]) + lever
    wrench = np.hstack([force, torque])
    return wrench[0] if np.ndim(X) == 1 else wrench


def synthetic_dataset(
    n: int = 2000,
    seed: int = 0,
    force_noise: float = 0.04,
    torque_noise: float = 0.0015,
    translation_only_fraction: float = 0.4,
    max_bend: float = 0.5,
) -> CalibrationDataset:
    """Draw ``n`` samples of :func:`synthetic_wrench` with the real rig's sampling pattern.

    pz on a 0.5 mm grid from −21.5 to −7 mm, px and py uniform in ±3 mm, a share of
    pure translations, otherwise a bend up to ``max_bend`` rad about a random horizontal
    axis and a small twist; Gaussian sensor noise (N and N·m).
    """
    rng = np.random.default_rng(seed)
    pz = rng.integers(-43, -14, size=n, endpoint=True) * 0.0005
    pxy = rng.uniform(-0.003, 0.003, size=(n, 2))
    bend_angle = rng.uniform(0.0, max_bend, size=n)
    direction = rng.uniform(0.0, 2.0 * np.pi, size=n)
    rot = np.column_stack(
        [bend_angle * np.cos(direction), bend_angle * np.sin(direction), rng.uniform(-0.02, 0.02, size=n)]
    )
    rot[rng.random(n) < translation_only_fraction] = 0.0
    X = np.column_stack([pxy, pz, rot])
    noise = np.concatenate([np.full(3, force_noise), np.full(3, torque_noise)])
    W = synthetic_wrench(X) + rng.normal(size=(n, 6)) * noise
    metadata = {
        "source": "synthetic",
        "law": "suction_gym.calibration.dataset.synthetic_wrench",
        "seed": seed,
        "n_samples": n,
        "n_discarded": 0,
        "ranges": {"pxy_m": [-0.003, 0.003], "pz_m": [-0.0215, -0.007], "pz_grid_m": 0.0005,
                   "max_bend_rad": max_bend, "twist_rad": [-0.02, 0.02]},
        "translation_only_fraction": translation_only_fraction,
        "noise_std": {"force_N": force_noise, "torque_Nm": torque_noise},
    }
    return CalibrationDataset(X, W, metadata)
