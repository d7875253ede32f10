"""numba's ``njit`` when numba is installed, else a stand-in that leaves the functions plain Python.

The QP agent's kernels (:mod:`agents.qp.cup_kernels`, :mod:`agents.qp.step_kernels`) are
written once, in the subset of Python numba compiles; without numba they run as they are
(slowly), and :data:`COMPILED` says which. :func:`guard_cache` keeps a cached kernel from running the old
code of a module it calls into.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

try:
    from numba import njit

    COMPILED = True
except ImportError:  # pragma: no cover - exercised only where numba is absent
    COMPILED = False

    def njit(*args: Any, **kwargs: Any) -> Any:
        """Stand-in for ``numba.njit``: the functions stay plain Python."""
        if args and callable(args[0]):
            return args[0]
        return lambda function: function


Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def guard_cache(module_name: str, *dependencies: ModuleType) -> None:
    """Forget the cached machine code of ``module_name``'s kernels when a module they call into has changed.

    numba keys a cached kernel on its own file's time stamp alone: a kernel that calls (and inlines) kernels or
    constants of ``dependencies`` would keep running their old code after an edit there, silently. So the
    sources of the module and of its dependencies are hashed into a stamp beside the cache; when the stamp
    differs (or is missing) the module's cached kernels are flushed, and numba compiles them again at their first
    call. Call it at the end of the module, before any kernel of it runs.
    """
    if not COMPILED:
        return
    from numba.core.caching import Cache

    module = sys.modules[module_name]
    digest = hashlib.sha256()
    for source in (module, *dependencies):
        digest.update(Path(str(source.__file__)).read_bytes())
    stamp = digest.hexdigest()
    caches = [cache for value in vars(module).values()
              if isinstance(cache := getattr(value, "_cache", None), Cache)]
    stamps = {Path(cache.cache_path) / f"{module_name}.sources.sha256" for cache in caches}
    if all(_read(path) == stamp for path in stamps):
        return
    for cache in caches:
        cache.flush()
    for path in stamps:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(stamp)
        except OSError:  # a read-only cache: flushed again at the next import, correct if slower
            pass


def _read(path: Path) -> str | None:
    try:
        return path.read_text()
    except OSError:
        return None
