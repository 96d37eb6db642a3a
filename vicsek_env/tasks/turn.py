"""Turn: steer the ordered flock to heading psi = ``target_heading``: reach
{max_i |wrap(theta_i - psi)| <= alpha / 2} (`turn_1`; repeated, a vortex, `vortex_1`).

Start: headings uniform on [-alpha/2, alpha/2] (``start="ordered"``).
The uncontrolled flock keeps its heading near 0: ``zero`` and ``random`` reach the turned
band in no episode of 50 (`turn_1` needs at most 10 steps).
Horizon: turn-v0 keeps its original 500 steps; the ladder ids use 100 (the bound rounded up
to the next 100: over 500 steps ``random`` at n = 10 reached the band in 2% of episodes).
Rewards: shared mean_i cos(theta_i - psi); local cos(theta_i - psi).
"""

import math

import numpy as np

from vicsek_env.core.targets import turned_within
from vicsek_env.tasks.base import EnvId, Plotted, Snapshot, Task


def target(s: Snapshot):
    """The target set: (B,) bool."""
    return turned_within(s.headings, s.cfg.target_heading, s.cfg.alpha)


def shared_reward(s: Snapshot):
    """The shared reward of every copy: (B,)."""
    return np.cos(s.headings - s.cfg.target_heading).mean(axis=-1)


def local_reward(s: Snapshot):
    """Each agent's local reward: (B, n)."""
    return np.cos(s.headings - s.cfg.target_heading)


def mean_heading(s: Snapshot):
    """The flock's mean heading arg(sum_i e^{i theta_i}): (B,) in (-pi, pi]."""
    return np.arctan2(np.sin(s.headings).mean(axis=-1), np.cos(s.headings).mean(axis=-1))


def target_heading(cfg) -> float:
    """The plotted target: psi."""
    return cfg.target_heading


TASK = Task(
    name="turn",
    description="steer the ordered flock to heading target_heading",
    target=target,
    shared_reward=shared_reward,
    local_reward=local_reward,
    defaults={"start": "ordered", "target_heading": math.pi / 2},
    baseline="turn",
    baselines=("turn", "vortex"),
    rank=3,
    plotted=Plotted(label="mean heading (rad, unwrapped)", value=mean_heading,
                    target=target_heading, target_label="target heading psi",
                    lo=-math.pi, hi=math.pi, unwrap=True),
    ids=(
        EnvId("turn", "turn: steer the ordered flock to heading pi/2, System I, periodic, n=40",
              evaluate=True, level="medium"),
        EnvId("turn-small", "turn: steer the ordered flock to heading pi/2, n=10",
              {"n": 10, "max_steps": 100},
              level="small"),
        EnvId("turn-large", "turn: steer the ordered flock to heading pi/2, n=100",
              {"n": 100, "max_steps": 100},
              level="large"),
        EnvId("turn-quiet", "turn: steer the ordered flock to heading pi/2, small noise "
              "eta=0.2", {"eta": 0.2, "max_steps": 100}, level="quiet"),
    ),
)
