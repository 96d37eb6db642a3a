"""A step of fewer copies than threads splits each copy's stages over the cores
(``engine._dense_step_kernel_intra``): bitwise the serial kernel for any number of pieces
and threads, on both neighbour paths, and taken by default only for large copies while no
other job holds the cores (``ThreadChoice``'s default mode)."""

from __future__ import annotations

from types import SimpleNamespace

import numba
import numpy as np
import pytest
from extras import require

from vicsek_env import VicsekParams
from vicsek_env.control import ControlConfig, ControlledVicsek, engine
from vicsek_env.core import threading_layer
from vicsek_env.core.params import UniformRadius

CASES = [
    (dict(n=600, L=24.0), dict()),                                        # cells, periodic
    (dict(n=700, L=12.0, system="II"), dict(K=3)),
    (dict(n=600, L=20.0, boundary="open"), dict(egocentric=True, obs_time=True)),
    (dict(n=550, L=15.0, radius=UniformRadius(0.0, 2.0)), dict(K=0, obs_position=True)),
    (dict(n=520, L=3.0), dict(K=8)),                                      # dense
    (dict(n=530, L=4.0, system="II", boundary="open"), dict(K=20, egocentric=True)),
]
#: 1 piece, a few, an odd count, the engine's own, more pieces than agents and cells.
PIECES = [1, 2, 7, engine.ThreadChoice.SPLIT_PIECES, 5000]


def _threads(k: int) -> int:
    return min(k, numba.config.NUMBA_NUM_THREADS)


def _engine(pkw, ckw, B):
    eng = ControlledVicsek(VicsekParams(**pkw), ControlConfig(**ckw), batch=B, threads=False)
    rng = np.random.default_rng(5)
    eng.reset(rng)
    for _ in range(3):  # a state that has moved: clusters, open-plane spread
        eng.step(rng.uniform(eng.action_low, eng.action_high, (B, eng.n, eng.action_dim)), rng)
    return eng, rng


def _kernel(fn, eng, inc, use_cells, *extra):
    s, cfg, plan = eng.state, eng.config, eng._plan
    P2, TH2 = np.empty_like(s.positions), np.empty_like(s.headings)
    out = eng._outputs()
    out[0][...] = 0.0  # the columns the kernel leaves (time, position) the same in both
    ok = fn(s.positions, eng.aligned, inc, float(eng.params.v), s.radii, *eng._geometry,
            use_cells, plan.max_cells_per_axis, cfg.K, bool(cfg.egocentric), P2, TH2, *out,
            *extra)
    return ok, (P2, TH2, *out)


@pytest.mark.parametrize(("pkw", "ckw"), CASES)
@pytest.mark.parametrize("B", [1, 3])
def test_split_step_kernel_is_the_serial_kernel_bit_for_bit(pkw, ckw, B):
    eng, rng = _engine(pkw, ckw, B)
    inc = rng.uniform(-0.4, 0.4, (B, eng.n))
    # Each copy on its own path, every copy dense, and every other one dense (both paths
    # are exact; the cell list needs the plan's say-so: 3 cells per periodic axis).
    own = eng._plan.use_cells
    for use_cells in (own, np.zeros(B, bool), own & (np.arange(B) % 2 == 0)):
        ok, ref = _kernel(engine._dense_step_kernel, eng, inc, use_cells)
        assert ok
        old = numba.get_num_threads()
        try:
            for threads in (1, 2):
                numba.set_num_threads(_threads(threads))
                for pieces in PIECES:
                    ok, got = _kernel(engine._dense_step_kernel_intra, eng, inc, use_cells,
                                      pieces)
                    assert ok
                    for a, b in zip(ref, got):
                        assert a.dtype == b.dtype
                        np.testing.assert_array_equal(a, b)
        finally:
            numba.set_num_threads(old)


def test_split_step_kernel_refuses_a_non_finite_increment():
    eng, rng = _engine(*CASES[0], 1)
    inc = rng.uniform(-0.4, 0.4, (1, eng.n))
    inc[0, 17] = np.nan
    ok, _ = _kernel(engine._dense_step_kernel_intra, eng, inc, eng._plan.use_cells, 16)
    assert not ok


