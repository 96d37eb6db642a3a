"""kernel_cache.sync: numba's cache files are dropped when any kernel module's source
changes (numba itself tracks only each function's own file), and only then."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from vicsek_env.core import kernel_cache
from vicsek_env.core.kernel_cache import KERNEL_MODULES, PACKAGE_ROOT, STAMP, sync

MODULES = ("core/a.py", "control/b.py")


def _sources(root: Path) -> None:
    """Two kernel modules and a bystander module."""
    for rel in (*MODULES, "core/other.py"):
        src = root / rel
        src.parent.mkdir(parents=True, exist_ok=True)
        src.write_text("x = 1\n")


def _caches(root: Path) -> dict[str, Path]:
    """Numba cache files and a .pyc beside each module (as numba and Python write them)."""
    files = {}
    for rel in (*MODULES, "core/other.py"):
        src = root / rel
        cache = src.parent / "__pycache__"
        cache.mkdir(exist_ok=True)
        for name in (f"{src.stem}.kernel-12.py311.nbi", f"{src.stem}.kernel-12.py311.1.nbc",
                     f"{src.stem}.cpython-311.pyc"):
            (cache / name).write_bytes(b"cached")
            files[f"{rel}:{name}"] = cache / name
    return files


def _ours(files: dict[str, Path]) -> set[str]:
    return {k for k in files if k.split(":")[0] in MODULES and k.endswith((".nbi", ".nbc"))}


def _left(files: dict[str, Path]) -> set[str]:
    return {k for k, p in files.items() if p.exists()}


def test_every_module_with_cached_kernels_is_listed():
    cached = set()
    for path in PACKAGE_ROOT.rglob("*.py"):
        if re.search(r"^@(numba\.)?njit\([^)]*cache\s*=\s*True", path.read_text(), re.M):
            cached.add(path.relative_to(PACKAGE_ROOT).as_posix())
    assert cached == set(KERNEL_MODULES)


def test_sync_drops_the_caches_when_a_source_changes_and_only_then(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    _sources(tmp_path)
    files = _caches(tmp_path)
    # No fingerprint recorded: the caches may predate it, so they go.
    assert sync(tmp_path, MODULES) == len(_ours(files)) == 4
    assert _left(files) == set(files) - _ours(files)
    assert (tmp_path / STAMP).read_text() == kernel_cache.fingerprint(tmp_path, MODULES)
    # numba writes new caches; the sources are unchanged: nothing goes, run after run.
    files = _caches(tmp_path)
    assert sync(tmp_path, MODULES) == 0 and sync(tmp_path, MODULES) == 0
    assert _left(files) == set(files)
    # An edit of one kernel module drops the caches of all of them (either may hold the
    # other's code), never the .pyc files or a bystander's.
    (tmp_path / "control/b.py").write_text("x = 2  # edited\n")
    assert sync(tmp_path, MODULES) == 4
    assert _left(files) == set(files) - _ours(files)
    # A module restored with the same size but another time counts as an edit too.
    files = _caches(tmp_path)
    st = (tmp_path / "core/a.py").stat()
    os.utime(tmp_path / "core/a.py", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert sync(tmp_path, MODULES) == 4


def test_sync_leaves_a_user_cache_dir_alone(tmp_path, monkeypatch):
    _sources(tmp_path)
    files = _caches(tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert sync(tmp_path, MODULES) == 0
    assert _left(files) == set(files)
    assert not (tmp_path / STAMP).exists()


def test_sync_survives_a_folder_it_cannot_write(tmp_path, monkeypatch):
    """Every removal and the stamp's write failing (a read-only install) is no error."""
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    _sources(tmp_path)
    files = _caches(tmp_path)

    def refuse(*a, **k):
        raise PermissionError("read-only")

    monkeypatch.setattr(Path, "unlink", refuse)
    monkeypatch.setattr(os, "replace", refuse)
    assert sync(tmp_path, MODULES) == 0
    assert _left(files) == set(files)
    assert not (tmp_path / STAMP).exists()


def test_the_package_records_its_fingerprint_on_import():
    """Importing the package ran ``sync`` on its own folders (where numba caches unless
    ``NUMBA_CACHE_DIR`` says otherwise)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        pytest.skip("numba caches elsewhere")
    assert (PACKAGE_ROOT / STAMP).read_text() == kernel_cache.fingerprint()
