"""``gym.make`` with an unknown keyword names it and lists the valid ones."""

from __future__ import annotations

import gymnasium as gym
import pytest

import suction_gym  # noqa: F401
from suction_gym.config import ConfigError


@pytest.mark.parametrize("env_id", ["suction_gym/BlockTilt-v0", "suction_gym/BlockTiltReal-v0"])
def test_unknown_keyword_lists_the_valid_ones(env_id: str) -> None:
    with pytest.raises(ConfigError) as error:
        gym.make(env_id, taks="light")
    message = str(error.value)
    assert "['taks']" in message
    assert "'task'" in message and "valid arguments" in message


def test_valid_keywords_still_build_the_env() -> None:
    env = gym.make("suction_gym/BlockTilt-v0", task="heavy", target_angle_deg=45.0)
    try:
        assert env.unwrapped.task.target_angle == pytest.approx(0.785398, abs=1e-5)
        assert type(env.unwrapped).__name__ == "BlockTiltEnv"
    finally:
        env.close()
