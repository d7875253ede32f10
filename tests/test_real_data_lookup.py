"""The real cup data is looked up only where the README says, and a wrong SUCTION_GYM_REAL_CUP_DATA is an error."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from suction_gym.calibration.real_data import (
    REAL_DATA_BESIDE_CHECKOUT,
    REAL_DATA_ENV_VAR,
    RealDataNotFoundError,
    default_real_data_path,
    real_data_missing_message,
    require_real_data_path,
)

ROOT = Path(__file__).resolve().parent.parent
BESIDE = (ROOT / REAL_DATA_BESIDE_CHECKOUT).resolve()


def test_a_set_variable_must_name_a_file(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    missing = tmp_path / "nothing_here.json"
    monkeypatch.setenv(REAL_DATA_ENV_VAR, str(missing))
    with pytest.raises(RealDataNotFoundError, match=f"{REAL_DATA_ENV_VAR} is set to .*nothing_here.json"):
        default_real_data_path()
    monkeypatch.setenv(REAL_DATA_ENV_VAR, str(tmp_path))  # a folder is not the file either
    with pytest.raises(RealDataNotFoundError, match="is not a file"):
        require_real_data_path()
    found = tmp_path / "mine.json"
    found.write_text("{}")
    monkeypatch.setenv(REAL_DATA_ENV_VAR, str(found))
    assert default_real_data_path() == found == require_real_data_path()


def test_unset_variable_means_beside_the_checkout_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(REAL_DATA_ENV_VAR, raising=False)
    expected = BESIDE if BESIDE.is_file() else None
    assert default_real_data_path() == expected
    message = real_data_missing_message()
    assert REAL_DATA_ENV_VAR in message and str(BESIDE) in message


def test_no_machine_folder_in_the_lookup() -> None:
    source = (ROOT / "suction_gym" / "calibration" / "real_data.py").read_text()
    assert "/work/" not in source and "/home/" not in source


def _script(name: str, *args: str, data: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, REAL_DATA_ENV_VAR: data, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], env=env, capture_output=True,
                          text=True, timeout=300, cwd=ROOT)


@pytest.mark.parametrize(("script", "args"), [
    ("validate_model.py", ("--real",)), ("fit_cup_law.py", ("--dry-run",)), ("bench_model.py", ("--repeats", "10"))])
def test_scripts_report_a_wrong_variable_alike(script: str, args: tuple[str, ...], tmp_path: Path) -> None:
    missing = tmp_path / "moved_away.json"
    result = _script(script, *args, data=str(missing))
    assert result.returncode != 0, result.stdout[-1000:]
    assert f"{REAL_DATA_ENV_VAR} is set to '{missing}'" in result.stderr
