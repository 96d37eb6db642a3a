"""simulate(): the output contract, chunk invariance, strides, components, long runs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vicsek_env.cli import main
from vicsek_env.core.dynamics import initial_state, noisy_step, step
from vicsek_env.core.graph import n_weak_components_batch
from vicsek_env.core.metrics import covering_arc, order_parameter
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import UniformRadius, VicsekParams
from vicsek_env.science.simulate import run_steps, simulate

P = VicsekParams(n=12, v=0.05, noise=UniformNoise(0.6))


@pytest.mark.parametrize("noise", [UniformNoise(0.6), GaussianNoise(variance=0.12)])
def test_noise_drawn_in_chunks_is_the_same_stream(noise):
    whole = noise.sample(np.random.default_rng(7), (1000, 3, 5))
    rng = np.random.default_rng(7)
    parts = [noise.sample(rng, (T, 3, 5)) for T in (1, 2, 97, 400, 500)]
    assert np.array_equal(whole, np.concatenate(parts))


def test_matches_a_loop_of_noisy_step():
    res = simulate(P, 300, batch=2, seed=3)
    rng = np.random.default_rng(3)
    s = initial_state(P, rng, 2)
    phi, arc = [order_parameter(s.headings)], [covering_arc(s.headings)]
    for _ in range(300):
        s = noisy_step(s, P, rng)
        phi.append(order_parameter(s.headings))
        arc.append(covering_arc(s.headings))
    np.testing.assert_allclose(res.phi, np.array(phi).T, atol=1e-9)
    np.testing.assert_allclose(res.d_theta, np.array(arc).T, atol=1e-9)
    np.testing.assert_allclose(res.state.headings, s.headings, atol=1e-9)


def _step_loop(state, params, increments):
    """run_steps' contract as a plain loop of step. increments: (T, B, n)."""
    heads = []
    for t in range(increments.shape[0]):
        state = step(state, increments[t], params)[0]
        heads.append(state.headings)
    heads = np.array(heads)
    return state, order_parameter(heads), covering_arc(heads)


def test_step_loop_agrees_with_fused_run_steps():
    p = P.replace(radius=UniformRadius(0.2, 1.5), system="II")
    rng = np.random.default_rng(0)
    s = initial_state(p, rng, 2)
    inc = p.noise.sample(rng, (50, 2, p.n))
    a, phi_a, arc_a = run_steps(s, p, inc)
    b, phi_b, arc_b = _step_loop(s, p, inc)
    assert phi_a.shape == (50, 2) and arc_a.shape == (50, 2)
    np.testing.assert_allclose(phi_a, phi_b, atol=1e-9)
    np.testing.assert_allclose(arc_a, arc_b, atol=1e-9)
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
    assert a.t == b.t == 50


@pytest.mark.parametrize("noise", [UniformNoise(0.6), GaussianNoise(std=0.3)])
def test_result_does_not_depend_on_chunk(noise):
    p = P.replace(noise=noise)
    ref = simulate(p, 500, batch=2, seed=1, chunk=8192)
    for chunk in (1, 7, 64):
        r = simulate(p, 500, batch=2, seed=1, chunk=chunk)
        assert np.array_equal(r.phi, ref.phi)
        assert np.array_equal(r.d_theta, ref.d_theta)
        assert np.array_equal(r.state.positions, ref.state.positions)


def test_output_contract_single_and_batch(tmp_path):
    r1 = simulate(P, 40, batch=1, seed=0, out=tmp_path / "one.npz")
    r3 = simulate(P, 40, batch=3, seed=0, out=tmp_path / "three.npz")
    assert r1.phi.shape == (1, 41) and r3.phi.shape == (3, 41)
    with np.load(tmp_path / "one.npz") as z:
        assert z["phi"].shape == (41,) and z["d_theta"].shape == (41,)
        assert VicsekParams.from_dict(json.loads(str(z["params_json"]))) == P
        assert int(z["seed"]) == 0 and int(z["steps"]) == 40
        assert z["final_headings"].shape == (P.n,)
    with np.load(tmp_path / "three.npz") as z:
        assert z["phi"].shape == (3, 41) and z["d_theta"].shape == (3, 41)
        assert z["final_positions"].shape == (3, P.n, 2)


