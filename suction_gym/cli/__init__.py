"""What every command line shares: ``key=value`` options and how a user error ends a run.

A command's ``main(argv)`` raises on bad input; :func:`run` is its entry point and turns
a user error (a :class:`UsageError`, a :class:`~suction_gym.config.ConfigError`, a
:class:`~suction_gym.calibration.dataset.CalibrationDataError`, a missing file) into
one line on stderr and exit status 2, as argparse does for a bad option. Anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml
from tqdm import tqdm

from suction_gym.calibration.dataset import CalibrationDataError
from suction_gym.config import ConfigError
from suction_gym.hardware.first_contact import RigUnreachableError

#: The exit status of a run stopped by a user error (argparse's, for a bad option).
USAGE_EXIT = 2


class UsageError(ValueError):
    """Bad input to a command line: its message is all the user needs to see."""


#: What a user can cause by what they type or point at: one line, no traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (UsageError, ConfigError, CalibrationDataError, FileNotFoundError,
                                                IsADirectoryError, NotADirectoryError, RigUnreachableError)


def run(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None,
        prog: str | None = None) -> int:
    """Run ``main(argv)``; a user error prints ``prog: error: message`` and returns :data:`USAGE_EXIT`."""
    try:
        return main(argv)
    except USER_ERRORS as error:
        name = prog or Path(sys.argv[0]).name
        print(f"{name}: error: {_message(error)}", file=sys.stderr)
        return USAGE_EXIT


def _message(error: BaseException) -> str:
    """An error's text on one line (a missing file names its path)."""
    if isinstance(error, OSError) and error.filename is not None:
        text = f"{error.strerror or type(error).__name__}: {error.filename}"
    else:
        text = str(error) or type(error).__name__
    return " ".join(text.split())


def parse_sets(pairs: Sequence[str], option: str = "--set") -> dict[str, Any]:
    """``key=value`` pairs (values in YAML syntax) into a mapping, e.g. of perturbations."""
    values: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"{option} expects key=value, got {pair!r}")
        try:
            values[key.strip()] = yaml.safe_load(raw)
        except yaml.YAMLError as error:
            raise UsageError(f"{option} {key.strip()}: the value {raw!r} is not YAML ({' '.join(str(error).split())})"
                             ) from error
    return values


def progress_bar(total: int, desc: str, unit: str) -> tqdm:
    """A tqdm bar on a terminal; none when stderr is a file or a pipe (a log gets lines, not carriage returns)."""
    return tqdm(total=total, desc=desc, unit=unit, disable=None, dynamic_ncols=True)
