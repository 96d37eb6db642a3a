"""The engine's fast step (fixed delta, uniform b: ``_fast_controls`` and ``_advance``) is the
general step, bit for bit: the same state, outputs, bookkeeping and random stream, whatever
the actions (inside their box, on its edge, outside it, NaN) and the dtype."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vicsek_env import control as C
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import VicsekParams

ETA = 0.5
N = 9

FIELDS = ("obs", "rewards", "in_target", "terminated", "truncated", "phi", "d_theta",
          "clipped", "log_prob", "u", "delta", "b", "reached", "first_hit")
BOOK = ("t", "log_prob", "log_prob_agents", "phi_sum", "reached", "first_hit", "clip_counts")


def _pair(batch: int, scale: str, noise=None, task: str = "order", **cfg):
    """Two engines from one seed: the default one, and one held to the general path."""
    params = VicsekParams(n=N, L=3.0, noise=noise or UniformNoise(ETA))
    config = C.ControlConfig(task=task, action_scale=scale, max_steps=12, **cfg)
    out = []
    for fast in (True, False):
        eng = C.ControlledVicsek(params, config, batch=batch)
        eng._fast = eng._fast and fast
        rng = np.random.default_rng(3)
        eng.reset(rng)
        out.append((eng, rng))
    assert out[0][0]._fast, "the default engine takes the fast step"
    return out


def _same(a, b) -> None:
    """Equal arrays, NaN-free, bit for bit (the dtypes too)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def _step_both(pair, actions):
    (fast, rf), (slow, rs) = pair
    r1 = fast.step(actions.copy(), rf)
    r2 = slow.step(actions.copy(), rs)
    for f in FIELDS:
        _same(getattr(r1, f), getattr(r2, f))
    for f in BOOK:
        _same(getattr(fast, f), getattr(slow, f))
    _same(fast.state.positions, slow.state.positions)
    _same(fast.state.headings, slow.state.headings)
    assert fast.agent_totals_equal == slow.agent_totals_equal
    assert rf.bit_generator.state == rs.bit_generator.state
    return r1


@pytest.mark.parametrize("scale", ["absolute", "normalized"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("batch", [1, 3])
def test_fast_step_is_the_general_step(scale, dtype, batch):
    """Random actions inside the box, on its edges and outside it (clipped), over episodes
    (the bookkeeping's truncation and resets included)."""
    pair = _pair(batch, scale)
    eng = pair[0][0]
    hi = float(eng.action_high[0])
    draw = np.random.default_rng(11)
    for k in range(40):
        a = draw.uniform(-hi, hi, (batch, N, 1))
        if k % 4 == 1:
            a[..., 0] = np.where(draw.random((batch, N)) < 0.5, -hi, hi)  # the edges
        if k % 4 == 2:
            a[0, 0, 0] = 1.5 * hi  # one clipped: the general path for this step
        r = _step_both(pair, a.astype(dtype))
        if r.truncated.any():
            for eng, rng in pair:
                eng.reset(rng, r.truncated)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.25, 1.25, width=32), min_size=N, max_size=N),
       st.sampled_from(["absolute", "normalized"]))
def test_any_action_values(values, scale):
    """Actions anywhere around the box: the two paths agree step after step."""
    pair = _pair(1, scale)
    hi = float(pair[0][0].action_high[0])
    a = (np.array(values, np.float32) * np.float32(hi)).reshape(1, N, 1)
    for _ in range(3):
        _step_both(pair, a)


def test_non_uniform_noise_and_integer_actions():
    """Gaussian noise (a log bound that depends on u) and integer actions (the general
    path's conversion) give the same steps on both paths."""
    pair = _pair(2, "normalized", noise=GaussianNoise(std=0.2, eta=ETA))
    for k in range(6):
        _step_both(pair, np.full((2, N, 1), (k % 3) - 1, np.int64))
        _step_both(pair, np.full((2, N, 1), 0.25 * (k % 3), np.float32))


@pytest.mark.parametrize("dtype", [">f4", ">f8", np.float16, np.int32, np.uint8])
def test_other_dtypes_take_the_general_path(dtype):
    """Big-endian floats, float16 and integers are stepped as the general path steps them
    (numba types no big-endian array: the fast step must leave them alone)."""
    pair = _pair(1, "normalized")
    for k in range(3):
        _step_both(pair, np.full((1, N, 1), k % 2, dtype))


