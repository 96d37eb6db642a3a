"""The uncertainty b of the control view, one vocabulary for every front-end, and the
log path-probability of Lemma `robust`.

    theta_i(t+1) = wrap(thetã_i(t) + u_i(t) + b_i(t)),   |b_i(t)| <= delta_i(t)

Modes (``UNCERTAINTIES``), per step and agent:
    uniform   b ~ U[-delta, delta] (default; with u = 0, delta = eta it is draw for draw the
              uniform noise of the uncontrolled model)
    zero      b = 0
    plus      b = +delta
    minus     b = -delta
    extreme   b = +-delta, a fair random sign
    noise     xi ~ the model's noise conditioned on [u - delta, u + delta], b = xi - u (the
              uncontrolled noisy model conditioned on the controller's event)
    adversary b from an adversary function ``fn(state, u, delta) -> b`` (a baseline's
              ``adverse_sign`` times delta in ``agents.rollout``), checked |b| <= delta
A mode may also be given per copy (a tuple of B modes), or directly as the function.

Randomness comes from one ``np.random.Generator`` for the whole batch, or from one generator
per copy (a sequence of B), so that copy b's draws do not depend on the other copies (how
``vicsek evaluate`` runs a batch of seeds, each as the env with that seed would).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.noise import Noise, UniformNoise
from vicsek_env.core.params import VicsekParams

__all__ = ["UNCERTAINTIES", "Adversary", "sample_uncertainty", "log_prob_agents",
           "log_path_prob", "uses_adversary"]

UNCERTAINTIES = ("uniform", "zero", "plus", "minus", "extreme", "noise", "adversary")

Adversary = Callable[[VicsekState, np.ndarray, np.ndarray], np.ndarray]


def uses_adversary(kind) -> bool:
    """Whether ``kind`` (a mode, a per-copy tuple or a function) needs an adversary function."""
    return kind == "adversary" or (isinstance(kind, tuple) and "adversary" in kind)


Rng = np.random.Generator | Sequence[np.random.Generator]


def _uniform01(rng: Rng, shape: tuple[int, int]) -> np.ndarray:
    """U[0, 1) draws (B, n): from one generator, or row b from copy b's own generator."""
    if isinstance(rng, np.random.Generator):
        return rng.random(shape)
    return np.stack([g.random(shape[1:]) for g in rng])


def _conditioned(params: VicsekParams, rng: Rng, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    if isinstance(rng, np.random.Generator):
        return params.noise.sample_interval(rng, lo, hi)
    return np.concatenate([params.noise.sample_interval(g, lo[b:b + 1], hi[b:b + 1])
                           for b, g in enumerate(rng)])


def _checked(b: np.ndarray, u: np.ndarray, delta: np.ndarray) -> np.ndarray:
    b = np.asarray(b, dtype=float)
    if b.shape != u.shape:
        raise ValueError(f"uncertainty adversary returned shape {b.shape}: expected {u.shape}")
    if not np.isfinite(b).all():
        raise ValueError("uncertainty adversary returned NaN or inf")
    over = np.abs(b) > delta * (1 + 1e-9)
    if over.any():
        idx = tuple(int(x) for x in np.argwhere(over)[0])
        raise ValueError(
            f"uncertainty adversary returned b{list(idx)} = {b[idx]!r}, outside "
            f"[-delta, delta] = [-{delta[idx]!r}, {delta[idx]!r}]"
        )
    return np.clip(b, -delta, delta)


def _one_mode(kind: str, params: VicsekParams, rng: Rng, state: VicsekState,
              u: np.ndarray, delta: np.ndarray, adversary: Adversary | None,
              r: np.ndarray | None = None) -> np.ndarray:
    if kind == "uniform":
        # numpy's uniform(low, high) is low + (high - low) * random(): written out (faster
        # with array bounds), and with delta = eta it is draw for draw UniformNoise(eta).sample.
        r = _uniform01(rng, delta.shape) if r is None else r
        return -delta + (delta + delta) * r
    if kind == "zero":
        return np.zeros_like(u)
    if kind == "plus":
        return np.array(delta, dtype=float, copy=True)
    if kind == "minus":
        return -delta
    if kind == "extreme":
        r = _uniform01(rng, u.shape) if r is None else r
        return np.where(r < 0.5, -delta, delta)
    if kind == "noise":
        xi = _conditioned(params, rng, u - delta, u + delta)
        return np.clip(xi - u, -delta, delta)
    if kind == "adversary":
        if adversary is None:
            raise ValueError("uncertainty = 'adversary' needs an adversary function "
                             "fn(state, u, delta) -> b (or give the function as uncertainty)")
        return _checked(adversary(state, u, delta), u, delta)
    raise ValueError(f"uncertainty = {kind!r} is invalid: must be one of {UNCERTAINTIES} or "
                     "callable")


def sample_uncertainty(
    kind: str | tuple[str, ...] | Adversary,
    params: VicsekParams,
    rng: Rng,
    state: VicsekState,
    u: np.ndarray,
    delta: np.ndarray,
    adversary: Adversary | None = None,
) -> np.ndarray:
    """b: (B, n), |b| <= delta, by ``kind`` (see the module docstring). u, delta: (B, n);
    rng: one generator, or one per copy."""
    if not isinstance(rng, np.random.Generator) and len(rng) != u.shape[0]:
        raise ValueError(f"rng is a sequence of {len(rng)} generators: expected one per copy, "
                         f"B = {u.shape[0]}")
    if callable(kind):
        return _checked(kind(state, u, delta), u, delta)
    if not isinstance(kind, tuple):
        return _one_mode(kind, params, rng, state, u, delta, adversary)
    modes = np.asarray(kind)
    if modes.shape != (u.shape[0],):
        raise ValueError(f"uncertainty has {modes.size} per-copy modes: expected one per copy, "
                         f"B = {u.shape[0]}")
    present = list(dict.fromkeys(kind))
    if len(present) == 1:
        return _one_mode(present[0], params, rng, state, u, delta, adversary)
    # One draw of the random numbers serves every random mode, so the stream does not depend
    # on which copies use which mode.
    r = _uniform01(rng, u.shape) if {"uniform", "extreme"} & set(present) else None
    b = np.zeros_like(u)
    for m in present:
        b = np.where((modes == m)[:, None], _one_mode(m, params, rng, state, u, delta, adversary,
                                                      r), b)
    return b


def log_prob_agents(noise: Noise, u: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """log P(xi_i in [u_i - delta_i, u_i + delta_i]) per agent: (B, n) (Lemma `robust`).

    Admissible (|u| <= eta - delta) uniform noise: exactly log(delta / eta)."""
    if isinstance(noise, UniformNoise):
        return np.log(delta / noise.eta)
    return noise.log_prob_interval(u - delta, u + delta)


def log_path_prob(noise: Noise, u: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Log of the lower bound on the probability that the noisy model follows this controlled
    step, summed over agents: (B,). For uniform noise it is sum_i log(delta_i / eta)."""
    return log_prob_agents(noise, u, delta).sum(axis=-1)
