"""Committed results say where they came from: commit, checkout state, command and configs, taken at the start."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from agents.experiments.cli import evaluate
from suction_gym.evaluation import provenance
from suction_gym.tasks import load_task_config


def _head() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=provenance.REPO_ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def test_the_record_has_the_commit_and_a_hash_that_follows_the_configs() -> None:
    record = provenance.run_record({"task": load_task_config("light"), "episodes": 3}, argv=["evaluate"])
    head = _head()
    if head is None:
        pytest.skip("not a git checkout")
    assert record["commit"] == head and record["command"] == ["evaluate"]
    assert record["configs"]["task"]["name"] == "light" and record["configs"]["episodes"] == 3
    same = provenance.run_record({"task": load_task_config("light"), "episodes": 3})
    other = provenance.run_record({"task": load_task_config("heavy"), "episodes": 3})
    assert record["config_hash"] == same["config_hash"] != other["config_hash"]


def test_a_dirty_checkout_is_recorded_or_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(provenance, "_git", lambda *args: "abc\n" if args[0] == "rev-parse" else " M agents/x.py\n"
                        if args[0] == "status" else "diff --git a/agents/x.py\n")
    record = provenance.run_record({})
    assert record["dirty"] and record["changed"] == ["agents/x.py"] and record["diff"].startswith("diff --git")
    with pytest.raises(provenance.DirtyTreeError, match="agents/x.py"):
        provenance.run_record({}, allow_dirty=False)


def test_evaluate_writes_the_record_beside_its_results(tmp_path: Path) -> None:
    assert evaluate.main(["--agent", "scripted", "--episodes", "1", "--target-angle", "4", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "results.json").read_text())["provenance"]
    assert record["configs"]["arguments"]["episodes"] == 1 and record["configs"]["task"]["name"] == "light"
    assert len(record["config_hash"]) == 64 and "started" in record
