"""The one frozen, validated parameter object of the model: ``VicsekParams``.

Units: positions and lengths (L, v, radii) in the same arbitrary length unit; headings and
noise in radians; time in steps. Every invalid value is rejected at construction with a
``ValueError`` naming the field, the value and the allowed range.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from vicsek_env.core.noise import CustomNoise, GaussianNoise, Noise, UniformNoise, ZeroNoise
from vicsek_env.core.validation import (
    check_array,
    check_int,
    check_nonneg_finite,
    check_positive_finite,
    plain_numbers,
)

__all__ = [
    "VicsekParams",
    "UniformRadius",
    "DefaultWeights",
    "LeaderFollowerWeights",
    "CustomWeights",
    "InitialCondition",
    "noise_from_dict",
    "PAPER_SIM",
]

System = Literal["I", "II"]
Boundary = Literal["periodic", "open"]


@dataclass(frozen=True)
class UniformRadius:
    """Per-agent radii drawn uniformly on [low, high] at every reset (the paper's Fig. 3: [0, 2])."""

    low: float
    high: float

    def __post_init__(self) -> None:
        plain_numbers(self)
        check_nonneg_finite("UniformRadius.low", self.low)
        check_nonneg_finite("UniformRadius.high", self.high)
        if self.high < self.low:
            raise ValueError(
                f"UniformRadius.high = {self.high!r} is invalid: must be >= low = {self.low!r}"
            )

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return rng.uniform(self.low, self.high, size=shape)

    def to_dict(self) -> dict:
        return {"kind": "uniform", "low": self.low, "high": self.high}


@dataclass(frozen=True)
class DefaultWeights:
    """f_ij = 1 when |X_i - X_j| <= r_i (i is its own neighbour), else 0."""

    def to_dict(self) -> dict:
        return {"kind": "default"}


@dataclass(frozen=True)
class LeaderFollowerWeights:
    """Leader-follower weights (the paper, after System II).

    ``leader_of[i]`` is agent i's leader (-1: i follows nobody and uses default weights).
    A follower i has f_ii = 1 and f_ij = ``gain`` for its leader j when j is inside r_i;
    with ``exclusive`` (the paper's rule) f_ik = 0 for every other k, otherwise the other
    neighbours keep weight 1.
    """

    leader_of: tuple[int, ...]
    gain: float = 10.0
    exclusive: bool = True

    def __post_init__(self) -> None:
        plain_numbers(self)
        lo = self.leader_of
        if isinstance(lo, (str, bytes)) or not isinstance(lo, (tuple, list, np.ndarray)) \
                or np.ndim(lo) != 1:
            raise ValueError(
                f"LeaderFollowerWeights.leader_of = {lo!r} is invalid: must be a sequence of "
                "agent indices (ints, -1: no leader), one per agent"
            )
        if len(lo) < 2:
            raise ValueError(
                f"LeaderFollowerWeights.leader_of = {lo!r} is invalid: must have one entry per "
                "agent, at least 2 (n >= 2)"
            )
        for i, j in enumerate(lo):
            if isinstance(j, (bool, np.bool_)) or not isinstance(j, (int, np.integer)):
                raise ValueError(
                    f"LeaderFollowerWeights.leader_of[{i}] = {j!r} is invalid: must be an "
                    f"integer, -1 or another agent's index in [0, {len(lo) - 1}]"
                )
        object.__setattr__(self, "leader_of", tuple(int(x) for x in lo))
        check_positive_finite("LeaderFollowerWeights.gain", self.gain)
        if not isinstance(self.exclusive, (bool, np.bool_)):
            raise ValueError(
                f"LeaderFollowerWeights.exclusive = {self.exclusive!r} is invalid: must be "
                "True or False"
            )
        object.__setattr__(self, "exclusive", bool(self.exclusive))
        for i, j in enumerate(self.leader_of):
            if j != -1 and not (0 <= j < len(self.leader_of)) or j == i:
                raise ValueError(
                    f"LeaderFollowerWeights.leader_of[{i}] = {j!r} is invalid: must be -1 or "
                    f"another agent's index in [0, {len(self.leader_of) - 1}]"
                )

    @classmethod
    def single_leader(cls, n: int, leader: int = 0, gain: float = 10.0, exclusive: bool = True):
        """Every agent but ``leader`` follows ``leader``."""
        return cls(tuple(-1 if i == leader else leader for i in range(n)), gain, exclusive)

    def to_dict(self) -> dict:
        return {
            "kind": "leader_follower",
            "leader_of": list(self.leader_of),
            "gain": self.gain,
            "exclusive": self.exclusive,
        }


@dataclass(frozen=True)
class CustomWeights:
    """A user weight function, called per copy:

    ``fn(positions (n, 2), headings (n,), radii (n,), neighbours (n, n) bool) -> (n, n)``
    with ``neighbours[i, j]`` true when |X_i - X_j| <= r_i. The result is checked every step
    against (i) f_ii > 0 and (ii) f_ij = 0 outside r_i, and f_ij >= 0 finite. Dense: O(n^2).
    """

    fn: Callable[..., np.ndarray]
    label: str = "custom"

    def __post_init__(self) -> None:
        plain_numbers(self)
        if not callable(self.fn):
            raise ValueError(f"CustomWeights.fn = {self.fn!r} is invalid: must be callable")

    def to_dict(self) -> dict:
        return {"kind": "custom", "label": self.label}


@dataclass(frozen=True)
class InitialCondition:
    """How ``reset`` draws the state.

    ``kind="uniform"``: the paper's, positions uniform in [0, region)^2 (region defaults to L
    for the periodic box and is required on the open plane) and headings uniform on [-pi, pi).
    ``kind="given"``: ``positions`` (n, 2) and ``headings`` (n,) as given, the same for every copy.
    """

    kind: Literal["uniform", "given"] = "uniform"
    region: float | None = None
    positions: tuple[tuple[float, float], ...] | None = None
    headings: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        plain_numbers(self)
        if self.kind not in ("uniform", "given"):
            raise ValueError(
                f"InitialCondition.kind = {self.kind!r} is invalid: must be 'uniform' or 'given'"
            )
        if self.region is not None:
            check_positive_finite("InitialCondition.region", self.region)
        if self.kind != "given":
            for name in ("positions", "headings"):
                if getattr(self, name) is not None:
                    raise ValueError(
                        f"InitialCondition.{name} = {_short(getattr(self, name))} does not apply "
                        f"to kind = {self.kind!r} (it draws them): leave it None, or use "
                        "kind='given'"
                    )
        if self.kind == "given":
            if self.positions is None or self.headings is None:
                raise ValueError(
                    "InitialCondition(kind='given') needs both positions and headings"
                )
            pos = check_array("InitialCondition.positions", self.positions, (None, 2))
            hd = check_array("InitialCondition.headings", self.headings, (pos.shape[0],))
            if np.any(hd < -math.pi) or np.any(hd >= math.pi):
                raise ValueError(
                    "InitialCondition.headings is invalid: every heading must lie in [-pi, pi)"
                )
            object.__setattr__(self, "positions", tuple(map(tuple, pos.tolist())))
            object.__setattr__(self, "headings", tuple(hd.tolist()))

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"kind": self.kind, "region": self.region}
        if self.kind == "given":
            d["positions"] = [list(p) for p in self.positions]
            d["headings"] = list(self.headings)
        return d


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


