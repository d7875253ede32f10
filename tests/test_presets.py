"""Shipped presets: found as package data, each holding only what differs from its dataclass's defaults."""

from __future__ import annotations

import copy
import fnmatch
import sys
from pathlib import Path
from typing import Any

import pytest

from agents.baselines.open_loop import OpenLoopConfig, load_open_loop_config
from agents.qp.agent import QPAgent
from agents.qp.config import (
    AGENT_PRESETS,
    CalibrationConfig,
    ControlQPConfig,
    QPAgentConfig,
    agent_preset,
    available_agent_presets,
    load_agent_config,
)
from suction_gym.config import ConfigError, from_dict, load_yaml, preset_folder
from suction_gym.hardware.config import RIG_PRESETS, available_rigs
from suction_gym.tasks import TASK_PRESETS, BlockConfig, TaskConfig, available_tasks, load_task_config

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    tomllib = pytest.importorskip("tomli")

ROOT = Path(__file__).resolve().parent.parent


def test_presets_are_listed() -> None:
    assert available_tasks() == ["heavy", "light"]
    assert available_agent_presets() == ["open_loop", "qp", "qp_keep_orientation", "qp_point_finger", "qp_robust"]
    assert available_rigs() == ["twin"]


def test_presets_live_inside_the_packages() -> None:
    """The lookup reads the packages' own folders, not the repository's ``configs/``."""
    import agents
    import suction_gym

    for (package, folder), module in ((TASK_PRESETS, suction_gym), (AGENT_PRESETS, agents), (RIG_PRESETS, suction_gym)):
        root = Path(str(preset_folder(package, folder))).resolve()
        assert Path(module.__file__).resolve().parent in root.parents
    assert not list(ROOT.glob("configs/tasks/*.yaml")) and not list(ROOT.glob("configs/agents/*.yaml"))


def test_package_data_ships_every_preset() -> None:
    """pyproject's package-data globs match every preset file, so that a wheel carries them."""
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for package, folder in (TASK_PRESETS, AGENT_PRESETS, RIG_PRESETS):
        files = sorted((ROOT / package / folder).glob("*.yaml"))
        assert files, f"no presets in {package}/{folder}"
        for path in files:
            relative = path.relative_to(ROOT / package).as_posix()
            assert any(fnmatch.fnmatch(relative, g) for g in globs[package]), f"{package}/{relative} not package data"


def test_loaded_presets_are_the_paper_values() -> None:
    """Each preset loads to its dataclass's defaults plus exactly what the preset says differs."""
    assert load_task_config("light") == TaskConfig()
    assert load_task_config("heavy") == TaskConfig(name="heavy", block=BlockConfig(
        size=(0.0545, 0.062, 0.050), mass=0.978, default_finger_offset=0.01, rgba=(0.55, 0.57, 0.6, 1.0)))
    paper = ControlQPConfig(friction=1.0)
    assert load_agent_config() == load_agent_config("qp") == QPAgentConfig(controller=paper)
    assert load_agent_config("qp_point_finger") == QPAgentConfig(
        effector="point_finger", calibration=CalibrationConfig(progress=False), controller=paper)
    keep = load_agent_config("qp_keep_orientation")
    assert keep == QPAgentConfig(
        calibration=CalibrationConfig(rig={"max_bend_deg": 60.0, "move_time": 0.3}),
        controller=ControlQPConfig(friction=1.0, rotation_weight=30.0, rotation_follow=0.0, rotation_gain=0.5,
                                    seal_margin=0.7, max_push_force=20.0, planar_wrist=True))
    assert load_open_loop_config() == OpenLoopConfig(calibration={"progress": False})
    assert QPAgent().config == load_agent_config("qp")


def _leaves(data: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for key, value in data.items():
        if isinstance(value, dict) and value:
            out += _leaves(value, (*prefix, key))
        out.append((*prefix, key))
    return out


def _without(data: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any]:
    data = copy.deepcopy(data)
    node = data
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    return data


@pytest.mark.parametrize(("cls", "source"), [
    (TaskConfig, TASK_PRESETS), (QPAgentConfig, AGENT_PRESETS), (OpenLoopConfig, AGENT_PRESETS)])
def test_no_preset_repeats_a_default(cls: type, source: tuple[str, str]) -> None:
    """Dropping any key of a preset changes the loaded config: the dataclass holds each default once.

    ``name`` is kept even where it equals the default: it identifies the preset (the agents and the
    calibration cache key on it).
    """
    names = {TaskConfig: available_tasks(), QPAgentConfig: [n for n in available_agent_presets() if n != "open_loop"],
             OpenLoopConfig: ["open_loop"]}[cls]
    for name in names:
        entry = preset_folder(*source).joinpath(f"{name}.yaml")
        data = load_yaml(entry)
        full = from_dict(cls, data)
        repeated = [".".join(p) for p in _leaves(data) if p != ("name",) and from_dict(cls, _without(data, p)) == full]
        assert not repeated, f"preset {name!r} repeats the defaults of {cls.__name__}: {repeated}"


def test_unknown_presets_list_the_available_ones(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown task 'nosuch'; available presets: \['heavy', 'light'\]"):
        load_task_config("nosuch")
    with pytest.raises(ConfigError, match=r"unknown agent preset 'nosuch'; available presets: \['open_loop'"):
        QPAgent("nosuch")
    with pytest.raises(ConfigError, match="unknown agent preset 'qp_nosuch'"):
        agent_preset("qp_nosuch")
    with pytest.raises(ConfigError, match="cannot read config"):
        load_agent_config(tmp_path / "missing.yaml")
    path = tmp_path / "mine.yaml"
    path.write_text("controller:\n  normal_force: 3.0\n")
    assert load_agent_config(path).controller == ControlQPConfig(normal_force=3.0)
