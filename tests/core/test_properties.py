"""The paper's statements about the measures and the dynamics, as properties (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import stats

from vicsek_env import (
    GaussianNoise,
    InitialCondition,
    UniformNoise,
    VicsekModel,
    VicsekParams,
    VicsekState,
    ZeroNoise,
    covering_arc,
    order_parameter,
    step,
)
from vicsek_env.core.dynamics import aligned_headings, wrap_angle
from vicsek_env.core.metrics import covering_arc_center, lem2_threshold

SETTINGS = settings(max_examples=60, deadline=None)

headings_st = st.integers(2, 40).flatmap(
    lambda n: arrays(np.float64, n, elements=st.floats(-math.pi, math.pi, exclude_max=True))
)


def brute_arc(h):
    """Shortest covering arc by trying every heading as the arc's start."""
    best = 2 * math.pi
    for c in h:
        best = min(best, max((x - c) % (2 * math.pi) for x in h))
    return best


@SETTINGS
@given(headings_st)
def test_phi_in_unit_interval_and_d_theta_in_range(h):
    phi = float(order_parameter(h))
    d = float(covering_arc(h))
    assert -1e-15 <= phi <= 1 + 1e-15
    assert 0.0 <= d < 2 * math.pi
    assert abs(d - brute_arc(h)) < 1e-9


@SETTINGS
@given(headings_st)
def test_covering_arc_center_covers(h):
    c = float(covering_arc_center(h))
    d = float(covering_arc(h))
    assert -math.pi <= c < math.pi
    assert np.all(np.abs(wrap_angle(h - c)) <= d / 2 + 1e-9)


@SETTINGS
@given(
    st.floats(0.001, 0.999),
    st.floats(-math.pi, math.pi, exclude_max=True),
    st.integers(2, 50),
    st.integers(0, 2**32 - 1),
)
def test_lem2_small_arc_implies_order(eps, centre, n, seed):
    """`lem2`: d_theta <= arccos((1 - eps)^2) implies phi >= 1 - eps."""
    rng = np.random.default_rng(seed)
    width = lem2_threshold(eps)
    h = wrap_angle(centre + rng.uniform(0, width, size=n))
    assert covering_arc(h) <= width + 1e-12
    assert order_parameter(h) >= 1 - eps - 1e-12


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.floats(-math.pi, math.pi), st.integers(2, 30))
def test_system_I_commutes_with_rotation_on_open_plane(seed, a, n):
    """Rotating every heading by a rotates every thetã by a (neighbour sets depend only on
    positions); rotating the whole configuration rotates the whole next state."""
    rng = np.random.default_rng(seed)
    params = VicsekParams(n=n, system="I", boundary="open", L=3.0, v=0.1, radius=1.0)
    pos = rng.uniform(0, 3, size=(1, n, 2))
    th = rng.uniform(-math.pi, math.pi, size=(1, n))
    radii = np.ones((1, n))
    base = aligned_headings(th, pos, radii, system="I", box=None)
    rot = aligned_headings(wrap_angle(th + a), pos, radii, system="I", box=None)
    assert np.abs(wrap_angle(rot - base - a)).max() < 1e-9

    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    inc = rng.uniform(-0.3, 0.3, size=(1, n))
    s1, _ = step(VicsekState(pos, th, radii), inc, params)
    s2, _ = step(VicsekState(pos @ R.T, wrap_angle(th + a), radii), inc, params)
    assert np.abs(wrap_angle(s2.headings - s1.headings - a)).max() < 1e-9
    assert np.abs(s2.positions - s1.positions @ R.T).max() < 1e-9


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(2, 60), st.sampled_from(["periodic", "open"]))
def test_all_in_range_no_noise_system_I_orders_in_one_step(seed, n, boundary):
    rng = np.random.default_rng(seed)
    params = VicsekParams(n=n, system="I", boundary=boundary, L=2.0, radius=10.0,
                          noise=ZeroNoise())
    model = VicsekModel(params, seed=int(rng.integers(2**31)))
    model.step()
    assert order_parameter(model.state.headings)[0] > 1 - 1e-12


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(2, 30), st.floats(0.05, 3.0))
def test_system_II_headings_stay_in_range_across_the_wrap(seed, n, eta):
    """Headings piled against +-pi: the linear mean and the noise push them across the seam."""
    rng = np.random.default_rng(seed)
    params = VicsekParams(n=n, system="II", L=2.0, radius=1.0, noise=UniformNoise(eta))
    th = np.where(rng.random((2, n)) < 0.5, -math.pi, np.nextafter(math.pi, 0))
    th = th + rng.uniform(-1e-3, 1e-3, size=th.shape) * (th < 0)
    state = VicsekState(rng.uniform(0, 2, (2, n, 2)), wrap_angle(th), np.ones((2, n)))
    for _ in range(20):
        state, tilde = step(state, params.noise.sample(rng, (2, n)), params)
        assert np.all(state.headings >= -math.pi) and np.all(state.headings < math.pi)
        assert np.all(tilde >= -math.pi) and np.all(tilde < math.pi)


