"""phi has one definition, bit for bit: ``order_parameter``, the env's infos, the engine and
``run_steps`` (either neighbour path) agree exactly, and no order of the agents changes it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import vicsek_env
from vicsek_env import VicsekParams, order_parameter, run_steps, step
from vicsek_env.core._trig import cos_sin
from vicsek_env.core.dynamics import initial_state
from vicsek_env.science.simulate import simulate

SETTINGS = settings(max_examples=80, deadline=None)

headings_st = st.integers(1, 300).flatmap(
    lambda n: arrays(np.float64, n, elements=st.floats(-math.pi, math.pi, exclude_max=True))
)


def exact_phi(h: np.ndarray) -> float:
    """phi from correctly rounded sums (math.fsum) of the same cosines and sines."""
    c, s = cos_sin(h)
    return math.hypot(math.fsum(c), math.fsum(s)) / h.shape[-1]


@SETTINGS
@given(headings_st, st.randoms(use_true_random=False))
def test_no_order_of_the_agents_changes_a_bit(h, rnd):
    perm = list(range(h.shape[0]))
    rnd.shuffle(perm)
    assert order_parameter(h[perm]) == order_parameter(h)
    assert order_parameter(h[::-1]) == order_parameter(h)


@SETTINGS
@given(headings_st)
def test_within_rounding_of_the_exact_sums(h):
    assert abs(float(order_parameter(h)) - exact_phi(h)) <= 4e-16


def _parts_in_python(xs, s):
    """The fixed-point parts in plain Python floats: the same IEEE operations, one by one."""
    r15 = 1.5 * 2.0**52
    hi = lo = 0.0
    for x in xs.tolist():
        a = x * s
        h = (a + r15) - r15
        hi += h
        lo += ((a - h) * s + r15) - r15
    return hi, lo


@pytest.mark.parametrize("n", [1, 3, 40, 1000, 4097, 50_000])
def test_the_simd_sums_are_the_serial_python_ones(n):
    """The loop runs in SIMD lanes (its two sums may be reassociated), the rounding of each
    value must not be: the parts equal a plain Python loop's, bit for bit."""
    from vicsek_env.core.metrics import _fixed_parts

    rng = np.random.default_rng(n)
    th = rng.uniform(-math.pi, math.pi, n)
    r = rng.uniform(0.0, 1.0, n)
    cs, ss = np.cos(th) * r, np.sin(th) * r
    s = 2.0 ** (52 - n.bit_length())
    assert _fixed_parts(cs, ss, s) == _parts_in_python(cs, s) + _parts_in_python(ss, s)
    assert _fixed_parts(cs[::-1].copy(), ss[::-1].copy(), s) == \
        _parts_in_python(cs, s) + _parts_in_python(ss, s)


def test_large_n_and_the_aligned_and_antipodal_cases():
    rng = np.random.default_rng(5)
    h = rng.uniform(-math.pi, math.pi, 10**6)
    assert abs(float(order_parameter(h)) - exact_phi(h)) <= 1e-16
    assert order_parameter(rng.permutation(h)) == order_parameter(h)
    # Every heading the same: phi is |(cos, sin)| to the last bit or so; exactly 1 at 0.
    for n in (1, 7, 1000):
        c, s = cos_sin(np.full(n, 0.3))
        one = math.sqrt(c[0] ** 2 + s[0] ** 2)
        assert abs(order_parameter(np.full(n, 0.3)) - one) <= 2.3e-16
    assert order_parameter(np.zeros(64)) == 1.0
    # Antipodal pairs: what is left is sin(-pi) of the rounded pi, about 6e-17; fixed point
    # keeps it to 2^-90 per agent.
    h = np.array([0.0, -math.pi] * 50)
    assert abs(order_parameter(h) - exact_phi(h)) <= 1e-25


def test_shapes_and_edges():
    h = np.random.default_rng(0).uniform(-math.pi, math.pi, (3, 4, 10))
    out = order_parameter(h)
    assert out.shape == (3, 4)
    assert np.array_equal(out[1], [order_parameter(r) for r in h[1]])
    assert isinstance(order_parameter(h[0, 0]), np.floating)
    assert np.isnan(order_parameter(np.zeros(0)))
    assert np.isnan(order_parameter(np.zeros((2, 0)))).all()
    assert np.isnan(order_parameter(np.array([0.0, np.nan])))
    assert order_parameter(h.astype(np.float32)).shape == (3, 4)
    with pytest.raises(ValueError, match="at least one axis"):
        order_parameter(np.float64(0.2))


@pytest.mark.parametrize("n", [40, 300])  # dense, and the cell list
def test_env_infos_are_order_parameter_of_the_state(n):
    env = vicsek_env.make("vicsek/order-v1", n=n, L=5.0 * (n / 40) ** 0.5)
    _, infos = env.reset(seed=3)
    assert infos["agent_0"]["phi"] == float(order_parameter(env.core.state.headings)[0])
    for k in range(60):
        acts = {a: env.action_space(a).sample() for a in env.agents}
        *_, infos = env.step(acts)
        phi = float(order_parameter(env.core.state.headings)[0])
        assert infos["agent_0"]["phi"] == phi, k
        if not env.agents:
            break


@pytest.mark.parametrize("n, system", [(40, "I"), (500, "I"), (500, "II")])
def test_run_steps_phi_is_order_parameter_of_each_state(n, system):
    p = VicsekParams(n=n, L=math.sqrt(n / 4), system=system)
    rng = np.random.default_rng(1)
    s = initial_state(p, rng, 2)
    inc = p.noise.sample(rng, (30, 2, n))
    _, phi, _ = run_steps(s, p, inc)  # at n = 500 the agents are kept in cell order
    for t in range(30):
        s = step(s, inc[t], p)[0]
        assert np.array_equal(phi[t], order_parameter(s.headings)), t


def test_simulate_series_is_order_parameter_of_its_states():
    p = VicsekParams(n=300, L=math.sqrt(300 / 4))
    res = simulate(p, 5, batch=2, seed=4)
    first = simulate(p, 0, batch=2, seed=4)
    assert np.array_equal(res.phi[:, 0], order_parameter(first.state.headings))
    assert np.array_equal(res.phi[:, -1], order_parameter(res.state.headings))
