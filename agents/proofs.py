"""Proof in code: run a controller from many starting states under every uncertainty model
and check what its lemma promises (used by the tests and by ``vicsek evaluate --prove``).

For a policy with bound T and target set S: for each start in its starting set and each
uncertainty in ``agents.rollout.UNCERTAINTIES``, (1) every step's (u_i, delta_i) has
0 < delta_i < eta and |u_i| <= eta - delta_i; (2) S is reached at some t <= T (t = 0
counts, Definition `def_reach`); (3) S holds at t = T itself (what every proof shows).
Starts: ``start_states`` draws random states of a starting set and adds the extreme ones
(headings on the band's edges or at the +-pi seam, all agents in one spot, agents stacked in
a column with tiny gaps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.base import PI, Policy
from agents.rollout import UNCERTAINTIES, Rollout, rollout
from vicsek_env.core.dynamics import VicsekState, initial_state, wrap_angle
from vicsek_env.core.params import VicsekParams

__all__ = ["start_states", "ProofReport", "prove", "repeat_states", "turned_angle"]


def repeat_states(state: VicsekState, k: int) -> VicsekState:
    """Each copy k times in a row: B -> B k."""
    return VicsekState(np.repeat(state.positions, k, 0), np.repeat(state.headings, k, 0),
                       np.repeat(state.radii, k, 0), state.t)


def _positions(params: VicsekParams, rng: np.random.Generator, B: int) -> tuple[np.ndarray, np.ndarray]:
    st = initial_state(params, rng, B)
    pos = st.positions.copy()
    n = params.n
    if B > 1:
        pos[1] = pos[1, 0]  # everybody in one spot
    if B > 2:  # a column with gaps far below r: ties in height almost
        x = np.full(n, 0.5 * params.L)
        pos[2] = np.stack((x, 0.5 * params.L + 1e-9 * np.arange(n)), -1)
    if params.periodic:
        pos = np.mod(pos, params.L)
    return pos, st.radii


def start_states(kind: str, params: VicsekParams, rng: np.random.Generator, B: int = 8,
                 alpha: float | None = None, centre: float = 0.0) -> VicsekState:
    """B >= 4 starting states: copies 0-3 extreme, the rest random.

    kind "any": copy 0 all headings at -pi (farthest from 0), 1 half at -pi half just below pi
    (the seam), 2 spread evenly on the circle, 3 alternating +-(pi - 1e-9); rest uniform.
    kind "S1": headings in centre +- alpha/2 (default alpha = eta): 0 alternating on the two
    edges, 1 all on the lower edge, 2 all on the upper edge, 3 evenly spread; rest uniform.
    kind "S3": d_theta < pi: 0 an arc of 0.999 pi across the seam, 1 an arc of 0.999 pi centred
    on pi/4 (an edge of the D4 reduction), 2 all headings equal, 3 two clusters 0.998 pi apart;
    rest random arcs shorter than pi with random centres.
    Positions (all kinds): copy 1 all agents in one spot, copy 2 a near-tied column, others
    from params.initial.
    """
    if B < 4:
        raise ValueError(f"B = {B!r} is invalid: start_states needs B >= 4")
    n = params.n
    pos, radii = _positions(params, rng, B)
    h = np.empty((B, n))
    i = np.arange(n)
    if kind == "any":
        h[0] = -PI
        h[1] = np.where(i % 2, -PI, np.nextafter(PI, 0))
        h[2] = -PI + 2 * PI * i / n
        h[3] = np.where(i % 2, PI - 1e-9, -PI + 1e-9)
        h[4:] = rng.uniform(-PI, PI, (B - 4, n))
    elif kind == "S1":
        a = params.eta if alpha is None else alpha
        e = a / 2
        h[0] = np.where(i % 2, e, -e)
        h[1] = -e
        h[2] = e
        h[3] = np.linspace(-e, e, n)
        h[4:] = rng.uniform(-e, e, (B - 4, n))
        h = h + centre
    elif kind == "S3":
        w = 0.999 * PI
        h[0] = PI + w * (i / max(n - 1, 1) - 0.5)
        h[1] = PI / 4 + w * (i / max(n - 1, 1) - 0.5)
        h[2] = rng.uniform(-PI, PI)
        h[3] = np.where(i % 2, 0.499 * PI, -0.499 * PI) + rng.uniform(-PI, PI)
        c = rng.uniform(-PI, PI, (B - 4, 1))
        width = rng.uniform(0, w, (B - 4, 1))
        h[4:] = c + width * (rng.random((B - 4, n)) - 0.5)
    else:
        raise ValueError(f"kind = {kind!r} is invalid: must be 'any', 'S1' or 'S3'")
    return VicsekState(pos, wrap_angle(h), radii, 0)


@dataclass
class ProofReport:
    """T: the bound; admissible (B,): every step admissible with delta < eta; hit (B,): the
    first t <= T in the target set (-1: none); at_T (B,): in the target at T; modes (B,)."""

    T: int
    admissible: np.ndarray
    strict_delta: np.ndarray
    hit: np.ndarray
    at_T: np.ndarray
    modes: np.ndarray
    run: Rollout

    @property
    def ok(self) -> bool:
        return bool(self.admissible.all() and self.strict_delta.all() and (self.hit >= 0).all()
                    and self.at_T.all())

    def failures(self) -> str:
        bad = ~(self.admissible & self.strict_delta & (self.hit >= 0) & self.at_T)
        rows = [f"copy {b} ({self.modes[b]}): admissible={self.admissible[b]} "
                f"delta<eta={self.strict_delta[b]} hit={self.hit[b]} at_T={self.at_T[b]}"
                for b in np.flatnonzero(bad)[:8]]
        return "; ".join(rows)


def prove(policy: Policy, params: VicsekParams, starts: VicsekState,
          rng: np.random.Generator, modes: tuple[str, ...] = UNCERTAINTIES,
          steps: int | None = None, record_positions: bool = False) -> ProofReport:
    """Run ``policy`` from every start under every mode (B = starts x modes copies at once)
    for ``steps`` (default: its bound T) and check the lemma (module doc)."""
    T = policy.bound(params)
    if T is None:
        raise ValueError(f"{policy.name} has no time bound to prove")
    steps = T if steps is None else steps
    st = repeat_states(starts, len(modes))
    mode_arr = np.tile(np.asarray(modes), starts.B)
    run = rollout(policy, params, st, steps, mode_arr, rng, record_positions=record_positions)
    if run.positions is None and _needs_pos(policy):
        raise ValueError(f"{policy.name}'s target needs positions: pass record_positions=True")

    def state_at(t: int) -> VicsekState:
        # Heading-only targets ignore the positions; then the start's stand in.
        pos = run.positions[t] if run.positions is not None else st.positions
        return VicsekState(pos, run.headings[t], st.radii, t)

    hit = np.full(st.B, -1)
    for t in range(min(T, steps) + 1):
        hit = np.where((hit < 0) & policy.in_target(params, state_at(t)), t, hit)
    at_T = policy.in_target(params, state_at(T)) if T <= steps else np.zeros(st.B, dtype=bool)
    strict = (run.delta < params.eta).all(axis=(0, 2))
    return ProofReport(T, run.admissible.all(axis=0), strict, hit, at_T, mode_arr, run)


def _needs_pos(policy: Policy) -> bool:
    # Heading-only targets (phi, d_theta, S1) do not need positions; disconnection does.
    return policy.name in ("result_2", "result_4", "disconnect")


def turned_angle(headings: np.ndarray) -> np.ndarray:
    """Unwrapped rotation of the circular mean heading over a run: (T+1, B, n) -> (B,)."""
    m = np.arctan2(np.sin(headings).sum(-1), np.cos(headings).sum(-1))  # (T+1, B)
    return np.unwrap(m, axis=0)[-1] - m[0]

