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

Faults. Every segment and the state carry the *run digest* (``run_digest(key)``, a hash of
the run's settings: parameters, seed, batch, strides, dtype), so a file copied from another
run, another seed or another n is refused with a message naming it. ``load_checkpoint``
validates everything before it changes anything: the zip and its CRCs, the members, their
dtypes and shapes, finiteness and ranges (headings in [-pi, pi), periodic positions in
[0, L), radii those of the parameters, phi in [0, 1], d_theta in [0, 2 pi]), the step counter
against the segment list and the generator state. A damaged ``state.npz`` falls back to
``state.prev.npz`` (the previous checkpoint, kept at each save) when that one is good, with a
note on stderr; otherwise ``CheckpointError`` (a ValueError) names the file and the damage.
Segments past the chosen state are deleted only then. ``CheckpointLock`` makes one writer per
directory: an ``flock`` on ``lock`` (the kernel drops it when the holder dies, so a lock left
by a killed run is stale by construction) holding the writer's pid for the message; the
holder removes leftover ``.*.tmp`` files of killed writers.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import socket
import sys
import tempfile
import time
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CheckpointMismatch",
    "CheckpointError",
    "CheckpointBusy",
    "CheckpointLock",
    "run_digest",
    "atomic_write",
    "PREV_FILE",
    "LOCK_FILE",
    "Checkpoint",
    "atomic_write_npz",
    "atomic_write_bytes",
    "write_npz_bytes_deterministic",
    "save_checkpoint",
    "load_checkpoint",
    "check_compatible",
    "write_segment",
    "read_segments",
    "clear_checkpoint_dir",
    "prune",
    "remove_temporaries",
    "validate_segment",
    "rng_from_state",
    "STATE_FILE",
]

STATE_FILE = "state.npz"
PREV_FILE = "state.prev.npz"
LOCK_FILE = "lock"
_SEG_PREFIX = "seg_"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest zip date: no wall clock in the bytes


class CheckpointMismatch(ValueError):
    """A resume was asked with settings that differ from the checkpoint's."""


class CheckpointError(ValueError):
    """A checkpoint file is damaged, edited or belongs to another run (the message names it)."""


class CheckpointBusy(ValueError):
    """Another live process holds the checkpoint directory's lock."""


def run_digest(key: dict[str, Any]) -> str:
    """The digest of a run's settings (hex, 32 characters): stored in every file of its
    checkpoint, so that files of another run are recognised."""
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:32]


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


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Write ``path`` atomically: ``write(f)`` into a tmp file beside it, fsync, os.replace,
    then fsync the directory, so a reader sees the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    _fsync_dir(path.parent)
    return path


