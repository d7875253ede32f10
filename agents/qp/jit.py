"""numba's ``njit`` when numba is installed, else a stand-in that leaves the functions plain Python.

The QP agent's kernels (:mod:`agents.qp.cup_kernels`, :mod:`agents.qp.step_kernels`) are
written once, in the subset of Python numba compiles; without numba they run as they are
(slowly), and :data:`COMPILED` says which.
"""

from __future__ import annotations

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
