"""scripts/train_rllib.py end to end: one tiny PPO iteration on a local Ray (the `ray` extra)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

from extras import require  # noqa: E402

require("ray.rllib", "ray")

ROOT = Path(__file__).resolve().parents[2]


def _script():
    # the script imports its sibling train_sb3, as `python scripts/train_rllib.py` does
    if str(ROOT / "scripts") not in sys.path:
        sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location("train_rllib",
                                                  ROOT / "scripts" / "train_rllib.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["train_rllib"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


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


def test_env_creator_wraps_the_registry_env():
    mod = _script()
    env = mod.make_env_creator("vicsek/order-v0", {"n": 3, "max_steps": 5})()
    obs, _ = env.reset(seed=0)
    assert sorted(obs) == ["agent_0", "agent_1", "agent_2"]
    for _ in range(5):
        obs, rew, term, trunc, _ = env.step({a: env.action_space[a].sample() for a in obs})
    assert trunc["__all__"] and not term["__all__"]
