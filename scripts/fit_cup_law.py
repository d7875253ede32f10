"""Fit the simulated cup's force-deformation law to the real data (``--help``).

The same command as ``suction-gym-fit-cup-law``; its code is :mod:`suction_gym.cli.fit_cup_law`.
"""

from suction_gym.cli.fit_cup_law import cli, main  # noqa: F401  (main: for tests)

if __name__ == "__main__":
    raise SystemExit(cli())
