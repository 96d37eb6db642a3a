"""The bound-objective ids (v2): the paper's controller, driven through the PettingZoo env with
normalised actions, reaches the target within its bound, the episode ends there
(terminated), and its return is the bonus plus bound_weight / n x the log path-probability
bound; the uncontrolled model earns 0; the v1 ids are retired with their successor named."""

import numpy as np
import pytest

import agents
from vicsek_env.control.actions import normalize_actions
from vicsek_env.registry import make, resolve
from vicsek_env.tasks.base import BOUND_OBJECTIVE


def _run(env, policy=None, seed=4):
    obs, infos = env.reset(seed=seed)
    core = env.core
    if policy is not None:
        policy.reset(env.params, core.state)
    total, t = 0.0, 0
    while env.agents:
        if policy is None:  # the uncontrolled model: delta = eta (a1 = 1), u = 0
            a = np.tile(np.array([0.0, 1.0], np.float32), (env.params.n, 1))
        else:
            u, delta = policy.act(core.state, core.aligned, t)
            a = normalize_actions(u, delta, core.config, env.params)[0]   # (n, 2) in [-1, 1]
            assert np.abs(a).max() <= 1 + 1e-9
        obs, rew, term, trunc, infos = env.step(dict(zip(env.agents, a.astype(np.float32))))
        total += rew["agent_0"]
        t += 1
    return total, t, term, trunc, infos["agent_0"]


@pytest.mark.parametrize("env_id, name", [("vicsek/disorder-bound-v2", "lem3"),
                                          ("vicsek/spread-bound-v2", "lem3_new")])
def test_controller_return_is_bonus_plus_bound(env_id, name):
    env = make(env_id, n=12)
    pol = agents.make(name)
    total, t, term, trunc, info = _run(env, pol)
    cfg = env.core.config
    assert {k: getattr(cfg, k) for k in BOUND_OBJECTIVE} == BOUND_OBJECTIVE
    # ends on the first hit, within the lemma's bound
    assert info["success"] and all(term.values()) and not any(trunc.values())
    assert t == info["first_hit"] <= pol.bound(env.params) < env.config.max_steps
    expect = cfg.target_bonus + cfg.bound_weight / env.params.n * info["log_path_prob"]
    # float32 actions: the path probability is the one of the applied (rounded) actions
    assert total == pytest.approx(expect, rel=1e-6, abs=1e-6)
    assert info["log_path_prob"] < 0 and total > 0


@pytest.mark.parametrize("env_id", ["vicsek/disorder-bound-v2", "vicsek/spread-bound-v2"])
def test_uncontrolled_model_earns_nothing(env_id):
    env = make(env_id, n=12, max_steps=60)
    total, t, term, trunc, info = _run(env, None)
    assert not info["success"] and all(trunc.values()) and t == 60
    assert total == 0.0 and info["log_path_prob"] == 0.0


@pytest.mark.parametrize("env_id, name", [("vicsek/disorder-bound-v2", "lem3"),
                                          ("vicsek/spread-bound-v2", "lem3_new")])
def test_bonus_outweighs_the_controllers_bound(env_id, name):
    # at the id's own n = 40: the paper's controller, with its fixed delta and its full
    # time, earns more than the uncontrolled model's 0
    total, t, term, trunc, info = _run(make(env_id), agents.make(name), seed=1)
    assert info["success"] and total > 0


def test_bound_term_favours_wider_delta():
    # the same state, the same u: a wider delta_i earns a larger (less negative) reward
    env = make("vicsek/disorder-bound-v2", n=6)
    rewards = []
    for a1 in (-0.5, 0.5):
        env.reset(seed=2)
        a = np.array([0.0, a1], np.float32)
        _, rew, *_ = env.step({ag: a for ag in env.agents})
        rewards.append(rew["agent_0"])
    assert rewards[1] > rewards[0]


@pytest.mark.parametrize("task", ["disorder", "spread"])
def test_v1_is_retired_with_its_successor(task):
    with pytest.raises(ValueError, match=f"vicsek/{task}-bound-v2"):
        resolve(f"vicsek/{task}-bound-v1")
