"""Spread: reach (S3_pi)^c = {d_theta >= pi} (`lem3_new` on the open plane, `lem4_new` in the
periodic box), from the ordered set S1_eta.

Start: headings uniform on [-alpha/2, alpha/2] (``start="ordered"``).
Rewards: shared min(d_theta(t+1) / pi, 1); local the same on N_i.
"""

import math

import numpy as np

from vicsek_env.control.rewards import local_covering_arc
from vicsek_env.core.targets import spread_at_least
from vicsek_env.tasks.base import EnvId, Plotted, Snapshot, Task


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
    defaults={"start": "ordered"},
    baseline="spread",
    baselines=("spread", "lem3_new", "lem4_new"),
    rank=2,
    plotted=Plotted(label="d_theta(t), covering arc of the headings (rad)",
                    value=d_theta, target=pi,
                    target_label="target pi", hi=2 * math.pi),
    ids=(
        EnvId("spread", "spread: reach d_theta >= pi from S1_eta, System I, open plane",
              {"boundary": "open"}, evaluate=True),
        EnvId("spread-periodic", "spread: reach d_theta >= pi from S1_eta, System I, periodic L=5",
              evaluate=True),
    ),
)
