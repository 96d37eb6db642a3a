"""Input checks shared by the parameter object, the core and the env.

Every failure is a ``ValueError`` whose message names the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = [
    "check_positive_finite",
    "check_nonneg_finite",
    "check_int",
    "check_array",
    "check_seed",
    "plain_numbers",
    "check_mask",
]


def plain_numbers(obj: Any) -> None:
    """Store a frozen dataclass's numpy scalar fields as Python bool / int / float, before
    its checks: a fixed-width int would overflow later shape arithmetic (n = np.int8(100)
    makes n * obs_dim negative) and ``json`` writes none of them."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, np.bool_):
            object.__setattr__(obj, f.name, bool(value))
        elif isinstance(value, np.integer):
            object.__setattr__(obj, f.name, int(value))
        elif isinstance(value, np.floating):
            object.__setattr__(obj, f.name, float(value))


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def check_positive_finite(field: str, value: Any, allowed: str = "a finite number > 0") -> None:
    if not _is_real(value) or not math.isfinite(float(value)) or float(value) <= 0:
        raise ValueError(f"{field} = {value!r} is invalid: must be {allowed}")


def check_nonneg_finite(field: str, value: Any, allowed: str = "a finite number >= 0") -> None:
    if not _is_real(value) or not math.isfinite(float(value)) or float(value) < 0:
        raise ValueError(f"{field} = {value!r} is invalid: must be {allowed}")


def check_int(field: str, value: Any, minimum: int, allowed: str | None = None) -> None:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
        raise ValueError(
            f"{field} = {value!r} is invalid: must be {allowed or f'an integer >= {minimum}'}"
        )


def check_array(
    field: str,
    value: Any,
    shape: tuple[int | None, ...],
    *,
    finite: bool = True,
) -> np.ndarray:
    """Return ``value`` as a float64 array of ``shape`` (None = any size), or raise. The
    entries must be real numbers (ints or floats, numpy's too): bools, strings, complex
    numbers and other objects are refused, not cast."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field} is invalid: cannot be read as a float array ({exc})") from None
    # numpy casts a bool or str among numbers silently ((1.0, True) is float64): a list or
    # tuple is checked entry by entry, an array by its dtype
    if raw.size and (raw.dtype.kind not in "iuf" or not isinstance(value, np.ndarray)):
        try:
            obj = raw if raw.dtype.kind == "O" else np.asarray(value, dtype=object)
        except (TypeError, ValueError):  # pragma: no cover - raw was read
            obj = raw.astype(object)
        if obj.shape != raw.shape:  # pragma: no cover
            obj = raw.astype(object)
        flat = obj.reshape(-1)
        i = next((k for k, x in enumerate(flat) if not _is_real(x)), None)
        if i is not None:
            where = tuple(int(j) for j in np.unravel_index(i, raw.shape))
            bad = flat[i].item() if isinstance(flat[i], np.generic) else flat[i]
            raise ValueError(f"{field} contains {bad!r} at index {where}: all entries must be "
                             "real numbers (int or float, not bool or str)")
    try:
        arr = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{field} is invalid: cannot be read as a float array ({exc})") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{field} has shape {arr.shape}: expected {want}")
    if finite and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"{field} contains {float(arr[tuple(bad)])!r} at index {tuple(int(i) for i in bad)}: "
            "all entries must be finite"
        )
    return arr


def check_mask(field: str, value: Any, B: int) -> np.ndarray:
    """A (B,) bool mask (an array or a list of bools; not ints, which numpy would cast), as
    a new bool array, or a ValueError naming the field."""
    arr = None
    if isinstance(value, (np.ndarray, list, tuple)):
        try:
            arr = np.array(value)
        except (TypeError, ValueError):
            arr = None
    if arr is None or arr.dtype != np.bool_ or arr.shape != (B,):
        got = f"dtype {arr.dtype}, shape {arr.shape}" if arr is not None else repr(value)
        raise ValueError(f"{field} is invalid ({got}): must be a bool mask of shape ({B},), "
                         "one entry per copy")
    return arr


def check_seed(field: str, value: Any) -> int:
    """A seed as ``numpy.random.SeedSequence`` takes it: an integer >= 0 of any size (a
    Python or numpy int; not a bool, not a float). Returns it as a Python int."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{field} = {value!r} is invalid: must be an integer >= 0 (any size) "
                         "or None")
    return int(value)
