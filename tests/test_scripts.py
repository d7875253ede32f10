"""The scripts under ``scripts/``: each one starts (its ``--help``), and the env benchmark runs end to end.

The benchmarks print figures no test may time; these tests only catch a script that no longer imports, parses its
arguments or prints the figures its docstring promises.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
SCRIPT_NAMES = sorted(path.name for path in SCRIPTS.glob("*.py") if path.name != "__init__.py")


def _run(script: str, argv: list[str], monkeypatch: pytest.MonkeyPatch) -> int:
    """Run ``scripts/<script>`` as ``__main__`` with ``argv``; its exit status (0 when it returns)."""
    monkeypatch.setattr(sys, "argv", [str(SCRIPTS / script), *argv])
    try:
        runpy.run_path(str(SCRIPTS / script), run_name="__main__")
    except SystemExit as stop:
        return int(stop.code or 0)
    return 0


def test_the_scripts_are_found() -> None:
    assert {"bench_env.py", "evaluate.py", "study_rl.py", "train.py"} <= set(SCRIPT_NAMES)


@pytest.mark.parametrize("script", SCRIPT_NAMES)
def test_every_script_answers_help(script: str, monkeypatch: pytest.MonkeyPatch,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(script, ["--help"], monkeypatch) == 0
    assert "usage:" in capsys.readouterr().out.lower()


def test_bench_env_prints_every_figure_it_promises(monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert _run("bench_env.py", ["--steps", "4", "--repeats", "1", "--no-pusher", "--timestep", "0.001"],
                monkeypatch) == 0
    out = capsys.readouterr().out
    for figure in ("overhead at dt 2 ms", "overhead at dt 1 ms", "(goal <= 1.20)",
                   "BlockTilt-v0 issue's start", "over the issue's start (python loop, 1 ms)", "(goal >= 2)"):
        assert figure in out, figure
