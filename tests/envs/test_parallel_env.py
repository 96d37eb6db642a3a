"""VicsekParallelEnv: the dict API, determinism, equivalence with the core, bad input, pickling,
and the docstring spec against the spaces."""

from __future__ import annotations

import math
import pickle
import re

import numpy as np
import pytest

from vicsek_env.control import ControlConfig
from vicsek_env.core.dynamics import VicsekModel
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import LeaderFollowerWeights, VicsekParams
from vicsek_env.envs.parallel_env import ResetNeeded, VicsekParallelEnv, aec_env


def _env(**kw):
    kw.setdefault("n", 10)
    return VicsekParallelEnv(**kw)


def _zero(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


def _random_actions(env, rng):
    lo, hi = env.core.action_low, env.core.action_high
    return {a: rng.uniform(lo, hi).astype(np.float32) for a in env.agents}


def _snapshot(env):
    s = env.core.state
    return (s.positions.copy(), s.headings.copy(), env.core.t.copy(),
            env.core.clip_counts.copy(), env.core.log_prob.copy(), env._rng.bit_generator.state)


def _same(a, b):
    return all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
               for x, y in zip(a, b))


# ---- basic API -----------------------------------------------------------------------------

def test_reset_and_step_shapes_and_infos():
    env = _env(delta=0.125, eta=0.5)
    obs, infos = env.reset(seed=3)
    assert env.agents == [f"agent_{i}" for i in range(10)]
    assert set(obs) == set(infos) == set(env.agents)
    o = obs["agent_0"]
    assert o.dtype == np.float32 and o.shape == env.observation_space("agent_0").shape == (45,)
    assert env.observation_space("agent_3").contains(o)
    assert infos["agent_0"]["log_path_prob"] == 0.0 and infos["agent_0"]["clipped"] == 0
    for t in range(1, 6):
        obs, rew, term, trunc, infos = env.step(_zero(env))
        assert set(rew) == set(term) == set(trunc) == set(infos) == set(obs)
        assert all(isinstance(r, float) for r in rew.values())
        i0 = infos["agent_0"]
        assert set(i0) == {"phi", "d_theta", "in_target", "success", "first_hit", "clipped",
                           "log_path_prob", "log_path_prob_agent"}
        # uniform noise: log(delta / eta) per agent and step
        assert math.isclose(i0["log_path_prob"], t * 10 * math.log(0.25))
        assert math.isclose(i0["log_path_prob_agent"], t * math.log(0.25))
        h = env.core.state.headings[0]
        assert math.isclose(i0["phi"], np.hypot(np.cos(h).mean(), np.sin(h).mean()))
        assert math.isclose(rew["agent_4"], i0["phi"])  # shared order reward
    st = env.state()
    assert env.state_space.contains(st) and st.shape == (40,)
    assert np.allclose(st[20:30], env.core.state.headings[0], atol=1e-6)


def test_spaces_are_cached_objects():
    env = _env()
    assert env.observation_space("agent_1") is env.observation_space("agent_1")
    assert env.action_space("agent_1") is env.action_space("agent_1")
    lo, hi = env.action_space("agent_0").low, env.action_space("agent_0").high
    assert np.allclose(hi, 0.5 - 0.125) and np.allclose(lo, -(0.5 - 0.125))


def test_adaptive_action_space():
    env = _env(action_mode="adaptive", delta_min=0.05)
    sp = env.action_space("agent_0")
    assert sp.shape == (2,)
    assert np.allclose(sp.low, [-0.45, 0.05]) and np.allclose(sp.high, [0.45, 0.5])
    env.reset(seed=0)
    acts = {a: np.array([0.0, 0.25], np.float32) for a in env.agents}
    _, _, _, _, infos = env.step(acts)
    assert math.isclose(infos["agent_0"]["log_path_prob"], 10 * math.log(0.25 / 0.5), rel_tol=1e-6)


