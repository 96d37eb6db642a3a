"""Spread controllers: `lem3_new` (open plane) and `lem4_new` (periodic box), S3_pi -> d >= pi.

Start: S3_pi = {d_theta < pi}; target: (S3_pi)^c = {d_theta >= pi}. Both first order the
flock (`lem1_1` with alpha = eta, centred on the midpoint of the headings' covering arc), then
split it by height and steer the groups apart.
"""

from __future__ import annotations

import math

import numpy as np

from agents.base import (
    PI,
    Frame,
    InFrame,
    Planned,
    Policy,
    groups_by_height,
    lem1_rule,
    steer_down,
    steer_up,
)
from agents.disorder import K_MAX, _excursion, gather_rule
from agents.order import effective_eta, lem1_bound
from agents.sequence import Sequence
from vicsek_env.core.dynamics import VicsekState, wrap_angle
from vicsek_env.core.metrics import covering_arc_center
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import in_S3, spread_reached

__all__ = ["Lem3New", "Lem4New", "lem3_new_times", "lem4_new_times", "lem4_new_K_ok",
           "theo2_org_00_bound", "rotation_frame", "square_frame", "Lem1Rule"]


class Lem1Rule(Policy):
    """`lem1_1` (alpha given, default eta) around a centre, for a fixed number of steps T.

    centre: a number, or "arc" (per copy, the midpoint of the headings' shortest covering arc
    at reset: the b of `App_lem4_new`). No system check: the callers make sure thetã stays
    between its neighbours' headings (System II, or System I with headings in an arc < pi)."""

    name = "lem1_1"
    lemma = "lem1_1"

    def __init__(self, eta: float, T: int, alpha: float | None = None,
                 centre: float | str = 0.0) -> None:
        super().__init__()
        self.eta_, self.T, self.alpha, self.centre = eta, int(T), alpha, centre

    def bound(self, params=None) -> int:
        return self.T

    def _reset(self, params, state):
        if self.centre == "arc":
            self.c = covering_arc_center(state.headings)[:, None]
        else:
            self.c = np.full((state.B, 1), float(self.centre))

    def _act(self, state, aligned, t):
        a = self.alpha if self.alpha is not None else self.eta_
        rel = wrap_angle(aligned - self.c)
        self._set_goal(np.broadcast_to(self.c, aligned.shape))
        return lem1_rule(rel, self.eta_, min(a, self.eta_))


def rotation_frame(params: VicsekParams, state: VicsekState) -> Frame:
    """The rotation of the plane taking the midpoint of the covering arc of the headings to 0
    (`App_lem3_new`: "without loss of generality in [-pi/2, pi/2)")."""
    c = covering_arc_center(state.headings)
    return Frame(np.ones(state.B), -c, 0.0, None)


def square_frame(params: VicsekParams, state: VicsekState) -> Frame:
    """The symmetry g of the square box (dihedral group D4, about its centre) taking the
    midpoint b of the covering arc of the headings into [0, pi/4] (`App_lem4_new`: "without
    loss of generality b in [0, pi/4)"; b = pi/4 is its own mirror image, and the proof works
    there too)."""
    b = covering_arc_center(state.headings)
    B = state.B
    sig = np.ones(B)
    phi = np.zeros(B)
    done = np.zeros(B, dtype=bool)
    for s in (1.0, -1.0):
        for p in (0.0, PI / 2, PI, -PI / 2):
            bb = wrap_angle(s * b + p)
            hit = ~done & (bb >= -1e-12) & (bb <= PI / 4 + 1e-12)
            sig[hit], phi[hit] = s, p
            done |= hit
    return Frame(sig, phi, params.L / 2.0, params.L)


# ---- lem3_new ------------------------------------------------------------------------------

def lem3_new_times(eta: float, n: int, r_max: float, v: float, system: str) -> dict:
    """t1' = ceil(pi/eta) - 1 (System I, in the rotated frame; System II: ceil((2 pi - eta)/eta),
    `lem1` from anywhere, see ``Lem3New``), t3' = t1' + floor(r_max / (v (sin(eta/4) -
    sin(eta/8)))) + 1, t4' = t3' + ceil(6 pi / (5 eta)) - 1."""
    t1 = math.ceil(PI / eta) - 1 if system == "I" else lem1_bound(eta, eta)
    t3 = t1 + math.floor(r_max / (v * (math.sin(eta / 4) - math.sin(eta / 8)))) + 1
    t4 = t3 + math.ceil(6 * PI / (5 * eta)) - 1
    return {"t1": t1, "t3": t3, "T": t4}


