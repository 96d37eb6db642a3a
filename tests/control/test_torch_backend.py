"""The torch backend against the numba engine: same state, same increments, 200 steps."""

from __future__ import annotations

import numpy as np
import pytest
from extras import require

torch = require("torch", "torchrl")

from vicsek_env.control.engine import ControlledVicsek  # noqa: E402
from vicsek_env.control.torch_backend import (  # noqa: E402
    TorchArray,
    TorchControlledVicsek,
    wrap_angle,
)
from vicsek_env.registry import resolve  # noqa: E402


def _pair(env_id, B=4, n=24, dtype=torch.float64, **kw):
    params, cfg = resolve(env_id, n=n, uncertainty="zero", **kw)
    ne = ControlledVicsek(params, cfg, batch=B)
    te = TorchControlledVicsek(params, cfg, batch=B, dtype=dtype)
    return params, ne, te


def _angle_err(a, b):
    return float(np.abs(np.angle(np.exp(1j * (a - b)))).max())


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("boundary", ["periodic", "open"])
def test_float64_matches_numba_over_200_steps(system, boundary):
    params, ne, te = _pair("vicsek/order-v1", system=system, boundary=boundary)
    rng = np.random.default_rng(0)
    ne.reset(rng)
    te.set_state(ne.state)
    m = float(ne.action_high[0])
    worst = 0.0
    for _ in range(200):
        a = rng.uniform(-1.2 * m, 1.2 * m, size=(ne.B, ne.n, 1))  # some clipped
        r = ne.step(a, rng)
        q = te.step(torch.as_tensor(a))
        worst = max(worst, _angle_err(ne.state.headings, te.headings.numpy()))
        dp = ne.state.positions - te.positions.numpy()
        if params.periodic:
            dp = (dp + params.L / 2) % params.L - params.L / 2
        worst = max(worst, float(np.abs(dp).max()), float(np.abs(r.phi - q.phi.numpy()).max()),
                    float(np.abs(r.rewards - q.rewards.numpy()).max()))
        np.testing.assert_allclose(r.obs, q.obs.numpy(), atol=1e-6)
        assert (r.in_target == q.in_target.numpy()).all()
        assert (r.clipped == q.clipped.numpy()).all()
        np.testing.assert_allclose(r.log_prob, q.log_prob.numpy(), atol=1e-12)
    assert worst < 1e-10


def test_ties_in_distance_pick_the_numba_engines_agents():
    """On a lattice in a random agent order (equal distances everywhere) the K slots hold
    the same agents as the numba engine's: ties go by agent index on both."""
    side, L = 9, 9.0
    n = side * side
    g = (np.arange(side) + 0.25) * (L / side)
    X, Y = np.meshgrid(g, g)
    P = np.stack((X.ravel(), Y.ravel()), -1)[np.random.default_rng(1).permutation(n)]
    from vicsek_env.core.dynamics import VicsekState

    state = VicsekState(P[None], np.random.default_rng(2).uniform(-3, 3, (1, n)),
                        np.full((1, n), 1.5))
    params, ne, te = _pair("vicsek/order-v1", B=1, n=n, L=L, K=6)
    np.testing.assert_allclose(ne.set_state(state), te.set_state(state).numpy(), atol=1e-6)


@pytest.mark.parametrize("env_id,kw", [
    ("vicsek/order-leader-v1", {}),
    ("vicsek/turn-v0", {"action_mode": "adaptive", "egocentric": True, "obs_time": True,
                        "obs_position": True, "K": 3}),
    ("vicsek/spread-v1", {"K": 40}),
])
def test_other_options_match(env_id, kw):
    params, ne, te = _pair(env_id, n=12, **kw)
    rng = np.random.default_rng(1)
    ne.reset(rng)
    te.set_state(ne.state)
    for _ in range(30):
        a = rng.uniform(ne.action_low, ne.action_high, size=(ne.B, ne.n, ne.action_dim))
        r = ne.step(a, rng)
        q = te.step(torch.as_tensor(a))
        assert _angle_err(ne.state.headings, te.headings.numpy()) < 1e-10
        np.testing.assert_allclose(r.obs, q.obs.numpy(), atol=1e-6)
        np.testing.assert_allclose(r.rewards, q.rewards.numpy(), atol=1e-10)
        assert (r.in_target == q.in_target.numpy()).all()


