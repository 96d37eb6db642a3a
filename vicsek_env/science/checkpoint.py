"""Crash-safe files of long runs: atomic writes, deterministic ``.npz`` files, checkpoints.

A checkpoint directory holds

* ``state.npz``: the run's settings (``key_json``), the time ``t`` reached, the model state
  (positions, headings, radii) and the generator's ``bit_generator.state`` (as JSON), and the
  list of record segments that belong to it;
* ``seg_<t1>.npz``: the records (phi, d_theta, components, snapshots) of the times in
  ``(t0, t1]`` of one checkpoint interval (the first segment, ``seg_000000000000.npz``, holds
  the initial time 0).

Every file is written to a temporary name in the same directory, flushed, ``fsync``-ed and
renamed over the target with ``os.replace`` (atomic on POSIX), and the directory is fsync-ed:
a process killed at any moment leaves either the old file or the new one, never half of
one. A segment is written *before* the state that lists it, so a kill between the two leaves
a segment past the checkpoint, which ``load_checkpoint`` ignores and the resumed run rewrites.

``.npz`` files written here are byte-for-byte deterministic (fixed zip timestamps, fixed
member order), so two runs that compute the same arrays write identical files.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CheckpointMismatch",
    "Checkpoint",
    "atomic_write_npz",
    "write_npz_bytes_deterministic",
    "save_checkpoint",
    "load_checkpoint",
    "check_compatible",
    "write_segment",
    "read_segments",
    "clear_checkpoint_dir",
    "rng_from_state",
    "STATE_FILE",
]

STATE_FILE = "state.npz"
_SEG_PREFIX = "seg_"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest zip date: no wall clock in the bytes


class CheckpointMismatch(ValueError):
    """A resume was asked with settings that differ from the checkpoint's."""


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def write_npz_bytes_deterministic(fileobj, arrays: dict[str, np.ndarray],
                                  compresslevel: int = 1) -> None:
    """Write ``arrays`` as an ``.npz`` (readable by ``np.load``) with no timestamps in it."""
    with zipfile.ZipFile(fileobj, "w", compression=zipfile.ZIP_DEFLATED,
                         compresslevel=compresslevel, allowZip64=True) as zf:
        for name in arrays:
            arr = np.asanyarray(arrays[name])
            if arr.dtype.hasobject:
                raise ValueError(f"array {name!r} has dtype object: not storable without pickle")
            info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, arr, allow_pickle=False)


def atomic_write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` to ``path`` atomically (tmp file + fsync + os.replace + dir fsync)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write_npz_bytes_deterministic(f, arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    _fsync_dir(path.parent)
    return path


def rng_from_state(state: dict) -> np.random.Generator:
    """Rebuild a Generator from ``rng.bit_generator.state`` (e.g. PCG64's dict)."""
    name = state.get("bit_generator")
    bg_cls = getattr(np.random, str(name), None)
    if bg_cls is None or not isinstance(bg_cls, type):
        raise ValueError(f"bit_generator = {name!r} is invalid: not a numpy bit generator")
    bg = bg_cls()
    bg.state = state
    return np.random.Generator(bg)


@dataclass
class Checkpoint:
    """Everything a run needs to continue: settings, time, state and generator state."""

    key: dict[str, Any]
    t: int
    positions: np.ndarray  # (B, n, 2)
    headings: np.ndarray  # (B, n)
    radii: np.ndarray  # (B, n)
    rng_state: dict
    segments: list[int]  # end times t1 of the segments 0 ... t, ascending

    def rng(self) -> np.random.Generator:
        return rng_from_state(self.rng_state)


def save_checkpoint(directory: str | os.PathLike, ckpt: Checkpoint) -> Path:
    """Atomically replace ``directory/state.npz`` with ``ckpt``."""
    return atomic_write_npz(Path(directory) / STATE_FILE, {
        "key_json": np.array(json.dumps(ckpt.key, sort_keys=True)),
        "t": np.array(ckpt.t, dtype=np.int64),
        "positions": ckpt.positions,
        "headings": ckpt.headings,
        "radii": ckpt.radii,
        "rng_state_json": np.array(json.dumps(ckpt.rng_state, sort_keys=True)),
        "segments": np.asarray(ckpt.segments, dtype=np.int64),
    })


def _segment_path(directory: Path, t1: int) -> Path:
    return directory / f"{_SEG_PREFIX}{t1:012d}.npz"


def load_checkpoint(directory: str | os.PathLike) -> Checkpoint | None:
    """The checkpoint in ``directory``, or None when there is none (a fresh run).

    Segments written after the checkpoint (a kill between a segment and its state) are
    deleted, so the resumed run rewrites them from the same generator state.
    """
    directory = Path(directory)
    path = directory / STATE_FILE
    if not path.exists():
        return None
    with np.load(path, allow_pickle=False) as z:
        ckpt = Checkpoint(
            key=json.loads(str(z["key_json"])),
            t=int(z["t"]),
            positions=z["positions"].copy(),
            headings=z["headings"].copy(),
            radii=z["radii"].copy(),
            rng_state=json.loads(str(z["rng_state_json"])),
            segments=[int(s) for s in z["segments"]],
        )
    for seg in directory.glob(f"{_SEG_PREFIX}*.npz"):
        if int(seg.stem[len(_SEG_PREFIX):]) > ckpt.t:
            seg.unlink()
    missing = [s for s in ckpt.segments if not _segment_path(directory, s).exists()]
    if missing:
        raise ValueError(
            f"checkpoint {path} lists record segments {missing[:3]} that are missing: "
            "the directory was altered; delete it to start afresh"
        )
    return ckpt


def check_compatible(saved: dict[str, Any], wanted: dict[str, Any], where: str = "") -> None:
    """Raise ``CheckpointMismatch`` naming every setting that differs."""
    diffs = []
    for k in sorted(set(saved) | set(wanted)):
        if saved.get(k) != wanted.get(k):
            diffs.append(f"{k}: checkpoint has {saved.get(k)!r}, this run has {wanted.get(k)!r}")
    if diffs:
        raise CheckpointMismatch(
            f"cannot resume from {where or 'the checkpoint'}: it was written with different "
            "settings (" + "; ".join(diffs) + "). Rerun with the checkpoint's settings, or "
            "without --resume (or with another --checkpoint directory) to start afresh."
        )


def write_segment(directory: str | os.PathLike, t1: int, arrays: dict[str, np.ndarray]) -> Path:
    """Atomically write the records of one checkpoint interval ending at time ``t1``."""
    return atomic_write_npz(_segment_path(Path(directory), t1), arrays)


def read_segments(directory: str | os.PathLike, ends: list[int]) -> list[dict[str, np.ndarray]]:
    """Load the segments with the given end times, in order."""
    out = []
    for t1 in ends:
        with np.load(_segment_path(Path(directory), t1), allow_pickle=False) as z:
            out.append({k: z[k] for k in z.files})
    return out


def clear_checkpoint_dir(directory: str | os.PathLike) -> None:
    """Remove a previous run's state and segments (only the files this module writes)."""
    directory = Path(directory)
    if not directory.exists():
        return
    for p in [directory / STATE_FILE, *directory.glob(f"{_SEG_PREFIX}*.npz")]:
        if p.exists():
            p.unlink()