class _Split3Open(Policy):
    """Phases 2 and 3 of `App_lem3_new` (t counted from t1'): three groups by height,
    separation as `lem3_7` for t < t3' - t1', then `lem3_new_2`, `lem3_new_3` (delta = eta/8)."""

    name = "lem3_new_split"
    lemma = "lem3_new"

    def __init__(self, eta: float, t_sep: int, T: int) -> None:
        super().__init__()
        self.eta_, self.t_sep, self.T = eta, t_sep, T

    def bound(self, params=None):
        return self.T

    def _reset(self, params, state):
        n = params.n
        h = (n - 1) // 2
        self.group = np.choose(groups_by_height(state.positions, (h, n - 2 * h, h)), [1, 3, 2])

    def _act(self, state, aligned, t):
        eta = self.eta_
        A1, A2 = self.group == 1, self.group == 2
        delta = np.full_like(aligned, eta / 8)
        if t < self.t_sep:
            goal = np.where(A1, 3 * eta / 8, np.where(A2, -3 * eta / 8, 0.0))
            self._set_goal(goal)
            return goal - aligned, delta
        c = 3 * PI / 4
        uu, _ = steer_up(aligned, c, c - 0.75 * eta, 0.75 * eta, eta / 8, eta / 8)
        ud, _ = steer_down(aligned, -c, -c + 0.75 * eta, 0.75 * eta, eta / 8, eta / 8)
        self._set_goal(np.where(A1, c, np.where(A2, -c, 0.0)))
        return np.where(A1, uu, np.where(A2, ud, -aligned)), delta


def _spread_plan(inner: Sequence, target: float, frame, system: str) -> Policy:
    """What `lem3_new` and `lem4_new` do with their plan: start S3_pi, target
    {d_theta >= target}; System I runs it in ``frame`` (System II's linear mean cannot be
    rotated, so it runs as it is)."""
    inner.in_target = lambda p, s: spread_reached(s.headings, target)
    inner.in_start = lambda p, s: in_S3(s.headings, PI)
    if system != "I":
        return inner
    w = InFrame(inner, frame, inner.name, inner.lemma)
    w.in_target, w.in_start = inner.in_target, inner.in_start
    return w


class _Spread(Planned):
    """Shared by `lem3_new` and `lem4_new`: the starting set S3_pi."""

    def start_set_text(self) -> str:
        return "S3_pi: d_theta < pi"


