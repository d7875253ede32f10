"""Agents for the suction_gym tasks: the paper's QP agent, baselines, RL."""

from __future__ import annotations

from typing import Any

__all__ = ["OpenLoopAgent", "QPAgent"]


def __getattr__(name: str) -> Any:
    # lazy: importing the QP agent pulls in cvxpy, DAQP and the cup model, which the
    # other agents do not need
    if name == "QPAgent":
        from agents.qp.agent import QPAgent

        return QPAgent
    if name == "OpenLoopAgent":
        from agents.baselines.open_loop import OpenLoopAgent

        return OpenLoopAgent
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
