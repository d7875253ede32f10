"""Collect a cup calibration data set on the simulated rig (``--help``).

The same command as ``suction-gym-calibrate``; its code is :mod:`suction_gym.cli.calibrate`.
"""

from suction_gym.cli.calibrate import cli, main  # noqa: F401  (main: for tests)

if __name__ == "__main__":
    raise SystemExit(cli())
