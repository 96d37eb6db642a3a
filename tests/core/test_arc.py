"""d_theta without a sort (the bucketed largest gap) is bitwise the sorted computation."""

from __future__ import annotations

import numpy as np
import pytest

from vicsek_env.core import _kernels as K
from vicsek_env.core.metrics import covering_arc


def _cases():
    rng = np.random.default_rng(0)
    pi = np.pi
    yield rng.uniform(-pi, pi, (50, 40))
    yield rng.uniform(-pi, pi, (3, 10**4))
    yield rng.uniform(-0.01, 0.01, (20, 64))  # ordered flock
    yield np.concatenate([rng.uniform(-pi, -3.0, (20, 30)), rng.uniform(3.0, np.nextafter(pi, 0),
                                                                          (20, 30))], axis=1)
    yield np.round(rng.uniform(-pi, pi, (20, 100)), 1)  # many exact ties
    yield np.full((2, 17), 0.3)  # all equal
    yield rng.uniform(-pi, pi, (10, 1))
    yield rng.uniform(-pi, pi, (10, 2))
    yield np.linspace(-pi, pi, 101, endpoint=False)[None]  # equally spaced: every gap a tie
    yield -pi + 1e-13 * rng.integers(0, 5, (10, 50))  # a tiny range near -pi
    # From K.ARC_TWO_LEVEL_N headings on, the coarse bins first (a counting sort).
    big = K.ARC_TWO_LEVEL_N + 17
    yield rng.uniform(-pi, pi, (2, big))
    yield rng.normal(0.0, 1e-3, (2, big))  # a flock: most coarse bins empty
    yield np.round(rng.uniform(-pi, pi, (2, big)), 3)  # ties across and inside bins
    yield np.concatenate([rng.uniform(-pi, -3.1, (2, big // 2)),
                          rng.uniform(3.1, np.nextafter(pi, 0), (2, big // 2))], axis=1)
    yield np.concatenate([np.zeros((2, big)), np.full((2, 1), 2.0)], axis=1)  # one full bin
    yield np.concatenate([rng.uniform(0.0, 1e-9, (2, big)), np.full((2, 1), -1.0)], axis=1)
    yield np.linspace(-pi, pi, big, endpoint=False)[None]


@pytest.mark.parametrize("th", list(_cases()))
def test_bucketed_arc_is_the_sorted_arc_bitwise(th):
    th = np.ascontiguousarray(th, float)
    fast = K.arc_all(th, False)
    assert np.array_equal(fast, K.arc_all(th, True))
    assert np.array_equal(fast, covering_arc(th))


def _tiny_ranges():
    big = K.ARC_TWO_LEVEL_N + 17
    rng = np.random.default_rng(1)
    yield np.array([0.0, 5e-324, 0.0])  # a range too small to bucket (its scale overflows)
    yield np.array([0.0, 1e-307, 0.0, 1e-307])
    th = np.zeros(big)
    th[-1] = 1e-306
    yield th  # the same at the two-level size
    h = big // 2
    # A normal range whose coarse bin around 0 holds a range too small to bucket.
    yield np.concatenate([rng.uniform(1, 3, h - 1), [-3.0], np.zeros(big - h - 3),
                          np.full(3, 5e-324)])


@pytest.mark.parametrize("th", list(_tiny_ranges()))
def test_ranges_too_small_to_bucket_stay_in_bounds_and_exact(th):
    n = th.size
    guard = np.full(2 * n + 8, -7.0)
    fast = K._arc(th, guard[: 2 * n])
    assert (guard[2 * n:] == -7.0).all()  # nothing written past the scratch
    assert fast == K._arc_sorted(th, np.empty(n))


def _split_cases():
    rng = np.random.default_rng(2)
    pi = np.pi
    mid = K.ARC_SPLIT_MIN_N + 5  # one level in _arc, two in _arc_split: the same bits
    yield rng.uniform(-pi, pi, (2, mid))
    yield np.round(rng.uniform(-pi, pi, (2, mid)), 2)  # ties across pieces and bins
    yield np.concatenate([np.full((1, mid), -0.0), np.zeros((1, 3)), [[1.0]]], axis=1)
    yield rng.normal(0.0, 1e-4, (1, mid))
    yield np.full((1, mid), 1.5)  # all equal
    yield np.concatenate([np.zeros((1, mid)), [[1e-306]]], axis=1)  # too small to bucket
    yield rng.uniform(-pi, pi, (1, 500))  # below ARC_SPLIT_MIN_N: _arc itself
    yield from (c for c in _cases() if c.shape[-1] >= K.ARC_SPLIT_MIN_N)


@pytest.mark.parametrize("th", list(_split_cases()))
@pytest.mark.parametrize("pieces", [2, 3, 64, 1500])
def test_arc_in_pieces_is_the_serial_arc_bitwise(th, pieces):
    import numba

    th = np.ascontiguousarray(th, float)
    ref = K.arc_all(th, False)
    assert np.array_equal(ref, K.arc_all(th, True))
    old = numba.get_num_threads()
    try:
        for k in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(k)
            assert np.array_equal(K.arc_split_all(th, pieces), ref)
    finally:
        numba.set_num_threads(old)
