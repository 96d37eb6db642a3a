"""scripts/train_rllib.py end to end: one tiny PPO iteration on a local Ray (the `ray` extra)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from extras import require  # noqa: E402
from script_loader import load_script

require("ray.rllib", "ray")


def _script():
    return load_script("train_rllib")


def test_one_iteration_shared_policy(tmp_path):
    mod = _script()
    args = mod.parse_args([
        "--n", "4", "--max-steps", "20", "--iterations", "1", "--train-batch-size", "200",
        "--minibatch-size", "64", "--num-epochs", "1", "--num-env-runners", "0",
        "--eval-episodes", "2", "--baselines", "zero", "--runs-dir", str(tmp_path)])
    assert args.address is None  # local Ray by default
    result = mod.train(args)
    run = Path(result["run_dir"])
    assert run.parent == tmp_path.resolve()
    assert run.name.startswith("vicsek_order-II-v0__rllib_ppo__1__")
    assert (run / "checkpoint").is_dir() and any((run / "checkpoint").iterdir())
    assert list(run.glob("events.out.tfevents.*"))
    (row,) = result["history"]
    assert row["env_steps"] >= 200
    assert row["episode_len_mean"] == 20  # complete episodes of max_steps env steps
    ev = result["eval"]
    assert set(ev) == {"learned", "zero"} and 0.0 <= ev["learned"]["mean_phi"] <= 1.0
    assert json.loads((run / "summary.json").read_text())["history"][0]["iteration"] == 1
    # success from the env's `success` info (reached at some step), logged per episode
    assert row["vicsek_success"] is not None and 0.0 <= row["vicsek_success"] <= 1.0
    assert row["vicsek_held"] is not None and row["vicsek_held"] <= row["vicsek_success"] + 1e-12
    assert 0.0 <= row["vicsek_phi_mean"] <= 1.0 and row["vicsek_log10_bound"] < 0
    tags = set(_tags(run))
    assert {"rollout/ep_rew_mean", "rollout/ep_len_mean", "rollout/success_rate",
            "rollout/held_rate", "rollout/phi_mean", "rollout/log10_bound"} <= tags
    # the sidecar of the rllib: loader
    from agents.sb3_policy import read_sidecar

    side = read_sidecar(run / "checkpoint" / "policy.vicsek.json")
    assert (side["framework"], side["module_id"], side["env_id"]) == \
        ("rllib", "shared", "vicsek/order-II-v0")
    assert side["overrides"] == {"n": 4, "max_steps": 20, "action_scale": "normalized"}
    assert side["config"]["action_scale"] == "normalized"
    assert side["command"].startswith("python scripts/train_rllib.py")
    # ... which the rllib: loader reads: the checkpoint acts as an admissible policy
    import numpy as np

    import agents
    from vicsek_env.registry import resolve

    pol = agents.load_policy(f"rllib:{run / 'checkpoint'}")
    params, _ = resolve("vicsek/order-II-v0", n=4)
    from vicsek_env.core.dynamics import initial_state

    state = initial_state(params, np.random.default_rng(0), 2)
    pol.reset(params, state)
    u, delta = pol.act(state, state.headings, 0)
    assert u.shape == delta.shape == (2, 4)
    assert np.all(np.abs(u) <= params.eta - delta + 1e-12)


def _tags(run: Path) -> list[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run))
    acc.Reload()
    return acc.Tags()["scalars"]


def test_env_creator_wraps_the_registry_env():
    mod = _script()
    env = mod.make_env_creator("vicsek/order-v1", {"n": 3, "max_steps": 5})()
    obs, _ = env.reset(seed=0)
    assert sorted(obs) == ["agent_0", "agent_1", "agent_2"]
    for _ in range(5):
        obs, rew, term, trunc, infos = env.step({a: env.action_space[a].sample() for a in obs})
    assert trunc["__all__"] and not term["__all__"]
    figs = mod.episode_figures({"agent_0": {"success": True, "in_target": False,
                                            "phi_mean": 0.25, "log_path_prob": -2.302585093}})
    assert figs == pytest.approx({"vicsek_success": 1.0, "vicsek_held": 0.0,
                                  "vicsek_phi_mean": 0.25, "vicsek_log10_bound": -1.0})
    assert 0.0 <= infos["agent_0"]["phi_mean"] <= 1.0  # the episode's mean phi, for the callback
