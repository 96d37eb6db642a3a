"""Turn, vortex, bifurcation and merging (Section `Subsection_def2`, Theorems `turn_1`,
`vortex_1`) detected on a trajectory of headings.

The paper's words: a *turn* is all agents gradually changing their headings from one angle to
another within a finite time, the two angles differing by more than a given value (e.g.
pi/2), the agents staying nearly synchronised throughout; a *vortex* is a turn whose change
exceeds 2 pi; a *bifurcation* is a nearly synchronised group separating into two groups
with different directions, each nearly synchronised; *merging* is the reverse. Here those
words become these definitions, every threshold a parameter:

* synchronised at t:  d_theta(t) <= ``sync_bound`` (all headings in an arc of that length).
* psi(t): the mean heading (atan2 of the summed unit vectors), U(t) its unwrapped version
  (consecutive samples differ by less than pi, so sample often enough).
* **turn** [t0, t1]: synchronised at every sample of [t0, t1], t1 - t0 <= ``window`` (None:
  no limit), and |U(t1) - U(t0)| >= ``angle`` (default pi/2). Events are reported greedily,
  each at the earliest t1 at which some admissible t0 exists (t0 the extreme of U that gives
  it), and do not overlap: the next event starts at or after the previous t1.
* **vortex**: a turn with ``angle`` = ``rotation`` (default 2 pi); consecutive ones in the
  same direction within one synchronised run, U going back by at most ``slack`` (default
  pi/4) between them, are chained into one vortex [first t0, last t1], so a long rotation
  is one vortex whose value is its whole rotation and whose duration is t1 - t0.
* two groups at t: cut the circle of headings at its two largest empty gaps; the two arcs
  are the groups. They are *two synchronised groups* when the whole is not synchronised,
  each arc has length <= ``sync_bound`` and at least ``min_group`` agents, and their mean
  headings are at least ``separation`` apart (on the circle). If positions are given, the
  groups must in addition have no edge between them in G(t) (no agent of one inside the
  radius of an agent of the other).
* Label each sample "one" (synchronised), "two" (two synchronised groups) or neither. Drop
  the neither samples; in what remains, a "one" followed by a "two" is a **bifurcation**
  [t0 = last "one", t1 = first "two"], a "two" followed by a "one" is a **merging**, each
  when t1 - t0 <= ``window`` (None: no limit). The identity of the agents in the groups is
  not tracked.

Inputs are series of B = 1 trajectories: headings (T, n) (e.g. ``simulate(...,
snapshot_every=1).snapshot_headings[:, 0]``), with optional ``times`` (T,).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from vicsek_env.core import kernel_cache
from vicsek_env.core.metrics import covering_arc, mean_heading

__all__ = [
    "Event",
    "turns",
    "vortices",
    "two_groups",
    "group_labels",
    "bifurcations_and_mergings",
    "bifurcations",
    "mergings",
    "detect_events",
]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Event:
    """One detected event: kind, start and end time (steps), and its size (radians)."""

    kind: str  # "turn", "vortex", "bifurcation", "merging"
    t0: int
    t1: int
    value: float  # turn/vortex: signed rotation U(t1) - U(t0); bifurcation/merging: separation

    @property
    def duration(self) -> int:
        return self.t1 - self.t0


def _times(times, T: int) -> np.ndarray:
    if times is None:
        return np.arange(T, dtype=np.int64)
    t = np.asarray(times, dtype=np.int64)
    if t.shape != (T,):
        raise ValueError(f"times has shape {t.shape}: expected ({T},)")
    if T > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("times is invalid: must be strictly increasing")
    return t


def _headings(h) -> np.ndarray:
    a = np.asarray(h, dtype=float)
    if a.ndim != 2 or a.shape[1] < 2:
        raise ValueError(f"headings has shape {a.shape}: expected (T, n) with n >= 2")
    return a


def _check_pos(name: str, x: float) -> float:
    if not (isinstance(x, (int, float, np.floating)) and math.isfinite(x) and x > 0):
        raise ValueError(f"{name} = {x!r} is invalid: must be a finite number > 0")
    return float(x)


def _window(window) -> int:
    if window is None:
        return np.iinfo(np.int64).max
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window = {window!r} is invalid: must be an integer >= 1 or None")
    return int(window)


@njit(cache=True)
def _scan_turns(U, sync, times, angle, window):  # pragma: no cover - compiled
    """Greedy earliest-end turns; monotone deques hold the min and max of U on [lo, t]."""
    T = U.shape[0]
    qmin = np.empty(T, np.int64)
    qmax = np.empty(T, np.int64)
    out0 = np.empty(T, np.int64)
    out1 = np.empty(T, np.int64)
    n_ev = 0
    hmin = tmin = hmax = tmax = 0  # deque heads and tails (empty when head == tail)
    lo = 0  # earliest admissible start index
    for t in range(T):
        if not sync[t]:
            hmin = tmin = hmax = tmax = 0
            lo = t + 1
            continue
        while times[t] - times[lo] > window:
            lo += 1
        while hmin < tmin and qmin[hmin] < lo:
            hmin += 1
        while hmax < tmax and qmax[hmax] < lo:
            hmax += 1
        while hmin < tmin and U[qmin[tmin - 1]] >= U[t]:
            tmin -= 1
        qmin[tmin] = t
        tmin += 1
        while hmax < tmax and U[qmax[tmax - 1]] <= U[t]:
            tmax -= 1
        qmax[tmax] = t
        tmax += 1
        t0 = -1
        if U[t] - U[qmin[hmin]] >= angle:
            t0 = qmin[hmin]
        elif U[qmax[hmax]] - U[t] >= angle:
            t0 = qmax[hmax]
        if t0 >= 0:
            out0[n_ev] = t0
            out1[n_ev] = t
            n_ev += 1
            lo = t  # the next event starts at or after this one's end
            hmin = hmax = 0
            qmin[0] = t
            qmax[0] = t
            tmin = tmax = 1
    return out0[:n_ev], out1[:n_ev]


def _psi_arc(headings, psi, d_theta):
    if headings is not None:
        h = _headings(headings)
        return mean_heading(h), covering_arc(h)
    if psi is None or d_theta is None:
        raise ValueError("give headings (T, n), or both psi (T,) and d_theta (T,)")
    psi = np.asarray(psi, float)
    d_theta = np.asarray(d_theta, float)
    if psi.ndim != 1 or psi.shape != d_theta.shape:
        raise ValueError(f"psi {psi.shape} and d_theta {d_theta.shape} must be equal 1-D shapes")
    return psi, d_theta


def turns(headings: np.ndarray | None = None, *, angle: float = math.pi / 2,
          sync_bound: float = math.pi / 2, window: int | None = None,
          times: np.ndarray | None = None, psi: np.ndarray | None = None,
          d_theta: np.ndarray | None = None) -> list[Event]:
    """Turns (see the module docstring). headings: (T, n), or the series psi and d_theta (T,)."""
    angle = _check_pos("angle", angle)
    sync_bound = _check_pos("sync_bound", sync_bound)
    psi, arc = _psi_arc(headings, psi, d_theta)
    t = _times(times, psi.shape[0])
    if psi.shape[0] == 0:
        return []
    U = np.unwrap(psi)  # differences within a synchronised run are what matter
    i0, i1 = _scan_turns(U, arc <= sync_bound, t, angle, _window(window))
    return [Event("turn", int(t[a]), int(t[b]), float(U[b] - U[a])) for a, b in zip(i0, i1)]


def vortices(headings: np.ndarray | None = None, *, rotation: float = TWO_PI,
             sync_bound: float = math.pi / 2, window: int | None = None,
             slack: float = math.pi / 4, times: np.ndarray | None = None,
             psi: np.ndarray | None = None, d_theta: np.ndarray | None = None) -> list[Event]:
    """Vortices: chains of same-direction turns of ``rotation`` (default 2 pi).

    Two consecutive such turns are chained when they lie in one synchronised run and U goes
    back by at most ``slack`` between the end of one and the start of the next. A vortex's
    value is U(t1) - U(t0) over the chain, its duration t1 - t0.
    """
    rotation = _check_pos("rotation", rotation)
    slack = _check_pos("slack", slack)
    sync_bound = _check_pos("sync_bound", sync_bound)
    psi, arc = _psi_arc(headings, psi, d_theta)
    t = _times(times, psi.shape[0])
    if psi.shape[0] == 0:
        return []
    U = np.unwrap(psi)
    sync = arc <= sync_bound
    i0, i1 = _scan_turns(U, sync, t, rotation, _window(window))
    chains: list[list[int]] = []
    for a, b in zip(i0, i1):
        if chains:
            pa, pb = chains[-1]
            same_dir = np.sign(U[b] - U[a]) == np.sign(U[pb] - U[pa])
            if same_dir and sync[pb: a + 1].all() and abs(U[a] - U[pb]) <= slack:
                chains[-1][1] = int(b)
                continue
        chains.append([int(a), int(b)])
    return [Event("vortex", int(t[a]), int(t[b]), float(U[b] - U[a])) for a, b in chains]


def _circ_dist(a, b):
    d = np.abs((a - b + math.pi) % TWO_PI - math.pi)
    return d


def two_groups(headings: np.ndarray) -> dict[str, np.ndarray]:
    """Split each sample's headings at the two largest circular gaps. headings: (T, n).

    Returns ``member`` (T, n) bool (True: group A), ``arc_a``, ``arc_b`` (T,) arc lengths,
    ``size_a``, ``size_b`` (T,) and ``mean_a``, ``mean_b`` (T,) circular mean headings.
    """
    h = _headings(headings)
    T, n = h.shape
    order = np.argsort(h, axis=1)
    s = np.take_along_axis(h, order, axis=1)
    gaps = np.empty_like(s)
    gaps[:, :-1] = np.diff(s, axis=1)
    gaps[:, -1] = s[:, 0] + TWO_PI - s[:, -1]  # the gap after the last point
    top2 = np.argsort(gaps, axis=1, kind="stable")[:, -2:]
    k1, k2 = top2.min(axis=1), top2.max(axis=1)
    pos = np.arange(n)[None, :]
    in_a_sorted = (pos > k1[:, None]) & (pos <= k2[:, None])  # points k1+1 .. k2
    member = np.zeros((T, n), bool)
    np.put_along_axis(member, order, in_a_sorted, axis=1)
    rows = np.arange(T)
    arc_a = s[rows, k2] - s[rows, (k1 + 1) % n]
    arc_b = TWO_PI - gaps[rows, k1] - gaps[rows, k2] - arc_a
    c, si = np.cos(h), np.sin(h)
    mean_a = np.arctan2((si * member).sum(1), (c * member).sum(1))
    mean_b = np.arctan2((si * ~member).sum(1), (c * ~member).sum(1))
    size_a = member.sum(1)
    return {"member": member, "arc_a": arc_a, "arc_b": np.maximum(arc_b, 0.0),
            "size_a": size_a, "size_b": n - size_a, "mean_a": mean_a, "mean_b": mean_b}


def group_labels(headings: np.ndarray, *, sync_bound: float = math.pi / 2,
                 separation: float = math.pi / 2, min_group: int = 1,
                 positions: np.ndarray | None = None, radii: np.ndarray | None = None,
                 box: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: label 1 ("one" synchronised group), 2 ("two" groups) or 0; and separation.

    positions (T, n, 2) and radii (n,) or (T, n) (with ``box``: L or None) add the condition
    that no edge of G(t) joins the two groups.
    """
    h = _headings(headings)
    sync_bound = _check_pos("sync_bound", sync_bound)
    separation = _check_pos("separation", separation)
    if isinstance(min_group, bool) or not isinstance(min_group, (int, np.integer)) or min_group < 1:
        raise ValueError(f"min_group = {min_group!r} is invalid: must be an integer >= 1")
    one = covering_arc(h) <= sync_bound
    g = two_groups(h)
    sep = _circ_dist(g["mean_a"], g["mean_b"])
    two = (~one & (g["arc_a"] <= sync_bound) & (g["arc_b"] <= sync_bound)
           & (np.minimum(g["size_a"], g["size_b"]) >= min_group) & (sep >= separation))
    if positions is not None:
        from vicsek_env.core.neighbors import neighbor_lists

        pos = np.asarray(positions, float)
        if pos.shape != h.shape + (2,):
            raise ValueError(f"positions has shape {pos.shape}: expected {h.shape + (2,)}")
        if radii is None:
            raise ValueError("radii is needed with positions")
        r = np.broadcast_to(np.asarray(radii, float), h.shape)
        for t in np.flatnonzero(two):
            nb = neighbor_lists(pos[t][None], r[t][None].copy(), box)
            i = nb.rows
            j = nb.indices
            m = g["member"][t]
            if np.any(m[i] != m[j]):
                two[t] = False
    labels = np.where(one, 1, np.where(two, 2, 0)).astype(np.int8)
    return labels, sep


