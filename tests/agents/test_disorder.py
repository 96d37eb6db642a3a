"""Proof in code of the disorder controllers `lem3` (open plane) and `lem4` (periodic box).

Every case: 8 starts in S1_eta (4 extreme: headings alternating on the edges +-eta/2, all on
the lower edge, all on the upper edge, evenly spread; all agents in one spot; a near-tied
column; 4 random) x the 6 uncertainty models (zero, uniform, +delta, -delta, random +-delta,
adversary), one batch: S2_eps must be reached by the bound and hold at it, every (u, delta)
admissible with delta < eta.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agents
from agents.disorder import (
    Lem4Direct,
    c_n,
    lem3_times,
    lem4_K_ok,
    lem4_min_K,
    lem4_times,
    theo2_00_bound,
)
from agents.proofs import prove, start_states
from agents.sequence import Sequence
from vicsek_env import UniformNoise, VicsekParams
from vicsek_env.core.params import InitialCondition, UniformRadius

PI = math.pi


def params(system, boundary, n, eta, r, v, L):
    return VicsekParams(n=n, system=system, boundary=boundary, L=L, v=v, radius=r,
                        noise=UniformNoise(eta), initial=InitialCondition(region=L))


def assert_proven(policy, p, seed, kind="S1", B=8):
    rng = np.random.default_rng(seed)
    report = prove(policy, p, start_states(kind, p, rng, B), rng)
    assert report.ok, f"{policy!r} on {p}: {report.failures()}"
    return report


OPEN_GEOM = [(0.5, 0.1, 2.0), (1.0, 0.3, 4.0), (0.0, 0.05, 1.0), (UniformRadius(0.0, 1.0), 0.2, 2.0)]


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("n", [2, 3, 4, 7, 10])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5])
def test_lem3_reaches_S2(system, n, eta):
    for k, (eps, geom) in enumerate(itertools.product([0.05, 0.5], OPEN_GEOM)):
        p = params(system, "open", n, eta, *geom)
        pol = agents.make("lem3", eps=eps)
        r = assert_proven(pol, p, seed=100 * n + k)
        if system == "II" or eta < PI / 2:  # the direct construction: T is the paper's t2 / t4
            assert r.T == lem3_times(eta, n, p.r_max, p.v, eps)["T"]


def test_lem3_times_match_the_paper():
    eta, r, v, eps = 0.5, 1.0, 0.1, 0.1
    beta = min(eta / 2, 2 * math.asin(eps / 2))
    t1 = math.floor(r / (2 * v * math.sin(eta / 4))) + 1
    assert lem3_times(eta, 4, r, v, eps)["T"] == max(t1 + math.ceil((PI - 2 * beta) / eta - 0.5),
                                                     t1 + 1)
    t3 = math.floor(r / (v * (math.sin(eta / 4) - math.sin(eta / 8)))) + 1
    assert lem3_times(eta, 5, r, v, eps)["T"] == max(
        t3 + math.ceil((2 * c_n(5) - 2 * beta) / eta - 0.5), t3 + 1)
    assert abs(4 * math.cos(c_n(5)) + 1) < 1e-12  # the odd-n cancellation


def test_lem3_large_eta_system_I_orders_first():
    p = params("I", "open", 6, 2.0, 0.5, 0.1, 2.0)
    pol = agents.make("lem3")
    pol.reset(p, start_states("S1", p, np.random.default_rng(0), 4))
    assert isinstance(pol.inner, Sequence) and pol.inner.lemma == "lem1_2 then lem3"


PERIODIC_GEOM = [(0.5, 0.1, 4.0), (1.0, 0.3, 6.0), (0.0, 0.05, 1.0),
                 (UniformRadius(0.0, 0.5), 0.2, 3.0)]


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("n", [2, 3, 4, 7, 10])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5])
def test_lem4_reaches_S2(system, n, eta):
    for k, (eps, (r, v, L)) in enumerate(itertools.product([0.05, 0.5], PERIODIC_GEOM)):
        p = params(system, "periodic", n, eta, r, v, L)
        # The box must satisfy `theo2_00` for the eta the construction runs with (eta' = pi/3
        # after System I's order prelude): grow L to 1.15 times the bound where needed.
        e = eta if eta < PI / 2 or system == "II" else PI / 3
        p = p.replace(L=max(L, 1.15 * theo2_00_bound(e, n, p.r_max, v, eps)))
        assert_proven(agents.make("lem4", eps=eps), p, seed=100 * n + k)


def test_lem4_case_II_is_used_for_odd_n_and_small_eps():
    p = params("II", "periodic", 5, 0.5, 0.5, 0.1, 4.0)
    assert lem4_times(0.5, 5, 0.5, 0.1, 4.0, 0.1, 8)["case"] == 2  # eps = 0.1 <= 1/5
    assert lem4_times(0.5, 5, 0.5, 0.1, 4.0, 0.3, 8)["case"] == 1
    assert lem4_times(0.5, 6, 0.5, 0.1, 4.0, 0.1, 8)["case"] == 1
    assert_proven(agents.make("lem4", eps=0.1), p, 1)


def test_lem4_K_search_and_explicit_K():
    eta, n, r, v, L, eps = 0.5, 4, 0.5, 0.1, 4.0, 0.1
    K = lem4_min_K(eta, n, r, v, L, eps)
    assert K is not None and K >= 4 and lem4_K_ok(eta, n, r, v, L, eps, K)[0]
    assert K == 4 or not lem4_K_ok(eta, n, r, v, L, eps, K - 1)[0]
    p = params("II", "periodic", n, eta, r, v, L)
    assert_proven(agents.make("lem4", eps=eps, K=K + 3), p, 2)
    with pytest.raises(ValueError, match="K = 3"):
        Lem4Direct(eps, K=3).check(p)


def test_lem4_small_box_raises_naming_theo2_00():
    p = params("II", "periodic", 4, 0.5, 1.0, 0.1, 2.05)  # 2 r_max = 2 < L < theo2_00 bound
    assert p.L < theo2_00_bound(0.5, 4, 1.0, 0.1, 0.1)
    with pytest.raises(ValueError, match="theo2_00"):
        agents.make("lem4").check(p)


def test_theo2_00_bound_formula():
    eta, r, v = 0.5, 1.0, 0.1
    m = math.floor(PI / (2 * eta) - 0.5)
    even = 2 * r + 2 * v * sum(math.sin(eta / 2 + k * eta) for k in range(m + 1))
    assert theo2_00_bound(eta, 4, r, v, 0.1) == pytest.approx(even)
    assert theo2_00_bound(eta, 5, r, v, 0.3) == pytest.approx(even)  # eps > 1/n
    m2 = math.floor(PI / (2 * eta) + math.asin(1 / 4) / eta - 0.5)
    odd = 3 * r + 2 * v * sum(math.sin(eta / 2 + k * eta) for k in range(m2 + 1))
    assert theo2_00_bound(eta, 5, r, v, 0.1) == pytest.approx(odd)


@pytest.mark.parametrize("name,boundary", [("lem3", "periodic"), ("lem4", "open")])
def test_wrong_boundary_raises(name, boundary):
    with pytest.raises(ValueError, match="boundary"):
        agents.make(name).check(params("II", boundary, 4, 0.5, 0.5, 0.1, 4.0))


@pytest.mark.parametrize("eps", [0.0, 1.0, -0.2])
def test_bad_eps_raises(eps):
    with pytest.raises(ValueError, match="eps"):
        agents.make("lem3", eps=eps).check(params("II", "open", 4, 0.5, 0.5, 0.1, 4.0))


def test_start_outside_S1_raises_unless_composed():
    p = params("II", "open", 4, 0.5, 0.5, 0.1, 2.0)
    s = start_states("any", p, np.random.default_rng(0), 4)
    with pytest.raises(ValueError, match="starting set"):
        agents.make("lem3").reset(p, s)
    pol = agents.make("order+lem3", eps=0.1)
    rng = np.random.default_rng(1)
    r = prove(pol, p, s, rng)
    assert r.ok, r.failures()


@settings(max_examples=15, deadline=None)
@given(n=st.integers(2, 12), system=st.sampled_from(["I", "II"]), eta=st.floats(0.05, 3.0),
       eps=st.floats(0.01, 0.99), r=st.floats(0.0, 2.0), v=st.floats(0.02, 0.5),
       seed=st.integers(0, 2**16))
def test_lem3_property(n, system, eta, eps, r, v, seed):
    p = params(system, "open", n, eta, r, v, 2.0)
    assert_proven(agents.make("lem3", eps=eps), p, seed)


@pytest.mark.parametrize("name,boundary", [("lem3", "open"), ("lem4", "periodic")])
def test_leader_follower_weights(name, boundary):
    """Any weights with f_ii > 0 and f_ij = 0 outside r_i: the proofs only use that thetã_i
    lies among the headings it averages."""
    from vicsek_env.core.params import LeaderFollowerWeights

    for system in ("I", "II"):
        p = params(system, boundary, 6, 0.5, 0.5, 0.1, 4.0).replace(
            weights=LeaderFollowerWeights.single_leader(6, leader=2, gain=25.0))
        assert_proven(agents.make(name, eps=0.1), p, 4)
