"""The simulator core: parameters, noise, dynamics, neighbour search, metrics, target sets and
the interaction graph, as plain functions on batched numpy arrays (B copies of n agents).

Nothing here imports gymnasium, pettingzoo, torch, ray or stable-baselines3: the core is usable
(and tested) without the RL stack.
"""

from vicsek_env.core.dynamics import (
    RunScratch,
    VicsekModel,
    VicsekState,
    aligned_headings,
    initial_state,
    noisy_step,
    run_steps,
    step,
    wrap_angle,
)
from vicsek_env.core.metrics import covering_arc, order_parameter
from vicsek_env.core.noise import CustomNoise, GaussianNoise, UniformNoise, ZeroNoise
from vicsek_env.core.params import (
    CustomWeights,
    DefaultWeights,
    InitialCondition,
    LeaderFollowerWeights,
    UniformRadius,
    VicsekParams,
)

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
    "run_steps",
    "RunScratch",
    "step",
    "wrap_angle",
    "order_parameter",
    "covering_arc",
]
