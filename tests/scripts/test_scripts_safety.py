"""Safety of four scripts: a bad argument is refused before any work (one line on stderr, exit
status 2, no file created) by ``bench_vecenv.py``, ``bound_objective.py`` and
``train_benchmarl.py``; ``train_rllib.py`` and ``train_benchmarl.py`` never share a run folder
with another run, and ``train_rllib.py`` swaps each checkpoint in whole (a failed or killed
save leaves the previous one loadable)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from extras import require
from refusal import boom as _boom
from refusal import refused_cleanly
from script_loader import ROOT, load_script

from agents.rllib_policy import checkpoint_to_load


def _run_script(name: str, argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / f"{name}.py"), *argv],
                          cwd=cwd, capture_output=True, text=True, timeout=120)


# ---- bench_vecenv.py -----------------------------------------------------------------------

BENCH_CASES = [
    (["--B", "0"], "--B 0 is invalid: must be an integer >= 1"),
    (["--B", "-3"], "--B -3 is invalid"),
    (["--steps", "0"], "--steps 0 is invalid: must be an integer >= 1"),
    (["--repeats", "0"], "--repeats 0 is invalid"),
    (["--ppo-copies", "0"], "--ppo-copies 0 is invalid"),
    (["--timesteps", "0"], "--timesteps 0 is invalid"),
    (["--n", "1"], "--n 1 is invalid for vicsek/order-v1"),
]


@pytest.mark.parametrize("argv, says", BENCH_CASES, ids=[" ".join(c[0]) for c in BENCH_CASES])
def test_bench_vecenv_refuses_bad_input_before_timing(argv, says, work, capsys, monkeypatch):
    mod = load_script("bench_vecenv")
    for name in ("measure", "vecenv_rate", "ppo_env_share"):
        monkeypatch.setattr(mod, name, _boom)
    refused_cleanly(mod.main, argv, capsys, "bench_vecenv.py", says, work)


def test_bench_vecenv_good_input_still_runs(work, monkeypatch, capsys):
    mod = load_script("bench_vecenv")
    seen = []
    monkeypatch.setattr(mod, "measure", lambda args: seen.append(args) or {})
    assert mod.main(["--B", "2", "--n", "3", "--steps", "1", "--no-ppo"]) == 0
    assert (seen[0].B, seen[0].n, seen[0].steps, seen[0].ppo) == (2, 3, 1, False)
    mod.Args().validate()  # the defaults (scripts/benchmark.py's measure()) pass


def test_bench_vecenv_script_exit_status(tmp_path):
    """As a process (the reviewed commands): exit 2, one stderr line, nothing created."""
    for argv in (["--B", "0"], ["--steps", "0"]):
        out = _run_script("bench_vecenv", argv, tmp_path)
        assert out.returncode == 2, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and argv[0] in out.stderr, out.stderr
        assert "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []


# ---- bound_objective.py --------------------------------------------------------------------

BOUND_CASES = [
    (["--doc", "afile/x.md"], "--doc 'afile/x.md' is invalid"),
    (["--doc", "."], "--doc '.' is invalid: it is a directory"),
    (["--out", "afile/x"], "--out 'afile/x' is invalid"),
    (["--out", "afile"], "--out 'afile' is invalid: it is a file, not a directory"),
    (["--zoo", "--zoo-dir", "afile/zoo"], "--zoo-dir 'afile/zoo' is invalid"),
]


@pytest.mark.parametrize("argv, says", BOUND_CASES, ids=[" ".join(c[0]) for c in BOUND_CASES])
def test_bound_objective_checks_its_outputs_before_training(argv, says, work, capsys,
                                                            monkeypatch):
    mod = load_script("bound_objective")
    for name in ("train", "evaluate", "write_doc", "to_zoo"):
        monkeypatch.setattr(mod, name, _boom)
    base = {"--out": str(work / "o"), "--doc": str(work / "d.md")}
    for k in argv:
        base.pop(k, None)
    # No --out folder, no report.
    refused_cleanly(mod.main, [*argv, *(x for kv in base.items() for x in kv)], capsys,
                    "bound_objective.py", says, work)


# ---- train_benchmarl.py --------------------------------------------------------------------

BENCHMARL_CASES = [
    (["--out-dir", "afile"], "--out-dir 'afile' is invalid: it is a file, not a directory"),
    (["--out-dir", "afile/runs"], "--out-dir 'afile/runs' is invalid"),
    (["--n", "1"], "--n 1 is invalid for task order_v1: VicsekParams.n = 1"),
    (["--max-steps", "0"], "--max-steps 0 is invalid for task order_v1"),
    (["--max-n-frames", "0", "--frames-per-batch", "0"], "--frames-per-batch 0 is invalid: "
     "must be an integer >= 1"),
    (["--max-n-frames", "0"], "--max-n-frames 0 is invalid: must be an integer >= 1"),
    (["--frames-per-batch", "20", "--max-n-frames", "30"], "--max-n-frames 30 is invalid: must "
     "be a multiple of --frames-per-batch (20)"),
    (["--eval-interval", "7"], "--eval-interval 7 is invalid: must be a multiple"),
    (["--eval-interval", "0"], "--eval-interval 0 is invalid"),
    (["--num-envs", "0"], "--num-envs 0 is invalid: must be an integer >= 1"),
    (["--minibatch-size", "0"], "--minibatch-size 0 is invalid"),
    (["--minibatch-iters", "0"], "--minibatch-iters 0 is invalid"),
    (["--eval-episodes", "0"], "--eval-episodes 0 is invalid"),
    (["--seed", "-1"], "--seed -1 is invalid"),
    (["--seed", str(2**32)], f"--seed {2**32} is invalid"),
    (["--lr", "0"], "--lr 0.0 is invalid: must be a finite number > 0"),
    (["--lr", "nan"], "--lr nan is invalid"),
    (["--task", "bogus"], "--task 'bogus' is invalid"),
    (["--overrides", "{"], "--overrides '{' is invalid: not JSON"),
    (["--overrides", "[1]"], "--overrides '[1]' is invalid: must be a JSON object"),
    (["--overrides", '{"bogus": 1}'], "--overrides '{\"bogus\": 1}' is invalid for task "
     "order_v1: bogus = 1 is not an option"),
    (["--n", "5", "--overrides", '{"K": -1}'], "--overrides '{\"K\": -1}' is invalid for task "
     "order_v1 with --n 5"),
    (["--device", "bogus"], "--device 'bogus' is invalid: not a torch device"),
    (["--baselines", "nope"], "--baselines 'nope' is invalid"),
]


@pytest.mark.parametrize("argv, says", BENCHMARL_CASES,
                         ids=[" ".join(c[0]) for c in BENCHMARL_CASES])
def test_train_benchmarl_refuses_bad_input_before_the_run_folder(argv, says, work, capsys,
                                                                 monkeypatch):
    require("benchmarl", "torchrl")
    mod = load_script("train_benchmarl")
    for name in ("baseline_rewards", "make_experiment", "plot_curve"):
        monkeypatch.setattr(mod, name, _boom)
    argv = argv if "--out-dir" in argv else ["--out-dir", str(work / "runs"), *argv]
    # No run folder, no args.json.
    refused_cleanly(mod.main, argv, capsys, "train_benchmarl.py", says, work)


def test_train_benchmarl_good_input_passes_and_builds_nothing(work):
    require("benchmarl", "torchrl")
    mod = load_script("train_benchmarl")
    args = mod.parse(mod.Args, ["--n", "4", "--max-steps", "5", "--frames-per-batch", "20",
                                "--max-n-frames", "40", "--eval-interval", "20",
                                "--overrides", '{"K": 3}', "--out-dir", "runs"],
                     prog=mod.PROG, validate=True)
    assert (args.n, args.max_steps) == (4, 5)
    mod.Args().validate()  # the defaults pass
    assert not (work / "runs").exists()


def test_train_benchmarl_never_shares_a_run_folder(work):
    require("benchmarl", "torchrl")
    mod = load_script("train_benchmarl")
    args = mod.Args(out_dir="runs")
    a = mod.make_run_dir(args, "order_v1", stamp="20250101-000000")
    b = mod.make_run_dir(args, "order_v1", stamp="20250101-000000")  # the same second
    assert a != b and a.is_dir() and b.is_dir()
    assert a.name == "benchmarl_order_v1__mappo__0__20250101-000000"
    assert b.name == a.name + "_2"


# ---- train_rllib.py: the run directory and the checkpoint swap (no Ray) ---------------------

def _rllib():
    return load_script("train_rllib")


def _write(files: dict[str, str]):
    def save(folder: Path) -> None:
        assert folder.is_dir() and not any(folder.iterdir())  # a new, empty folder
        for name, text in files.items():
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_text(text)
    return save


def _contents(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): p.read_text() for p in folder.rglob("*") if p.is_file()}


def test_rllib_checkpoint_swap_replaces_the_checkpoint_whole(tmp_path):
    mod = _rllib()
    ckpt = tmp_path / "checkpoint"
    assert mod.save_checkpoint_atomically(_write({"a": "1", "sub/b": "1"}), ckpt) == ckpt
    assert _contents(ckpt) == {"a": "1", "sub/b": "1"}
    mod.save_checkpoint_atomically(_write({"a": "2", "c": "2"}), ckpt)
    assert _contents(ckpt) == {"a": "2", "c": "2"}  # nothing of the first save is left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]  # no tmp, no prev
    assert checkpoint_to_load(ckpt) == ckpt


def test_rllib_checkpoint_swap_failure_midway_keeps_the_old_checkpoint(tmp_path):
    mod = _rllib()
    ckpt = tmp_path / "checkpoint"
    mod.save_checkpoint_atomically(_write({"a": "old", "b": "old"}), ckpt)

    def half(folder: Path) -> None:
        (folder / "a").write_text("new")  # part of a save, then the failure
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        mod.save_checkpoint_atomically(half, ckpt)
    assert _contents(ckpt) == {"a": "old", "b": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]
    with pytest.raises(KeyboardInterrupt):  # an interrupt too
        mod.save_checkpoint_atomically(lambda f: (_ for _ in ()).throw(KeyboardInterrupt), ckpt)
    assert _contents(ckpt) == {"a": "old", "b": "old"}


def test_rllib_checkpoint_kill_between_the_renames_leaves_prev(tmp_path, monkeypatch):
    mod = _rllib()
    ckpt = tmp_path / "checkpoint"
    mod.save_checkpoint_atomically(_write({"a": "old"}), ckpt)
    real = Path.rename

    def killed(self, target):
        if Path(target) == ckpt:  # the second rename: the new save into place
            raise KeyboardInterrupt("killed")
        return real(self, target)

    monkeypatch.setattr(Path, "rename", killed)
    with pytest.raises(KeyboardInterrupt):
        mod.save_checkpoint_atomically(_write({"a": "new"}), ckpt)
    monkeypatch.undo()
    assert not ckpt.exists()
    prev = tmp_path / "checkpoint.prev"
    assert checkpoint_to_load(ckpt) == prev and _contents(prev) == {"a": "old"}
    # the next save still works and clears the leftovers of its own process
    mod.save_checkpoint_atomically(_write({"a": "next"}), ckpt)
    assert _contents(ckpt) == {"a": "next"} and not prev.exists()
    assert not (tmp_path / f"checkpoint.tmp-{os.getpid()}").exists()
    with pytest.raises(FileNotFoundError):
        checkpoint_to_load(tmp_path / "nothing")


def test_rllib_never_shares_a_run_directory(work):
    mod = _rllib()
    args = mod.parse_args(["--runs-dir", "runs"])
    a = mod.make_run_dir(args, stamp="1700000000")
    b = mod.make_run_dir(args, stamp="1700000000")  # a second run in the same second
    assert a != b and a.is_absolute() and a.is_dir() and b.is_dir()
    assert a.name == "vicsek_order-II-v0__rllib_ppo__1__1700000000"
    assert b.name == a.name + "_2"


class _FakeRay:
    @staticmethod
    def is_initialized() -> bool:
        return True  # "already started": train() starts and stops nothing


class _FakeAlgo:
    """What train() uses of an RLlib Algorithm; records where it was saved."""

    def __init__(self) -> None:
        self.saved: list[Path] = []
        self.config = type("C", (), {"normalize_actions": True})()

    def train(self) -> dict:
        return {"num_env_steps_sampled_lifetime": 10, "env_runners": {}}

    def save_to_path(self, path: str) -> str:
        p = Path(path)
        assert p.is_dir() and not any(p.iterdir()), "saved over a checkpoint in place"
        (p / "state.pkl").write_text(str(len(self.saved)))
        self.saved.append(p)
        return path

    def stop(self) -> None:
        pass


def test_rllib_train_saves_atomically_into_a_fresh_run_directory(work, monkeypatch):
    """train() with a stand-in Ray and algorithm (nothing of Ray runs): the periodic and the
    final saves go through the swap, and two runs of the same second get two folders."""
    require("torch", "ray")
    require("tensorboard", "train")
    mod = _rllib()
    import vicsek_env.cli as cli

    algos = []

    def build(args, overrides):
        algo = _FakeAlgo()
        algos.append(algo)
        return type("Cfg", (), {"build_algo": staticmethod(lambda: algo)})()

    monkeypatch.setattr(mod, "_ray", lambda: (_FakeRay, None))
    monkeypatch.setattr(mod, "build_config", build)
    monkeypatch.setattr(cli.time, "time", lambda: 1_700_000_000.0)  # one second for both
    args = mod.parse_args(["--n", "4", "--max-steps", "5", "--iterations", "2",
                           "--checkpoint-every", "1", "--eval-episodes", "0",
                           "--runs-dir", "runs"])
    r1, r2 = mod.train(args), mod.train(args)
    assert r1["run_dir"] != r2["run_dir"]
    for res, algo in zip((r1, r2), algos):
        run = Path(res["run_dir"])
        ckpt = run / "checkpoint"
        assert len(algo.saved) == 3  # two periodic saves and the final one
        assert all(p.parent == run and p.name != "checkpoint" for p in algo.saved)
        assert _contents(ckpt)["state.pkl"] == "2"  # the final save, whole
        assert (ckpt / "policy.vicsek.json").is_file() and res["sidecar"] == \
            str(ckpt / "policy.vicsek.json")
        assert sorted(p.name for p in run.iterdir() if p.name.startswith("checkpoint")) == \
            ["checkpoint"]
