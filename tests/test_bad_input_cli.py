"""Bad input to every ``vicsek`` command: one line on stderr naming the flag, the value and
what is allowed, exit 2, no traceback, and no earlier output touched."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vicsek_env import __version__
from vicsek_env.cli import main


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture
def place(tmp_path, monkeypatch):
    """A working directory with an earlier output (bytes recorded) and a plain file."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "runs").mkdir()
    earlier = tmp_path / "runs" / "simulate.npz"
    earlier.write_bytes(b"earlier result")
    return tmp_path


SIMULATE = [  # argv, what the one line must say
    (["--n", "x"], "--n 'x' is invalid: expected INT"),
    (["--n", "1"], "--n 1 is invalid: must be an integer >= 2"),
    (["--n", "0"], "--n 0 is invalid"),
    (["--n", "-5"], "--n -5 is invalid"),
    (["--n", "1000000000"], "would allocate about"),
    (["--batch", "1000000000"], "would allocate about"),
    (["--steps", "1000000000"], "would allocate about"),
    (["--batch", "0"], "--batch 0 is invalid: must be an integer >= 1"),
    (["--steps", "-1"], "--steps -1 is invalid: must be an integer >= 0"),
    (["--steps", "1.5"], "--steps '1.5' is invalid: expected INT"),
    (["--seed", "-1"], "--seed -1 is invalid: must be an integer >= 0"),
    (["--seed", "1.7"], "--seed '1.7' is invalid"),
    (["--seed", "true"], "--seed 'true' is invalid"),
    (["--system", "III"], "--system 'III' is invalid: choose from I, II"),
    (["--boundary", "torus"], "--boundary 'torus' is invalid: choose from periodic, open"),
    (["--noise", "cauchy"], "--noise 'cauchy' is invalid: choose from uniform, gaussian"),
    (["--record-dtype", "float16"], "choose from float64, float32"),
    (["--eta", "nan"], "--eta nan is invalid"),
    (["--eta", "-1"], "--eta -1.0 is invalid"),
    (["--eta", "inf"], "--eta inf is invalid"),
    (["--L", "0"], "--L 0.0 is invalid"),
    (["--v", "-1"], "--v -1.0 is invalid"),
    (["--radius", "-1"], "--radius -1.0 is invalid"),
    (["--radius", "1", "--radius-max", "0.5"], "--radius-max 0.5 is invalid"),
    (["--noise", "gaussian", "--sigma", "-1"], "--sigma -1.0 is invalid"),
    (["--noise", "gaussian", "--sigma", "1", "--variance", "1"], "only one of --sigma"),
    (["--noise", "uniform", "--sigma", "0.3"], "--sigma 0.3 does not apply to --noise uniform"),
    (["--variance", "0.3"], "--variance 0.3 does not apply"),
    (["--noise", "gaussian", "--sigma", "1", "--eta", "5"],
     "--eta 5.0 does not apply to --noise gaussian (its size is --sigma or --variance)"),
    (["--noise", "gaussian", "--variance", "1", "--eta", "0.5"],
     "--eta 0.5 does not apply to --noise gaussian"),
    (["--record-stride", "0"], "--record-stride 0 is invalid: must be an integer >= 1"),
    (["--chunk", "0"], "--chunk 0 is invalid: must be an integer >= 1"),
    (["--components-every", "-1"], "--components-every -1 is invalid"),
    (["--snapshot-every", "-1"], "--snapshot-every -1 is invalid"),
    (["--checkpoint-every", "-1"], "--checkpoint-every -1 is invalid"),
    (["--checkpoint", "ck"], "--checkpoint 'ck' does not apply without --checkpoint-every"),
    (["--out", "afile/x.npz"], "--out 'afile/x.npz' is invalid"),
    (["--out", "."], "--out '.' is invalid: it is a directory"),
    (["--out", "runs"], "--out 'runs' is invalid: it is a directory"),
    (["--out", ""], "--out '' is invalid"),
    (["--checkpoint-every", "5", "--checkpoint", "afile"], "--checkpoint 'afile' is invalid"),
    (["--checkpoint-every", "5", "--checkpoint", "afile/ck"], "is a file, not a directory"),
    (["--no-such-flag"], "unrecognized argument '--no-such-flag'"),
    (["--stpes", "5"], "did you mean --steps?"),
    (["--n"], "--n needs a value"),
    (["--quiet", "maybe"], "unrecognized argument 'maybe'"),
    (["stray"], "unrecognized argument 'stray'"),
]

