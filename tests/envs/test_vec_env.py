"""The parameter-sharing SB3 VecEnv: contract, auto-reset, seeding, equivalence with PettingZoo."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from extras import require  # noqa: E402

require("stable_baselines3", "train")

from vicsek_env.envs.parallel_env import VicsekParallelEnv  # noqa: E402
from vicsek_env.envs.vec_env import VicsekVecEnv  # noqa: E402
from vicsek_env.registry import ENVS  # noqa: E402


def _actions(rng, venv, scale=1.2):
    hi = venv.action_space.high
    lo = venv.action_space.low
    mid, half = (hi + lo) / 2, (hi - lo) / 2
    # scale > 1: some actions out of range, clipped by the env as by PettingZoo
    return (mid + scale * half * rng.uniform(-1, 1, (venv.num_envs, venv.action_dim))
            ).astype(np.float32)


def test_shapes_dtypes_spaces():
    venv = VicsekVecEnv("vicsek/order-v1", 3, n=7, K=4, max_steps=10, seed=0)
    N = 21
    assert venv.num_envs == N
    obs = venv.reset()
    assert obs.shape == (N, 5 + 5 * 4) and obs.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in obs)
    obs, rew, done, infos = venv.step(_actions(np.random.default_rng(0), venv))
    assert obs.shape == (N, 25) and obs.dtype == np.float32
    assert rew.shape == (N,) and rew.dtype == np.float32
    assert done.shape == (N,) and done.dtype == bool and not done.any()
    assert isinstance(infos, list) and len(infos) == N and all(d == {} for d in infos)
    assert len({id(d) for d in infos}) == N  # fresh dicts, not one shared
    # shared order reward: phi of the copy, the same for its n slots
    r = venv.last_result
    np.testing.assert_allclose(rew.reshape(3, 7), np.repeat(r.phi[:, None], 7, 1), rtol=1e-6)
    # adaptive mode: (u, delta) actions, flat (N,) rejected
    v2 = VicsekVecEnv("vicsek/order-v1", 2, n=5, action_mode="adaptive", seed=1)
    v2.reset()
    assert v2.action_space.shape == (2,)
    v2.step(_actions(np.random.default_rng(1), v2))
    with pytest.raises(ValueError, match="shape"):
        v2.step(np.zeros(10, np.float32))
    # fixed mode accepts (N,) for a = 1
    venv.step(np.zeros(N, np.float32))


def test_auto_reset_truncation_and_terminal_observation():
    venv = VicsekVecEnv("vicsek/order-v1", 2, n=4, max_steps=5, seed=3)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(4):
        _, _, done, _ = venv.step(_actions(rng, venv))
        assert not done.any()
    last_obs = venv.core.obs.reshape(8, -1).copy()
    a = _actions(rng, venv)
    # The terminal observation is the observation of the state after the last step.
    ref = VicsekVecEnv("vicsek/order-v1", 2, n=4, max_steps=6, seed=3)
    ref.reset()
    rng2 = np.random.default_rng(0)
    for _ in range(4):
        ref.step(_actions(rng2, ref))
    np.testing.assert_array_equal(ref.core.obs.reshape(8, -1), last_obs)
    ref_obs, _, ref_done, _ = ref.step(_actions(rng2, ref))
    assert not ref_done.any()
    obs, rew, done, infos = venv.step(a)
    assert done.all()
    for i, d in enumerate(infos):
        assert d["TimeLimit.truncated"] is True
        np.testing.assert_array_equal(d["terminal_observation"], ref_obs[i])
        assert {"is_success", "held", "first_hit", "phi", "phi_mean", "d_theta",
                "log_path_prob"} <= set(d)
    # the returned obs are those of fresh episodes, the counters are back to 0
    assert (venv.core.t == 0).all()
    np.testing.assert_array_equal(obs, venv.core.obs.reshape(8, -1))
    assert not np.array_equal(obs, ref_obs)
    np.testing.assert_array_equal(venv.core.clip_counts, 0)


def test_termination_is_not_truncation_and_only_ended_copies_reset():
    # alpha = 2 pi: S1 is everything, so every copy terminates at its first step.
    venv = VicsekVecEnv("vicsek/order-v1", 3, n=4, alpha=2 * np.pi, terminate_on_target=True,
                        seed=0)
    venv.reset()
    _, _, done, infos = venv.step(np.zeros((12, 1), np.float32))
    assert done.all()
    assert all(d["TimeLimit.truncated"] is False and d["is_success"] is True for d in infos)
    # Only some copies ending: the others keep their state.
    venv = VicsekVecEnv("vicsek/order-v1", 3, n=4, max_steps=3, seed=0)
    venv.reset()
    venv.step(np.zeros((12, 1), np.float32))
    venv.core.t[1] = 0  # copy 1 is two steps behind the others
    before = venv.core.state.headings.copy()
    venv.step(np.zeros((12, 1), np.float32))
    _, _, done, infos = venv.step(np.zeros((12, 1), np.float32))
    np.testing.assert_array_equal(done, np.repeat([True, False, True], 4))
    assert venv.core.t.tolist() == [0, 2, 0]
    assert infos[4] == {} and "terminal_observation" in infos[0]
    assert not np.array_equal(before[1], venv.core.state.headings[1])


def test_seed_determinism():
    def run(seed, steps=30):
        venv = VicsekVecEnv("vicsek/order-v1", 2, n=6, max_steps=12)
        venv.seed(seed)
        out = [venv.reset()]
        rng = np.random.default_rng(99)
        for _ in range(steps):
            out.append(venv.step(_actions(rng, venv))[0])
        return np.stack(out)

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    venv = VicsekVecEnv("vicsek/order-v1", 2, n=6)
    assert venv.seed(7) == [7] * 12
    first = venv.reset()
    second = venv.reset()  # no new seed: the stream continues
    assert not np.array_equal(first, second)
    venv.seed(7)
    np.testing.assert_array_equal(venv.reset(), first)
    # seed=None draws fresh entropy, not the global numpy state
    st = np.random.get_state()[1].copy()  # noqa: NPY002 (checking it is untouched)
    venv.seed(None)
    np.testing.assert_array_equal(np.random.get_state()[1], st)  # noqa: NPY002


@pytest.mark.parametrize("env_id", ["vicsek/order-v1", "vicsek/disorder-II-v1",
                                    "vicsek/order-hetero-v1"])
def test_same_seed_same_observations_as_pettingzoo(env_id):
    """B = 1: observations, rewards, dones, auto-resets all as VicsekParallelEnv."""
    kw = {"n": 6, "max_steps": 7}
    venv = VicsekVecEnv(env_id, 1, seed=11, **kw)
    pz = VicsekParallelEnv(**{**ENVS[env_id].kwargs, **kw})
    obs_v = venv.reset()
    obs_p, _ = pz.reset(seed=11)
    rng = np.random.default_rng(4)
    for _t in range(25):  # three episodes and a bit, through the auto-resets
        np.testing.assert_array_equal(obs_v, np.stack([obs_p[a] for a in pz.possible_agents]))
        a = _actions(rng, venv)
        obs_v, rew_v, done_v, info_v = venv.step(a)
        o, r, term, trunc, _ = pz.step({ag: a[i] for i, ag in enumerate(pz.possible_agents)})
        np.testing.assert_allclose(rew_v, [r[ag] for ag in pz.possible_agents], rtol=1e-6)
        ended = term["agent_0"] or trunc["agent_0"]
        assert done_v.all() == ended and done_v.any() == ended
        if ended:
            for i, ag in enumerate(pz.possible_agents):
                np.testing.assert_array_equal(info_v[i]["terminal_observation"], o[ag])
            obs_p, _ = pz.reset()  # no seed: the stream continues, as the auto-reset does
        else:
            obs_p = o


def test_batch_slots_match_pettingzoo_copies():
    """B > 1: slot b * n + i is agent i of copy b, stepped exactly as the PettingZoo env."""
    kw = {"n": 5, "uncertainty": "zero", "max_steps": 50}
    B = 3
    venv = VicsekVecEnv("vicsek/order-open-v1", B, seed=2, **kw)
    venv.reset()
    envs = []
    for b in range(B):
        e = VicsekParallelEnv(**{**ENVS["vicsek/order-open-v1"].kwargs, **kw})
        s = venv.core.state
        obs, _ = e.reset(seed=0, options={"state": {"positions": s.positions[b],
                                                      "headings": s.headings[b],
                                                      "radii": s.radii[b]}})
        np.testing.assert_array_equal(venv.core.obs[b], np.stack(list(obs.values())))
        envs.append(e)
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = _actions(rng, venv)
        obs_v, rew_v, _, _ = venv.step(a)
        for b, e in enumerate(envs):
            sl = slice(b * 5, (b + 1) * 5)
            o, r, *_ = e.step({ag: a[sl][i] for i, ag in enumerate(e.possible_agents)})
            np.testing.assert_allclose(obs_v[sl], np.stack([o[ag] for ag in e.possible_agents]),
                                       atol=1e-6)
            np.testing.assert_allclose(rew_v[sl], list(r.values()), rtol=1e-6)


def test_bad_input_leaves_state_untouched():
    venv = VicsekVecEnv("vicsek/order-v1", 2, n=3, seed=0)
    with pytest.raises(ValueError, match="reset"):
        venv.step(np.zeros((6, 1)))
    venv.reset()
    h = venv.core.state.headings.copy()
    bad = np.zeros((6, 1))
    bad[4, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        venv.step(bad)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((5, 1)))
    with pytest.raises(ValueError, match="dtype"):
        venv.step(np.array([["a"]] * 6))
    np.testing.assert_array_equal(venv.core.state.headings, h)
    assert (venv.core.t == 0).all()
    for kw in ({"num_copies": 0}, {"num_copies": 1.5}):
        with pytest.raises(ValueError, match="num_copies"):
            VicsekVecEnv("vicsek/order-v1", **kw)
    with pytest.raises(ValueError, match="not registered"):
        VicsekVecEnv("vicsek/nope-v0")
    with pytest.raises(ValueError, match="not an option"):
        VicsekVecEnv("vicsek/order-v1", bogus=1)


def test_sb3_api_and_wrappers():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VicsekVecEnv("vicsek/order-v1", 2, n=4, max_steps=8, seed=0,
                        render_mode="rgb_array")
    assert venv.get_attr("n") == [4] * 8
    assert venv.env_method("__repr__", indices=[0, 1]) == [repr(venv)] * 2
    assert venv.env_is_wrapped(object) == [False] * 8
    venv.reset()
    img = venv.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    wrapped = VecNormalize(VecMonitor(venv), norm_reward=False)
    model = PPO("MlpPolicy", wrapped, n_steps=16, batch_size=64, n_epochs=1, seed=0,
                device="cpu")
    model.learn(128)
    assert model.num_timesteps >= 128
    assert len(model.ep_info_buffer) > 0  # VecMonitor saw the truncated episodes


def _cluster(headings):
    from vicsek_env.core.dynamics import VicsekState

    h = np.asarray(headings, float)[None]
    n = h.shape[1]
    pos = 2.0 + 0.01 * np.stack((np.arange(n), np.zeros(n)), -1)[None]
    return VicsekState(pos, h, np.ones((1, n)))


def test_terminal_info_success_is_reached_held_is_the_final_state():
    """Zero uncertainty, a complete graph: the spread headings align at step 1 (reached,
    first_hit 1), step 2 spreads them out of the band: is_success True, held False."""
    venv = VicsekVecEnv(None, 1, n=4, eta=0.5, delta=0.125, uncertainty="zero", max_steps=2,
                        seed=0)
    venv.reset()
    venv.core.set_state(_cluster([-0.8, 0.8, -0.8, 0.8]))
    _, _, done, infos = venv.step(np.zeros(4, np.float32))
    assert not done.any() and venv.core.reached[0]
    phi1 = float(venv.last_result.phi[0])
    m = 0.375
    _, _, done, infos = venv.step(np.array([m, -m, m, -m], np.float32))
    assert done.all()
    for d in infos:
        assert d["TimeLimit.truncated"] is True
        assert d["is_success"] is True and d["held"] is False and d["first_hit"] == 1
        assert d["phi_mean"] == pytest.approx((phi1 + d["phi"]) / 2)
    assert not venv.core.reached[0] and venv.core.first_hit[0] in (-1, 0)  # a new episode
    # never reached: is_success False, first_hit -1
    venv.core.set_state(_cluster([-0.8, 0.8, -0.8, 0.8]))
    venv.step(np.array([m, -m, m, -m], np.float32))
    _, _, done, infos = venv.step(np.array([m, -m, m, -m], np.float32))
    assert done.all() and infos[0]["is_success"] is False and infos[0]["first_hit"] == -1


def test_vec_monitor_episode_info():
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(VicsekVecEnv("vicsek/order-v1", 2, n=3, max_steps=4, seed=0,
                                   action_scale="normalized"))
    venv.reset()
    rng = np.random.default_rng(0)
    total = np.zeros(6)
    for _ in range(4):
        _, rew, done, infos = venv.step(rng.uniform(-1, 1, (6, 1)).astype(np.float32))
        total += rew
    assert done.all()
    for i, d in enumerate(infos):
        ep = d["episode"]
        assert set(ep) >= {"r", "l", "t"} and ep["l"] == 4 and ep["t"] >= 0
        assert ep["r"] == pytest.approx(total[i], rel=1e-5)
        assert "is_success" in d and "held" in d


def test_normalized_vec_env_spaces_and_agents_adapter():
    """A normalised VecEnv has Box(-1, 1) actions; a baseline's absolute (u, delta) drives it
    through normalize_actions and the engine applies exactly that (u, delta)."""
    from vicsek_env.control.actions import normalize_actions

    venv = VicsekVecEnv("vicsek/order-v1", 2, n=5, action_mode="adaptive",
                        action_scale="normalized", seed=0)
    assert venv.action_space.low.tolist() == [-1, -1] and venv.action_space.high.tolist() == [1, 1]
    venv.reset()
    eta = venv.params.eta
    rng = np.random.default_rng(1)
    delta = rng.uniform(venv.config.delta_min, eta, (2, 5))
    u = (eta - delta) * rng.uniform(-1, 1, (2, 5))
    a = normalize_actions(u, delta, venv.config, venv.params).reshape(10, 2)
    venv.step(a)
    r = venv.last_result
    np.testing.assert_allclose(r.u, u, atol=1e-12)
    np.testing.assert_allclose(r.delta, delta, atol=1e-12)
    assert not venv.core.clip_counts.any()


def test_missing_sb3_names_the_extra():
    code = ("import sys; sys.modules['stable_baselines3'] = None\n"
            "try:\n    import vicsek_env.envs.vec_env\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120).stdout
    assert "train" in out and "stable-baselines3" in out
