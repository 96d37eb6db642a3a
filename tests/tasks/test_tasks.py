"""The task files: discovery, the one target definition (with the controllers' tolerance),
rewards, and that the registry, the ids and evaluate's table are read from them."""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vicsek_env.tasks as tasks_pkg
from vicsek_env import registry
from vicsek_env.control import ControlConfig, ControlledVicsek
from vicsek_env.core.neighbors import neighbor_lists
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import TARGET_TOL
from vicsek_env.tasks import ENV_IDS, TASKS, Snapshot, Task, get_task


def test_every_task_file_defines_a_task_and_its_ids_are_registered():
    assert list(TASKS) == ["order", "disorder", "spread", "turn", "disconnect"]
    assert set(registry.ENVS) == set(ENV_IDS)
    for task in TASKS.values():
        assert isinstance(task, Task) and task.ids and task.description
        assert task.baseline in task.baselines
        for e in task.ids:
            entry = registry.ENVS[e.id]
            assert entry.task == task.name and entry.kwargs["task"] == task.name
            for key, value in task.defaults.items():
                assert entry.kwargs.get(key) == value or key in e.overrides


def test_get_task_names_the_known_ones():
    assert get_task("spread").name == "spread"
    with pytest.raises(ValueError, match="order"):
        get_task("nosuch")


def test_adding_a_task_is_adding_a_file(tmp_path, monkeypatch):
    (tmp_path / "huddle.py").write_text(textwrap.dedent('''
        from vicsek_env.tasks.base import EnvId, Task

        def target(s):
            return s.phi >= 0.99

        def shared(s):
            return s.phi

        def local(s):
            return s.headings * 0.0

        TASK = Task(name="huddle", description="reach phi >= 0.99", target=target,
                    shared_reward=shared, local_reward=local, rank=9,
                    ids=(EnvId("huddle", "huddle: phi >= 0.99"),))
    '''))
    monkeypatch.setattr(tasks_pkg, "__path__", [*tasks_pkg.__path__, str(tmp_path)])
    found = tasks_pkg._discover()
    assert list(found)[-1] == "huddle" and found["huddle"].ids[0].id == "vicsek/huddle-v0"
    assert set(TASKS) <= set(found)


def _snap(headings, cfg, positions=None, radii=None, box=None):
    h = np.asarray(headings, float)[None]
    pos = None if positions is None else np.asarray(positions, float)[None]
    rad = None if radii is None else np.asarray(radii, float)[None]
    return Snapshot(h, cfg, positions=pos, radii=rad, box=box)


CFG = ControlConfig(alpha=0.4, eps=0.1, target_heading=1.0).resolved(VicsekParams(n=4))


@pytest.mark.parametrize("name, inside, outside", [
    ("order", [0.2, -0.2, 0.0, 0.1], [0.2 + 2 * TARGET_TOL, 0.0, 0.0, 0.0]),
    ("turn", [1.2, 0.8, 1.0, 1.0], [1.2 + 2 * TARGET_TOL, 1.0, 1.0, 1.0]),
    ("spread", [0.0, math.pi, 1.0, 2.0], [0.0, math.pi - 2 * TARGET_TOL, 1.0, 2.0]),
])
def test_closed_targets_hold_on_their_edge_with_the_tolerance(name, inside, outside):
    # The closed edge itself (and a rounding below TARGET_TOL past it) is inside.
    t = get_task(name)
    assert t.target(_snap(inside, CFG)).tolist() == [True]
    assert t.target(_snap(outside, CFG)).tolist() == [False]


def test_disorder_edge():
    t = get_task("disorder")
    # phi of the headings 0, pi/2, -pi, -pi/2 is 0; of 0, pi/2, -pi, pi/2 it is 1/2 (to
    # rounding): on the closed edge of S2_{1/2}, outside S2_{1/2 - 1e-8}.
    assert t.target(_snap([0, math.pi / 2, -math.pi, -math.pi / 2], CFG)).tolist() == [True]
    half = [0, math.pi / 2, -math.pi, math.pi / 2]
    assert t.target(_snap(half, CFG)).tolist() == [False]
    assert t.target(_snap(half, CFG.replace(eps=0.5))).tolist() == [True]
    assert t.target(_snap(half, CFG.replace(eps=0.5 - 1e-8))).tolist() == [False]


def test_disconnect_builds_the_lists_only_when_asked():
    pos = [[0, 0], [0.1, 0], [5, 5], [5.1, 5]]
    s = _snap([0.0] * 4, CFG, pos, [1.0] * 4, None)
    assert s._nb is None
    assert get_task("disconnect").target(s).tolist() == [True]
    assert s._nb is not None
    snap_no_pos = _snap([0.0] * 4, CFG)
    with pytest.raises(ValueError, match="neighbour lists"):
        get_task("disconnect").target(snap_no_pos)


@pytest.mark.parametrize("name", list(TASKS))
def test_rewards_have_the_shapes_and_ranges(name):
    rng = np.random.default_rng(0)
    B, n = 3, 12
    h = rng.uniform(-math.pi, math.pi, (B, n))
    pos = rng.uniform(0, 3, (B, n, 2))
    rad = np.ones((B, n))
    nb = neighbor_lists(pos, rad, 3.0)
    cfg = ControlConfig(task=name).resolved(VicsekParams(n=n))
    snap = Snapshot(h, cfg, nb)
    t = get_task(name)
    shared, local = t.reward("shared", snap), t.reward("local", snap)
    assert shared.shape == local.shape == (B, n)
    assert np.all(shared == shared[:, :1])
    assert np.all((local >= -1 - 1e-12) & (local <= 1 + 1e-12))
    with pytest.raises(ValueError, match="reward_scope"):
        t.reward("global", snap)


@pytest.mark.parametrize("name", list(TASKS))
def test_engine_target_is_the_task_files(name):
    params = VicsekParams(n=10)
    eng = ControlledVicsek(params, ControlConfig(task=name), batch=4)
    eng.reset(np.random.default_rng(1))
    snap = Snapshot.of_state(eng.state, params, eng.config)
    np.testing.assert_array_equal(eng.in_target(), get_task(name).target(snap))


def test_evaluate_table_comes_from_the_task_files():
    from agents.evaluate import DEFAULT_ENVS, DEFAULT_POLICIES, TASK_OF

    for task in TASKS.values():
        assert task.baseline in DEFAULT_POLICIES
        assert all(TASK_OF[p] == task.name for p in task.baselines)
    assert set(DEFAULT_ENVS) == {i for i, (_, e) in ENV_IDS.items() if e.evaluate}


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(allow_nan=False, width=64), min_size=1, max_size=6),
       st.integers(1, 9))
def test_shared_reward_is_each_copys_value_for_every_agent(values, n):
    """Task.reward("shared") is numpy's v[:, None].repeat(n, 1), bit for bit (the compiled
    ``core._kernels.fill_rows``), -0.0 and infinities included."""
    v = np.array(values)
    task = TASKS["order"]
    task_shared = dataclasses.replace(task, shared_reward=lambda s: v)
    snap = Snapshot(np.zeros((len(values), n)), None)
    got = task_shared.reward("shared", snap)
    want = v[:, None].repeat(n, axis=1)
    assert got.dtype == want.dtype and got.shape == want.shape
    assert got.tobytes() == want.tobytes()
