"""Turn, vortex, bifurcation and merging detectors on trajectories with known events."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vicsek_env.science.events import (
    bifurcations,
    bifurcations_and_mergings,
    detect_events,
    group_labels,
    mergings,
    turns,
    two_groups,
    vortices,
)


def wrap(x):
    return (np.asarray(x) + math.pi) % (2 * math.pi) - math.pi


def rotating_flock(T=400, n=6, rate=0.02, spread=0.05, start=0.0, seed=0):
    rng = np.random.default_rng(seed)
    base = start + rate * np.arange(T)
    return wrap(base[:, None] + spread * rng.uniform(-1, 1, (T, n)))


def test_steady_rotation_gives_turns_of_the_angle():
    h = rotating_flock(T=400, rate=0.02)  # 7.98 rad in total, crossing +-pi
    ev = turns(h, angle=math.pi / 2, sync_bound=0.5)
    assert len(ev) == 5  # floor(7.98 / (pi / 2)) non-overlapping turns
    assert all(e.value >= math.pi / 2 for e in ev)
    assert all(b.t0 >= a.t1 for a, b in zip(ev, ev[1:]))
    assert all(70 <= e.duration <= 90 for e in ev)  # pi/2 / 0.02 = 78.5 steps, +- the noise


def test_vortex_is_the_chained_full_rotations():
    h = rotating_flock(T=1000, rate=-0.02)  # -19.98 rad: three full turns clockwise
    v = vortices(h, sync_bound=0.5)
    assert len(v) == 1
    assert v[0].value == pytest.approx(-6 * math.pi, abs=0.2)
    assert v[0].duration == pytest.approx(6 * math.pi / 0.02, abs=20)


def test_back_and_forth_is_turns_but_no_vortex():
    T = 600
    base = 2.0 * np.sin(np.arange(T) * 2 * math.pi / 300)  # swings of +-2 rad
    h = wrap(base[:, None] + np.zeros((T, 4)))
    assert len(turns(h, angle=math.pi / 2)) >= 3
    assert vortices(h) == []


def test_desynchronisation_breaks_a_turn():
    h = rotating_flock(T=200, rate=0.01)  # 2 rad in total
    assert len(turns(h, angle=1.5, sync_bound=0.5)) == 1
    h[100, 0] = wrap(h[100, 0] + 2.0)  # one agent off at t = 100: not synchronised then
    assert turns(h, angle=1.5, sync_bound=0.5) == []  # neither half turns by 1.5


def test_window_limits_the_time_of_a_turn():
    h = rotating_flock(T=400, rate=0.005)  # pi/2 takes ~314 steps
    assert len(turns(h, angle=math.pi / 2, sync_bound=0.5)) == 1
    assert turns(h, angle=math.pi / 2, sync_bound=0.5, window=200) == []
    times = np.arange(400) * 10  # the same samples at a stride of 10 steps
    assert turns(h, angle=math.pi / 2, sync_bound=0.5, window=2000, times=times) == []
    ev = turns(h, angle=math.pi / 2, sync_bound=0.5, window=4000, times=times)
    assert len(ev) == 1 and ev[0].t0 % 10 == 0


def test_static_noisy_flock_has_no_events():
    rng = np.random.default_rng(2)
    h = wrap(1.0 + 0.1 * rng.uniform(-1, 1, (500, 8)))
    assert all(v == [] for v in detect_events(h).values())


def split_and_merge(sep=1.2):
    h = np.zeros((30, 6))
    h[10:20, :3] = sep
    h[10:20, 3:] = -sep
    return h


def test_two_groups_split_at_the_largest_gaps():
    g = two_groups(np.array([[0.1, 0.2, 2.0, 2.1, 2.3, 0.0]]))
    assert g["member"][0].tolist() in ([False, False, True, True, True, False],
                                       [True, True, False, False, False, True])
    assert sorted([g["size_a"][0], g["size_b"][0]]) == [3, 3]
    assert sorted([g["arc_a"][0], g["arc_b"][0]]) == pytest.approx([0.2, 0.3])


def test_bifurcation_then_merging():
    ev = bifurcations_and_mergings(split_and_merge())
    assert [(e.kind, e.t0, e.t1) for e in ev] == [("bifurcation", 9, 10), ("merging", 19, 20)]
    assert ev[0].value == pytest.approx(2.4)
    assert len(bifurcations(split_and_merge())) == 1 and len(mergings(split_and_merge())) == 1
    # groups closer than the separation threshold, or a window too short: nothing
    assert bifurcations_and_mergings(split_and_merge(0.5), separation=1.5) == []
    spread = np.tile(np.arange(6.0) - 3.0, (5, 1))  # headings all round: neither label
    h = split_and_merge()
    h2 = np.concatenate([h[:10], spread, h[10:]])  # 5 unlabelled samples, then the split
    assert bifurcations(h2, window=3) == []
    ev = bifurcations(h2, window=10)
    assert [(e.t0, e.t1) for e in ev] == [(9, 15)]


def test_min_group_and_spatial_separation():
    h = np.zeros((3, 6))
    h[1, :1] = 2.0  # one agent leaves: a group of 1
    assert len(bifurcations(h, min_group=1)) == 1
    assert bifurcations(h, min_group=2) == []
    h = split_and_merge()
    together = np.full((30, 6, 2), 1.0)  # everybody at one point: the groups still talk
    assert bifurcations(h, positions=together, radii=0.5, box=5.0) == []
    apart = together.copy()
    apart[:, 3:, 0] = 3.5  # 2.5 apart, radius 0.5: no edge between the groups
    assert len(bifurcations(h, positions=apart, radii=0.5, box=5.0)) == 1


def test_labels_and_bad_input():
    labels, sep = group_labels(split_and_merge())
    assert labels[:10].tolist() == [1] * 10 and labels[10:20].tolist() == [2] * 10
    with pytest.raises(ValueError, match="headings"):
        turns(np.zeros(5))
    with pytest.raises(ValueError, match="angle"):
        turns(np.zeros((5, 3)), angle=-1.0)
    with pytest.raises(ValueError, match="window"):
        turns(np.zeros((5, 3)), window=0)
    with pytest.raises(ValueError, match="min_group"):
        group_labels(np.zeros((5, 3)), min_group=0)
