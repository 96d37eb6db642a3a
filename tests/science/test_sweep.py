"""vicsek sweep: the grid, resumption (finished points skipped), the tidy table, Ray."""

import csv
import json
import math

import numpy as np
import pytest
from extras import require

from vicsek_env.cli import UsageError, main
from vicsek_env.science import sweep as sw


def small(tmp_path, **kw):
    base = dict(n=(8,), eta=(0.5, 2.5), seeds=2, steps=400, out_dir=str(tmp_path / "sw"),
                jobs=1, quiet=True, density=(2.0,))
    base.update(kw)
    return sw.SweepConfig(**base)


def test_grid_has_every_combination_and_density_gives_L():
    cfg = sw.SweepConfig(n=(10, 40), eta=(0.5, 1.0, 1.5), seeds=2, density=(4.0,))
    pts = sw.grid_points(cfg)
    assert len(pts) == 2 * 3 * 2
    assert {p.params.L for p in pts if p.params.n == 40} == {math.sqrt(40 / 4.0)}
    assert len({p.id for p in pts}) == len(pts)
    assert {p.seed for p in pts} == {0, 1}


def test_point_stats_binder_and_susceptibility():
    phi = np.full(100, 0.5)
    st = sw.point_stats(phi, np.zeros(100), n=10, eps=0.1)
    assert st["chi"] == pytest.approx(0.0) and st["binder"] == pytest.approx(2 / 3)
    rng = np.random.default_rng(0)
    x = np.abs(rng.standard_normal(200_000)) * 0.01  # near-Gaussian fluctuations around 0
    st = sw.point_stats(x, np.zeros_like(x), n=10, eps=0.1)
    assert st["phi2"] == pytest.approx(np.mean(x**2)) and st["phi4"] == pytest.approx(np.mean(x**4))
    assert st["binder"] == pytest.approx(0.0, abs=0.01)  # 1 - 3/3 for a Gaussian


def test_sweep_writes_results_and_skips_finished_points(tmp_path):
    cfg = small(tmp_path)
    rep = sw.run_sweep(cfg)
    assert rep.ran == 4 and rep.skipped == 0
    with open(tmp_path / "sw" / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and set(sw.RESULT_COLUMNS) <= set(rows[0])
    assert {r["seed"] for r in rows} == {"0", "1"}
    assert (tmp_path / "sw" / "phase.png").stat().st_size > 1000
    again = sw.run_sweep(cfg)
    assert again.ran == 0 and again.skipped == 4
    assert [r["phi_mean"] for r in again.rows] == [r["phi_mean"] for r in rep.rows]
    # a point killed half-way resumes from its checkpoint: same numbers as an uninterrupted run
    point = sw.grid_points(small(tmp_path, steps=2000, eta=(1.0,), seeds=1))[0]
    d = tmp_path / "pts"
    d.mkdir()
    from vicsek_env.science.simulate import simulate

    simulate(point.params, 1000, seed=point.seed, record_dtype="float32",
             checkpoint_dir=d / f"{point.id}.ckpt", checkpoint_every=500)
    resumed = sw.run_point(point, str(d), 500)
    fresh = sw.run_point(point, str(tmp_path / "pts2"), 500)
    assert resumed["phi_mean"] == fresh["phi_mean"]


def test_toml_config_and_flags(tmp_path):
    f = tmp_path / "grid.toml"
    f.write_text('[sweep]\nn = [6, 12]\neta = [1.0]\nsteps = 300\nseeds = 1\n')
    cfg = sw.SweepConfig(config=str(f), out_dir=str(tmp_path / "o"), seeds=2)
    r = sw.resolved(cfg)
    assert r.n == (6, 12) and r.steps == 300 and r.seeds == 2  # the flag wins
    bad = tmp_path / "bad.toml"
    bad.write_text("nn = [3]\n")
    with pytest.raises(UsageError, match="unknown key"):
        sw.SweepConfig(config=str(bad)).validate()


@pytest.mark.parametrize("argv, msg", [
    (["--noise", "gaussian", "--eta", "0.5"], "needs --sigma"),
    (["--sigma", "0.1"], "does not apply"),
    (["--steps", "0"], "--steps"),
    (["--burn-in", "5000", "--steps", "100"], "--burn-in"),
])
def test_bad_sweeps_are_refused_before_any_work(argv, msg, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--out-dir", str(tmp_path / "x"), *argv])
    assert info.value.code == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_sweep_on_a_local_ray(tmp_path):
    require("ray", "ray")  # a skip locally without the extra, a failure under CI
    cfg = small(tmp_path, address="local", jobs=2, eta=(1.0, 2.0), seeds=1)
    rep = sw.run_sweep(cfg)
    assert rep.ran == 2
    info = json.loads((tmp_path / "sw" / "sweep_info.json").read_text())
    assert info["executor"] == "ray local"
    local = sw.run_sweep(small(tmp_path, eta=(1.0, 2.0), seeds=1, out_dir=str(tmp_path / "l")))
    assert [r["phi_mean"] for r in rep.rows] == [r["phi_mean"] for r in local.rows]


def test_sweep_writes_parquet(tmp_path):
    require("pyarrow", "ray")  # pyarrow comes with the ray extra's dependencies
    import pyarrow.parquet as pq

    cfg = small(tmp_path, format="parquet", eta=(1.0,), seeds=2, plots=False)
    rep = sw.run_sweep(cfg)
    t = pq.read_table(tmp_path / "sw" / "results.parquet")
    assert t.column_names == sw.RESULT_COLUMNS and t.num_rows == 2
    assert t.column("phi_mean").to_pylist() == [r["phi_mean"] for r in rep.rows]
    assert t.column("seed").to_pylist() == [0, 1] and not (tmp_path / "sw" / "results.csv").exists()


def test_parquet_without_pyarrow_is_one_line(tmp_path, monkeypatch, capsys):
    import builtins

    real = builtins.__import__

    def no_pyarrow(name, *a, **k):
        if name.startswith("pyarrow"):
            raise ImportError("No module named 'pyarrow'", name="pyarrow")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--format", "parquet", "--out-dir", str(tmp_path / "x")])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pyarrow" in err[0] and not (tmp_path / "x").exists()
