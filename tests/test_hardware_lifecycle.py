"""The real env's life cycle without a rig: SIGINT with several envs, exit without close, config warnings.

The env binds its EGM socket when it is made and connects to the rig only at ``reset``,
so these run without the twin.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import pytest

import suction_gym  # noqa: F401  (registers the envs)
from suction_gym.hardware import REAL_ENV_ID
from suction_gym.hardware.drivers.netft import NetFTCalibration, unit_key
from suction_gym.hardware.real.safety import SafetyConfig, streaming_lag
from suction_gym.hardware.twin import loopback_rig_config

REPO = Path(__file__).resolve().parents[1]


def _make(**episode) -> gym.Env:
    rig = loopback_rig_config("twin", {"episode": {"sigint_handler": True, **episode}})
    return gym.make(REAL_ENV_ID, config=rig)


def test_closing_several_envs_in_any_order_puts_the_sigint_handler_back() -> None:
    original = signal.getsignal(signal.SIGINT)
    for order in ((0, 1), (1, 0)):
        envs = [_make(), _make()]
        assert signal.getsignal(signal.SIGINT) is not original
        envs[order[0]].close()
        assert signal.getsignal(signal.SIGINT) is not original  # one env still needs it
        envs[order[1]].close()
        assert signal.getsignal(signal.SIGINT) is original


def test_sigint_shuts_every_live_env_down_then_interrupts() -> None:
    original = signal.getsignal(signal.SIGINT)
    envs = [_make(), _make()]
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)  # delivered to this (the main) thread at once
        assert [env.unwrapped.shutdown_reason for env in envs] == ["SIGINT", "SIGINT"]
    finally:
        for env in envs:
            env.close()
    assert signal.getsignal(signal.SIGINT) is original


def test_an_env_left_open_at_interpreter_exit_shuts_down_quietly() -> None:
    script = textwrap.dedent("""
        import gymnasium as gym
        import suction_gym  # noqa: F401
        from suction_gym.hardware import REAL_ENV_ID
        from suction_gym.hardware.twin import loopback_rig_config
        env = gym.make(REAL_ENV_ID, config=loopback_rig_config("twin"))
        kept = [env, env.unwrapped]  # alive until the interpreter tears its modules down
        print("made", flush=True)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0 and "made" in done.stdout, done.stderr
    assert "Exception ignored" not in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_a_step_limit_that_the_cycle_limit_cannot_stream_in_time_is_warned_about() -> None:
    assert streaming_lag(SafetyConfig(), 0.04) is None  # the defaults stream a full step in the 40 ms window
    lag = streaming_lag(SafetyConfig(max_cycle_translation=0.0004), 0.04)
    assert lag is not None and "max_cycle_translation" in lag and "0.0009" in lag
    rig = loopback_rig_config("twin", {"safety": {"max_cycle_translation": 0.0004},
                                       "episode": {"sigint_handler": False}})
    with pytest.warns(UserWarning, match="max_cycle_translation"):
        env = gym.make(REAL_ENV_ID, config=rig)
    env.close()


@pytest.mark.parametrize(("spelling", "key"), [("kg-cm", "kgf-cm"), ("N m", "n-m"), ("Nm", "n-m"), ("N*mm", "n-mm"),
                                               ("in-lb", "lbf-in"), ("lb", "lbf"), ("N\u00b7m", "n-m"),
                                               ("ft-lbf", "lbf-ft"), ("kgf", "kgf")])
def test_net_ft_unit_spellings_of_other_parsers_are_understood(spelling: str, key: str) -> None:
    assert unit_key(spelling) == key


def test_an_unknown_net_ft_unit_is_an_error_naming_it() -> None:
    assert NetFTCalibration(1e6, 1e6, "kg", "kg-cm").scale[3] == pytest.approx(0.0980665 / 1e6)
    with pytest.raises(ValueError, match="furlong"):
        NetFTCalibration(1e6, 1e6, "N", "furlong")
