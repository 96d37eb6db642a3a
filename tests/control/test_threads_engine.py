"""The batched engine (what the VecEnv and TorchRL env step) is bitwise the same for any
number of threads: observations, rewards, measures and the state."""

from __future__ import annotations

import numba
import numpy as np

from vicsek_env import VicsekParams
from vicsek_env.control import ControlConfig, ControlledVicsek


def _episode(threads: int, mode=True):
    old = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        eng = ControlledVicsek(VicsekParams(n=40, L=5.0), ControlConfig(), batch=48,
                               threads=mode)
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
    ref = _episode(1, False)
    for got in (_episode(1), _episode(2), _episode(2, "auto")):
        for a, b in zip(ref, got):
            assert np.array_equal(a, b)


def test_threads_mode_is_checked():
    import pytest

    with pytest.raises(ValueError, match="threads"):
        ControlledVicsek(VicsekParams(n=10), ControlConfig(), batch=2, threads="yes")
