"""The angle limit (Section 2.2): every control point inside [lower, upper]; holds for
all t (the convex hull)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splinemotion.limits.rows import Rows


@dataclass
class AngleLimit:
    """Section 2.2: every control point inside [lower, upper]."""

    lower: np.ndarray
    upper: np.ndarray
    name: str = "angle"
    holds: str = "for all t (the curve stays in the convex hull of its control points)"

    def excess(self, control_points: np.ndarray) -> np.ndarray:
        return np.maximum(control_points - self.upper, self.lower - control_points)

    def clamp(self, values: np.ndarray) -> np.ndarray:
        return np.clip(values, self.lower, self.upper)

    def filter_knot(self, control_points, k, fraction=1.0, free=None) -> None:
        rows = slice(k, k + 3)
        control_points[rows] = self.clamp(control_points[rows])

    def online(self, window: np.ndarray, inside: bool = True) -> None:
        window[3] = self.clamp(window[3])

    def linearized(self, window: np.ndarray, inside: bool = True) -> Rows:
        return Rows(None, self.lower.copy(), self.upper.copy(), [])
