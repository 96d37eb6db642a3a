"""Switching times, durations, survival and the geometric tail on series with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vicsek_env.science.switching import (
    count_excursions,
    cycle_durations,
    geometric_tail_fit,
    recurrence_gaps,
    recurrence_stats,
    recurrence_times,
    survival,
    switching_stats,
    switching_times,
)


def test_switching_times_of_a_constructed_series():
    # t:   0    1    2    3    4     5     6    7     8     9
    phi = [0.95, 0.5, 0.92, 0.3, 0.05, 0.04, 0.91, 0.1, 0.99, 0.95]
    # tau_0 = 0 (phi(0) >= 0.9 does not count: tau_1 > tau_0), tau_1 = 2 (>= 0.9),
    # tau_2 = 4 (<= 0.1), tau_3 = 6, tau_4 = 7, tau_5 = 8
    taus = switching_times(phi, 0.1)
    assert taus.tolist() == [2, 4, 6, 7, 8]
    assert cycle_durations(taus).tolist() == [4, 3]  # tau_2 - tau_0, tau_4 - tau_2


def test_switching_times_with_a_stride():
    phi = [0.5, 0.95, 0.05, 0.95]
    times = [0, 10, 20, 30]
    assert switching_times(phi, 0.1, times).tolist() == [10, 20, 30]


def test_bad_eps_and_times_raise():
    with pytest.raises(ValueError, match="eps"):
        switching_times([0.5], 1.0)
    with pytest.raises(ValueError, match="times"):
        switching_times([0.5, 0.6], 0.1, [0, 0])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=80), st.floats(0.01, 0.49))
def test_switching_times_are_the_alternating_first_hits(phi, eps):
    phi = np.array(phi)
    taus = switching_times(phi, eps)
    prev = 0
    for i, tau in enumerate(taus, start=1):
        hit = phi >= 1 - eps if i % 2 else phi <= eps
        assert tau > prev and hit[tau]
        assert not hit[prev + 1: tau].any()  # the first such time
        prev = tau
    nxt = phi >= 1 - eps if (len(taus) + 1) % 2 else phi <= eps
    assert not nxt[prev + 1:].any()  # no further stopping time was missed


def test_recurrences_of_spread():
    d = np.array([3.5, 1.0, 3.2, 3.2, 0.5, 0.2, math.pi, 1.0])
    taus = recurrence_times(d)  # t > 0 with d >= pi
    assert taus.tolist() == [2, 3, 6]
    assert recurrence_gaps(taus).tolist() == [2, 1, 3]
    stats, gaps = recurrence_stats(d)
    assert stats.n_times == 3 and gaps.tolist() == [2, 1, 3]
    assert stats.mean_duration == pytest.approx(2.0)


def test_survival_function():
    t, s = survival([3, 1, 2, 2])
    assert t.tolist() == [0, 1, 2, 3]
    assert s.tolist() == [1.0, 0.75, 0.25, 0.0]
    assert survival([])[0].size == 0


def test_geometric_fit_exact_mle():
    d = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 10])
    fit = geometric_tail_fit(d, tail_quantile=0.0)
    assert fit.t0 == 0 and fit.n_tail == 10
    assert fit.q == pytest.approx(1 - 1 / 5.5)
    assert fit.rate == pytest.approx(-math.log(1 - 1 / 5.5))
    few = geometric_tail_fit(d[:3], tail_quantile=0.0, min_count=5)
    assert math.isnan(few.rate) and few.n_tail == 3


def test_geometric_fit_recovers_the_rate():
    rng = np.random.default_rng(0)
    d = rng.geometric(0.01, size=20000)  # P(D > t) = 0.99^t
    fit = geometric_tail_fit(d, tail_quantile=0.5)
    assert fit.rate == pytest.approx(-math.log(0.99), rel=0.05)


def test_two_state_chain_has_the_slow_states_tail():
    # ordered (phi = 1) left w.p. 0.2 per step, disordered (phi = 0) left w.p. 0.01:
    # the cycle tau_{2k+2} - tau_{2k} is dominated by the slow exit, rate -log(0.99).
    rng = np.random.default_rng(1)
    T = 400_000
    phi = np.empty(T)
    state = 1
    u = rng.random(T)
    for t in range(T):
        phi[t] = state
        if u[t] < (0.2 if state else 0.01):
            state = 1 - state
    stats, dur = switching_stats(phi, 0.1, tail_quantile=0.5)
    assert stats.n_durations > 500
    assert stats.mean_duration == pytest.approx(1 / 0.2 + 1 / 0.01, rel=0.1)
    assert stats.tail.rate == pytest.approx(-math.log(0.99), rel=0.15)


def test_count_excursions():
    assert count_excursions(np.array([0.1, 0.6, 0.2, 0.2, 0.7, 0.1]), 0.5) == 3
    assert count_excursions(np.array([0.9, 0.9]), 0.5) == 0
    assert count_excursions(np.array([0.1, 0.1]), 0.5) == 1


def test_tail_qq_lies_on_the_diagonal_for_a_geometric_tail_and_off_it_for_a_mixture(tmp_path):
    from vicsek_env.science.switching import plot_tail_qq, tail_fit, tail_qq

    rng = np.random.default_rng(0)
    d = rng.geometric(0.02, 20_000).astype(float)
    fit = tail_fit(d)
    theo, emp = tail_qq(d, fit)
    assert theo.shape == emp.shape == (fit.n_tail,) and np.all(np.diff(theo) >= 0)
    mid = slice(fit.n_tail // 10, 9 * fit.n_tail // 10)
    assert np.median(np.abs(emp[mid] / theo[mid] - 1)) < 0.05
    # a fit forced at t0 = 0 on a mixture (most durations 1, a slow tail) is visibly off
    mix = np.concatenate([np.ones(9000), rng.geometric(0.001, 1000)]).astype(float)
    forced = tail_fit(mix, t0=0)
    theo, emp = tail_qq(mix, forced)
    assert np.max(emp / theo) > 3
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    assert plot_tail_qq(ax, d, fit, label="geometric") is not None
    fig.savefig(tmp_path / "qq.png")
    plt.close(fig)
    assert (tmp_path / "qq.png").stat().st_size > 1000
