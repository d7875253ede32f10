"""CalibrationDataset: file round trip, atomic write, and rejection of every kind of bad file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from suction_gym.calibration import dataset as dataset_module
from suction_gym.calibration.dataset import (
    FORMAT_TAG,
    FORMAT_VERSION,
    CalibrationDataError,
    CalibrationDataset,
    synthetic_dataset,
)
from suction_gym.calibration.real_data import default_real_data_path


@pytest.fixture
def small() -> CalibrationDataset:
    rng = np.random.default_rng(0)
    metadata = {"seed": 0, "ranges": {"pz_m": (-0.02, -0.007)}, "noise": 0.04, "n_discarded": 3}
    return CalibrationDataset(rng.normal(size=(40, 6)) * 1e-3, rng.normal(size=(40, 6)), metadata)


def _members(ds: CalibrationDataset) -> dict[str, np.ndarray]:
    return {
        "format": np.array(FORMAT_TAG),
        "version": np.array(FORMAT_VERSION, dtype=np.int64),
        "X": ds.X,
        "W": ds.W,
        "metadata": np.array(json.dumps(ds.metadata)),
    }


def _write(path: Path, **members: np.ndarray) -> Path:
    with open(path, "wb") as stream:
        np.savez(stream, **members)
    return path


def _expect_error(path: Path, *fragments: str) -> None:
    with pytest.raises(CalibrationDataError) as info:
        CalibrationDataset.load(path)
    message = str(info.value)
    assert str(path) in message, message
    for fragment in fragments:
        assert fragment in message, message


def test_round_trip_is_exact(tmp_path: Path, small: CalibrationDataset) -> None:
    path = small.save(tmp_path / "cal.npz")
    loaded = CalibrationDataset.load(path)
    assert loaded == small
    assert loaded.X.tobytes() == small.X.tobytes() and loaded.W.tobytes() == small.W.tobytes()
    assert loaded.metadata["ranges"]["pz_m"] == [-0.02, -0.007]  # tuples normalised to lists
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.npz"]  # no temporary file left


def test_save_replaces_atomically_and_cleans_up_on_failure(tmp_path: Path, small: CalibrationDataset,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    path = small.save(tmp_path / "cal.npz")
    before = path.read_bytes()

    def broken_savez(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(dataset_module.np, "savez", broken_savez)
    other = CalibrationDataset(small.X[:5], small.W[:5], {"other": True})
    with pytest.raises(OSError, match="disk full"):
        other.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.npz"]


def test_truncated_file(tmp_path: Path, small: CalibrationDataset) -> None:
    data = small.save(tmp_path / "cal.npz").read_bytes()
    for cut in (len(data) // 2, len(data) - 10):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(data[:cut])
        _expect_error(path, "truncated or corrupt")


def test_corrupt_member_bytes(tmp_path: Path, small: CalibrationDataset) -> None:
    data = bytearray(small.save(tmp_path / "cal.npz").read_bytes())
    start = data.index(small.X.tobytes()[:16])  # inside the stored X member
    data[start:start + 16] = bytes(16)
    path = tmp_path / "flipped.npz"
    path.write_bytes(bytes(data))
    _expect_error(path, "'X'", "unreadable")


def test_not_a_zip_and_empty_and_missing(tmp_path: Path) -> None:
    text = tmp_path / "notes.npz"
    text.write_text("this is not an archive")
    _expect_error(text, "not an npz archive")
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    _expect_error(empty)
    _expect_error(tmp_path / "absent.npz", "no such")
    bare = tmp_path / "bare.npy"
    np.save(bare, np.zeros((3, 6)))
    _expect_error(bare, "bare .npy")


def test_wrong_members(tmp_path: Path, small: CalibrationDataset) -> None:
    members = _members(small)
    missing = dict(members)
    del missing["W"]
    _expect_error(_write(tmp_path / "missing.npz", **missing), "missing members", "'W'")
    _expect_error(_write(tmp_path / "extra.npz", **members, junk=np.zeros(2)), "unexpected members", "junk")
    renamed = {("x" if key == "X" else key): value for key, value in members.items()}
    _expect_error(_write(tmp_path / "renamed.npz", **renamed), "missing members")


def test_wrong_tag_and_version(tmp_path: Path, small: CalibrationDataset) -> None:
    members = _members(small)
    _expect_error(_write(tmp_path / "tag.npz", **{**members, "format": np.array("something_else")}),
                  "format tag")
    _expect_error(_write(tmp_path / "ver.npz", **{**members, "version": np.array(2)}),
                  "unsupported format version 2")
    _expect_error(_write(tmp_path / "verf.npz", **{**members, "version": np.array(1.5)}), "version")


def test_wrong_shapes_and_values(tmp_path: Path, small: CalibrationDataset) -> None:
    members = _members(small)
    _expect_error(_write(tmp_path / "cols.npz", **{**members, "X": small.X[:, :5]}), "X must have shape (N, 6)")
    _expect_error(_write(tmp_path / "rows.npz", **{**members, "W": small.W[:-1]}), "40 rows", "39")
    _expect_error(_write(tmp_path / "flat.npz", **{**members, "X": small.X.ravel()}), "shape")
    nan = small.W.copy()
    nan[3, 2] = np.nan
    _expect_error(_write(tmp_path / "nan.npz", **{**members, "W": nan}), "non-finite")
    inf = small.X.copy()
    inf[0, 0] = np.inf
    _expect_error(_write(tmp_path / "inf.npz", **{**members, "X": inf}), "non-finite")
    _expect_error(_write(tmp_path / "int.npz", **{**members, "X": np.zeros((40, 6), dtype=np.int64)}), "dtype")
    _expect_error(_write(tmp_path / "obj.npz", **{**members, "X": np.array([None] * 6, dtype=object)}),
                  "'X'", "unreadable")


def test_bad_metadata(tmp_path: Path, small: CalibrationDataset) -> None:
    members = _members(small)
    _expect_error(_write(tmp_path / "json.npz", **{**members, "metadata": np.array("{not json")}),
                  "not valid JSON")
    _expect_error(_write(tmp_path / "list.npz", **{**members, "metadata": np.array("[1, 2]")}),
                  "JSON object")
    _expect_error(_write(tmp_path / "num.npz", **{**members, "metadata": np.array(3.0)}), "JSON string")


def test_construction_validates(small: CalibrationDataset) -> None:
    with pytest.raises(CalibrationDataError, match="non-finite"):
        CalibrationDataset(np.full((3, 6), np.nan), np.zeros((3, 6)))
    with pytest.raises(CalibrationDataError, match="must match"):
        CalibrationDataset(np.zeros((3, 6)), np.zeros((4, 6)))
    with pytest.raises(CalibrationDataError, match="JSON"):
        CalibrationDataset(small.X, small.W, {"bad": object()})
    with pytest.raises(CalibrationDataError, match="JSON"):
        CalibrationDataset(small.X, small.W, {"nan": float("nan")})
    assert isinstance(CalibrationDataError("x"), ValueError)


def test_split(small: CalibrationDataset) -> None:
    train, hold = small.split(0.25, seed=3)
    assert len(train) == 30 and len(hold) == 10
    rows = {tuple(row) for row in np.vstack([train.X, hold.X])}
    assert rows == {tuple(row) for row in small.X}
    again_train, _ = small.split(0.25, seed=3)
    assert again_train == train
    assert hold.metadata["subset"] == {"fraction": 0.25, "seed": 3, "parent_n": 40, "part": "holdout"}
    with pytest.raises(ValueError):
        small.split(1.0)


def test_synthetic_dataset_is_deterministic_and_shaped() -> None:
    a, b = synthetic_dataset(300, seed=4), synthetic_dataset(300, seed=4)
    assert a == b and a.X.shape == (300, 6)
    pure = np.linalg.norm(a.X[:, 3:], axis=1) == 0
    assert 0.25 < pure.mean() < 0.55
    assert np.all(np.abs(np.round(a.X[:, 2] / 0.0005) * 0.0005 - a.X[:, 2]) < 1e-12)  # 0.5 mm grid


def test_from_real_file() -> None:
    path = default_real_data_path()
    if path is None:
        pytest.skip("real calibration data not on this machine")
    real = CalibrationDataset.from_real_file(path)
    assert real.X.shape == (1697, 6) and real.metadata["source"] == "real"
    assert -0.0225 < real.X[:, 2].min() < real.X[:, 2].max() < -0.0065  # pz in m
    assert np.abs(real.W[:, 3:]).max() < 0.1  # torques in N·m


def test_from_real_file_rejects_bad_json(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text("{}")
    with pytest.raises(CalibrationDataError, match="missing key"):
        CalibrationDataset.from_real_file(path)