REPRODUCE = [
    (["--steps", "0"], "steps = 0 is invalid"),
    (["--steps", "nothing"], "--steps 'nothing' is invalid"),
    (["--steps", "1000000000000"], "would allocate about"),
    (["--jobs", "0"], "jobs = 0 is invalid"),
    (["--eps", "0.7"], "eps = 0.7 is invalid"),
    (["--eps", "big"], "--eps 'big' is invalid"),
    (["--figures", "5"], "--figures '5' is invalid: choose from 1, 2, 3, 4"),
    (["--fig4-noise", "sd"], "choose from variance, std"),
    (["--fig4-n", "1"], "fig4_n = 1 is invalid"),
    (["--seed", "-1"], "seed = -1 is invalid"),
    (["--burn-in", "2", "--steps", "2"], "burn_in"),
    (["--out-dir", "afile"], "--out-dir 'afile' is invalid: it is a file"),
    (["--out-dir", "afile/sub"], "--out-dir 'afile/sub' is invalid"),
    (["--out-dir", ""], "--out-dir '' is invalid"),
    (["--min-moments", "-1"], "min_moments = -1 is invalid: must be an integer >= 1"),
    (["--min-moments", "0"], "min_moments = 0 is invalid"),
    (["--excursion-thresholds", "nan"], "excursion_thresholds value nan is invalid: each must "
                                        "lie in (0, 1]"),
    (["--excursion-thresholds", "0.5", "-0.1"], "excursion_thresholds value -0.1 is invalid"),
    (["--excursion-thresholds", "1.5"], "excursion_thresholds value 1.5 is invalid"),
    (["--excursion-thresholds", "0.3", "0.3"], "each threshold at most once"),
    (["--spread-threshold", "-1"], "spread_threshold = -1.0 is invalid: must lie in (0, 2 pi)"),
    (["--spread-threshold", "0"], "spread_threshold = 0.0 is invalid"),
    (["--spread-threshold", "nan"], "spread_threshold = nan is invalid"),
    (["--spread-threshold", "7"], "spread_threshold = 7.0 is invalid"),
    (["--ordered", "nan"], "ordered = nan is invalid: must lie in [0, 1]"),
    (["--disordered", "-0.5"], "disordered = -0.5 is invalid: must lie in [0, 1]"),
]

OTHER = [
    (["envs", "--anything"], "unrecognized argument '--anything'"),
    (["evaluate", "--seeds", "x"], "--seeds 'x' is invalid: expected INT"),
    (["evaluate", "--max-steps", "x"], "--max-steps 'x' is invalid"),
    (["evaluate", "--uncertainty", "nosuch"], "--uncertainty 'nosuch' is invalid: choose from"),
    (["evaluate", "--pairing", "some"], "choose from task, all"),
    (["evaluate", "--no-gif", "--gif", "lem3@vicsek/disorder-v1"],
     "--gif 'lem3@vicsek/disorder-v1' does not apply with --no-gif"),
    (["evaluate", "--no-gif", "--gif-all"], "--gif-all does not apply with --no-gif"),
    (["rare-event", "--method", "splitting", "--samples", "5"],
     "--samples does not apply to --method splitting"),
    (["rare-event", "--method", "splitting", "--mixture", "path"],
     "--mixture does not apply to --method splitting"),
    (["rare-event", "--particles", "10"], "--particles does not apply to --method is"),
    (["rare-event", "--replicates", "3"], "--replicates does not apply to --method is"),
    (["rare-event", "--lam", "0.5"], "--lam does not apply to --method is"),
    (["no-such-command"], "unknown command 'no-such-command'"),
    (["simulat"], "did you mean simulate?"),
]

