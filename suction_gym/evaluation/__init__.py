"""Evaluation as a library: run an agent for episodes, summarise them, print the tables.

The shape of Stable-Baselines3's ``evaluate_policy(model, env, callback=...)``: the
runner steps any env with any agent (an object with ``reset(env)`` and ``act(obs)``,
and optionally an ``info`` dict of its own estimates) and calls a per-step callback;
nothing here knows a particular agent or reads simulator state (the truth the
evaluation needs comes from the env's ``info``). The paper's scenario lists, suites
and figures build agents and live in :mod:`agents.experiments`.
"""

from suction_gym.evaluation.runner import StepCallback, run_episode, run_episodes, strip_traces
from suction_gym.evaluation.summary import markdown_table, summarise_episodes

__all__ = [
    "StepCallback",
    "markdown_table",
    "run_episode",
    "run_episodes",
    "strip_traces",
    "summarise_episodes",
]
