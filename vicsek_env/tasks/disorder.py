"""Disorder: reach S2_eps = {phi <= eps} from the ordered set S1_eta (`lem3` on the open
plane, `lem4` in the periodic box).

Start: a cohesive ordered flock (``start="flock"``): headings uniform on [-alpha/2, alpha/2],
positions uniform in a disc of diameter r around a uniform centre, so G(0) is complete. The
uncontrolled flock then stays together and ordered: ``zero`` and ``random`` reach S2_eps in
no episode of 50, while `lem3` / `lem4` reach it within their bound for every uncertainty.
Horizon: ``max_steps`` is the controller's bound rounded up to the next 100.
Rewards: shared 1 - phi(t+1); local 1 - the phi of N_i. ``disorder-bound-v2`` has the
probability-bound objective instead (``base.BOUND_OBJECTIVE``: 100 on reaching S2_eps, where
the episode ends, + 0.05 x each step's mean log P): `lem3` fixes delta = eta / 8, a policy
that reaches S2_eps sooner or with larger delta_i earns a larger Lemma `robust` bound.
Versions: v1 starts from the cohesive flock (``disorder-bound``: v2 ends on the target and
pays the bound only on success; v1's per-step rewards made the uncontrolled model the best
return); v0 (positions uniform on the box) let the
uncontrolled flock fall apart, and the zero policy reached S2_eps in 16% of episodes.
"""

from dataclasses import replace

from vicsek_env.control.rewards import local_order
from vicsek_env.core.targets import disordered_within
from vicsek_env.tasks.base import BOUND_OBJECTIVE, PHI, EnvId, Snapshot, Task

_OPEN = {"boundary": "open"}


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
    defaults={"start": "flock"},
    baseline="disorder",
    baselines=("disorder", "lem3", "lem4", "switch"),
    rank=1,
    plotted=replace(PHI, target=eps_of, target_label="target eps (S2_eps)"),
    ids=(
        EnvId("disorder", "disorder: reach S2_eps (phi <= eps) from a cohesive ordered flock, "
              "System I, open plane, n=40", {**_OPEN, "max_steps": 200}, version=1,
              evaluate=True, level="medium"),
        EnvId("disorder-small", "disorder: reach S2_eps from a flock, System I, open, n=10",
              {**_OPEN, "n": 10, "max_steps": 200}, version=1, level="small"),
        EnvId("disorder-large", "disorder: reach S2_eps from a flock, System I, open, n=100",
              {**_OPEN, "n": 100, "max_steps": 200}, version=1, level="large"),
        EnvId("disorder-quiet", "disorder: reach S2_eps from a flock, System I, open, small "
              "noise eta=0.2", {**_OPEN, "eta": 0.2, "max_steps": 400}, version=1,
              level="quiet"),
        EnvId("disorder-II", "disorder: reach S2_eps from a flock, System II, open plane",
              {**_OPEN, "system": "II", "max_steps": 200}, version=1),
        EnvId("disorder-bound", "disorder with the probability bound as the objective: adaptive "
              "delta, 100 on reaching S2_eps (the episode ends there) + 0.05 x each step's "
              "mean_i log P(xi_i in [u_i +- delta_i]), open plane, n=40",
              {**_OPEN, **BOUND_OBJECTIVE, "max_steps": 200}, version=2),
        EnvId("disorder-periodic", "disorder: reach S2_eps from a flock, System I, periodic "
              "L=10", {"L": 10.0, "max_steps": 1500}, version=1, evaluate=True),
    ),
    retired={
        f"vicsek/{name}-v0": f"vicsek/{name}-v0 is retired: its start (positions uniform on "
        f"the box) let the uncontrolled flock fall apart and reach S2_eps by itself; use "
        f"vicsek/{name}-v1 (a cohesive flock)"
        for name in ("disorder", "disorder-II", "disorder-periodic")
    } | {"vicsek/disorder-bound-v1": "vicsek/disorder-bound-v1 is retired: its per-step "
         "reward (1 - phi + 0.1 log P, bonus 5, no end on the target) paid the uncontrolled "
         "model more than the paper's controller; use vicsek/disorder-bound-v2 (the bound, "
         "paid on reaching the target)"},
)
