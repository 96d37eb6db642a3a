"""``vicsek evaluate`` through the control engine (small envs, a few seconds)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

import agents
from agents.evaluate import (
    COLUMNS,
    UNCERTAINTY_CHOICES,
    EvaluateConfig,
    horizon_of,
    main,
    run_episode,
    run_episodes,
    summarise,
    wilson_interval,
)
from agents.rollout import DELTA_MIN
from vicsek_env import registry
from vicsek_env.cli import main as vicsek_main
from vicsek_env.cli import parse

QUIET = {"log": lambda *a: None}


def test_episode_is_the_pettingzoo_env_with_that_seed():
    """Evaluate's batched engine run of seed s is bit for bit the PettingZoo env reset with
    seed s and stepped with the policy's (u_i, delta_i) as dict actions (adaptive mode), and
    its success is the env's: ``infos["success"]`` and ``infos["first_hit"]``."""
    kw = {"n": 6}
    seeds = [3, 4, 5]
    eps = run_episodes("lem3", "vicsek/disorder-v1", seeds, kw, uncertainty="uniform")
    eta = registry.make("vicsek/disorder-v1").params.eta
    for seed, ep in zip(seeds, eps):
        env = registry.make("vicsek/disorder-v1", **kw, action_mode="adaptive",
                            delta_min=eta * DELTA_MIN, max_steps=ep.steps)
        env.reset(seed=seed)
        pol = agents.make("lem3", eps=0.1)
        pol.reset(env.params, env.core.state)
        phi = [env.core.measures()[0][0]]
        for t in range(ep.steps):
            u, delta = pol.act(env.core.state, env.core.aligned, t)
            _, _, _, _, infos = env.step({a: np.array([u[0, i], delta[0, i]])
                                          for i, a in enumerate(env.possible_agents)})
            phi.append(infos["agent_0"]["phi"])
        np.testing.assert_array_equal(np.array(phi), ep.phi)
        assert infos["agent_0"]["success"] and ep.hit == infos["agent_0"]["first_hit"]
        assert ep.hit is not None and ep.hit <= ep.bound and ep.within_bound


def test_uncertainty_vocabulary_is_the_engines():
    from vicsek_env.control.uncertainty import UNCERTAINTIES

    assert UNCERTAINTY_CHOICES == UNCERTAINTIES
    for mode in ("plus", "minus", "zero"):
        r = run_episode("lem3", "vicsek/disorder-v1", 0, {"n": 6}, uncertainty=mode)
        assert r.hit is not None and r.hit <= r.bound


@pytest.mark.parametrize("uncertainty", ["uniform", "extreme", "adversary"])
def test_run_episode_reaches_target_within_bound(uncertainty):
    r = run_episode("lem3", "vicsek/disorder-v1", 1, {"n": 7}, uncertainty=uncertainty)
    assert r.bound is not None and r.hit is not None and r.hit <= r.bound
    assert r.phi.shape == (r.steps + 1,) and r.phi[r.hit] <= 0.1 + 1e-9
    assert np.isfinite(r.log_p_hit) and r.log_p_hit < 0


def test_order_prelude_when_start_is_outside():
    """A start outside lem3's starting set gets an order prelude; the row stays lem3's."""
    r = run_episode("lem3", "vicsek/order-open-v1", 0, {"n": 6, "eta": 1.5})
    assert r.policy == "lem3" and r.runner == "order+lem3" and "prelude" in r.note
    assert r.hit is not None and r.hit <= r.bound


def test_every_policy_on_an_env_runs_the_same_seeds_and_horizon(tmp_path):
    """The horizon is the env's max_steps raised to the largest lemma bound (here lem3's,
    above max_steps = 20), the same for zero; success is the engine's reached, steps its
    first hit, compared with the bound in its own column."""
    kw = {"n": 6, "max_steps": 20}
    out = main(["lem3", "zero"], ["vicsek/disorder-v1"], seeds=3, out=str(tmp_path),
               overrides=kw, gif=None, plots=False, **QUIET)
    lem3, zero = out["rows"]
    bound = lem3["bound"]
    assert bound > 20
    assert lem3["horizon"] == zero["horizon"] == bound
    assert {e.steps for e in out["episodes"]} == {bound}
    assert [e.seed for e in out["episodes"]] == [0, 1, 2, 0, 1, 2]
    assert lem3["success"] == 1.0 and lem3["within_bound"] == 1.0 and lem3["held"] == 1.0
    assert zero["success"] == 0.0 and zero["bound"] == "" and zero["within_bound"] == ""
    # capped by --max-steps
    out = main(["lem3", "zero"], ["vicsek/disorder-v1"], seeds=1, out=str(tmp_path),
               overrides=kw, max_steps=15, gif=None, plots=False, **QUIET)
    assert {e.steps for e in out["episodes"]} == {15}
    assert "cut" in out["rows"][0]["note"] and out["rows"][0]["success"] == 0.0
    assert horizon_of(200, [140, None], 5000) == 200 and horizon_of(20, [140], 100) == 100


