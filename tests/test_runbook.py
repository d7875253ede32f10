"""The README's real-rig runbook against the loopback twin: dry run, calibrate, tilt on the calibration.

The steps run through the command lines as the README gives them (``--config ... --twin``),
on a copy of the twin preset with the watchdogs relaxed to 500 ms (the twin runs in its
own process; the env here still meets a shared machine's pauses). They move the twin's
robot in real time: slow, and realtime like the env's twin tests (``docs/safety.md``). The fit
step is ``tests/test_cup_law_round_trip.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from agents.experiments.cli import evaluate
from suction_gym.calibration import calibration_for_task, load_calibration
from suction_gym.cli import calibrate
from suction_gym.hardware.config import load_rig_config, rig_to_dict

pytestmark = [pytest.mark.slow, pytest.mark.realtime, pytest.mark.usefixtures("realtime_scheduling")]

RELAXED = {"safety": {"egm_timeout": 0.5, "ft_timeout": 0.5}, "episode": {"sigint_handler": False}}
GENTLE_PLAN = {"pz_range": [-0.0125, -0.0095], "lateral_max": 0.001, "max_bend_deg": 8.0, "max_twist": 0.005}


@pytest.fixture()
def rig_yaml(tmp_path: Path) -> Path:
    path = tmp_path / "twin_relaxed.yaml"
    path.write_text(yaml.safe_dump(rig_to_dict(load_rig_config("twin", RELAXED))))
    return path


def test_dry_run_then_calibrate_through_the_command_lines(rig_yaml: Path, tmp_path: Path) -> None:
    assert evaluate.main(["--env", "real", "--config", str(rig_yaml), "--twin", "--dry-run", "--agent", "scripted",
                          "--episodes", "1", "--out", str(tmp_path / "dry")]) == 0
    row = json.loads((tmp_path / "dry" / "results.json").read_text())["rows"][0]
    assert row["max_contact_force_N"] < 1.0, "a dry run moved nothing: the cup never pressed"
    plan = tmp_path / "plan.yaml"
    plan.write_text(yaml.safe_dump(GENTLE_PLAN))
    out = tmp_path / "twin.npz"
    assert calibrate.main(["--env", "real", "--config", str(rig_yaml), "--twin", "--yes", "--samples", "4",
                           "--rig-config", str(plan), "--out", str(out), "--no-progress"]) == 0
    dataset = load_calibration(out)
    assert len(dataset) == 4 and dataset.metadata["source"] == "real_rig"


def test_the_qp_agent_tilts_on_a_given_calibration_through_the_hardware_stack(rig_yaml: Path, tmp_path: Path) -> None:
    data = tmp_path / "cal.npz"
    calibration_for_task("light", progress=False).save(data)  # the simulated rig's (cached), as a file
    assert evaluate.main(["--env", "real", "--config", str(rig_yaml), "--twin", "--agent", "qp", "--calibration",
                          str(data), "--episodes", "1", "--out", str(tmp_path / "tilt")]) == 0
    row = json.loads((tmp_path / "tilt" / "results.json").read_text())["rows"][0]
    assert row["episodes"] == 1
