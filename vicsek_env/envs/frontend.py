"""What the one-copy front-ends (the PettingZoo env and the Gymnasium form) share over their
engine: the global state, rendering, closing, and the error for a call that needs a reset."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from vicsek_env.core.validation import check_seed

__all__ = ["ResetNeeded", "OneCopyFrontEnd", "RESET_OPTIONS", "check_reset"]

#: The keys ``reset(options=...)`` takes; any other key raises ValueError.
RESET_OPTIONS = ("state",)
#: Accepted and ignored: PettingZoo's own API test (``parallel_api_test``, ``api_test``)
#: probes ``reset(options={"options": 1})``.
IGNORED_OPTIONS = ("options",)


def check_reset(seed: Any, options: Any) -> Any:
    """Validate ``reset(seed, options)`` before anything is touched: the seed (None or an
    integer >= 0 of any size), the options (None or a dict whose keys are in
    ``RESET_OPTIONS``). Returns ``options["state"]`` (None when absent)."""
    if seed is not None:
        check_seed("seed", seed)
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise ValueError(f"options = {options!r} is invalid: must be a dict or None")
    unknown = [k for k in options if k not in RESET_OPTIONS + IGNORED_OPTIONS]
    if unknown:
        raise ValueError(f"options has unknown keys {sorted(map(repr, unknown))}: allowed are "
                         + ", ".join(map(repr, RESET_OPTIONS)))
    return options.get("state")


class ResetNeeded(RuntimeError):
    """step() was called before reset() or after the episode ended."""


class OneCopyFrontEnd:
    """Mixin over ``self.core`` (a one-copy ``ControlledVicsek``), ``self.render_mode`` and
    ``self._renderer`` (an ``EngineRenderer``)."""

    def _started(self, what: str) -> None:
        if self.core.state is None:
            raise ResetNeeded(f"{what}() called before reset(): call reset() first")

    def state(self) -> np.ndarray:
        """The global state (4 n,) float32: positions (x, y per agent), headings, radii."""
        self._started("state")
        return self.core.global_state()[0]

    def render(self):
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None: nothing to render",
                          stacklevel=2)
            return None
        self._started("render")
        return self._renderer.draw(self.core)

    def close(self) -> None:
        self._renderer.close()