def test_columns_and_what_they_hold(tmp_path):
    out = main(["lem1", "zero"], ["vicsek/order-II-v0"], seeds=2, out=str(tmp_path),
               overrides={"n": 5, "max_steps": 40}, gif=None, plots=False, **QUIET)
    with open(tmp_path / "evaluation.csv") as f:
        rows = list(csv.DictReader(f))
        f.seek(0)
        header = next(csv.reader(f))
    assert tuple(header) == COLUMNS
    assert {"success_ci_low", "success_ci_high", "held", "within_bound", "phi_mean",
            "phi_final", "return_per_step", "log10_bound", "horizon"} <= set(header)
    assert "env_target" not in header and "return" not in header  # the second definitions
    lem1 = rows[0]
    assert float(lem1["success"]) == 1.0 and float(lem1["steps"]) <= float(lem1["bound"])
    lo, hi = wilson_interval(2, 2)
    assert float(lem1["success_ci_low"]) == pytest.approx(lo) and float(lem1["success_ci_high"]) == 1
    eps = [e for e in out["episodes"] if e.policy == "lem1"]
    # phi_mean: the mean over steps 1..horizon; return_per_step: the return over the horizon
    assert float(lem1["phi_mean"]) == pytest.approx(np.mean([e.phi[1:].mean() for e in eps]))
    assert float(lem1["phi_final"]) == pytest.approx(np.mean([e.phi[-1] for e in eps]))
    assert float(lem1["return_per_step"]) == pytest.approx(np.mean([e.ret / 40 for e in eps]))
    assert float(lem1["log10_bound"]) == pytest.approx(
        np.mean([e.log_p_hit for e in eps]) / math.log(10))
    assert float(lem1["log10_bound"]) < 0 and rows[1]["log10_bound"] == "nan"
    with open(tmp_path / "episodes.csv") as f:
        ep_rows = list(csv.DictReader(f))
    assert {"runner", "hit", "held", "within_bound", "return_per_step"} <= set(ep_rows[0])


def test_wilson_interval():
    assert wilson_interval(0, 3) == (0.0, pytest.approx(0.5615, abs=1e-4))
    assert wilson_interval(3, 3) == (pytest.approx(0.4385, abs=1e-4), 1.0)
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)


def test_return_per_step_compares_different_bounds():
    """lem1 (bound 12) and zero no longer run different lengths; the per-step return is
    the return over the one horizon."""
    eps = run_episodes("zero", "vicsek/order-II-v0", [0, 1], {"n": 5, "max_steps": 30})
    (row,) = summarise(eps)
    assert row["return_per_step"] == pytest.approx(np.mean([e.ret for e in eps]) / 30)


