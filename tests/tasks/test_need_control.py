"""Every benchmark id needs control: ``zero`` and ``random`` reach its target in at most 5% of
episodes within the horizon, the task's controller in all of them, within its lemma's bound
<= max_steps (``agents.need_control``). The main id of each task (ladder level "medium") over
50 episodes, the other ids over 20 (``scripts/check_tasks.py`` prints every id over 50)."""

import numpy as np
import pytest

from agents.need_control import MAX_UNCONTROLLED, benchmark_ids, controller, rates
from vicsek_env.control.engine import ControlledVicsek
from vicsek_env.core.neighbors import neighbor_lists
from vicsek_env.registry import ENVS, RETIRED, make, resolve
from vicsek_env.tasks import TASKS
from vicsek_env.tasks.base import LEVELS


def _episodes(env_id: str) -> int:
    return 50 if ENVS[env_id].level == "medium" else 20


@pytest.mark.parametrize("env_id", benchmark_ids())
def test_id_needs_control(env_id):
    n = _episodes(env_id)
    for policy in ("zero", "random"):
        r = rates(env_id, policy, n, seed=1)
        assert r.success <= MAX_UNCONTROLLED, (env_id, policy, r)
    c = rates(env_id, controller(env_id), n, seed=1)
    assert c.success == 1.0, c
    assert c.bound is not None and 0 <= c.last_hit <= c.bound <= c.horizon, c


def test_every_task_has_the_ladder_and_main_ids_are_benchmarks():
    for task in TASKS.values():
        levels = {e.level for e in task.ids if e.level is not None}
        assert levels == set(LEVELS), (task.name, levels)
        main = [e for e in task.ids if e.level == "medium"]
        assert len(main) == 1 and main[0].benchmark and main[0].evaluate
        sizes = {e.level: resolve(e.id)[0].n for e in task.ids if e.level in LEVELS}
        assert sizes["small"] < sizes["medium"] < sizes["large"]
        etas = {e.level: resolve(e.id)[0].eta for e in task.ids if e.level in LEVELS}
        assert etas["quiet"] < etas["medium"]
    assert {i for i, e in ENVS.items() if not e.benchmark} == {
        "vicsek/sim-v0", "vicsek/sim-II-v0", "vicsek/sim-hetero-v0"}


@pytest.mark.parametrize("old", sorted(RETIRED))
def test_retired_ids_name_their_successor(old):
    new = old[:-1] + str(int(old[-1]) + 1)  # the next version
    assert new in ENVS and old not in ENVS
    with pytest.raises(ValueError, match=new):
        make(old)


@pytest.mark.parametrize("env_id", ["vicsek/disorder-v1", "vicsek/spread-periodic-v1",
                                    "vicsek/disconnect-large-v1"])
def test_flock_start_is_ordered_and_complete(env_id):
    params, cfg = resolve(env_id)
    assert cfg.start == "flock"
    eng = ControlledVicsek(params, cfg, batch=8, observe=False)
    eng.reset(np.random.default_rng(3))
    s = eng.state
    assert np.abs(s.headings).max() <= eng.config.alpha / 2
    nb = neighbor_lists(s.positions, s.radii, params.box)
    assert (np.diff(nb.indptr) == params.n).all()  # lists hold i itself: G(0) complete
    assert not eng.reached.any() and (eng.first_hit == -1).all()


def test_reached_is_kept_after_leaving_the_target():
    # phi <= eps reached mid-episode, then left: success stays, the current test does not
    params, cfg = resolve("vicsek/disorder-v1", n=4, eps=0.3)
    eng = ControlledVicsek(params, cfg, batch=1, observe=False)
    eng.reset(np.random.default_rng(0))
    spread = np.array([[0.0, np.pi / 2, -np.pi, -np.pi / 2]])  # phi = 0
    from vicsek_env.core.dynamics import VicsekState

    eng.set_state(VicsekState(eng.state.positions, spread, eng.state.radii))
    assert eng.reached.all() and eng.first_hit[0] == 0
    eng.set_state(VicsekState(eng.state.positions, np.zeros((1, 4)), eng.state.radii))
    assert not eng.reached.any()  # a new start clears it
