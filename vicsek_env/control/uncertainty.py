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
from typing import Any

import numpy as np

from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.noise import Noise, UniformNoise
from vicsek_env.core.params import VicsekParams

__all__ = ["UNCERTAINTIES", "Adversary", "sample_uncertainty", "check_rng", "check_generator",
           "log_prob_agents", "log_path_prob", "uses_adversary"]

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
    rng: one generator, or one per copy. If anything raises (a bad rng, an adversary that
    fails or breaks its bound, a custom noise's failing inverse CDF), no generator has
    moved: a retry draws what the failed call would have."""
    gens = check_rng(rng, u.shape[0])
    if callable(kind):
        return _checked(kind(state, u, delta), u, delta)
    if not isinstance(kind, tuple):
        if kind == "noise":  # user code (the noise's ppf) may fail after some draws
            return _restoring(gens, _one_mode, kind, params, rng, state, u, delta, adversary)
        return _one_mode(kind, params, rng, state, u, delta, adversary)
    modes = np.asarray(kind)
    if modes.shape != (u.shape[0],):
        raise ValueError(f"uncertainty has {modes.size} per-copy modes: expected one per copy, "
                         f"B = {u.shape[0]}")
    present = list(dict.fromkeys(kind))
    if len(present) == 1:
        return sample_uncertainty(present[0], params, rng, state, u, delta, adversary)
    # The adversary first: it draws nothing, so if it fails no generator has moved.
    adv = (_one_mode("adversary", params, rng, state, u, delta, adversary)
           if "adversary" in present else None)
    return _restoring(gens, _mixed, modes, present, params, rng, state, u, delta, adversary,
                      adv) if "noise" in present else \
        _mixed(modes, present, params, rng, state, u, delta, adversary, adv)


def check_rng(rng: Rng, B: int) -> list[np.random.Generator]:
    """The generators of ``rng`` (one, or a sequence of B: one per copy), or a ValueError
    naming what is wrong, before anything is drawn."""
    if isinstance(rng, np.random.Generator):
        return [rng]
    if isinstance(rng, (list, tuple)):
        if len(rng) != B:
            raise ValueError(f"rng is a sequence of {len(rng)} generators: expected one per "
                             f"copy, B = {B}")
        return [check_generator(f"rng[{k}]", g) for k, g in enumerate(rng)]
    check_generator("rng", rng, f" or a list of B = {B} of them, one per copy")


def check_generator(field: str, value: Any, more: str = "") -> np.random.Generator:
    """``value`` if it is a numpy Generator, else a ValueError naming ``field`` (``more``
    ends the message: the other forms allowed)."""
    if not isinstance(value, np.random.Generator):
        raise ValueError(f"{field} = {value!r} is invalid: must be a numpy.random.Generator "
                         f"(np.random.default_rng(seed)){more}")
    return value


def _restoring(gens: list[np.random.Generator], fn: Callable, *args):
    """fn(*args), with every generator put back where it was if fn raises."""
    saved = [g.bit_generator.state for g in gens]
    try:
        return fn(*args)
    except BaseException:
        for g, st in zip(gens, saved):
            g.bit_generator.state = st
        raise


def _mixed(modes: np.ndarray, present: list[str], params: VicsekParams, rng: Rng,
           state: VicsekState, u: np.ndarray, delta: np.ndarray,
           adversary: Adversary | None, adv: np.ndarray | None) -> np.ndarray:
    """b of per-copy modes, more than one present."""
    # One draw of the random numbers serves every random mode, so the stream does not depend
    # on which copies use which mode.
    r = _uniform01(rng, u.shape) if {"uniform", "extreme"} & set(present) else None
    b = np.zeros_like(u)
    for m in present:
        bm = adv if m == "adversary" else _one_mode(m, params, rng, state, u, delta,
                                                    adversary, r)
        b = np.where((modes == m)[:, None], bm, b)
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