class Lem3New(_Spread):
    """`lem3_new` (proof `App_lem3_new`): spread on the open plane, S3_pi -> {d_theta >= pi}.

    Start: S3_pi = {d_theta < pi}. Preconditions: open boundary; n >= 3 (see n = 2 below);
    0 < eta < pi ("with the fact of eta in (0, pi)"; for eta >= pi the formulas run with
    eta' = ``eta_prime``, default 2.5, admissible); any v, r_max; System I and II.
    Target: d_theta >= pi at t4' (``lem3_new_times``).
    Construction: `lem1_1` with alpha = eta for t1' steps; then three non-empty groups by
    height at t1' (A1 the floor((n-1)/2) highest, A2 as many lowest, A3 the rest), separated
    as in `lem3_7` until t3'; then A1 -> 3pi/4, A2 -> -3pi/4, A3 held at 0 (`lem3_new_2`,
    `lem3_new_3`), all with delta = eta/8. Groups at 3pi/4 +- eta/8, -3pi/4 +- eta/8 and
    0 +- eta/8 leave no gap wider than pi.
    System I runs in the rotated frame of the proof (the rotation of the plane taking the
    covering arc's midpoint to 0; positions rotate with it). System II's linear mean is not
    rotation-equivariant (its value depends on where headings cross +-pi), so System II orders
    with `lem1` in the original frame, which works from any state in t1' = ceil((2 pi - eta)/eta)
    steps instead of ceil(pi/eta) - 1 (interpretation of "with the same process").
    n = 2: {d_theta >= pi} is two exactly opposite headings, a set no robust control with
    delta > 0 reaches; ``n2_gap = gamma`` in (0, pi) selects the fallback: order, then
    `lem3`'s two-group split with beta = min(eta/2, gamma/2), target d_theta >= pi - gamma.
    Without it, n = 2 raises ValueError.
    """

    name = "lem3_new"
    lemma = "lem3_new"

    def __init__(self, eta: float | None = None, n2_gap: float | None = None,
                 eta_prime: float | None = None) -> None:
        super().__init__()
        self.eta_arg, self.n2_gap, self.eta_prime = eta, n2_gap, eta_prime

    def _eta(self, params: VicsekParams) -> float:
        eta = effective_eta(params, self.eta_arg, "lem3_new")
        if eta < PI:
            return eta
        ep = 2.5 if self.eta_prime is None else float(self.eta_prime)
        if not (0 < ep < PI and ep <= params.eta):
            raise ValueError(f"lem3_new: eta_prime = {self.eta_prime!r} is invalid: must be in "
                             "(0, pi) and <= eta")
        return ep

    def _plan(self, params: VicsekParams) -> Policy:
        if params.boundary != "open":
            raise ValueError(f"lem3_new: params.boundary = {params.boundary!r} is invalid: "
                             "`lem3_new` is the open-plane lemma; use lem4_new in the box")
        eta = self._eta(params)
        tm = lem3_new_times(eta, params.n, params.r_max, params.v, params.system)
        order = Lem1Rule(eta, tm["t1"])
        if params.n == 2:
            g = self.n2_gap
            if g is None:
                raise ValueError(
                    "lem3_new: params.n = 2 is invalid: {d_theta >= pi} is the measure-zero set "
                    "of two exactly opposite headings, not robustly reachable; the paper leaves "
                    "n = 2 open. Pass n2_gap = gamma in (0, pi) for the fallback target "
                    "d_theta >= pi - gamma")
            if not (0 < g < PI):
                raise ValueError(f"lem3_new: n2_gap = {g!r} is invalid: must be in (0, pi)")
            from agents.disorder import Lem3Direct

            split = Lem3Direct(eps=0.5, eta=eta, beta=min(eta / 2, g / 2))
            split._relaxed = True
            inner = Sequence([order, split], name="lem3_new", lemma="lem3_new (n = 2 fallback)")
        else:
            split = _Split3Open(eta, tm["t3"] - tm["t1"], tm["T"] - tm["t1"])
            inner = Sequence([order, split], name="lem3_new", lemma="lem3_new")
        target = PI - (self.n2_gap if params.n == 2 else 0.0)
        return _spread_plan(inner, target, rotation_frame, params.system)

    def __repr__(self) -> str:
        return f"Lem3New(eta={self.eta_arg!r}, n2_gap={self.n2_gap!r})"


# ---- lem4_new ------------------------------------------------------------------------------

def theo2_org_00_bound(eta: float, r_max: float, v: float) -> float:
    """`theo2_org_00`: 2 r_max + 2 v sum_{k=0}^{floor(pi/(2eta) - 1/2)} sin(eta/2 + k eta)."""
    m = math.floor(PI / (2 * eta) - 0.5)
    return 2 * r_max + 2 * v * sum(math.sin(eta / 2 + k * eta) for k in range(m + 1))


