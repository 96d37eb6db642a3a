"""SuperSuit's PettingZoo-to-VecEnv path (the second choice after vicsek_env.envs.vec_env)."""

from __future__ import annotations

import numpy as np
import pytest
from extras import require  # noqa: E402

ss = require("supersuit", "train")
require("stable_baselines3", "train")

from vicsek_env.envs.vec_env import VicsekVecEnv  # noqa: E402
from vicsek_env.registry import make  # noqa: E402


def _venv(copies=2, n=4, max_steps=6):
    v = ss.pettingzoo_env_to_vec_env_v1(make("vicsek/order-v1", n=n, max_steps=max_steps))
    return ss.concat_vec_envs_v1(v, copies, num_cpus=0, base_class="stable_baselines3")


def test_supersuit_vec_env_contract():
    venv = _venv()
    assert venv.num_envs == 8
    native = VicsekVecEnv("vicsek/order-v1", 2, n=4, max_steps=6)
    assert venv.observation_space == native.observation_space
    assert venv.action_space == native.action_space
    # SuperSuit 3.11's SB3 wrapper has no working seed() (ConcatVecEnv lacks it): seed the
    # inner vector env's reset instead (docs/training.md says so).
    with pytest.raises(AttributeError):
        venv.seed(0)
    obs, _ = venv.venv.reset(seed=0)
    again, _ = _venv().venv.reset(seed=0)
    np.testing.assert_array_equal(obs, again)
    obs = venv.reset()  # no seed: continues the seeded stream
    assert obs.shape == (8, 45) and obs.dtype == np.float32
    for t in range(1, 7):
        obs, rew, done, infos = venv.step(np.zeros((8, 1), np.float32))
        assert rew.shape == (8,) and len(infos) == 8
        assert done.all() == (t == 6) and done.any() == (t == 6)
    # at the truncation every slot reports its last observation (SuperSuit 3.11 sets no
    # TimeLimit.truncated, so SB3 does not bootstrap there: one reason it is second choice)
    assert all(i["terminal_observation"].shape == (45,) for i in infos)
    assert all(0.0 <= i["phi"] <= 1.0 for i in infos)
    assert np.abs(obs - np.stack([i["terminal_observation"] for i in infos])).max() > 0


def test_supersuit_path_trains_with_ppo():
    from stable_baselines3 import PPO

    venv = _venv()
    venv.venv.reset(seed=0)
    # no seed= here: PPO would call the wrapper's broken seed()
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu")
    model.learn(128)
    assert model.num_timesteps >= 128