def _residuals(noise, steps=60, B=8, n=40, seed=3):
    params = VicsekParams(n=n, system="I", L=4.0, noise=noise)
    model = VicsekModel(params, batch=B, seed=seed)
    out = []
    for _ in range(steps):
        before = model.state
        xi = params.noise.sample(model.rng, before.headings.shape)
        after, tilde = step(before, xi, params)
        model.state = after
        out.append(wrap_angle(after.headings - tilde).ravel())
    return np.concatenate(out)


def test_uniform_noise_residual_distribution():
    eta = 0.6
    r = _residuals(UniformNoise(eta))
    assert r.min() >= -eta - 1e-12 and r.max() <= eta + 1e-12
    se = eta / math.sqrt(3 * r.size)
    assert abs(r.mean()) < 5 * se
    assert abs(r.var() - eta**2 / 3) < 0.02 * eta**2 / 3
    assert stats.kstest(r, stats.uniform(-eta, 2 * eta).cdf).pvalue > 1e-4


def test_gaussian_noise_residual_distribution_std_and_variance():
    for noise, sigma in ((GaussianNoise(std=0.3), 0.3), (GaussianNoise(variance=0.06),
                                                          math.sqrt(0.06))):
        r = _residuals(noise)
        assert abs(r.mean()) < 5 * sigma / math.sqrt(r.size)
        assert abs(r.std() - sigma) < 0.02 * sigma
        assert stats.kstest(r, stats.norm(0, sigma).cdf).pvalue > 1e-4


def test_same_seed_same_trajectory_over_many_steps():
    params = VicsekParams(n=120, system="I", L=5.0, radius=(0.5,) * 60 + (1.2,) * 60)
    a = VicsekModel(params, batch=3, seed=42)
    b = VicsekModel(params, batch=3, seed=42)
    c = VicsekModel(params, batch=3, seed=43)
    for _ in range(300):
        a.step()
        b.step()
        c.step()
    np.testing.assert_array_equal(a.state.headings, b.state.headings)
    np.testing.assert_array_equal(a.state.positions, b.state.positions)
    assert not np.array_equal(a.state.headings, c.state.headings)


def test_given_initial_condition_and_uniform_start():
    ini = InitialCondition(kind="given", positions=((0.1, 0.2), (1.0, 1.5), (2.0, 0.5)),
                           headings=(0.0, 1.0, -3.0))
    params = VicsekParams(n=3, L=3.0, initial=ini)
    m = VicsekModel(params, batch=2, seed=0)
    np.testing.assert_array_equal(m.state.headings[1], [0.0, 1.0, -3.0])
    m2 = VicsekModel(VicsekParams(n=500, L=3.0), seed=1)
    assert np.all(m2.state.positions >= 0) and np.all(m2.state.positions < 3.0)
    assert abs(m2.state.headings.mean()) < 0.3