def bifurcations_and_mergings(headings: np.ndarray, *, sync_bound: float = math.pi / 2,
                              separation: float = math.pi / 2, min_group: int = 1,
                              window: int | None = None, times: np.ndarray | None = None,
                              positions: np.ndarray | None = None,
                              radii: np.ndarray | None = None,
                              box: float | None = None) -> list[Event]:
    """Bifurcations (one -> two) and mergings (two -> one), in time order."""
    labels, sep = group_labels(headings, sync_bound=sync_bound, separation=separation,
                               min_group=min_group, positions=positions, radii=radii, box=box)
    t = _times(times, labels.shape[0])
    w = _window(window)
    idx = np.flatnonzero(labels > 0)
    out = []
    for a, b in zip(idx[:-1], idx[1:]):
        la, lb = labels[a], labels[b]
        if la == lb or t[b] - t[a] > w:
            continue
        if la == 1:
            out.append(Event("bifurcation", int(t[a]), int(t[b]), float(sep[b])))
        else:
            out.append(Event("merging", int(t[a]), int(t[b]), float(sep[a])))
    return out


def bifurcations(headings: np.ndarray, **kw) -> list[Event]:
    """Only the bifurcations of ``bifurcations_and_mergings``."""
    return [e for e in bifurcations_and_mergings(headings, **kw) if e.kind == "bifurcation"]


