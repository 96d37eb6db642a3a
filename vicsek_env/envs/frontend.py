"""What the one-copy front-ends (the PettingZoo env and the Gymnasium form) share over their
engine: the global state, rendering, closing, and the error for a call that needs a reset."""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["ResetNeeded", "OneCopyFrontEnd"]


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
