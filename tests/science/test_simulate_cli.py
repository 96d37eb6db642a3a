"""`vicsek simulate` end to end: the output contract of issue 2."""

from __future__ import annotations

import json

import numpy as np

from vicsek_env.cli import main


def test_simulate_one_copy_and_a_batch(tmp_path, capsys):
    out1 = tmp_path / "one.npz"
    assert main(["simulate", "--system", "II", "--boundary", "open", "--n", "12", "--L", "3",
                 "--v", "0.05", "--radius", "1", "--noise", "uniform", "--eta", "0.3",
                 "--steps", "50", "--seed", "4", "--out", str(out1), "--quiet"]) == 0
    with np.load(out1) as d:
        assert d["phi"].shape == (51,) and d["d_theta"].shape == (51,)
        assert np.all((d["phi"] >= 0) & (d["phi"] <= 1 + 1e-12))
        params = json.loads(str(d["params_json"]))
    assert params["system"] == "II" and params["boundary"] == "open" and params["n"] == 12
    assert params["noise"] == {"kind": "uniform", "eta": 0.3}

    out2 = tmp_path / "batch.npz"
    assert main(["simulate", "--n", "10", "--noise", "gaussian", "--variance", "0.06",
                 "--steps", "20", "--batch", "3", "--out", str(out2), "--quiet"]) == 0
    with np.load(out2) as d:
        assert d["phi"].shape == (3, 21) and d["d_theta"].shape == (3, 21)
        params = json.loads(str(d["params_json"]))
    assert abs(params["noise"]["variance"] - 0.06) < 1e-12


def test_simulate_same_seed_same_output(tmp_path):
    paths = [tmp_path / f"{k}.npz" for k in range(2)]
    for p in paths:
        main(["simulate", "--n", "20", "--steps", "100", "--seed", "9", "--out", str(p),
              "--quiet"])
    with np.load(paths[0]) as a, np.load(paths[1]) as b:
        np.testing.assert_array_equal(a["phi"], b["phi"])


def test_simulate_rejects_bad_parameters(tmp_path, capsys):
    import pytest

    for argv, msg in ((["--n", "1"], "--n 1 is invalid"), (["--eta", "-1"], "--eta -1.0 is")):
        with pytest.raises(SystemExit) as info:
            main(["simulate", *argv, "--steps", "5", "--out", str(tmp_path / "x.npz")])
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.npz").exists()


def test_simulate_refuses_gaussian_noise_without_its_size(tmp_path, capsys):
    """--noise gaussian with neither --sigma nor --variance: one line, exit 2, before any
    work (it used to take std = --eta silently)."""
    import pytest

    out = tmp_path / "g.npz"
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--noise", "gaussian", "--eta", "0.4", "--steps", "5",
              "--out", str(out), "--quiet"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--noise gaussian needs --sigma" in err[0] and "--variance" in err[0]
    assert not out.exists()
    # with its size it runs
    assert main(["simulate", "--noise", "gaussian", "--sigma", "0.2", "--steps", "5",
                 "--out", str(out), "--quiet"]) == 0
