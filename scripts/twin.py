"""The rig's digital twin on loopback (``--help``).

The same command as ``suction-gym-twin``; its code is :mod:`agents.experiments.cli.twin`.
"""

from agents.experiments.cli.twin import cli, main  # noqa: F401  (main: for tests)

if __name__ == "__main__":
    raise SystemExit(cli())
