"""The interface every baseline policy implements, and the pieces the paper's controllers share.

A policy acts on B copies of the controlled System I or II (`model2_new`, `model2`):

    policy.reset(params, state)                 # state: VicsekState of B copies, t = 0
    u, delta = policy.act(state, aligned, t)    # aligned: thetã(t) (B, n); u, delta: (B, n)
    state, aligned_used = vicsek_env.core.dynamics.step(state, u + b, params)   # |b| <= delta

with |u_i| <= eta - delta_i and delta_i in (0, eta). ``t`` counts steps since ``reset``. The
paper's controllers are open-loop in time (their phase lengths depend on the parameters only,
so all B copies switch phases together) and closed-loop in state (groups, frames and zones
are computed per copy). ``bound()`` is the lemma's time T: the target set is reached at some
t <= T for every admissible b (Definition `def_reach`). ``in_start`` / ``in_target`` are the
lemma's starting and target sets.

``adverse_sign(aligned, u)`` is the sign s_i with which the uncertainty b_i = s_i delta_i works
against the controller's last action: it pushes the new heading away from the heading the
controller is steering agent i to (its *goal*); when the action lands exactly on the goal it
pushes towards the goal's opposite side the controller has to fight (towards heading 0 for a
group steered away from 0, i.e. against separation). Tests and ``agents.rollout`` use it.

Frames: several proofs say "without loss of generality" and work in a rotated or mirrored
frame (`lem1_2`, `lem3_new`, `lem4_new`). ``Frame`` is a per-copy isometry g with
g(theta) = sigma theta + phi (sigma = +-1) and g(X) = M (X - c) + c, M = R(phi) diag(1, sigma),
c = 0 on the plane and (L/2, L/2) in the box. System I is equivariant under g (atan2 of weighted
sums, distances preserved), so a controller computes (u', delta') on the transformed state and
applies u = sigma u'. System II's linear mean is not equivariant (it depends on where the
headings cross +-pi), so System II controllers use the identity frame only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vicsek_env.core.dynamics import VicsekState, wrap_angle, wrap_position
from vicsek_env.core.params import VicsekParams

__all__ = [
    "PI",
    "Policy",
    "Frame",
    "ranks_by_height",
    "groups_by_height",
    "lem1_rule",
    "steer_up",
    "steer_down",
    "sin_max",
    "sin_min",
    "check_params_type",
]

PI = math.pi
TWO_PI = 2.0 * math.pi


def check_params_type(params: object) -> VicsekParams:
    if not isinstance(params, VicsekParams):
        raise ValueError(f"params = {params!r} is invalid: must be a VicsekParams")
    return params


class Policy:
    """Base class. Subclasses set ``name``, ``lemma`` and implement ``_reset`` and ``_act``.

    Attributes after ``reset``: ``params``, ``eta`` (the eta the formulas use: params.eta or a
    smaller admissible one), ``B``, ``n``.
    """

    name: str = "policy"
    lemma: str = ""
    #: True when agent i's action depends only on thetã_i and its own data.
    local: bool = False

    def __init__(self) -> None:
        self.params: VicsekParams | None = None
        self._goal: np.ndarray | None = None
        self._tie: np.ndarray | None = None

    # ---- the interface ------------------------------------------------------------------
    def check(self, params: VicsekParams) -> None:
        """Raise ValueError when the lemma's preconditions fail for ``params``."""

    def bound(self, params: VicsekParams | None = None) -> int | None:
        """The lemma's time T (steps) for ``params`` (default: those of the last reset)."""
        return None

    def in_start(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        """(B,) bool: the copies whose state lies in the lemma's starting set."""
        return np.ones(state.B, dtype=bool)

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        """(B,) bool: the copies whose state lies in the lemma's target set."""
        return np.zeros(state.B, dtype=bool)

    def reset(self, params: VicsekParams, state: VicsekState, strict: bool = True) -> None:
        """Start on ``state`` (t = 0). ``strict``: raise ValueError when some copy is outside
        the starting set (the lemma then promises nothing)."""
        params = check_params_type(params)
        self.check(params)
        if state.n != params.n:
            raise ValueError(f"state has n = {state.n} agents: params.n = {params.n}")
        if strict:
            ok = self.in_start(params, state)
            if not np.all(ok):
                bad = np.flatnonzero(~ok)[:5].tolist()
                raise ValueError(
                    f"{self.name}: copies {bad} start outside the starting set of `{self.lemma}` "
                    f"({self.start_set_text()}); compose with an order controller, e.g. "
                    f"agents.make('order+{self.name}'), or pass strict=False"
                )
        self.params = params
        self.B, self.n = state.B, state.n
        self._goal = np.zeros((state.B, state.n))
        self._tie = np.ones((state.B, state.n))
        self._reset(params, state)

    def act(self, state: VicsekState, aligned: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """(u, delta), each (B, n), for thetã(t) = ``aligned`` (B, n) at step ``t``."""
        if self.params is None:
            raise ValueError(f"{self.name}.act called before reset")
        aligned = np.asarray(aligned, dtype=float)
        if aligned.shape != (self.B, self.n):
            raise ValueError(f"aligned has shape {aligned.shape}: expected {(self.B, self.n)}")
        u, delta = self._act(state, aligned, int(t))
        return np.asarray(u, dtype=float), np.asarray(delta, dtype=float)

    def adverse_sign(self, aligned: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(B, n) in {-1, +1}: the sign of b that works against the last action (see module)."""
        diff = wrap_angle(aligned + u - self._goal)
        return np.where(np.abs(diff) > 1e-9, np.sign(diff), self._tie)

    def start_set_text(self) -> str:
        return "any state"

    # ---- helpers for subclasses ---------------------------------------------------------
    def _set_goal(self, goal: np.ndarray, tie: np.ndarray | None = None) -> None:
        """Record the per-agent goal heading (actual frame) and the tie-break sign of b."""
        self._goal = np.broadcast_to(goal, (self.B, self.n)).astype(float)
        if tie is None:
            g = wrap_angle(self._goal)
            tie = np.where(np.abs(g) > 1e-12, -np.sign(g), 1.0)
        self._tie = np.broadcast_to(tie, (self.B, self.n)).astype(float)

    def _reset(self, params: VicsekParams, state: VicsekState) -> None:
        raise NotImplementedError

    def _act(self, state: VicsekState, aligned: np.ndarray, t: int):
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


@dataclass
class Frame:
    """Per-copy isometry g: theta' = sigma theta + phi, X' = M (X - c) + c (see module).

    sigma, phi: (B,); centre: the fixed point c (0 on the plane, L/2 in the box); L: the box
    side (positions are taken mod L) or None.
    """

    sigma: np.ndarray
    phi: np.ndarray
    centre: float = 0.0
    L: float | None = None

    @classmethod
    def identity(cls, B: int, L: float | None = None) -> Frame:
        return cls(np.ones(B), np.zeros(B), 0.0 if L is None else L / 2.0, L)

    def headings(self, h: np.ndarray) -> np.ndarray:
        """(B, n) -> (B, n), wrapped."""
        return wrap_angle(self.sigma[:, None] * h + self.phi[:, None])

    def headings_back(self, h: np.ndarray) -> np.ndarray:
        return wrap_angle(self.sigma[:, None] * (h - self.phi[:, None]))

    def increments_back(self, du: np.ndarray) -> np.ndarray:
        """A heading increment in the frame is sigma times the increment outside."""
        return self.sigma[:, None] * du

    def positions(self, X: np.ndarray) -> np.ndarray:
        """(B, n, 2) -> (B, n, 2)."""
        c, s = np.cos(self.phi), np.sin(self.phi)
        x = X[..., 0] - self.centre
        y = (X[..., 1] - self.centre) * self.sigma[:, None]
        out = np.stack((c[:, None] * x - s[:, None] * y, s[:, None] * x + c[:, None] * y), -1)
        out = out + self.centre
        if self.L is not None:
            # D4 maps the box onto itself up to the boundary (L - x for x = 0): wrap.
            out = wrap_position(out, self.L)
        return out


def ranks_by_height(positions: np.ndarray) -> np.ndarray:
    """rank[b, i] = place of agent i when copy b's agents are sorted by x_i2, highest first.

    Ties (all agents in one spot) are broken by index, so the groups always have the sizes the
    proofs ask for. positions: (B, n, 2) -> (B, n) int.
    """
    order = np.argsort(-positions[..., 1], axis=1, kind="stable")
    ranks = np.empty_like(order)
    np.put_along_axis(ranks, order, np.arange(order.shape[1])[None, :], axis=1)
    return ranks


def groups_by_height(positions: np.ndarray, sizes: tuple[int, ...]) -> np.ndarray:
    """Group label g in 0..len(sizes)-1 per agent, group 0 the highest ``sizes[0]`` agents by
    x_i2, then the next ``sizes[1]``, ...: (B, n) int. The paper's A_1, A_2, ... in this order
    of height are relabelled by the caller."""
    ranks = ranks_by_height(positions)
    edges = np.cumsum(sizes)
    if edges[-1] != positions.shape[1]:
        raise ValueError(f"group sizes {sizes} do not add up to n = {positions.shape[1]}")
    return np.searchsorted(edges, ranks, side="right")


def lem1_rule(rel: np.ndarray, eta: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """`lem1_1` on headings measured from the centre of the target band: (u, delta).

    (eta/4, -3eta/4) if rel > eta - alpha/2; (alpha/2, -rel) if rel in [alpha/2 - eta,
    eta - alpha/2]; (eta/4, 3eta/4) if rel < alpha/2 - eta. Needs alpha in (0, eta].
    """
    hi = rel > eta - alpha / 2.0
    lo = rel < alpha / 2.0 - eta
    u = np.where(hi, -0.75 * eta, np.where(lo, 0.75 * eta, -rel))
    delta = np.where(hi | lo, eta / 4.0, alpha / 2.0)
    return u, delta


def steer_up(th, c, threshold, u_far, delta_far, delta_near):
    """Steer headings up to c: (u_far, delta_far) if th < threshold, else (delta_near, c - th).

    The common shape of `lem3_3`, `lem3_14`, `lem3_new_2`, `lem4_6`, `lem4_15`, `lem4_new_8`,
    `lem4_new_9` and the turn of `turn_1`. All arguments broadcast to (B, n)."""
    far = th < threshold
    return np.where(far, u_far, c - th), np.where(far, delta_far, delta_near)


def steer_down(th, c, threshold, u_far, delta_far, delta_near):
    """Mirror of ``steer_up``: (-u_far, delta_far) if th > threshold, else (delta_near, c - th)."""
    far = th > threshold
    return np.where(far, -u_far, c - th), np.where(far, delta_far, delta_near)


def sin_max(lo: float, hi: float) -> float:
    """max of sin on [lo, hi] (hi - lo < 2 pi)."""
    k = math.ceil((lo - PI / 2) / TWO_PI)
    if PI / 2 + k * TWO_PI <= hi:
        return 1.0
    return max(math.sin(lo), math.sin(hi))


def sin_min(lo: float, hi: float) -> float:
    """min of sin on [lo, hi] (hi - lo < 2 pi)."""
    return -sin_max(lo + PI, hi + PI)


class Planned(Policy):
    """A policy that is another one chosen from the parameters (``_plan``), e.g. a lemma run
    directly or after an order prelude. Everything is delegated to the plan."""

    def _plan(self, params: VicsekParams) -> Policy:
        raise NotImplementedError

    def check(self, params: VicsekParams) -> None:
        self._plan(params).check(params)

    def bound(self, params: VicsekParams | None = None) -> int | None:
        p = params or self.params
        return self._plan(p).bound(p)

    def in_start(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return self._plan(params).in_start(params, state)

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return self._plan(params).in_target(params, state)

    def _reset(self, params, state) -> None:
        self.inner = self._plan(params)
        self.inner.reset(params, state, strict=False)

    def _act(self, state, aligned, t):
        out = self.inner.act(state, aligned, t)
        self._goal, self._tie = self.inner._goal, self.inner._tie
        return out


class InFrame(Policy):
    """Run ``inner`` in a per-copy frame g chosen at reset by ``frame_fn(params, state)``
    (a ``Frame``): the inner policy sees g(state) and g(thetã) and its u' is applied as
    u = sigma u'. Valid for System I (equivariant); the target sets used with it (phi,
    d_theta) are invariant under g."""

    def __init__(self, inner: Policy, frame_fn, name: str, lemma: str) -> None:
        super().__init__()
        self.inner, self.frame_fn = inner, frame_fn
        self.name, self.lemma = name, lemma

    def check(self, params):
        self.inner.check(params)

    def bound(self, params=None):
        return self.inner.bound(params or self.params)

    def in_target(self, params, state):
        return self.inner.in_target(params, state)

    def _tx(self, state: VicsekState) -> VicsekState:
        f = self.frame
        return VicsekState(f.positions(state.positions), f.headings(state.headings), state.radii,
                           state.t)

    def _reset(self, params, state):
        self.frame = self.frame_fn(params, state)
        self.inner.reset(params, self._tx(state), strict=False)

    def _act(self, state, aligned, t):
        f = self.frame
        u, delta = self.inner.act(self._tx(state), f.headings(aligned), t)
        self._goal = f.headings_back(self.inner._goal)
        self._tie = f.increments_back(self.inner._tie)
        return f.increments_back(u), delta
