"""The shared check of the bad-argument tests: a refusal is exit 2 with one stderr line."""

from __future__ import annotations

from pathlib import Path

import pytest


def boom(*a, **k):  # pragma: no cover - reached only when validation let a bad value through
    raise AssertionError("work started on a bad argument")


def refused(fn, argv, capsys) -> str:
    """Call ``fn(argv)``: it must exit 2 with one line on stderr; returns that line."""
    with pytest.raises(SystemExit) as exc:
        fn(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def files(folder: Path) -> list[str]:
    """Every path under ``folder``, relative and sorted (a refusal leaves them as they were)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def refused_cleanly(fn, argv, capsys, prog: str, says: str, folder: Path) -> str:
    """``refused``, with the line ``PROG: ...`` saying ``says`` and nothing created or removed
    under ``folder``. Returns the line."""
    before = files(folder)
    line = refused(fn, argv, capsys)
    assert line.startswith(f"{prog}: ") and says in line, line
    assert files(folder) == before
    return line
