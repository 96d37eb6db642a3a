"""The batched TorchRL env: TorchRL's spec check on every task and both backends, seeds,
partial resets, and agreement of the two backends through the env."""

from __future__ import annotations

import numpy as np
import pytest
from extras import require

torch = require("torch", "torchrl")
require("torchrl", "torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from vicsek_env.envs.torchrl_env import VicsekTorchRLEnv, make_torchrl  # noqa: E402
from vicsek_env.tasks import ENV_IDS, TASKS  # noqa: E402

#: One id per task (its first), plus the torch backend on every task it supports.
FIRST = [t.ids[0].id for t in TASKS.values()]


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_check_env_specs_numba(env_id):
    env = make_torchrl(env_id, num_envs=2, n=6, max_steps=3)
    check_env_specs(env, seed=0)


@pytest.mark.filterwarnings("ignore:backend='torch'")
@pytest.mark.parametrize("env_id", FIRST)
def test_check_env_specs_torch(env_id):
    if env_id.startswith("vicsek/disconnect"):
        with pytest.raises(ValueError, match="backend='numba'"):
            make_torchrl(env_id, num_envs=2, backend="torch", n=6)
        return
    env = make_torchrl(env_id, num_envs=2, backend="torch", n=6, max_steps=3)
    check_env_specs(env, seed=0)


def test_layout_and_partial_reset():
    env = make_torchrl("vicsek/order-v1", num_envs=3, n=5, max_steps=2)
    env.set_seed(0)
    td = env.rollout(5, break_when_any_done=False)
    assert td["agents", "observation"].shape == (3, 5, 5, env.obs_dim)
    assert td["next", "agents", "reward"].shape == (3, 5, 5, 1)
    assert td["next", "done"].shape == (3, 5, 1) and td["state"].shape == (3, 5, 20)
    assert td["next", "truncated"][:, 1].all() and not td["next", "done"][:, 0].any()
    # after a partial reset only the chosen copy starts again
    td = env.reset()
    td = env.rand_step(td)
    before = td["next", "state"].clone()
    out = env.reset(td["next"].clone().set("_reset", torch.tensor([[True], [False], [False]])))
    assert torch.equal(out["state"][1:], before[1:]) and not torch.equal(out["state"][0],
                                                                         before[0])


def test_seeded_rollouts_repeat():
    def roll(backend):
        env = VicsekTorchRLEnv("vicsek/order-v1", 2, backend=backend, n=6)
        env.set_seed(3)
        torch.manual_seed(0)  # the random actions of rollout() come from torch's generator
        return env.rollout(4, break_when_any_done=False)["next", "agents", "reward"]
    for backend in ("numba", "torch"):
        assert torch.equal(roll(backend), roll(backend))


def test_backends_agree_through_the_env():
    kw = {"n": 8, "uncertainty": "zero"}
    a, b = (make_torchrl("vicsek/order-v1", 2, backend=be, **kw) for be in ("numba", "torch"))
    a.set_seed(0)
    a.reset()
    b.core.set_state(a.core.state)
    rng = np.random.default_rng(0)
    for _ in range(10):
        act = torch.as_tensor(rng.uniform(-0.3, 0.3, (2, 8, 1)), dtype=torch.float32)
        ta = a.step(_with(a, act))
        tb = b.step(_with(b, act))
        torch.testing.assert_close(ta["next", "agents", "observation"],
                                   tb["next", "agents", "observation"], atol=1e-5, rtol=0)
        torch.testing.assert_close(ta["next", "agents", "reward"], tb["next", "agents", "reward"])


def _with(env, act):
    from tensordict import TensorDict

    td = TensorDict({}, batch_size=env.batch_size)
    td.set(("agents", "action"), act)
    return td


def test_bad_arguments():
    with pytest.raises(ValueError, match="backend"):
        make_torchrl("vicsek/order-v1", backend="jax")
    with pytest.raises(ValueError, match="num_envs"):
        make_torchrl("vicsek/order-v1", num_envs=0)


def test_vicsek_env_make_torchrl_is_the_lazy_entry():
    import vicsek_env

    env = vicsek_env.make_torchrl("vicsek/order-v1", num_envs=3, n=5)
    assert isinstance(env, VicsekTorchRLEnv) and tuple(env.batch_size) == (3,)


@pytest.mark.parametrize("kw", [{"action_scale": "normalized"}, {"reward_weight": 0.5},
                                {"target_bonus": 1.0}, {"bound_weight": 0.1}])
def test_torch_backend_refuses_the_numba_only_options(kw):
    name = next(iter(kw))
    with pytest.raises(ValueError, match=f"ControlConfig.{name} = .*backend='numba'"):
        make_torchrl("vicsek/order-v1", num_envs=2, backend="torch", n=4, **kw)
    # the numba backend takes them; normalised actions are Bounded(-1, 1)
    env = make_torchrl("vicsek/order-v1", num_envs=2, n=4, max_steps=3, **kw)
    check_env_specs(env, seed=0)
    spec = env.action_spec["agents", "action"]
    if name == "action_scale":
        assert float(spec.space.low.min()) == -1.0 and float(spec.space.high.max()) == 1.0


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_success_is_reached_at_some_step_and_kept(backend):
    # a start inside the spread target (d_theta >= pi), then aligned away by the dynamics:
    # in_target goes false, success (the env infos' and the VecEnv's definition) stays true
    from vicsek_env.core.dynamics import VicsekState

    env = make_torchrl("vicsek/spread-v1", num_envs=2, backend=backend, n=4)
    env.set_seed(0)
    env.reset()
    pos = np.full((2, 4, 2), 2.0) + np.array([0.0, 0.01, 0.02, 0.03])[None, :, None]
    hd = np.array([[-3.0, -1.0, 1.0, 3.0], [0.0, 0.01, 0.02, 0.03]])
    env.core.set_state(VicsekState(pos, hd, np.ones((2, 4))))
    td = env.rand_action()
    td[("agents", "action")] = torch.zeros_like(td[("agents", "action")])
    out = env.step(td)["next"]
    assert out["success"].reshape(-1).tolist() == [True, False]
    assert out["in_target"].reshape(-1).tolist() == [False, False]
