"""Agents by name: the one registry, for the scripts (``--agent NAME [--model PATH]``) and the residual base.

Each entry of :data:`AGENTS` is ``"module:factory"``, imported lazily so that a script
only loads what it runs. A factory takes the one path the command line passes
(``model``: a config YAML or a saved policy, or None) and keyword arguments for the
agent's constructor, and returns an :class:`agents.base.Agent`. :data:`BASE_AGENTS`
names the entries that can serve as the residual agent's base: they act without a
learned model. See :mod:`agents.base` for adding an agent.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from agents.base import Agent

AGENTS: dict[str, str] = {
    "scripted": "agents.scripted:make_agent",
    "qp": "agents.qp.agent:make_agent",
    "qp_point_finger": "agents.qp.agent:make_point_finger_agent",
    "qp_keep_orientation": "agents.qp.agent:make_keep_orientation_agent",
    "qp_robust": "agents.qp.agent:make_robust_agent",
    "open_loop": "agents.baselines.open_loop:make_agent",
    "sac": "agents.rl.policy_agent:make_sac",
    "td3": "agents.rl.policy_agent:make_td3",
    "ppo": "agents.rl.policy_agent:make_ppo",
    "residual": "agents.rl.policy_agent:make_residual",
}

#: Entries that can be the residual agent's base (no learned model of their own).
BASE_AGENTS: tuple[str, ...] = ("qp", "qp_robust", "scripted")


class AgentUnavailableError(ValueError):
    """A registered agent whose module or factory cannot be imported here."""


def agent_factory(name: str) -> Callable[..., Agent]:
    """The factory registered as ``name``.

    Raises:
        ValueError: for an unknown name.
        AgentUnavailableError: when its module or factory cannot be imported.
    """
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; known agents: {sorted(AGENTS)}")
    module_name, factory_name = AGENTS[name].split(":")
    try:
        return getattr(importlib.import_module(module_name), factory_name)
    except (ImportError, AttributeError) as error:
        raise AgentUnavailableError(f"agent {name!r} ({AGENTS[name]}) is not available: {error}") from error


def make_agent(name: str, model: str | None = None, **kwargs: Any) -> Agent:
    """Build the agent ``name``; ``model`` is its config YAML or saved policy, ``kwargs`` its constructor's."""
    return agent_factory(name)(model, **kwargs)
