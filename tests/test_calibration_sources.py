"""Calibration data handed to the agents from a file: this project's .npz or the real rig's JSON layout."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import suction_gym  # noqa: F401  (registers the environments)
from agents.baselines.open_loop import OpenLoopAgent
from agents.experiments.cli import evaluate
from agents.experiments.paper import run_paper_suite
from agents.qp.agent import QPAgent
from suction_gym.calibration import CalibrationDataset, load_calibration
from suction_gym.calibration.dataset import CalibrationDataError, synthetic_dataset
from suction_gym.cli import USAGE_EXIT

ENV_ID = "suction_gym/BlockTilt-v0"


def write_real_layout(dataset: CalibrationDataset, path: Path) -> Path:
    """``dataset`` in the layout of ``real_cup_calibration.json``: [dimension][sample], mm, N·mm, w first."""
    quat_xyzw = Rotation.from_rotvec(dataset.X[:, 3:]).as_quat()
    poses = np.hstack([dataset.X[:, :3] * 1e3, quat_xyzw[:, [3, 0, 1, 2]]])
    wrenches = np.hstack([dataset.W[:, :3], dataset.W[:, 3:] * 1e3])
    path.write_text(json.dumps({"ref_cartesians": poses.T.tolist(), "ref_contact_wrenches": wrenches.T.tolist()}))
    return path


@pytest.fixture(scope="module")
def synthetic() -> CalibrationDataset:
    return synthetic_dataset(1500, seed=3)


def test_load_calibration_reads_both_layouts_by_content(tmp_path: Path, synthetic: CalibrationDataset) -> None:
    npz = synthetic.save(tmp_path / "rig.npz")
    assert load_calibration(npz) == synthetic
    real = write_real_layout(synthetic, tmp_path / "my_cup.data")  # the name says nothing: the bytes do
    loaded = load_calibration(real)
    assert loaded.metadata["source"] == "real"
    np.testing.assert_allclose(loaded.X, synthetic.X, atol=1e-12)
    np.testing.assert_allclose(loaded.W, synthetic.W, atol=1e-12)
    (tmp_path / "notes.txt").write_text("not a data set")
    with pytest.raises(CalibrationDataError, match="notes.txt.*neither"):
        load_calibration(tmp_path / "notes.txt")
    with pytest.raises(CalibrationDataError, match="no such calibration data file"):
        load_calibration(tmp_path / "absent.json")
    (tmp_path / "broken.json").write_text('{"ref_cartesians": [[1, 2]]}')
    with pytest.raises(CalibrationDataError, match="ref_cartesians"):
        load_calibration(tmp_path / "broken.json")


def test_the_agents_take_the_real_layout_as_a_path(tmp_path: Path, synthetic: CalibrationDataset,
                                                   first_actions: Callable[..., np.ndarray]) -> None:
    """A JSON file in the real rig's layout gives the agent the same model as the data set it holds."""
    path = write_real_layout(synthetic, tmp_path / "cup.json")
    dataset = CalibrationDataset.from_real_file(path)
    env = gym.make(ENV_ID, task="light")
    from_path = first_actions(QPAgent(calibration=path), env)
    np.testing.assert_array_equal(from_path, first_actions(QPAgent(calibration=dataset), env))
    default = first_actions(QPAgent(calibration={"progress": False}), env)
    assert not np.array_equal(from_path, default), "the agent uses the data it is handed, not the simulated rig's"
    open_loop = OpenLoopAgent(calibration=str(path))
    np.testing.assert_array_equal(first_actions(open_loop, env), first_actions(OpenLoopAgent(calibration=dataset),
                                                                                  env))
    env.close()


def test_evaluate_refuses_a_calibration_for_an_agent_without_a_cup_model(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, synthetic: CalibrationDataset) -> None:
    path = synthetic.save(tmp_path / "cal.npz")
    for argv, named in ((["--agent", "scripted", "--calibration", str(path)], "--agent scripted"),
                        (["--calibration", str(tmp_path / "nothing.npz")], "nothing.npz"),
                        (["--calibration", str(tmp_path)], str(tmp_path))):
        assert evaluate.cli([*argv, "--out", str(tmp_path / "out")]) == USAGE_EXIT
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and named in err, err
    assert not (tmp_path / "out").exists(), "a refused run writes nothing"


def test_evaluate_and_the_suite_run_on_a_given_calibration(tmp_path: Path, synthetic: CalibrationDataset) -> None:
    """``--calibration`` reaches the agent; the suite runs its scenarios on both models and tables them."""
    path = write_real_layout(synthetic, tmp_path / "cup.json")
    assert evaluate.main(["--agent", "qp", "--calibration", str(path), "--episodes", "1", "--target-angle", "4",
                          "--out", str(tmp_path / "one")]) == 0
    rows = json.loads((tmp_path / "one" / "results.json").read_text())["rows"]
    assert rows[0]["episodes"] == 1
    report = run_paper_suite("qp", tmp_path / "suite", episodes=1, target_angle_deg=4.0, only=re.compile("^light$"),
                             baselines=False, calibration=load_calibration(path), calibration_label="cup.json")
    names = [row["scenario"] for row in report.results["rows"]]
    assert names == ["light", "light [cup model: cup.json]"]
    assert report.results["calibration"]["samples"] == len(synthetic)
    assert "| light |" in report.calibration_table and "cup.json: success" in report.calibration_table
    assert "simulated rig beside the one from cup.json" in (tmp_path / "suite" / "results.md").read_text()
