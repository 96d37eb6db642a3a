"""vicsek reproduce: settings from the text, statistics and claims on synthetic data, the CLI."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from vicsek_env.cli import main
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import UniformRadius
from vicsek_env.science import reproduce as rp


def test_paper_settings_follow_the_text():
    s = rp.paper_settings()
    assert len(s) == 12 and len({x.seed for x in s}) == 12
    assert [x.figure for x in s] == [1] * 3 + [2] * 3 + [3] * 3 + [4] * 3
    for x in s:
        p = x.params
        assert p.boundary == "periodic" and p.L == 5.0 and p.v == 0.01
        assert p.initial.kind == "uniform"
    assert [x.params.n for x in s[:9]] == [10, 25, 40, 10, 25, 40, 40, 55, 80]
    assert {x.params.system for x in s[3:6]} == {"II"}
    assert all(x.params.noise == UniformNoise(0.6) and x.params.radius == 1.0 for x in s[:6])
    assert all(x.params.radius == UniformRadius(0.0, 2.0) for x in s[6:9])
    assert [x.params.noise.variance for x in s[9:]] == pytest.approx([0.06, 0.12, 0.18])
    assert all(x.params.n == 40 for x in s[9:])
    s2 = rp.paper_settings(fig4_n=25, fig4_noise="std", seed=3, figures=(4,))
    assert [x.params.noise for x in s2] == [GaussianNoise(std=d) for d in (0.06, 0.12, 0.18)]
    assert all(x.params.n == 25 for x in s2) and s2[0].seed == 3009
    with pytest.raises(ValueError, match="fig4_noise"):
        rp.paper_settings(fig4_noise="sd")


def square_wave(T=10_000, period=1000, hi=0.95, lo=0.05):
    t = np.arange(T)
    return np.where((t // (period // 2)) % 2 == 0, hi, lo)


def test_summary_of_a_square_wave():
    phi = square_wave()  # 500 steps at 0.95, 500 at 0.05, ten periods
    d = np.where(phi < 0.5, 4.0, 0.5)  # spread exactly when disordered
    row = rp.summarize_series(phi, d, eps=0.1, ordered=0.9, disordered=0.5)
    assert row["phi_mean"] == pytest.approx(0.5)
    assert row["phi_std"] == pytest.approx(0.45)
    assert row["frac_phi_lt_0.5"] == pytest.approx(0.5)
    assert row["n_ordered"] == 5000 and row["n_disordered"] == 5000
    assert row["excursions_lt_0.5"] == 10 and row["excursions_lt_0.3"] == 10
    # tau_1 = 1 (phi(0) is tau_0), tau_2 = 500, tau_3 = 1000, ...: cycles 500, 1000, 1000, ...
    assert row["switch_count"] == 20
    assert row["switch_n_durations"] == 10
    assert row["switch_median_duration"] == 1000
    # d >= pi at t in [500, 1000) + k 1000: gaps 500 (first), 1 inside, 501 between
    assert row["spread_count"] == 5000
    assert row["frac_spread"] == pytest.approx(0.5)


def rows_for(std_by_fig, means=None):
    rows = []
    for fig, vals in std_by_fig.items():
        levels = {1: [10, 25, 40], 2: [10, 25, 40], 3: [40, 55, 80], 4: [0.06, 0.12, 0.18]}[fig]
        for lvl, sd in zip(levels, vals):
            n = lvl if fig != 4 else 40
            rows.append({"setting": f"fig{fig}_{lvl}", "figure": fig, "n": n, "level": lvl,
                         "phi_std": sd, "phi_mean": (means or {}).get((fig, n), 0.8),
                         "n_ordered": 10, "n_disordered": 10})
    return rows


def test_claims_agree_on_agreeing_numbers():
    rows = rows_for({1: [0.3, 0.2, 0.1], 2: [0.3, 0.2, 0.1], 3: [0.3, 0.2, 0.1],
                     4: [0.01, 0.02, 0.03]}, means={(1, 40): 0.9, (3, 40): 0.8})
    claims = rp.evaluate_claims(rows)
    assert [c.name for c in claims] == ["a", "b", "c", "d"]
    assert all(c.agrees is True for c in claims)
    assert "0.9000" in claims[2].measured and "0.8000" in claims[2].measured


def test_claims_disagree_when_the_numbers_do():
    rows = rows_for({1: [0.3, 0.2, 0.1], 2: [0.3, 0.35, 0.1], 3: [0.3, 0.2, 0.1],
                     4: [0.03, 0.02, 0.01]}, means={(1, 40): 0.7, (3, 40): 0.8})
    rows[4]["n_disordered"] = 0
    a, b, c, d = rp.evaluate_claims(rows)
    assert a.agrees is False and rows[4]["setting"] in a.measured
    assert b.agrees is False and b.details["fig2"]["decreasing"] is False
    assert b.details["fig1"]["decreasing"] is True
    assert c.agrees is False and d.agrees is False
    assert rp.evaluate_claims(rows, min_moments=20)[0].agrees is False


def test_claims_not_evaluable_without_their_figures():
    a, b, c, d = rp.evaluate_claims(rows_for({4: [0.01, 0.02, 0.03]}))
    assert a.agrees is True and b.agrees is None and c.agrees is None and d.agrees is True


def test_reproduce_evaluates_claims_from_the_runs(monkeypatch, tmp_path):
    # Fake runs in which heterogeneity orders *better*: claim (c) must come out False.
    def fake(settings, steps, jobs=None, save_dir=None):
        rng = np.random.default_rng(0)
        out = {}
        for s in settings:
            level = 0.95 if s.figure == 3 else 0.7
            phi = np.clip(level + 0.05 * rng.standard_normal(steps + 1), 0, 1)
            out[s.key] = {"phi": phi, "d_theta": np.full(steps + 1, 1.0), "seconds": 0.0}
        return out

    monkeypatch.setattr(rp, "run_settings", fake)
    rep = rp.reproduce(rp.ReproduceOptions(steps=2000, out_dir=str(tmp_path), plots=False))
    claims = {c.name: c for c in rep.claims}
    assert claims["c"].agrees is False
    assert claims["a"].agrees is False  # no phi < 0.5 at all in the fake runs of Fig 3


def test_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(["reproduce", "--steps", "3000", "--jobs", "2", "--out-dir", str(out),
               "--fig4-n", "20", "--burn-in", "100"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "claims of the paper" in text and "wall time" in text
    for f in ("fig1.png", "fig2.png", "fig3.png", "fig4.png", "survival.png", "tail_qq.png"):
        assert (out / f).stat().st_size > 1000
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 and {r["steps"] for r in rows} == {"3000"}
    assert [int(r["seed"]) for r in rows] == list(range(12))
    assert {int(r["n"]) for r in rows if r["figure"] == "4"} == {20}
    claims = json.loads((out / "claims.json").read_text())
    assert [c["name"] for c in claims] == ["a", "b", "c", "d"]
    assert all(c["agrees"] in (True, False) for c in claims)
    info = json.loads((out / "run_info.json").read_text())
    assert info["seeds"]["fig1_n10"] == 0 and info["steps"] == 3000
    # the same seeds give the same numbers (in-process run of one figure)
    rep = rp.reproduce(rp.ReproduceOptions(steps=3000, jobs=1, out_dir=str(tmp_path / "b"),
                                           figures=(1,), plots=False, burn_in=100))
    assert rep.rows[0]["phi_mean"] == pytest.approx(float(rows[0]["phi_mean"]), rel=1e-5)
    assert math.isfinite(rep.wall_seconds)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="burn_in"):
        rp.ReproduceOptions(steps=100, burn_in=100).validate()
    with pytest.raises(ValueError, match="eps"):
        rp.ReproduceOptions(eps=0.7).validate()


def test_script_arguments_mirror_the_options():
    import importlib.util
    from dataclasses import fields
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "reproduce_paper.py"
    spec = importlib.util.spec_from_file_location("reproduce_paper", path)
    mod = importlib.util.module_from_spec(spec)
    import sys

    sys.modules["reproduce_paper"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    opts = rp.ReproduceOptions()
    assert {f.name for f in fields(mod.Args)} == {f.name for f in fields(rp.ReproduceOptions)}
    for f in fields(mod.Args):
        assert getattr(mod.Args(), f.name) == getattr(opts, f.name), f.name
    from vicsek_env.cli import field_docs

    docs = field_docs(mod.Args)
    assert set(docs) == {f.name for f in fields(mod.Args)}  # a docstring per field
    args = mod.parse_args(["--full", "--fig4-noise", "std", "--figures", "1", "4"])
    assert args.full and args.fig4_noise == "std" and args.figures == (1, 4)


def test_an_interrupted_rerun_leaves_the_complete_result(monkeypatch, tmp_path):
    """The outputs are staged and moved in only when all are written: a rerun killed while
    writing them (here: in its figures, after the summaries) leaves the earlier complete
    result byte for byte, with no half-made staging folder."""
    out = tmp_path / "rep"
    opts = dict(steps=2000, jobs=1, figures=(1,), burn_in=100, out_dir=str(out))
    first = rp.reproduce(rp.ReproduceOptions(**opts))
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["claims.json", "fig1.png", "run_info.json", "summary.csv",
                            "summary_ci.csv", "survival.png", "tail_qq.png"])
    assert sorted(first.files) == sorted(str(out / n) for n in names)
    before = {n: (out / n).read_bytes() for n in names}

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "_plot_all", interrupted)
    with pytest.raises(KeyboardInterrupt):
        rp.reproduce(rp.ReproduceOptions(**{**opts, "steps": 3000, "seed": 7}))
    assert sorted(p.name for p in out.iterdir()) == names
    assert {n: (out / n).read_bytes() for n in names} == before
