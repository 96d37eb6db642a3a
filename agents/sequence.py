"""``Sequence``: run controllers one after another, each for its lemma's time.

This is how the proofs chain lemmas: `result_1` (order, then disorder, forever), `lem3` for
System I with eta >= pi/2 (`lem1_2` to S1_eta' first), bifurcation then merging (`turn_1`),
and ``agents.make("order+lem3")`` for a start outside a lemma's starting set. Part k starts at
T_0 + ... + T_{k-1} (the T_j from ``bound``), is reset there on the current state (without the
strict starting-set check: if part k-1 did its job the state is in part k's starting set, and
if not the target check shows it), and sees its own time t - start.
"""

from __future__ import annotations

from collections.abc import Callable
from collections.abc import Sequence as Seq

import numpy as np

from agents.base import Policy
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.params import VicsekParams

__all__ = ["Sequence"]

PartSpec = Policy | Callable[[], Policy]


class Sequence(Policy):
    """Parts run in order, part k for ``parts[k].bound(params)`` steps; the last one runs on
    after its bound. ``repeat``: cycle through the parts forever instead (then ``bound`` is the
    length of one cycle). A part may be a Policy or a zero-argument factory (a fresh policy
    each time it starts, needed with ``repeat``)."""

    name = "sequence"

    def __init__(self, parts: Seq[PartSpec], repeat: bool = False, name: str | None = None,
                 lemma: str | None = None) -> None:
        super().__init__()
        if not parts:
            raise ValueError("Sequence needs at least one part")
        self.parts = list(parts)
        self.repeat = bool(repeat)
        if name:
            self.name = name
        self.lemma = lemma or " then ".join(self._make(k).lemma for k in range(len(self.parts)))

    def _make(self, k: int) -> Policy:
        p = self.parts[k % len(self.parts)]
        return p if isinstance(p, Policy) else p()

    def check(self, params: VicsekParams) -> None:
        for k in range(len(self.parts)):
            self._make(k).check(params)

    def durations(self, params: VicsekParams) -> list[int]:
        out = []
        for k in range(len(self.parts)):
            b = self._make(k).bound(params)
            if b is None:
                if k < len(self.parts) - 1 or self.repeat:
                    raise ValueError(f"Sequence: part {k} ({self._make(k).name}) has no time bound")
                b = 0
            out.append(int(b))
        return out

    def bound(self, params: VicsekParams | None = None) -> int | None:
        p = params or self.params
        if self._make(len(self.parts) - 1).bound(p) is None:
            return None
        return sum(self.durations(p))

    def in_start(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return self._make(0).in_start(params, state)

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return self._make(len(self.parts) - 1).in_target(params, state)

    def start_set_text(self) -> str:
        return self._make(0).start_set_text()

    def _reset(self, params, state) -> None:
        self.dur = self.durations(params)
        self.k = 0
        self.start = 0
        self.active = self._make(0)
        self.active.reset(params, state, strict=False)

    def part_at(self, t: int) -> tuple[int, int]:
        """(part index k counted over cycles, its start time) at step t."""
        k, start = 0, 0
        m = len(self.parts)
        while True:
            d = self.dur[k % m]
            last = (not self.repeat) and k == m - 1
            if last or t < start + d:
                return k, start
            if self.repeat and sum(self.dur) == 0:
                raise ValueError("Sequence(repeat=True) with zero-length cycle")
            start += d
            k += 1

    def _act(self, state, aligned, t):
        k, start = self.part_at(t)
        if k != self.k:
            self.k, self.start = k, start
            self.active = self._make(k)
            self.active.reset(self.params, state, strict=False)
        out = self.active.act(state, aligned, t - self.start)
        self._goal, self._tie = self.active._goal, self.active._tie
        return out

    def __repr__(self) -> str:
        return f"Sequence({[self._make(k) for k in range(len(self.parts))]!r}, repeat={self.repeat})"