CASES = ([(["simulate", "--quiet", *a], m) for a, m in SIMULATE]
         + [(["reproduce", "--quiet", *a], m) for a, m in REPRODUCE] + OTHER)


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_and_exit_2(place, argv, message, capsys):
    before = {p: sha(p) for p in place.rglob("*") if p.is_file()}
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert message in err, err
    assert "Traceback" not in err
    after = {p: sha(p) for p in place.rglob("*") if p.is_file()}
    assert after == before  # nothing written, nothing changed


def test_the_cli_one_line_in_a_real_process(tmp_path):
    r = subprocess.run([sys.executable, "-W", "ignore::RuntimeWarning", "-m", "vicsek_env.cli",
                        "simulate", "--n", "x"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        "vicsek simulate: --n 'x' is invalid: expected INT (invalid literal for int() with "
        "base 10: 'x') (see vicsek simulate --help)"]


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"vicsek {__version__}"
    assert main(["-V"]) == 0


@pytest.mark.parametrize("seed", [2**63, 2**64 + 5, 10**40])
def test_any_seed_size_runs_and_is_stored_losslessly(tmp_path, seed, capsys):
    out = tmp_path / "o.npz"
    assert main(["simulate", "--quiet", "--n", "5", "--steps", "10", "--seed", str(seed),
                 "--out", str(out)]) == 0
    with np.load(out) as z:
        assert int(z["seed"]) == seed
    from vicsek_env.core.params import VicsekParams
    from vicsek_env.science.simulate import simulate

    res = simulate(VicsekParams(n=5), 10, seed=seed)
    with np.load(out) as z:
        assert np.array_equal(z["phi"], res.phi[0])


def test_a_small_seed_is_still_int64(tmp_path):
    out = tmp_path / "o.npz"
    assert main(["simulate", "--quiet", "--n", "5", "--steps", "3", "--out", str(out)]) == 0
    with np.load(out) as z:
        assert z["seed"].dtype == np.int64 and int(z["seed"]) == 0


def test_an_unwritable_out_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    import vicsek_env.science.simulate as sim

    def boom(*a, **k):  # pragma: no cover - must not be reached
        raise AssertionError("the simulation started")

    monkeypatch.setattr(sim, "simulate", boom)
    (tmp_path / "f").write_text("x")
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--steps", "1000000", "--out", str(tmp_path / "f" / "o.npz")])
    assert info.value.code == 2 and "is a file, not a directory" in capsys.readouterr().err


def test_a_result_that_cannot_be_written_goes_elsewhere(tmp_path, capsys, monkeypatch):
    import vicsek_env.science.checkpoint as ck

    real = ck.atomic_write_npz
    target = tmp_path / "o.npz"

    def failing(path, arrays):
        if Path(path) == target:
            raise OSError(28, "No space left on device")
        return real(path, arrays)

    monkeypatch.setattr(ck, "atomic_write_npz", failing)
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--quiet", "--n", "5", "--steps", "20", "--out", str(target)])
    assert info.value.code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "No space left on device" in err
    alt = Path(err.split("saved in ")[1].split(":")[0])
    assert alt.parent == tmp_path / "tmp" and alt.exists()


def test_simulate_eta_still_sets_the_uniform_noise(tmp_path):
    from vicsek_env.science.simulate import SimulateOptions

    assert SimulateOptions().params().noise == SimulateOptions(eta=0.5).params().noise
    assert SimulateOptions(eta=0.3).params().eta == 0.3
    assert SimulateOptions(noise="gaussian", sigma=0.2).params().noise.std == 0.2
    out = tmp_path / "o.npz"
    assert main(["simulate", "--quiet", "--n", "5", "--steps", "3", "--eta", "0.3",
                 "--out", str(out)]) == 0
    assert main(["simulate", "--quiet", "--n", "5", "--steps", "3", "--noise", "gaussian",
                 "--sigma", "0.2", "--out", str(out)]) == 0


def test_reproduce_valid_thresholds_pass_validation(tmp_path):
    from vicsek_env.science.reproduce import ReproduceOptions

    opts = ReproduceOptions(steps=100, out_dir=str(tmp_path / "r"), min_moments=3,
                            excursion_thresholds=(1.0, 0.5, 0.01), spread_threshold=6.0)
    assert opts.validate() is opts
