"""Switching between order and disorder, and recurrences of spread, measured on a series.

Theorem `result_1`: for eps in (0, 1), with tau_0 = 0,

    tau_i = min{t > tau_{i-1} : phi(t) >= 1 - eps}   (i odd)
    tau_i = min{t > tau_{i-1} : phi(t) <= eps}       (i even)

and P(tau_{2k+2} - tau_{2k} > t) <= (1 - c)^floor(t / T): the cycle durations have a
geometric tail. Theorem `result_org_1`: tau_{i+1} = min{t > tau_i : d_theta(t) >= pi} and
the gaps tau_i - tau_{i-1} have a geometric tail too.

Here: the stopping times of a recorded series (``switching_times``, ``recurrence_times``),
the durations, the empirical survival function S(t) = P(D > t) (``survival``) and a fitted
geometric tail P(D > t) ~ C q^t (``geometric_tail_fit``). Series may be recorded with a
stride: pass ``times`` (the time of each sample) and every result is in steps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "switching_times",
    "cycle_durations",
    "recurrence_times",
    "recurrence_gaps",
    "survival",
    "GeometricTail",
    "geometric_tail_fit",
    "count_excursions",
    "SwitchingStats",
    "switching_stats",
    "recurrence_stats",
]


def _series(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} has shape {a.shape}: expected a 1-D series (T,)")
    return a


def _times(times, T: int) -> np.ndarray:
    if times is None:
        return np.arange(T, dtype=np.int64)
    t = np.asarray(times)
    if t.shape != (T,):
        raise ValueError(f"times has shape {t.shape}: expected ({T},), one per sample")
    if T > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("times is invalid: must be strictly increasing")
    return t


def switching_times(phi: np.ndarray, eps: float, times: np.ndarray | None = None) -> np.ndarray:
    """tau_1, tau_2, ... of `result_1` (odd: phi >= 1 - eps, even: phi <= eps). (K,) int.

    tau_0 = 0 is the start (``times[0]``) and is not returned; tau_1 is searched at t > tau_0.
    """
    if not (0.0 < eps < 1.0):
        raise ValueError(f"eps = {eps!r} is invalid: must lie in (0, 1)")
    phi = _series(phi, "phi")
    t = _times(times, phi.shape[0])
    hi = np.flatnonzero(phi >= 1.0 - eps)
    lo = np.flatnonzero(phi <= eps)
    out = []
    i = 0  # index of tau_{k-1}; candidates must be > i
    want_hi = True
    while True:
        cand = hi if want_hi else lo
        j = np.searchsorted(cand, i, side="right")
        if j >= cand.shape[0]:
            break
        i = int(cand[j])
        out.append(t[i])
        want_hi = not want_hi
    return np.asarray(out, dtype=np.int64)


def cycle_durations(taus: np.ndarray, t0: int = 0) -> np.ndarray:
    """tau_{2k+2} - tau_{2k}, k >= 0, with tau_0 = t0: the full order-disorder cycles."""
    taus = np.concatenate(([t0], np.asarray(taus, dtype=np.int64)))
    return np.diff(taus[0::2])


def recurrence_times(d_theta: np.ndarray, threshold: float = math.pi,
                     times: np.ndarray | None = None) -> np.ndarray:
    """tau_1 < tau_2 < ... of `result_org_1`: every t > tau_0 with d_theta(t) >= threshold."""
    d = _series(d_theta, "d_theta")
    t = _times(times, d.shape[0])
    idx = np.flatnonzero(d >= threshold)
    idx = idx[idx > 0]  # tau_1 > tau_0 = start
    return t[idx].astype(np.int64)


def recurrence_gaps(taus: np.ndarray, t0: int = 0) -> np.ndarray:
    """tau_i - tau_{i-1}, i >= 1, with tau_0 = t0."""
    return np.diff(np.concatenate(([t0], np.asarray(taus, dtype=np.int64))))


def survival(durations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Empirical S(t) = P(D > t) at t = 0 and at every distinct duration: ((m,), (m,)).

    S is right-continuous and steps down at each observed value; S(max D) = 0.
    """
    d = np.sort(np.asarray(durations, dtype=float))
    if d.size == 0:
        return np.zeros(0), np.zeros(0)
    t = np.unique(np.concatenate(([0.0], d)))
    s = 1.0 - np.searchsorted(d, t, side="right") / d.size
    return t, s


