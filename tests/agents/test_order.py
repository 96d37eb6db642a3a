"""Proof in code of the order controllers `lem1` (System II) and `lem1_2` (System I).

Every case: 8 starts (4 extreme: all headings at -pi, half at the +-pi seam, evenly spread,
alternating +-(pi - 1e-9); all agents in one spot; a near-tied column; 4 random) x the 6
uncertainty models (zero, uniform, +delta, -delta, random +-delta, adversary), one batch.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agents
from agents.order import lem1_2_bound, lem1_bound
from agents.proofs import prove, start_states
from vicsek_env import UniformNoise, VicsekParams
from vicsek_env.core.params import InitialCondition, UniformRadius

PI = math.pi
GEOMETRY = [  # (boundary, L, v, radius)
    ("periodic", 5.0, 0.03, 1.0),
    ("open", 2.0, 0.3, 0.5),
    ("periodic", 1.0, 0.1, UniformRadius(0.0, 2.0)),
]


def params(system, n, eta, geom):
    boundary, L, v, r = geom
    return VicsekParams(n=n, system=system, boundary=boundary, L=L, v=v, radius=r,
                        noise=UniformNoise(eta), initial=InitialCondition(region=L))


def assert_proven(policy, p, seed, kind="any", B=8):
    rng = np.random.default_rng(seed)
    report = prove(policy, p, start_states(kind, p, rng, B), rng)
    assert report.ok, f"{policy!r} on {p}: {report.failures()}"
    return report


@pytest.mark.parametrize("geom", GEOMETRY)
@pytest.mark.parametrize("n", [2, 5, 8])
@pytest.mark.parametrize("eta", [0.1, 0.6, 2.0, 3.5])
def test_lem1_reaches_S1_from_any_state(geom, n, eta):
    p = params("II", n, eta, geom)
    for alpha in (None, 0.05, 10.0):
        pol = agents.make("lem1", alpha=alpha)
        r = assert_proven(pol, p, seed=n)
        a = eta if alpha is None else alpha
        assert r.T == lem1_bound(eta, a)


def test_lem1_bound_formula():
    assert lem1_bound(0.5, 0.5) == math.ceil((2 * PI - 0.5) / 0.5)
    assert lem1_bound(0.5, 0.1) == math.ceil((2 * PI - 0.1) / 0.5)
    assert lem1_bound(0.5, 3.0) == lem1_bound(0.5, 0.5)  # alpha > eta: WLOG alpha = eta
    assert lem1_bound(0.5, 7.0) == 0  # S1_alpha is every state


def test_lem1_is_local():
    """agent i's action is a function of thetã_i alone."""
    p = params("II", 6, 0.5, GEOMETRY[0])
    pol = agents.make("lem1")
    rng = np.random.default_rng(0)
    s = start_states("any", p, rng, 4)
    pol.reset(p, s)
    tilde = rng.uniform(-PI, PI, (4, 6))
    u, d = pol.act(s, tilde, 0)
    u2, d2 = pol.act(s, tilde[:, ::-1].copy(), 0)
    np.testing.assert_array_equal(u[:, ::-1], u2)
    np.testing.assert_array_equal(d[:, ::-1], d2)
    assert pol.local


@pytest.mark.parametrize("geom", GEOMETRY)
@pytest.mark.parametrize("n", [2, 3, 6, 9])
@pytest.mark.parametrize("eta_excess", [0.05, 0.8, 2.0])
def test_lem1_2_reaches_S1_from_any_state(geom, n, eta_excess):
    eta = PI / 2 - PI / n + eta_excess  # just above the precondition, and well above
    p = params("I", n, eta, geom)
    for alpha in (None, 0.05):
        pol = agents.make("lem1_2", alpha=alpha)
        r = assert_proven(pol, p, seed=n + 1)
        assert r.T == lem1_2_bound(eta, n, eta if alpha is None else alpha)


@settings(max_examples=15, deadline=None)
@given(n=st.integers(2, 12), excess=st.floats(0.01, 2.5), alpha=st.floats(0.01, 3.0),
       seed=st.integers(0, 2**16))
def test_lem1_2_property(n, excess, alpha, seed):
    eta = PI / 2 - PI / n + excess
    p = params("I", n, eta, GEOMETRY[0])
    assert_proven(agents.make("lem1_2", alpha=alpha), p, seed)


def test_order_picks_by_system():
    pI = params("I", 4, 1.5, GEOMETRY[0])
    pII = params("II", 4, 0.5, GEOMETRY[0])
    assert agents.make("order").bound(pI) == lem1_2_bound(1.5, 4, 1.5)
    assert agents.make("order").bound(pII) == lem1_bound(0.5, 0.5)
    assert_proven(agents.make("order", alpha=0.2), pI, 3)
    assert_proven(agents.make("order", alpha=0.2), pII, 3)


def test_order_preconditions_raise():
    with pytest.raises(ValueError, match="System II"):
        agents.make("lem1").check(params("I", 4, 0.5, GEOMETRY[0]))
    with pytest.raises(ValueError, match="System I"):
        agents.make("lem1_2").check(params("II", 4, 2.0, GEOMETRY[0]))
    with pytest.raises(ValueError, match=r"pi/2 - pi/n"):
        agents.make("lem1_2").check(params("I", 8, 0.5, GEOMETRY[0]))
    with pytest.raises(ValueError, match="alpha"):
        agents.make("lem1", alpha=-1.0).check(params("II", 4, 0.5, GEOMETRY[0]))
    with pytest.raises(ValueError, match="eta"):
        agents.make("lem1", eta=0.9).check(params("II", 4, 0.5, GEOMETRY[0]))


def test_smaller_eta_is_admissible_and_proven():
    """A controller run with eta' < eta stays admissible for eta (the prelude trick)."""
    p = params("II", 5, 1.0, GEOMETRY[0])
    r = assert_proven(agents.make("lem1", eta=0.3), p, 7)
    assert r.T == lem1_bound(0.3, 0.3)
