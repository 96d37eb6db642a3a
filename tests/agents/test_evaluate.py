"""``vicsek evaluate`` through the control engine (small envs, a few seconds)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import agents
from agents.evaluate import (
    UNCERTAINTY_CHOICES,
    EvaluateConfig,
    main,
    run_episode,
    run_episodes,
)
from agents.rollout import DELTA_MIN
from vicsek_env import registry
from vicsek_env.cli import main as vicsek_main
from vicsek_env.cli import parse


def test_episode_is_the_pettingzoo_env_with_that_seed():
    """Evaluate's batched engine run of seed s is bit for bit the PettingZoo env reset with
    seed s and stepped with the policy's (u_i, delta_i) as dict actions (adaptive mode)."""
    kw = {"n": 6}
    seeds = [3, 4, 5]
    eps = run_episodes("lem3", "vicsek/disorder-v0", seeds, kw, uncertainty="uniform")
    for seed, ep in zip(seeds, eps):
        env = registry.make("vicsek/disorder-v0", **kw, action_mode="adaptive",
                            delta_min=env_eta(env_id="vicsek/disorder-v0") * DELTA_MIN,
                            max_steps=ep.steps)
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
        assert ep.hit is not None and ep.hit <= ep.bound


def env_eta(env_id):
    return registry.make(env_id).params.eta


def test_uncertainty_vocabulary_is_the_engines():
    from vicsek_env.control.uncertainty import UNCERTAINTIES

    assert UNCERTAINTY_CHOICES == UNCERTAINTIES
    for mode in ("plus", "minus", "zero"):
        r = run_episode("lem3", "vicsek/disorder-v0", 0, {"n": 6}, uncertainty=mode)
        assert r.hit is not None and r.hit <= r.bound


@pytest.mark.parametrize("uncertainty", ["uniform", "extreme", "adversary"])
def test_run_episode_reaches_target_within_bound(uncertainty):
    r = run_episode("lem3", "vicsek/disorder-v0", 1, {"n": 7}, uncertainty=uncertainty)
    assert r.bound is not None and r.hit is not None and r.hit <= r.bound
    assert r.phi.shape == (r.steps + 1,) and r.phi[r.hit] <= 0.1 + 1e-9
    assert np.isfinite(r.log_p_hit) and r.log_p_hit < 0


def test_order_prelude_when_start_is_outside():
    r = run_episode("lem3", "vicsek/order-open-v0", 0, {"n": 6, "eta": 1.5})
    assert r.policy == "order+lem3" and "prelude" in r.note
    assert r.hit is not None and r.hit <= r.bound


def test_main_writes_table_plots_gif_and_skips_with_reason(tmp_path):
    out = main(["lem1", "zero"], ["vicsek/order-II-v0", "vicsek/disorder-v0"], seeds=2,
               out=str(tmp_path), overrides={"n": 5}, pairing="all",
               gif="lem1@vicsek/order-II-v0", log=lambda *a: None)
    names = {p.name for p in out["files"]}
    assert {"evaluation.csv", "episodes.csv", "order-II-v0.png", "disorder-v0.png",
            "summary.png", "episode.gif"} <= names
    with open(tmp_path / "evaluation.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["policy"] for r in rows] == ["lem1", "zero", "zero"]
    lem1 = rows[0]
    assert float(lem1["success"]) == 1.0 and float(lem1["steps"]) <= float(lem1["bound"])
    assert {"success", "steps", "bound", "env_target", "return", "log_p"} <= set(rows[0])
    assert [(s[0], s[1]) for s in out["skipped"]] == [("lem1", "vicsek/disorder-v0")]
    assert "System II" in out["skipped"][0][2]


def test_learned_policy_hook(tmp_path):
    agents.register_loader("test-zero", lambda rest, **kw: agents.make("zero"))
    try:
        out = main(["test-zero:whatever"], ["vicsek/order-II-v0"], seeds=1, out=str(tmp_path),
                   overrides={"n": 4, "max_steps": 7}, gif=None, plots=False,
                   log=lambda *a: None)
    finally:
        agents.POLICY_LOADERS.pop("test-zero")
    (row,) = out["rows"]
    assert row["policy"] == "test-zero:whatever" and row["bound"] == ""
    assert out["episodes"][0].steps == 7


def test_cli(tmp_path, capsys):
    rc = vicsek_main(["evaluate", "--policy", "order", "--env", "vicsek/order-II-v0",
                      "--seeds", "1", "--override", "n=5", "--out", str(tmp_path), "--no-gif"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "evaluation.csv" in text and "order" in text
    assert (tmp_path / "order-II-v0.png").exists() and (tmp_path / "summary.png").exists()


def test_script_is_the_same_run(tmp_path):
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "evaluate_baselines.py"
    spec = importlib.util.spec_from_file_location("evaluate_baselines", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses and inspect look the module up there
    try:
        spec.loader.exec_module(mod)
        args = mod.parse_args(["--policy", "turn", "--policy", "zero", "--env", "vicsek/turn-v0",
                               "--seeds", "2", "--override", "n=5", "--override",
                               "egocentric=True", "--out", str(tmp_path), "--no-gif",
                               "--no-plots"])
        assert args.no_plots is True and args.seeds == 2
        assert args == parse(EvaluateConfig, ["--policy", "turn", "--policy", "zero", "--env",
                                              "vicsek/turn-v0", "--seeds", "2", "--override",
                                              "n=5", "--override", "egocentric=True", "--out",
                                              str(tmp_path), "--no-gif", "--no-plots"])
        out = mod.run(args)
    finally:
        sys.modules.pop(spec.name, None)
    assert [r["policy"] for r in out["rows"]] == ["turn", "zero"]
    assert out["rows"][0]["success"] == 1.0
    assert (tmp_path / "evaluation.csv").exists() and not (tmp_path / "turn-v0.png").exists()


def test_task_policies_take_the_env_targets():
    r = run_episode("disorder", "vicsek/disorder-v0", 0, {"n": 6, "eps": 0.9})
    env = registry.make("vicsek/disorder-v0", n=6)
    assert r.bound == agents.make("lem3", eps=0.9).bound(env.params)
    assert r.bound != agents.make("lem3", eps=0.1).bound(env.params)
    assert r.hit is not None and r.phi[r.hit] <= 0.9 + 1e-9


def test_episodes_record_the_tasks_plotted_quantity():
    """Each episode keeps its task's quantity per step (task file's ``Plotted``): the turn
    task's unwrapped mean heading ends at the target heading, disconnect's component count
    and its window version are counts."""
    r = run_episode("turn", "vicsek/turn-v0", 0, {"n": 6})
    assert r.quantity.shape == r.phi.shape
    assert abs(r.quantity[r.hit] - np.pi / 2) <= 0.5 * registry.make("vicsek/turn-v0").params.eta
    d = run_episode("zero", "vicsek/disconnect-v0", 0, {"n": 6, "max_steps": 30})
    assert d.quantity.shape == d.joint.shape == (31,)
    assert np.all(d.quantity >= 1) and np.all(d.joint >= 1) and np.all(d.joint <= d.quantity)
    assert run_episode("lem3", "vicsek/disorder-v0", 0, {"n": 6}).joint is None


def test_progress_bar_is_quiet_off_a_terminal(capsys):
    from agents.evaluate import progress

    with progress(range(3)) as bar:
        assert bar.disable and list(bar) == [0, 1, 2]
    assert capsys.readouterr().err == ""