@pytest.mark.parametrize(("pkw", "ckw"), [CASES[0], CASES[2], CASES[4]])
def test_default_engine_splits_a_large_copy_with_the_same_bits(pkw, ckw, monkeypatch):
    monkeypatch.setattr(engine.ThreadChoice, "SPLIT_MIN_N", 500)  # these sizes split too
    if numba.config.NUMBA_NUM_THREADS < 2:
        # One thread only: the engine is told of two, so the split still runs (on one).
        monkeypatch.setattr(engine, "numba", SimpleNamespace(get_num_threads=lambda: 2))
    calls = []
    split = engine._dense_step_kernel_intra
    monkeypatch.setattr(engine, "_dense_step_kernel_intra",
                        lambda *a: calls.append(a[-1]) or split(*a))
    params, cfg = VicsekParams(**pkw), ControlConfig(**ckw)
    old = numba.get_num_threads()
    numba.set_num_threads(_threads(2))
    try:
        runs = []
        for mode in (False, None):
            eng = ControlledVicsek(params, cfg, batch=1, threads=mode)
            eng.threads.crowded = lambda threads: False  # a quiet machine, whatever runs
            rng = np.random.default_rng(8)
            eng.reset(rng)
            out = []
            for _ in range(12):
                a = rng.uniform(-1.2, 1.2, (1, params.n, cfg.action_dim)) * eng.action_high
                r = eng.step(a, rng)
                out += [r.obs, r.rewards, r.phi, r.d_theta, r.in_target, eng.aligned,
                        eng.state.positions, eng.state.headings]
            runs.append(out)
    finally:
        numba.set_num_threads(old)
    assert calls == [engine.ThreadChoice.SPLIT_PIECES] * 12  # the default run only
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _choice(B, n, mode, crowded, monkeypatch, threads=2):
    clock = _Clock()
    monkeypatch.setattr(engine.time, "monotonic", clock)
    monkeypatch.setattr(engine.numba, "get_num_threads", lambda: threads)
    reads = []
    tc = engine.ThreadChoice(B, n, mode, crowded=lambda t: reads.append(t) or crowded())
    return tc, clock, reads


def test_default_mode_splits_only_large_copies_fewer_than_the_threads(monkeypatch):
    big = engine.ThreadChoice.SPLIT_MIN_N
    for B, n, threads in ((1, big - 1, 2), (2, 10**5, 2), (4, 10**5, 4), (1, 10**5, 1)):
        tc, _, reads = _choice(B, n, None, lambda: False, monkeypatch, threads)
        assert not any(tc.pick() for _ in range(50))
        assert reads == []  # no reading where no split applies
    tc, _, reads = _choice(3, big, None, lambda: False, monkeypatch, threads=4)
    assert all(tc.pick() for _ in range(50)) and reads == [4] and tc.split


def test_default_mode_reads_the_load_at_most_once_per_check_interval(monkeypatch):
    held = [False]
    tc, clock, reads = _choice(1, 10**4, None, lambda: held[0], monkeypatch)
    assert all(tc.pick() for _ in range(100))
    assert len(reads) == 1  # one reading for 100 steps inside the interval
    held[0] = True
    assert tc.pick()  # the reading still holds
    clock.t += 1.01 * threading_layer.CROWD_CHECK_S
    assert not any(tc.pick() for _ in range(100))  # read again: serial while held
    assert len(reads) == 2
    held[0] = False
    clock.t += 1.01 * threading_layer.CROWD_CHECK_S
    assert tc.pick() and len(reads) == 3


def test_explicit_modes_and_the_split(monkeypatch):
    tc, _, reads = _choice(1, 10**4, False, lambda: False, monkeypatch)
    assert not any(tc.pick() for _ in range(20))
    tc, _, reads = _choice(1, 10**4, True, lambda: True, monkeypatch)
    assert all(tc.pick() for _ in range(20)) and reads == []  # forced, whatever the load
    assert tc.split
    # Small copies, fewer than the threads: the copies over the threads, not split.
    tc, _, _ = _choice(3, 500, True, lambda: False, monkeypatch, threads=4)
    assert tc.pick() and not tc.split
    tc, _, _ = _choice(3, 500, None, lambda: False, monkeypatch, threads=4)
    assert not tc.pick() and not tc.split
    # "auto" times the split against serial, with the load read per threaded trial.
    tc, _, reads = _choice(1, 10**4, "auto", lambda: True, monkeypatch)
    assert not any(tc.pick() for _ in range(20)) and len(reads) == 1


def test_every_front_end_takes_threads():
    import vicsek_env
    from vicsek_env.envs.gym_env import VicsekCentralEnv

    assert vicsek_env.make("vicsek/order-v1", n=30, threads=False).core.threads.mode is False
    assert vicsek_env.make("vicsek/order-v1", n=30).core.threads.mode is None
    assert VicsekCentralEnv("vicsek/order-v1", n=30, threads="auto").core.threads.mode == "auto"
    for bad in ("many", 2, 1.0):
        with pytest.raises(ValueError, match="threads"):
            vicsek_env.make("vicsek/order-v1", n=30, threads=bad)
    require("stable_baselines3", "train")  # the VecEnv's extra: skips locally, fails in CI
    from vicsek_env.envs.vec_env import VicsekVecEnv

    assert VicsekVecEnv("vicsek/order-v1", 2, n=30).core.threads.mode is None
    with pytest.raises(ValueError, match="threads"):
        VicsekVecEnv("vicsek/order-v1", 2, n=30, threads="many")
