"""The bound-objective ids: the paper's controller, driven through the PettingZoo env with
normalised actions, reaches the target within its bound, and its return is the task's return
plus the bonus plus bound_weight / n x the log path-probability bound."""

import numpy as np
import pytest

import agents
from vicsek_env.control.actions import normalize_actions
from vicsek_env.registry import make
from vicsek_env.tasks.base import BOUND_OBJECTIVE


@pytest.mark.parametrize("env_id, name", [("vicsek/disorder-bound-v1", "lem3"),
                                          ("vicsek/spread-bound-v1", "lem3_new")])
def test_controller_return_is_bonus_plus_bound(env_id, name):
    env = make(env_id, n=12)
    obs, infos = env.reset(seed=4)
    pol = agents.make(name)
    core = env.core
    pol.reset(env.params, core.state)
    total, task_return, t = 0.0, 0.0, 0
    task = core.task
    while env.agents:
        u, delta = pol.act(core.state, core.aligned, t)
        a = normalize_actions(u, delta, core.config, env.params)[0]      # (n, 2) in [-1, 1]
        assert np.abs(a).max() <= 1 + 1e-9
        obs, rew, term, trunc, infos = env.step(dict(zip(env.agents, a.astype(np.float32))))
        total += rew["agent_0"]
        task_return += float(task.reward("shared", core.snapshot)[0, 0])
        t += 1
        assert not any(term.values())
    info = infos["agent_0"]
    assert info["success"] and all(trunc.values()) and t == env.config.max_steps
    assert 0 < info["first_hit"] <= pol.bound(env.params)
    cfg = core.config
    assert (cfg.target_bonus, cfg.bound_weight) == (BOUND_OBJECTIVE["target_bonus"],
                                                    BOUND_OBJECTIVE["bound_weight"])
    expect = (cfg.target_bonus + cfg.bound_weight / env.params.n * info["log_path_prob"]
              + cfg.reward_weight * task_return)
    # float32 actions: the path probability is the one of the applied (rounded) actions
    assert total == pytest.approx(expect, rel=1e-6, abs=1e-6)
    assert info["log_path_prob"] < 0


def test_bound_term_favours_wider_delta():
    # the same state, the same u: a wider delta_i earns a larger (less negative) reward
    env = make("vicsek/disorder-bound-v1", n=6)
    rewards = []
    for a1 in (-0.5, 0.5):
        env.reset(seed=2)
        a = np.array([0.0, a1], np.float32)
        _, rew, *_ = env.step({ag: a for ag in env.agents})
        rewards.append(rew["agent_0"])
    assert rewards[1] > rewards[0]
