"""Damaged, edited, foreign and concurrent checkpoints: every case is refused with a message
naming the file (or falls back to the previous good state), and nothing is changed before
the resume is accepted."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vicsek_env.cli import main
from vicsek_env.core.noise import UniformNoise
from vicsek_env.core.params import VicsekParams
from vicsek_env.science import checkpoint as ck
from vicsek_env.science.simulate import simulate

P = VicsekParams(n=8, v=0.05, noise=UniformNoise(0.6))
KW = dict(batch=2, seed=9, record_stride=2, components_every=50, snapshot_every=100)
STEPS = 600


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree(d: Path) -> dict[str, str]:
    return {p.name: sha(p) for p in sorted(d.iterdir()) if p.is_file() and p.name != ck.LOCK_FILE}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ref.npz"
    simulate(P, STEPS, **KW, out=out)
    return out


def _stopped(tmp_path: Path, t: int = 400, seed: int = 9, n: int = 8) -> Path:
    d = tmp_path / f"ck_{seed}_{n}"
    simulate(P.replace(n=n), t, **(KW | {"seed": seed}), checkpoint_dir=d, checkpoint_every=100)
    return d


def _resume(d: Path, out: Path | None = None, **kw):
    return simulate(P, STEPS, **(KW | kw), checkpoint_dir=d, checkpoint_every=100, resume=True,
                    out=out)


def _flip(path: Path, where: float) -> None:
    data = bytearray(path.read_bytes())
    i = min(len(data) - 1, int(where * len(data)))
    data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def _edit(path: Path, **changes) -> None:
    """Rewrite a state file with some arrays changed, keeping its run digest valid."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    for k, f in changes.items():
        arrays[k] = f(arrays[k].copy())
    ck.atomic_write_npz(path, arrays)


