"""Disconnect: make G(t) not weakly connected (`result_2` on the open plane, `result_4` in the
periodic box keep two halves apart for T steps), from the ordered set S1_eta.

Start: headings uniform on [-alpha/2, alpha/2] (``start="ordered"``).
Rewards: shared 1 if G(t+1) is not weakly connected, else 0; local 1 - |C_i| / n, C_i the
weak component of agent i.
"""

from vicsek_env.core.graph import component_sizes, disconnected
from vicsek_env.tasks.base import EnvId, Snapshot, Task


def target(s: Snapshot):
    """The target set: (B,) bool."""
    return disconnected(s.nb)


def shared_reward(s: Snapshot):
    """The shared reward of every copy: (B,)."""
    return disconnected(s.nb).astype(float)


def local_reward(s: Snapshot):
    """Each agent's local reward: (B, n)."""
    return 1.0 - component_sizes(s.nb) / s.n


TASK = Task(
    name="disconnect",
    description="make G(t) not weakly connected from S1_eta",
    target=target,
    shared_reward=shared_reward,
    local_reward=local_reward,
    defaults={"start": "ordered"},
    baseline="disconnect",
    baselines=("disconnect", "result_2", "result_4"),
    rank=4,
    ids=(
        EnvId("disconnect", "disconnect: make G(t) not weakly connected from S1_eta, System I, "
              "periodic", evaluate=True),
    ),
)
