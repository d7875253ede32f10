"""Reinforcement learning on the block-tilt task: SB3 agents, pure and residual (Silver et al. 2018).

- :mod:`agents.rl.residual`: the residual wrapper, ``clip(a_base + alpha * a_res, -1, 1)``.
- :mod:`agents.rl.policies`: zero-initialised actors and the critic burn-in.
- :mod:`agents.rl.train`: training configs and runs (``scripts/train.py``).
- :mod:`agents.rl.policy_agent`: saved models as agents (``--agent sac|td3|ppo|residual``).
"""

from agents.rl.residual import ResidualWrapper, make_base_agent

__all__ = ["ResidualWrapper", "make_base_agent"]
