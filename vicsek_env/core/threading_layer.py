"""Threads: numba's tbb layer made loadable, and whether other jobs hold the cores.

``preload_tbb``: make numba's tbb threading layer loadable when the ``tbb`` wheel came from
pip.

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

``cores_crowded``: whether more runnable tasks than the free cores come from other
processes (Linux ``/proc``). A parallel call waits for its slowest thread, so the callers
whose calls have many barriers (the engine's ``ThreadChoice``, one copy's stages in
``core.dynamics.run_steps``) stay serial then.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["CROWD_CHECK_S", "CrowdReading", "cores_crowded", "preload_tbb"]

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


def _own_running() -> int:
    """This process's runnable threads (Linux ``/proc/self/task``; the caller among them):
    a pool's worker still spinning after a parallel call is one, and is not foreign load."""
    count = 0
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return 1
    for tid in tasks:
        try:
            with open(f"/proc/self/task/{tid}/stat", "rb") as f:
                # The state follows the ")" that closes the thread's name.
                count += f.read().rsplit(b")", 1)[1].split()[0] == b"R"
        except (OSError, IndexError):
            continue
    return max(count, 1)


def cores_crowded(threads: int) -> bool:
    """Whether other jobs hold the cores that ``threads`` threads of this process need now:
    more runnable tasks outside this process than ``os.cpu_count() - threads`` (the
    instant count of Linux's ``/proc/loadavg`` less this process's runnable threads; False
    where it cannot be read). A parallel call waits for its slowest thread, so a worker
    without a core costs the call a time slice."""
    try:
        with open("/proc/loadavg", "rb") as f:
            running = int(f.read().split()[3].split(b"/")[0])
    except (OSError, ValueError, IndexError):
        return False
    room = (os.cpu_count() or 1) - threads
    # The caller is one of the runnable tasks; count the others only when there are many.
    return running - 1 > room and running - _own_running() > room


#: Seconds for which a ``CrowdReading`` holds (a reading of ``cores_crowded`` costs about
#: 40 us; a step that splits its copy is some hundred).
CROWD_CHECK_S = 0.05


class CrowdReading:
    """A reading of ``crowded(threads)`` (``cores_crowded``) taken again only after
    ``CROWD_CHECK_S`` seconds: for the callers that ask before every step whether to split
    it (the engine's ``ThreadChoice`` in its default mode, ``core.dynamics.threaded_form``),
    so a split never waits for a core another job holds for longer than that."""

    def __init__(self) -> None:
        self.at = -math.inf  # when the reading was taken
        self.crowded = False

    def __call__(self, threads: int, crowded: Callable[[int], bool]) -> bool:
        now = time.monotonic()
        if now - self.at >= CROWD_CHECK_S:
            self.crowded = crowded(threads)
            self.at = now
        return self.crowded
