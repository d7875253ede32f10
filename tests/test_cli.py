"""The command lines: a user error is one line and exit status 2, default outputs stay out of the source tree."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from agents.experiments.cli import evaluate, study_rl, train
from agents.registry import AGENTS
from suction_gym.cli import USAGE_EXIT, UsageError, calibrate, fit_cup_law, parse_sets, run

REPO = Path(__file__).resolve().parents[1]


def _error_line(capsys: pytest.CaptureFixture[str], command: Callable[[Sequence[str]], int], argv: list[str]) -> str:
    """Run ``command`` (a ``cli``) on ``argv``: it must exit 2 with one line on stderr, which is returned."""
    assert command(argv) == USAGE_EXIT
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--task", "nosuch"], "nosuch"),
        (["--set", "friction"], "key=value"),
        (["--set", "friction=[0.5"], "not YAML"),
        (["--set", "no_such_perturbation=1"], "no_such_perturbation"),
        (["--episodes", "0"], "--episodes"),
        (["--config", "twin"], "--env real"),
        (["--twin"], "--env real"),
        (["--only", "light"], "--suite"),
        (["--suite", "paper", "--only", "(unclosed"], "regular expression"),
        (["--suite", "paper", "--only", "zzz"], "matches no scenario"),
        (["--agent", "sac"], "--model"),
        (["--agent", "sac", "--model", "no/such/model.zip"], "no/such/model"),
        (["--agent", "qp_point_finger", "--effector", "suction_cup"], "--effector point_finger"),
        (["--agent", "qp_point_finger", "--suite", "paper", "--only", "light"], "point finger"),
        (["--suite", "robust", "--agents", "qp,nosuch"], "nosuch"),
        (["--suite", "robust", "--only", "zzz"], "matches no scenario"),
        (["--agents", "qp"], "--suite robust"),
    ],
)
def test_evaluate_user_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: list[str],
                                           named: str) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").write_text("{}")
    agent = [] if "--agent" in argv else ["--agent", "scripted"]
    err = _error_line(capsys, evaluate.cli, [*agent, "--out", str(out), *argv])
    assert err.startswith(f"{Path(sys.argv[0]).name}: error: ")
    assert named in err
    assert (out / "results.json").read_text() == "{}", "a refused run changes nothing"
    assert sorted(p.name for p in out.iterdir()) == ["results.json"]


def test_the_script_prints_no_traceback_for_a_user_error() -> None:
    result = subprocess.run([sys.executable, str(REPO / "scripts" / "evaluate.py"), "--task", "nosuch"],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == USAGE_EXIT
    assert result.stderr.strip().startswith("evaluate.py: error: ")
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "nosuch" in result.stderr


def test_a_bug_keeps_its_traceback() -> None:
    def broken(argv: Sequence[str] | None) -> int:
        raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):
        run(broken, [])
    assert run(lambda argv: (_ for _ in ()).throw(UsageError("bad")), []) == USAGE_EXIT


def test_parse_sets() -> None:
    assert parse_sets(["friction=0.7", "ft_bias=[0, 0, 0, 0, 0, 0.1]", "name = a=b"]) == {
        "friction": 0.7, "ft_bias": [0, 0, 0, 0, 0, 0.1], "name": "a=b"}
    for bad in ("friction", "=1"):
        with pytest.raises(UsageError, match="key=value"):
            parse_sets([bad])


def test_train_user_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    shipped = str(REPO / "configs" / "train" / "sac.yaml")
    assert "--timesteps" in _error_line(capsys, train.cli, ["--config", shipped, "--timesteps", "0",
                                                            "--out", str(tmp_path / "run")])
    assert "no/such.yaml" in _error_line(capsys, train.cli, ["--config", "no/such.yaml"])
    broken = tmp_path / "broken.yaml"
    broken.write_text("algo: sac\npolicy: [unclosed\n")
    assert "broken.yaml" in _error_line(capsys, train.cli, ["--config", str(broken), "--out", str(tmp_path / "b")])
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("algo: sac\nn_timestep: 10\n")
    assert "n_timestep" in _error_line(capsys, train.cli, ["--config", str(unknown), "--out", str(tmp_path / "u")])
    assert "--resume" in _error_line(capsys, train.cli, ["--config", shipped, "--resume",
                                                         "--out", str(tmp_path / "none")])
    assert not (tmp_path / "run").exists() and not (tmp_path / "none").exists()


def test_calibrate_and_fit_user_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert "--samples" in _error_line(capsys, calibrate.cli, ["--samples", "0", "--out", str(tmp_path / "a.npz")])
    assert "no_rig.yaml" in _error_line(capsys, calibrate.cli, ["--rig-config", str(tmp_path / "no_rig.yaml"),
                                                                "--out", str(tmp_path / "b.npz")])
    assert "nosuch" in _error_line(capsys, calibrate.cli, ["--task", "nosuch", "--samples", "2",
                                                           "--out", str(tmp_path / "c.npz")])
    assert "missing.json" in _error_line(capsys, fit_cup_law.cli, ["--data", str(tmp_path / "missing.json"),
                                                                   "--dry-run"])
    assert "--holdout" in _error_line(capsys, fit_cup_law.cli, ["--holdout", "1.5", "--dry-run"])
    assert "--torque-weight" in _error_line(capsys, fit_cup_law.cli, ["--torque-weight", "0", "--dry-run"])
    assert not list(tmp_path.iterdir())


def test_every_learned_agent_has_a_shipped_training_config() -> None:
    from agents.rl.train import load_train_config

    learned = {"sac": "sac", "td3": "td3", "ppo": "ppo", "residual": "residual_sac"}
    assert {name for name, target in AGENTS.items() if target.startswith("agents.rl.")} == set(learned)
    for agent, config in learned.items():
        loaded = load_train_config(REPO / "configs" / "train" / f"{config}.yaml")
        assert loaded.algo == ("sac" if agent == "residual" else agent)
        assert (loaded.residual is not None) == (agent == "residual")


# ---------------------------------------------------------------------- default outputs
def _tree(root: Path) -> dict[str, tuple[int, int]]:
    """Every file of the source tree with its size and modification time (caches left out)."""
    skip = {".git", "__pycache__", ".pytest_cache", ".ruff_cache", ".ci-venv"}
    files = {}
    for folder, dirs, names in os.walk(root):
        dirs[:] = [d for d in dirs if d not in skip and not d.endswith(".egg-info")]
        for name in names:
            stat = (Path(folder) / name).stat()
            files[str(Path(folder, name).relative_to(root))] = (stat.st_size, stat.st_mtime_ns)
    return files


def test_default_runs_write_under_outputs_and_nothing_into_the_source_tree(tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    before = _tree(REPO)
    monkeypatch.chdir(tmp_path)
    assert evaluate.cli(["--agent", "scripted", "--episodes", "1"]) == 0
    assert calibrate.cli(["--samples", "3", "--no-progress"]) == 0
    assert study_rl.cli(["--render", str(REPO / "docs" / "rl_study_raw")]) == 0
    written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert written == ["outputs/calibration/rig.npz", "outputs/evaluate/results.json", "outputs/evaluate/results.md",
                       "outputs/rl_study/rl_study.json", "outputs/rl_study/rl_study.md",
                       "outputs/rl_study/rl_study.png"]
    assert json.loads((tmp_path / "outputs/evaluate/results.json").read_text())["rows"][0]["episodes"] == 1
    assert _tree(REPO) == before
    assert fit_cup_law.parser().parse_args([]).output is None
    assert fit_cup_law.DEFAULT_OUTPUT.parts[0] == "outputs" and train.DEFAULT_ROOT.parts[0] == "outputs"
    assert (REPO / ".gitignore").read_text().splitlines().count("outputs/") == 1


@pytest.mark.parametrize("script", ["validate_model.py", "bench_model.py"])
def test_a_wrong_real_data_variable_is_one_line_in_the_model_scripts(script: str, tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.json"
    environment = {**os.environ, "SUCTION_GYM_REAL_CUP_DATA": str(missing)}
    result = subprocess.run([sys.executable, str(REPO / "scripts" / script)], capture_output=True, text=True,
                            env=environment, timeout=300)
    assert result.returncode == USAGE_EXIT
    assert "Traceback" not in result.stderr
    assert str(missing) in result.stderr and len(result.stderr.strip().splitlines()) == 1
