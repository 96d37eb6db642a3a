"""The centralised Gymnasium form: check_env, registration, equivalence with PettingZoo."""

from __future__ import annotations

import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from extras import require
from gymnasium.utils.env_checker import check_env

from vicsek_env.envs.gym_env import VicsekCentralEnv
from vicsek_env.envs.parallel_env import ResetNeeded, VicsekParallelEnv
from vicsek_env.registry import ENVS, gym_id, register_all


@pytest.mark.parametrize("observation", ["local", "state"])
@pytest.mark.parametrize("gid", ["vicsek_env/order-v1", "vicsek_env/disorder-II-v1",
                                 "vicsek_env/disconnect-v1"])
def test_check_env(gid, observation):
    env = gymnasium.make(gid, n=5, max_steps=20, observation=observation)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_check_env_with_rendering_and_adaptive_actions():
    env = VicsekCentralEnv("vicsek/order-v1", n=4, action_mode="adaptive",
                           render_mode="rgb_array")
    check_env(env)
    assert env.action_space.shape == (8,)
    env.reset(seed=0)
    img = env.render()
    assert img.ndim == 3 and img.dtype == np.uint8


def test_every_id_registered_and_makes():
    assert register_all() == list(ENVS)  # idempotent
    for gid in map(gym_id, ENVS):
        env = gymnasium.make(gid, n=4)
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        assert {"phi", "d_theta", "in_target", "log_path_prob"} <= set(info)


def test_registration_needs_no_sb3_and_module_prefix_works():
    code = ("import sys; sys.modules['stable_baselines3'] = None\n"
            "import gymnasium\n"
            "e = gymnasium.make('vicsek_env.envs:vicsek_env/order-v1', n=3)\n"
            "print(e.reset(seed=0)[0].shape)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "(135,)" in out.stdout


def test_same_seed_same_trajectory_as_pettingzoo():
    kw = {"n": 6, "max_steps": 30}
    env = gymnasium.make("vicsek_env/order-II-v0", **kw)
    pz = VicsekParallelEnv(**{**ENVS["vicsek/order-II-v0"].kwargs, **kw})
    obs, _ = env.reset(seed=8)
    obs_p, _ = pz.reset(seed=8)
    rng = np.random.default_rng(0)
    for _ in range(30):
        np.testing.assert_array_equal(obs, np.concatenate([obs_p[a] for a in pz.agents]))
        a = rng.uniform(-0.5, 0.5, 6).astype(np.float32)
        obs, rew, term, trunc, info = env.step(a)
        obs_p, r, _, tr, ip = pz.step({ag: a[i:i + 1] for i, ag in enumerate(pz.agents)})
        assert rew == pytest.approx(np.mean(list(r.values())))
        assert info["phi"] == ip["agent_0"]["phi"]
        assert trunc == tr["agent_0"]
    assert trunc and not term
    with pytest.raises(ResetNeeded):
        env.unwrapped.step(a)
    np.testing.assert_array_equal(env.unwrapped.state(), pz.state())


def test_bad_input():
    env = VicsekCentralEnv("vicsek/order-v1", n=3)
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(3, np.float32))
    env.reset(seed=0)
    h = env.core.state.headings.copy()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0.0, np.nan, 0.0]))
    np.testing.assert_array_equal(env.core.state.headings, h)
    with pytest.raises(ValueError, match="observation"):
        VicsekCentralEnv("vicsek/order-v1", observation="pixels")
    with pytest.raises(ValueError, match="not registered"):
        VicsekCentralEnv("vicsek/none-v0")


def test_sb3_make_vec_env():
    require("stable_baselines3", "train")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env("vicsek_env/order-v1", n_envs=2, seed=0,
                        env_kwargs={"n": 4, "max_steps": 10})
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    assert model.num_timesteps >= 64
