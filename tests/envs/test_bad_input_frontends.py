"""Bad input to the front-ends, refused with a ValueError naming the field, before anything
changes: given reset states (exact shapes, real dtypes), render modes and render options (at
construction), the VecEnv's pending actions and slot indices."""

from __future__ import annotations

import math

import numpy as np
import pytest
from extras import require

import vicsek_env
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.envs.gym_env import VicsekCentralEnv
from vicsek_env.envs.parallel_env import VicsekParallelEnv
from vicsek_env.envs.render import EngineRenderer, Renderer

N = 5
XS = np.array([0.5, 1.5, 2.5, 3.5, 4.5])
YS = np.array([0.1, 0.2, 0.3, 0.4, 0.6])
POS = np.stack([XS, YS], axis=1)  # (n, 2)


def _par():
    return VicsekParallelEnv(n=N)


def _gym():
    return VicsekCentralEnv(n=N)


def _run(env, steps=4):
    """The next ``steps`` states under fixed actions (the generator draws the uncertainty)."""
    out = []
    for k in range(steps):
        if isinstance(env, VicsekParallelEnv):
            env.step({a: np.array([0.1 * (k - 1)], np.float32) for a in env.agents})
        else:
            env.step(np.full(env.action_space.shape, 0.1 * (k - 1), np.float32))
        out.append(env.state())
    return np.stack(out)


FRONTS = {"parallel": _par, "gym": _gym}


# -- 1, 2: given reset states --------------------------------------------------------------

BAD_STATES = {
    "positions (2, n)": ({"positions": POS.T, "headings": np.zeros(N)},
                         r"options\['state'\]\['positions'\] has shape \(2, 5\): expected \(5, 2\)"),
    "positions flat (2n,)": ({"positions": POS.reshape(-1), "headings": np.zeros(N)},
                             r"\['positions'\] has shape \(10,\): expected \(5, 2\)"),
    "positions (n, 2) as (n, 1, 2)": ({"positions": POS[:, None], "headings": np.zeros(N)},
                                      r"\['positions'\] has shape \(5, 1, 2\)"),
    "headings (n, 1)": ({"positions": POS, "headings": np.zeros((N, 1))},
                        r"\['headings'\] has shape \(5, 1\): expected \(5,\)"),
    "headings (1, 1, n)": ({"positions": POS, "headings": np.zeros((1, 1, N))},
                           r"\['headings'\] has shape \(1, 1, 5\)"),
    "radii (n, 1)": ({"positions": POS, "headings": np.zeros(N), "radii": np.ones((N, 1))},
                     r"\['radii'\] has shape \(5, 1\)"),
    "radii scalar": ({"positions": POS, "headings": np.zeros(N), "radii": 1.0},
                     r"\['radii'\] has shape \(\)"),
    "bool headings": ({"positions": POS, "headings": np.zeros(N, bool)},
                      r"\['headings'\] has dtype bool: expected real numbers"),
    "bool list headings": ({"positions": POS, "headings": [False] * N},
                           r"\['headings'\] has dtype bool"),
    "string headings": ({"positions": POS, "headings": ["0"] * N},
                        r"\['headings'\] has dtype <U1: expected real numbers"),
    "string positions": ({"positions": [["1", "1"]] * N, "headings": np.zeros(N)},
                         r"\['positions'\] has dtype <U1"),
    "object radii": ({"positions": POS, "headings": np.zeros(N),
                      "radii": np.ones(N, dtype=object)}, r"\['radii'\] has dtype object"),
    "complex headings": ({"positions": POS, "headings": np.zeros(N, complex)},
                         r"\['headings'\] has dtype complex128"),
    "ragged list": ({"positions": POS, "headings": [0.0] * (N - 1) + [[0.0]]},
                    r"\['headings'\] is invalid: cannot be read"),
    "VicsekState headings (n, 1)": (VicsekState(POS, np.zeros((N, 1)), np.ones(N)),
                                    r"options\['state'\]\.headings has shape \(5, 1\)"),
    "VicsekState positions (2, n)": (VicsekState(POS.T, np.zeros(N), np.ones(N)),
                                     r"\.positions has shape \(2, 5\): expected \(5, 2\)"),
    "VicsekState two copies": (VicsekState(np.stack([POS, POS]), np.zeros((2, N)),
                                           np.ones((2, N))),
                               r"\.headings has shape \(2, 5\): expected \(5,\) or \(1, 5\)"),
    "VicsekState mixed layouts": (VicsekState(POS, np.zeros((1, N)), np.ones((1, N))),
                                  r"\.positions has shape \(5, 2\): expected \(1, 5, 2\)"),
    "VicsekState bool headings": (VicsekState(POS, np.zeros(N, bool), np.ones(N)),
                                  r"\.headings has dtype bool"),
    "VicsekState list of strings": (VicsekState([[1, 1]] * N, ["0"] * N, [1.0] * N),
                                    r"\.headings has dtype <U1"),
    "VicsekState lists, wrong n": (VicsekState([[1, 1]] * (N + 1), [0.0] * (N + 1),
                                               [1.0] * (N + 1)),
                                   r"\.headings has shape \(6,\)"),
    "VicsekState None radii": (VicsekState(POS, np.zeros(N), None), r"\.radii has dtype object"),
}