def test_truncation_then_errors():
    env = _env(max_steps=3)
    with pytest.raises(ResetNeeded, match="before reset"):
        env.step({})
    with pytest.raises(ResetNeeded, match="before reset"):
        env.state()
    env.reset(seed=0)
    for k in range(3):
        _, _, term, trunc, _ = env.step(_zero(env))
        assert all(v == (k == 2) for v in trunc.values()) and not any(term.values())
    assert env.agents == []
    with pytest.raises(ResetNeeded, match="episode ended"):
        env.step({a: np.zeros(1, np.float32) for a in env.possible_agents})
    env.reset()
    assert len(env.agents) == 10


def test_terminate_on_target_from_a_given_state():
    n = 6
    pos = np.stack([np.linspace(1, 2, n), np.full(n, 2.5)], axis=1)
    env = _env(n=n, terminate_on_target=True, uncertainty="zero", K=2)
    env.reset(seed=0, options={"state": {"positions": pos, "headings": np.zeros(n)}})
    assert np.array_equal(env.core.state.positions[0], pos)
    _, rew, term, trunc, infos = env.step(_zero(env))
    assert all(term.values()) and not any(trunc.values()) and infos["agent_0"]["in_target"]
    assert math.isclose(rew["agent_0"], 1.0) and env.agents == []


def test_reset_options_state_rejected():
    env = _env()
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(seed=0, options={"state": {"positions": np.zeros((10, 2)),
                                             "headings": np.zeros(10), "speed": 1}})
    with pytest.raises(ValueError, match="headings"):
        env.reset(seed=0, options={"state": {"positions": np.zeros((10, 2)),
                                             "headings": np.full(10, 4.0)}})


# ---- determinism and equivalence with the core -----------------------------------------------

@pytest.mark.parametrize("kw", [
    {}, {"system": "II", "boundary": "open", "uncertainty": "extreme", "reward_scope": "local"},
    {"action_mode": "adaptive", "uncertainty": "noise", "noise": GaussianNoise(std=0.2, eta=0.5),
     "task": "spread", "egocentric": True, "obs_time": True},
    {"task": "disconnect", "reward_scope": "local", "radius": (0.5,) * 5 + (1.5,) * 5},
])
def test_determinism_over_hundreds_of_steps(kw):
    def run():
        env = _env(max_steps=400, **kw)
        rng = np.random.default_rng(11)
        out = [env.reset(seed=5)]
        for _ in range(300):
            out.append(env.step(_random_actions(env, rng)))
        return out, env.state()

    (a, sa), (b, sb) = run(), run()
    assert np.array_equal(sa, sb)
    for x, y in zip(a, b):
        for dx, dy in zip(x, y):
            assert dx.keys() == dy.keys()
            for k in dx:
                if isinstance(dx[k], np.ndarray):
                    assert np.array_equal(dx[k], dy[k])
                else:
                    assert dx[k] == dy[k]


def test_different_seeds_differ():
    e1, e2 = _env(), _env()
    o1, _ = e1.reset(seed=1)
    o2, _ = e2.reset(seed=2)
    assert not np.array_equal(o1["agent_0"], o2["agent_0"])


@pytest.mark.parametrize("system", ["I", "II"])
def test_u0_delta_eta_uniform_is_the_original_model(system):
    """Same seed, same draws: the env's trajectory is VicsekModel's, bit for bit."""
    params = VicsekParams(n=12, system=system, noise=UniformNoise(0.6), v=0.05)
    env = VicsekParallelEnv(params, ControlConfig(delta=0.6, max_steps=1000))
    assert np.all(env.action_space("agent_0").high == 0)
    env.reset(seed=123)
    model = VicsekModel(params, batch=1, seed=123)
    zero = _zero(env)
    for _ in range(400):
        env.step(zero)
        model.step()
        assert np.array_equal(env.core.state.headings, model.state.headings)
        assert np.array_equal(env.core.state.positions, model.state.positions)