@dataclass(frozen=True)
class GeometricTail:
    """P(D > t) ~ P(D > t0) q^(t - t0) for t >= t0. rate = -log q (per step)."""

    q: float
    rate: float
    t0: float
    n_tail: int
    mean_excess: float

    def sf(self, t: np.ndarray, p0: float = 1.0) -> np.ndarray:
        """The fitted tail at t >= t0, scaled to P(D > t0) = p0."""
        return p0 * self.q ** (np.asarray(t, float) - self.t0)

    def to_dict(self) -> dict:
        return asdict(self)


def geometric_tail_fit(durations: np.ndarray, tail_quantile: float = 0.5,
                       min_count: int = 5) -> GeometricTail:
    """Maximum-likelihood geometric tail beyond the ``tail_quantile`` of the durations.

    With t0 that quantile, the excesses E = D - t0 of the durations D > t0 are modelled as
    geometric on {1, 2, ...} with P(E > s) = q^s, whose MLE is q = 1 - 1 / mean(E). Fewer than
    ``min_count`` tail samples (or a tail with mean(E) = 1, q = 0 exactly) give q = rate = nan.
    """
    if not (0.0 <= tail_quantile < 1.0):
        raise ValueError(f"tail_quantile = {tail_quantile!r} is invalid: must lie in [0, 1)")
    d = np.asarray(durations, dtype=float)
    if d.size == 0:
        return GeometricTail(math.nan, math.nan, math.nan, 0, math.nan)
    t0 = float(np.floor(np.quantile(d, tail_quantile))) if tail_quantile > 0 else 0.0
    e = d[d > t0] - t0
    if e.size < min_count:
        return GeometricTail(math.nan, math.nan, t0, int(e.size), math.nan)
    m = float(e.mean())
    q = 1.0 - 1.0 / m
    rate = -math.log(q) if q > 0 else math.nan
    return GeometricTail(q if q > 0 else math.nan, rate, t0, int(e.size), m)


def count_excursions(x: np.ndarray, threshold: float) -> int:
    """Number of maximal runs of consecutive samples with x < threshold."""
    below = _series(x, "x") < threshold
    if below.size == 0:
        return 0
    return int(below[0]) + int(np.count_nonzero(below[1:] & ~below[:-1]))


@dataclass(frozen=True)
class SwitchingStats:
    """Summary of the stopping times of one series."""

    n_times: int  # number of stopping times found
    n_durations: int  # number of complete durations
    mean_duration: float
    median_duration: float
    tail: GeometricTail

    def to_dict(self, prefix: str) -> dict:
        return {f"{prefix}_count": self.n_times, f"{prefix}_n_durations": self.n_durations,
                f"{prefix}_mean_duration": self.mean_duration,
                f"{prefix}_median_duration": self.median_duration,
                f"{prefix}_tail_rate": self.tail.rate, f"{prefix}_tail_q": self.tail.q}


def _stats(taus: np.ndarray, durations: np.ndarray, **fit) -> SwitchingStats:
    nan = math.nan
    return SwitchingStats(
        int(taus.size), int(durations.size),
        float(durations.mean()) if durations.size else nan,
        float(np.median(durations)) if durations.size else nan,
        geometric_tail_fit(durations, **fit),
    )


def switching_stats(phi: np.ndarray, eps: float, times: np.ndarray | None = None,
                    **fit) -> tuple[SwitchingStats, np.ndarray]:
    """Stats of the cycles tau_{2k+2} - tau_{2k} of `result_1`, and those durations."""
    taus = switching_times(phi, eps, times)
    t0 = int(_times(times, np.shape(phi)[0])[0]) if np.shape(phi)[0] else 0
    dur = cycle_durations(taus, t0)
    return _stats(taus, dur, **fit), dur


def recurrence_stats(d_theta: np.ndarray, threshold: float = math.pi,
                     times: np.ndarray | None = None, **fit) -> tuple[SwitchingStats, np.ndarray]:
    """Stats of the gaps tau_i - tau_{i-1} between recurrences of d_theta >= threshold."""
    taus = recurrence_times(d_theta, threshold, times)
    t0 = int(_times(times, np.shape(d_theta)[0])[0]) if np.shape(d_theta)[0] else 0
    gaps = recurrence_gaps(taus, t0)
    return _stats(taus, gaps, **fit), gaps