def lem4_new_times(eta: float, n: int, r_max: float, v: float, L: float, K: int,
                   system: str) -> dict:
    """`App_lem4_new`'s times (System I): t0 = ceil(pi/eta) - 1 (centre on b),
    t1 = t0 + ceil(pi/(2 eta)) (rotate b in [0, pi/4] to 0; the paper writes
    ceil(pi/(2 eta)) - 1, one step short when b is near pi/4, see docs/baselines.md),
    t2 = t1 + ceil(L / (2 v sin(eta/K))) (gather), t3 = t2 + floor(r_max / (2 v sin(eta/2 -
    eta/K))) + 1, t4 = max(t3 + ceil(((pi - eta) K + 2 eta) / (2 (K-1) eta)), t3 + 1).
    System II: t1 = ceil((2 pi - eta)/eta) (`lem1` from anywhere), the rest the same."""
    if system == "I":
        t0 = max(math.ceil(PI / eta) - 1, 0)
        t1 = t0 + math.ceil(PI / (2 * eta))
    else:
        t0 = 0
        t1 = lem1_bound(eta, eta)
    t2 = t1 + math.ceil(L / (2 * v * math.sin(eta / K)))
    t3 = t2 + math.floor(r_max / (2 * v * math.sin(eta / 2 - eta / K))) + 1
    t4 = max(t3 + math.ceil(((PI - eta) * K + 2 * eta) / (2 * (K - 1) * eta)), t3 + 1)
    return {"t0": t0, "t1": t1, "t2": t2, "t3": t3, "T": t4}


def lem4_new_K_ok(eta: float, n: int, r_max: float, v: float, L: float, K: int) -> bool:
    """Finite-K check of the disconnection argument (as ``lem4_K_ok``, band [pi/2 - eta/K,
    pi/2 + eta/K] of A1 u A2): 2 D + r_max < L."""
    if K < 4:
        return False
    tm = lem4_new_times(eta, n, r_max, v, L, K, "I")
    seg = {"t0": tm["t2"], "t_sep": tm["t3"], "T": tm["T"]}
    D, _ = _excursion(eta, v, K, seg, PI / 2 + eta / K, PI / 2 - eta / K)
    return 2 * D + r_max < L


class _Split4Periodic(Policy):
    """From t1 of `App_lem4_new` on (t counted from t1): gather (`lem4_1`), four groups by
    height, separate (`lem4_new_7`), steer (`lem4_new_8` ... `lem4_new_11`); delta = eta/(2K)."""

    name = "lem4_new_split"
    lemma = "lem4_new"

    def __init__(self, eta: float, K: int, tm: dict) -> None:
        super().__init__()
        self.eta_, self.K = eta, K
        self.tg, self.ts, self.T = tm["t2"] - tm["t1"], tm["t3"] - tm["t1"], tm["T"] - tm["t1"]

    def bound(self, params=None):
        return self.T

    def _reset(self, params, state):
        self.group = None

    def _act(self, state, aligned, t):
        eta, K, L = self.eta_, self.K, self.params.L
        d = eta / (2 * K)
        delta = np.full_like(aligned, d)
        if t < self.tg:
            u, goal = gather_rule(aligned, state.positions[..., 1], L / 2, eta, K)
            self._set_goal(goal)
            return u, delta
        if self.group is None:
            sizes = tuple(len(a) for a in np.array_split(np.arange(self.n), 4))
            self.group = groups_by_height(state.positions, sizes) + 1  # 1 top ... 4 bottom
        g = self.group
        up = g <= 2
        if t < self.ts:
            goal = np.where(up, eta / 2 - d, -eta / 2 + d)
            self._set_goal(goal)
            return goal - aligned, delta
        e = eta / K
        u1, _ = steer_up(aligned, PI / 2 + d, PI / 2 + e - eta, eta - d, d, d)
        u2, _ = steer_up(aligned, PI / 2 - d, PI / 2 - eta, eta - d, d, d)
        u3, _ = steer_down(aligned, -PI / 2 + d, -PI / 2 + eta, eta - d, d, d)
        u4, _ = steer_down(aligned, -PI / 2 - d, -PI / 2 - e + eta, eta - d, d, d)
        u = np.choose(g - 1, [u1, u2, u3, u4])
        goal = np.choose(g - 1, [PI / 2 + d, PI / 2 - d, -PI / 2 + d, -PI / 2 - d])
        self._set_goal(goal)
        return u, delta