def test_leader_follower_and_custom_params():
    env = _env(leader=0, max_steps=50)
    assert isinstance(env.params.weights, LeaderFollowerWeights)
    assert env.params.weights.leader_of[3] == 0
    env.reset(seed=0)
    for _ in range(5):
        env.step(_zero(env))
    assert env.core.t[0] == 5


# ---- bad input -----------------------------------------------------------------------------

def _bad_cases(env):
    good = _zero(env)
    a0 = env.agents[0]
    missing = dict(good)
    del missing[a0]
    extra = dict(good)
    extra["agent_99"] = np.zeros(1, np.float32)
    return [
        (missing, "missing"),
        (extra, "unknown"),
        ({**good, a0: np.zeros(2, np.float32)}, "shape"),
        ({**good, a0: np.zeros((1, 1), np.float32)}, "shape"),
        ({**good, a0: 0.1}, "shape"),
        ({**good, a0: np.array(["x"])}, "dtype"),
        ({**good, a0: np.array([True])}, "dtype"),
        ({**good, a0: np.array([np.nan], np.float32)}, "NaN"),
        ({**good, a0: np.array([np.inf])}, "NaN or inf"),
        ([0.0] * 10, "dict"),
    ]


def test_bad_actions_raise_and_leave_state_untouched():
    env = _env()
    env.reset(seed=0)
    env.step(_zero(env))
    for actions, match in _bad_cases(env):
        before = _snapshot(env)
        with pytest.raises(ValueError, match=match):
            env.step(actions)
        assert _same(before, _snapshot(env)), match
    env.step(_zero(env))  # still usable
    assert env.core.t[0] == 2


def test_out_of_range_actions_are_clipped_and_counted():
    env = _env(delta=0.1, eta=0.5)
    env.reset(seed=0)
    acts = _zero(env)
    acts["agent_2"] = np.array([2.0], np.float32)
    acts["agent_5"] = np.array([-0.4], np.float32)  # the bound itself (float32): not counted
    for _ in range(3):
        _, _, _, _, infos = env.step(acts)
    assert infos["agent_2"]["clipped"] == 3 and infos["agent_5"]["clipped"] == 0
    assert sum(i["clipped"] for i in infos.values()) == 3
    # the clipped control is applied at its bound: same as asking for the bound itself
    e1, e2 = _env(delta=0.1, eta=0.5, uncertainty="zero"), _env(delta=0.1, eta=0.5,
                                                                 uncertainty="zero")
    e1.reset(seed=4)
    e2.reset(seed=4)
    a1 = {a: np.array([9.0], np.float32) for a in e1.agents}
    a2 = {a: np.array([0.4]) for a in e2.agents}
    e1.step(a1)
    e2.step(a2)
    assert np.allclose(e1.state(), e2.state())
    # int actions are accepted (a real number type)
    e2.step({a: np.array([0]) for a in e2.agents})


@pytest.mark.parametrize("kw,match", [
    ({"task": "fly"}, "task"), ({"render_mode": "ascii"}, "render_mode"),
    ({"speed": 3}, "not an option"), ({"delta": 0.9}, "delta"), ({"n": 1}, "n"),
    ({"eta": -1.0}, "eta"), ({"leader": 99}, "leader"), ({"K": 1.5}, "K"),
    ({"max_cycles": 5, "max_steps": 6}, "disagree"),
    ({"eta": 0.3, "noise": UniformNoise(0.3)}, "eta and noise"),
    ({"params": "x"}, "params"), ({"config": {}}, "config"),
])
def test_invalid_constructor_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        VicsekParallelEnv(**kw)


def test_max_cycles_alias():
    env = VicsekParallelEnv(n=5, max_cycles=7)
    assert env.config.max_steps == 7 and env.max_cycles == 7


# ---- pickling and the AEC form -------------------------------------------------------------

