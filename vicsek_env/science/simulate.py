"""Runs of the noisy model, long ones included, and the ``vicsek simulate`` command.

The output ``.npz`` holds ``phi`` and ``d_theta`` (shape ``(R,)`` for one copy, ``(B, R)`` for B
copies, R = steps // record_stride + 1, the values at t = 0, s, 2s, ...) and ``params_json``,
the parameters as JSON, plus ``seed``, ``steps``, ``record_stride``, the final state
(``final_positions``, ``final_headings``, ``radii``) and, when asked for, ``n_components`` (weakly
connected components of G(t) every ``components_every`` steps) and state snapshots
(``snapshot_t``, ``snapshot_positions``, ``snapshot_headings`` every ``snapshot_every`` steps).
Every array with a copy axis drops it when B = 1.

Long runs: the noise is drawn in chunks of shape (T, B, n) from the run's one Generator, which
consumes the same stream whatever the chunk size (tested), and the chunk runs in one fused
numba call (``vicsek_env.core.dynamics.run_steps``). Working memory is one chunk; the records are
``R x B`` values (use ``record_stride`` and ``record_dtype="float32"`` for 10^7+ steps). With
``checkpoint_every`` the records of each interval go to disk with the state and the
generator state (``vicsek_env.science.checkpoint``), and ``resume=True`` continues a killed run so the
output file is byte-for-byte the one an uninterrupted run writes.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from vicsek_env.cli import (
    Command,
    UsageError,
    check_memory,
    check_output_dir,
    check_output_file,
    fail,
)
from vicsek_env.core.dynamics import (
    RunScratch,
    VicsekModel,
    VicsekState,
    initial_state,
    run_steps,
)
from vicsek_env.core.graph import n_weak_components_batch
from vicsek_env.core.metrics import covering_arc, order_parameter
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import UniformRadius, VicsekParams
from vicsek_env.science import checkpoint as ck

__all__ = ["SimulationResult", "simulate", "ModelOptions", "SimulateOptions", "COMMAND",
           "OutputNotWritten", "save_result", "estimate_memory", "check_seed",
           "run_steps", "DEFAULT_CHUNK", "CHUNK_BYTES", "chunk_steps"]

#: Most steps per fused call (the CLI's ``--chunk`` default): big enough to amortise the call.
DEFAULT_CHUNK = 8192
#: Most bytes of noise drawn at once: a chunk is min(chunk, CHUNK_BYTES / (8 B n)) steps, so
#: working memory stays bounded whatever n is (64 MiB: 8 steps at n = 10^6).
CHUNK_BYTES = 64 * 2**20
_FORMAT = 2  # bump when the meaning of a checkpoint changes (2: run digests, validation)
_DTYPES = ("float64", "float32")


@dataclass
class SimulationResult:
    """Records of a run. phi, d_theta: (B, R) at t = 0, s, 2s, ... (s = record_stride)."""

    params: VicsekParams
    seed: int | None
    phi: np.ndarray
    d_theta: np.ndarray
    model: VicsekModel  # final state and generator (continue with model.step())
    steps: int = 0
    record_stride: int = 1
    components_every: int = 0
    n_components: np.ndarray | None = None  # (B, C), C = steps // components_every + 1
    snapshot_every: int = 0
    snapshot_t: np.ndarray | None = None  # (S,)
    snapshot_positions: np.ndarray | None = None  # (S, B, n, 2)
    snapshot_headings: np.ndarray | None = None  # (S, B, n)
    extra: dict = field(default_factory=dict)

    @property
    def state(self) -> VicsekState:
        return self.model.state

    @property
    def times(self) -> np.ndarray:
        """The times of the phi / d_theta records: (R,)."""
        return np.arange(self.phi.shape[1], dtype=np.int64) * self.record_stride

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The output file's arrays (the copy axis dropped when B = 1)."""
        sq = self.phi.shape[0] == 1

        def b(a: np.ndarray, axis: int = 0) -> np.ndarray:
            # A view, not np.take's copy: the file is written from the records themselves.
            return (a[0] if axis == 0 else a[:, 0]) if sq else a

        s = self.model.state
        out = {
            "phi": b(self.phi),
            "d_theta": b(self.d_theta),
            "params_json": np.array(self.params.to_json()),
            "seed": _seed_array(self.seed),
            "steps": np.array(self.steps, dtype=np.int64),
            "record_stride": np.array(self.record_stride, dtype=np.int64),
            "final_positions": b(s.positions),
            "final_headings": b(s.headings),
            "radii": b(s.radii),
        }
        if self.n_components is not None:
            out["components_every"] = np.array(self.components_every, dtype=np.int64)
            out["n_components"] = b(self.n_components)
        if self.snapshot_t is not None:
            out["snapshot_every"] = np.array(self.snapshot_every, dtype=np.int64)
            out["snapshot_t"] = self.snapshot_t
            out["snapshot_positions"] = b(self.snapshot_positions, 1)
            out["snapshot_headings"] = b(self.snapshot_headings, 1)
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write the .npz atomically (tmp + fsync + rename), byte-for-byte deterministic."""
        return ck.atomic_write_npz(path, self.to_arrays())


class OutputNotWritten(OSError):
    """A finished run whose output could not be written where asked: ``saved_to`` is where
    it went instead (None: nowhere), ``result`` the SimulationResult."""

    def __init__(self, message: str, result: SimulationResult, saved_to: Path | None) -> None:
        super().__init__(message)
        self.result = result
        self.saved_to = saved_to

    def __str__(self) -> str:
        return self.args[0]


def _seed_array(seed: int | None) -> np.ndarray:
    """The seed, losslessly: int64 when it fits (-1: none), else its decimal digits as a
    string (``int(z["seed"])`` reads both)."""
    if seed is None:
        return np.array(-1, dtype=np.int64)
    if 0 <= seed < 2**63:
        return np.array(seed, dtype=np.int64)
    return np.array(str(int(seed)))


def check_seed(name: str, seed) -> int:
    """Any seed ``numpy.random.SeedSequence`` takes as one integer: an int >= 0 of any size
    (not a bool, not a float)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name} = {seed!r} is invalid: must be an integer >= 0 (any size)")
    return int(seed)


