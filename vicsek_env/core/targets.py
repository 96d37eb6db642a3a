"""The paper's target sets, each defined once, with the one tolerance the controllers and the
env share.

    S1_alpha   = {max_i |theta_i| <= alpha / 2}          ordered, centred on heading 0
    S2_eps     = {phi <= eps}                             disordered
    S3_alpha   = {d_theta < alpha}                        (S3_pi)^c = {d_theta >= pi}: spread
    turned     = {max_i |wrap(theta_i - psi)| <= alpha/2} S1_alpha rotated to heading psi
    disconnected: G(t) not weakly connected               (``vicsek_env.core.graph``)

The closed sets take ``TARGET_TOL`` of slack, so a controller that lands on the closed edge
of its band (a proof's "<=") is in the set despite rounding; S3_alpha is strict (an open
starting set), so it takes none. Each predicate is written on the measure it compares
(``max |theta|``, phi, d_theta), so a caller that already has the measure (the control
engine) and one that has headings (the baselines) run the same comparison.
"""

from __future__ import annotations

import math

import numpy as np

from vicsek_env.core.dynamics import wrap_angle
from vicsek_env.core.metrics import covering_arc, order_parameter

__all__ = [
    "TARGET_TOL",
    "ordered_within",
    "disordered_within",
    "spread_at_least",
    "in_S1",
    "in_S2",
    "in_S3",
    "spread_reached",
    "turned_within",
    "max_abs_heading",
]

#: Slack of the closed target sets (radians, or units of phi), shared by env and controllers.
TARGET_TOL = 1e-9

PI = math.pi


def max_abs_heading(headings: np.ndarray) -> np.ndarray:
    """max_i |theta_i|: (..., n) -> (...)."""
    return np.max(np.abs(headings), axis=-1)


def ordered_within(max_abs: np.ndarray, alpha: float, tol: float = TARGET_TOL) -> np.ndarray:
    """S1_alpha from max_i |theta_i|: max_abs <= alpha / 2 (+ tol)."""
    return max_abs <= alpha / 2.0 + tol


def disordered_within(phi: np.ndarray, eps: float, tol: float = TARGET_TOL) -> np.ndarray:
    """S2_eps from phi: phi <= eps (+ tol)."""
    return phi <= eps + tol


def spread_at_least(d_theta: np.ndarray, width: float = PI,
                    tol: float = TARGET_TOL) -> np.ndarray:
    """(S3_width)^c from d_theta: d_theta >= width (- tol)."""
    return d_theta >= width - tol


def in_S1(headings: np.ndarray, alpha: float, tol: float = TARGET_TOL) -> np.ndarray:
    """S1_alpha = {max_i |theta_i| <= alpha / 2}. (..., n) -> (...) bool."""
    return ordered_within(max_abs_heading(headings), alpha, tol)


def in_S2(headings: np.ndarray, eps: float, tol: float = TARGET_TOL) -> np.ndarray:
    """S2_eps = {phi <= eps} (disordered). (..., n) -> (...) bool."""
    return disordered_within(order_parameter(headings), eps, tol)


def in_S3(headings: np.ndarray, alpha: float = PI) -> np.ndarray:
    """S3_alpha = {d_theta < alpha}, strict (the spread lemmas' starting set)."""
    return covering_arc(headings) < alpha


def spread_reached(headings: np.ndarray, width: float = PI,
                   tol: float = TARGET_TOL) -> np.ndarray:
    """d_theta >= width: the complement of S3_width (the spread target for width = pi)."""
    return spread_at_least(covering_arc(headings), width, tol)


def turned_within(headings: np.ndarray, psi: float, alpha: float,
                  tol: float = TARGET_TOL) -> np.ndarray:
    """S1_alpha rotated to heading psi: max_i |wrap(theta_i - psi)| <= alpha / 2 (+ tol)."""
    return ordered_within(max_abs_heading(wrap_angle(np.asarray(headings, float) - psi)),
                          alpha, tol)
