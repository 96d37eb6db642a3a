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


def _choices(crowded, steps, serial_s=1.0, threaded_s=0.5, monkeypatch=None):
    """The picks of an "auto" ThreadChoice over ``steps`` steps with fixed step times and
    ``crowded(k)`` saying whether other jobs hold the cores at step k; also the steps at
    which the load was read."""
    from vicsek_env.control import engine

    monkeypatch.setattr(engine, "use_threads", lambda B, work: True)
    reads = []
    tc = engine.ThreadChoice(64, 40, "auto",
                             crowded=lambda threads: reads.append(tc.k) or crowded(tc.k))
    picks = []
    for _ in range(steps):
        threaded = tc.pick()
        picks.append(threaded)
        tc.record(threaded, threaded_s if threaded else serial_s)
    return picks, reads


def test_auto_pays_no_threaded_step_while_the_cores_are_held(monkeypatch):
    picks, reads = _choices(lambda k: True, 5000, monkeypatch=monkeypatch)
    assert not any(picks)
    # One reading per deferred trial, the waits doubling: a handful in 5000 steps.
    assert 3 <= len(reads) <= 12
    assert all(b - a >= 16 for a, b in zip(reads, reads[1:]))


def test_auto_on_a_quiet_machine_runs_the_faster_kernel(monkeypatch):
    picks, reads = _choices(lambda k: False, 400, monkeypatch=monkeypatch)
    assert picks[:2] == [True, True] and picks[2:4] == [False, False]  # each timed twice
    # Threaded is faster here and stays the choice, but for serial probes whose waits
    # double as they lose (steps 16, 48, 112, 240).
    assert picks[4:].count(False) <= 5
    assert reads == [1, 2]  # only the threaded trials read the load
    picks, _ = _choices(lambda k: False, 400, serial_s=0.5, threaded_s=1.0,
                        monkeypatch=monkeypatch)
    assert sum(picks[4:]) <= 10  # serial is faster: only rare threaded probes


def test_auto_takes_up_threads_once_the_load_is_gone(monkeypatch):
    picks, _ = _choices(lambda k: k < 100, 2000, monkeypatch=monkeypatch)
    assert not any(picks[:99])
    assert picks[-1000:].count(False) <= 4  # threaded, but for the rare serial probes
