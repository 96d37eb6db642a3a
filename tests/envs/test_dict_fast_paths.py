"""The PettingZoo env's fast dict paths (actions joined byte for byte, flag dicts and shared
rewards from templates, infos from one template while every agent's totals are equal) give
what the general paths give, and refuse what they refuse."""

from __future__ import annotations

import numpy as np
import pytest

from vicsek_env import make


def _env(**kw):
    env = make("vicsek/order-v1", n=6, max_steps=50, **kw)
    env.reset(seed=1)
    return env


def _step_with(values_of, **kw):
    """One step of a fresh env with the actions built by ``values_of(env)``."""
    env = _env(**kw)
    return env, env.step(values_of(env))


def _u(env, i):
    return 0.1 * (i - 2) * env.core.action_high


@pytest.mark.parametrize("form", ["float32", "float64", "reversed", "strided", "mixed",
                                  "lists"])
def test_action_forms_give_the_same_step(form):
    def build(env):
        vals = {a: _u(env, i) for i, a in enumerate(env.agents)}
        if form == "float32":
            return {a: v.astype(np.float32) for a, v in vals.items()}
        if form == "reversed":
            return dict(reversed(list(vals.items())))
        if form == "strided":
            return {a: np.repeat(v, 2)[::2] for a, v in vals.items()}
        if form == "mixed":
            return {a: v.astype(np.float32) if i % 2 else v for i, (a, v) in
                    enumerate(vals.items())}
        if form == "lists":
            return {a: v.tolist() for a, v in vals.items()}
        return vals

    ref_env, ref = _step_with(lambda env: {a: _u(env, i) for i, a in enumerate(env.agents)})
    env, got = _step_with(build)
    tol = 1e-7 if form in ("float32", "mixed") else 0.0
    np.testing.assert_allclose(env.core.state.headings, ref_env.core.state.headings,
                               rtol=0, atol=tol)
    assert list(got[0]) == list(ref[0]) == env.possible_agents
    for k in (1, 2, 3):
        assert got[k].keys() == ref[k].keys()


@pytest.mark.parametrize("bad", [np.zeros((1, 1)), np.float64(0.0), np.array([True]),
                                 np.zeros(2), np.array(["x"]), 0.0])
def test_action_forms_that_are_refused(bad):
    env = _env()
    acts = {a: np.zeros(1) for a in env.agents}
    acts["agent_3"] = bad
    with pytest.raises(ValueError, match="agent_3"):
        env.step(acts)


def test_ragged_total_of_the_right_size_is_refused():
    """Two wrong shapes whose bytes add up to n actions must not pass the join."""
    env = _env()
    acts = {a: np.zeros(1) for a in env.agents}
    acts["agent_0"], acts["agent_1"] = np.zeros(2), np.zeros(0)
    with pytest.raises(ValueError, match="agent_0"):
        env.step(acts)


def test_joined_actions_are_writable_and_not_shared():
    env = _env()
    a = env._actions_array({ag: np.zeros(1) for ag in env.agents})
    assert a.shape == (1, 6, 1) and a.flags.writeable


def _reference_infos(env, r):
    core = env.core
    return {a: {"phi": float(r.phi[0]), "d_theta": float(r.d_theta[0]),
                "in_target": bool(r.in_target[0]), "success": bool(core.reached[0]),
                "first_hit": int(core.first_hit[0]), "clipped": int(core.clip_counts[0, i]),
                "log_path_prob": float(core.log_prob[0]),
                "log_path_prob_agent": float(core.log_prob_agents[0, i])}
            for i, a in enumerate(env.possible_agents)}


@pytest.mark.parametrize("kw", [{}, {"action_mode": "adaptive"}, {"reward_scope": "local"}])
def test_infos_rewards_and_flags_are_the_per_agent_values(kw):
    env = _env(**kw)
    rng = np.random.default_rng(0)
    for t in range(12):
        hi = env.core.action_high * (3.0 if t == 4 else 0.5)  # step 4 clips some agents
        acts = {a: rng.uniform(-hi, hi) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        if t >= 4 and not kw:
            assert not env.core.agent_totals_equal  # the clipped step ended the template path
        assert infos == _reference_infos(env, _Last(env))
        assert rew == dict(zip(env.possible_agents, _rewards(env).tolist()))
        assert term == dict.fromkeys(env.possible_agents, False)
        assert trunc == dict.fromkeys(env.possible_agents, False)
        infos["agent_0"]["phi"] = -1.0  # one agent's dict is its own
        assert infos["agent_1"]["phi"] != -1.0
        term["agent_0"] = True
        assert not env._false["agent_0"]


class _Last:
    """The last step's measures as the env read them."""

    def __init__(self, env) -> None:
        core = env.core
        self.phi, self.d_theta = core.measures()
        self.in_target = core.hit


def _rewards(env) -> np.ndarray:
    core = env.core
    rew = core.reward_task.reward(core.config.reward_scope, core.snapshot)
    return rew[0]
