"""Bad input to ``vicsek evaluate``: refused before any episode runs with one line on stderr
naming the flag, the value and what is allowed (exit 2); a run where some pair cannot run
exits 1 with a line per cause; an earlier evaluation is never replaced by an empty one."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from vicsek_env.cli import main


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture
def earlier(tmp_path):
    """An output folder holding an earlier evaluation (bytes recorded) and a plain file."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "evaluation.csv").write_text("policy,env_id\nearlier,run\n")
    (tmp_path / "afile").write_text("x")
    return tmp_path


def _run(argv, capsys) -> tuple[int, str]:
    try:
        rc = main(["evaluate", *argv])
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr().err


SMALL = ["--override", "n=5", "--seeds", "1", "--no-gif", "--no-plots"]

CASES = [  # argv, what the one line must say
    (["--seeds", "0"], "--seeds 0 is invalid: must be an integer >= 1"),
    (["--seeds", "-3"], "--seeds -3 is invalid"),
    (["--seeds", "x"], "--seeds 'x' is invalid: expected INT"),
    (["--max-steps", "-1"], "--max-steps -1 is invalid: must be an integer >= 1"),
    (["--max-steps", "0"], "--max-steps 0 is invalid"),
    (["--override", "noequals"], "--override 'noequals' is invalid: expected KEY=VALUE"),
    (["--override", "=3"], "--override '=3' is invalid: expected KEY=VALUE"),
    (["--override", "nosuch=3"], "nosuch = 3 is not an option"),
    (["--override", "n=1"], "VicsekParams.n = 1 is invalid"),
    (["--override", "eta=-1"], "UniformNoise.eta = -1 is invalid"),
    (["--override", "delta=5"], "ControlConfig.delta = 5.0 is invalid"),
    (["--policy", "nosuch"], "--policy 'nosuch' is invalid"),
    (["--policy", "lem3+nosuch"], "--policy 'lem3+nosuch' is invalid"),
    (["--policy", "nosuchprefix:x"], "no loader for prefix"),
    (["--policy", "sb3:/nonexistent/model.zip"], "does not exist"),
    (["--env", "vicsek/nosuch-v0"], "--env 'vicsek/nosuch-v0' is invalid: not a registered"),
    (["--env", "order"], "--env 'order' is invalid"),
    (["--env", "vicsek/disorder-v0"], "--env 'vicsek/disorder-v0' is invalid"),
    (["--policy", "zoo:nosuch"], "--policy 'zoo:nosuch' is invalid: zoo:nosuch is not in the zoo"),
    (["--policy", "rllib:/nonexistent/ckpt"], "is not a directory"),
    (["--gif", "lem3"], "--gif 'lem3' is invalid: expected POLICY@ENV"),
    (["--gif", "lem3@vicsek/disorder-v0"], "--gif 'vicsek/disorder-v0' is invalid"),
    (["--gif", "@vicsek/order-v1"], "expected POLICY@ENV"),
    (["--gif", "lem3@vicsek/nosuch-v0"], "--gif 'vicsek/nosuch-v0' is invalid"),
    (["--gif", "nosuch@vicsek/order-v1"], "--gif 'nosuch' is invalid"),
    (["--uncertainty", "bogus"], "--uncertainty 'bogus' is invalid"),
    (["--pairing", "bogus"], "--pairing 'bogus' is invalid"),
    (["--no-such-flag"], "--no-such-flag"),
]


