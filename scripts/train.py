"""Train an SB3 agent (SAC, TD3, PPO; pure or residual) on suction_gym/BlockTilt-v0 (``--help``).

The same command as ``suction-gym-train``; its code is :mod:`agents.experiments.cli.train`.
"""

from agents.experiments.cli.train import cli, main  # noqa: F401  (main: for tests)

if __name__ == "__main__":
    raise SystemExit(cli())
