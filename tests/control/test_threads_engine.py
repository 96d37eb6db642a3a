"""The batched engine (what the VecEnv and TorchRL env step) is bitwise the same for any
number of threads: observations, rewards, measures and the state."""

from __future__ import annotations

import numba
import numpy as np

from vicsek_env import VicsekParams
from vicsek_env.control import ControlConfig, ControlledVicsek


def _episode(threads: int):
    old = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        eng = ControlledVicsek(VicsekParams(n=40, L=5.0), ControlConfig(), batch=48)
        rng = np.random.default_rng(3)
        eng.reset(rng)
        out = []
        for _ in range(15):
            a = rng.uniform(eng.action_low, eng.action_high, size=(48, 40, eng.action_dim))
            r = eng.step(a, rng)
            out += [r.obs.copy(), r.rewards.copy(), r.phi, r.d_theta,
                    eng.state.positions.copy(), eng.state.headings.copy()]
        return out
    finally:
        numba.set_num_threads(old)


def test_engine_is_the_same_for_one_and_two_threads():
    for a, b in zip(_episode(1), _episode(2)):
        assert np.array_equal(a, b)