def test_uniform_draws_partial_reset_and_seed():
    params, cfg = resolve("vicsek/order-v1", n=10, max_steps=3)
    runs = []
    for _ in range(2):
        te = TorchControlledVicsek(params, cfg, batch=3, seed=5, dtype=torch.float32)
        te.reset()
        a = torch.zeros(3, 10, 1)
        for _ in range(3):
            r = te.step(a)
        runs.append(te.headings.clone())
        assert r.truncated.all() and te.obs.dtype == torch.float32
        before = te.headings.clone()
        te.reset(torch.tensor([True, False, False]))
        assert torch.equal(te.headings[1:], before[1:]) and te.t.tolist() == [0, 3, 3]
    assert torch.equal(runs[0], runs[1])
    # b stays inside [-delta, delta]
    assert (r.b.abs() <= r.delta + 1e-6).all() and (r.b != 0).any()


def test_refusals_name_the_numba_backend():
    for env_id, kw in [("vicsek/order-v1", {"uncertainty": "extreme"}),
                       ("vicsek/order-v1", {"reward_scope": "local"}),
                       ("vicsek/disconnect-v1", {})]:
        params, cfg = resolve(env_id, n=8, **kw)
        with pytest.raises(ValueError, match="backend='numba'"):
            TorchControlledVicsek(params, cfg)


def test_nan_actions_raise_on_cpu():
    params, cfg = resolve("vicsek/order-v1", n=8)
    te = TorchControlledVicsek(params, cfg, batch=2, seed=0)
    te.reset()
    a = torch.zeros(2, 8, 1)
    a[1, 3, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        te.step(a)


def test_torch_array_protocol():
    x = TorchArray(torch.tensor([[0.5, -3.0]], dtype=torch.float64))
    assert isinstance(np.minimum(x / 2.0, 0.1), TorchArray)
    assert np.cos(x).mean(axis=-1).shape == (1,)
    assert (1.0 - x).t.tolist() == [[0.5, 4.0]]
    assert (x <= 0.0).astype(float).t.tolist() == [[0.0, 1.0]]
    w = wrap_angle(torch.tensor([np.pi, -np.pi, 3 * np.pi + 0.1], dtype=torch.float64))
    assert ((w >= -np.pi) & (w < np.pi)).all()


@pytest.mark.parametrize("change", [{"action_scale": "normalized"}, {"reward_weight": 0.5},
                                    {"target_bonus": 1.0}, {"bound_weight": 0.1}])
def test_torch_backend_refuses_what_it_does_not_implement(change):
    from vicsek_env.control.config import ControlConfig
    from vicsek_env.control.torch_backend import TorchControlledVicsek
    from vicsek_env.core.params import VicsekParams

    name = next(iter(change))
    with pytest.raises(ValueError, match=f"ControlConfig.{name}"):
        TorchControlledVicsek(VicsekParams(n=5), ControlConfig(**change), batch=2)


def test_seed_is_checked_before_either_generator_changes():
    params, ne, te = _pair("vicsek/order-v1", B=2, n=10)
    te.seed(5)
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed = "):
            te.seed(bad)
    a = te.reset()
    te.seed(5)
    np.testing.assert_array_equal(a.numpy(), te.reset().numpy())
    te.seed(2**64 + 3)  # any size: the device generator takes it through a SeedSequence
    big = te.reset().numpy()
    te.seed(2**64 + 3)
    np.testing.assert_array_equal(big, te.reset().numpy())
