"""What a task file defines (``Task``, ``EnvId``) and what its functions see (``Snapshot``).

A task is one file of this package with a module-level ``TASK = Task(...)``: its target set,
its shared and local rewards, the start distribution and default parameters of its ids, its
description, the ids it registers and the baseline policies the paper proves for it. The
registry, the Gymnasium and PettingZoo ids, ``vicsek envs`` and ``vicsek evaluate``'s
task-to-policy table are all read from these files: adding a task is adding a file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from vicsek_env.core._kernels import fill_rows
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.metrics import covering_arc, order_parameter
from vicsek_env.core.neighbors import Neighbors, neighbor_lists
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import max_abs_heading

__all__ = ["Task", "EnvId", "Snapshot", "Plotted", "PHI", "LEVELS", "BOUND_OBJECTIVE"]


class Snapshot:
    """One state as the task functions see it: headings (B, n), the resolved ``ControlConfig``
    and, computed on first use unless given, phi (B,), d_theta (B,), max_i |theta_i| (B,) and
    the neighbour lists (from ``build()`` when given: the engine's own traversal; else from
    positions, radii and the box)."""

    def __init__(self, headings: np.ndarray, cfg, nb: Neighbors | None = None, *,
                 phi: np.ndarray | None = None, d_theta: np.ndarray | None = None,
                 max_abs: np.ndarray | None = None, positions: np.ndarray | None = None,
                 radii: np.ndarray | None = None, box: float | None = None,
                 build: Callable[[], Neighbors] | None = None) -> None:
        self.headings = headings
        self.cfg = cfg
        self._nb = nb
        self._positions, self._radii, self._box = positions, radii, box
        self._build = build
        # Given values pre-seed the cached properties.
        if phi is not None:
            self.__dict__["phi"] = phi
        if d_theta is not None:
            self.__dict__["d_theta"] = d_theta
        if max_abs is not None:
            self.__dict__["max_abs"] = max_abs

    @classmethod
    def of_state(cls, state: VicsekState, params: VicsekParams, cfg) -> Snapshot:
        """A snapshot of ``state`` whose neighbour lists are built only if a function asks."""
        return cls(state.headings, cfg, positions=state.positions, radii=state.radii,
                   box=params.box)

    @property
    def B(self) -> int:
        return self.headings.shape[0]

    @property
    def n(self) -> int:
        return self.headings.shape[1]

    @cached_property
    def phi(self) -> np.ndarray:
        return order_parameter(self.headings)

    @cached_property
    def d_theta(self) -> np.ndarray:
        return covering_arc(self.headings)

    @cached_property
    def max_abs(self) -> np.ndarray:
        return max_abs_heading(self.headings)

    @property
    def nb(self) -> Neighbors:
        if self._nb is None and self._build is not None:
            self._nb = self._build()
        if self._nb is None:
            if self._positions is None:
                raise ValueError("this task needs the neighbour lists: build the Snapshot "
                                 "with nb=..., or with positions and radii")
            self._nb = neighbor_lists(self._positions, self._radii, self._box)
        return self._nb


#: The probability-bound objective of the ``-bound`` ids (disorder, spread, v2): adaptive
#: delta, normalised actions, the episode ends on the step the target is first reached
#: (``terminate_on_target``), and each agent's reward is ``target_bonus`` = 100 on that step
#: plus ``bound_weight`` = 0.05 times each step's mean over agents of
#: log P(xi_i in [u_i - delta_i, u_i + delta_i]) (the Lemma `robust` factor of the step). The
#: undiscounted return is 100 (if reached) + 0.05 / n * log_path_prob up to the first hit:
#: the objective is the bound itself, paid only on success. ``reward_weight`` = 0 drops the
#: task's per-step reward: with the episode ending on the target, a positive per-step reward
#: pays for staying just outside it. The bonus outweighs the bound of the paper's
#: controllers (`lem3`: 0.05 x 138 x ln 8 = 14; `lem3_new`: 57), so reaching the target
#: always beats the uncontrolled model (delta_i = eta: return 0). (A wider delta_i leaves less
#: room for the control u_i, |u_i| <= eta - delta_i.)
#: v1 (retired) kept the task's reward, a bonus of 5 and bound_weight 0.1 without termination:
#: its bound term of the paper's own controllers cost more than the bonus paid, so the
#: uncontrolled model had the larger return.
BOUND_OBJECTIVE = {"action_mode": "adaptive", "action_scale": "normalized",
                   "reward_weight": 0.0, "target_bonus": 100.0, "bound_weight": 0.05,
                   "terminate_on_target": True}

#: The difficulty ladder of every task: n = 10, 40 (the task's main id), 100, and small noise.
LEVELS = ("small", "medium", "large", "quiet")


@dataclass(frozen=True)
class EnvId:
    """One registered id ``vicsek/<name>-v<version>``: its description and the overrides of
    the task's defaults. ``evaluate``: part of ``vicsek evaluate``'s default set.
    ``level``: its rung of the difficulty ladder (``LEVELS``), None for a variant (another
    system, boundary, radii or weights). ``benchmark``: a benchmark id, one that needs
    control (the uncontrolled ``zero`` and the ``random`` policy reach the target in at most
    5% of episodes within ``max_steps``, the task's controller in all of them, within its
    lemma's bound <= ``max_steps``; ``tests/tasks/test_need_control.py`` checks it); False for
    the paper's simulation settings, kept for reproduction (no lemma is admissible there)."""

    name: str
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)
    version: int = 0
    evaluate: bool = False
    level: str | None = None
    benchmark: bool = True

    def __post_init__(self) -> None:
        if self.level is not None and self.level not in LEVELS:
            raise ValueError(f"EnvId.level = {self.level!r} is invalid: must be one of "
                             f"{LEVELS} or None")

    @property
    def id(self) -> str:
        return f"vicsek/{self.name}-v{self.version}"


