"""numba's cache and the kernels that call into other modules (:func:`agents.qp.jit.guard_cache`).

numba keys a cached kernel on its own file alone, so a kernel calling another module's kept that module's old
code after an edit there (``docs/qp_speed.md``). A throwaway package in ``tmp_path`` shows the trap without the
guard and its cure with it, each import in a fresh interpreter, as a checkout meets it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

HELPER = "from agents.qp.jit import njit\n\n\n@njit\ndef step(x):\n    return x + {increment}\n"
KERNEL = """import sys

from agents.qp import jit
from kernels_pkg import helper


@jit.njit(cache=True)
def kernel(x):
    return helper.step(x)


{guard}
"""


def _package(root: Path, guarded: bool) -> Path:
    package = root / "kernels_pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "helper.py").write_text(HELPER.format(increment=1))
    guard = "jit.guard_cache(__name__, helper)" if guarded else ""
    (package / "kernel.py").write_text(KERNEL.format(guard=guard))
    return package


def _call(root: Path) -> int:
    """kernel(1) in a fresh interpreter (the cache beside the package's sources)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([str(root), str(Path(__file__).resolve().parents[1])])
    out = subprocess.run([sys.executable, "-c", "from kernels_pkg.kernel import kernel; print(kernel(1))"],
                         env=env, capture_output=True, text=True, check=True, timeout=300)
    return int(out.stdout.split()[-1])


def _edit_helper(package: Path) -> None:
    helper = package / "helper.py"
    before = helper.stat().st_mtime_ns
    helper.write_text(HELPER.format(increment=2))
    os.utime(helper, ns=(before + 10**9, before + 10**9))


@pytest.mark.parametrize("guarded", [False, True])
def test_an_edit_in_a_called_module_reaches_the_cached_kernel_only_with_the_guard(tmp_path: Path,
                                                                                  guarded: bool) -> None:
    package = _package(tmp_path, guarded)
    assert _call(tmp_path) == 2
    assert list((package / "__pycache__").glob("kernel.kernel-*.nbi")), "the kernel was cached"
    _edit_helper(package)
    if guarded:
        assert _call(tmp_path) == 3, "the guard flushed the kernel compiled with the old helper"
        assert _call(tmp_path) == 3, "and the kernel compiled again is cached and loaded as usual"
    else:
        assert _call(tmp_path) == 2, "numba's own cache keeps the old helper inlined (the trap the guard closes)"
