"""Disconnect: make G(t) not weakly connected (`result_2` on the open plane, `result_4` in the
periodic box keep two halves apart for T steps), from the ordered set S1_eta.

Start: headings uniform on [-alpha/2, alpha/2] (``start="ordered"``).
Rewards: shared 1 if G(t+1) is not weakly connected, else 0; local 1 - |C_i| / n, C_i the
weak component of agent i.
"""

from collections import deque

from vicsek_env.core.graph import (
    block_adjacency,
    component_sizes,
    components_per_copy,
    disconnected,
    n_components,
)
from vicsek_env.tasks.base import EnvId, Plotted, Snapshot, Task

#: The window of the joint-connectivity curve: `result_2` / `result_4`'s default T.
WINDOW = 50


def target(s: Snapshot):
    """The target set: (B,) bool."""
    return disconnected(s.nb)


def shared_reward(s: Snapshot):
    """The shared reward of every copy: (B,)."""
    return disconnected(s.nb).astype(float)


def local_reward(s: Snapshot):
    """Each agent's local reward: (B, n)."""
    return 1.0 - component_sizes(s.nb) / s.n


def n_weak_components(s: Snapshot):
    """Number of weakly connected components of G(t): (B,)."""
    return n_components(s.nb).astype(float)


class JointComponents:
    """Per episode: the number of weak components of the union of G over the last W + 1
    steps (1: jointly weakly connected over the window), a running sum of the adjacencies."""

    def __init__(self, W: int) -> None:
        self.W, self.window, self.total = W, deque(), None

    def __call__(self, s: Snapshot):
        A = block_adjacency(s.nb).astype(int)
        self.window.append(A)
        self.total = A if self.total is None else self.total + A
        if len(self.window) > self.W + 1:
            self.total = self.total - self.window.popleft()
        U = self.total.copy()
        U.eliminate_zeros()
        return components_per_copy(U, s.B, s.n).astype(float)


def _one(cfg) -> float:
    return 1.0


def _window(cfg):
    return (WINDOW, f"components of the union of G over the last {WINDOW + 1} steps",
            lambda: JointComponents(WINDOW))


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
    plotted=Plotted(label="weakly connected components of G(t)", value=n_weak_components,
                    target=_one, target_label="1 component: connected (the target is > 1)",
                    lo=0.0, hi=None, integer=True, window=_window),
    ids=(
        EnvId("disconnect", "disconnect: make G(t) not weakly connected from S1_eta, System I, "
              "periodic", evaluate=True),
    ),
)
