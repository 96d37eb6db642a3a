"""Order: reach S1_alpha = {max_i |theta_i| <= alpha / 2} (`lem1` for System II, `lem1_2` for
System I), from the params' random start (headings uniform on [-pi, pi)).

Start: positions uniform on [0, L)^2, headings uniform on [-pi, pi) (``start="params"``).
The uncontrolled flock orders around a random heading, so it is almost never inside the band
around heading 0: ``zero`` and ``random`` reach S1_alpha in no episode of 50.
Noise: System I ids use eta = 1.6, since `lem1_2` needs eta > pi/2 - pi/n (1.49 at n = 40;
below 1.571 for every n); System II (`lem1`) works for every eta.
Horizon: ``max_steps`` = 100 for the v1 ids (the controllers' bound, <= 31, rounded up to the
next 100; over 500 steps the ``random`` policy at n = 10 reached the band in 8% of episodes);
order-II-v0 keeps its original 500.
Rewards: shared phi(t+1); local the phi of agent i's neighbourhood N_i.
Versions: v1 (System I ids) raised eta from 0.5 to 1.6: at 0.5 no lemma controller was
admissible. Also registers the paper's Section `sim` settings (Figs 1-3) as order ids
(``benchmark=False``: reproductions, eta = 0.6 admits no System I controller).
"""

import math

from vicsek_env.control.rewards import local_order
from vicsek_env.core.params import PAPER_SIM, UniformRadius
from vicsek_env.core.targets import ordered_within
from vicsek_env.tasks.base import EnvId, Plotted, Snapshot, Task

_HETERO = UniformRadius(0.0, 2.0)
#: System I ids: eta above pi/2 - pi/n for every n, so that `lem1_2` is admissible.
_SYS_I = {"eta": 1.6, "max_steps": 100}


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
              "L=5, n=40, eta=1.6", dict(_SYS_I), version=1, evaluate=True, level="medium"),
        EnvId("order-small", "order: reach S1_alpha, System I, n=10, eta=1.6",
              {**_SYS_I, "n": 10}, version=1, level="small"),
        EnvId("order-large", "order: reach S1_alpha, System I, n=100, eta=1.6",
              {**_SYS_I, "n": 100}, version=1, level="large"),
        EnvId("order-quiet", "order: reach S1_alpha, System II (System I needs eta > 1.49), "
              "small noise eta=0.2", {"system": "II", "eta": 0.2, "max_steps": 100}, version=1,
              level="quiet"),
        EnvId("order-II", "order: reach S1_alpha, System II (linear mean, `model2`), periodic, "
              "eta=0.5", {"system": "II"}, evaluate=True),
        EnvId("order-open", "order: reach S1_alpha, System I, open plane, eta=1.6",
              {**_SYS_I, "boundary": "open"}, version=1),
        EnvId("order-hetero", "order: reach S1_alpha, System I, periodic, radii r_i ~ U[0, 2], "
              "eta=1.6", {**_SYS_I, "radius": _HETERO}, version=1),
        EnvId("order-leader", "order: reach S1_alpha, System I, periodic, everybody follows "
              "agent_0, eta=1.6", {**_SYS_I, "leader": 0}, version=1),
        EnvId("sim", "the paper's `sim` setting (Fig 1): System I, L=5, v=0.01, r=1, eta=0.6, "
              "n=40", dict(PAPER_SIM), benchmark=False),
        EnvId("sim-II", "the paper's `sim` setting (Fig 2): System II, L=5, v=0.01, r=1, "
              "eta=0.6", {**PAPER_SIM, "system": "II"}, benchmark=False),
        EnvId("sim-hetero", "the paper's `sim` setting (Fig 3): System I, r_i ~ U[0, 2], "
              "eta=0.6", {**PAPER_SIM, "radius": _HETERO}, benchmark=False),
    ),
    retired={
        f"vicsek/{name}-v0": f"vicsek/{name}-v0 is retired: at its eta = 0.5 no System I "
        f"order controller is admissible (`lem1_2` needs eta > pi/2 - pi/n); use "
        f"vicsek/{name}-v1 (eta = 1.6)"
        for name in ("order", "order-open", "order-hetero", "order-leader")
    },
)
