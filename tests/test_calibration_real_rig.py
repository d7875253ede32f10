"""Calibration on a real rig, end to end through BlockTiltReal-v0's drivers and safety layer against the twin.

The twin serves on 127.0.0.1 with free ports; its block is made a fixture
(:func:`twin_fixture_overrides`). A gentle sampling plan (small bends and shifts near the
neutral pose) keeps the seal from breaking by itself, so that what is discarded is what
a fault caused. The watchdogs are relaxed to 500 ms: the twin shares the tests' process
on a loaded machine, and the watchdogs are not what these tests are about.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.calibration import load_calibration
from suction_gym.calibration.real_rig import (
    Journal,
    Progress,
    RealRigCalibration,
    RealRigProcedure,
    journal_path,
    twin_fixture_overrides,
)
from suction_gym.calibration.rig import RigConfig, sample_displacements
from suction_gym.cli import USAGE_EXIT, calibrate
from suction_gym.config import ConfigError, merge
from suction_gym.hardware import REAL_ENV_ID
from suction_gym.hardware.config import load_rig_config, rig_to_dict
from suction_gym.hardware.twin import TwinProcess, loopback_rig_config

SEAL_SIGNAL = "Local/DRV_1/DI_VACUUM_OK"
RIG = {"safety": {"egm_timeout": 0.5, "ft_timeout": 0.5},
       "episode": {"sigint_handler": False}, "max_episode_steps": 10**9, "twin": {"seal_signal": SEAL_SIGNAL}}
GENTLE = RigConfig(n_samples=3, seed=4, pz_range=(-0.0125, -0.0095), lateral_max=0.001, max_bend_deg=8.0,
                   max_twist=0.005)
PROCEDURE = RealRigProcedure(seal_signal=SEAL_SIGNAL, engage_tries=5)


@pytest.fixture()
def twin():
    twin = TwinProcess(loopback_rig_config("twin", merge(twin_fixture_overrides(), RIG))).start()
    yield twin
    twin.stop()


def _env(twin: TwinProcess) -> gym.Env:
    return gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides())


def _records(out: Path) -> list[dict]:
    header, records = Journal(journal_path(out)).read()
    assert header is not None and header["format"] == "suction_gym.real_rig_journal"
    return records


# ---------------------------------------------------------------------- without the twin
def test_the_journal_survives_a_torn_last_line(tmp_path: Path) -> None:
    journal = Journal(tmp_path / "cal.npz.journal.jsonl")
    journal.append({"format": "header"})
    journal.append({"attempt": 0, "outcome": "accepted"})
    with journal.path.open("a") as stream:
        stream.write('{"attempt": 1, "outc')  # a crash mid-write
    header, records = journal.read()
    assert header == {"format": "header"} and records == [{"attempt": 0, "outcome": "accepted"}]
    journal.truncate_torn_tail()
    journal.append({"attempt": 1, "outcome": "slip"})
    assert journal.read()[1] == [{"attempt": 0, "outcome": "accepted"}, {"attempt": 1, "outcome": "slip"}]


def test_progress_without_a_terminal_prints_lines_with_an_eta() -> None:
    stream = io.StringIO()
    progress = Progress(4, 0, stream=stream, every=2)
    for accepted in (True, False, True, True, True):
        progress.update(accepted, {"accepted": 0, "slip": 1})
    progress.close()
    text = stream.getvalue()
    assert "\r" not in text and "\x1b" not in text, "no cursor codes in a log"
    lines = text.splitlines()
    assert lines[0].startswith("real-rig calibration: 2/4 samples, 1 discarded, ETA ") and "4/4" in lines[-1]


def test_the_command_refuses_a_dry_run_rig_and_an_unconfirmed_run(capsys: pytest.CaptureFixture[str],
                                                                    tmp_path: Path) -> None:
    dry = tmp_path / "dry.yaml"
    dry.write_text(yaml.safe_dump(rig_to_dict(load_rig_config("twin", {"dry_run": True}))))
    out = tmp_path / "cal.npz"
    for argv, named in ((["--config", str(dry)], "dry_run is true"),
                        (["--config", "twin"], "confirm on a terminal, or pass --yes"),
                        ([], "--env real needs --config"),
                        (["--config", "twin", "--cup-law", "x.json"], "--env sim"),
                        (["--config", "twin", "--env", "sim"], "--env real only")):
        args = argv if "--env" in argv else ["--env", "real", *argv]
        assert calibrate.cli([*args, "--samples", "2", "--out", str(out)]) == USAGE_EXIT
        err = capsys.readouterr().err.strip().splitlines()
        errors = [line for line in err if "error:" in line]
        assert len(errors) == 1 and named in errors[0] and "Traceback" not in "".join(err), err
    assert not out.exists() and not journal_path(out).exists(), "nothing collected, nothing written"


# ---------------------------------------------------------------------- against the twin
# Real-time runs of the env against the twin (in its own process), with the realtime marker and scheduling
# of the env's twin tests (docs/safety.md).
@pytest.mark.realtime
@pytest.mark.usefixtures("realtime_scheduling")
def test_calibration_through_the_hardware_stack_and_a_resume(twin: TwinProcess, tmp_path: Path) -> None:
    """3 samples through the real env; stopped after the first attempt, the same run resumes without a loss."""
    out = tmp_path / "twin.npz"
    dry = gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides(), dry_run=True)
    with pytest.raises(ConfigError, match="dry run"):
        RealRigCalibration(dry)
    dry.close()
    env = _env(twin)
    try:
        def interrupt(index: int) -> None:
            if index == 1:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            RealRigCalibration(env, GENTLE, PROCEDURE, on_attempt=interrupt).collect(out, progress=False)
        assert not out.exists() and [r["attempt"] for r in _records(out)] == [0]
        run = RealRigCalibration(env, GENTLE, PROCEDURE)
        dataset = run.collect(out, progress=False)
    finally:
        env.close()
    records = _records(out)
    attempts = [r["attempt"] for r in records]
    assert attempts == list(range(len(attempts))), "every attempt once, in the plan's order"
    assert load_calibration(out) == dataset and len(dataset) == 3
    rng = np.random.default_rng(GENTLE.seed)  # one draw per attempt, as the simulated rig draws them
    plan = np.array([sample_displacements(GENTLE, 1, rng)[0] for _ in attempts])
    kept = [r["attempt"] for r in records if r["outcome"] == "accepted"]
    np.testing.assert_array_equal(dataset.X, plan[kept], "the plan's draws, the first one kept across the stop")
    meta = dataset.metadata
    assert meta["source"] == "real_rig" and meta["rig"] == "twin" and len(meta["config_hash"]) == 16
    assert meta["n_attempts"] == len(records) and meta["n_discarded"] == len(records) - 3
    # the wrenches are the simulated cup's (the twin's law) at the commanded displacements
    law = twin.robot.sim.cup_law
    error = np.abs(dataset.W - law.contact_wrench(dataset.X))
    assert np.all(error[:, :3] < 0.3) and np.all(error[:, 3:] < 0.01), error


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.usefixtures("realtime_scheduling")
@pytest.mark.parametrize(("fault", "value", "caught"), [
    ("seal_loss", True, "seal"),
    ("cup_slip", (0.002, 0.0, 0.0), "slip"),
    ("ft_drift", (3.0, 0.0, 0.0, 0.0, 0.0, 0.0), "slip"),
])
def test_calibration_faults_are_caught_and_their_samples_never_written(twin: TwinProcess, tmp_path: Path, fault: str,
                                                                       value: object, caught: str) -> None:
    """A seal loss, a slip of the cup and a sensor drift during attempt 1: caught, that sample discarded."""
    out = tmp_path / f"{fault}.npz"

    def inject(index: int) -> None:
        if index == 1:
            twin.faults.update(**{fault: value})
        elif index == 2:
            twin.faults.reset()

    env = _env(twin)
    try:
        dataset = RealRigCalibration(env, GENTLE, PROCEDURE, on_attempt=inject).collect(out, progress=False)
    finally:
        env.close()
    records = {r["attempt"]: r for r in _records(out)}
    outcomes = {i: (r["outcome"], r.get("fault")) for i, r in records.items()}
    assert records[0]["outcome"] == "accepted", outcomes
    assert records[1]["outcome"] == caught, outcomes
    assert "W" not in records[1]
    assert not any(np.array_equal(x, records[1]["X"]) for x in dataset.X), "the faulty sample is not in the data"
    assert len(dataset) == 3 and dataset.metadata[f"n_discarded_{caught}"] >= 1
    assert json.loads(json.dumps(dataset.metadata))["n_reengagements"] >= 1
