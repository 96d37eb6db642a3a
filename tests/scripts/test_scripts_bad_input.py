"""Bad arguments to the scripts under ``scripts/``: each is refused before any work (no run
directory, no Ray, no training, no file written) with one line on stderr naming the flag, the
value and what is allowed, and exit status 2 (the ``vicsek evaluate`` rule)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from extras import require
from refusal import boom as _boom
from refusal import files, refused_cleanly
from refusal import refused as _refused
from script_loader import ROOT, load_script

# ---- train_sb3.py ----------------------------------------------------------------------------

SB3_CASES = [  # argv, what the one line must say
    (["--env-id", "vicsek/bogus-v1"], "--env-id 'vicsek/bogus-v1' is invalid: not a registered"),
    (["--seed", "-1"], "--seed -1 is invalid: must be an integer in [0, 2**32)"),
    (["--seed", str(2**32)], f"--seed {2**32} is invalid"),
    (["--n", "1"], "--n 1 is invalid for vicsek/order-II-v0: VicsekParams.n = 1"),
    (["--eta", "nan"], "--eta nan is invalid for vicsek/order-II-v0"),
    (["--max-steps", "0"], "--max-steps 0 is invalid for vicsek/order-II-v0"),
    (["--num-copies", "0"], "--num-copies 0 is invalid: must be an integer >= 1"),
    (["--overrides", "n=3"], "--overrides 'n=3' is invalid: not JSON"),
    (["--overrides", "[1]"], "--overrides '[1]' is invalid: must be a JSON object"),
    (["--overrides", '{"bogus": 1}'], "--overrides '{\"bogus\": 1}' is invalid for "
     "vicsek/order-II-v0: bogus = 1 is not an option"),
    (["--overrides", '{"n": 1}'], "--overrides '{\"n\": 1}' is invalid for vicsek/order-II-v0"),
    (["--learning-rate", "-1"], "--learning-rate -1.0 is invalid: must be a finite number > 0"),
    (["--learning-rate", "nan"], "--learning-rate nan is invalid"),
    (["--gamma", "2"], "--gamma 2.0 is invalid: must be a number in [0, 1]"),
    (["--gae-lambda", "-0.1"], "--gae-lambda -0.1 is invalid"),
    (["--clip-range", "0"], "--clip-range 0.0 is invalid"),
    (["--ent-coef", "inf"], "--ent-coef inf is invalid"),
    (["--batch-size", "0"], "--batch-size 0 is invalid: must be an integer >= 2 (PPO)"),
    (["--n-steps", "0"], "--n-steps 0 is invalid: must be an integer >= 1"),
    (["--n-epochs", "0"], "--n-epochs 0 is invalid"),
    (["--net-arch", "abc"], "--net-arch 'abc' is invalid: must be comma-separated integer"),
    (["--net-arch", "64,0"], "--net-arch '64,0' is invalid"),
    (["--runs-dir", "afile"], "--runs-dir 'afile' is invalid: it is a file, not a directory"),
    (["--figure", "afile/x.png"], "--figure 'afile/x.png' is invalid:"),
    (["--eval-episodes", "0"], "--eval-episodes 0 is invalid: must be an integer >= 1"),
    (["--eval-every", "-1"], "--eval-every -1 is invalid: must be an integer >= 0"),
    (["--eval-steps", "0"], "--eval-steps 0 is invalid"),
    (["--checkpoint-every", "-5"], "--checkpoint-every -5 is invalid"),
    (["--baselines", "bogus"], "--baselines 'bogus' is invalid: 'bogus'"),
    (["--baselines", "zero,lem3+nosuch"], "--baselines 'zero,lem3+nosuch' is invalid"),
    (["--total-timesteps", "-1"], "--total-timesteps -1 is invalid: must be an integer >= 1"),
    (["--total-timesteps", "0"], "--total-timesteps 0 is invalid"),
    (["--max-minutes", "-1"], "--max-minutes -1.0 is invalid: must be a finite number"),
    (["--max-minutes", "nan"], "--max-minutes nan is invalid"),
    (["--torch-threads", "0"], "--torch-threads 0 is invalid: must be an integer >= 1"),
    (["--exp-name", "a/b"], "--exp-name 'a/b' is invalid"),
    (["--init-model", "missing.zip"], "--init-model 'missing.zip' is invalid: no such file"),
    (["--residual-scale", "0.5"], "--residual-scale 0.5 is invalid without --residual"),
    (["--task", "nope"], "--task 'nope' is invalid"),
    (["--task", "order", "--overrides", "x"], "--overrides 'x' is invalid: not JSON"),
    (["--task", "order", "--n", "1"], "--n 1 is invalid for vicsek/order-v1"),
    (["--form", "central", "--num-copies", "1", "--n-steps", "1"],
     "--n-steps 1 is invalid with 1 slot"),
]


@pytest.mark.parametrize("argv, says", SB3_CASES, ids=[" ".join(c[0]) for c in SB3_CASES])
def test_train_sb3_refuses_bad_input_before_the_run_directory(argv, says, work, capsys,
                                                              monkeypatch):
    mod = load_script("train_sb3")
    for name in ("train", "build_env", "build_model"):
        monkeypatch.setattr(mod, name, _boom)
    # No run directory, no args.json.
    refused_cleanly(mod.main, ["--runs-dir", str(work / "runs"), "--no-progress", *argv],
                    capsys, "train_sb3.py", says, work)


def test_train_sb3_refuses_a_bad_device(work, capsys, monkeypatch):
    require("torch", "train")  # a skip locally, a failure under CI
    mod = load_script("train_sb3")
    monkeypatch.setattr(mod, "train", _boom)
    for value in ("bogus", "cuda:x"):
        line = _refused(mod.main, ["--runs-dir", "runs", "--device", value], capsys)
        assert f"--device {value!r} is invalid: not a torch device" in line, line
    assert not (work / "runs").exists()


def test_train_sb3_train_validates_too(work, monkeypatch):
    """``train`` called with args built in code checks them before the run directory."""
    import dataclasses

    mod = load_script("train_sb3")
    monkeypatch.setattr(mod, "build_env", _boom)
    args = dataclasses.replace(mod.parse_args(["--runs-dir", "runs"]), total_timesteps=-1)
    with pytest.raises(ValueError, match="--total-timesteps -1 is invalid"):
        mod.train(args)
    assert not (work / "runs").exists()


def test_train_sb3_good_input_still_parses(work):
    mod = load_script("train_sb3")
    a = mod.parse_args(["--n", "5", "--eta", "0.4", "--overrides", '{"K": 3}', "--runs-dir",
                        "runs", "--figure", "figs/x.png", "--net-arch", "32", "--device",
                        "auto", "--baselines", "zero,lem1+random"])
    assert (a.n, a.eta, a.net_arch) == (5, 0.4, "32")
    for task in ("order", "disorder", "spread", "turn", "disconnect"):
        mod.parse_args(["--task", task])  # every preset passes the checks
    assert not (work / "runs").exists() and not (work / "figs").exists()


def test_train_sb3_script_exit_status(tmp_path):
    """As a process: exit 2, one stderr line, nothing created (the reviewed command)."""
    (tmp_path / "afile").write_text("x")
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_sb3.py"),
                          "--total-timesteps", "100", "--no-vicsek-evaluate", "--runs-dir", "rr",
                          "--env-id", "vicsek/bogus-v1"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "--env-id" in out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


# ---- train_rllib.py ------------------------------------------------------------------------

RLLIB_CASES = [
    (["--env-id", "bogus"], "--env-id 'bogus' is invalid: not a registered env id"),
    (["--seed", "-1"], "--seed -1 is invalid"),
    (["--n", "1"], "--n 1 is invalid"),
    (["--overrides", "{"], "--overrides '{' is invalid: not JSON"),
    (["--iterations", "0"], "--iterations 0 is invalid: must be an integer >= 1"),
    (["--train-batch-size", "0"], "--train-batch-size 0 is invalid"),
    (["--minibatch-size", "5000"], "--minibatch-size 5000 is invalid: must be <= "
     "--train-batch-size (4000)"),
    (["--num-epochs", "0"], "--num-epochs 0 is invalid"),
    (["--lr", "0"], "--lr 0.0 is invalid"),
    (["--gamma", "1.5"], "--gamma 1.5 is invalid"),
    (["--net-arch", "x"], "--net-arch 'x' is invalid"),
    (["--num-env-runners", "-1"], "--num-env-runners -1 is invalid"),
    (["--num-cpus", "0"], "--num-cpus 0 is invalid"),
    (["--eval-episodes", "-1"], "--eval-episodes -1 is invalid"),
    (["--baselines", "nope"], "--baselines 'nope' is invalid"),
    (["--runs-dir", "afile"], "--runs-dir 'afile' is invalid"),
    (["--max-minutes", "0"], "--max-minutes 0.0 is invalid"),
    (["--task", "disconnect", "--seed", "-2"], "--seed -2 is invalid"),
]


@pytest.mark.parametrize("argv, says", RLLIB_CASES, ids=[" ".join(c[0]) for c in RLLIB_CASES])
def test_train_rllib_refuses_bad_input_before_ray(argv, says, work, capsys, monkeypatch):
    mod = load_script("train_rllib")
    monkeypatch.setattr(mod, "_ray", _boom)  # Ray must not be imported, let alone started
    monkeypatch.setattr(mod, "train", _boom)
    refused_cleanly(mod.main, ["--runs-dir", str(work / "runs"), *argv], capsys,
                    "train_rllib.py", says, work)


def test_train_rllib_train_validates_before_ray(work, monkeypatch):
    import dataclasses

    mod = load_script("train_rllib")
    monkeypatch.setattr(mod, "_ray", _boom)
    args = dataclasses.replace(mod.parse_args(["--runs-dir", "runs"]), seed=-1)
    with pytest.raises(ValueError, match="--seed -1 is invalid"):
        mod.train(args)
    assert not (work / "runs").exists()


# ---- check_tasks.py ------------------------------------------------------------------------

@pytest.mark.parametrize("argv, says", [
    (["--seed", "-1"], "--seed -1 is invalid: must be an integer >= 0"),
    (["--episodes", "0"], "--episodes 0 is invalid: must be an integer >= 1"),
    (["--ids", "vicsek/bogus-v1"], "--ids 'vicsek/bogus-v1' is invalid: not a registered"),
])
def test_check_tasks_refuses_bad_input(argv, says, capsys, monkeypatch):
    import agents.need_control as need_control

    monkeypatch.setattr(need_control, "rates", _boom)
    mod = load_script("check_tasks")
    line = _refused(mod.main, argv, capsys)
    assert line.startswith("check_tasks.py: ") and says in line, line


# ---- evaluate_baselines.py: the same refusals as `vicsek evaluate` ---------------------------

EVAL_CASES = [
    (["--seeds", "0"], "--seeds 0 is invalid: must be an integer >= 1"),
    (["--env", "vicsek/bogus-v1"], "--env 'vicsek/bogus-v1' is invalid: not a registered"),
    (["--out", "afile"], "--out 'afile' is invalid: it is a file, not a directory"),
    (["--override", "nosuch=3"], "nosuch = 3 is not an option"),
    (["--policy", "nosuch"], "--policy 'nosuch' is invalid"),
]


@pytest.mark.parametrize("argv, says", EVAL_CASES, ids=[" ".join(c[0]) for c in EVAL_CASES])
def test_evaluate_baselines_validates_as_vicsek_evaluate(argv, says, work, capsys,
                                                         monkeypatch):
    mod = load_script("evaluate_baselines")
    monkeypatch.setattr(mod, "evaluate_config", _boom)
    before = files(work)
    full = argv if "--out" in argv else ["--out", "out", *argv]
    line = _refused(mod.main, full, capsys)
    assert line.startswith("evaluate_baselines.py: ") and says in line, line
    # the same refusal as `vicsek evaluate`
    from vicsek_env.cli import main as vicsek

    line2 = _refused(lambda a: vicsek(["evaluate", *a]), full, capsys)
    assert line2.split(": ", 1)[1] == line.split(": ", 1)[1]
    assert files(work) == before


def test_evaluate_baselines_script_exit_status(tmp_path):
    (tmp_path / "afile").write_text("x")
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate_baselines.py"),
                          "--out", "afile"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines() == [
        "evaluate_baselines.py: --out 'afile' is invalid: it is a file, not a directory"]
    assert (tmp_path / "afile").read_text() == "x"


# ---- benchmark_table.py --------------------------------------------------------------------

TABLE_CASES = [
    (["--doc", "afile/x.md"], "--doc 'afile/x.md' is invalid"),
    (["--figure", "afile/x.png"], "--figure 'afile/x.png' is invalid"),
    (["--doc", "."], "--doc '.' is invalid: it is a directory"),
    (["--out-dir", "afile"], "--out-dir 'afile' is invalid: it is a file"),
    (["--zoo", "--zoo-dir", "afile"], "--zoo-dir 'afile' is invalid"),
    (["--train-args=--num-copies 0"], "--num-copies 0 is invalid"),
    (["--overrides", '{"n": 1}'], "is invalid for vicsek/order-v1: VicsekParams.n = 1"),
    (["--train-args=--net-arch 'x"], "--train-args \"--net-arch 'x\" is invalid"),
]


@pytest.mark.parametrize("argv, says", TABLE_CASES, ids=[" ".join(c[0]) for c in TABLE_CASES])
def test_benchmark_table_checks_outputs_before_training(argv, says, work, capsys, monkeypatch):
    mod = load_script("benchmark_table")
    for name in ("run", "run_task", "train_task"):
        monkeypatch.setattr(mod, name, _boom)
    base = ["--tasks", "order", "--out-dir", "bt", "--doc", "bt.md", "--figure", "bt.png"]
    refused_cleanly(mod.main, [*base, *argv], capsys, "benchmark_table.py", says, work)


# ---- benchmark.py --------------------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["--torchrl-device", "bogus", "--skip-core", "--skip-env"],
    ["--torchrl-device", "cuda:x", "--skip-core", "--skip-env"],
    ["--torchrl-device", "bogus", "--skip-core", "--skip-torchrl"],
])
def test_benchmark_refuses_a_bad_torchrl_device_without_torch(argv, capsys, monkeypatch):
    mod = load_script("benchmark")
    for name in ("torchrl_rows", "controlled_case", "core_case"):
        monkeypatch.setattr(mod, name, _boom)
    line = _refused(mod.main, argv, capsys)
    assert line.startswith(f"benchmark.py: --torchrl-device {argv[1]!r} is invalid"), line


def test_benchmark_parses_the_torchrl_device_with_torch_when_the_rows_run(capsys, monkeypatch):
    torch = require("torch", "train")  # a skip locally, a failure under CI
    mod = load_script("benchmark")
    for name in ("torchrl_rows", "controlled_case", "core_case"):
        monkeypatch.setattr(mod, name, _boom)
    line = _refused(mod.main, ["--torchrl-device", "bogus", "--skip-core"], capsys)
    assert "--torchrl-device 'bogus' is invalid: not a torch device" in line, line
    if not torch.cuda.is_available():
        line = _refused(mod.main, ["--torchrl-device", "cuda", "--skip-core"], capsys)
        assert "CUDA is not available" in line, line


def test_benchmark_accepts_a_good_device_when_the_rows_are_skipped(monkeypatch):
    mod = load_script("benchmark")
    args = mod.parse(mod.Args, ["--torchrl-device", "cuda:0", "--skip-env"], validate=True)
    assert args.torchrl_device == "cuda:0"
