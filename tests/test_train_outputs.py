"""What a training run leaves on disk: the replay buffer only when asked, no stray SB3 log folders."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import pytest
import torch as th

from agents.rl.train import build_model, make_vec, train, train_config_from_dict

th.set_num_threads(1)


def _config(n_timesteps: int) -> Any:
    return train_config_from_dict({
        "algo": "sac", "policy": "MlpPolicy", "n_timesteps": n_timesteps, "normalize": {"norm_obs": True},
        "policy_kwargs": {"net_arch": [16, 16]},
        "hyperparams": {"learning_starts": 20, "batch_size": 16, "buffer_size": 2000},
        "env": {"kwargs": {"task": "light"}}, "eval": {"freq": 0}, "checkpoint_freq": 60,
    })


def _buffers(run: Path) -> list[str]:
    return sorted(str(p.relative_to(run)) for p in run.rglob("*_replay_buffer.pkl"))


def test_the_replay_buffer_is_saved_only_when_asked(tmp_path: Path) -> None:
    plain = train(_config(120), tmp_path / "plain", progress=False)
    assert plain.replay_buffer.size() == 120
    assert _buffers(tmp_path / "plain") == []
    assert (tmp_path / "plain" / "final_model.zip").is_file()
    kept = train(_config(120), tmp_path / "kept", progress=False, save_replay_buffer=True)
    assert kept.replay_buffer.size() == 120
    assert _buffers(tmp_path / "kept") == ["checkpoints/ckpt_120_replay_buffer.pkl", "final_model_replay_buffer.pkl"]
    with pytest.warns(UserWarning, match="without its replay buffer"):
        resumed = train(_config(180), tmp_path / "plain", resume=True, progress=False)
    assert resumed.num_timesteps == 180
    assert resumed.replay_buffer.size() == 60, "resumed without a saved buffer: only the new transitions"


def test_a_model_makes_no_sb3_log_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    config = _config(40)
    venv = make_vec(config, 0, 1)
    model = build_model(config, venv)
    model.learn(40)
    venv.close()
    assert list(tmp_path.glob("SB3-*")) == []
