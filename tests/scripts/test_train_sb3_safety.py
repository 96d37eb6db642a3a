"""scripts/train_sb3.py keeps what it learned: Ctrl-C saves the model (exit 130), saves are
atomic (no half-written zip or sidecar), runs never share a folder, and a bad --init-model is
refused before any folder exists."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from extras import require  # noqa: E402
from script_loader import ROOT, load_script

require("stable_baselines3", "train")

ENV = "vicsek/order-small-v1"
#: The reviewed tiny run (a long --total-timesteps where it is interrupted).
TINY = ["--env-id", ENV, "--num-copies", "2", "--n-steps", "16", "--batch-size", "64",
        "--eval-every", "0", "--eval-episodes", "2", "--eval-steps", "20", "--no-progress",
        "--no-vicsek-evaluate", "--total-timesteps", "256"]


def _tiny(runs: Path, *extra: str) -> list[str]:
    return [*TINY, "--runs-dir", str(runs), *extra]


def _wait(cond, proc: subprocess.Popen, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the run ended (rc {proc.returncode}) before {what}:\n{err[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.communicate()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _plain_model(algo: str = "PPO", **env_kw):
    """An untrained SB3 model of the tiny env (no learning: fast) and its env's pieces."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecMonitor

    from vicsek_env.envs.vec_env import VicsekVecEnv

    venv = VicsekVecEnv(ENV, 1, seed=0, **{"action_scale": "normalized", **env_kw})
    kw = {"n_steps": 16, "batch_size": 16} if algo == "PPO" else {}
    return getattr(sb3, algo)("MlpPolicy", VecMonitor(venv), seed=0, **kw), venv


# ---- (a) Ctrl-C mid-training ----------------------------------------------------------------

