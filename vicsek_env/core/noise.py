"""Noise distributions of the heading update (the paper's xi_i(t), condition `noise_cond_2`).

Every distribution can draw samples through a numpy ``Generator`` and give the probability
``P(xi in [a, b])``, which the control view needs (Lemma `robust`: a controlled step with
control u and uncertainty width delta is followed by the noisy model with probability at least
``P(xi in [u - delta, u + delta])``). ``eta`` is the half-width of the interval on which the
density is bounded below, the paper's eta (not Vicsek 1995's full width).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from vicsek_env.core.validation import check_positive_finite, plain_numbers

__all__ = ["Noise", "UniformNoise", "GaussianNoise", "CustomNoise", "ZeroNoise"]

#: The stds whose variance std^2 is a finite float64 > 0 (about 2.2e-162 to 1.3e154).
_STD_MIN = math.sqrt(5e-324) * 1.0000001
_STD_MAX = math.sqrt(1.7976931348623157e308) * 0.9999999
_ETA_MAX = 1.7976931348623157e308 / 2  # a uniform draw needs its width 2 eta finite


class Noise:
    """Interface of a heading-noise distribution (independent across agents and steps)."""

    name: str = "noise"
    eta: float

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        raise NotImplementedError

    def cdf(self, x: np.ndarray) -> np.ndarray:
        """P(xi <= x), elementwise."""
        raise NotImplementedError

    def prob_interval(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """P(xi in [a, b]) elementwise (continuous distributions: open or closed is the same)."""
        return np.clip(self.cdf(np.asarray(b, float)) - self.cdf(np.asarray(a, float)), 0.0, 1.0)

    def log_prob_interval(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return np.log(self.prob_interval(a, b))

    def sample_interval(
        self, rng: np.random.Generator, a: np.ndarray, b: np.ndarray
    ) -> np.ndarray:
        """Draw xi conditioned on xi in [a, b], elementwise (inverse-CDF by default)."""
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        lo, hi = self.cdf(a), self.cdf(b)
        q = lo + (hi - lo) * rng.random(np.broadcast(a, b).shape)
        return np.clip(self.ppf(q), a, b)

    def ppf(self, q: np.ndarray) -> np.ndarray:
        """Inverse CDF; needed by ``sample_interval``."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        return {"kind": self.name}


@dataclass(frozen=True)
class UniformNoise(Noise):
    """xi uniform on [-eta, eta] (the original Vicsek model; eta is the half-width, radians)."""

    eta: float
    name: str = field(default="uniform", init=False)

    def __post_init__(self) -> None:
        plain_numbers(self)
        check_positive_finite("UniformNoise.eta", self.eta, "a finite half-width > 0 (radians)")
        if not math.isfinite(2.0 * self.eta):  # the draw's width, high - low
            raise ValueError(f"UniformNoise.eta = {self.eta!r} is invalid: must be a half-width "
                             f"in (0, {_ETA_MAX:.4g}] (radians), so that 2 eta is finite")

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return rng.uniform(-self.eta, self.eta, size=shape)

    def cdf(self, x: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(x, float) + self.eta) / (2.0 * self.eta), 0.0, 1.0)

    def ppf(self, q: np.ndarray) -> np.ndarray:
        return -self.eta + 2.0 * self.eta * np.asarray(q, float)

    def sample_interval(self, rng, a, b):
        a = np.maximum(np.asarray(a, float), -self.eta)
        b = np.minimum(np.asarray(b, float), self.eta)
        return a + (b - a) * rng.random(np.broadcast(a, b).shape)

    @property
    def mean(self) -> float:
        return 0.0

    @property
    def variance(self) -> float:
        return self.eta**2 / 3.0

    @property
    def density_lower_bound(self) -> float:
        """The paper's rho for one agent: the density on [-eta, eta]."""
        return 1.0 / (2.0 * self.eta)

    def to_dict(self) -> dict:
        return {"kind": "uniform", "eta": self.eta}


