"""The env's class docstring documents what the env has: every argument and every ``info`` key."""

from __future__ import annotations

import inspect
import re

import gymnasium as gym

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.envs.block_tilt_v0 import BlockTiltEnv


def _section(name: str) -> str:
    doc = inspect.getdoc(BlockTiltEnv) or ""
    match = re.search(rf"^## {name}\n(.*?)(?=^## |\Z)", doc, flags=re.S | re.M)
    assert match, f"no '## {name}' section in the BlockTiltEnv docstring"
    return match.group(1)


def _table_keys(section: str) -> set[str]:
    """Backticked names in the first column of a markdown table (`a`, `b` rows count each)."""
    keys: set[str] = set()
    for line in section.splitlines():
        if line.startswith("|"):
            keys |= set(re.findall(r"`(\w+)`", line.split("|")[1]))
    return keys


def test_arguments_table_lists_every_argument() -> None:
    parameters = set(inspect.signature(BlockTiltEnv.__init__).parameters) - {"self"}
    assert _table_keys(_section("Arguments")) == parameters


def test_info_table_lists_every_info_key() -> None:
    env = gym.make("suction_gym/BlockTilt-v0")
    _, reset_info = env.reset(seed=0)
    *_, step_info = env.step(env.action_space.sample() * 0.0)
    env.close()
    assert _table_keys(_section("Info")) == set(reset_info) | set(step_info)
    assert "radians" in _section("Info")
