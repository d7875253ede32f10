"""Evaluate an agent on the block-tilt task and write the results (``--help``).

The same command as ``suction-gym-evaluate``; its code is :mod:`agents.experiments.cli.evaluate`.
"""

from agents.experiments.cli.evaluate import cli, main  # noqa: F401  (main: for tests)

if __name__ == "__main__":
    raise SystemExit(cli())