@dataclass(frozen=True)
class GaussianNoise(Noise):
    """xi ~ N(0, std^2). Give exactly one of ``std`` and ``variance`` (radians, radians^2).

    The paper's Fig. 4 caption speaks of "variance delta"; which of the two it means is not
    stated, so the caller names it. ``eta`` (default 3 std) is the half-width of the region
    [-eta, eta] used by the control view: any eta > 0 satisfies `noise_cond_2` for a
    non-degenerate Gaussian, with rho = the density at eta.
    """

    std: float | None = None
    variance: float | None = None
    eta: float | None = None
    name: str = field(default="gaussian", init=False)

    def __post_init__(self) -> None:
        plain_numbers(self)
        if (self.std is None) == (self.variance is None):
            raise ValueError(
                f"GaussianNoise needs exactly one of std and variance, got std={self.std!r}, "
                f"variance={self.variance!r}"
            )
        if self.std is not None:
            check_positive_finite("GaussianNoise.std", self.std, "a finite value > 0 (radians)")
            std = float(self.std)
        else:
            check_positive_finite(
                "GaussianNoise.variance", self.variance, "a finite value > 0 (radians^2)"
            )
            std = math.sqrt(float(self.variance))
        var = std * std
        if not (math.isfinite(var) and var > 0.0):  # std^2 under- or overflows float64
            name, value = ("std", self.std) if self.std is not None \
                else ("variance", self.variance)
            raise ValueError(
                f"GaussianNoise.{name} = {value!r} is invalid: its variance std^2 = {var!r} is "
                f"not a finite number > 0 in float64; std must lie in [{_STD_MIN:.3g}, "
                f"{_STD_MAX:.3g}] (radians)"
            )
        object.__setattr__(self, "std", std)
        object.__setattr__(self, "variance", var)
        if self.eta is None:
            object.__setattr__(self, "eta", 3.0 * std)
        check_positive_finite("GaussianNoise.eta", self.eta, "a finite half-width > 0 (radians)")

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return rng.normal(0.0, self.std, size=shape)

    def cdf(self, x: np.ndarray) -> np.ndarray:
        return special.ndtr(np.asarray(x, float) / self.std)

    def ppf(self, q: np.ndarray) -> np.ndarray:
        return self.std * special.ndtri(np.asarray(q, float))

    def prob_interval(self, a, b):
        # Use the upper tail where it is more accurate (both ends far in one tail).
        a = np.asarray(a, float) / self.std
        b = np.asarray(b, float) / self.std
        upper = special.ndtr(-a) - special.ndtr(-b)
        lower = special.ndtr(b) - special.ndtr(a)
        return np.clip(np.where(a > 0, upper, lower), 0.0, 1.0)

    @property
    def mean(self) -> float:
        return 0.0

    @property
    def density_lower_bound(self) -> float:
        return math.exp(-0.5 * (self.eta / self.std) ** 2) / (self.std * math.sqrt(2 * math.pi))

    def to_dict(self) -> dict:
        return {"kind": "gaussian", "std": self.std, "variance": self.variance, "eta": self.eta}


@dataclass(frozen=True)
class ZeroNoise(Noise):
    """No noise at all (the deterministic model); only for the simulator, not the control view."""

    eta: float = 0.0
    name: str = field(default="zero", init=False)

    def __post_init__(self) -> None:
        plain_numbers(self)
        if isinstance(self.eta, bool) or not isinstance(self.eta, (int, float)) \
                or self.eta != 0:
            raise ValueError(f"ZeroNoise.eta = {self.eta!r} is invalid: must be 0 (there is no "
                             "noise); for noise of half-width eta use UniformNoise(eta)")
        object.__setattr__(self, "eta", 0.0)

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return np.zeros(shape)

    def cdf(self, x):
        return (np.asarray(x, float) >= 0).astype(float)

    def to_dict(self) -> dict:
        return {"kind": "zero"}


@dataclass(frozen=True)
class CustomNoise(Noise):
    """A user distribution.

    ``sampler(rng, shape) -> ndarray`` draws samples, ``cdf(x) -> ndarray`` gives P(xi <= x)
    (so P(xi in [a, b]) = cdf(b) - cdf(a)), optional ``ppf(q)`` its inverse (for conditioned
    sampling), ``eta`` the half-width on which the density is bounded below.
    """

    sampler: Callable[[np.random.Generator, tuple[int, ...]], np.ndarray]
    cdf_fn: Callable[[np.ndarray], np.ndarray]
    eta: float
    ppf_fn: Callable[[np.ndarray], np.ndarray] | None = None
    label: str = "custom"
    name: str = field(default="custom", init=False)

    def __post_init__(self) -> None:
        plain_numbers(self)
        if not callable(self.sampler):
            raise ValueError(f"CustomNoise.sampler = {self.sampler!r} is invalid: must be callable")
        if not callable(self.cdf_fn):
            raise ValueError(f"CustomNoise.cdf_fn = {self.cdf_fn!r} is invalid: must be callable")
        check_positive_finite("CustomNoise.eta", self.eta, "a finite half-width > 0 (radians)")

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        out = np.asarray(self.sampler(rng, shape), dtype=float)
        if out.shape != tuple(shape):
            raise ValueError(
                f"CustomNoise.sampler returned shape {out.shape}, expected {tuple(shape)}"
            )
        if not np.all(np.isfinite(out)):
            raise ValueError("CustomNoise.sampler returned NaN or inf")
        return out

    def cdf(self, x):
        return np.asarray(self.cdf_fn(np.asarray(x, float)), dtype=float)

    def ppf(self, q):
        if self.ppf_fn is None:
            raise ValueError(
                "CustomNoise.ppf_fn is None: conditioned sampling needs the inverse CDF"
            )
        return np.asarray(self.ppf_fn(np.asarray(q, float)), dtype=float)

    def to_dict(self) -> dict:
        return {"kind": "custom", "label": self.label, "eta": self.eta}