def test_stride_dtype_components_snapshots():
    full = simulate(P, 1000, batch=2, seed=4)
    r = simulate(P, 1000, batch=2, seed=4, record_stride=7, record_dtype="float32",
                 components_every=250, snapshot_every=500, chunk=300)
    assert r.phi.dtype == np.float32 and r.phi.shape == (2, 1000 // 7 + 1)
    assert np.array_equal(r.phi, full.phi[:, ::7].astype(np.float32))
    assert np.array_equal(r.times, np.arange(0, 1001, 7))
    assert list(r.snapshot_t) == [0, 500, 1000]
    assert r.snapshot_headings.shape == (3, 2, P.n)
    assert r.n_components.shape == (2, 5)
    # the components at t = 1000 are those of the final state
    last = n_weak_components_batch(full.state.positions, full.state.radii, P.box)
    assert np.array_equal(r.n_components[:, -1], last)
    np.testing.assert_allclose(r.snapshot_headings[-1], full.state.headings, atol=1e-6)


def test_seed_none_is_drawn_and_recorded():
    r = simulate(P, 20, seed=None)
    assert isinstance(r.seed, int) and r.seed >= 0
    again = simulate(P, 20, seed=r.seed)
    assert np.array_equal(again.phi, r.phi)


@pytest.mark.parametrize("kw, field", [
    ({"steps": -1}, "steps"), ({"record_stride": 0}, "record_stride"),
    ({"record_dtype": "float16"}, "record_dtype"), ({"components_every": -2}, "components_every"),
    ({"checkpoint_every": 10}, "checkpoint_dir"), ({"batch": 0}, "batch"),
    ({"chunk": 0}, "chunk"),
])
def test_bad_arguments_raise_naming_the_field(kw, field):
    steps = kw.pop("steps", 10)
    with pytest.raises(ValueError, match=field):
        simulate(P, steps, **kw)


def test_million_steps_stay_finite_and_in_range():
    p = VicsekParams(n=10, v=0.01, L=5.0, noise=UniformNoise(0.6))
    r = simulate(p, 10**6, seed=11, record_dtype="float32", snapshot_every=100_000)
    assert r.phi.shape == (1, 10**6 + 1)
    assert np.all(np.isfinite(r.phi)) and np.all(np.isfinite(r.d_theta))
    assert r.phi.min() >= 0 and r.phi.max() <= 1 + 1e-6
    assert r.d_theta.min() >= 0 and r.d_theta.max() < 2 * math.pi
    heads = np.concatenate([r.snapshot_headings.reshape(-1), r.state.headings.reshape(-1)])
    pos = np.concatenate([r.snapshot_positions.reshape(-1), r.state.positions.reshape(-1)])
    assert np.all(np.isfinite(heads)) and np.all(np.isfinite(pos))
    assert np.all(r.state.headings >= -math.pi) and np.all(r.state.headings < math.pi)
    assert np.all(r.state.positions >= 0) and np.all(r.state.positions < p.L)
    assert r.state.t == 10**6


def test_cli_simulate_end_to_end(tmp_path, capsys):
    out = tmp_path / "s.npz"
    rc = main(["simulate", "--n", "8", "--steps", "200", "--batch", "2", "--seed", "5",
               "--record-stride", "10", "--components-every", "100", "--out", str(out), "--quiet"])
    assert rc == 0
    info = json.loads(capsys.readouterr().out)
    assert info["seed"] == 5 and info["record_stride"] == 10
    with np.load(out) as z:
        assert z["phi"].shape == (2, 21) and z["n_components"].shape == (2, 3)


def test_noise_chunks_are_sized_in_bytes():
    from vicsek_env.science.simulate import CHUNK_BYTES, DEFAULT_CHUNK, chunk_steps, estimate_memory

    assert chunk_steps(40, 1) == DEFAULT_CHUNK  # small runs: the step cap
    assert chunk_steps(10**6, 1) * 8 * 10**6 <= CHUNK_BYTES
    assert chunk_steps(10**8, 4) == 1
    assert chunk_steps(10, 1, chunk=7) == 7
    est = estimate_memory(10**6, 1000)
    assert est["noise chunk"] <= 1.01 * CHUNK_BYTES
    assert sum(est.values()) < 2 * 2**30  # `vicsek simulate` at n = 1e6 fits in 2 GB


def test_records_are_written_in_place():
    res = simulate(P, 300, batch=3, seed=2, record_stride=7, components_every=50,
                   snapshot_every=100)
    for a in (res.phi, res.d_theta, res.n_components, res.snapshot_positions):
        assert a.base is None and a.flags.c_contiguous  # the result's own arrays, no copy
    assert res.phi.shape == (3, 300 // 7 + 1)
