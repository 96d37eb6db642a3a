"""Checkpoints: atomic deterministic files, resume identity (SIGKILL included), refusals."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vicsek_env.cli import main
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import VicsekParams
from vicsek_env.science import checkpoint as ck
from vicsek_env.science.simulate import simulate

P = VicsekParams(n=10, v=0.05, noise=UniformNoise(0.6))
KW = dict(batch=2, seed=9, record_stride=3, components_every=50, snapshot_every=100)


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_npz_is_deterministic_and_readable(tmp_path):
    arrays = {"a": np.arange(5.0), "b": np.array("text"), "c": np.ones((2, 3), np.float32)}
    ck.atomic_write_npz(tmp_path / "x.npz", arrays)
    time.sleep(1.1)  # a zip timestamp would differ now
    ck.atomic_write_npz(tmp_path / "y.npz", arrays)
    assert sha(tmp_path / "x.npz") == sha(tmp_path / "y.npz")
    with np.load(tmp_path / "x.npz") as z:
        assert np.array_equal(z["a"], arrays["a"]) and str(z["b"]) == "text"
        assert z["c"].dtype == np.float32
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.npz", "y.npz"]  # no tmp left


def test_generator_state_round_trip():
    rng = np.random.default_rng(3)
    rng.normal(size=7)
    back = ck.rng_from_state(rng.bit_generator.state)
    assert np.array_equal(back.normal(size=100), rng.normal(size=100))


def test_checkpointing_does_not_change_the_output(tmp_path):
    simulate(P, 1000, **KW, out=tmp_path / "plain.npz")
    simulate(P, 1000, **KW, checkpoint_dir=tmp_path / "ck", checkpoint_every=170, chunk=64,
             out=tmp_path / "ck.npz")
    assert sha(tmp_path / "plain.npz") == sha(tmp_path / "ck.npz")


def test_resume_continues_bit_for_bit(tmp_path):
    simulate(P, 1000, **KW, out=tmp_path / "ref.npz")
    d = tmp_path / "ck"
    simulate(P, 400, **KW, checkpoint_dir=d, checkpoint_every=100)  # "stopped" at 400
    # what a kill can leave: a segment written past the checkpoint, a temporary file
    ck.write_segment(d, 500, {"phi": np.zeros((3, 2))})
    (d / ".state.npz.123.tmp").write_bytes(b"half a file")
    simulate(P, 1000, **KW, checkpoint_dir=d, checkpoint_every=100, resume=True,
             out=tmp_path / "resumed.npz")
    assert sha(tmp_path / "ref.npz") == sha(tmp_path / "resumed.npz")
    # resuming a finished run rewrites the same file
    simulate(P, 1000, **KW, checkpoint_dir=d, resume=True, out=tmp_path / "again.npz")
    assert sha(tmp_path / "ref.npz") == sha(tmp_path / "again.npz")


def test_resume_without_checkpoint_starts_afresh(tmp_path):
    simulate(P, 200, **KW, out=tmp_path / "ref.npz")
    simulate(P, 200, **KW, checkpoint_dir=tmp_path / "none", resume=True,
             out=tmp_path / "r.npz")
    assert sha(tmp_path / "ref.npz") == sha(tmp_path / "r.npz")


@pytest.mark.parametrize("change, field", [
    ({"params": P.replace(noise=UniformNoise(0.5))}, "params"),
    ({"params": P.replace(noise=GaussianNoise(std=0.6))}, "params"),
    ({"seed": 10}, "seed"), ({"batch": 3}, "batch"), ({"record_stride": 1}, "record_stride"),
])
def test_resume_with_other_settings_is_refused(tmp_path, change, field):
    d = tmp_path / "ck"
    simulate(P, 300, **KW, checkpoint_dir=d, checkpoint_every=100)
    kw = KW | {k: v for k, v in change.items() if k != "params"}
    with pytest.raises(ck.CheckpointMismatch, match=field):
        simulate(change.get("params", P), 600, **kw, checkpoint_dir=d, resume=True)
    with pytest.raises(ck.CheckpointMismatch, match="past steps"):
        simulate(P, 200, **KW, checkpoint_dir=d, resume=True)


def test_cli_refuses_a_mismatched_resume(tmp_path, capsys):
    out = str(tmp_path / "o.npz")
    base = ["simulate", "--n", "8", "--steps", "300", "--out", out, "--quiet",
            "--checkpoint-every", "100"]
    assert main(base) == 0
    before = {p.name: sha(p) for p in (tmp_path / "o.npz.ckpt").glob("*.npz")}
    with pytest.raises(SystemExit) as info:
        main(base + ["--resume", "--eta", "0.3"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "different settings (params.noise.eta: checkpoint has 0.5, this run has 0.3)" in err
    assert {p.name: sha(p) for p in (tmp_path / "o.npz.ckpt").glob("*.npz")} == before


def _cli(out: Path, ckdir: Path, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "vicsek_env.cli", "simulate", "--n", "40", "--v", "0.01",
           "--eta", "0.6", "--steps", "150000", "--batch", "1", "--seed", "21",
           "--record-stride", "1", "--components-every", "10000", "--checkpoint-every", "4000",
           "--chunk", "1000", "--checkpoint", str(ckdir), "--out", str(out), "--quiet"]
    return cmd + (["--resume"] if resume else [])


def test_sigkill_at_random_moments_then_resume_is_identical(tmp_path):
    params = VicsekParams(n=40, v=0.01, noise=UniformNoise(0.6))
    ref = tmp_path / "ref.npz"
    simulate(params, 150000, batch=1, seed=21, components_every=10000, out=ref)
    out, ckdir = tmp_path / "killed.npz", tmp_path / "ck"
    rng = np.random.default_rng(0)
    kills = 0
    reached = []
    state = ckdir / ck.STATE_FILE
    for attempt in range(4):
        before = state.stat().st_mtime_ns if state.exists() else None
        proc = subprocess.Popen(_cli(out, ckdir, resume=attempt > 0), env=os.environ.copy())
        # wait until this process has written a checkpoint of its own, then kill it at a
        # random moment (inside a chunk, a segment write or a state write)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            if state.exists() and state.stat().st_mtime_ns != before:
                break
            time.sleep(0.005)
        time.sleep(float(rng.uniform(0.0, 0.4)))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            kills += 1
            reached.append(ck.load_checkpoint(ckdir).t)
            # the output is written once, at the end, atomically: never a partial file
            assert not out.exists() or sha(out) == sha(ref)
        else:
            assert proc.returncode == 0
            break
    assert kills >= 2
    assert 0 < reached[0] < 150000 and reached == sorted(reached)  # killed mid-run, progressing
    subprocess.run(_cli(out, ckdir, resume=True), check=True, env=os.environ.copy())
    assert sha(out) == sha(ref)