@pytest.mark.parametrize("argv, says", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_changes(argv, says, earlier, capsys):
    before = sha(earlier / "out" / "evaluation.csv")
    rc, err = _run(["--out", str(earlier / "out"), *argv], capsys)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says in lines[0], lines[0]
    assert lines[0].startswith("vicsek evaluate:")
    assert sha(earlier / "out" / "evaluation.csv") == before
    assert sorted(p.name for p in (earlier / "out").iterdir()) == ["evaluation.csv"]


def test_a_plain_sb3_zip_without_sidecar_needs_env(earlier, capsys, tmp_path):
    """No sidecar and no --env: one line saying what the sidecar is and to give --env; the
    zip is never unpickled (it is not even a real model)."""
    import zipfile

    model = tmp_path / "plain.zip"
    with zipfile.ZipFile(model, "w") as zf:
        zf.writestr("data", "{}")
    rc, err = _run(["--out", str(earlier / "out"), "--policy", f"sb3:{model}", *SMALL], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "no sidecar" in err and "--env" in err and "trained with" in err


def test_the_retired_id_names_its_successor(earlier, capsys):
    rc, err = _run(["--out", str(earlier / "out"), "--env", "vicsek/disorder-v0", *SMALL], capsys)
    assert rc == 2 and "disorder-v1" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("out", ["afile", "afile/sub"])
def test_a_file_shaped_out_is_refused_before_the_run(out, earlier, capsys):
    rc, err = _run(["--out", str(earlier / out), "--policy", "zero",
                    "--env", "vicsek/order-II-v0", *SMALL], capsys)
    assert rc == 2 and "--out" in err and len(err.strip().splitlines()) == 1
    assert (earlier / "afile").read_text() == "x"


def test_a_pair_that_cannot_run_exits_1_and_keeps_the_earlier_results(earlier, capsys):
    # lem1 is System II only: on a System I id it cannot run, so nothing ran.
    before = sha(earlier / "out" / "evaluation.csv")
    rc, err = _run(["--out", str(earlier / "out"), "--policy", "lem1", "--env",
                    "vicsek/disorder-v1", "--pairing", "all", *SMALL], capsys)
    assert rc == 1
    assert "lem1 on vicsek/disorder-v1 did not run" in err and "System II" in err
    assert "nothing ran" in err
    assert sha(earlier / "out" / "evaluation.csv") == before


def test_some_pairs_ran_exit_1_and_their_results_are_written(earlier, capsys):
    rc, err = _run(["--out", str(earlier / "out"), "--policy", "lem1", "--env",
                    "vicsek/disorder-v1", "--env", "vicsek/order-II-v0", "--pairing", "all",
                    *SMALL], capsys)
    assert rc == 1 and err.count("did not run") == 1
    text = (earlier / "out" / "evaluation.csv").read_text()
    assert "lem1,vicsek/order-II-v0" in text and "earlier" not in text
    assert not [p for p in (earlier / "out").iterdir() if p.name.startswith(".")]


def test_a_clean_run_exits_0(earlier, capsys):
    rc, err = _run(["--out", str(earlier / "out"), "--policy", "order", "--env",
                    "vicsek/order-II-v0", *SMALL], capsys)
    assert rc == 0, err


def test_results_that_cannot_be_moved_into_out_stay_and_the_message_says_where(
        earlier, capsys, monkeypatch):
    import agents.evaluate as ev
    from vicsek_env.science import checkpoint

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied", str(dst))

    monkeypatch.setattr(checkpoint.os, "replace", refuse)  # publish's renames
    lines: list[str] = []
    out = ev.main(["order"], ["vicsek/order-II-v0"], seeds=1, out=str(earlier / "out"),
                  overrides={"n": 5}, gif=None, plots=False, log=lines.append)
    msg = [x for x in lines if "could not write into" in x]
    assert msg and "the results are in" in msg[0]
    kept = Path(msg[0].split("the results are in ")[1].strip("'"))
    assert (kept / "evaluation.csv").exists() and out["files"]
    assert all(f.exists() for f in out["files"])
    assert (earlier / "out" / "evaluation.csv").read_text().startswith("policy,env_id\nearlier")


def test_help_and_docstring_say_that_loading_a_model_runs_pickle(capsys):
    import agents.evaluate as ev

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    assert "pickle" in capsys.readouterr().out
    assert "pickle" in ev.__doc__ and "pickle" in ev.main.__doc__
