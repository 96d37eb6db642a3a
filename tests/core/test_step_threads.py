"""The step-by-step functions (``neighbourhood``, ``update``, ``step``, ``VicsekModel``) on
every core: a large copy split over the cores (``_kernels.align_split``, ``update_split``)
and a batch's copies over the cores (``align_copies_par``) give the serial bits for any
number of pieces and threads, and the default takes the split only for large copies while
no other job holds the cores (``dynamics.threaded_form``)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from thread_count import with_threads

from vicsek_env import UniformNoise, VicsekParams
from vicsek_env.core import _kernels as K
from vicsek_env.core import dynamics
from vicsek_env.core.dynamics import (
    VicsekModel,
    initial_state,
    neighbourhood,
    noisy_step,
    step,
    update,
)
from vicsek_env.core.params import UniformRadius

_E1 = np.zeros(1, np.int64)
_EOFF = np.zeros((1, 2))


def _bits(*arrays) -> bytes:
    return b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)


#: (B, n, L, periodic, System I, radii spread, each copy's path).
KERNEL_CASES = [
    (1, 3000, 27.0, True, True, False, [True]),          # cells, periodic
    (1, 2500, 25.0, False, False, True, [True]),         # cells, open, per-agent radii
    (1, 900, 2.5, True, True, False, [False]),           # dense (under 3 cells per axis)
    (1, 700, 6.0, False, False, True, [False]),          # dense, open
    (3, 400, 9.0, True, False, True, [True, False, True]),  # mixed paths
    (2, 1, 5.0, True, True, False, [True, False]),       # one agent per copy
]
#: 1 piece, a few, an odd count, the default, more pieces than agents and cells.
PIECES = [1, 2, 7, dynamics.STEP_SPLIT_PIECES, 5000]


@pytest.mark.parametrize("case", KERNEL_CASES)
def test_split_and_copies_kernels_are_the_serial_kernels_bit_for_bit(case):
    B, n, L, periodic, one, spread, paths = case
    rng = np.random.default_rng(11)
    P = rng.uniform(0.0, L, (B, n, 2))
    TH = rng.uniform(-np.pi, np.pi, (B, n))
    R = rng.uniform(0.3, 1.6, (B, n)) if spread else np.ones((B, n))
    cells = np.array(paths)
    inc = rng.uniform(-0.5, 0.5, (B, n))
    ref = K.neighbourhood_all(P, TH, R, L, periodic, one, cells, 64, 0, _E1, _E1, _EOFF)[0]
    moved = K.update_state(P, ref, inc, 0.07, L, periodic)
    for k in (1, 2):
        for pieces in PIECES:
            tilde = with_threads(k, lambda pieces=pieces: K.align_split(
                P, TH, R, L, periodic, one, cells, 64, pieces))
            assert _bits(tilde) == _bits(ref), (k, pieces)
            new = with_threads(k, lambda pieces=pieces: K.update_split(
                P, ref, inc, 0.07, L, periodic, pieces))
            assert new[2] and _bits(*new[:2]) == _bits(*moved[:2]), (k, pieces)
        tilde = with_threads(k, lambda: K.align_copies_par(P, TH, R, L, periodic, one, cells,
                                                            64))
        assert _bits(tilde) == _bits(ref), k


def test_split_update_refuses_a_non_finite_increment():
    rng = np.random.default_rng(2)
    P = rng.uniform(0.0, 10.0, (1, 50, 2))
    tilde = rng.uniform(-np.pi, np.pi, (1, 50))
    inc = np.zeros((1, 50))
    inc[0, 31] = np.nan
    assert not K.update_split(P, tilde, inc, 0.03, 10.0, True, 4)[2]


MODEL_CASES = [
    VicsekParams(n=4500, L=33.0, noise=UniformNoise(0.5)),                  # cells, periodic
    VicsekParams(n=4100, L=30.0, system="II", boundary="open", noise=UniformNoise(0.3),
                 radius=UniformRadius(0.5, 1.5)),
    VicsekParams(n=4000, L=2.5, noise=UniformNoise(0.4)),                   # dense
]


@pytest.mark.parametrize("p", MODEL_CASES)
def test_model_trajectory_is_the_same_serial_split_and_forced(p, monkeypatch):
    # The default splits these copies (n >= STEP_SPLIT_MIN_N, one copy, free cores), True
    # forces the split, False is serial: the same trajectory, bit for bit, over many steps
    # and on one thread or two (on a one-thread machine the split runs its pieces in turn).
    monkeypatch.setattr(dynamics.threading_layer, "cores_crowded", lambda threads: False)
    monkeypatch.setattr(dynamics, "_crowd", dynamics.threading_layer.CrowdReading())
    assert p.n >= dynamics.STEP_SPLIT_MIN_N
    forms = []
    real = dynamics.threaded_form

    def spy(B, n, threads):
        forms.append(real(B, n, threads))
        return forms[-1]

    monkeypatch.setattr(dynamics, "threaded_form", spy)

    def run(threads):
        m = VicsekModel(p, seed=4, threads=threads)
        for _ in range(15):
            m.step()
        return _bits(m.state.positions, m.state.headings)

    serial = with_threads(1, lambda: run(False))
    assert set(forms) == {None}
    forms.clear()
    for k in (1, 2):
        for threads in (None, True):
            forms.clear()
            assert with_threads(k, lambda: run(threads)) == serial, (k, threads)  # noqa: B023
            two = min(k, numba.config.NUMBA_NUM_THREADS) > 1
            assert set(forms) == ({"split"} if two else {None}), (k, threads, set(forms))
    # On a one-thread machine the split is never chosen: run the split kernels directly
    # through the same entry points by pretending to have two threads.
    monkeypatch.setattr(dynamics.numba, "get_num_threads", lambda: 2)
    forms.clear()
    assert run(None) == serial
    assert set(forms) == {"split"}


def test_batched_copies_over_the_cores_are_the_serial_step():
    p = VicsekParams(n=300, L=9.0, noise=UniformNoise(0.5), radius=UniformRadius(0.4, 1.4))
    s = initial_state(p, np.random.default_rng(0), batch=6)
    inc = np.random.default_rng(1).uniform(-0.5, 0.5, (6, 300))
    ref = step(s, inc, p, threads=False)
    for k in (1, 2):
        got = with_threads(k, lambda: step(s, inc, p, threads=True))
        assert _bits(got[0].positions, got[0].headings, got[1]) == _bits(
            ref[0].positions, ref[0].headings, ref[1])
    assert dynamics.threaded_form(6, 300, True) == (
        "copies" if numba.get_num_threads() > 1 else None)


def test_default_stays_serial_for_small_copies_and_crowded_cores(monkeypatch):
    seen = []
    monkeypatch.setattr(dynamics.threading_layer, "cores_crowded",
                        lambda threads: seen.append(threads) or True)
    monkeypatch.setattr(dynamics, "_crowd", dynamics.threading_layer.CrowdReading())
    monkeypatch.setattr(dynamics.numba, "get_num_threads", lambda: 2)
    # Small copies, or as many copies as threads: no load reading at all.
    assert dynamics.threaded_form(1, dynamics.STEP_SPLIT_MIN_N - 1, None) is None
    assert dynamics.threaded_form(2, 10**5, None) is None
    assert seen == []
    # Large: one reading, which holds for CROWD_CHECK_S, and crowded cores keep it serial.
    assert dynamics.threaded_form(1, 10**5, None) is None
    assert dynamics.threaded_form(1, 10**5, None) is None
    assert seen == [2]
    # True splits whatever the load; False never threads.
    assert dynamics.threaded_form(1, 10**5, True) == "split"
    assert dynamics.threaded_form(1, 10**5, False) is None
    assert dynamics.threaded_form(8, 10**3, False) is None
    assert seen == [2]
    # After the interval a new reading is taken.
    dynamics._crowd.at -= 2 * dynamics.threading_layer.CROWD_CHECK_S
    monkeypatch.setattr(dynamics.threading_layer, "cores_crowded", lambda threads: False)
    assert dynamics.threaded_form(1, 10**5, None) == "split"


@pytest.mark.parametrize("bad", [1, 0, 1.0, "auto", "yes", np.True_])
def test_bad_threads_are_refused_with_the_state_untouched(bad):
    p = VicsekParams(n=30, L=4.0)
    s = initial_state(p, np.random.default_rng(0))
    inc = np.zeros((1, 30))
    tilde = neighbourhood(s, p).aligned
    for call in (lambda: neighbourhood(s, p, threads=bad),
                 lambda: update(s, tilde, inc, p, threads=bad),
                 lambda: step(s, inc, p, threads=bad),
                 lambda: noisy_step(s, p, np.random.default_rng(0), threads=bad),
                 lambda: VicsekModel(p, threads=bad)):
        with pytest.raises(ValueError, match=r"threads = .* is invalid"):
            call()
    m = VicsekModel(p, seed=0)
    before = _bits(m.state.positions, m.state.headings)
    with pytest.raises(ValueError, match="threads"):
        step(m.state, inc, p, threads=bad)
    assert _bits(m.state.positions, m.state.headings) == before