def test_target_bookkeeping_and_termination():
    """An ordered start hits the order target at once: reached and first_hit as the general
    path records them, and terminate_on_target ends the episode on the fast step."""
    pair = _pair(2, "absolute", start="ordered", alpha=0.4, terminate_on_target=True)
    zero = np.zeros((2, N, 1), np.float32)
    r = _step_both(pair, zero)
    assert r.terminated.all() == r.in_target.all()
    assert (r.first_hit[r.reached] >= 0).all()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_refused_untouched(bad):
    """A NaN or inf is refused with the general path's message, naming the entry, before
    anything is drawn: the state, the bookkeeping and the stream stay as they were."""
    (eng, rng), _ = _pair(1, "normalized")
    before = (eng.state.headings.copy(), eng.t.copy(), eng.log_prob.copy(),
              eng.phi_sum.copy(), rng.bit_generator.state)
    a = np.zeros((1, N, 1), np.float32)
    a[0, 4, 0] = bad
    with pytest.raises(ValueError, match=r"actions\[0, 4, 0\] = .* contains NaN or inf"):
        eng.step(a, rng)
    assert np.array_equal(eng.state.headings, before[0])
    assert np.array_equal(eng.t, before[1]) and np.array_equal(eng.log_prob, before[2])
    assert np.array_equal(eng.phi_sum, before[3])
    assert rng.bit_generator.state == before[4]


def test_step_outputs_are_the_callers():
    """The fast step's small outputs are new arrays: changing them changes nothing the
    engine keeps, and the next step's are new again."""
    (eng, rng), _ = _pair(2, "absolute")
    zero = np.zeros((2, N, 1))
    r = eng.step(zero, rng)
    kept = (eng.reached.copy(), eng.first_hit.copy(), eng.measures())
    r.reached[:] = True
    r.first_hit[:] = 99
    r.phi[:] = -1.0
    r.terminated[:] = True
    assert np.array_equal(eng.reached, kept[0]) and np.array_equal(eng.first_hit, kept[1])
    assert np.array_equal(eng.measures()[0], kept[2][0])
    r2 = eng.step(zero, rng)
    assert not np.shares_memory(r2.phi, r.phi) and not r2.truncated.any()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.booleans(), min_size=3, max_size=3), min_size=1, max_size=8),
       st.booleans(), st.integers(1, 6))
def test_advance_is_the_episode_bookkeeping(hits, terminate, max_steps):
    """``_advance`` against the bookkeeping written out in numpy: sums added entry by entry,
    reached kept once hit (a copy that leaves the target stays reached), first_hit the first
    t hit, terminated = hit (when the episode ends on the target), truncated at max_steps."""
    from vicsek_env.control.engine import _advance

    B, n = 3, 4
    draw = np.random.default_rng(len(hits))
    t = np.zeros(B, np.int64)
    lp_sum, lpa_sum, phi_sum = np.zeros(B), np.zeros((B, n)), np.zeros(B)
    reached, first_hit = np.zeros(B, bool), np.full(B, -1, np.int64)
    want = [t.copy(), lp_sum.copy(), lpa_sum.copy(), phi_sum.copy(), reached.copy(),
            first_hit.copy()]
    for row in hits:
        hit = np.array(row)
        lp, lpa, phi, dth = draw.normal(size=B), draw.normal(size=(B, n)), draw.random(B), \
            draw.random(B)
        t = t + 1
        floats, flags, first = np.empty((2, B)), np.empty((3, B), bool), np.empty(B, np.int64)
        _advance(hit, lp, lpa, phi, dth, max_steps, terminate, t, lp_sum, lpa_sum, phi_sum,
                 reached, first_hit, *floats, *flags, first)
        wt, wlp, wlpa, wphi, wr, wf = want
        wt = wt + 1
        wlp, wlpa, wphi = wlp + lp, wlpa + lpa, wphi + phi
        new = hit & ~wr
        wf[new] = wt[new]
        wr = wr | hit
        want = [wt, wlp, wlpa, wphi, wr, wf]
        for got, exp in zip((lp_sum, lpa_sum, phi_sum, reached, first_hit), want[1:]):
            _same(got, exp)
        term = hit & terminate
        _same(flags[0], term)
        _same(flags[1], (wt >= max_steps) & ~term)
        _same(flags[2], wr)
        _same(first, wf)
        _same(floats[0], phi)
        _same(floats[1], dth)
