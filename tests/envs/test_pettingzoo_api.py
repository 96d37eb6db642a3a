"""PettingZoo's own API tests on every registered id (n kept small through overrides)."""

from __future__ import annotations

import types
import warnings
from functools import partial

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test, state_test
from pettingzoo.test.api_test import api_test

import vicsek_env.registry as registry

IDS = registry.list_envs()
SMALL = {"n": 6, "max_steps": 40}


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_api(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo reports API problems as warnings
        parallel_api_test(pettingzoo.make("parallel", env_id, **SMALL), num_cycles=60)


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_seed(env_id):
    parallel_seed_test(partial(registry.make, env_id, **SMALL), num_cycles=30)


@pytest.mark.parametrize("env_id", IDS)
def test_max_cycles(env_id):
    mod = types.SimpleNamespace(
        parallel_env=partial(pettingzoo.make, "parallel", env_id, n=6),
        env=partial(pettingzoo.make, "aec", env_id, n=6),
    )
    max_cycles_test(mod)


@pytest.mark.parametrize("env_id", IDS)
def test_state(env_id):
    with warnings.catch_warnings():
        # the open plane has unbounded positions: PettingZoo warns about infinite bounds
        warnings.filterwarnings("ignore", message=".*infinity.*")
        state_test(pettingzoo.make("aec", env_id, **SMALL),
                   pettingzoo.make("parallel", env_id, **SMALL), num_cycles=10)


@pytest.mark.parametrize("env_id", IDS[:3])
def test_aec_api(env_id):
    api_test(registry.make_aec(env_id, n=4, max_steps=20), num_cycles=25)


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_render(env_id):
    env = registry.make(env_id, n=6, render_mode="rgb_array", render_options={"size": (64, 64)})
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0
    env.close()
