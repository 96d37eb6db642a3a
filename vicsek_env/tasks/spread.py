"""Spread: reach (S3_pi)^c = {d_theta >= pi} (`lem3_new` on the open plane, `lem4_new` in the
periodic box), from the ordered set S1_eta.

Start: a cohesive ordered flock (``start="flock"``): headings uniform on [-alpha/2, alpha/2],
positions uniform in a disc of diameter r, so G(0) is complete. Aligned, the flock averages
its noise away and its covering arc stays near 2 delta: ``zero`` and ``random`` reach
d_theta >= pi in at most 5% of episodes within ``max_steps``.
Horizon: ``max_steps`` is the controller's bound rounded up to the next 100.
Rewards: shared min(d_theta(t+1) / pi, 1); local the same on N_i. ``spread-bound-v2`` has the
probability-bound objective instead (``base.BOUND_OBJECTIVE``: 100 on reaching d_theta >= pi,
where the episode ends, + 0.05 x each step's mean log P; `lem3_new` fixes delta = eta / 8).
Versions: v1 starts from the cohesive flock (``spread-bound``: v2 ends on the target and pays
the bound only on success; v1's per-step rewards made the uncontrolled model the best
return); from v0's start (positions uniform on the box)
the flock fell apart, each heading diffused on its own and ``zero`` reached the target in
every episode, in ~78 steps against 546 for `lem3_new`.
"""

import math

import numpy as np

from vicsek_env.control.rewards import local_covering_arc
from vicsek_env.core.targets import spread_at_least
from vicsek_env.tasks.base import BOUND_OBJECTIVE, EnvId, Plotted, Snapshot, Task

_OPEN = {"boundary": "open"}


def target(s: Snapshot):
    """The target set: (B,) bool."""
    return spread_at_least(s.d_theta, math.pi)


def shared_reward(s: Snapshot):
    """The shared reward of every copy: (B,)."""
    return np.minimum(s.d_theta / math.pi, 1.0)


def local_reward(s: Snapshot):
    """Each agent's local reward: (B, n)."""
    return np.minimum(local_covering_arc(s.headings, s.nb) / math.pi, 1.0)


def d_theta(s: Snapshot):
    """The plotted quantity: d_theta, (B,)."""
    return s.d_theta


def pi(cfg) -> float:
    """The plotted target: pi."""
    return math.pi


TASK = Task(
    name="spread",
    description="reach d_theta >= pi from S1_eta",
    target=target,
    shared_reward=shared_reward,
    local_reward=local_reward,
    defaults={"start": "flock"},
    baseline="spread",
    baselines=("spread", "lem3_new", "lem4_new"),
    rank=2,
    plotted=Plotted(label="d_theta(t), covering arc of the headings (rad)",
                    value=d_theta, target=pi,
                    target_label="target pi", hi=2 * math.pi),
    ids=(
        EnvId("spread", "spread: reach d_theta >= pi from a cohesive ordered flock, System I, "
              "open plane, n=40", {**_OPEN, "max_steps": 600}, version=1, evaluate=True,
              level="medium"),
        EnvId("spread-small", "spread: reach d_theta >= pi from a flock, System I, open, n=10",
              {**_OPEN, "n": 10, "max_steps": 600}, version=1, level="small"),
        EnvId("spread-large", "spread: reach d_theta >= pi from a flock, System I, open, n=100",
              {**_OPEN, "n": 100, "max_steps": 600}, version=1, level="large"),
        EnvId("spread-quiet", "spread: reach d_theta >= pi from a flock, System I, open, small "
              "noise eta=0.2", {**_OPEN, "eta": 0.2, "max_steps": 1400}, version=1,
              level="quiet"),
        EnvId("spread-bound", "spread with the probability bound as the objective: adaptive "
              "delta, 100 on reaching d_theta >= pi (the episode ends there) + 0.05 x each step's "
              "mean_i log P(xi_i in [u_i +- delta_i]), open plane, n=40",
              {**_OPEN, **BOUND_OBJECTIVE, "max_steps": 600}, version=2),
        EnvId("spread-periodic", "spread: reach d_theta >= pi from a flock, System I, periodic "
              "L=5", {"max_steps": 900}, version=1, evaluate=True),
    ),
    retired={
        f"vicsek/{name}-v0": f"vicsek/{name}-v0 is retired: from its start (positions uniform "
        f"on the box) the uncontrolled model reached d_theta >= pi by itself; use "
        f"vicsek/{name}-v1 (a cohesive flock)"
        for name in ("spread", "spread-periodic")
    } | {"vicsek/spread-bound-v1": "vicsek/spread-bound-v1 is retired: its per-step reward "
         "(min(d_theta / pi, 1) + 0.1 log P, bonus 5, no end on the target) paid the "
         "uncontrolled model more than the paper's controller; use vicsek/spread-bound-v2 "
         "(the bound, paid on reaching the target)"},
)
