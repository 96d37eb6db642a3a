"""Disorder: reach S2_eps = {phi <= eps} from the ordered set S1_eta (`lem3` on the open
plane, `lem4` in the periodic box).

Start: positions from the params, headings uniform on [-alpha/2, alpha/2] (``start="ordered"``).
Rewards: shared 1 - phi(t+1); local 1 - the phi of N_i.
"""

from dataclasses import replace

from vicsek_env.control.rewards import local_order
from vicsek_env.core.targets import disordered_within
from vicsek_env.tasks.base import PHI, EnvId, Snapshot, Task


def target(s: Snapshot):
    """The target set: (B,) bool."""
    return disordered_within(s.phi, s.cfg.eps)


def shared_reward(s: Snapshot):
    """The shared reward of every copy: (B,)."""
    return 1.0 - s.phi


def local_reward(s: Snapshot):
    """Each agent's local reward: (B, n)."""
    return 1.0 - local_order(s.headings, s.nb)


def eps_of(cfg) -> float:
    """The plotted target: eps."""
    return cfg.eps


TASK = Task(
    name="disorder",
    description="reach S2_eps (phi <= eps) from S1_eta",
    target=target,
    shared_reward=shared_reward,
    local_reward=local_reward,
    defaults={"start": "ordered"},
    baseline="disorder",
    baselines=("disorder", "lem3", "lem4", "switch"),
    rank=1,
    plotted=replace(PHI, target=eps_of, target_label="target eps (S2_eps)"),
    ids=(
        EnvId("disorder", "disorder: reach S2_eps (phi <= eps) from S1_eta, System I, open plane",
              {"boundary": "open"}, evaluate=True),
        EnvId("disorder-II", "disorder: reach S2_eps from S1_eta, System II, open plane",
              {"boundary": "open", "system": "II"}),
        EnvId("disorder-periodic", "disorder: reach S2_eps from S1_eta, System I, periodic L=10",
              {"L": 10.0}, evaluate=True),
    ),
)
