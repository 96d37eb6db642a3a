"""Numba's on-disk kernel cache, kept in step with every kernel source.

numba keys a cached function on its own file's modification time and size only. Code it
compiled in from another file is not tracked: an ``inline`` helper, or a callee it linked
in (``_kernels._sums_block`` inside the engine's ``_cells_observe``). So after an edit to
``core/_kernels.py`` the engine's cached kernels still ran the old code, until
``control/engine.py`` itself changed.

``sync()`` runs once, when ``vicsek_env.core`` is imported, before any kernel is called.
It fingerprints every module that holds cached kernels (``KERNEL_MODULES``: size and
modification time of each). When the fingerprint differs from the one recorded beside the
caches (``STAMP``), it removes those modules' cache files, and numba recompiles them on
their first call. Then it records the new fingerprint. The cost is a few ``stat`` calls
per import.

What it touches: the package's own ``__pycache__`` folders, the ``.nbi`` / ``.nbc`` files
of those modules only. With ``NUMBA_CACHE_DIR`` set, numba caches elsewhere and nothing is
done. A fresh install or clone has no stale cache and only records the fingerprint.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["KERNEL_MODULES", "STAMP", "fingerprint", "sync"]

#: The package's root folder (``vicsek_env/``).
PACKAGE_ROOT = Path(__file__).resolve().parent.parent
#: Every module with ``@njit(cache=True)`` kernels, relative to the package root; any of
#: them may compile in code of the others (``tests/core/test_kernel_cache.py`` checks the
#: list against the sources).
KERNEL_MODULES = ("core/_kernels.py", "core/_trig.py", "core/metrics.py",
                  "control/engine.py", "control/observations.py", "control/actions.py",
                  "science/events.py")
#: Where the fingerprint of the sources the caches were compiled from is kept.
STAMP = "core/__pycache__/kernel_sources.stamp"
#: The suffixes of numba's cache files (its index, and the compiled code).
CACHE_SUFFIXES = (".nbi", ".nbc")


def fingerprint(root: Path = PACKAGE_ROOT, modules: tuple[str, ...] = KERNEL_MODULES) -> str:
    """One line per module: its path, size and modification time in ns ("missing" when
    it cannot be read)."""
    lines = []
    for rel in modules:
        try:
            st = (root / rel).stat()
        except OSError:
            lines.append(f"{rel} missing")
            continue
        lines.append(f"{rel} {st.st_size} {st.st_mtime_ns}")
    return "\n".join(lines) + "\n"


def _cache_files(root: Path, rel: str) -> list[Path]:
    """The module's numba cache files in its ``__pycache__`` (``stem.qualname-line...``)."""
    src = root / rel
    try:
        entries = list((src.parent / "__pycache__").iterdir())
    except OSError:
        return []
    prefix = src.stem + "."
    return [p for p in entries if p.name.startswith(prefix) and p.suffix in CACHE_SUFFIXES]


def sync(root: Path = PACKAGE_ROOT, modules: tuple[str, ...] = KERNEL_MODULES) -> int:
    """Remove the kernel modules' cache files if their sources changed since the recorded
    fingerprint (or none is recorded), then record the current one. Returns the number of
    files removed. Never raises for a file system error: a folder it cannot write is left
    as it is (numba then caches elsewhere, or not at all)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return 0
    stamp = root / STAMP
    now = fingerprint(root, modules)
    try:
        if stamp.read_text() == now:
            return 0
    except (OSError, UnicodeDecodeError):
        pass
    removed = 0
    for rel in modules:
        for path in _cache_files(root, rel):
            try:
                path.unlink()
                removed += 1
            except OSError:
                pass
    try:
        stamp.parent.mkdir(exist_ok=True)
        # Written whole and renamed over: a process importing at the same time reads the
        # old fingerprint or the new one, never half of one.
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(now)
        os.replace(tmp, stamp)
    except OSError:
        pass
    return removed
