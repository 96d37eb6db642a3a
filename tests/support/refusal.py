"""The shared check of the bad-argument tests: a refusal is exit 2 with one stderr line."""

from __future__ import annotations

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
