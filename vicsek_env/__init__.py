"""vicsek-env: the Vicsek model (Systems I and II of G. Chen, *Small noise may diversify
collective motion in Vicsek model*) as a simulator, a control problem and a PettingZoo env."""

import vicsek_env.gym_env  # noqa: F401, I001  (registers the Gymnasium vicsek_env/<task>-v0 ids)
from vicsek_env.metrics import covering_arc, order_parameter
from vicsek_env.model import (
    VicsekModel,
    VicsekState,
    aligned_headings,
    initial_state,
    noisy_step,
    step,
    wrap_angle,
)
from vicsek_env.noise import CustomNoise, GaussianNoise, UniformNoise, ZeroNoise
from vicsek_env.params import (
    CustomWeights,
    DefaultWeights,
    InitialCondition,
    LeaderFollowerWeights,
    UniformRadius,
    VicsekParams,
)
from vicsek_env.registry import list_envs, make  # registers the vicsek/<task>-v0 ids

__version__ = "0.1.0"

__all__ = [
    "VicsekParams",
    "VicsekState",
    "VicsekModel",
    "UniformRadius",
    "DefaultWeights",
    "LeaderFollowerWeights",
    "CustomWeights",
    "InitialCondition",
    "UniformNoise",
    "GaussianNoise",
    "CustomNoise",
    "ZeroNoise",
    "aligned_headings",
    "initial_state",
    "noisy_step",
    "step",
    "wrap_angle",
    "order_parameter",
    "covering_arc",
    "make",
    "list_envs",
]
