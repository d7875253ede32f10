"""Where a committed result came from: the commit, the checkout's state and the configs, taken at the start.

A number that does not reproduce is not a result: every suite and study records, before
it runs anything, the commit it runs at, whether the checkout had uncommitted changes
(and what they were), the command and a hash of the resolved configs, so that a reader
can check out that commit and run that command again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

#: The checkout this package lives in (not a checkout when installed from a wheel).
REPO_ROOT = Path(__file__).resolve().parents[2]


class DirtyTreeError(RuntimeError):
    """The checkout has uncommitted or untracked files and the run was not told to go on anyway."""


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, check=True).stdout


def checkout_state(allow_dirty: bool = False) -> dict[str, Any]:
    """The commit and the state of the whole checkout, checked before any run.

    Raises:
        DirtyTreeError: the checkout has uncommitted changes or untracked (not ignored)
            files, or is no git checkout, and ``allow_dirty`` is False. With
            ``allow_dirty`` the diff against the commit and the untracked files' hashes
            are recorded instead.
    """
    try:
        commit = _git("rev-parse", "HEAD").strip()
        status = [line for line in _git("status", "--porcelain", "--untracked-files=all").splitlines() if line]
    except (OSError, subprocess.CalledProcessError) as error:
        if not allow_dirty:
            raise DirtyTreeError(f"{REPO_ROOT} is not a git checkout, so the run cannot record its commit: "
                                 "run it from a checkout, or pass --allow-dirty to run unrecorded") from error
        return {"commit": None, "dirty": True, "changed": [], "diff": None, "untracked": {}}
    if status and not allow_dirty:
        shown = ", ".join(line[3:] for line in status[:8]) + (" ..." if len(status) > 8 else "")
        raise DirtyTreeError(f"the checkout has {len(status)} uncommitted or untracked file(s) ({shown}): commit "
                             "them, or pass --allow-dirty to run anyway (the diff is then recorded)")
    record: dict[str, Any] = {"commit": commit, "dirty": bool(status), "changed": [line[3:] for line in status]}
    if status:
        record["diff"] = _git("diff", "HEAD")
        untracked = [line[3:] for line in status if line.startswith("??")]
        record["untracked"] = {name: hashlib.sha256((REPO_ROOT / name).read_bytes()).hexdigest()
                               for name in untracked if (REPO_ROOT / name).is_file()}
    return record


def plain(value: Any) -> Any:
    """A config as JSON-able data: dataclasses as dicts, tuples as lists, paths as strings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return plain(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def config_hash(configs: Any) -> str:
    """SHA-256 of the configs as canonical JSON."""
    return hashlib.sha256(json.dumps(plain(configs), sort_keys=True).encode()).hexdigest()


def run_record(configs: dict[str, Any], allow_dirty: bool = True, argv: list[str] | None = None) -> dict[str, Any]:
    """What a run records at its start: commit, checkout state, command, time, the resolved configs and their hash.

    A dirty checkout is recorded (its diff included), not refused, unless ``allow_dirty`` is False.
    """
    state = checkout_state(allow_dirty)
    return {**state, "command": list(sys.argv if argv is None else argv),
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "configs": plain(configs),
            "config_hash": config_hash(configs)}