class Lem4New(_Spread):
    """`lem4_new` (proof `App_lem4_new`): spread in the periodic box, S3_pi -> {d_theta >= pi}.

    Start: S3_pi. Preconditions: periodic boundary; n >= 4 (four non-empty groups; n = 2, 3
    raise ValueError: n = 2 as for `lem3_new`, n = 3 has no four groups and the paper gives
    no other construction); 0 < eta < pi (else eta' = ``eta_prime``, default 2.5); L above
    `theo2_org_00` (``theo2_org_00_bound``), K the smallest integer >= 4 for which the finite-K
    disconnection argument holds (``lem4_new_K_ok``) or the K given.
    Target: d_theta >= pi at t4 (``lem4_new_times``).
    Construction (System I): the D4 symmetry of the box taking the headings' midpoint b into
    [0, pi/4] (``square_frame``; the controller runs on the transformed state and maps u back,
    u = sigma u'), `lem1_1` centred on b for t0 steps, `lem1_1` centred on 0 for t1 - t0 steps
    (the proof's two-zone rule is `lem1_1` on the headings it can meet), gather on x_2 = L/2
    (`lem4_1`), four groups by height, A1 u A2 up and A3 u A4 down (`lem4_new_7`), then
    A1 -> pi/2 + eta/(2K), A2 -> pi/2 - eta/(2K), A3 -> -pi/2 + eta/(2K), A4 -> -pi/2 - eta/(2K):
    final bands [pi/2, pi/2 + eta/K], [pi/2 - eta/K, pi/2], ... leave no gap wider than pi.
    System II: `lem1` in the original frame from anywhere instead of the first two phases
    (the proof's "combining (lem4_4) and the process above"; the D4 map is not a symmetry of the
    linear mean).
    """

    name = "lem4_new"
    lemma = "lem4_new"

    def __init__(self, K: int | None = None, eta: float | None = None,
                 eta_prime: float | None = None) -> None:
        super().__init__()
        self.K, self.eta_arg, self.eta_prime = K, eta, eta_prime

    def _eta(self, params):
        eta = effective_eta(params, self.eta_arg, "lem4_new")
        if eta < PI:
            return eta
        ep = 2.5 if self.eta_prime is None else float(self.eta_prime)
        if not (0 < ep < PI and ep <= params.eta):
            raise ValueError(f"lem4_new: eta_prime = {self.eta_prime!r} is invalid: must be in "
                             "(0, pi) and <= eta")
        return ep

    def _K(self, params, eta) -> int:
        args = (eta, params.n, params.r_max, params.v, params.L)
        if self.K is not None:
            if not lem4_new_K_ok(*args, int(self.K)):
                raise ValueError(f"lem4_new: K = {self.K!r} is invalid for these parameters: the "
                                 "groups may meet across the box (2 D + r_max >= L)")
            return int(self.K)
        for K in range(4, K_MAX + 1):
            if lem4_new_K_ok(*args, K):
                return K
        lim = theo2_org_00_bound(eta, params.r_max, params.v)
        raise ValueError(f"lem4_new: params.L = {params.L!r} is invalid: no K in [4, {K_MAX}] "
                         f"works; `theo2_org_00` needs L > {lim:.6g}")

    def _plan(self, params: VicsekParams) -> Policy:
        if params.boundary != "periodic":
            raise ValueError(f"lem4_new: params.boundary = {params.boundary!r} is invalid: "
                             "`lem4_new` is the periodic-box lemma; use lem3_new on the plane")
        if params.n < 4:
            raise ValueError(
                f"lem4_new: params.n = {params.n} is invalid: the construction needs four "
                "non-empty groups (n >= 4); n = 2 cannot reach d_theta >= pi robustly at all, "
                "and the paper gives no construction for n = 3")
        eta = self._eta(params)
        K = self._K(params, eta)
        tm = lem4_new_times(eta, params.n, params.r_max, params.v, params.L, K, params.system)
        split = _Split4Periodic(eta, K, tm)
        if params.system == "I":
            parts = [Lem1Rule(eta, tm["t0"], centre="arc"), Lem1Rule(eta, tm["t1"] - tm["t0"]),
                     split]
        else:
            parts = [Lem1Rule(eta, tm["t1"]), split]
        inner = Sequence(parts, name="lem4_new", lemma="lem4_new")
        self.K_used = K
        return _spread_plan(inner, PI, square_frame, params.system)

    def __repr__(self) -> str:
        return f"Lem4New(K={self.K!r}, eta={self.eta_arg!r})"
