"""Your cup in the simulator: collect on the simulated rig with a perturbed cup, fit the law, simulate the fit.

The perturbed cup is the shipped law with every stiffness times 0.7. Tolerances (per
wrench axis, on displacements the rig accepted): the refitted law's RMSE against the
perturbed cup stays within a quarter of the perturbed cup's own spread, and within half
of the error the shipped law would make. Figures: ``docs/cup_law.md`` (round trip).
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.calibration import load_calibration
from suction_gym.calibration.rig import CalibrationRig, RigConfig, collect_calibration
from suction_gym.cli import USAGE_EXIT, calibrate, fit_cup_law
from suction_gym.config import ConfigError
from suction_gym.mechanics.cup_kinematics import CUP_NEUTRAL_LENGTH, displacement_to_joints, joint_forces_from_wrench
from suction_gym.sim.cup_law import DEFAULT_PARAMS_PATH, CupLaw, resolve_cup_law
from suction_gym.sim.cup_law_fit import estimate_torsion, fit_law, to_cup_law

SCALE = 0.7
#: the refit's RMSE per axis at most this share of the perturbed cup's spread ...
SPREAD_SHARE = 0.25
#: ... and at most this share of the shipped law's RMSE against the perturbed cup
SHIPPED_SHARE = 0.5


def _rmse(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean((a - b) ** 2, axis=0))


def _check_round_trip(truth: np.ndarray, refit: np.ndarray, shipped: np.ndarray) -> None:
    error = _rmse(refit, truth)
    assert np.all(error <= SPREAD_SHARE * truth.std(axis=0)), (error, truth.std(axis=0))
    assert np.all(error <= SHIPPED_SHARE * _rmse(shipped, truth)), (error, _rmse(shipped, truth))


def test_a_short_round_trip_through_the_simulated_rig() -> None:
    """150 samples of a softer cup, one fit with 12 tendons: the refit matches the cup it was fitted to."""
    perturbed = CupLaw.default().stiffness_scaled(SCALE)
    dataset = collect_calibration(150, seed=1, cup_law=perturbed, progress=False)
    train, test = dataset.split(0.2, seed=0)
    q = displacement_to_joints(train.X, CUP_NEUTRAL_LENGTH)
    torsion = estimate_torsion(q, joint_forces_from_wrench(q, train.W))[0]
    refit = to_cup_law(fit_law(q, train.W, torsion, 12), {})
    _check_round_trip(perturbed.contact_wrench(test.X), refit.contact_wrench(test.X),
                      CupLaw.default().contact_wrench(test.X))


def test_gym_make_takes_a_law_file_and_refuses_a_bad_one(tmp_path: Path) -> None:
    law = CupLaw.default().stiffness_scaled(SCALE)
    path = tmp_path / "law.json"
    path.write_text(json.dumps(law.to_dict()))
    env = gym.make("suction_gym/BlockTilt-v0", cup_law=path)
    assert env.unwrapped.cup_law == law
    env.close()
    assert resolve_cup_law(None) == CupLaw.default() and resolve_cup_law(law) is law
    with pytest.raises(ConfigError, match="nothing.json.*not a file"):
        gym.make("suction_gym/BlockTilt-v0", cup_law=tmp_path / "nothing.json")
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(ConfigError, match="bad.json"):
        gym.make("suction_gym/BlockTilt-v0", cup_law=str(tmp_path / "bad.json"))


def test_fit_never_writes_the_shipped_law_without_ship(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    before = DEFAULT_PARAMS_PATH.read_bytes()
    data = collect_calibration(20, seed=0, progress=False, out=tmp_path / "cal.npz")
    assert len(data) == 20
    assert fit_cup_law.cli(["--data", str(tmp_path / "cal.npz"), "--out", str(DEFAULT_PARAMS_PATH)]) == USAGE_EXIT
    err = capsys.readouterr().err
    assert "--ship" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "notes.txt").write_text("no data")
    assert fit_cup_law.cli(["--data", str(tmp_path / "notes.txt"), "--dry-run"]) == USAGE_EXIT
    assert "notes.txt" in capsys.readouterr().err
    assert DEFAULT_PARAMS_PATH.read_bytes() == before
    assert fit_cup_law.parser().parse_args(["--out", "x.json"]).output == Path("x.json")


@pytest.mark.slow
def test_the_round_trip_through_the_command_lines(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """calibrate.py (a perturbed cup) -> fit_cup_law.py --data --out -> the rig and gym.make on the refit law."""
    data, out = tmp_path / "soft.npz", tmp_path / "soft_law.json"
    assert calibrate.main(["--samples", "400", "--seed", "2", "--cup-stiffness-scale", str(SCALE), "--out", str(data),
                           "--no-progress"]) == 0
    assert fit_cup_law.main(["--data", str(data), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "random 20% hold-out" in printed and "every 3rd compression level held out" in printed
    assert "tendon law" in printed and f"wrote {out}" in printed
    refit = CupLaw.from_json(out)
    assert refit.metadata["data_source"] == "simulated_rig" and refit.metadata["samples"] == 400
    env = gym.make("suction_gym/BlockTilt-v0", cup_law=out)
    assert env.unwrapped.cup_law == refit
    env.close()
    # the refitted simulator's wrenches at poses the perturbed cup's rig accepted, beside the perturbed cup's
    X = load_calibration(data).X[::10]
    perturbed = CupLaw.default().stiffness_scaled(SCALE)
    wrenches, held = {}, {}
    for name, law in (("truth", perturbed), ("refit", out), ("shipped", None)):
        rig = CalibrationRig("light", law, RigConfig(n_samples=1))
        rows, sealed = [], []
        for x in X:
            rig.engage()
            sealed.append(rig.move_to(x))
            rows.append(rig.true_contact_wrench())
        wrenches[name], held[name] = np.array(rows), np.array(sealed)
    assert held["truth"].all() and held["refit"].mean() >= 0.9, held
    keep = held["truth"] & held["refit"] & held["shipped"]
    _check_round_trip(wrenches["truth"][keep], wrenches["refit"][keep], wrenches["shipped"][keep])
