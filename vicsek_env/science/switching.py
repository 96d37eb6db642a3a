"""Switching between order and disorder, and recurrences of spread, measured on a series.

Theorem `result_1`: for eps in (0, 1), with tau_0 = 0,

    tau_i = min{t > tau_{i-1} : phi(t) >= 1 - eps}   (i odd)
    tau_i = min{t > tau_{i-1} : phi(t) <= eps}       (i even)

and P(tau_{2k+2} - tau_{2k} > t) <= (1 - c)^floor(t / T): the cycle durations have a
geometric tail. Theorem `result_org_1`: tau_{i+1} = min{t > tau_i : d_theta(t) >= pi} and
the gaps tau_i - tau_{i-1} have a geometric tail too.

Here: the stopping times of a recorded series (``switching_times``, ``recurrence_times``),
the durations, the empirical survival function S(t) = P(D > t) (``survival``) and a fitted
geometric tail P(D > t) ~ C q^t (``geometric_tail_fit``, beyond a given quantile). Series
may be recorded with a stride: pass ``times`` (the time of each sample) and every result is in
steps.

Tails done properly (``tail_fit``): a spread gap or a switching cycle is a mixture (most gaps
one step long, a slow far tail), so a fit beyond a fixed quantile measures the mixture. The
threshold rule (Clauset, Shalizi and Newman 2009, for a geometric law): among the candidate
thresholds t0 = floor of the quantiles ``TAIL_QUANTILES`` of the durations that leave at least
``min_tail`` excesses, take the one whose maximum-likelihood geometric fit of the excesses
D - t0 has the smallest Kolmogorov-Smirnov distance to their empirical law. The rate comes
with its 95% profile-likelihood interval and the KS distance (the goodness of fit);
``plot_tail_fit`` draws the empirical survival function on log axes with the fit and its band;
``plot_tail_qq`` the goodness-of-fit figure, a Q-Q plot of the excesses against the fit.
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
    "TailFit",
    "tail_fit",
    "plot_tail_fit",
    "tail_qq",
    "plot_tail_qq",
    "TAIL_QUANTILES",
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
    """Summary of the stopping times of one series. ``tail``: the geometric fit beyond the
    given ``tail_quantile`` when one was given, else the fit of the threshold rule (``mle``);
    ``mle``: the ``tail_fit`` result (threshold rule, interval, KS distance)."""

    n_times: int  # number of stopping times found
    n_durations: int  # number of complete durations
    mean_duration: float
    median_duration: float
    tail: GeometricTail
    mle: TailFit | None = None

    def to_dict(self, prefix: str) -> dict:
        out = {f"{prefix}_count": self.n_times, f"{prefix}_n_durations": self.n_durations,
               f"{prefix}_mean_duration": self.mean_duration,
               f"{prefix}_median_duration": self.median_duration,
               f"{prefix}_tail_rate": self.tail.rate, f"{prefix}_tail_q": self.tail.q}
        if self.mle is not None:
            m = self.mle
            out |= {f"{prefix}_tail_t0": m.t0, f"{prefix}_tail_n": m.n_tail,
                    f"{prefix}_tail_rate_lo": m.rate_lo, f"{prefix}_tail_rate_hi": m.rate_hi,
                    f"{prefix}_tail_ks": m.ks}
        return out


def _stats(taus: np.ndarray, durations: np.ndarray, tail_quantile: float | None = None,
           min_count: int = 5, min_tail: int = 50) -> SwitchingStats:
    nan = math.nan
    mle = tail_fit(durations, min_tail=min_tail)
    if tail_quantile is None:  # the threshold rule
        tail = GeometricTail(mle.q, mle.rate, mle.t0, mle.n_tail, mle.mean_excess)
    else:
        tail = geometric_tail_fit(durations, tail_quantile, min_count)
    return SwitchingStats(
        int(taus.size), int(durations.size),
        float(durations.mean()) if durations.size else nan,
        float(np.median(durations)) if durations.size else nan,
        tail, mle,
    )


#: Candidate thresholds of ``tail_fit``: the floor of these quantiles of the durations.
TAIL_QUANTILES = (0.0, 0.5, 0.75, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995, 0.999)


@dataclass(frozen=True)
class TailFit:
    """A geometric tail P(D > t) = P(D > t0) q^(t - t0), t >= t0, fitted by maximum likelihood
    to the excesses D - t0 of the n_tail durations D > t0; t0 by the rule of ``tail_fit``.

    rate = -log q per step, [rate_lo, rate_hi] its 95% profile-likelihood interval; ks the
    Kolmogorov-Smirnov distance between the excesses' empirical law and the fit; p0 =
    P(D > t0) (empirical); rule: how t0 was chosen."""

    q: float
    rate: float
    rate_lo: float
    rate_hi: float
    t0: float
    n_tail: int
    mean_excess: float
    ks: float
    p0: float
    rule: str

    def sf(self, t: np.ndarray, p0: float | None = None) -> np.ndarray:
        """The fitted P(D > t) at t >= t0 (scaled to P(D > t0) = p0, default the empirical)."""
        return (self.p0 if p0 is None else p0) * self.q ** (np.asarray(t, float) - self.t0)

    def to_dict(self) -> dict:
        return asdict(self)


def _geom_loglik(p: float, n: int, s: float) -> float:
    """Log-likelihood of n excesses with sum s under P(E = k) = p (1 - p)^(k - 1)."""
    return n * math.log(p) + (s - n) * (math.log1p(-p) if p < 1 else (0.0 if s == n else -math.inf))


def _profile_interval(n: int, s: float, level_chi2: float = 3.841458820694124
                      ) -> tuple[float, float]:
    """95% profile-likelihood interval of p (the geometric parameter) from n excesses, sum s."""
    from scipy.optimize import brentq

    p_hat = n / s
    lmax = _geom_loglik(p_hat, n, s)

    def g(p):
        return 2.0 * (lmax - _geom_loglik(p, n, s)) - level_chi2

    tiny = 1e-300
    lo = brentq(g, tiny, p_hat) if g(tiny) > 0 else tiny
    if p_hat >= 1.0:
        return lo, 1.0
    hi = brentq(g, p_hat, 1.0 - 1e-15) if g(1.0 - 1e-15) > 0 else 1.0
    return lo, hi


def _fit_at(d: np.ndarray, t0: float) -> tuple[float, float, float, float, float, int, float]:
    e = d[d > t0] - t0
    n, s = int(e.size), float(e.sum())
    p = n / s
    q = 1.0 - p
    p_lo, p_hi = _profile_interval(n, s)
    rate = -math.log(q) if q > 0 else math.inf
    rate_lo = -math.log1p(-p_lo)
    rate_hi = -math.log1p(-p_hi) if p_hi < 1 else math.inf
    # KS distance between the empirical excess law and the geometric P(E > k) = q^k
    k = np.sort(e)
    emp_hi = np.arange(1, n + 1) / n           # F_n at k (right limit)
    emp_lo = np.arange(0, n) / n               # F_n just below k
    fit_at = 1.0 - q ** k                      # F(k)
    fit_below = 1.0 - q ** (k - 1)             # F(k - 1) = F just below k (integer support)
    ks = float(max(np.max(np.abs(emp_hi - fit_at)), np.max(np.abs(emp_lo - fit_below))))
    return q, rate, rate_lo, rate_hi, ks, n, s / n


def tail_fit(durations: np.ndarray, *, min_tail: int = 50,
             quantiles: tuple[float, ...] = TAIL_QUANTILES,
             t0: float | None = None) -> TailFit:
    """The geometric tail of ``durations`` by maximum likelihood above a threshold t0 chosen by
    the stated rule: among t0 = floor(quantile) for ``quantiles`` leaving >= ``min_tail``
    excesses, the one whose fit has the smallest KS distance (ties: the larger t0). ``t0``
    given: that threshold. Too few durations (fewer than ``min_tail``, or than 5 for a given t0)
    give nan."""
    d = np.asarray(durations, dtype=float)
    nan = math.nan
    if isinstance(min_tail, bool) or not isinstance(min_tail, int) or min_tail < 2:
        raise ValueError(f"min_tail = {min_tail!r} is invalid: must be an integer >= 2")
    if t0 is not None:
        cands, rule, need = [float(t0)], f"given t0 = {t0:g}", 5
    else:
        cands = sorted({float(np.floor(np.quantile(d, qq))) if qq > 0 else 0.0
                        for qq in quantiles}) if d.size else []
        rule, need = f"min KS over quantile thresholds, >= {min_tail} excesses", min_tail
    best = None
    for c in cands:
        if np.count_nonzero(d > c) < need:
            continue
        fit = _fit_at(d, c)
        if best is None or fit[4] <= best[1][4] + 1e-12:
            best = (c, fit)
    if best is None:
        return TailFit(nan, nan, nan, nan, nan if t0 is None else float(t0),
                       int(np.count_nonzero(d > (t0 or 0))) if d.size else 0, nan, nan, nan, rule)
    c, (q, rate, lo, hi, ks, n, m) = best
    return TailFit(q if q > 0 else nan, rate, lo, hi, c, n, m, ks, float(np.mean(d > c)), rule)


def plot_tail_fit(ax, durations: np.ndarray, fit: TailFit | None = None, *, label: str = "",
                  color=None, band: bool = True):
    """Goodness-of-fit figure: the empirical survival P(D > t) on log axes (steps), the
    fitted geometric tail from t0 (dashed) and its 95% band (shaded). Returns the line."""
    d = np.asarray(durations, dtype=float)
    if d.size < 2:
        return None
    fit = fit if fit is not None else tail_fit(d)
    t, sf = survival(d)
    line, = ax.step(t[:-1], sf[:-1], where="post", lw=0.9, color=color,
                    label=label + (f" (rate {fit.rate:.2g} [{fit.rate_lo:.2g}, {fit.rate_hi:.2g}]"
                                   f", KS {fit.ks:.2f})" if math.isfinite(fit.rate) else ""))
    if math.isfinite(fit.rate):
        tt = np.linspace(fit.t0, t[-1], 200)
        floor = 0.5 * float(sf[-2])
        ft = fit.sf(tt)
        keep = ft >= floor
        ax.plot(tt[keep], ft[keep], ls="--", lw=0.9, color=line.get_color())
        if band and math.isfinite(fit.rate_hi):
            lo = fit.p0 * np.exp(-fit.rate_hi * (tt - fit.t0))
            hi = fit.p0 * np.exp(-fit.rate_lo * (tt - fit.t0))
            ax.fill_between(tt[keep], np.maximum(lo[keep], floor), hi[keep],
                            color=line.get_color(), alpha=0.15, lw=0)
        ax.axvline(fit.t0, color=line.get_color(), ls=":", lw=0.6)
    ax.set_yscale("log")
    return line


def tail_qq(durations: np.ndarray, fit: TailFit) -> tuple[np.ndarray, np.ndarray]:
    """The Q-Q pairs of a tail fit: the sorted excesses E = D - t0 of the durations D > t0
    (m,) against the fitted geometric's quantiles at the plotting positions u_k = (k - 1/2)/m,
    Q(u) = ceil(log(1 - u) / log q) (the smallest k >= 1 with P(E <= k) >= u): ((m,), (m,)),
    (fitted, empirical). A fit that describes the tail puts them on the diagonal."""
    d = np.asarray(durations, dtype=float)
    if not math.isfinite(fit.q) or not (0 < fit.q < 1):
        return np.zeros(0), np.zeros(0)
    e = np.sort(d[d > fit.t0] - fit.t0)
    m = e.size
    u = (np.arange(1, m + 1) - 0.5) / m
    theo = np.maximum(np.ceil(np.log1p(-u) / math.log(fit.q) - 1e-12), 1.0)
    return theo, e


def plot_tail_qq(ax, durations: np.ndarray, fit: TailFit | None = None, *, label: str = "",
                 color=None):
    """Goodness-of-fit figure: the Q-Q plot of ``tail_qq`` (fitted geometric quantiles of the
    excesses on x, the observed excesses on y, log-log) with the diagonal. Returns the line."""
    d = np.asarray(durations, dtype=float)
    fit = fit if fit is not None else tail_fit(d)
    theo, emp = tail_qq(d, fit)
    if theo.size == 0:
        return None
    line, = ax.plot(theo, emp, ".", ms=2.5, color=color,
                    label=label + f" (n = {theo.size}, KS {fit.ks:.2f})")
    lo, hi = 1.0, float(max(theo.max(), emp.max()))
    ax.plot([lo, hi], [lo, hi], color="grey", lw=0.7, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    return line


def switching_stats(phi: np.ndarray, eps: float, times: np.ndarray | None = None,
                    **fit) -> tuple[SwitchingStats, np.ndarray]:
    """Stats of the cycles tau_{2k+2} - tau_{2k} of `result_1`, and those durations.
    ``fit``: ``tail_quantile`` (None: the threshold rule of ``tail_fit``), ``min_count``,
    ``min_tail``."""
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