def test_pickle_round_trip_continues_identically():
    env = _env(uncertainty="extreme", render_mode="rgb_array")
    env.reset(seed=9)
    for _ in range(10):
        env.step(_zero(env))
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        a = env.step(_zero(env))
        b = clone.step(_zero(clone))
        assert a[1] == b[1] and a[4] == b[4]
    assert np.array_equal(env.state(), clone.state())
    assert clone.render().shape[2] == 3
    fresh = pickle.loads(pickle.dumps(_env()))
    assert fresh.agents == []


def test_aec_form():
    env = aec_env(n=4, max_steps=3)
    env.reset(seed=0)
    steps = 0
    for _agent in env.agent_iter():
        _, _, term, trunc, info = env.last()
        env.step(None if term or trunc else np.zeros(1, np.float32))
        steps += 1
    assert steps == 4 * 3 + 4
    assert env.state().shape == (16,)


# ---- the docstring is the spec --------------------------------------------------------------

def _doc_rows():
    rows = []
    for line in VicsekParallelEnv.__doc__.splitlines():
        m = re.match(r"\s*\|\s*([0-9+kKp\-]+)\s*\|\s*(\S+)\s*\|\s*(-?\d+)\s*\|\s*(-?\d+)\s*\|", line)
        if m:
            rows.append(m.groups())
    return rows


def _cols(expr, **v):
    parts = re.split(r"(?<=[0-9kKp])-(?=[0-9])", expr)
    vals = [eval(p.replace("k", "*k").replace("K", "*K").replace("p", "*p").replace("+*", "+")
                 .lstrip("*"), {}, v) for p in parts]
    return vals[0], vals[-1] + 1


@pytest.mark.parametrize("kw", [{}, {"K": 3, "obs_position": True, "obs_time": True},
                                {"K": 0, "obs_time": True}, {"K": 5, "obs_position": True}])
def test_docstring_observation_table_matches_the_space(kw):
    env = _env(**kw)
    layout = {f.name: f for f in env.observation_layout()}
    rows = _doc_rows()
    assert len(rows) == 8
    K = env.config.K
    p = int(env.config.obs_position)
    seen = set()
    for cols, name, low, high in rows:
        ks = range(K) if "{k}" in name else [None]
        for k in ks:
            field = name.format(k=k) if k is not None else name
            if field not in layout:
                assert field in ("position", "time") or K == 0
                continue
            f = layout[field]
            start, stop = _cols(cols, k=k or 0, K=K, p=p)
            assert (start, stop) == (f.start, f.stop), field
            assert (float(low), float(high)) == (f.low, f.high), field
            sp = env.observation_space("agent_0")
            assert np.all(sp.low[f.start:f.stop] == f.low)
            assert np.all(sp.high[f.start:f.stop] == f.high)
            seen.add(field)
    assert seen == set(layout)
    assert max(f.stop for f in layout.values()) == env.observation_space("agent_0").shape[0]


def test_docstring_summary_matches_the_default_spaces():
    doc = VicsekParallelEnv.__doc__
    env = VicsekParallelEnv()
    assert env.params.n == 40 and env.config.K == 8
    obs = re.search(r"Observation space \| Box\(low, high, \(5 \+ 5 K,\), float32\), \((\d+),\)",
                    doc)
    state = re.search(r"State space\s+\| Box\(low, high, \(4 n,\), float32\), \((\d+),\)", doc)
    assert int(obs.group(1)) == env.observation_space("agent_0").shape[0] == 5 + 5 * 8
    assert int(state.group(1)) == env.state_space.shape[0] == 4 * 40
    assert "Box(-(eta - delta), eta - delta, (1,), float32)" in doc
    assert env.action_space("agent_0").shape == (1,)
    assert env.action_space("agent_0").dtype == np.float32
    for mode in env.metadata["render_modes"]:
        assert mode in doc
    assert f"render_fps {env.metadata['render_fps']}" in doc
