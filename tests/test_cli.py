"""The one configuration surface: ``vicsek_env.cli`` (tyro over dataclasses with field
docstrings) behind every ``vicsek`` command and every script."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path
from types import SimpleNamespace

import pytest
from script_loader import load_script

from vicsek_env import cli
from vicsek_env.cli import Command, field_docs, main, parse
from vicsek_env.science.reproduce import ReproduceOptions
from vicsek_env.science.simulate import SimulateOptions

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {ep.name: ep.load() for ep in entry_points(group=cli.GROUP)}
CONFIG_COMMANDS = sorted(n for n, c in COMMANDS.items() if isinstance(c, Command))


def _script(name: str):
    return load_script(name)


def _shortest_doc(cls: type) -> str:
    docs = field_docs(cls)
    return min(docs.values(), key=len)


def _exit_code(fn, *args) -> int:
    with pytest.raises(SystemExit) as info:
        fn(*args)
    return info.value.code


def test_the_entry_points_are_commands():
    assert set(CONFIG_COMMANDS) == set(COMMANDS) >= {"simulate", "reproduce", "envs", "evaluate"}
    for name in CONFIG_COMMANDS:
        cmd = COMMANDS[name]
        assert cmd.name == name and dataclasses.is_dataclass(cmd.config) and cmd.help


def test_vicsek_alone_prints_the_commands_and_returns_2(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out
    assert COMMANDS["simulate"].help in out


def test_vicsek_help_lists_every_command_with_its_help(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in CONFIG_COMMANDS:
        assert f"  {name}" in out and COMMANDS[name].help in out
    assert "run baseline / learned policies" in out  # evaluate


def test_unknown_command_returns_2(capsys):
    assert main(["no-such-command"]) == 2
    assert "unknown command" in capsys.readouterr().err


@pytest.mark.parametrize("name", CONFIG_COMMANDS)
def test_every_command_help_shows_its_field_docs(name, capsys):
    assert _exit_code(main, [name, "--help"]) == 0
    out = capsys.readouterr().out
    cmd = COMMANDS[name]
    assert f"vicsek {name}" in out
    fields = dataclasses.fields(cmd.config)
    if not fields:  # `vicsek envs` takes no options: its help is the description
        assert (cmd.description or cmd.help) in out
        return
    for f in fields:
        assert "--" + f.name.replace("_", "-") in out, f.name
    assert _shortest_doc(cmd.config) in out
    assert set(field_docs(cmd.config)) == {f.name for f in fields}  # a docstring per field


@pytest.mark.parametrize("name", CONFIG_COMMANDS)
def test_cli_defaults_are_the_dataclass_defaults(name):
    cls = COMMANDS[name].config
    assert parse(cls, [], prog=f"vicsek {name}") == cls()


@pytest.mark.parametrize("argv", [
    ["simulate", "--n", "x"],
    ["simulate", "--system", "III"],
    ["simulate", "--record-dtype", "float16"],
    ["simulate", "--no-such-flag"],
    ["reproduce", "--figures", "5"],
    ["reproduce", "--fig4-noise", "sd"],
    ["reproduce", "--eps", "big"],
    ["envs", "--anything"],
])
def test_a_bad_value_exits_with_code_2(argv, capsys):
    assert _exit_code(main, argv) == 2
    assert capsys.readouterr().err  # the error goes to stderr


def test_simulate_keeps_every_flag_spelling():
    argv = ["--system", "II", "--boundary", "open", "--n", "12", "--L", "3", "--v", "0.05",
            "--radius", "0.5", "--radius-max", "1.5", "--noise", "gaussian", "--eta", "0.4",
            "--sigma", "0.2", "--steps", "7", "--batch", "2", "--seed", "3", "--out", "o.npz",
            "--quiet", "--record-stride", "2", "--record-dtype", "float32",
            "--components-every", "5", "--snapshot-every", "4", "--checkpoint-every", "3",
            "--checkpoint", "ck", "--resume", "--chunk", "16"]
    o = parse(SimulateOptions, argv)
    assert o == SimulateOptions(
        system="II", boundary="open", n=12, L=3.0, v=0.05, radius=0.5, radius_max=1.5,
        noise="gaussian", eta=0.4, sigma=0.2, steps=7, batch=2, seed=3, out="o.npz",
        quiet=True, record_stride=2, record_dtype="float32", components_every=5,
        snapshot_every=4, checkpoint_every=3, checkpoint="ck", resume=True, chunk=16)
    # every flag parses, but --eta does not apply to --noise gaussian: refused, not dropped
    with pytest.raises(ValueError, match=r"--eta 0\.4 does not apply to --noise gaussian"):
        o.params()
    p = dataclasses.replace(o, eta=None).params()
    assert p.n == 12 and p.system == "II" and p.boundary == "open"
    assert parse(SimulateOptions, ["--noise", "gaussian", "--variance", "0.06"]
                 ).params().noise.variance == pytest.approx(0.06)
    with pytest.raises(ValueError, match="only one of --sigma and --variance"):
        parse(SimulateOptions, ["--noise", "gaussian", "--sigma", "1", "--variance", "1"]
              ).params()


def test_reproduce_keeps_every_flag_spelling():
    argv = ["--full", "--steps", "10", "--seed", "2", "--jobs", "3", "--out-dir", "d",
            "--fig4-n", "20", "--fig4-noise", "std", "--figures", "1", "2", "--eps", "0.2",
            "--ordered", "0.8", "--disordered", "0.4", "--min-moments", "2",
            "--excursion-thresholds", "0.5", "0.3", "0.1", "--spread-threshold", "3",
            "--tail-quantile", "0.6", "--spread-tail-quantile", "0.8", "--burn-in", "1",
            "--no-plots", "--save-runs", "--quiet"]
    assert parse(ReproduceOptions, argv) == ReproduceOptions(
        full=True, steps=10, seed=2, jobs=3, out_dir="d", fig4_n=20, fig4_noise="std",
        figures=(1, 2), eps=0.2, ordered=0.8, disordered=0.4, min_moments=2,
        excursion_thresholds=(0.5, 0.3, 0.1), spread_threshold=3.0, tail_quantile=0.6,
        spread_tail_quantile=0.8, burn_in=1, plots=False, save_runs=True, quiet=True)


def test_bools_also_take_a_value_and_none_any_case():
    assert parse(ReproduceOptions, ["--plots", "false"]).plots is False
    assert parse(ReproduceOptions, ["--plots=no", "--quiet", "true"]).quiet is True
    assert parse(ReproduceOptions, ["--steps", "none", "--jobs", "None"]).steps is None
    assert _exit_code(parse, ReproduceOptions, ["--steps", "nothing"]) == 2


def test_an_unavailable_command_is_listed_with_its_import_error(monkeypatch, capsys):
    def broken():
        raise ImportError("No module named 'an_optional_extra'")

    eps = {"broken": SimpleNamespace(name="broken", load=broken), **cli._commands()}
    monkeypatch.setattr(cli, "_commands", lambda: eps)
    assert main(["--help"]) == 0
    assert "broken" in capsys.readouterr().out.split("(unavailable: No module named")[0]
    with pytest.raises(SystemExit, match="an_optional_extra"):
        main(["broken"])


def test_an_entry_point_that_is_not_a_command_is_listed_unavailable(monkeypatch, capsys):
    monkeypatch.setattr(cli, "_commands", lambda: {
        "old": SimpleNamespace(name="old", value="x:register_cli", load=lambda: print)})
    assert main(["--help"]) == 0
    assert "not a vicsek_env.cli.Command" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="not a vicsek_env.cli.Command"):
        main(["old"])


def test_field_docs_reads_the_string_under_each_field():
    @dataclasses.dataclass
    class Base:
        a: int = 1
        """the a"""

    @dataclasses.dataclass
    class Child(Base):
        b: str = "x"
        """the b, over
        two lines"""
        c: float = 0.0

    assert field_docs(Child) == {"a": "the a", "b": "the b, over two lines"}


SCRIPTS = {  # script -> how it parses argv
    "reproduce_paper": "parse_args",
    "evaluate_baselines": "parse_args",
    "train_sb3": "parse_args",
    "train_rllib": "parse_args",
    "bench_env": "main",
    "bench_vecenv": "main",
    "benchmark": "main",
}


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_script_help_shows_its_field_docs(name, capsys):
    mod = _script(name)
    assert _exit_code(getattr(mod, SCRIPTS[name]), ["--help"]) == 0
    out = capsys.readouterr().out
    assert f"{name}.py" in out
    assert set(field_docs(mod.Args)) == {f.name for f in dataclasses.fields(mod.Args)}
    assert _shortest_doc(mod.Args) in out
    for f in dataclasses.fields(mod.Args):
        assert "--" + f.name.replace("_", "-") in out, f.name
    assert parse(mod.Args, []) == mod.Args()  # the CLI defaults are the dataclass's
    assert _exit_code(parse, mod.Args, ["--no-such-flag"]) == 2


def test_reproduce_paper_is_the_options_of_vicsek_reproduce():
    mod = _script("reproduce_paper")
    assert mod.Args is ReproduceOptions
    assert mod.parse_args(["--no-plots", "--figures", "2"]) == ReproduceOptions(
        plots=False, figures=(2,))


def test_no_script_edits_sys_path():
    for path in (ROOT / "scripts").glob("*.py"):
        assert "sys.path" not in path.read_text(), path.name
    assert not (ROOT / "scripts" / "dataclass_args.py").exists()


def test_python_m_vicsek_env_cli_runs_the_commands():
    # run as __main__, the module must still recognise the commands' Command class
    out = subprocess.run([sys.executable, "-m", "vicsek_env.cli", "envs"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "vicsek/order-v1" in out.stdout


def test_the_cli_module_loads_tyro_only_when_parsing():
    code = ("import sys, json\nimport vicsek_env.cli, vicsek_env.science.simulate, "
            "vicsek_env.science.reproduce, vicsek_env.registry\n"
            "print(json.dumps('tyro' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) is False


def test_a_new_run_dir_is_never_shared(tmp_path, monkeypatch):
    """Two runs started in the same second had shared one folder (and one model.zip)."""
    monkeypatch.setattr(cli.time, "time", lambda: 1798085007.4)
    a = cli.new_run_dir(tmp_path / "runs", "vicsek/order-v1", "ppo", 3)
    b = cli.new_run_dir(tmp_path / "runs", "vicsek/order-v1", "ppo", 3)
    c = cli.new_run_dir(tmp_path / "runs", "vicsek/order-v1", "ppo", 3, stamp="20261224-041500")
    assert a.name == "vicsek_order-v1__ppo__3__1798085007"
    assert b.name == "vicsek_order-v1__ppo__3__1798085007_2"
    assert c.name == "vicsek_order-v1__ppo__3__20261224-041500"
    assert all(p.is_dir() and not any(p.iterdir()) for p in (a, b, c))


@pytest.mark.parametrize("out", ["sub/", "sub//"])
def test_an_output_file_path_ending_in_a_slash_is_refused(out, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--n", "5", "--steps", "3", "--out", out])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("is invalid: it is a directory; give a file path") and \
        len(err.splitlines()) == 1, err
    assert not any(tmp_path.iterdir())


def test_a_cuda_index_needs_a_cuda_device():
    from extras import require

    torch = require("torch", "train")
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    index = max(7, count)  # names no device of this machine
    why = r"this machine has" if count else r"CUDA is not available on this machine"
    with pytest.raises(cli.UsageError, match=rf"--device 'cuda:{index}' is invalid: {why}"):
        cli.check_torch_device("--device", f"cuda:{index}")
    cli.check_torch_device("--device", "cpu")