DAMAGE = {
    "flipped byte at 1/3": lambda p: _flip(p, 1 / 3),
    "flipped byte at 2/3": lambda p: _flip(p, 2 / 3),
    "flipped byte at 9/10": lambda p: _flip(p, 0.9),
    "flipped first byte": lambda p: _flip(p, 0.0),
    "truncated to half": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
    "truncated by 1 byte": lambda p: p.write_bytes(p.read_bytes()[:-1]),
    "empty file": lambda p: p.write_bytes(b""),
    "not a zip": lambda p: p.write_bytes(b"hello, not a checkpoint\n" * 10),
    "NaN positions": lambda p: _edit(p, positions=lambda a: a * np.nan),
    "headings +100": lambda p: _edit(p, headings=lambda a: a + 100),
    "negative radii": lambda p: _edit(p, radii=lambda a: -a),
    "other radii": lambda p: _edit(p, radii=lambda a: a * 0.5),
    "positions outside the box": lambda p: _edit(p, positions=lambda a: a + 50),
    "step counter edited": lambda p: _edit(p, t=lambda a: a + 1),
    "segments edited": lambda p: _edit(p, segments=lambda a: a[::-1].copy()),
    "wrong shape": lambda p: _edit(p, headings=lambda a: a[:, :-1].copy()),
    "wrong dtype": lambda p: _edit(p, t=lambda a: a.astype(np.float64)),
    "edited settings": lambda p: _edit(p, key_json=lambda a: np.array(
        str(a).replace('"seed": 9', '"seed": 8'))),
    "generator state edited": lambda p: _edit(p, rng_state_json=lambda a: np.array(
        str(a).replace("PCG64", "MT19937"))),
    "generator state garbage": lambda p: _edit(p, rng_state_json=lambda a: np.array("{]")),
    "missing member": lambda p: ck.atomic_write_npz(p, {"t": np.array(400)}),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_a_damaged_state_falls_back_to_the_previous_one(tmp_path, reference, damage, capsys):
    d = _stopped(tmp_path)
    DAMAGE[damage](d / ck.STATE_FILE)
    out = tmp_path / "resumed.npz"
    _resume(d, out)
    assert sha(out) == sha(reference)  # the previous checkpoint continues byte-identically
    err = capsys.readouterr().err
    assert "state.npz" in err and "resuming from the previous checkpoint" in err
    assert (d / "state.damaged.npz").exists()  # set aside, not deleted


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_both_states_damaged_is_refused_and_nothing_changes(tmp_path, damage):
    d = _stopped(tmp_path)
    for name in (ck.STATE_FILE, ck.PREV_FILE):
        DAMAGE[damage](d / name)
    (d / "seg_000000000500.npz").write_bytes((d / "seg_000000000400.npz").read_bytes())
    before = tree(d)
    with pytest.raises(ck.CheckpointError, match="no usable checkpoint.*state.npz"):
        _resume(d)
    assert tree(d) == before  # the orphan segment is still there: nothing deleted


@pytest.mark.parametrize("damage", ["flipped byte at 1/3", "truncated to half", "empty file",
                                    "not a zip"])
def test_a_damaged_old_segment_is_refused_naming_it(tmp_path, damage):
    d = _stopped(tmp_path)
    seg = d / "seg_000000000100.npz"
    DAMAGE[damage](seg)
    before = tree(d)
    with pytest.raises(ck.CheckpointError, match="seg_000000000100.npz"):
        _resume(d)
    assert tree(d) == before


def test_a_damaged_last_segment_falls_back(tmp_path, reference):
    d = _stopped(tmp_path)
    _flip(d / "seg_000000000400.npz", 0.5)
    _resume(d, tmp_path / "r.npz")
    assert sha(tmp_path / "r.npz") == sha(reference)


def test_a_segment_of_another_run_is_refused(tmp_path):
    d = _stopped(tmp_path)
    other = _stopped(tmp_path, seed=10)
    shutil.copy(other / "seg_000000000200.npz", d / "seg_000000000200.npz")
    before = tree(d)
    with pytest.raises(ck.CheckpointError, match="seg_000000000200.npz belongs to another run"):
        _resume(d)
    assert tree(d) == before


@pytest.mark.parametrize("seed, n, field", [(10, 8, "seed"), (9, 9, "params.n")])
def test_a_state_of_another_run_is_refused_naming_the_file(tmp_path, seed, n, field):
    d = _stopped(tmp_path)
    other = _stopped(tmp_path, seed=seed, n=n)
    for name in (ck.STATE_FILE, ck.PREV_FILE):
        shutil.copy(other / name, d / name)
    before = tree(d)
    with pytest.raises(ck.CheckpointMismatch, match=f"state.npz.*{field}: checkpoint has"):
        _resume(d)
    assert tree(d) == before


def test_a_refused_resume_deletes_nothing(tmp_path):
    d = _stopped(tmp_path)
    ck.write_segment(d, 500, {"phi": np.zeros((3, 2))})  # what a kill can leave
    before = tree(d)
    with pytest.raises(ck.CheckpointMismatch):
        _resume(d, seed=10)
    with pytest.raises(ck.CheckpointMismatch, match="past steps"):
        simulate(P, 300, **KW, checkpoint_dir=d, resume=True)
    assert tree(d) == before


def test_leftover_temporaries_are_removed_by_the_next_writer(tmp_path, reference):
    d = _stopped(tmp_path)
    for name in (".state.npz.123.tmp", ".seg_000000000500.npz.77.tmp"):
        (d / name).write_bytes(b"half a file")
    _resume(d, tmp_path / "r.npz")
    assert not list(d.glob(".*.tmp"))
    assert sha(tmp_path / "r.npz") == sha(reference)


def test_one_writer_per_directory(tmp_path):
    d = tmp_path / "ck"
    with ck.CheckpointLock(d):
        assert str(os.getpid()) in (d / ck.LOCK_FILE).read_text()
        with pytest.raises(ck.CheckpointBusy, match=f"in use by another run.*{os.getpid()}"):
            simulate(P, 100, **KW, checkpoint_dir=d, checkpoint_every=50)
    assert not (d / ck.STATE_FILE).exists()
    simulate(P, 100, **KW, checkpoint_dir=d, checkpoint_every=50)  # released: fine


def test_a_lock_left_by_a_killed_process_is_stale(tmp_path):
    d = tmp_path / "ck"
    code = ("import os, sys; from vicsek_env.science.checkpoint import CheckpointLock; "
            f"CheckpointLock({str(d)!r}).acquire(); os._exit(0)")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert (d / ck.LOCK_FILE).read_text().strip()  # the dead holder's pid is still written
    simulate(P, 100, **KW, checkpoint_dir=d, checkpoint_every=50)  # taken over


def test_two_cli_runs_on_one_out_do_not_destroy_each_other(tmp_path, capsys):
    out = tmp_path / "o.npz"
    argv = ["simulate", "--n", "40", "--v", "0.01", "--steps", "400000", "--out", str(out),
            "--quiet", "--checkpoint-every", "2000", "--chunk", "500"]
    proc = subprocess.Popen([sys.executable, "-m", "vicsek_env.cli", *argv])
    state = Path(str(out) + ".ckpt") / ck.STATE_FILE
    try:
        deadline = time.monotonic() + 60
        while not state.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert state.exists()
        with pytest.raises(SystemExit) as info:
            main(argv[:6] + ["1000"] + argv[7:])
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert "in use by another run" in err and str(proc.pid) in err
        assert proc.poll() is None  # the first run goes on
    finally:
        proc.kill()
        proc.wait()
    assert ck.load_checkpoint(state.parent).t >= 0  # its checkpoint is intact (validated)


def test_tmpfs_full_disk_keeps_the_checkpoint_and_the_result(tmp_path, capsys):
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here (needs root and a permissive sandbox): "
                    f"{r.stderr.strip() or r.returncode}")
    try:
        # checkpoints on the full disk: the run stops with one line, the last checkpoint good
        argv = ["simulate", "--n", "8", "--steps", "200000", "--batch", "2", "--quiet",
                "--checkpoint-every", "2000", "--out", str(mnt / "o.npz")]
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "No space left on device" in err
        assert "resumes with --resume" in err
        saved = ck.load_checkpoint(mnt / "o.npz.ckpt")
        assert saved is not None and saved.t > 0
        shutil.rmtree(mnt / "o.npz.ckpt")
        # no checkpoint, a finished result too big for the disk: saved elsewhere, and said so
        with pytest.raises(SystemExit) as info:
            main(["simulate", "--n", "8", "--steps", "60000", "--batch", "2", "--quiet",
                  "--out", str(mnt / "o.npz")])
        assert info.value.code == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "No space left on device" in err
        alt = Path(err.split("saved in ")[1].split(":")[0])
        ref = tmp_path / "ref.npz"
        simulate(VicsekParams(n=8), 60000, batch=2, seed=0, out=ref)
        assert sha(alt) == sha(ref)
        alt.unlink()
        assert not list(mnt.glob(".*.tmp"))  # no half file left
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