def atomic_write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` to ``path`` atomically, as a deterministic ``.npz``."""
    return atomic_write(path, lambda f: write_npz_bytes_deterministic(f, arrays))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(data))


def staging_dir(outdir: Path, prefix: str) -> Path:
    """A fresh folder for a command's output files, beside their final place (so publishing
    them is a rename on one filesystem), else in the temp directory: a run that fails or is
    interrupted leaves the previous complete output as it was."""
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{prefix}-", dir=outdir))
    except OSError:
        return Path(tempfile.mkdtemp(prefix=f"vicsek-{prefix}-"))


def publish(staged: list[Path], stage: Path, outdir: Path, log, prog: str) -> list[Path]:
    """Move the ``staged`` files (in this order) into ``outdir``, each an atomic rename over
    the old one, then remove ``stage``. If that fails, the rest stay in ``stage`` and
    ``log`` says where (``prog``: the command, for the message): nothing finished is lost."""
    moved: list[Path] = []
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        for f in staged:
            dest = outdir / f.name
            os.replace(f, dest)
            moved.append(dest)
        shutil.rmtree(stage, ignore_errors=True)
    except OSError as exc:
        log(f"{prog}: could not write into {str(outdir)!r} ({exc}): the results are in "
            f"{str(stage)!r}")
        moved += [f for f in staged if f.exists()]
    return moved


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
    path: Path | None = None  # the file it was read from

    def rng(self) -> np.random.Generator:
        return rng_from_state(self.rng_state)


def _replace_keeping_previous(directory: Path) -> None:
    """Make ``state.prev.npz`` the current ``state.npz`` (a hard link, else a copy)."""
    cur, prev = directory / STATE_FILE, directory / PREV_FILE
    if not cur.exists():
        return
    tmp = directory / f".{PREV_FILE}.{os.getpid()}.tmp"
    try:
        try:
            os.link(cur, tmp)
        except OSError:
            tmp.write_bytes(cur.read_bytes())
        os.replace(tmp, prev)
    finally:
        if tmp.exists():
            tmp.unlink()


def save_checkpoint(directory: str | os.PathLike, ckpt: Checkpoint) -> Path:
    """Atomically replace ``directory/state.npz`` with ``ckpt``; the one it replaces becomes
    ``state.prev.npz`` (the fallback of a damaged state)."""
    directory = Path(directory)
    arrays = {
        "key_json": np.array(json.dumps(ckpt.key, sort_keys=True)),
        "run_digest": np.array(run_digest(ckpt.key)),
        "t": np.array(ckpt.t, dtype=np.int64),
        "positions": ckpt.positions,
        "headings": ckpt.headings,
        "radii": ckpt.radii,
        "rng_state_json": np.array(json.dumps(ckpt.rng_state, sort_keys=True)),
        "segments": np.asarray(ckpt.segments, dtype=np.int64),
    }
    _replace_keeping_previous(directory)
    return atomic_write_npz(directory / STATE_FILE, arrays)


def _segment_path(directory: Path, t1: int) -> Path:
    return directory / f"{_SEG_PREFIX}{t1:012d}.npz"


_READ_ERRORS = (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error,
                RuntimeError, NotImplementedError)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every member of the .npz at ``path`` (CRCs checked); CheckpointError when damaged."""
    if not path.exists():
        raise CheckpointError(f"{path} is missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]).copy() for k in z.files}
    except _READ_ERRORS as exc:
        raise CheckpointError(f"{path} is damaged ({type(exc).__name__}: {exc})") from None


def _member(arrays: dict, path: Path, name: str, kind: str, ndim: int) -> np.ndarray:
    if name not in arrays:
        raise CheckpointError(f"{path} is damaged: member {name!r} is missing")
    a = arrays[name]
    ok = {"str": a.dtype.kind == "U", "int": a.dtype == np.int64,
          "float": a.dtype.kind == "f", "i32": a.dtype == np.int32}[kind]
    if not ok or a.ndim != ndim:
        raise CheckpointError(f"{path} is damaged: {name} has dtype {a.dtype} and {a.ndim} "
                              f"dimensions, expected {kind} with {ndim}")
    return a


def _params_of(key: dict, path: Path):
    from vicsek_env.core.params import VicsekParams

    try:
        return VicsekParams.from_dict(key["params"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path} is damaged: its parameters are invalid ({exc})") from None


def _check_radii(radii: np.ndarray, params, path: Path) -> None:
    from vicsek_env.core.params import UniformRadius

    r = params.radius
    if isinstance(r, UniformRadius):
        ok = np.all((radii >= r.low) & (radii <= r.high))
    else:
        ok = np.array_equal(radii, np.broadcast_to(np.asarray(r, float), radii.shape))
    if not ok:
        raise CheckpointError(f"{path} is damaged: its radii are not those of its parameters")


def _read_state(path: Path) -> Checkpoint:
    """The validated state file at ``path`` (CheckpointError naming it otherwise)."""
    from vicsek_env.core.dynamics import VicsekState

    z = _read_npz(path)
    try:
        key = json.loads(str(_member(z, path, "key_json", "str", 0)))
        rng_state = json.loads(str(_member(z, path, "rng_state_json", "str", 0)))
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} is damaged: invalid JSON ({exc})") from None
    if not isinstance(key, dict) or not isinstance(rng_state, dict):
        raise CheckpointError(f"{path} is damaged: its settings or generator state are not "
                              "JSON objects")
    digest = str(_member(z, path, "run_digest", "str", 0))
    if digest != run_digest(key):
        raise CheckpointError(f"{path} is damaged: its run digest {digest} does not match its "
                              "settings (edited or copied from another run)")
    t = int(_member(z, path, "t", "int", 0))
    segs = [int(x) for x in _member(z, path, "segments", "int", 1)]
    if not segs or segs[0] != 0 or any(b <= a for a, b in zip(segs, segs[1:])) \
            or segs[-1] != t or t < 0:
        raise CheckpointError(f"{path} is damaged: step counter t = {t} and segments "
                              f"{segs[:3]}...{segs[-2:]} are inconsistent")
    params = _params_of(key, path)
    B, n = key.get("batch"), params.n
    pos = _member(z, path, "positions", "float", 3)
    head = _member(z, path, "headings", "float", 2)
    rad = _member(z, path, "radii", "float", 2)
    if pos.shape != (B, n, 2) or head.shape != (B, n) or rad.shape != (B, n):
        raise CheckpointError(f"{path} is damaged: state shapes {pos.shape}, {head.shape}, "
                              f"{rad.shape} do not match batch = {B}, n = {n}")
    try:
        VicsekState(pos, head, rad).validate(params)
    except ValueError as exc:
        raise CheckpointError(f"{path} is damaged: {exc}") from None
    _check_radii(rad, params, path)
    if rng_state.get("bit_generator") != "PCG64":
        raise CheckpointError(f"{path} is damaged: generator {rng_state.get('bit_generator')!r}"
                              " is not the run's PCG64")
    try:
        rng_from_state(rng_state)
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise CheckpointError(f"{path} is damaged: invalid generator state ({exc})") from None
    return Checkpoint(key, t, pos, head, rad, rng_state, segs, path)


def _expected_rows(t0: int | None, t1: int, k: int) -> int:
    return 1 if t0 is None else t1 // k - t0 // k


def validate_segment(path: Path, arrays: dict[str, np.ndarray], key: dict, t0: int | None,
                     t1: int) -> None:
    """Check one segment of the run ``key`` holding the times (t0, t1] (t0 None: {0})."""
    digest = str(_member(arrays, path, "run_digest", "str", 0))
    if digest != run_digest(key):
        raise CheckpointError(f"{path} belongs to another run (run digest {digest}, this "
                              f"checkpoint's is {run_digest(key)})")
    if int(_member(arrays, path, "t1", "int", 0)) != t1:
        raise CheckpointError(f"{path} is damaged: it says it ends at t = "
                              f"{int(arrays['t1'])}, its name says {t1}")
    B, n = key["batch"], key["params"]["n"]
    dt = np.dtype(key["record_dtype"])
    want: dict[str, tuple] = {}
    rows = _expected_rows(t0, t1, key["record_stride"])
    want["phi"] = want["d_theta"] = (dt, (rows, B))
    if key["components_every"]:
        want["n_components"] = (np.dtype(np.int32), (_expected_rows(t0, t1,
                                                                    key["components_every"]), B))
    if key["snapshot_every"]:
        S = _expected_rows(t0, t1, key["snapshot_every"])
        want["snapshot_t"] = (np.dtype(np.int64), (S,))
        want["snapshot_positions"] = (dt, (S, B, n, 2))
        want["snapshot_headings"] = (dt, (S, B, n))
    extra = set(arrays) - set(want) - {"run_digest", "t1"}
    if extra:
        raise CheckpointError(f"{path} is damaged: unexpected members {sorted(extra)}")
    for name, (dtype, shape) in want.items():
        if name not in arrays:
            raise CheckpointError(f"{path} is damaged: member {name!r} is missing")
        a = arrays[name]
        if a.dtype != dtype or a.shape != shape:
            raise CheckpointError(f"{path} is damaged: {name} is {a.dtype}{a.shape}, expected "
                                  f"{dtype}{shape}")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise CheckpointError(f"{path} is damaged: {name} holds a non-finite value")
    tol = 1e-6
    if np.any(arrays["phi"] < -tol) or np.any(arrays["phi"] > 1 + tol):
        raise CheckpointError(f"{path} is damaged: phi outside [0, 1]")
    if np.any(arrays["d_theta"] < -tol) or np.any(arrays["d_theta"] > 2 * math.pi + tol):
        raise CheckpointError(f"{path} is damaged: d_theta outside [0, 2 pi]")
    if "n_components" in arrays:
        c = arrays["n_components"]
        if np.any(c < 1) or np.any(c > n):
            raise CheckpointError(f"{path} is damaged: n_components outside [1, n]")
    if "snapshot_t" in arrays:
        k = key["snapshot_every"]
        exp = np.array([0] if t0 is None else np.arange(t0 // k + 1, t1 // k + 1) * k, np.int64)
        if not np.array_equal(arrays["snapshot_t"], exp):
            raise CheckpointError(f"{path} is damaged: snapshot_t is not the snapshot times")


def _check_segments(directory: Path, ckpt: Checkpoint) -> None:
    prev = None
    for t1 in ckpt.segments:
        p = _segment_path(directory, t1)
        if not p.exists():
            raise CheckpointError(f"{p} is missing: {ckpt.path} lists it (the directory was "
                                  "altered)")
        validate_segment(p, _read_npz(p), ckpt.key, prev, t1)
        prev = t1


def load_checkpoint(directory: str | os.PathLike, key: dict[str, Any] | None = None,
                    log=None) -> Checkpoint | None:
    """The validated checkpoint in ``directory``, or None when there is none (a fresh run).

    Everything is checked (see the module docstring), nothing is changed: call ``prune``
    once the resume is accepted. With ``key``, a checkpoint of other settings raises
    ``CheckpointMismatch`` naming the file and every difference. A damaged ``state.npz``
    falls back to a good ``state.prev.npz`` (a note goes to ``log``, default stderr); when
    none is good, ``CheckpointError`` names each file and what is wrong with it.
    """
    directory = Path(directory)
    paths = [p for p in (directory / STATE_FILE, directory / PREV_FILE) if p.exists()]
    if not paths:
        return None
    errors = []
    for path in paths:
        try:
            ckpt = _read_state(path)
            if key is not None:
                check_compatible(ckpt.key, key, str(path))
            _check_segments(directory, ckpt)
        except CheckpointError as exc:
            errors.append(str(exc))
            continue
        if errors:
            print(f"vicsek: {errors[0]}; resuming from the previous checkpoint {path} "
                  f"(t = {ckpt.t})", file=log or sys.stderr)
        return ckpt
    raise CheckpointError("no usable checkpoint in " + str(directory) + ": "
                          + "; ".join(errors) + ". Delete the directory (or run without "
                          "--resume) to start afresh")


def prune(directory: str | os.PathLike, ckpt: Checkpoint) -> None:
    """After a resume from ``ckpt`` is accepted: delete the segments past its time (a kill
    between a segment and its state), and set a damaged ``state.npz`` aside as
    ``state.damaged.npz`` when ``ckpt`` is the previous one."""
    directory = Path(directory)
    for seg in directory.glob(f"{_SEG_PREFIX}*.npz"):
        try:
            t1 = int(seg.stem[len(_SEG_PREFIX):])
        except ValueError:
            continue
        if t1 not in ckpt.segments:
            seg.unlink()
    if ckpt.path is not None and ckpt.path.name == PREV_FILE and (directory / STATE_FILE).exists():
        os.replace(directory / STATE_FILE, directory / "state.damaged.npz")


def check_compatible(saved: dict[str, Any], wanted: dict[str, Any], where: str = "") -> None:
    """Raise ``CheckpointMismatch`` naming every setting that differs (nested settings as
    dotted names: ``params.noise.eta``)."""
    diffs: list[str] = []

    def walk(a: Any, b: Any, name: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b), key=str):
                walk(a.get(k), b.get(k), f"{name}.{k}" if name else str(k))
        elif a != b:
            diffs.append(f"{name}: checkpoint has {a!r}, this run has {b!r}")

    walk(saved, wanted, "")
    if diffs:
        raise CheckpointMismatch(
            f"cannot resume from {where or 'the checkpoint'}: it was written with different "
            "settings (" + "; ".join(diffs) + "). Rerun with the checkpoint's settings, or "
            "without --resume (or with another --checkpoint directory) to start afresh."
        )


def write_segment(directory: str | os.PathLike, t1: int, arrays: dict[str, np.ndarray],
                  digest: str | None = None) -> Path:
    """Atomically write the records of one checkpoint interval ending at time ``t1`` (with
    the run digest and ``t1`` in it when ``digest`` is given)."""
    if digest is not None:
        arrays = {**arrays, "run_digest": np.array(digest), "t1": np.array(t1, np.int64)}
    return atomic_write_npz(_segment_path(Path(directory), t1), arrays)


def read_segments(directory: str | os.PathLike, ends: list[int], key: dict | None = None
                  ) -> list[dict[str, np.ndarray]]:
    """Load the segments with the given end times, in order (validated against the run
    ``key`` when given: CheckpointError naming a damaged file)."""
    out = []
    prev = None
    for t1 in ends:
        p = _segment_path(Path(directory), t1)
        arrays = _read_npz(p)
        if key is not None:
            validate_segment(p, arrays, key, prev, t1)
        prev = t1
        out.append(arrays)
    return out


def clear_checkpoint_dir(directory: str | os.PathLike) -> None:
    """Remove a previous run's state and segments (only the files this module writes)."""
    directory = Path(directory)
    if not directory.exists():
        return
    for p in [directory / STATE_FILE, directory / PREV_FILE, directory / "state.damaged.npz",
              *directory.glob(f"{_SEG_PREFIX}*.npz")]:
        if p.exists():
            p.unlink()


def remove_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Delete the ``.*.tmp`` files that killed writers left in ``directory`` (call it only
    while holding its ``CheckpointLock``)."""
    removed = []
    for p in Path(directory).glob(".*.tmp"):
        try:
            p.unlink()
            removed.append(p)
        except FileNotFoundError:  # pragma: no cover
            pass
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - someone else's live process
        return True
    return True


class CheckpointLock:
    """One writer per checkpoint directory: ``with CheckpointLock(d): ...``.

    An exclusive ``flock`` on ``d/lock``, which holds ``pid host time`` of the holder. The
    kernel releases it when the holder exits or is killed, so a lock file left behind is
    stale and simply taken over. Where ``fcntl`` is missing, a lock file whose pid is dead
    (on this host) is stale. A second writer gets ``CheckpointBusy`` naming the holder.
    """

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)
        self.path = self.directory / LOCK_FILE
        self._fd: int | None = None

    def _holder(self) -> str:
        try:
            return self.path.read_text().strip() or "?"
        except OSError:  # pragma: no cover
            return "?"

    def acquire(self) -> CheckpointLock:
        self.directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            fcntl = None
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise CheckpointBusy(
                    f"checkpoint directory {self.directory} is in use by another run "
                    f"(lock {self.path}: pid host time = {self._holder()}); wait for it, or "
                    "give this run another --checkpoint / --out") from None
        else:  # pragma: no cover
            parts = self._holder().split()
            if parts and parts[0].isdigit() and len(parts) > 1 and \
                    parts[1] == socket.gethostname() and _pid_alive(int(parts[0])) and \
                    int(parts[0]) != os.getpid():
                os.close(fd)
                raise CheckpointBusy(f"checkpoint directory {self.directory} is in use by "
                                     f"pid {parts[0]} (lock {self.path})")
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()} {int(time.time())}\n".encode())
        os.fsync(fd)
        self._fd = fd
        remove_temporaries(self.directory)
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)
        except OSError:  # pragma: no cover
            pass
        os.close(self._fd)  # drops the flock
        self._fd = None

    def __enter__(self) -> CheckpointLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
