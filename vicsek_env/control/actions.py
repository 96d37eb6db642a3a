"""Actions of the control view: their box, the one validator and the clip into the admissible
set, shared by every front-end (PettingZoo dicts, the VecEnv, the Gymnasium form, the
baselines in ``agents``).

A front-end only reshapes its input into (B, n, a) (a = 1: u; a = 2: (u, delta)); the engine
validates it once with ``check_actions`` and clips it with ``clip_actions``:

    fixed:    |u_i| <= eta - delta                 (delta fixed by the config)
    adaptive: delta_i in [delta_min, eta], then |u_i| <= eta - delta_i

With ``action_scale="normalized"`` every component lies in [-1, 1] (the box Gymnasium's
checker recommends) and maps affinely onto the same set (``denormalize_actions``):

    fixed:    u_i = a_i0 (eta - delta)
    adaptive: delta_i = delta_min + (a_i1 + 1) / 2 (eta - delta_min),  u_i = a_i0 (eta - delta_i)

``clip_actions`` clips the components into [-1, 1] first (counted as absolute actions are),
then maps them; ``normalize_actions`` is the inverse map, for absolute controllers (the
baselines of ``agents``) driving a normalised env.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numba import njit

from vicsek_env.control.config import ControlConfig
from vicsek_env.core import kernel_cache
from vicsek_env.core._kernels import all_finite
from vicsek_env.core.params import VicsekParams

__all__ = ["CLIP_TOL", "action_bounds", "check_actions", "clip_actions", "clip_normalized",
           "stack_agent_actions", "normalize_actions", "denormalize_actions"]

#: An action component counts as clipped only if it lies outside its bound by more than this
#: fraction of eta: float32 action spaces round their bounds, which is not a real violation.
CLIP_TOL = 1e-6


def _resolved(cfg: ControlConfig, params: VicsekParams) -> ControlConfig:
    return cfg if cfg.delta is not None and cfg.delta_min is not None else cfg.resolved(params)


def action_bounds(cfg: ControlConfig, params: VicsekParams) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds of one agent's action: fixed (u,) in [-(eta - delta), eta - delta];
    adaptive (u, delta) in [-(eta - delta_min), eta - delta_min] x [delta_min, eta];
    ``action_scale="normalized"``: [-1, 1] per component."""
    cfg = _resolved(cfg, params)
    if cfg.action_scale == "normalized":
        return np.full(cfg.action_dim, -1.0), np.full(cfg.action_dim, 1.0)
    eta = params.eta
    if cfg.action_mode == "fixed":
        m = eta - cfg.delta
        return np.array([-m]), np.array([m])
    m = eta - cfg.delta_min
    return np.array([-m, cfg.delta_min]), np.array([m, eta])


@njit(cache=True)
def _inside(a: np.ndarray, lo: float, hi: float) -> bool:
    """lo <= a <= hi at every entry of a (B, n, k) array, in one compiled pass: False at the
    first entry outside, NaN included (the engine's test for its fast step and for
    fixed-delta actions that need no clip)."""
    for b in range(a.shape[0]):
        for i in range(a.shape[1]):
            for k in range(a.shape[2]):
                if not (lo <= a[b, i, k] <= hi):
                    return False
    return True


def _default_label(index: tuple[int, ...]) -> str:
    return f"actions[{', '.join(map(str, index))}]"


def check_actions(actions: Any, B: int, n: int, action_dim: int,
                  label: Callable[[tuple[int, ...]], str] = _default_label) -> np.ndarray:
    """Actions as a float64 (B, n, action_dim) array; ValueError on dtype, shape, NaN, inf.

    ``label(index)`` names an offending entry in the message (a front-end passes its own
    names: the agent's key, the VecEnv slot)."""
    a = np.asarray(actions)
    if a.dtype.kind not in "fiu":
        raise ValueError(
            f"actions have dtype {a.dtype}: expected a real number type (float or int)"
        )
    if a.shape != (B, n, action_dim):
        raise ValueError(f"actions have shape {a.shape}: expected {(B, n, action_dim)}")
    a = a.astype(np.float64, copy=False)
    # (B, n a): the core's one finiteness pass (a view unless the caller's layout is odd).
    if not all_finite(a.reshape(B, -1)):
        bad = tuple(int(x) for x in np.argwhere(~np.isfinite(a))[0])
        raise ValueError(
            f"{label(bad)} = {a[bad]!r} is invalid: it contains NaN or inf (must be finite)"
        )
    return a


_NDARRAY = {np.ndarray}


def stack_agent_actions(values: Sequence[Any], names: Sequence[str], action_dim: int) -> np.ndarray:
    """One action per agent (arrays or array-likes of shape (action_dim,)) -> (n, action_dim).

    The conversion step of dict front-ends; a value of the wrong dtype or shape is named by
    its agent. Values are not checked for finiteness here: ``check_actions`` does that."""
    shape = (action_dim,)
    # Fast path, C-level passes: all numpy arrays of a numeric dtype stacking to (n, a).
    if set(map(type, values)) == _NDARRAY and all(v.dtype.kind in "fiu" for v in values):
        try:
            arr = np.array(values)
        except ValueError:
            arr = None
        if arr is not None and arr.shape == (len(values), action_dim):
            return arr
    for name, x in zip(names, values):
        arr_x = np.asarray(x)
        if arr_x.dtype.kind not in "fiu":
            raise ValueError(f"actions[{name!r}] = {x!r} has dtype {arr_x.dtype}: "
                             "expected float or int")
        if arr_x.shape != shape:
            raise ValueError(f"actions[{name!r}] has shape {arr_x.shape}: expected {shape}")
    return np.array([np.asarray(x) for x in values])


