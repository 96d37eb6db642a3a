"""One step of Systems I and II against an independent brute-force reference (plain loops).

The reference below is written from the paper's equations (`m1`, `m1_new`, `model1`), not
from the package: the minimal image is the smallest of the nine translated distances, the
weights are evaluated pair by pair, the wrap is Python's modulo.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from vicsek_env import (
    CustomWeights,
    LeaderFollowerWeights,
    UniformNoise,
    VicsekParams,
    VicsekState,
    step,
)
from vicsek_env.core.dynamics import run_steps

TOL = 1e-12


def ref_distance(p, q, L):
    if L is None:
        return math.hypot(q[0] - p[0], q[1] - p[1])
    return min(
        math.hypot(q[0] + kx * L - p[0], q[1] + ky * L - p[1])
        for kx in (-1, 0, 1)
        for ky in (-1, 0, 1)
    )


def ref_weight(weights, i, j, inside):
    if not inside:
        return 0.0
    if isinstance(weights, LeaderFollowerWeights):
        leader = weights.leader_of[i]
        if leader >= 0:
            if j == leader:
                return weights.gain
            if j == i:
                return 1.0
            return 0.0 if weights.exclusive else 1.0
    return 1.0


def ref_step(pos, th, radii, inc, system, L, v, weights=None):
    """pos (B, n, 2), th (B, n), radii (B, n), inc (B, n) -> (new pos, new th, tilde)."""
    B, n = th.shape
    new_th = np.empty((B, n))
    new_pos = np.empty((B, n, 2))
    tilde = np.empty((B, n))
    for b in range(B):
        for i in range(n):
            S = C = num = den = 0.0
            for j in range(n):
                inside = ref_distance(pos[b, i], pos[b, j], L) <= radii[b, i]
                f = ref_weight(weights, i, j, inside)
                S += f * math.sin(th[b, j])
                C += f * math.cos(th[b, j])
                num += f * th[b, j]
                den += f
            t = math.atan2(S, C) if system == "I" else num / den
            tilde[b, i] = t
            new = (t + inc[b, i] + math.pi) % (2 * math.pi) - math.pi
            new_th[b, i] = new
            x = pos[b, i, 0] + v * math.cos(new)
            y = pos[b, i, 1] + v * math.sin(new)
            if L is not None:
                x, y = x % L, y % L
            new_pos[b, i] = (x, y)
    return new_pos, new_th, tilde


def angle_diff(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


def pos_diff(a, b, L):
    d = np.abs(np.asarray(a) - np.asarray(b))
    return d if L is None else np.minimum(d, L - d)


def make_state(rng, B, n, L, radii):
    pos = rng.uniform(0, L, size=(B, n, 2))
    th = rng.uniform(-np.pi, np.pi, size=(B, n))
    r = np.broadcast_to(np.asarray(radii, float), (B, n)).copy()
    return VicsekState(pos, th, r)


CASES = [
    # (system, boundary, n, L, radius spec, weights, method)
    ("I", "periodic", 30, 4.0, 1.0, None, "dense"),
    ("II", "periodic", 30, 4.0, 1.0, None, "dense"),
    ("I", "periodic", 90, 6.5, "hetero", None, "cells"),
    ("II", "periodic", 90, 6.5, "hetero", None, "cells"),
    ("I", "open", 90, 6.0, "hetero", None, "cells"),
    ("II", "open", 90, 6.0, "hetero", None, "dense"),
    ("I", "periodic", 90, 6.5, 1.2, "leader", "cells"),
    ("II", "open", 40, 4.0, "hetero", "leader", "dense"),
    ("II", "periodic", 90, 6.5, "hetero", "leader_soft", "cells"),
    ("I", "periodic", 20, 2.0, 1.0, None, "auto"),  # L < 3 r: the dense fallback
]


@pytest.mark.parametrize("system,boundary,n,L,radius,weights,method", CASES)
def test_one_step_matches_brute_force(system, boundary, n, L, radius, weights, method):
    rng = np.random.default_rng(zlib.crc32(repr((system, boundary, n, method)).encode()))
    B = 3
    radii = rng.uniform(0.3, 1.5, size=n) if radius == "hetero" else radius
    w = None
    if weights == "leader":
        w = LeaderFollowerWeights.single_leader(n, leader=2, gain=7.0)
    elif weights == "leader_soft":
        w = LeaderFollowerWeights(tuple(-1 if i % 3 else (i + 1) % n for i in range(n)),
                                  gain=4.0, exclusive=False)
    kwargs = {} if w is None else {"weights": w}
    params = VicsekParams(n=n, system=system, boundary=boundary, L=L, v=0.07,
                          radius=tuple(radii) if radius == "hetero" else radius,
                          noise=UniformNoise(0.4), **kwargs)
    state = make_state(rng, B, n, L, radii)
    inc = params.noise.sample(rng, (B, n))
    new, tilde = step(state, inc, params, method=method)
    ref_pos, ref_th, ref_tilde = ref_step(state.positions, state.headings, state.radii, inc,
                                          system, params.box, params.v, w)
    assert new.headings.shape == (B, n) and new.positions.shape == (B, n, 2)
    assert angle_diff(tilde, ref_tilde).max() < TOL
    assert angle_diff(new.headings, ref_th).max() < TOL
    assert pos_diff(new.positions, ref_pos, params.box).max() < TOL
    assert np.all(new.headings >= -np.pi) and np.all(new.headings < np.pi)
    if boundary == "periodic":
        assert np.all(new.positions >= 0) and np.all(new.positions < L)
    assert new.t == state.t + 1


def test_custom_weights_match_brute_force():
    rng = np.random.default_rng(7)
    n, L, B = 25, 3.5, 2

    def fn(positions, headings, radii, neighbours):
        # Weight by closeness, still zero outside r_i and positive on the diagonal.
        f = np.where(neighbours, 1.0 + np.arange(n)[None, :] % 3, 0.0)
        np.fill_diagonal(f, 2.5)
        return f

    params = VicsekParams(n=n, system="I", L=L, radius=1.0, weights=CustomWeights(fn))
    state = make_state(rng, B, n, L, 1.0)
    inc = params.noise.sample(rng, (B, n))
    new, tilde = step(state, inc, params)
    for b in range(B):
        for i in range(n):
            S = C = 0.0
            for j in range(n):
                inside = ref_distance(state.positions[b, i], state.positions[b, j], L) <= 1.0
                f = 2.5 if i == j else (1.0 + j % 3 if inside else 0.0)
                S += f * math.sin(state.headings[b, j])
                C += f * math.cos(state.headings[b, j])
            assert angle_diff(tilde[b, i], math.atan2(S, C)) < TOL


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("boundary,n", [("periodic", 200), ("open", 200), ("periodic", 30)])
def test_run_steps_is_bit_identical_to_a_step_loop(system, boundary, n):
    """The fused multi-step path, split or whole, equals step() applied T times exactly."""
    rng = np.random.default_rng(11)
    params = VicsekParams(n=n, system=system, boundary=boundary, L=float(np.sqrt(n / 4)))
    state = make_state(rng, 2, n, params.L, 1.0)
    inc = params.noise.sample(rng, (40, 2, n))
    whole, phi, arc = run_steps(state, params, inc)
    loop = state
    for t in range(40):
        loop = step(loop, inc[t], params)[0]
    np.testing.assert_array_equal(whole.headings, loop.headings)
    np.testing.assert_array_equal(whole.positions, loop.positions)
    first, _, _ = run_steps(state, params, inc[:13])
    second, _, _ = run_steps(first, params, inc[13:])
    np.testing.assert_array_equal(second.headings, whole.headings)
    from vicsek_env import covering_arc, order_parameter

    np.testing.assert_allclose(phi[-1], order_parameter(whole.headings), atol=1e-12)
    np.testing.assert_allclose(arc[-1], covering_arc(whole.headings), atol=1e-12)
    assert whole.t == state.t + 40


def test_a_kept_run_scratch_changes_no_bit():
    """One ``RunScratch`` through calls of any n, system and boundary (resized, left full of
    another run's values, or poisoned with NaN and garbage indices) gives the fresh call's
    bits: every element is written before it is read."""
    from vicsek_env.core.dynamics import RunScratch

    rng = np.random.default_rng(5)
    kept = RunScratch()
    cases = [("I", "periodic", 300), ("II", "periodic", 300), ("II", "open", 300),
             ("I", "open", 120), ("I", "periodic", 30), ("II", "periodic", 300)]
    for k, (system, boundary, n) in enumerate(cases):
        params = VicsekParams(n=n, system=system, boundary=boundary, L=float(np.sqrt(n / 4)),
                              noise=UniformNoise(0.8))
        state = make_state(rng, 2, n, params.L, 1.0)
        inc = params.noise.sample(rng, (9, 2, n))
        if k == len(cases) - 1:  # poison the kept arrays
            for a in kept.arrays(n):
                a[...] = np.nan if a.dtype.kind == "f" else (-7 if a.dtype.kind == "i" else 1)
        fresh = run_steps(state, params, inc)
        again = run_steps(state, params, inc, scratch=kept)
        for a, b in zip((fresh[0].positions, fresh[0].headings, fresh[1], fresh[2]),
                        (again[0].positions, again[0].headings, again[1], again[2])):
            np.testing.assert_array_equal(a, b, err_msg=f"{system} {boundary} n={n}")


def test_both_run_scratch_allocators_agree():
    """``run_scratch`` (numba's, per parallel copy) and ``run_scratch_shapes`` (numpy's, for
    ``RunScratch``) describe one layout: a row added to one and not the other fails here."""
    from vicsek_env.core import _kernels as K

    for n in (0, 1, 37):
        got = [(a.shape, a.dtype) for a in K.run_scratch(n)]
        assert got == [(shape, np.dtype(dt)) for shape, dt in K.run_scratch_shapes(n)]


def test_run_scratch_of_the_wrong_type_is_refused():
    rng = np.random.default_rng(0)
    params = VicsekParams(n=50, L=4.0)
    state = make_state(rng, 1, 50, params.L, 1.0)
    before = state.headings.copy()
    with pytest.raises(TypeError, match="scratch"):
        run_steps(state, params, params.noise.sample(rng, (2, 1, 50)), scratch=np.empty(9))
    np.testing.assert_array_equal(state.headings, before)
