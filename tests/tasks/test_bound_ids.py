"""The bound-objective ids: the paper's controller, driven through the PettingZoo env with
normalised actions, reaches the target, the episode ends there, and its return is the bonus
plus bound_weight / n x the log path-probability bound plus the shaping term."""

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
    total, shaping, t = 0.0, 0.0, 0
    task = core.task
    while env.agents:
        u, delta = pol.act(core.state, core.aligned, t)
        a = normalize_actions(u, delta, core.config, env.params)[0]      # (n, 2) in [-1, 1]
        assert np.abs(a).max() <= 1 + 1e-9
        obs, rew, term, trunc, infos = env.step(dict(zip(env.agents, a.astype(np.float32))))
        total += rew["agent_0"]
        shaping += float(task.reward("shared", core.snapshot)[0, 0])
        t += 1
        assert not any(trunc.values())
    info = infos["agent_0"]
    assert info["success"] and all(term.values()) and t == info["first_hit"]
    assert t <= pol.bound(env.params)
    cfg = core.config
    assert (cfg.target_bonus, cfg.bound_weight) == (BOUND_OBJECTIVE["target_bonus"],
                                                    BOUND_OBJECTIVE["bound_weight"])
    expect = (cfg.target_bonus + cfg.bound_weight / env.params.n * info["log_path_prob"]
              + cfg.reward_weight * shaping)
    # float32 actions: the path probability is the one of the applied (rounded) actions
    assert total == pytest.approx(expect, rel=1e-6, abs=1e-6)
    assert info["log_path_prob"] < 0


def test_bound_ids_reward_never_pays_for_waiting():
    # the shaping over the whole horizon stays below the bonus
    for env_id in ("vicsek/disorder-bound-v1", "vicsek/spread-bound-v1"):
        cfg = make(env_id).config
        assert cfg.reward_weight * 1.0 * cfg.max_steps < cfg.target_bonus