def denormalize_actions(a: np.ndarray, cfg: ControlConfig, params: VicsekParams
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Normalised actions a (..., action_dim), components in [-1, 1], as absolute (u, delta),
    each (...): fixed u = a0 (eta - delta); adaptive delta = delta_min + (a1 + 1) / 2
    (eta - delta_min), u = a0 (eta - delta). A pure affine map: no check, no clip (components
    outside [-1, 1] map outside the admissible set; ``clip_actions`` clips before mapping)."""
    cfg = _resolved(cfg, params)
    a = np.asarray(a, float)
    eta = params.eta
    if cfg.action_mode == "fixed":
        return a[..., 0] * (eta - cfg.delta), np.full(a.shape[:-1], cfg.delta)
    delta = cfg.delta_min + (a[..., 1] + 1.0) * (0.5 * (eta - cfg.delta_min))
    # a1 = 1 must give delta = eta exactly (then u = 0), not eta plus a rounding error.
    delta = np.minimum(delta, eta)
    return a[..., 0] * (eta - delta), delta


def normalize_actions(u: np.ndarray, delta: np.ndarray | None, cfg: ControlConfig,
                      params: VicsekParams) -> np.ndarray:
    """Absolute (u, delta), each (...), as the normalised actions a (..., action_dim) that
    ``denormalize_actions`` maps back onto them (the inverse map, unchecked and unclipped:
    an inadmissible (u, delta) gives components outside [-1, 1], which the env clips and
    counts as it would the absolute action). Fixed mode ignores ``delta`` (may be None): the
    env's delta is the config's. Where eta - delta = 0 (u must be 0) a0 = 0; where
    eta = delta_min (delta must be eta) a1 = 1."""
    cfg = _resolved(cfg, params)
    u = np.asarray(u, float)
    eta = params.eta
    if cfg.action_mode == "fixed":
        m = eta - cfg.delta
        a0 = u / m if m > 0 else np.zeros_like(u)
        return a0[..., None]
    delta = np.broadcast_to(np.asarray(delta, float), u.shape)
    m = eta - delta
    with np.errstate(divide="ignore", invalid="ignore"):
        a0 = np.where(m > 0, u / np.where(m > 0, m, 1.0), 0.0)
    span = eta - cfg.delta_min
    a1 = (2.0 * (delta - cfg.delta_min) / span - 1.0) if span > 0 else np.ones_like(u)
    return np.stack((a0, a1), axis=-1)


def clip_normalized(a: np.ndarray) -> np.ndarray:
    """Normalised actions clipped into the box [-1, 1] (any shape): the box of
    ``action_scale="normalized"``, before ``denormalize_actions`` maps it."""
    return np.minimum(np.maximum(a, -1.0), 1.0)


def clip_actions(
    actions: np.ndarray, cfg: ControlConfig, params: VicsekParams, tol: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip (B, n, a) actions into the admissible set: (u, delta, clipped), each (B, n).

    Adaptive mode clips delta into [delta_min, eta] first, then u into +-(eta - delta_i).
    ``clipped`` is true where some component was out of range by more than ``tol``
    (default CLIP_TOL * eta). ``action_scale="normalized"``: every component is clipped into
    [-1, 1] (counted beyond tol / eta, i.e. CLIP_TOL by default: the same fraction of its
    range), then mapped by ``denormalize_actions``; u and delta are the absolute values.
    """
    eta = params.eta
    tol = CLIP_TOL * eta if tol is None else tol
    if cfg.action_scale == "normalized":
        tol_n = tol / eta
        a = clip_normalized(actions)
        clipped = (np.abs(actions) > 1.0 + tol_n).any(axis=-1)
        u, delta = denormalize_actions(a, cfg, params)
        return u, delta, clipped
    if cfg.action_mode == "fixed":
        delta = np.full(actions.shape[:2], cfg.delta)
        raw_u = actions[..., 0]
        m = eta - cfg.delta
        u = np.minimum(np.maximum(raw_u, -m), m)
        clipped = np.abs(raw_u) > m + tol
        return u, delta, clipped
    raw_u, raw_d = actions[..., 0], actions[..., 1]
    delta = np.clip(raw_d, cfg.delta_min, eta)
    m = eta - delta
    u = np.clip(raw_u, -m, m)
    clipped = (np.abs(raw_u) > m + tol) | (raw_d < cfg.delta_min - tol) | (raw_d > eta + tol)
    return u, delta, clipped

# Last: every kernel above keyed on all kernel sources (``core.kernel_cache``).
kernel_cache.seal(globals())
