"""Does a benchmark id need control? The rates behind the benchmark's claim, per env id.

For an id (its start distribution, horizon ``max_steps`` and task target, from the registry),
``rates(env_id, policy, episodes)`` runs ``episodes`` episodes of ``policy`` through the
control engine (``agents.rollout.policy_engine``: the one path every policy acts by) under
uniform uncertainty b ~ U[-delta_i, delta_i] and returns the fraction that reach the task's
target set at some step within the horizon (``engine.reached``: the one success definition
of the env infos, the VecEnv infos, the training logs and ``vicsek evaluate``), with the
latest first-hit step among them.

The claim every id marked ``benchmark`` in its task file makes, checked by
``tests/tasks/test_need_control.py`` and printed by ``scripts/check_tasks.py``:

* ``zero`` (u = 0, delta = eta: the uncontrolled noisy model) and ``random`` reach the target
  in at most ``MAX_UNCONTROLLED`` = 5% of episodes within ``max_steps``;
* the task's controller (``Task.baseline``) reaches it in every episode, within its lemma's
  bound, and that bound is at most ``max_steps``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import agents
from agents.rollout import drive, policy_engine
from vicsek_env.registry import ENVS, resolve
from vicsek_env.tasks import get_task

__all__ = ["Rates", "rates", "benchmark_ids", "controller", "MAX_UNCONTROLLED"]

#: The most the uncontrolled and random policies may reach the target of a benchmark id.
MAX_UNCONTROLLED = 0.05


@dataclass(frozen=True)
class Rates:
    """One (policy, id) over ``episodes`` episodes: ``success`` (fraction reaching the target
    within ``horizon``), ``last_hit`` (the latest first-hit step among them, -1 if none),
    ``bound`` (the policy's lemma bound, None without one)."""

    env_id: str
    policy: str
    episodes: int
    horizon: int
    success: float
    last_hit: int
    bound: int | None


def benchmark_ids() -> list[str]:
    """Every registered id its task file marks ``benchmark`` (all but the paper's `sim`
    reproductions)."""
    return [i for i, e in ENVS.items() if e.benchmark]


def controller(env_id: str) -> str:
    """The ``agents.make`` name of the paper's controller for ``env_id``'s task."""
    name = get_task(ENVS[env_id].task).baseline
    if name is None:
        raise ValueError(f"{env_id}: its task names no baseline controller")
    return name


def rates(env_id: str, policy: str, episodes: int = 50, seed: int = 0) -> Rates:
    """Run ``episodes`` episodes of ``policy`` (an ``agents.make`` name) on ``env_id`` at its
    defaults, from the id's start distribution drawn by ``default_rng(seed)``."""
    params, cfg = resolve(env_id)
    pol = agents.make(policy)
    engine = policy_engine(pol, params, episodes, "uniform", config=cfg)
    rng = np.random.default_rng(seed)
    engine.reset(rng)
    drive(pol, engine, rng, cfg.max_steps)
    bound = pol.bound(params)  # after the reset: a picking policy (lem3 / lem4) has chosen
    hits = engine.first_hit[engine.reached]
    return Rates(env_id, policy, episodes, cfg.max_steps, float(engine.reached.mean()),
                 int(hits.max()) if hits.size else -1, bound)
