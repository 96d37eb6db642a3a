"""The one success in the PettingZoo and Gymnasium infos, the closed edge of a band through the
env, normalised action spaces (Gymnasium's checker, PettingZoo's API test) and the reward
options through the env."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from vicsek_env.envs.gym_env import VicsekCentralEnv
from vicsek_env.envs.parallel_env import VicsekParallelEnv

SPREAD = {"positions": [[2.0, 2.0], [2.01, 2.0], [2.02, 2.0], [2.03, 2.0]],
          "headings": [-0.8, 0.8, -0.8, 0.8], "radii": [1.0] * 4}


def _pz(**kw):
    return VicsekParallelEnv(n=4, eta=0.5, delta=0.125, uncertainty="zero", **kw)


def _const(env, value):
    return {a: np.array([value], np.float32) for a in env.agents}


def test_parallel_infos_success_first_hit_and_edge_termination():
    """Landing on the closed edge max |theta| = alpha/2 (float32 action, rounding of the
    step) counts as in target, and terminate_on_target ends the episode."""
    env = _pz(terminate_on_target=True)
    _, infos = env.reset(seed=0, options={"state": SPREAD})
    i0 = infos["agent_0"]
    assert i0["success"] is False and i0["first_hit"] == -1 and i0["in_target"] is False
    # the spread headings have thetã = 0 (a complete graph): u = alpha/2 lands on the edge
    _, _, term, trunc, infos = env.step(_const(env, env.config.alpha / 2))
    assert np.abs(env.core.state.headings).max() == pytest.approx(0.25, abs=1e-7)
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert all(d["success"] is True and d["in_target"] is True and d["first_hit"] == 1
               for d in infos.values())


def test_parallel_success_stays_after_leaving_the_band():
    env = _pz()
    env.reset(seed=0, options={"state": SPREAD})
    env.step(_const(env, 0.0))                          # aligned at 0: in target
    m = 0.375
    acts = {a: np.array([m if i % 2 else -m], np.float32) for i, a in enumerate(env.agents)}
    _, _, _, _, infos = env.step(acts)                  # spread to +-m > alpha/2: out
    d = infos["agent_3"]
    assert d["in_target"] is False and d["success"] is True and d["first_hit"] == 1
    _, infos = env.reset(seed=1)                        # a new episode clears it
    assert infos["agent_0"]["first_hit"] in (-1, 0)
    assert infos["agent_0"]["success"] is (infos["agent_0"]["first_hit"] == 0)


def test_gym_info_is_success_is_reached():
    env = VicsekCentralEnv(None, n=4, eta=0.5, delta=0.125, uncertainty="zero")
    _, info = env.reset(seed=0, options={"state": SPREAD})
    assert info["success"] is False and info["is_success"] is False and info["first_hit"] == -1
    env.step(np.zeros(4, np.float32))
    m = 0.375
    _, _, _, _, info = env.step(np.array([-m, m, -m, m], np.float32))
    assert info["in_target"] is False
    assert info["success"] is True and info["is_success"] is True and info["first_hit"] == 1


@pytest.mark.parametrize("mode", ["fixed", "adaptive"])
def test_normalized_spaces_pass_the_checkers_without_the_scale_warning(mode):
    env = VicsekCentralEnv("vicsek/order-v1", n=4, max_steps=10, action_mode=mode,
                           action_scale="normalized")
    assert env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not [w for w in caught if "normalized space" in str(w.message)]
    # the absolute space is the one the checker warns about (so the check above can fail)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(VicsekCentralEnv("vicsek/order-v1", n=4, max_steps=10, action_mode=mode),
                  skip_render_check=True)
    assert [w for w in caught if "normalized space" in str(w.message)]
    pz = VicsekParallelEnv(n=4, max_steps=10, action_mode=mode, action_scale="normalized")
    box = pz.action_space("agent_0")
    assert box.low.tolist() == [-1.0] * box.shape[0] and box.high.tolist() == [1.0] * box.shape[0]
    parallel_api_test(pz, num_cycles=5)


def test_normalized_out_of_range_counted_in_infos():
    env = VicsekParallelEnv(n=4, action_scale="normalized")
    env.reset(seed=0)
    acts = _const(env, 0.5)
    acts["agent_1"] = np.array([1.5], np.float32)
    acts["agent_2"] = np.array([np.nextafter(np.float32(1), np.float32(2))], np.float32)
    _, _, _, _, infos = env.step(acts)
    assert [infos[a]["clipped"] for a in env.agents] == [0, 1, 0, 0]


def test_reward_options_through_the_env():
    """reward_weight = 0, a target bonus and the bound term: the shared episode return is the
    bonus plus w / n * log_path_prob."""
    env = _pz(reward_weight=0.0, target_bonus=3.0, bound_weight=0.5, max_steps=3)
    env.reset(seed=0, options={"state": SPREAD})
    ret = 0.0
    while env.agents:
        _, rew, _, _, infos = env.step(_const(env, 0.0))
        assert len(set(rew.values())) == 1  # shared
        ret += rew["agent_0"]
    lp = infos["agent_0"]["log_path_prob"]
    assert lp == pytest.approx(3 * 4 * np.log(0.25))
    assert ret == pytest.approx(3.0 + 0.5 / 4 * lp)
