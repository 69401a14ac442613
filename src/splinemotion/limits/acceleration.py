"""The acceleration limit (beyond the paper) on the control points.

The acceleration of a uniform cubic B-spline is a degree-1 B-spline: linear on every period,
its values at the knots the second-derivative control points (p[k] - 2 p[k+1] + p[k+2]) / T^2
(``bspline.knot_accelerations``).
Bounding those bounds the acceleration for all t, exactly.

Online (one newest point at a time) the bound alone is not enough: a joint moving towards its
angle limit must start braking early. The online forms therefore also keep a stopping
continuation within the angle limits: from the newest point, the control-point step shrinks by
``limit * T^2`` per period (the largest deceleration) until it is zero. If the previous point
kept its own continuation inside, the first point of that continuation is always allowed
(recursive feasibility): the online box is never empty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splinemotion import bspline
from splinemotion.limits.angle import AngleLimit
from splinemotion.limits.rows import Rows


def stopping_reach(room: np.ndarray, step: np.ndarray) -> np.ndarray:
    """The largest control-point step d >= 0 (rad) from which braking by ``step`` per period
    (d, d - step, ... down to 0, summed) still stays within ``room`` >= 0 (rad) of the limit.

    The distance covered from step d is f(d) = d + sum_k max(d - k step, 0): piecewise linear,
    f(n step) = step n (n + 1) / 2 and slope n + 1 on [n step, (n + 1) step); solved for
    f(d) = room in closed form. ``step`` inf (no limit) reaches ``room`` itself."""
    room = np.maximum(np.asarray(room, float), 0.0)
    finite = np.isfinite(step) & (step > 0)
    unit = np.where(finite, step, 1.0)
    n = np.floor((np.sqrt(1.0 + 8.0 * room / unit) - 1.0) / 2.0)
    n -= unit * n * (n + 1.0) / 2.0 > room  # the square root's rounding, either way
    n += unit * (n + 1.0) * (n + 2.0) / 2.0 <= room
    reach = n * unit + (room - unit * n * (n + 1.0) / 2.0) / (n + 1.0)
    return np.where(finite, reach, room)


@dataclass
class AccelerationLimit:
    """|p[k] - 2 p[k+1] + p[k+2]| / T^2 <= limit for every k and joint (``limit`` (J,) in
    rad/s^2, inf for a joint without one)."""

    limit: np.ndarray
    knot_period: float
    angle: AngleLimit
    name: str = "acceleration"
    holds: str = ("for all t (the acceleration is linear between its control points); online "
                  "with a braking continuation inside the angle limits")

    @property
    def step(self) -> np.ndarray:
        """(J,) the largest change of a control-point step per period (rad)."""
        return self.limit * self.knot_period**2

    def excess(self, control_points: np.ndarray) -> np.ndarray:
        """(K - 2, J) rad/s^2 past the limit at each second-derivative control point."""
        return np.abs(bspline.knot_accelerations(control_points, self.knot_period)) - self.limit

    def brake(self, previous: np.ndarray, point: np.ndarray) -> np.ndarray:
        """The first point of the braking continuation after ``point`` (J,): the step
        ``point - previous`` shortened by ``step``, not past zero."""
        step = point - previous
        return point + np.sign(step) * self._shortened(np.abs(step))

    def _shortened(self, step: np.ndarray) -> np.ndarray:
        """|step| (J,) shortened by the braking; what rounding leaves (< 1e-12 rad) is 0."""
        shorter = np.maximum(step - self.step, 0.0)
        return np.where(shorter > 1e-12, shorter, 0.0)

    def braking(self, previous: np.ndarray, point: np.ndarray) -> np.ndarray:
        """(M, J) the braking continuation after ``point``: each step shortened by ``step``
        until every joint stands, then the standing point twice more (the curve is at rest
        from there). Its first point is ``brake(previous, point)``; the continuation of that
        point is the rest of this one (what makes it a safe fallback one point later)."""
        points, last = [], point
        step = np.abs(point - previous)
        sign = np.sign(point - previous)
        while True:
            step = self._shortened(step)
            if not step.any():
                break
            last = last + sign * step
            points.append(last)
        return np.vstack([*points, last, last])

    def can_start(self, points: np.ndarray) -> bool:
        """Whether the first (M >= 2, J) control points of a curve keep the limit and can
        brake from their last step inside the angle limits (the stream's seed points)."""
        points = np.asarray(points, float)
        steady = bool(np.all(np.abs(bspline.knot_accelerations(points, 1.0)) <= self.step + 1e-12))
        lower, upper = self._braking(points[-2])
        return steady and bool(np.all((points[-1] >= lower - 1e-12)
                                      & (points[-1] <= upper + 1e-12)))

    def _braking(self, previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (previous - stopping_reach(previous - self.angle.lower, self.step),
                previous + stopping_reach(self.angle.upper - previous, self.step))

    def _bounds(self, window: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interval of the newest point: the acceleration bound on (window[1], window[2], x)
        and braking from x within the angle limits. Never empty when window[2] could brake
        from window[1]: it holds the first point of that braking (guarded against rounding)."""
        centre = 2.0 * window[2] - window[1]
        brake_low, brake_high = self._braking(window[2])
        lower = np.maximum(np.maximum(centre - self.step, brake_low), self.angle.lower)
        upper = np.minimum(np.minimum(centre + self.step, brake_high), self.angle.upper)
        return lower, np.maximum(upper, lower)

    def online(self, window: np.ndarray, inside: bool = True) -> None:
        lower, upper = self._bounds(window)
        window[3] = np.clip(window[3], lower, upper)

    def linearized(self, window: np.ndarray, inside: bool = True) -> Rows:
        """Bounds on the newest point (exact: the limit is linear in it)."""
        lower, upper = self._bounds(window)
        return Rows(None, lower, upper, [])


def acceleration_limit(limit: np.ndarray, knot_period: float, angle: AngleLimit
                       ) -> AccelerationLimit | None:
    """The limit when any joint has one (finite ``limit``), else None."""
    limit = np.asarray(limit, float)
    return AccelerationLimit(limit, knot_period, angle) if np.isfinite(limit).any() else None
