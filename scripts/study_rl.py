"""RL study: residual SAC variants and SAC from scratch against the base agent (``--help``).

The same command as ``suction-gym-study-rl``; its code is :mod:`agents.experiments.cli.study_rl`.
"""

from agents.experiments.cli.study_rl import cli, main  # noqa: F401  (main: for tests)

if __name__ == "__main__":
    raise SystemExit(cli())
