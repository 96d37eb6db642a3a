"""The shared helper of the thread tests: a call on a given number of numba threads."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

T = TypeVar("T")


def with_threads(k: int, fn: Callable[[], T]) -> T:
    """``fn()`` on min(k, NUMBA_NUM_THREADS) threads, the old count restored after."""
    old = numba.get_num_threads()
    numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))
    try:
        return fn()
    finally:
        numba.set_num_threads(old)