def mergings(headings: np.ndarray, **kw) -> list[Event]:
    """Only the mergings of ``bifurcations_and_mergings``."""
    return [e for e in bifurcations_and_mergings(headings, **kw) if e.kind == "merging"]


def detect_events(headings: np.ndarray, *, turn_angle: float = math.pi / 2,
                  vortex_rotation: float = TWO_PI, sync_bound: float = math.pi / 2,
                  separation: float = math.pi / 2, min_group: int = 1,
                  window: int | None = None, times: np.ndarray | None = None,
                  positions: np.ndarray | None = None, radii: np.ndarray | None = None,
                  box: float | None = None) -> dict[str, list[Event]]:
    """All four detectors over one trajectory: {"turn", "vortex", "bifurcation", "merging"}."""
    h = _headings(headings)
    psi, arc = mean_heading(h), covering_arc(h)
    bm = bifurcations_and_mergings(h, sync_bound=sync_bound, separation=separation,
                                   min_group=min_group, window=window, times=times,
                                   positions=positions, radii=radii, box=box)
    return {
        "turn": turns(psi=psi, d_theta=arc, angle=turn_angle, sync_bound=sync_bound,
                      window=window, times=times),
        "vortex": vortices(psi=psi, d_theta=arc, rotation=vortex_rotation,
                           sync_bound=sync_bound, window=window, times=times),
        "bifurcation": [e for e in bm if e.kind == "bifurcation"],
        "merging": [e for e in bm if e.kind == "merging"],
    }

# Last: every kernel above keyed on all kernel sources (``core.kernel_cache``).
kernel_cache.seal(globals())
