"""Disconnect: make G(t) not weakly connected (`result_2` on the open plane, `result_4` in the
periodic box keep two halves apart for T steps), from the ordered set S1_eta.

Start: a cohesive ordered flock (``start="flock"``): headings uniform on [-alpha/2, alpha/2],
positions uniform in a disc of diameter r, so G(0) is complete (connected). The uncontrolled
flock stays aligned and together: ``zero`` and ``random`` disconnect it in at most 5% of
episodes within ``max_steps``.
Horizon: ``max_steps`` is the controller's bound rounded up to the next 100.
Rewards: shared 1 if G(t+1) is not weakly connected, else 0; local 1 - |C_i| / n, C_i the
weak component of agent i.
Versions: v1 starts from the connected flock; v0 (positions uniform on the box) started
already disconnected in about half of all resets.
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
    defaults={"start": "flock", "max_steps": 1100},
    baseline="disconnect",
    baselines=("disconnect", "result_2", "result_4"),
    rank=4,
    plotted=Plotted(label="weakly connected components of G(t)", value=n_weak_components,
                    target=_one, target_label="1 component: connected (the target is > 1)",
                    lo=0.0, hi=None, integer=True, window=_window),
    ids=(
        EnvId("disconnect", "disconnect: make G(t) not weakly connected from a connected "
              "ordered flock, System I, periodic L=5, n=40", version=1, evaluate=True,
              level="medium"),
        EnvId("disconnect-small", "disconnect: make G(t) not weakly connected from a flock, "
              "periodic, n=10", {"n": 10}, version=1, level="small"),
        EnvId("disconnect-large", "disconnect: make G(t) not weakly connected from a flock, "
              "periodic, n=100", {"n": 100}, version=1, level="large"),
        EnvId("disconnect-quiet", "disconnect: make G(t) not weakly connected from a flock, "
              "periodic, small noise eta=0.2", {"eta": 0.2, "max_steps": 2600}, version=1,
              level="quiet"),
    ),
    retired={"vicsek/disconnect-v0": "vicsek/disconnect-v0 is retired: its start (positions "
             "uniform on the box) was already disconnected in about half of all resets; use "
             "vicsek/disconnect-v1 (a connected flock)"},
)
