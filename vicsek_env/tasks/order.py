"""Order: reach S1_alpha = {max_i |theta_i| <= alpha / 2} (`lem1` for System II, `lem1_2` for
System I), from the params' random start (headings uniform on [-pi, pi)).

Rewards: shared phi(t+1); local the phi of agent i's neighbourhood N_i.
Also registers the paper's Section `sim` settings (Figs 1-3) as order ids.
"""

import math

from vicsek_env.control.rewards import local_order
from vicsek_env.core.params import PAPER_SIM, UniformRadius
from vicsek_env.core.targets import ordered_within
from vicsek_env.tasks.base import EnvId, Plotted, Snapshot, Task

_HETERO = UniformRadius(0.0, 2.0)


def target(s: Snapshot):
    """The target set: (B,) bool."""
    return ordered_within(s.max_abs, s.cfg.alpha)


def shared_reward(s: Snapshot):
    """The shared reward of every copy: (B,)."""
    return s.phi


def local_reward(s: Snapshot):
    """Each agent's local reward: (B, n)."""
    return local_order(s.headings, s.nb)


def max_abs(s: Snapshot):
    """The plotted quantity: max_i |theta_i|, (B,)."""
    return s.max_abs


def half_alpha(cfg) -> float:
    """The plotted target: alpha / 2."""
    return cfg.alpha / 2


TASK = Task(
    name="order",
    description="reach S1_alpha (all |theta_i| <= alpha/2)",
    target=target,
    shared_reward=shared_reward,
    local_reward=local_reward,
    defaults={"start": "params"},
    baseline="order",
    baselines=("order", "lem1", "lem1_2", "bifurcate_merge"),
    rank=0,
    plotted=Plotted(label="max_i |theta_i(t)| (rad)", value=max_abs,
                    target=half_alpha, target_label="target alpha/2 (S1_alpha)",
                    hi=math.pi),
    ids=(
        EnvId("order", "order: reach S1_alpha (all |theta_i| <= alpha/2), System I, periodic "
              "L=5, n=40"),
        EnvId("order-II", "order: reach S1_alpha, System II (linear mean, `model2`), periodic",
              {"system": "II"}, evaluate=True),
        EnvId("order-open", "order: reach S1_alpha, System I, open plane", {"boundary": "open"}),
        EnvId("order-hetero", "order: reach S1_alpha, System I, periodic, radii r_i ~ U[0, 2]",
              {"radius": _HETERO}),
        EnvId("order-leader", "order: reach S1_alpha, System I, periodic, everybody follows "
              "agent_0", {"leader": 0}),
        EnvId("sim", "the paper's `sim` setting (Fig 1): System I, L=5, v=0.01, r=1, eta=0.6, "
              "n=40", dict(PAPER_SIM)),
        EnvId("sim-II", "the paper's `sim` setting (Fig 2): System II, L=5, v=0.01, r=1, "
              "eta=0.6", {**PAPER_SIM, "system": "II"}),
        EnvId("sim-hetero", "the paper's `sim` setting (Fig 3): System I, r_i ~ U[0, 2], "
              "eta=0.6", {**PAPER_SIM, "radius": _HETERO}),
    ),
)