def test_sigint_mid_training_saves_the_model_and_exits_130(tmp_path):
    import stable_baselines3 as sb3

    from agents.sb3_policy import read_sidecar

    runs = tmp_path / "runs"
    argv = _tiny(runs)
    i = argv.index("--total-timesteps")
    argv[i + 1] = "100000000"  # far longer than the test: only the interrupt ends it
    argv[argv.index("--eval-every") + 1] = "10000000"  # eval.csv at the start of learn only
    # SIGINT reset to the default before exec: a parent that ignores it (a background job)
    # would make Python ignore it too, instead of raising KeyboardInterrupt.
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "train_sb3.py"), *argv],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # eval.csv: written (atomically) by the first evaluation, inside model.learn; then wait
    # for SB3's first progress.csv row (a rollout and an update done: something learned).
    _wait(lambda: list(runs.glob("*/eval.csv")), proc, "eval.csv")
    progress = next(runs.glob("*")) / "progress.csv"

    def learned() -> bool:  # a row after an update (the first evaluation logs at t = 0)
        if not progress.is_file():
            return False
        rows = list(csv.DictReader(io.StringIO(progress.read_text())))
        return any(float(r.get("time/total_timesteps") or 0) > 0 for r in rows)

    _wait(learned, proc, "a progress.csv row after an update")
    os.kill(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail("the interrupted run did not exit")
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err  # one line, no traceback
    [run] = list(runs.iterdir())
    model = run / "model.zip"
    assert lines[0].startswith("train_sb3.py: interrupted at ") and str(model) in lines[0]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["model"] == str(model)
    assert 0 < summary["timesteps"] < 100_000_000
    loaded = sb3.PPO.load(str(model))
    assert loaded.num_timesteps == summary["timesteps"]
    side = read_sidecar(run / "model.vicsek.json")
    assert side["timesteps"] == summary["timesteps"] and side["env_id"] == ENV
    assert list(run.glob("events.out.tfevents.*"))  # TensorBoard's run: the folder itself
    assert not [p for p in run.rglob("*") if p.name.endswith(".tmp")]  # no temp file left


# ---- (b) atomic saves -----------------------------------------------------------------------

def _half_save(real_save, exc: BaseException):
    """An SB3 ``save`` method that writes half of the real zip where it is told, then fails
    (set on the class: an instance attribute would be pickled into the zip)."""

    def save(self, target, *args, **kwargs):
        buf = io.BytesIO()
        real_save(self, buf)
        half = buf.getvalue()[: len(buf.getvalue()) // 2]
        if isinstance(target, (str, os.PathLike)):
            p = Path(target)
            p = p if p.suffix else p.with_suffix(".zip")  # as SB3 names it
            p.write_bytes(half)
        else:
            target.write(half)
            target.flush()
        raise exc

    return save


@pytest.mark.parametrize("exc", [OSError("disk full"), KeyboardInterrupt()],
                         ids=["error", "ctrl-c"])
def test_save_model_failure_leaves_the_previous_model_whole(tmp_path, monkeypatch, exc):
    import stable_baselines3 as sb3

    mod = load_script("train_sb3")
    args = mod.parse_args(_tiny(tmp_path / "runs"))
    model, venv = _plain_model()
    path = tmp_path / "model.zip"
    side = tmp_path / "model.vicsek.json"
    mod.save_model(model, path, args, {}, venv.params, venv.config, "first")
    before = {p.name: p.read_bytes() for p in (path, side)}

    model.num_timesteps = 999  # a later save, whose sidecar would differ
    monkeypatch.setattr(type(model), "save", _half_save(type(model).save, exc))
    with pytest.raises(type(exc)):
        mod.save_model(model, path, args, {}, venv.params, venv.config, "second")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.vicsek.json", "model.zip"]
    assert {p.name: p.read_bytes() for p in (path, side)} == before  # both intact
    monkeypatch.undo()
    assert sb3.PPO.load(str(path)).num_timesteps == 0
    # A first save (a new checkpoint) that fails leaves neither zip nor sidecar.
    ckpt = tmp_path / "checkpoints" / "model_640.zip"
    ckpt.parent.mkdir()
    monkeypatch.setattr(type(model), "save", _half_save(type(model).save, exc))
    with pytest.raises(type(exc)):
        mod.save_model(model, ckpt, args, {}, venv.params, venv.config, "third")
    assert list(ckpt.parent.iterdir()) == []


def test_save_model_writes_a_loadable_model_and_its_sidecar(tmp_path):
    from agents.sb3_policy import load, read_sidecar

    mod = load_script("train_sb3")
    args = mod.parse_args(_tiny(tmp_path / "runs"))
    model, venv = _plain_model()
    path = mod.save_model(model, tmp_path / "m.zip", args, {}, venv.params, venv.config, "cmd")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.vicsek.json", "m.zip"]
    assert read_sidecar(tmp_path / "m.vicsek.json")["command"] == "cmd"
    assert load(f"sb3:{path}").form == "shared"


# ---- (c) one folder per run -----------------------------------------------------------------

class _Stop(Exception):
    pass


def test_two_runs_in_the_same_second_get_their_own_folders(tmp_path, monkeypatch):
    mod = load_script("train_sb3")
    runs = tmp_path / "runs"
    args = mod.parse_args(_tiny(runs))

    class Model:  # the env and the model come first; stop once the folder is written
        def set_logger(self, logger):
            raise _Stop  # after the run folder and args.json, before any training

    monkeypatch.setattr(mod, "build_model", lambda *a, **k: Model())
    monkeypatch.setattr(time, "time", lambda: 1_700_000_000.5)
    for _ in range(2):
        with pytest.raises(_Stop):
            mod.train(args, "cmd")
    base = "vicsek_order-small-v1__ppo__1__1700000000"
    assert sorted(p.name for p in runs.iterdir()) == [base, base + "_2"]
    for d in runs.iterdir():
        assert (d / "checkpoints").is_dir()
        assert json.loads((d / "args.json").read_text())["command"] == "cmd"


# ---- (d) a bad --init-model is refused up front ---------------------------------------------

def _refused(mod, argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        mod.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _zip(path: Path, members: dict[str, str]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, text in members.items():
            zf.writestr(name, text)
    return path


def _bytes(data: bytes):
    def make(path: Path) -> Path:
        path.write_bytes(data)
        return path

    return make


JUNK = {
    "empty": (_bytes(b""), "is not a readable zip"),
    "text": (_bytes(b"not a model\n"), "is not a readable zip"),
    "truncated": (_bytes(b"PK\x03\x04" + b"\0" * 40), "is not a readable zip"),
    "no-data": (lambda p: _zip(p, {"policy.pth": "x"}), "no 'data' member"),
    "data-not-json": (lambda p: _zip(p, {"data": "{oops"}), "'data' member is not"),
}


@pytest.mark.parametrize("kind", list(JUNK))
def test_init_model_junk_is_refused_before_the_run_folder(kind, tmp_path, capsys,
                                                          monkeypatch):
    mod = load_script("train_sb3")
    make, says = JUNK[kind]
    bad = make(tmp_path / "bad.zip")
    monkeypatch.setattr(mod, "train", lambda *a, **k: pytest.fail("trained"))
    line = _refused(mod, _tiny(tmp_path / "runs", "--init-model", str(bad)), capsys)
    assert line.startswith(f"train_sb3.py: --init-model {str(bad)!r} is invalid: "), line
    assert says in line, line
    assert not (tmp_path / "runs").exists()


def test_init_model_junk_as_a_process_exits_2(tmp_path):
    (tmp_path / "empty.zip").write_bytes(b"")
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_sb3.py"),
                          *_tiny(tmp_path / "runs", "--init-model", "empty.zip")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "--init-model 'empty.zip' is invalid" in lines[0], out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.zip"]


@pytest.mark.parametrize("extra, says", [
    (["--algo", "a2c"], "it is a PPO model, not --algo a2c"),
    (["--overrides", '{"K": 2}'], "its spaces (45,) -> (1,) differ from the env's (15,)"),
    (["--form", "central"], "differ from the env's (450,) -> (10,)"),
], ids=["algo", "obs-layout", "form"])
def test_init_model_of_another_algo_or_env_is_refused(extra, says, tmp_path, capsys):
    mod = load_script("train_sb3")
    model, _ = _plain_model()
    model.save(str(tmp_path / "plain.zip"))  # plain SB3: no sidecar, read from the zip
    line = _refused(mod, _tiny(tmp_path / "runs", "--init-model", str(tmp_path / "plain.zip"),
                               *extra), capsys)
    assert says in line, line
    assert not (tmp_path / "runs").exists()


def test_init_model_that_cannot_be_loaded_is_one_line_and_no_folder(tmp_path, capsys):
    """A zip that passes every check of ``check_init_model`` (its structure, CRCs, algo and
    spaces are fine) but whose weights do not unpickle is refused when the model is loaded:
    one line, exit 2, and still no run folder (the model is built before it)."""
    mod = load_script("train_sb3")
    model, _ = _plain_model()
    good = tmp_path / "plain.zip"
    model.save(str(good))
    bad = tmp_path / "broken.zip"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():  # the same members, the weights replaced by junk
            dst.writestr(info.filename, b"not a torch file" if info.filename.endswith(".pth")
                         else src.read(info))
    mod.parse_args(_tiny(tmp_path / "runs", "--init-model", str(bad)))  # passes the checks
    line = _refused(mod, _tiny(tmp_path / "runs", "--init-model", str(bad)), capsys)
    assert line.startswith(f"train_sb3.py: --init-model {str(bad)!r} is invalid: it cannot "
                           "be loaded ("), line
    assert not (tmp_path / "runs").exists()


def test_init_model_that_fits_passes(tmp_path):
    mod = load_script("train_sb3")
    model, _ = _plain_model()
    model.save(str(tmp_path / "plain.zip"))
    args = mod.parse_args(_tiny(tmp_path / "runs", "--init-model", str(tmp_path / "plain.zip")))
    assert args.init_model == str(tmp_path / "plain.zip")
    assert not (tmp_path / "runs").exists()
