"""vicsek sweep: every TOML key type-checked (one line, exit 2), options that do not apply
refused, bad densities refused before any work (review of bad-input defects 1, 2 and 4)."""

from __future__ import annotations

import re

import pytest

from vicsek_env.cli import UsageError, main
from vicsek_env.science import sweep as sw

BAD_TOML = [
    ('n = "abc"', "n = 'abc' is invalid: must be an integer, or a list of them"),
    ("n = [10, true]", "n = [10, True] is invalid: must be an integer"),
    ("n = 1.5", "n = 1.5 is invalid: must be an integer"),
    ('plots = "no"', "plots = 'no' is invalid: must be true or false"),
    ('quiet = "no"', "quiet = 'no' is invalid: must be true or false"),
    ("fresh = 1", "fresh = 1 is invalid: must be true or false"),
    ('system = "III"', "system = 'III' is invalid: must be 'I' or 'II', or a list of them"),
    ('boundary = "torus"', "boundary = 'torus' is invalid: must be 'periodic' or 'open'"),
    ('eta = [0.5, "x"]', "eta = [0.5, 'x'] is invalid: must be a number, or a list of them"),
    ("eta = [0.5, false]", "eta = [0.5, False] is invalid: must be a number"),
    ("steps = 1.5", "steps = 1.5 is invalid: must be an integer"),
    ("jobs = true", "jobs = True is invalid: must be an integer"),
    ('radius_max = "2"', "radius_max = '2' is invalid: must be a number"),
    ('eps = "0.1"', "eps = '0.1' is invalid: must be a number"),
    ("out_dir = 5", "out_dir = 5 is invalid: must be a string"),
    ('format = "xlsx"', "format = 'xlsx' is invalid: must be 'csv' or 'parquet'"),
    ("n = {a = 1}", "n = {'a': 1} is invalid: must be an integer"),
    ("sweep = 5", "sweep = 5 is invalid: must be a table"),
]


def _refused(argv, capsys, tmp_path):
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--steps", "20", "--seeds", "1", "--jobs", "1", "--no-plots", "--quiet",
              "--out-dir", str(tmp_path / "o"), *argv])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()
    return err


@pytest.mark.parametrize("text, message", BAD_TOML, ids=[t for t, _ in BAD_TOML])
def test_every_toml_key_is_type_checked(text, message, tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text(text + "\n")
    err = _refused(["--config", str(f)], capsys, tmp_path)
    assert f"--config {str(f)!r}: {message}" in err, err


def test_a_bad_toml_value_is_a_usage_error_not_a_type_error(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[sweep]\nn = "abc"\n')
    with pytest.raises(UsageError, match=r"n = 'abc' is invalid"):
        sw.SweepConfig(config=str(f)).validate()
    with pytest.raises(UsageError, match=r"n = 'abc' is invalid"):
        sw.grid_points(sw.SweepConfig(config=str(f)))


def test_valid_toml_values_are_read_as_before(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('n = 6\neta = [1, 1.5]\nsystem = ["I", "II"]\nplots = false\nquiet = true\n'
                 'radius_max = 2\nL = [3]\nout-dir = "x"\njobs = 2\n')
    r = sw.resolved(sw.SweepConfig(config=str(f)))
    assert r.n == (6,) and r.eta == (1, 1.5) and r.system == ("I", "II")
    assert r.plots is False and r.quiet is True and r.radius_max == 2 and r.L == (3,)
    assert r.out_dir == "x" and r.jobs == 2
    assert len(sw.grid_points(r)) == 2 * 2 * 3


@pytest.mark.parametrize("argv, message", [
    (["--noise", "gaussian", "--sigma", "0.1", "--eta", "2"],
     "--eta 2.0 does not apply to --noise gaussian (its sizes are --sigma)"),
    (["--L", "5", "--density", "1"], "--density 1.0 does not apply with --L 5.0"),
    (["--density", "0"], "--density 0.0 is invalid: must be a finite number > 0"),
    (["--density", "-1"], "--density -1.0 is invalid"),
    (["--density", "inf"], "--density inf is invalid"),
    (["--density", "nan"], "--density nan is invalid"),
    (["--eta", "nan"], "--eta nan is invalid: must be a finite half-width > 0"),
    (["--v", "0"], "--v 0.0 is invalid"),
])
def test_options_that_do_not_apply_and_bad_sizes_are_refused(argv, message, tmp_path, capsys):
    err = _refused(["--n", "5", *argv], capsys, tmp_path)
    assert message in err, err


def test_gaussian_and_L_sweeps_still_validate(tmp_path):
    cfg = sw.SweepConfig(noise="gaussian", sigma=(0.1, 0.2), n=(5,), L=(3.0,), steps=20,
                         seeds=1, out_dir=str(tmp_path / "o"))
    assert cfg.validate() is cfg and len(sw.grid_points(cfg)) == 2


# ---- output paths checked before any point runs (second review) ----------------------------


@pytest.mark.parametrize("blocker, match", [
    ("results.csv", r"--out-dir '.*o' is invalid: the sweep writes '.*results.csv', which is a directory; "
                r"remove it or choose another --out-dir"),
    ("sweep_info.json", r"--out-dir '.*o' is invalid: the sweep writes '.*sweep_info.json', which is a directory; "
                r"remove it or choose another --out-dir"),
    ("phase.png", r"--out-dir '.*o' is invalid: the sweep writes '.*phase.png', which is a directory; "
                r"remove it or choose another --out-dir"),
])
def test_an_output_the_sweep_cannot_write_is_refused_before_work(blocker, match, capsys,
                                                                 tmp_path):
    out = tmp_path / "o"
    (out / blocker).mkdir(parents=True)
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--n", "10", "--eta", "0.5", "--steps", "20", "--seeds", "1",
              "--jobs", "1", "--quiet", "--out-dir", str(out)])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert re.search(match, err), err
    assert not (out / "points").exists()  # no point ran


def test_a_points_file_in_the_way_is_refused(capsys, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "points").write_text("x")
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--n", "10", "--eta", "0.5", "--steps", "20", "--seeds", "1",
              "--jobs", "1", "--quiet", "--no-plots", "--out-dir", str(out)])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "points' is a file" in err, err
    assert (out / "points").read_text() == "x"
