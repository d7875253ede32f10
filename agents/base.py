"""The agent contract: what every agent in ``agents/`` offers, and how to add one.

An agent is any object with

``reset(env) -> None``
    Called after ``env.reset(...)`` and before the first :meth:`Agent.act`. The agent
    reads what it may know from ``env.unwrapped.task`` (the nominal
    :class:`~suction_gym.tasks.Task`: block, cup, seal limits, reference, action scale)
    and nothing else of the simulator: no MuJoCo model or data, no perturbation, no
    ``info`` of the environment. Whatever it needs beyond the task (a calibration data
    set, a saved policy, a config) it is given when it is built.

``act(obs) -> action``
    The action for the observation ``obs`` (layout in :data:`suction_gym.spaces.OBS_SLICES`):
    a ``float32`` array of shape ``(6,)`` in ``[-1, 1]``, the wrist's twist increment in
    units of ``task.action_scale``. ``act`` may keep state between steps; ``reset``
    clears it.

``info`` (optional)
    A dict, rewritten by every :meth:`Agent.act`, with what the agent wants to report
    about that step (estimates, plans, solver status, timings, counters). Evaluation
    code records its keys when present; an agent without ``info`` is fine.

The same agent object runs in simulation (``suction_gym/BlockTilt-v0``), on the real
rig's env and inside the residual-RL wrapper (:mod:`agents.rl.residual`), which is why
the contract is this narrow.

Adding an agent:

1. Write a class with ``reset(env)`` and ``act(obs)`` (and ``info`` if it has anything
   to report) in a module under ``agents/``; a frozen-dataclass config loaded from
   YAML (:func:`suction_gym.config.from_dict`) when it has settings.
2. Give the module a factory ``make_agent(model: str | None = None, **kwargs)``:
   ``model`` is the one path the command line passes (``--model PATH``: a config
   YAML or a saved policy), ``kwargs`` are keyword arguments for the constructor.
3. Register it by name in :data:`agents.registry.AGENTS` (and in
   :data:`agents.registry.BASE_AGENTS` if it can act as the residual agent's base,
   that is, without a learned model). ``scripts/evaluate.py --agent NAME`` then runs it.
4. Test it against the real environment: ``isinstance(agent, Agent)`` holds, and an
   episode from ``env.reset(seed=...)`` gives actions of the right shape and range.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@runtime_checkable
class Agent(Protocol):
    """An agent for the block-tilt tasks (see the module docstring for the contract)."""

    def reset(self, env: Any) -> None:
        """Start an episode: read the nominal task from ``env.unwrapped.task``."""
        ...

    def act(self, obs: NDArray[np.floating]) -> NDArray[np.floating]:
        """The action for ``obs``: ``float32``, shape ``(6,)``, within ``[-1, 1]``."""
        ...


def agent_info(agent: Agent) -> dict[str, Any]:
    """The agent's report of its last step: its ``info`` dict, or an empty one when it has none."""
    info = getattr(agent, "info", None)
    return info if isinstance(info, dict) else {}