@dataclass(frozen=True)
class Plotted:
    """The quantity a task's pictures plot (``vicsek evaluate``'s figures, the episode gauge).

    ``value(snapshot) -> (B,)`` float; ``label`` names it with its unit; ``target(cfg)`` the
    value of its target line (``cfg`` the resolved ``ControlConfig``) and ``target_label`` that
    line's legend entry; ``lo``, ``hi`` the range of the axis and the gauge (``hi`` may be a
    function of cfg, or None: n, for counts); ``integer``: a count. ``unwrap``: the series is an angle, unwrapped along time before plotting
    (the turn task's mean heading). ``window``: when set, ``window(cfg) -> (W, label,
    factory)`` with ``factory()`` a fresh per-episode accumulator ``push(snapshot) -> (B,)``
    (a quantity over the last W + 1 steps, e.g. the disconnect task's joint connectivity)."""

    label: str
    value: Callable[[Snapshot], np.ndarray]
    target: Callable[[Any], float]
    target_label: str
    lo: float = 0.0
    hi: float | None | Callable[[Any], float] = 1.0
    unwrap: bool = False
    integer: bool = False
    window: Callable[[Any], tuple[int, str, Callable[[], Callable[[Snapshot], np.ndarray]]]] \
        | None = None

    def top(self, cfg, n: int | None = None) -> float:
        """The upper end of the axis for ``cfg`` (n: the number of agents, for counts)."""
        hi = self.hi(cfg) if callable(self.hi) else self.hi
        return float(n if (hi is None and n is not None) else hi)


def _phi(s: Snapshot) -> np.ndarray:
    return s.phi


def _no_target(cfg) -> float:
    return math.nan


#: phi(t), which every figure plots next to the task's own quantity. (Module-level functions,
#: not lambdas, throughout: a Task pickles with the envs that hold it.)
PHI = Plotted(label="phi(t), order parameter (dimensionless)", value=_phi, target=_no_target,
              target_label="")


@dataclass(frozen=True)
class Task:
    """A task of the control view (see the module docstring).

    target(snapshot) -> (B,) bool, with ``vicsek_env.core.targets``' tolerance;
    shared_reward(snapshot) -> (B,); local_reward(snapshot) -> (B, n). ``defaults``: the
    overrides every id of the task starts from (its start distribution among them).
    ``baseline``: the ``agents.make`` name of the paper's controller for this task;
    ``baselines``: every policy name that is a baseline for it. ``rank`` orders the tasks
    in listings. ``plotted``: the quantity its figures plot (None: phi). ``retired``: ids
    this task no longer registers (a changed meaning bumps the version, as Gymnasium does),
    each with the reason and its successor; building one raises that message."""

    name: str
    description: str
    target: Callable[[Snapshot], np.ndarray]
    shared_reward: Callable[[Snapshot], np.ndarray]
    local_reward: Callable[[Snapshot], np.ndarray]
    ids: tuple[EnvId, ...]
    defaults: dict[str, Any] = field(default_factory=dict)
    baseline: str | None = None
    baselines: tuple[str, ...] = ()
    rank: int = 100
    plotted: Plotted | None = None
    retired: dict[str, str] = field(default_factory=dict)

    @property
    def plot(self) -> Plotted:
        """The plotted quantity (``plotted``, or phi)."""
        return self.plotted or PHI

    def reward(self, scope: str, snap: Snapshot) -> np.ndarray:
        """Every agent's reward (B, n), float64: the shared value repeated, or the local one."""
        if scope == "shared":
            v = np.asarray(self.shared_reward(snap), dtype=float)
            if v.ndim != 1:
                return v[:, None].repeat(snap.n, axis=1)
            out = np.empty((v.shape[0], snap.n))
            fill_rows(v, out)
            return out
        if scope == "local":
            return np.asarray(self.local_reward(snap), dtype=float)
        raise ValueError(f"reward_scope = {scope!r} is invalid: must be 'shared' or 'local'")
