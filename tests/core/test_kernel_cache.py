"""kernel_cache.seal: every cached kernel's stamp carries the hash of all kernel sources, so
a cache written under other sources is never loaded, even when a process that imported the
old sources writes it last (numba itself tracks only each function's own file)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from vicsek_env.core import kernel_cache
from vicsek_env.core.kernel_cache import KERNEL_MODULES, PACKAGE_SOURCES, STAMP_TAG

ROOT = PACKAGE_SOURCES.root
REPO = ROOT.parent
DECORATOR = re.compile(r"^@(numba\.)?njit\([^)]*cache\s*=\s*True", re.M)


def test_every_module_with_cached_kernels_is_listed_and_sealed_last():
    cached = {p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.py")
              if DECORATOR.search(p.read_text())}
    assert cached == set(KERNEL_MODULES)
    for rel in KERNEL_MODULES:
        text = (ROOT / rel).read_text()
        assert text.rstrip().splitlines()[-1] == "kernel_cache.seal(globals())", rel
        assert text.rindex("kernel_cache.seal(globals())") > max(
            m.start() for m in DECORATOR.finditer(text)), rel


def test_every_cached_kernel_is_keyed_on_all_sources():
    import importlib

    key = PACKAGE_SOURCES.key()
    count = 0
    for rel in KERNEL_MODULES:
        mod = importlib.import_module("vicsek_env." + rel[:-3].replace("/", "."))
        for obj in vars(mod).values():
            if getattr(getattr(obj, "py_func", None), "__module__", None) != mod.__name__:
                continue
            stamp = obj._cache._cache_file._source_stamp
            assert stamp[:2] == (STAMP_TAG, key), (rel, obj)
            count += 1
    assert count > 50
    assert kernel_cache.seal(vars(mod)) == 0  # sealed once only


# A two-module package: b's cached kernel inlines a's helper (a file numba does not track).
A = """\
from numba import njit


@njit(inline="always")
def helper(x):
    return x + {add}
"""
SRCS = """\
from pathlib import Path

from vicsek_env.core.kernel_cache import KernelSources

S = KernelSources(Path(__file__).parent, ("a.py", "b.py", "srcs.py"))
"""
B = """\
from numba import njit

import a
from srcs import S
from vicsek_env.core.kernel_cache import seal


@njit(cache=True)
def kern(x):
    return a.helper(x)


seal(globals(), S)
"""


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text(A.format(add=1))
    (pkg / "srcs.py").write_text(SRCS)
    (pkg / "b.py").write_text(B)
    return pkg


def _env(pkg: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([str(pkg), str(REPO)])
    return env


def _run(pkg: Path, code: str) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=pkg, env=_env(pkg),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


class _OldProcess:
    """A process that imported the package's old sources and calls ``b.kern(1)`` only
    when told (``run``), after the test has edited them."""

    def __init__(self, pkg: Path, tmp: Path) -> None:
        self.ready, self.go = tmp / "ready", tmp / "go"
        self.proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
            import os, time
            import b
            open({str(self.ready)!r}, "w").close()
            while not os.path.exists({str(self.go)!r}):
                time.sleep(0.02)
            print(b.kern(1))
            """)], cwd=pkg, env=_env(pkg), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        deadline = time.monotonic() + 120
        while not self.ready.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise AssertionError(self.proc.communicate()[1])
            time.sleep(0.02)

    def run(self) -> str:
        self.go.touch()
        out, err = self.proc.communicate(timeout=300)
        assert self.proc.returncode == 0, err
        return out.strip()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()


def test_a_process_with_the_old_sources_cannot_leave_its_kernels_to_the_next(tmp_path):
    pkg = _package(tmp_path)
    old = _OldProcess(pkg, tmp_path)
    try:
        (pkg / "a.py").write_text(A.format(add=100))
        assert old.run() == "2"  # its own (old) code, compiled and cached after the edit
    finally:
        old.kill()
    # The next process loads nothing of the old one's: the new code, then from its cache.
    assert _run(pkg, "import b; print(b.kern(1))") == "101"
    assert _run(pkg, "import b; print(type(b.kern._cache).__name__, b.kern(1))") == \
        "FunctionCache 101"


def test_a_process_with_the_old_sources_loads_no_kernel_of_the_new(tmp_path):
    pkg = _package(tmp_path)
    old = _OldProcess(pkg, tmp_path)
    try:
        (pkg / "a.py").write_text(A.format(add=100))
        assert _run(pkg, "import b; print(b.kern(1))") == "101"  # cached under the new key
        assert old.run() == "2"  # compiled from what it imported, not loaded
    finally:
        old.kill()


def test_kernels_imported_after_the_sources_changed_are_not_cached(tmp_path):
    pkg = _package(tmp_path)
    out = _run(pkg, f"""
        import srcs
        srcs.S.key()  # this process reads the sources here
        with open({str(pkg / 'a.py')!r}, "w") as f:
            f.write({A.format(add=100)!r})
        import b  # compiled from the new a under the old key: must not be cached
        print(type(b.kern._cache).__name__, b.kern(1))
        """)
    assert out == "NullCache 101"
    assert _run(pkg, "import b; print(type(b.kern._cache).__name__, b.kern(1))") == \
        "FunctionCache 101"