RadiusSpec = float | tuple[float, ...] | UniformRadius
WeightSpec = DefaultWeights | LeaderFollowerWeights | CustomWeights


@dataclass(frozen=True)
class VicsekParams:
    """All constants of Systems I and II (`m1`, `m1_new`, `model1`).

    Fields (units):
        n: number of agents, >= 2.
        system: "I" (atan2 of weighted sums of sin/cos, the original Vicsek rule) or "II"
            (weighted linear mean of the headings).
        boundary: "periodic" (box [0, L)^2, minimal-image distances) or "open" (the plane).
        L: box side (length). On the open plane it is only the default initial region.
        v: speed (length / step), > 0.
        radius: interaction radius r_i (length, >= 0): one value, one per agent, or a
            ``UniformRadius`` sampled at each reset.
        weights: f_ij, see ``DefaultWeights``, ``LeaderFollowerWeights``, ``CustomWeights``.
        noise: the heading noise xi_i(t) (``UniformNoise(eta)`` half-width eta, the default
            eta = 0.5; ``GaussianNoise``; ``CustomNoise``; ``ZeroNoise``).
        initial: the initial condition (``InitialCondition``).
    """

    n: int = 40
    system: System = "I"
    boundary: Boundary = "periodic"
    L: float = 5.0
    v: float = 0.03
    radius: RadiusSpec = 1.0
    weights: WeightSpec = field(default_factory=DefaultWeights)
    noise: Noise = field(default_factory=lambda: UniformNoise(0.5))
    initial: InitialCondition = field(default_factory=InitialCondition)

    def __post_init__(self) -> None:
        plain_numbers(self)
        check_int("VicsekParams.n", self.n, 2, "an integer >= 2")
        if self.system not in ("I", "II"):
            raise ValueError(f"VicsekParams.system = {self.system!r} is invalid: must be 'I' or 'II'")
        if self.boundary not in ("periodic", "open"):
            raise ValueError(
                f"VicsekParams.boundary = {self.boundary!r} is invalid: must be 'periodic' or 'open'"
            )
        check_positive_finite("VicsekParams.L", self.L, "a finite box side > 0")
        check_positive_finite("VicsekParams.v", self.v, "a finite speed > 0")
        r = self.radius
        if isinstance(r, UniformRadius):
            pass
        elif isinstance(r, (list, tuple, np.ndarray)):
            arr = check_array("VicsekParams.radius", r, (self.n,))
            if np.any(arr < 0):
                i = int(np.argmax(arr < 0))
                raise ValueError(
                    f"VicsekParams.radius[{i}] = {float(arr[i])!r} is invalid: radii must be >= 0"
                )
            object.__setattr__(self, "radius", tuple(arr.tolist()))
        else:
            check_nonneg_finite("VicsekParams.radius", r, "a finite radius >= 0")
            object.__setattr__(self, "radius", float(r))
        if not isinstance(self.weights, (DefaultWeights, LeaderFollowerWeights, CustomWeights)):
            raise ValueError(
                f"VicsekParams.weights = {self.weights!r} is invalid: must be DefaultWeights, "
                "LeaderFollowerWeights or CustomWeights"
            )
        if isinstance(self.weights, LeaderFollowerWeights) and len(self.weights.leader_of) != self.n:
            raise ValueError(
                f"VicsekParams.weights.leader_of has {len(self.weights.leader_of)} entries: "
                f"expected n = {self.n}"
            )
        if not isinstance(self.noise, Noise):
            raise ValueError(
                f"VicsekParams.noise = {self.noise!r} is invalid: must be a vicsek_env.core.noise.Noise"
            )
        if not isinstance(self.initial, InitialCondition):
            raise ValueError(
                f"VicsekParams.initial = {self.initial!r} is invalid: must be an InitialCondition"
            )
        if self.initial.kind == "given" and len(self.initial.headings) != self.n:
            raise ValueError(
                f"VicsekParams.initial has {len(self.initial.headings)} agents: expected n = {self.n}"
            )
        if self.initial.kind == "given" and self.boundary == "periodic":
            pos = np.asarray(self.initial.positions)
            if np.any(pos < 0) or np.any(pos >= self.L):
                raise ValueError(
                    f"VicsekParams.initial.positions is invalid: must lie in [0, L) = [0, {self.L})"
                )

    # ---- derived quantities -------------------------------------------------------------
    @property
    def periodic(self) -> bool:
        return self.boundary == "periodic"

    @property
    def initial_region(self) -> float:
        """Side (length) of the square [0, region)^2 the uniform start draws positions in:
        ``initial.region``, or L; never more than L in the periodic box."""
        region = self.initial.region if self.initial.region is not None else self.L
        return min(region, self.L) if self.periodic else region

    @property
    def box(self) -> float | None:
        """L for the periodic box, None on the open plane (the core's convention)."""
        return float(self.L) if self.periodic else None

    @property
    def eta(self) -> float:
        return float(self.noise.eta)

    @property
    def r_max(self) -> float:
        r = self.radius
        if isinstance(r, UniformRadius):
            return float(r.high)
        if isinstance(r, tuple):
            return float(max(r))
        return float(r)

    def sample_radii(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        """radii: (B, n)."""
        r = self.radius
        if isinstance(r, UniformRadius):
            return r.sample(rng, (batch, self.n))
        return np.broadcast_to(np.asarray(r, dtype=float), (batch, self.n)).copy()

    def replace(self, **changes: Any) -> VicsekParams:
        from dataclasses import replace

        return replace(self, **changes)

    def to_dict(self) -> dict:
        r = self.radius
        return {
            "n": self.n,
            "system": self.system,
            "boundary": self.boundary,
            "L": self.L,
            "v": self.v,
            "radius": r.to_dict() if isinstance(r, UniformRadius) else r,
            "weights": self.weights.to_dict(),
            "noise": self.noise.to_dict(),
            "initial": self.initial.to_dict(),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> VicsekParams:
        """Inverse of ``to_dict`` (custom noise and weights cannot be rebuilt from JSON). A
        missing key or a part that is not a dict is a ValueError naming it."""
        d = _as_dict("VicsekParams.from_dict: the params", d)
        r = d.get("radius", 1.0)
        if isinstance(r, dict):
            r = UniformRadius(_key(r, "low", "radius"), _key(r, "high", "radius"))
        elif isinstance(r, list):
            r = tuple(r)
        w = _as_dict("VicsekParams.from_dict: weights", d.get("weights", {"kind": "default"}))
        kind = _key(w, "kind", "weights")
        if kind == "default":
            weights: WeightSpec = DefaultWeights()
        elif kind == "leader_follower":
            lo = _key(w, "leader_of", "weights")
            weights = LeaderFollowerWeights(
                tuple(lo) if isinstance(lo, list) else lo, w.get("gain", 10.0),
                w.get("exclusive", True))
        else:
            raise ValueError(f"weights of kind {kind!r} cannot be rebuilt from a dict")
        ini = _as_dict("VicsekParams.from_dict: initial", d.get("initial", {"kind": "uniform"}))
        pos, hd = ini.get("positions"), ini.get("headings")
        initial = InitialCondition(
            kind=_key(ini, "kind", "initial"),
            region=ini.get("region"),
            positions=tuple(tuple(x) if isinstance(x, list) else x for x in pos)
            if isinstance(pos, list) and pos else pos or None,
            headings=tuple(hd) if isinstance(hd, list) and hd else hd or None,
        )
        return cls(
            n=_key(d, "n"),
            system=_key(d, "system"),
            boundary=_key(d, "boundary"),
            L=_key(d, "L"),
            v=_key(d, "v"),
            radius=r,
            weights=weights,
            noise=noise_from_dict(_key(d, "noise")),
            initial=initial,
        )


def _as_dict(what: str, d: Any) -> dict:
    if not isinstance(d, dict):
        raise ValueError(f"{what} = {_short(d)} is invalid: must be a dict")
    return d


def _key(d: dict, key: str, where: str | None = None,
         caller: str = "VicsekParams.from_dict") -> Any:
    """``d[key]``, or a ValueError naming the missing key (``where``: the sub-dict's name)."""
    if key not in d:
        name = f"{where}.{key}" if where else key
        raise ValueError(f"{caller}: the key {name!r} is missing (keys given: "
                         f"{sorted(map(str, d))})")
    return d[key]


def noise_from_dict(d: dict) -> Noise:
    d = _as_dict("noise_from_dict: noise", d)
    kind = d.get("kind")
    if kind == "uniform":
        return UniformNoise(_key(d, "eta", "noise", "noise_from_dict"))
    if kind == "gaussian":
        if "std" not in d and "variance" not in d:
            _key(d, "std", "noise", "noise_from_dict")
        return GaussianNoise(std=d["std"], eta=d.get("eta")) if "std" in d \
            else GaussianNoise(variance=d["variance"], eta=d.get("eta"))
    if kind == "zero":
        return ZeroNoise()
    if kind == "custom":
        raise ValueError("custom noise cannot be rebuilt from a dict")
    raise ValueError(f"noise kind = {kind!r} is invalid: must be uniform, gaussian or zero")


# Re-exported for convenience: the noise classes live in vicsek_env.core.noise.
__all__ += ["UniformNoise", "GaussianNoise", "CustomNoise", "ZeroNoise"]


#: The paper's Section `sim` setting, as ``VicsekParams`` fields: periodic box L = 5, speed
#: v = 0.01, radius r = 1, noise uniform on [-0.6, 0.6] (eta = 0.6 is the half-width), n = 40
#: (Figs 1 and 3 use 10 to 80; ``vicsek reproduce`` varies n, the system and the noise).
PAPER_SIM: dict[str, Any] = {
    "n": 40, "system": "I", "boundary": "periodic", "L": 5.0, "v": 0.01, "radius": 1.0,
    "noise": UniformNoise(0.6),
}