def save_result(res: SimulationResult, out: str | os.PathLike,
                fallbacks: list[Path] | None = None) -> Path:
    """``res.save(out)``; when that fails, save it at the first of ``fallbacks`` (then the
    temporary directory) that works and raise ``OutputNotWritten`` saying where it is."""
    import tempfile

    try:
        return res.save(out)
    except OSError as exc:
        why = exc.strerror or str(exc)
        name = Path(out).name or "simulate.npz"
        tag = f"{os.getpid()}-{name}"
        tries = list(fallbacks or []) + [Path(tempfile.gettempdir()) / f"vicsek-result-{tag}",
                                         Path.cwd() / f"vicsek-result-{tag}"]
        for alt in tries:
            try:
                res.save(alt)
            except OSError:
                continue
            raise OutputNotWritten(f"could not write {out} ({why}); the finished result is "
                                   f"saved in {alt}: move it there", res, alt) from None
        raise OutputNotWritten(f"could not write {out} ({why}), nor any fallback "
                               f"({', '.join(map(str, tries))}); the result is only in memory",
                               res, None) from None


def chunk_steps(n: int, batch: int, chunk: int = DEFAULT_CHUNK) -> int:
    """Steps per fused call: at most ``chunk``, and at most ``CHUNK_BYTES`` of noise."""
    return max(1, min(int(chunk), CHUNK_BYTES // (8 * max(1, int(n) * int(batch)))))


def estimate_memory(n: int, steps: int, batch: int = 1, *, record_stride: int = 1,
                    record_dtype: str = "float64", components_every: int = 0,
                    snapshot_every: int = 0, chunk: int = DEFAULT_CHUNK,
                    checkpoint_every: int = 0) -> dict[str, float]:
    """Bytes a run allocates at its peak, by what they hold: the state and the step's working
    arrays (about 200 bytes per agent), one chunk of noise (at most ``CHUNK_BYTES``) with its
    per-step measures, the records. Without checkpoints the records are written in place
    into the result (one copy); with them the segments are read back into it (two)."""
    agents = float(n) * float(batch)
    isz = np.dtype(record_dtype).itemsize
    T = max(1, min(chunk_steps(n, batch, chunk), steps or 1,
                   *(k for k in (checkpoint_every, components_every, snapshot_every) if k)))
    R = steps // record_stride + 1
    # Records in place: one copy, plus slack for the transients (a chunk's measures, the
    # output write); through checkpoint segments: read back, then joined.
    copies = 2.0 if checkpoint_every else 1.5
    parts = {"state and working arrays": agents * 200.0,
             "noise chunk": agents * T * 8.0 + T * batch * 16.0,
             "records": copies * R * batch * 2 * isz}
    if components_every:
        parts["components"] = copies * (steps // components_every + 1) * batch * 4
    if snapshot_every:
        parts["snapshots"] = copies * (steps // snapshot_every + 1) * agents * 3 * isz
    return parts


class _Records:
    """Records of the current checkpoint interval (time-major), spooled to disk segments.

    With ``direct`` = (B, n, steps, stride, components_every, snapshot_every) (a run without
    checkpoints, from t = 0) the records are written in place into the arrays of the result,
    allocated once at their final size: the peak memory is the records themselves, not a
    list of pieces plus their concatenation plus its transpose."""

    def __init__(self, dtype: str, components: bool, snapshots: bool,
                 direct: tuple[int, int, int, int, int, int] | None = None) -> None:
        self.dtype = np.dtype(dtype)
        self.components = components
        self.snapshots = snapshots
        self.segments: list[dict[str, np.ndarray]] = []  # kept in memory when not spooled
        self.out: dict[str, np.ndarray] | None = None
        if direct is not None:
            B, n, steps, stride, comp_every, snap_every = direct
            R = steps // stride + 1
            self.out = {"phi": np.empty((B, R), self.dtype),
                        "d_theta": np.empty((B, R), self.dtype)}
            if components:
                self.out["n_components"] = np.empty((B, steps // comp_every + 1), np.int32)
            if snapshots:
                S = steps // snap_every + 1
                self.out["snapshot_t"] = np.empty(S, np.int64)
                self.out["snapshot_positions"] = np.empty((S, B, n, 2), self.dtype)
                self.out["snapshot_headings"] = np.empty((S, B, n), self.dtype)
            self._at = {"phi": 0, "n_components": 0, "snapshot_t": 0}
        self._reset()

    def _reset(self) -> None:
        self.phi: list[np.ndarray] = []
        self.dth: list[np.ndarray] = []
        self.comp: list[np.ndarray] = []
        self.snap_t: list[int] = []
        self.snap_pos: list[np.ndarray] = []
        self.snap_head: list[np.ndarray] = []

    def add_series(self, phi: np.ndarray, dth: np.ndarray) -> None:  # (T', B) each
        if self.out is not None:
            r, k = self._at["phi"], phi.shape[0]
            self.out["phi"][:, r: r + k] = phi.T
            self.out["d_theta"][:, r: r + k] = dth.T
            self._at["phi"] = r + k
            return
        # A copy, not a view: a strided view would keep the whole chunk's array alive.
        self.phi.append(np.array(phi, self.dtype))
        self.dth.append(np.array(dth, self.dtype))

    def add_components(self, c: np.ndarray) -> None:  # (B,)
        if self.out is not None:
            self.out["n_components"][:, self._at["n_components"]] = c
            self._at["n_components"] += 1
            return
        self.comp.append(np.asarray(c, np.int32)[None])

    def add_snapshot(self, t: int, s: VicsekState) -> None:
        if self.out is not None:
            k = self._at["snapshot_t"]
            self.out["snapshot_t"][k] = t
            self.out["snapshot_positions"][k] = s.positions
            self.out["snapshot_headings"][k] = s.headings
            self._at["snapshot_t"] = k + 1
            return
        self.snap_t.append(t)
        self.snap_pos.append(np.asarray(s.positions, self.dtype)[None])
        self.snap_head.append(np.asarray(s.headings, self.dtype)[None])

    def take(self, B: int, n: int) -> dict[str, np.ndarray]:
        """The interval's records as arrays; the buffer is emptied."""
        def cat(xs, shape, dtype):
            return np.concatenate(xs) if xs else np.empty((0,) + shape, dtype)

        seg = {"phi": cat(self.phi, (B,), self.dtype), "d_theta": cat(self.dth, (B,), self.dtype)}
        if self.components:
            seg["n_components"] = cat(self.comp, (B,), np.int32)
        if self.snapshots:
            seg["snapshot_t"] = np.asarray(self.snap_t, np.int64)
            seg["snapshot_positions"] = cat(self.snap_pos, (B, n, 2), self.dtype)
            seg["snapshot_headings"] = cat(self.snap_head, (B, n), self.dtype)
        self._reset()
        return seg


def _check_stride(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} = {value!r} is invalid: must be an integer >= 0 (0: off)")
    return int(value)


def _next_multiple(t: int, k: int) -> int:
    return (t // k + 1) * k


def simulate(
    params: VicsekParams,
    steps: int,
    *,
    batch: int = 1,
    seed: int | None = 0,
    progress: bool = False,
    record_stride: int = 1,
    record_dtype: str = "float64",
    components_every: int = 0,
    snapshot_every: int = 0,
    chunk: int = DEFAULT_CHUNK,
    checkpoint_dir: str | os.PathLike | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
    out: str | os.PathLike | None = None,
) -> SimulationResult:
    """Run ``steps`` noisy steps of ``batch`` copies from ``initial_state(params, rng)``.

    Args:
        params: the model.
        steps: number of steps (>= 0).
        batch: number of independent copies B (one generator for all of them).
        seed: seed of ``np.random.default_rng``; None draws one, recorded in the result.
        progress: show a tqdm progress bar.
        record_stride: record phi and d_theta at t = 0, s, 2s, ... (s >= 1).
        record_dtype: "float64" or "float32" for the records (the dynamics stay float64).
        components_every: record the number of weakly connected components of G(t) every
            that many steps (0: off).
        snapshot_every: record positions and headings every that many steps (0: off).
        chunk: at most that many steps per fused call (and at most ``CHUNK_BYTES`` of noise,
            ``chunk_steps``); does not change the result.
        checkpoint_dir: directory of the checkpoint (needed for ``checkpoint_every``/``resume``).
        checkpoint_every: write a checkpoint every that many steps (0: off). Does not change
            the result either.
        resume: continue from the checkpoint in ``checkpoint_dir`` when there is one; a
            checkpoint written with other settings raises ``CheckpointMismatch`` (a
            ValueError). Without ``resume`` an existing checkpoint there is discarded.
        out: if given, the result is also written there atomically.

    The result does not depend on ``chunk``, ``checkpoint_every`` or on being resumed: the
    noise of step t is always the t-th (B, n) block of the generator's stream.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps = {steps!r} is invalid: must be an integer >= 0")
    steps = int(steps)
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch = {batch!r} is invalid: must be an integer >= 1")
    B, n = int(batch), params.n
    stride = _check_stride("record_stride", record_stride)
    if stride < 1:
        raise ValueError(f"record_stride = {record_stride!r} is invalid: must be an integer >= 1")
    if record_dtype not in _DTYPES:
        raise ValueError(f"record_dtype = {record_dtype!r} is invalid: must be one of {_DTYPES}")
    comp_every = _check_stride("components_every", components_every)
    snap_every = _check_stride("snapshot_every", snapshot_every)
    ck_every = _check_stride("checkpoint_every", checkpoint_every)
    chunk = _check_stride("chunk", chunk)
    if chunk < 1:
        raise ValueError("chunk = 0 is invalid: must be an integer >= 1")
    if (ck_every or resume) and checkpoint_dir is None:
        raise ValueError("checkpoint_every / resume need checkpoint_dir (a directory path)")
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % (2**63))
    seed = check_seed("seed", seed)
    check_memory(f"n = {n}, batch = {B}, steps = {steps}", estimate_memory(
        n, steps, B, record_stride=stride, record_dtype=record_dtype,
        components_every=comp_every, snapshot_every=snap_every, chunk=chunk,
        checkpoint_every=ck_every), "lower n, batch or steps, or raise record_stride")
    if out is not None:
        check_output_file("out", out)

    key = {"format": _FORMAT, "params": params.to_dict(), "seed": seed, "batch": B,
           "record_stride": stride, "record_dtype": record_dtype,
           "components_every": comp_every, "snapshot_every": snap_every}
    cdir = Path(checkpoint_dir) if checkpoint_dir is not None else None
    if cdir is None:
        return _run(params, steps, key, None, False, B, n, rng_seed=seed, progress=progress,
                    chunk=chunk, ck_every=0, out=out)
    with ck.CheckpointLock(cdir):  # one writer per directory
        return _run(params, steps, key, cdir, resume, B, n, rng_seed=seed, progress=progress,
                    chunk=chunk, ck_every=ck_every, out=out)


def _run(params, steps, key, cdir, resume, B, n, *, rng_seed, progress, chunk, ck_every, out
         ) -> SimulationResult:
    seed = key["seed"]
    stride, comp_every = key["record_stride"], key["components_every"]
    snap_every = key["snapshot_every"]
    digest = ck.run_digest(key)
    seg_ends: list[int] = []
    saved = ck.load_checkpoint(cdir, key) if (resume and cdir is not None) else None
    # Records written in place unless they go through checkpoint segments.
    direct = ((B, n, steps, stride, comp_every, snap_every)
              if not ck_every and saved is None else None)
    rec = _Records(key["record_dtype"], comp_every > 0, snap_every > 0, direct)
    if saved is not None:
        if saved.t > steps:
            raise ck.CheckpointMismatch(
                f"cannot resume from {saved.path}: it is at t = {saved.t}, past steps = {steps}"
            )
        ck.prune(cdir, saved)  # only now that the resume is accepted
        rng = saved.rng()
        state = VicsekState(saved.positions, saved.headings, saved.radii, saved.t)
        seg_ends = list(saved.segments)
    else:
        if cdir is not None:
            ck.clear_checkpoint_dir(cdir)
        rng = np.random.default_rng(rng_seed)
        state = initial_state(params, rng, B)
        h0 = state.headings
        rec.add_series(order_parameter(h0)[None], covering_arc(h0)[None])
        if comp_every:
            rec.add_components(n_weak_components_batch(state.positions, state.radii, params.box))
        if snap_every:
            rec.add_snapshot(0, state)

    def commit(t: int) -> None:
        """Spool the interval's records to disk, then the state that lists them."""
        last = seg_ends[-1] if seg_ends else None  # the last checkpoint written
        try:
            ck.write_segment(cdir, t, rec.take(B, n), digest)
            ck.save_checkpoint(cdir, ck.Checkpoint(key, t, state.positions, state.headings,
                                                   state.radii, rng.bit_generator.state,
                                                   seg_ends + [t]))
            seg_ends.append(t)
        except OSError as exc:
            where = f"; the checkpoint in {cdir} (t = {last}) resumes with --resume" \
                if last is not None else ""
            raise OSError(exc.errno, f"cannot write the checkpoint at t = {t} in {cdir}: "
                          f"{exc.strerror or exc}{where}") from None

    t = state.t
    scratch = RunScratch()  # run_steps' working arrays, kept from one chunk to the next
    if ck_every and saved is None:
        commit(0)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, initial=t, desc="simulate", unit="step", mininterval=0.5)
    try:
        while t < steps:
            t_next = min(t + chunk_steps(n, B, chunk), steps)
            for k in (ck_every, comp_every, snap_every):
                if k:
                    t_next = min(t_next, _next_multiple(t, k))
            T = t_next - t
            inc = params.noise.sample(rng, (T, B, n))
            state, phi, dth = run_steps(state, params, inc, scratch=scratch)  # phi, dth: (T, B)
            del inc
            first = _next_multiple(t, stride) - (t + 1)  # index of the first recorded time
            if first < T:
                rec.add_series(phi[first::stride], dth[first::stride])
            t = t_next
            if comp_every and t % comp_every == 0:
                rec.add_components(n_weak_components_batch(state.positions, state.radii,
                                                           params.box))
            if snap_every and t % snap_every == 0:
                rec.add_snapshot(t, state)
            if ck_every and (t % ck_every == 0 or t == steps):
                commit(t)
            if bar is not None:
                bar.update(T)
    finally:
        if bar is not None:
            bar.close()

    if cdir is not None and (ck_every or seg_ends):
        if seg_ends and seg_ends[-1] != t:
            commit(t)
        segments = ck.read_segments(cdir, seg_ends, key)
        arrays = _join(segments, B)
    else:
        arrays = rec.out
    res = _assemble(params, seed, steps, stride, comp_every, snap_every, arrays, state, rng, B)
    if out is not None:
        save_result(res, out, [cdir / "result.npz"] if cdir is not None else None)
    return res


def _join(segments: list[dict[str, np.ndarray]], B: int) -> dict[str, np.ndarray]:
    """The segments' records joined into the result's arrays (copy axis first for the
    series), each filled in place; a segment is dropped once copied."""
    out: dict[str, np.ndarray] = {}
    names = ("phi", "d_theta", "n_components", "snapshot_t", "snapshot_positions",
             "snapshot_headings")
    for name in (k for k in names if k in segments[0]):
        parts = [s[name] for s in segments]
        total = sum(p.shape[0] for p in parts)
        if name in ("phi", "d_theta", "n_components"):
            a = np.empty((B, total), parts[0].dtype)
            r = 0
            for p in parts:
                a[:, r: r + p.shape[0]] = p.T
                r += p.shape[0]
        else:
            a = np.empty((total,) + parts[0].shape[1:], parts[0].dtype)
            r = 0
            for p in parts:
                a[r: r + p.shape[0]] = p
                r += p.shape[0]
        out[name] = a
        for s in segments:
            s[name] = None
    return out


def _assemble(params, seed, steps, stride, comp_every, snap_every, arrays, state, rng, B
              ) -> SimulationResult:
    m = VicsekModel.__new__(VicsekModel)  # wrap the final state without a reset
    m.params, m.batch, m.method, m.threads, m.rng, m.state = params, B, "auto", None, rng, state
    res = SimulationResult(params, seed, arrays["phi"], arrays["d_theta"], m,
                           steps=steps, record_stride=stride)
    if comp_every:
        res.components_every = comp_every
        res.n_components = arrays["n_components"]
    if snap_every:
        res.snapshot_every = snap_every
        res.snapshot_t = arrays["snapshot_t"]
        res.snapshot_positions = arrays["snapshot_positions"]
        res.snapshot_headings = arrays["snapshot_headings"]
    return res


#: The uniform noise half-width of the commands when --eta is not given (radians).
DEFAULT_ETA = 0.5


@dataclass
class ModelOptions:
    """The options that define a ``VicsekParams`` (``params()``), for the commands that run
    the model."""

    system: Literal["I", "II"] = "I"
    """I: the atan2 rule; II: the linear mean of the headings"""
    boundary: Literal["periodic", "open"] = "periodic"
    """periodic box of side L, or the open plane"""
    n: int = 40
    """number of agents"""
    L: float = 5.0
    """box side (open: the side of the initial region)"""
    v: float = 0.03
    """speed per step"""
    radius: float = 1.0
    """interaction radius r"""
    radius_max: float | None = None
    """if given, the radii are drawn uniformly on [radius, radius_max] per agent"""
    noise: Literal["uniform", "gaussian"] = "uniform"
    """the noise law"""
    eta: float | None = None
    """uniform: half-width of [-eta, eta] (radians; None: 0.5); gaussian: does not apply
    (give --sigma or --variance)"""
    sigma: float | None = None
    """gaussian: standard deviation"""
    variance: float | None = None
    """gaussian: variance"""

    def params(self) -> VicsekParams:
        """The model; ValueError when the options are inconsistent or out of range."""
        if self.noise == "uniform":
            noise = UniformNoise(DEFAULT_ETA if self.eta is None else self.eta)
        elif self.sigma is None and self.variance is None:
            # no silent std = --eta: the uniform half-width is not a Gaussian's size
            raise ValueError("--noise gaussian needs --sigma (the standard deviation) or "
                             "--variance; --eta is the uniform half-width")
        elif self.eta is not None:
            # a Gaussian's size is --sigma or --variance; --eta would be silently dropped
            raise ValueError(f"--eta {self.eta!r} does not apply to --noise gaussian (its size "
                             "is --sigma or --variance): drop --eta")
        elif self.sigma is not None and self.variance is not None:
            raise ValueError("give only one of --sigma and --variance")
        elif self.variance is not None:
            noise = GaussianNoise(variance=self.variance)
        else:
            noise = GaussianNoise(std=self.sigma)
        radius = (self.radius if self.radius_max is None
                  else UniformRadius(self.radius, self.radius_max))
        return VicsekParams(n=self.n, system=self.system, boundary=self.boundary, L=self.L,
                            v=self.v, radius=radius, noise=noise)


@dataclass
class SimulateOptions(ModelOptions):
    """Options of ``vicsek simulate``: the model, then the run."""

    steps: int = 1000
    """number of steps"""
    batch: int = 1
    """number of independent copies B"""
    seed: int = 0
    """seed of the run's one generator"""
    out: str = "runs/simulate.npz"
    """output .npz (phi, d_theta, params_json, the final state, ...)"""
    quiet: bool = False
    """no progress bar"""
    record_stride: int = 1
    """record phi and d_theta every that many steps"""
    record_dtype: Literal["float64", "float32"] = "float64"
    """dtype of the records (float32 halves their memory; the dynamics stay float64)"""
    components_every: int = 0
    """record the number of weakly connected components every that many steps (0: off)"""
    snapshot_every: int = 0
    """record positions and headings every that many steps (0: off)"""
    checkpoint_every: int = 0
    """write a checkpoint every that many steps (0: off)"""
    checkpoint: str | None = None
    """checkpoint directory (None: OUT.ckpt)"""
    resume: bool = False
    """continue from the checkpoint (refused if its settings differ)"""
    chunk: int = DEFAULT_CHUNK
    """steps per fused kernel call (does not change the result)"""

    def checkpoint_dir(self) -> str:
        """The checkpoint directory: ``--checkpoint``, else ``OUT.ckpt``."""
        return self.checkpoint or (str(self.out) + ".ckpt")

    def validate(self) -> None:
        """Every check that needs more than one field, before any work (the ``vicsek``
        validation hook): the model, the integer options, flags that do not apply, the
        memory the run would allocate and the output paths. Raises UsageError."""
        try:
            self.params()
        except ValueError as exc:
            raise UsageError(_as_flags(str(exc), self)) from None
        if self.noise == "uniform":
            given = [f for f in ("sigma", "variance") if getattr(self, f) is not None]
            if given:
                raise UsageError(f"--{given[0]} {getattr(self, given[0])!r} does not apply to "
                                 "--noise uniform (its width is --eta): drop it, or use "
                                 "--noise gaussian")
        for name, lo in (("steps", 0), ("batch", 1), ("record_stride", 1), ("chunk", 1),
                         ("components_every", 0), ("snapshot_every", 0),
                         ("checkpoint_every", 0)):
            v = getattr(self, name)
            if v < lo:
                raise UsageError(f"--{name.replace('_', '-')} {v} is invalid: must be an "
                                 f"integer >= {lo}" + (" (0: off)" if lo == 0 and
                                                       name != "steps" else ""))
        try:
            check_seed("--seed", self.seed)
        except ValueError as exc:
            raise UsageError(str(exc).replace("--seed = ", "--seed ")) from None
        if self.checkpoint is not None and not (self.checkpoint_every or self.resume):
            raise UsageError(f"--checkpoint {self.checkpoint!r} does not apply without "
                             "--checkpoint-every K (write checkpoints) or --resume")
        check_memory(f"--n {self.n} --batch {self.batch} --steps {self.steps}",
                     estimate_memory(self.n, self.steps, self.batch,
                                     record_stride=self.record_stride,
                                     record_dtype=self.record_dtype,
                                     components_every=self.components_every,
                                     snapshot_every=self.snapshot_every, chunk=self.chunk,
                                     checkpoint_every=self.checkpoint_every),
                     "lower --n, --batch or --steps, or raise --record-stride (and "
                     "--components-every, --snapshot-every)")
        check_output_file("--out", self.out)
        if self.checkpoint_every or self.resume:
            ck_dir = self.checkpoint_dir()
            check_output_dir("--checkpoint" if self.checkpoint else "--checkpoint (OUT.ckpt)",
                             ck_dir)
            if Path(ck_dir).absolute() == Path(self.out).absolute():
                raise UsageError(f"--checkpoint {ck_dir!r} is invalid: it is the --out file")


def _as_flags(message: str, opts: ModelOptions) -> str:
    """A parameter object's message in the flags' words (``VicsekParams.n = 0`` -> ``--n 0``)."""
    import re

    names = {"UniformNoise.eta": "--eta", "GaussianNoise.std": "--sigma",
             "GaussianNoise.variance": "--variance", "UniformRadius.low": "--radius",
             "UniformRadius.high": "--radius-max", "VicsekParams.radius": "--radius"}
    for f in ("n", "L", "v", "system", "boundary"):
        names[f"VicsekParams.{f}"] = f"--{f}"
    for old, new in names.items():
        message = re.sub(re.escape(old) + r" = ", new + " ", message)
        message = message.replace(old, new)
    return message


def run_cli(opts: SimulateOptions) -> int:
    """``vicsek simulate``: run, write ``opts.out``, print a JSON summary. A refused resume,
    a busy or damaged checkpoint are one line on stderr and exit 2; an output that cannot be
    written is one line saying where the finished result went instead, exit 1."""
    prog = "vicsek simulate"
    opts.validate()  # again when called directly (main already did): cheap
    params = opts.params()
    ckdir = opts.checkpoint_dir()
    use_ck = bool(opts.checkpoint_every or opts.resume)
    if opts.resume and not any((Path(ckdir) / f).exists() for f in (ck.STATE_FILE,
                                                                     ck.PREV_FILE)):
        print(f"{prog}: no checkpoint in {ckdir}; starting afresh", file=sys.stderr)
    try:
        res = simulate(
            params, opts.steps, batch=opts.batch, seed=opts.seed,
            progress=not opts.quiet and opts.steps * opts.batch * params.n > 10**6,
            record_stride=opts.record_stride, record_dtype=opts.record_dtype,
            components_every=opts.components_every, snapshot_every=opts.snapshot_every,
            chunk=opts.chunk, checkpoint_dir=ckdir if use_ck else None,
            checkpoint_every=opts.checkpoint_every, resume=opts.resume, out=opts.out,
        )
    except ValueError as exc:
        fail(prog, str(exc), 2)
    except OSError as exc:
        fail(prog, str(exc) if isinstance(exc, OutputNotWritten) else
             f"{exc.strerror or exc}" + (f" ({exc.filename})" if exc.filename else ""), 1)
    phi = res.phi[:, -1]
    print(json.dumps({"out": str(opts.out), "steps": opts.steps, "batch": opts.batch,
                      "seed": res.seed, "record_stride": res.record_stride,
                      "final_phi_mean": float(phi.mean()),
                      "mean_phi": float(res.phi.mean()),
                      "final_d_theta_mean": float(res.d_theta[:, -1].mean()),
                      "pi": math.pi}))
    return 0


COMMAND = Command(
    "simulate", SimulateOptions, run_cli,
    "run the noisy model and write phi, d_theta to .npz",
    "Run the noisy model; long runs can be checkpointed and resumed bit-for-bit "
    "(see docs/long_runs.md).")