def test_main_writes_table_plots_gif_and_skips_with_reason(tmp_path):
    out = main(["lem1", "zero"], ["vicsek/order-II-v0", "vicsek/disorder-v1"], seeds=2,
               out=str(tmp_path), overrides={"n": 5}, pairing="all",
               gif="lem1@vicsek/order-II-v0", **QUIET)
    names = {p.name for p in out["files"]}
    assert {"evaluation.csv", "episodes.csv", "order-II-v0.png", "disorder-v1.png",
            "summary.png", "episode.gif"} <= names
    with open(tmp_path / "evaluation.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["policy"] for r in rows] == ["lem1", "zero", "zero"]
    assert [(s[0], s[1]) for s in out["skipped"]] == [("lem1", "vicsek/disorder-v1")]
    assert "System II" in out["skipped"][0][2]
    assert out["gif_pairs"] == [("lem1", "vicsek/order-II-v0")]


def test_the_gif_is_the_first_evaluated_pair_by_default(tmp_path):
    out = main(["zero", "turn"], ["vicsek/turn-v0"], seeds=1, out=str(tmp_path),
               overrides={"n": 4, "max_steps": 10}, plots=False, **QUIET)
    assert out["gif_pairs"] == [("zero", "vicsek/turn-v0")]
    assert (tmp_path / "episode.gif").exists()
    assert EvaluateConfig().gif == ""  # no hard-coded lem3@disorder


def test_gif_all_writes_one_per_pair(tmp_path):
    out = main(["zero", "turn"], ["vicsek/turn-v0"], seeds=1, out=str(tmp_path),
               overrides={"n": 4, "max_steps": 10}, plots=False, gif_all=True, **QUIET)
    assert out["gif_pairs"] == [("zero", "vicsek/turn-v0"), ("turn", "vicsek/turn-v0")]
    assert (tmp_path / "episode__zero__turn-v0.gif").exists()
    assert (tmp_path / "episode__turn__turn-v0.gif").exists()
    assert not (tmp_path / "episode.gif").exists()


def test_learned_policy_hook(tmp_path):
    agents.register_loader("test-zero", lambda rest, **kw: agents.make("zero"))
    try:
        out = main(["test-zero:whatever"], ["vicsek/order-II-v0"], seeds=1, out=str(tmp_path),
                   overrides={"n": 4, "max_steps": 7}, gif=None, plots=False, **QUIET)
    finally:
        agents.POLICY_LOADERS.pop("test-zero")
    (row,) = out["rows"]
    assert row["policy"] == "test-zero:whatever" and row["bound"] == ""
    assert out["episodes"][0].steps == 7 and out["warnings"] == []


def test_baselines_run_with_absolute_actions_on_a_normalised_env():
    """An env id with action_scale="normalized" is evaluated with the policy's own (u,
    delta): the engine of ``policy_engine`` takes absolute actions whatever the env says."""
    plain = run_episodes("lem3", "vicsek/disorder-v1", [0, 1], {"n": 6})
    normed = run_episodes("lem3", "vicsek/disorder-v1", [0, 1],
                          {"n": 6, "action_scale": "normalized"})
    for a, b in zip(plain, normed):
        np.testing.assert_array_equal(a.phi, b.phi)
        assert b.hit is not None and b.hit <= b.bound


def test_cli(tmp_path, capsys):
    rc = vicsek_main(["evaluate", "--policy", "order", "--env", "vicsek/order-II-v0",
                      "--seeds", "1", "--override", "n=5", "--out", str(tmp_path), "--no-gif"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "evaluation.csv" in text and "order" in text and "success_ci_low" in text
    assert (tmp_path / "order-II-v0.png").exists() and (tmp_path / "summary.png").exists()
    assert not (tmp_path / "episode.gif").exists()


def test_script_is_the_same_run(tmp_path):
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "evaluate_baselines.py"
    spec = importlib.util.spec_from_file_location("evaluate_baselines", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses and inspect look the module up there
    argv = ["--policy", "turn", "--policy", "zero", "--env", "vicsek/turn-v0", "--seeds", "2",
            "--override", "n=5", "--override", "egocentric=True", "--override", "max_steps=20",
            "--out", str(tmp_path), "--no-gif", "--no-plots"]
    try:
        spec.loader.exec_module(mod)
        args = mod.parse_args(argv)
        assert args.no_plots is True and args.seeds == 2
        assert args == parse(EvaluateConfig, argv)
        out = mod.run(args)
    finally:
        sys.modules.pop(spec.name, None)
    assert [r["policy"] for r in out["rows"]] == ["turn", "zero"]
    assert out["rows"][0]["success"] == 1.0
    assert (tmp_path / "evaluation.csv").exists() and not (tmp_path / "turn-v0.png").exists()


def test_task_policies_take_the_env_targets():
    r = run_episode("disorder", "vicsek/disorder-v1", 0, {"n": 6, "eps": 0.9})
    env = registry.make("vicsek/disorder-v1", n=6)
    assert r.bound == agents.make("lem3", eps=0.9).bound(env.params)
    assert r.bound != agents.make("lem3", eps=0.1).bound(env.params)
    assert r.hit is not None and r.phi[r.hit] <= 0.9 + 1e-9


def test_episodes_record_the_tasks_plotted_quantity():
    """Each episode keeps its task's quantity per step (task file's ``Plotted``): the turn
    task's unwrapped mean heading ends at the target heading, disconnect's component count
    and its window version are counts."""
    r = run_episode("turn", "vicsek/turn-v0", 0, {"n": 6, "max_steps": 20})
    assert r.quantity.shape == r.phi.shape
    assert abs(r.quantity[r.hit] - np.pi / 2) <= 0.5 * registry.make("vicsek/turn-v0").params.eta
    d = run_episode("zero", "vicsek/disconnect-v1", 0, {"n": 6, "max_steps": 30})
    assert d.quantity.shape == d.joint.shape == (31,)
    assert np.all(d.quantity >= 1) and np.all(d.joint >= 1) and np.all(d.joint <= d.quantity)
    assert run_episode("lem3", "vicsek/disorder-v1", 0, {"n": 6}).joint is None


def test_progress_bar_is_quiet_off_a_terminal(capsys):
    from agents.evaluate import progress

    with progress(range(3)) as bar:
        assert bar.disable and list(bar) == [0, 1, 2]
    assert capsys.readouterr().err == ""
