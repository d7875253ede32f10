"""Saved SB3 models as agents of the project's interface (``reset(env)``, ``act(obs)``).

The registry's factories (``--agent sac|td3|ppo|residual --model PATH``) load a model
saved by ``scripts/train.py``, its VecNormalize statistics (``X_vecnormalize.pkl``
beside ``X.zip``) and, from the run's ``config.yaml`` (beside the model or one folder
up), the residual settings. The agent acts deterministically: for a residual model it
asks its base agent, appends the base action to the observation, normalises it as in
training and returns ``clip(a_base + alpha * a_res, -1, 1)``; a gated residual
(:mod:`agents.rl.gate`) returns the base action itself wherever its gate is closed; a
reference residual (``target="reference"``) returns the base agent's action on the
observation with its reference shifted by ``alpha * REFERENCE_BOUND * a_res``.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from numpy.typing import NDArray
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from agents.base import Agent
from agents.rl.gate import DegradationGate, make_gate
from agents.rl.residual import (
    REFERENCE_BOUND,
    check_target,
    gated_action,
    make_base_agent,
    residual_observation,
    shifted_reference,
)
from agents.rl.train import ALGOS, TrainConfig, train_config_from_dict, vecnormalize_path
from suction_gym.config import load_yaml


class PolicyAgent:
    """A trained SB3 policy acting deterministically, pure or residual.

    Args:
        model: the loaded SB3 model.
        vecnormalize: the training VecNormalize (statistics only), or None.
        base: the base agent of a residual policy, or None for pure RL.
        alpha: the residual scale (residual policies).
        name: shown in logs.
        gate: a residual policy's gate (:mod:`agents.rl.gate`), or None (ungated).
        target: a residual policy's target, "action" or "reference" (:mod:`agents.rl.residual`).

    After each :meth:`act`, ``info`` holds, for a residual policy, the base agent's
    ``info`` (e.g. the QP agent's estimate) with ``base_action`` and ``residual_action``
    (and ``gate`` for a gated one: where it is 0 the policy is not asked and
    ``residual_action`` is zeros).
    """

    def __init__(self, model: BaseAlgorithm, vecnormalize: VecNormalize | None = None,
                 base: Agent | None = None, alpha: float = 0.2, name: str = "rl",
                 gate: DegradationGate | None = None, target: str = "action") -> None:
        if gate is not None and base is None:
            raise ValueError(f"{name}: a gate gates a residual: it needs a base agent")
        check_target(target, gate)
        self.target = target
        self.model = model
        self.vecnormalize = vecnormalize
        self.base = base
        self.alpha = float(alpha)
        self.name = name
        self.gate = gate
        self.info: dict[str, Any] = {}

    def prepare(self, env: Any) -> None:
        """The base agent's compiles before ``env.reset()`` (:meth:`agents.qp.agent.QPAgent.prepare`)."""
        if self.base is not None and hasattr(self.base, "prepare"):
            self.base.prepare(env)

    def reset(self, env: Any) -> None:
        """Reset the base agent (residual policies) and the gate, and check the observation size."""
        extra = 0 if self.base is None or self.target == "reference" else 6 + (1 if self.gate is not None else 0)
        size = int(np.prod(env.observation_space.shape)) + extra
        expected = int(np.prod(self.model.observation_space.shape))
        if size != expected:
            kind = "residual" if self.base is not None else "pure"
            raise ValueError(f"{self.name}: the model takes observations of size {expected}, this env gives {size} "
                             f"as a {kind} policy (a residual model needs --agent residual, and vice versa)")
        if self.base is not None:
            self.base.reset(env)
        if self.gate is not None:
            self.gate.reset(env)
        self.info = {}

    def _predict(self, x: NDArray[np.float64]) -> NDArray[np.float32]:
        if self.vecnormalize is not None:
            x = self.vecnormalize.normalize_obs(x)
        action, _ = self.model.predict(x, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    def act(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        """The deterministic action for ``obs``."""
        obs = np.asarray(obs, dtype=np.float64)
        if self.base is None:
            return np.clip(self._predict(obs), -1.0, 1.0)
        if self.target == "reference":
            residual = self._predict(obs)
            shift = self.alpha * REFERENCE_BOUND * float(np.clip(residual[0], -1.0, 1.0))
            action = np.clip(np.asarray(self.base.act(shifted_reference(obs, shift)), dtype=np.float32), -1.0, 1.0)
            self.info = {**getattr(self.base, "info", {}), "base_action": action, "residual_action": residual,
                         "reference_shift": shift}
            return action
        base_action = np.clip(np.asarray(self.base.act(obs), dtype=np.float32), -1.0, 1.0)
        base_info = getattr(self.base, "info", {})
        gate = None if self.gate is None else self.gate.update(obs, base_info)
        if gate == 0.0:  # closed: the base action itself, the policy not even asked
            residual = np.zeros(6, dtype=np.float32)
        else:
            residual = self._predict(residual_observation(obs, base_action, gate))
        self.info = {**base_info, "base_action": base_action, "residual_action": residual}
        if gate is not None:
            self.info["gate"] = gate
        return gated_action(base_action, residual, self.alpha, gate)


def find_run_config(model_path: str | Path) -> TrainConfig | None:
    """The training config of a saved model: ``config.yaml`` beside it or one folder up."""
    path = Path(model_path)
    for folder in (path.parent, path.parent.parent):
        candidate = folder / "config.yaml"
        if candidate.is_file():
            return train_config_from_dict(load_yaml(candidate), where=str(candidate))
    return None


def _model_file(model_path: str | Path | None, agent: str) -> Path:
    if model_path is None:
        raise ValueError(f"agent {agent!r} needs --model PATH (a .zip written by scripts/train.py)")
    path = Path(model_path)
    if path.is_dir():  # a run folder: its best model if any, else the final one
        for name in ("best/best_model.zip", "final_model.zip"):
            if (path / name).is_file():
                return path / name
        raise FileNotFoundError(f"{path}: no best/best_model.zip or final_model.zip in this run folder")
    if not path.is_file() and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} does not exist")
    return path


def _load_vecnormalize(path: Path, config: TrainConfig | None) -> VecNormalize | None:
    stats = vecnormalize_path(path)
    if stats.is_file():
        with stats.open("rb") as file:
            vecnormalize: VecNormalize = pickle.load(file)
        vecnormalize.training = False
        return vecnormalize
    if config is not None and config.normalize.norm_obs:
        raise FileNotFoundError(f"{path} was trained with normalised observations but {stats} is missing")
    return None


def load_policy_agent(model_path: str | Path | None, algo: str | None = None,
                      residual: bool | None = None) -> PolicyAgent:
    """Load a saved model as an agent.

    Args:
        model_path: the model ``.zip`` (or its run folder: the best model, else the final).
        algo: expected algorithm ("sac", "td3", "ppo"); None takes the run config's.
        residual: True requires a residual run, False a pure one, None accepts either.
    """
    th.set_num_threads(1)
    agent_name = "residual" if residual else (algo or "rl")
    path = _model_file(model_path, agent_name)
    config = find_run_config(path)
    if config is not None and algo is not None and config.algo != algo:
        raise ValueError(f"{path} is a {config.algo} model (run config), not {algo}: use --agent {config.algo}")
    if algo is None:
        if config is None:
            raise ValueError(f"{path}: no run config.yaml beside it, so the algorithm is unknown")
        algo = config.algo
    is_residual = config is not None and config.residual is not None
    if residual is True and not is_residual:
        raise ValueError(f"{path} is not a residual model (its run config has no residual section)")
    if residual is False and is_residual:
        raise ValueError(f"{path} is a residual model: use --agent residual")
    model = ALGOS[algo].load(str(path), device="cpu")
    vecnormalize = _load_vecnormalize(path, config)
    base = gate = None
    alpha = 0.0
    target = "action"
    if is_residual:
        assert config is not None and config.residual is not None
        base = make_base_agent(config.residual.base, **config.residual.base_kwargs)
        alpha = config.residual.alpha
        gate = make_gate(config.residual.gate)
        target = config.residual.target
    return PolicyAgent(model, vecnormalize, base=base, alpha=alpha, name=f"{agent_name}:{path}", gate=gate,
                       target=target)


def make_sac(model: str | None = None) -> PolicyAgent:
    """Registry factory, ``--agent sac --model PATH``."""
    return load_policy_agent(model, "sac", residual=False)


def make_td3(model: str | None = None) -> PolicyAgent:
    """Registry factory, ``--agent td3 --model PATH``."""
    return load_policy_agent(model, "td3", residual=False)


def make_ppo(model: str | None = None) -> PolicyAgent:
    """Registry factory, ``--agent ppo --model PATH``."""
    return load_policy_agent(model, "ppo", residual=False)


def make_residual(model: str | None = None) -> PolicyAgent:
    """Registry factory, ``--agent residual --model PATH`` (any algorithm; base and alpha from the run config)."""
    return load_policy_agent(model, None, residual=True)