@pytest.mark.parametrize("front", sorted(FRONTS))
@pytest.mark.parametrize("bad", sorted(BAD_STATES))
@pytest.mark.parametrize("seed", [None, 7])
def test_a_misshapen_or_non_real_state_is_refused_and_changes_nothing(front, bad, seed):
    state, match = BAD_STATES[bad]
    env, ref = FRONTS[front](), FRONTS[front]()
    env.reset(seed=3)
    ref.reset(seed=3)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=seed, options={"state": state})
    assert np.array_equal(env.state(), ref.state())
    # The episode (and the generator) go on exactly as without the bad call.
    assert np.array_equal(_run(env), _run(ref))


@pytest.mark.parametrize("front", sorted(FRONTS))
def test_the_documented_state_layouts_are_the_same_state(front):
    hd = np.linspace(-1, 1, N)
    rad = np.full(N, 1.5)
    given = [
        {"positions": POS, "headings": hd, "radii": rad},
        {"positions": POS.tolist(), "headings": hd.tolist(), "radii": rad.tolist()},
        {"positions": POS[None], "headings": hd[None], "radii": rad[None]},
        VicsekState(POS, hd, rad),
        VicsekState(POS[None], hd[None], rad[None]),
        VicsekState(POS.tolist(), hd.tolist(), rad.tolist()),  # lists: converted, no crash
        VicsekState([POS.tolist()], [hd.tolist()], [rad.tolist()]),
    ]
    states = []
    for g in given:
        env = FRONTS[front]()
        env.reset(seed=0, options={"state": g})
        np.testing.assert_array_equal(env.core.state.positions[0], POS)  # not scrambled
        states.append(np.concatenate([env.state()[None], _run(env)]))
    for s in states[1:]:
        assert np.array_equal(s, states[0])


def test_integer_positions_are_real_numbers():
    env = _par()
    env.reset(seed=0, options={"state": {"positions": [[1, 2]] * N, "headings": [0] * N}})
    assert env.core.state.positions.dtype == np.float64
    np.testing.assert_array_equal(env.core.state.positions[0], [[1.0, 2.0]] * N)


def test_a_list_state_out_of_range_is_a_value_error():
    """A VicsekState of lists with a bad value: the engine's range check, not AttributeError."""
    env = _par()
    env.reset(seed=1)
    with pytest.raises(ValueError, match="headings"):
        env.reset(options={"state": VicsekState([[1.0, 1.0]] * N, [9.0] * N, [1.0] * N)})


# -- 3: render_mode at construction ----------------------------------------------------------

@pytest.mark.parametrize("mode", ["bogus", "ansi", 1, "RGB_ARRAY"])
def test_gym_env_refuses_a_bad_render_mode_at_construction(mode):
    with pytest.raises(ValueError, match=r"render_mode = .* is invalid: must be None, 'human' "
                                         r"or 'rgb_array'"):
        VicsekCentralEnv(n=N, render_mode=mode)
    with pytest.raises(ValueError, match="render_mode"):
        VicsekParallelEnv(n=N, render_mode=mode)


