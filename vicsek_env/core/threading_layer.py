"""Make numba's tbb threading layer loadable when the ``tbb`` wheel came from pip.

numba picks the first layer that loads: tbb, then omp, then workqueue. Its tbb layer links
``libtbb.so.12`` by name only (no rpath), and pip's ``tbb`` wheel puts that library in
``<prefix>/lib``, which is off the loader's path, so the layer failed to load and numba fell
back to omp. Loading the library by its path first (``RTLD_GLOBAL``) lets the layer's own
``dlopen`` find it by name. Nothing else changes: the layer is still numba's choice
(``NUMBA_THREADING_LAYER`` still overrides it), and the kernels give the same bits on any
layer and any number of threads.

Why tbb: its work stealing keeps a parallel call at about serial speed when another job
holds a core. omp's static schedule makes every call wait for the starved thread: the
engine's per-step call with ``threads=True`` ran at 0.55x of serial under a busy loop on
this project's 2-core machines (``scripts/benchmark.py --threads``).
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

__all__ = ["preload_tbb"]

_LIB = "libtbb.so.12"  # the soname numba's tbbpool extension links


def preload_tbb() -> str | None:
    """Load pip's ``libtbb.so.12`` from this environment's ``lib`` if it is there (Linux
    only). Returns the path loaded, or None. Safe to call more than once."""
    if not sys.platform.startswith("linux"):
        return None
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        path = Path(prefix) / "lib" / _LIB
        if path.is_file():
            try:
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
            except OSError:  # a broken or foreign build: numba falls back to omp as before
                return None
            return str(path)
    return None
