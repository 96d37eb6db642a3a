"""Proof in code of the spread controllers `lem3_new` (open plane) and `lem4_new` (box).

Every case: 8 starts in S3_pi = {d_theta < pi} (4 extreme: an arc of 0.999 pi across the
+-pi seam, one centred on pi/4 (the edge of the D4 reduction), all headings equal, two
clusters 0.998 pi apart; all agents in one spot; a near-tied column; 4 random arcs) x the 6
uncertainty models, one batch: d_theta >= pi by the bound and at it, (u, delta) admissible.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
from agents.proofs import prove, start_states
from agents.spread import lem3_new_times, lem4_new_K_ok, square_frame, theo2_org_00_bound
from vicsek_env import UniformNoise, VicsekParams
from vicsek_env.core.dynamics import wrap_angle
from vicsek_env.core.metrics import covering_arc, covering_arc_center
from vicsek_env.core.params import InitialCondition, UniformRadius

PI = math.pi


def params(system, boundary, n, eta, r, v, L):
    return VicsekParams(n=n, system=system, boundary=boundary, L=L, v=v, radius=r,
                        noise=UniformNoise(eta), initial=InitialCondition(region=L))


def assert_proven(policy, p, seed, B=8):
    rng = np.random.default_rng(seed)
    starts = start_states("S3", p, rng, B)
    assert (covering_arc(starts.headings) < PI).all()
    report = prove(policy, p, starts, rng)
    assert report.ok, f"{policy!r} on {p}: {report.failures()}"
    return report


GEOM = [(0.5, 0.1, 2.0), (1.0, 0.3, 4.0), (0.0, 0.05, 1.0), (UniformRadius(0.0, 1.0), 0.2, 2.0)]


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("n", [3, 4, 7, 10])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5, 3.5])
def test_lem3_new_reaches_spread(system, n, eta):
    for k, geom in enumerate(GEOM):
        p = params(system, "open", n, eta, *geom)
        r = assert_proven(agents.make("lem3_new"), p, seed=10 * n + k)
        if eta < PI:
            assert r.T == lem3_new_times(eta, n, p.r_max, p.v, system)["T"]


def test_lem3_new_times_match_the_paper_for_system_I():
    eta, r, v = 0.5, 1.0, 0.1
    t1 = math.ceil(PI / eta) - 1
    t3 = t1 + math.floor(r / (v * (math.sin(eta / 4) - math.sin(eta / 8)))) + 1
    assert lem3_new_times(eta, 5, r, v, "I")["T"] == t3 + math.ceil(6 * PI / (5 * eta)) - 1


def test_lem3_new_n2_raises_without_fallback():
    p = params("I", "open", 2, 0.5, 0.5, 0.1, 2.0)
    with pytest.raises(ValueError, match="n = 2"):
        agents.make("lem3_new").check(p)
    with pytest.raises(ValueError, match="n2_gap"):
        agents.make("lem3_new", n2_gap=4.0).check(p)


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5])
@pytest.mark.parametrize("gap", [0.05, 0.5])
def test_lem3_new_n2_fallback_reaches_relaxed_target(system, eta, gap):
    for k, geom in enumerate(GEOM[:3]):
        p = params(system, "open", 2, eta, *geom)
        pol = agents.make("lem3_new", n2_gap=gap)
        r = assert_proven(pol, p, seed=k)
        d = covering_arc(r.run.headings[r.T])
        assert (d >= PI - gap - 1e-9).all() and (d <= PI + 1e-12).all()


PGEOM = [(0.5, 0.1, 4.0), (1.0, 0.3, 6.0), (0.0, 0.05, 1.0), (UniformRadius(0.0, 0.5), 0.2, 3.0)]


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("n", [4, 5, 8, 11])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5, 3.5])
def test_lem4_new_reaches_spread(system, n, eta):
    for k, (r, v, L) in enumerate(PGEOM):
        p = params(system, "periodic", n, eta, r, v, L)
        e = eta if eta < PI else 2.5
        p = p.replace(L=max(L, 1.15 * theo2_org_00_bound(e, p.r_max, v)))
        assert_proven(agents.make("lem4_new"), p, seed=10 * n + k)


@pytest.mark.parametrize("n", [2, 3])
def test_lem4_new_small_n_raises(n):
    with pytest.raises(ValueError, match="n >= 4"):
        agents.make("lem4_new").check(params("I", "periodic", n, 0.5, 0.5, 0.1, 4.0))


def test_lem4_new_small_box_raises():
    p = params("I", "periodic", 4, 0.5, 1.0, 0.1, 2.1)
    assert p.L < theo2_org_00_bound(0.5, 1.0, 0.1)
    with pytest.raises(ValueError, match="theo2_org_00"):
        agents.make("lem4_new").check(p)
    assert not lem4_new_K_ok(0.5, 4, 1.0, 0.1, 2.1, 64)


def test_square_frame_maps_b_into_first_octant_and_is_an_isometry():
    p = params("I", "periodic", 6, 0.5, 0.5, 0.1, 4.0)
    rng = np.random.default_rng(5)
    s = start_states("S3", p, rng, 16)
    f = square_frame(p, s)
    b = covering_arc_center(f.headings(s.headings))
    assert ((b >= -1e-9) & (b <= PI / 4 + 1e-9)).all()
    np.testing.assert_allclose(wrap_angle(f.headings_back(f.headings(s.headings)) - s.headings),
                               0, atol=1e-12)
    X = f.positions(s.positions)
    assert ((X >= 0) & (X < p.L)).all()

    def dist(P):
        d = np.abs(P[:, :, None, :] - P[:, None, :, :])
        d = np.minimum(d, p.L - d)
        return np.hypot(d[..., 0], d[..., 1])

    np.testing.assert_allclose(dist(X), dist(s.positions), atol=1e-9)
    # velocities map as headings do: g(X + v e(theta)) = g(X) + v e(g(theta))
    moved = f.positions(np.mod(s.positions + 0.1 * np.stack(
        (np.cos(s.headings), np.sin(s.headings)), -1), p.L))
    h2 = f.headings(s.headings)
    expect = np.mod(X + 0.1 * np.stack((np.cos(h2), np.sin(h2)), -1), p.L)
    diff = np.abs(moved - expect)
    np.testing.assert_allclose(np.minimum(diff, p.L - diff), 0, atol=1e-9)


def test_spread_alias_picks_by_boundary():
    po = params("II", "open", 5, 0.5, 0.5, 0.1, 2.0)
    pb = params("II", "periodic", 5, 0.5, 0.5, 0.1, 4.0)
    for p in (po, pb):
        assert_proven(agents.make("spread"), p, 1)
    assert agents.make("spread").bound(po) == agents.make("lem3_new").bound(po)
    assert agents.make("spread").bound(pb) == agents.make("lem4_new").bound(pb)


@pytest.mark.parametrize("name", ["lem3_new", "lem4_new"])
def test_start_outside_S3_raises(name):
    boundary = "open" if name == "lem3_new" else "periodic"
    p = params("I", boundary, 6, 0.5, 0.5, 0.1, 4.0)
    s = start_states("S3", p, np.random.default_rng(0), 4)
    h = s.headings.copy()
    h[0] = np.linspace(-PI, PI, 6, endpoint=False)  # d_theta = 5 pi / 3 >= pi
    with pytest.raises(ValueError, match="starting set"):
        agents.make(name).reset(p, type(s)(s.positions, h, s.radii, 0))




def test_lem4_new_rotation_phase_needs_one_step_more_than_the_paper():
    """From headings in [b - eta/2, b + eta/2] with b near pi/4, `lem1_1` towards 0 under the
    worst b (+delta while above) is still above eta/2 after the paper's ceil(pi/(2 eta)) - 1
    steps and inside S1_eta after ceil(pi/(2 eta)) (the count ``lem4_new_times`` uses)."""
    from agents.spread import Lem1Rule

    eta = 0.5
    p = params("I", "periodic", 5, eta, 0.5, 0.1, 4.0)
    s0 = start_states("S3", p, np.random.default_rng(0), 4)
    b = PI / 4 - 1e-9
    s = type(s0)(s0.positions, np.full((4, 5), b + eta / 2), s0.radii, 0)
    paper, ours = math.ceil(PI / (2 * eta)) - 1, math.ceil(PI / (2 * eta))
    from agents.rollout import rollout

    run = rollout(Lem1Rule(eta, ours), p, s, ours, "plus")
    assert (np.abs(run.headings[paper]).max(axis=-1) > eta / 2 + 1e-6).all()
    assert (np.abs(run.headings[ours]).max(axis=-1) <= eta / 2 + 1e-9).all()


def test_system_II_order_phase_needs_lem1_time_across_the_seam():
    """System II: all headings at -pi + 1e-3 (d_theta = 0, inside S3_pi) are still outside
    S1_eta after the paper's t1' = ceil(pi/eta) - 1 steps of `lem1_1`: the linear mean does
    not rotate, so `lem3_new` uses lem1's ceil((2 pi - eta)/eta) for System II."""
    from agents.order import lem1_bound
    from agents.rollout import rollout

    eta = 0.5
    p = params("II", "open", 4, eta, 0.5, 0.1, 2.0)
    s0 = start_states("S3", p, np.random.default_rng(0), 4)
    s = type(s0)(s0.positions, np.full((4, 4), -PI + 1e-3), s0.radii, 0)
    run = rollout(agents.make("lem1"), p, s, lem1_bound(eta, eta), "adversary")
    assert (np.abs(run.headings[math.ceil(PI / eta) - 1]).max(axis=-1) > eta / 2).all()
    assert (np.abs(run.headings[-1]).max(axis=-1) <= eta / 2 + 1e-9).all()
    assert lem3_new_times(eta, 4, 0.5, 0.1, "II")["t1"] == lem1_bound(eta, eta)


def test_lem3_new_bands_may_be_missed_at_t4_but_the_target_holds():
    """eta = 1: under b = -delta (A1) / +delta (A2) the groups are at +-2.125 at the paper's
    t4', outside the bands 3pi/4 +- eta/8 of `lem3_new_4`, yet d_theta >= pi there."""
    from agents.rollout import rollout

    eta = 1.0
    p = params("II", "open", 5, eta, 0.5, 0.1, 2.0)
    s = start_states("S3", p, np.random.default_rng(0), 4)
    pol = agents.make("lem3_new")
    T = pol.bound(p)
    run = rollout(pol, p, s, T, "adversary")
    h = run.headings[T]
    far = np.abs(np.abs(h) - 3 * PI / 4) > eta / 8 + 1e-9
    near0 = np.abs(h) <= eta / 8 + 1e-9
    assert (far & ~near0).any()  # some agent outside every band of `lem3_new_4`
    assert (covering_arc(h) >= PI - 1e-9).all()