def test_gym_env_rgb_array_still_renders():
    env = VicsekCentralEnv(n=N, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (480, 480, 3)


# -- 4: render options at construction -------------------------------------------------------

BAD_RENDER_OPTIONS = {
    "unknown key": ({"bogus": 1}, r"render_options has unknown keys 'bogus': allowed are "
                    "fps, copy, size, circles, trail, arrow_length, wheel, circle_agent, label, "
                    "gauge"),
    "trail -1": ({"trail": -1}, r"render_options\['trail'\] = -1 is invalid: must be an "
                 "integer >= 0"),
    "trail True": ({"trail": True}, r"render_options\['trail'\] = True is invalid"),
    "trail 2.0": ({"trail": 2.0}, r"render_options\['trail'\] = 2.0 is invalid"),
    "size small": ({"size": (10, 10)}, r"render_options\['size'\] = \(10, 10\) is invalid: "
                   "must be two integers >= 16"),
    "size 3 values": ({"size": (64, 64, 3)}, r"render_options\['size'\]"),
    "size scalar": ({"size": 64}, r"render_options\['size'\] = 64"),
    "arrow_length nan": ({"arrow_length": math.nan}, r"render_options\['arrow_length'\] = nan "
                         r"is invalid: must be None \(L / 25\) or a finite number > 0"),
    "arrow_length -1": ({"arrow_length": -1.0}, r"render_options\['arrow_length'\] = -1.0"),
    "arrow_length 0": ({"arrow_length": 0}, r"render_options\['arrow_length'\] = 0"),
    "arrow_length inf": ({"arrow_length": math.inf}, r"render_options\['arrow_length'\] = inf"),
    "arrow_length str": ({"arrow_length": "1"}, r"render_options\['arrow_length'\] = '1'"),
    "circle_agent 99": ({"circle_agent": 99}, r"render_options\['circle_agent'\] = 99 is "
                        r"invalid: must be None or an agent index in \[0, 5\)"),
    "circle_agent -1": ({"circle_agent": -1}, r"render_options\['circle_agent'\] = -1"),
    "circles 1": ({"circles": 1}, r"render_options\['circles'\] = 1 is invalid: must be True "
                  "or False"),
    "wheel str": ({"wheel": "no"}, r"render_options\['wheel'\] = 'no'"),
    "label int": ({"label": 3}, r"render_options\['label'\] = 3 is invalid: must be None or "
                  "a string"),
    "gauge 1": ({"gauge": 1}, r"render_options\['gauge'\] = 1 is invalid"),
    "fps 0": ({"fps": 0}, r"render_options\['fps'\] = 0 is invalid: must be an integer >= 1"),
    "fps 2.5": ({"fps": 2.5}, r"render_options\['fps'\] = 2.5"),
    "copy 3": ({"copy": 3}, r"render_options\['copy'\] = 3 is invalid: must be a copy index in "
               r"\[0, 1\)"),
    "copy -1": ({"copy": -1}, r"render_options\['copy'\] = -1"),
    "not a dict": (5, r"render_options = 5 is invalid: must be None or a dict"),
    "a list": ([("trail", 2)], r"render_options = \[\('trail', 2\)\] is invalid"),
}


@pytest.mark.parametrize("mode", [None, "rgb_array"])
@pytest.mark.parametrize("bad", sorted(BAD_RENDER_OPTIONS))
def test_bad_render_options_are_refused_at_construction(bad, mode):
    options, match = BAD_RENDER_OPTIONS[bad]
    with pytest.raises(ValueError, match=match):
        vicsek_env.make("vicsek/order-v1", n=N, render_mode=mode, render_options=options)


@pytest.mark.parametrize("options", [{}, None, {"size": [64, 48]}, {"fps": 5}, {"copy": 0},
                                     {"trail": 2, "circles": True, "wheel": False},
                                     {"arrow_length": 0.5, "circle_agent": 4, "label": "x"},
                                     {"circles": np.bool_(True), "trail": np.int64(1)}],
                         ids=repr)
def test_good_render_options_render(options):
    env = vicsek_env.make("vicsek/order-v1", n=N, render_mode="rgb_array",
                          render_options=options)
    env.reset(seed=0)
    frame = env.render()
    size = tuple((options or {}).get("size", (480, 480)))
    assert frame.shape == (size[1], size[0], 3)
    env.close()


def test_render_options_fps_sets_the_window_rate():
    env = VicsekParallelEnv(n=N, render_options={"fps": 5})
    assert env._renderer.fps == 5
    assert VicsekParallelEnv(n=N)._renderer.fps == VicsekParallelEnv.metadata["render_fps"]


def test_engine_renderer_checks_its_options_before_drawing():
    env = _par()
    with pytest.raises(ValueError, match=r"render_options has unknown keys 'colour'"):
        EngineRenderer(env.params, colour="red")
    with pytest.raises(ValueError, match=r"mode = 'bogus' is invalid"):
        EngineRenderer(env.params, mode="bogus")
    with pytest.raises(ValueError, match=r"render_options\['copy'\] = 2 is invalid: must be a "
                                         r"copy index in \[0, 2\)"):
        EngineRenderer(env.params, copy=2, copies=2)
    # copies unknown: the copy index is checked against the engine on the first frame.
    env.reset(seed=0)
    r = EngineRenderer(env.params, copy=1, size=(32, 32))
    with pytest.raises(ValueError, match=r"render_options\['copy'\] = 1 is invalid: the engine "
                                         r"has 1 copies"):
        r.draw(env.core)


@pytest.mark.parametrize("kw, match", [({"trail": True}, "trail = True"),
                                       ({"arrow_length": math.nan}, "arrow_length = nan"),
                                       ({"arrow_length": -2.0}, "arrow_length = -2.0"),
                                       ({"size": (64.0, 64.0)}, "size"),
                                       ({"fps": 0}, "fps = 0")], ids=repr)
def test_renderer_refuses_the_same_values(kw, match):
    with pytest.raises(ValueError, match=match):
        Renderer(_par().params, **kw)


# -- 5: the VecEnv's pending actions and slot indices ----------------------------------------

def _vec_env_cls():
    require("stable_baselines3", "train")
    from vicsek_env.envs.vec_env import VicsekVecEnv

    return VicsekVecEnv


def _venv(**kw):
    return _vec_env_cls()("vicsek/order-v1", num_copies=2, n=N, seed=4, **kw)


def _acts(v, k):
    return np.full((v.num_envs, v.action_dim), 0.05 * (k + 1), np.float32)


def _vrun(v, steps=4):
    out = []
    for k in range(steps):
        obs, rew, done, _ = v.step(_acts(v, k))
        out.append(np.concatenate([obs.reshape(-1), rew, done]))
    return np.stack(out)


def test_vec_env_step_before_reset_leaves_no_pending_actions():
    v, ref = _venv(), _venv()
    stale = np.full((v.num_envs, v.action_dim), 0.3, np.float32)
    with pytest.raises(ValueError, match=r"step\(\) before reset\(\)"):
        v.step(stale)
    assert np.array_equal(v.reset(), ref.reset())
    with pytest.raises(ValueError, match=r"step_wait\(\) without step_async"):
        v.step_wait()  # the stale actions are gone
    assert np.array_equal(_vrun(v), _vrun(ref))


@pytest.mark.parametrize("bad", [np.zeros((N + 1, 1)), np.full((2 * N, 1), np.nan),
                                 np.zeros((2 * N, 1), bool), np.array(["0"] * 2 * N)],
                         ids=["shape", "nan", "bool", "str"])
def test_vec_env_a_refused_step_leaves_no_pending_actions(bad):
    v, ref = _venv(), _venv()
    v.reset()
    ref.reset()
    with pytest.raises(ValueError, match="actions"):
        v.step(bad)
    with pytest.raises(ValueError, match=r"step_wait\(\) without step_async"):
        v.step_wait()
    assert np.array_equal(_vrun(v), _vrun(ref))


def test_vec_env_reset_drops_pending_actions():
    v, ref = _venv(), _venv()
    v.reset()
    ref.reset()
    v.step_async(_acts(v, 7))
    assert np.array_equal(v.reset(), ref.reset())
    with pytest.raises(ValueError, match=r"step_wait\(\) without step_async"):
        v.step_wait()
    assert np.array_equal(_vrun(v), _vrun(ref))


def test_vec_env_step_none_names_the_actions():
    v, ref = _venv(), _venv()
    v.reset()
    ref.reset()
    v.step_async(_acts(v, 2))
    with pytest.raises(ValueError, match=r"actions = None is invalid: must be an array of shape "
                                         r"\(10, 1\) or \(10,\)"):
        v.step(None)
    with pytest.raises(ValueError, match=r"step_wait\(\) without step_async"):
        v.step_wait()  # the earlier actions were replaced by the refused None, not kept
    assert np.array_equal(_vrun(v), _vrun(ref))


BAD_INDICES = [[99], 99, [10], [-1], [0, 10], [True], [0.5], "ab", [None]]


@pytest.mark.parametrize("indices", BAD_INDICES, ids=repr)
def test_vec_env_bad_slot_indices_are_refused(indices):
    v = _venv()
    v.reset()
    calls = {
        "get_attr": lambda: v.get_attr("B", indices=indices),
        "set_attr": lambda: v.set_attr("custom", 1, indices=indices),
        "env_method": lambda: v.env_method("seed", 9, indices=indices),
        "env_is_wrapped": lambda: v.env_is_wrapped(object, indices=indices),
    }
    for what, call in calls.items():
        with pytest.raises(ValueError, match=rf"{what}\(indices=.*\) is invalid: index .* is "
                                             r"not a slot index; must be None or integers in "
                                             r"\[0, 10\)"):
            call()
    assert not hasattr(v, "custom")
    assert v._next_seed is None  # env_method did not call seed(9)


def test_vec_env_good_slot_indices():
    v = _venv()
    assert v.get_attr("B", indices=[0, 9]) == [2, 2]
    assert v.get_attr("B", indices=3) == [2]
    assert v.get_attr("B", indices=np.arange(10)) == [2] * 10
    assert v.env_is_wrapped(object, indices=range(4)) == [False] * 4
    assert v.env_method("seed", 5, indices=[1]) == [[5] * 10]
    v.set_attr("custom", 3, indices=np.arange(10))
    assert v.custom == 3


# ---- the AEC form and the Gymnasium env's messages (second review) -------------------------


def test_the_aec_form_checks_each_action_at_its_own_step():
    """The plain parallel-to-AEC conversion buffered a NaN until the last agent's step, and
    kept it there: every later step failed the same way until reset."""
    from vicsek_env.registry import make_aec

    env, ref = make_aec("vicsek/order-v1", n=3), make_aec("vicsek/order-v1", n=3)
    env.reset(seed=9)
    ref.reset(seed=9)
    bad = [np.array([np.nan], np.float32), np.array([np.inf]), np.array([0.1, 0.2]), "x",
           np.array([True]), None]
    for _ in range(9):  # three joint steps: each agent's bad actions refused at its turn
        agent = env.agent_selection
        for a in bad:
            with pytest.raises(ValueError, match=rf"actions\['{agent}'\]"):
                env.step(a)
            assert env.agent_selection == agent
        env.step(np.array([0.05]))
        ref.step(np.array([0.05]))
    for a in env.agents:
        assert np.array_equal(env.observe(a), ref.observe(a))
    from vicsek_env.envs.parallel_env import aec_env

    other = aec_env(n=3)  # the module's constructor (PettingZoo's ``env``) checks as well
    other.reset(seed=1)
    with pytest.raises(ValueError, match=r"actions\['agent_0'\]"):
        other.step(np.array([np.nan]))


def test_the_gym_env_names_the_entry_of_the_action_given():
    env = _gym()
    env.reset(seed=0)
    flat = np.zeros(N)
    flat[1] = np.nan
    with pytest.raises(ValueError, match=r"action\[1\] = .*nan.* is invalid"):
        env.step(flat)
    shaped = np.zeros((N, 1))
    shaped[3, 0] = np.inf
    with pytest.raises(ValueError, match=r"action\[3, 0\] = .*inf.* is invalid"):
        env.step(shaped)
