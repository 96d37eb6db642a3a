"""The Gymnasium spaces of the control view, built once per env from its engine: one agent's
observation and action boxes and the global state box. Every front-end (PettingZoo,
Gymnasium, SB3 VecEnv) takes its spaces from here."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from vicsek_env.control.engine import ControlledVicsek
from vicsek_env.core.params import VicsekParams

__all__ = ["agent_spaces", "state_space"]


def agent_spaces(core: ControlledVicsek) -> tuple[spaces.Box, spaces.Box]:
    """(observation, action) Box of one agent, float32 (bounds: the engine's)."""
    obs = spaces.Box(core.obs_low, core.obs_high, dtype=np.float32)
    act = spaces.Box(core.action_low.astype(np.float32), core.action_high.astype(np.float32),
                     dtype=np.float32)
    return obs, act


def state_space(params: VicsekParams) -> spaces.Box:
    """The global state (4 n,) float32: positions (x, y per agent), headings, radii; bounds
    [0, L] (periodic; open: +-inf), [-pi, pi], [0, r_max]."""
    n = params.n
    pos_hi = params.L if params.periodic else np.inf
    pos_lo = 0.0 if params.periodic else -np.inf
    low = np.concatenate([np.full(2 * n, pos_lo), np.full(n, -math.pi), np.zeros(n)])
    high = np.concatenate([np.full(2 * n, pos_hi), np.full(n, math.pi), np.full(n, params.r_max)])
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
