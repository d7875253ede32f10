"""Agents by name, for the command-line scripts (``--agent NAME [--model PATH]``).

Each entry is ``"module:factory"``, imported lazily so that a script only loads what it
runs. A factory takes the saved model's path (or None) and returns an agent with
``reset(env)`` and ``act(obs) -> action``.
"""

from __future__ import annotations

import importlib
from typing import Any

AGENTS: dict[str, str] = {
    "scripted": "agents.scripted:make_agent",
    "qp": "agents.qp.agent:make_agent",
    "qp_point_finger": "agents.qp.agent:make_point_finger_agent",
    "qp_keep_orientation": "agents.qp.agent:make_keep_orientation_agent",
    "open_loop": "agents.baselines.open_loop:make_agent",
    "sac": "agents.rl.policy_agent:make_sac",
    "td3": "agents.rl.policy_agent:make_td3",
    "ppo": "agents.rl.policy_agent:make_ppo",
    "residual": "agents.rl.policy_agent:make_residual",
}


def available_agents() -> list[str]:
    """Names whose module is importable here."""
    names = []
    for name, target in AGENTS.items():
        module = target.split(":")[0]
        if importlib.util.find_spec(module) is not None:
            names.append(name)
    return names


def make_agent(name: str, model: str | None = None) -> Any:
    """Build the agent ``name``; ``model`` is the saved policy of a learned agent."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; known agents: {sorted(AGENTS)}")
    module_name, factory_name = AGENTS[name].split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        raise ValueError(f"agent {name!r} is not available: {error}") from error
    return getattr(module, factory_name)(model)
