"""Numba's on-disk kernel cache, keyed on every kernel source.

numba keys a cached function on its own file only: the file's content hash, taken when the
function is decorated. Code compiled in from another file is not tracked: an ``inline``
helper, or a callee numba links in (``_kernels._sums_block`` inside the engine's
``_cells_observe``). So after an edit to ``core/_kernels.py`` the engine's cached kernels
still ran the old code, until ``control/engine.py`` itself changed.

``seal(globals())``, the last line of each module with cached kernels (``KERNEL_MODULES``),
adds one key to each of its kernels' cache stamps: the SHA-256 of all those modules'
sources. numba keeps that stamp in the cache index, so a cache written under other sources
is not loaded, wherever numba caches (the package's ``__pycache__``, ``NUMBA_CACHE_DIR``,
the user-wide folder). The key is read once per process, at the first ``seal``:
- A process that imported the kernels before an edit compiles the old code and writes it
  under the old key. Other processes do not load it.
- A module imported after the sources changed under a running process would compile new
  code under the old key. Its kernels are not cached in that process (numba's
  ``NullCache``).

Cost: the sources are read and hashed once per process (about 160 kB), and their sizes and
modification times are compared at each ``seal``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["KERNEL_MODULES", "STAMP_TAG", "KernelSources", "PACKAGE_SOURCES", "seal"]

#: Every module with ``@njit(cache=True)`` kernels, relative to the package root; any of
#: them may compile in code of the others (``tests/core/test_kernel_cache.py`` checks the
#: list against the sources).
KERNEL_MODULES = ("core/_kernels.py", "core/_trig.py", "core/metrics.py",
                  "control/engine.py", "control/observations.py", "control/actions.py",
                  "science/events.py")
#: The first item of a sealed stamp: (STAMP_TAG, sources' SHA-256, numba's own stamp).
STAMP_TAG = "vicsek_env kernel sources"


@dataclass
class KernelSources:
    """The kernel modules of one package (``root``: its folder): their key, read once."""

    root: Path
    modules: tuple[str, ...]
    _key: str | None = field(default=None, init=False)
    _seen: tuple | None = field(default=None, init=False)

    def stat(self) -> tuple:
        """(path, size, mtime in ns) per module: what an edit changes."""
        out = []
        for rel in self.modules:
            try:
                st = (self.root / rel).stat()
                out.append((rel, st.st_size, st.st_mtime_ns))
            except OSError:
                out.append((rel, None, None))
        return tuple(out)

    def key(self) -> str:
        """The SHA-256 of all the modules' sources, as read at this process's first call."""
        if self._key is None:
            self._seen = self.stat()
            h = hashlib.sha256()
            for rel in self.modules:
                try:
                    data = (self.root / rel).read_bytes()
                except OSError:
                    data = b"<missing>"
                h.update(rel.encode() + b"\0" + str(len(data)).encode() + b"\0" + data)
            self._key = h.hexdigest()
        return self._key

    def changed(self) -> bool:
        """Whether a module changed since ``key()`` read them."""
        self.key()
        return self.stat() != self._seen


#: This package's kernel modules.
PACKAGE_SOURCES = KernelSources(Path(__file__).resolve().parent.parent, KERNEL_MODULES)


def seal(namespace: dict[str, Any], sources: KernelSources = PACKAGE_SOURCES) -> int:
    """Key the cache of every cached kernel defined in ``namespace`` (a module's
    ``globals()``, called after its last kernel) on ``sources.key()``. If the sources
    changed since the key was read, turn their caching off instead. Returns how many
    kernels were sealed or turned off. Kernels imported from another module are left to
    that module's own call. A numba without these internals is left as it is."""
    try:
        from numba.core.caching import NullCache
    except ImportError:
        return 0
    module = namespace.get("__name__")
    key = sources.key()
    stale = sources.changed()
    count = 0
    for obj in list(namespace.values()):
        func = getattr(obj, "py_func", None)
        cache = getattr(obj, "_cache", None)
        cfile = getattr(cache, "_cache_file", None)
        if (func is None or getattr(func, "__module__", None) != module
                or not hasattr(cfile, "_source_stamp")):
            continue
        stamp = cfile._source_stamp
        if isinstance(stamp, tuple) and stamp[:1] == (STAMP_TAG,):
            continue  # sealed already
        if stale:
            obj._cache = NullCache()
        else:
            cfile._source_stamp = (STAMP_TAG, key, stamp)
        count += 1
    return count
