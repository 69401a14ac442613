"""The velocity limit (Section 2.4, eqs. 3-5) on the control points."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splinemotion import bspline
from splinemotion.limits.angle import AngleLimit
from splinemotion.limits.rows import Rows


@dataclass
class VelocityLimit:
    """Section 2.4: eq. (3) at every knot (altering p2), then the previous period (altering
    p1): at its middle, eq. (4), as in the paper (``check="mid"``), or at its exact peak,
    eq. (5) (``check="peak"``, the default: the peak is where the velocity is largest, and
    p1 acts on it with weight (1 + 2u - 3u^2) / 2T at the peak's parameter u). With
    ``check="hull"`` every derivative control point (p[k+1] - p[k]) / T is bounded instead:
    the velocity curve stays in their convex hull, so it holds for all t and, online, the
    bound on the newest point always leaves room (the previous point satisfies it)."""

    limit: np.ndarray
    knot_period: float
    angle: AngleLimit
    check: str = "peak"
    name: str = "velocity"

    @property
    def holds(self) -> str:
        if self.check == "peak":
            return "for all t (eq. 5 gives each period's exact peak)"
        if self.check == "hull":
            return "for all t (convex hull of the derivative control points)"
        return "at knots (eq. 3) and mid-periods (eq. 4) only"

    def excess(self, control_points: np.ndarray) -> np.ndarray:
        T = self.knot_period
        knots = np.abs(bspline.knot_velocities(control_points, T)) - self.limit
        inside = (bspline.peak_velocities(control_points, T) if self.check == "peak"
                  else bspline.mid_velocities(control_points, T))
        inside = np.abs(inside) - self.limit
        inside = np.vstack([np.full((1, inside.shape[1]), -np.inf), inside])  # segment k-1
        return np.maximum(knots, inside)

    def filter_knot(self, control_points, k, fraction=1.0, free=None) -> None:
        p, T = control_points, self.knot_period
        if self.check == "hull":
            for i in ([0, 2] if k == 0 else [2]):  # p0 alone bounds the first derivative point
                n, other = k + i, (k + 1 if i == 2 else 1)
                if free is None or free[n]:
                    step = p[n] - p[other]
                    allowed = np.clip(step, -self.limit * T, self.limit * T)
                    p[n] = self.angle.clamp(p[n] - fraction * (step - allowed))
            return
        # the velocity over segment k-1 and at knot k stays in the hull of the derivative
        # control points: when they are all within the limit, neither check can fire
        hull = np.abs(np.diff(p[max(k - 1, 0) : k + 3], axis=0))
        if (hull <= self.limit * T).all():
            return
        if free is None or free[k + 2]:
            v = (p[k + 2] - p[k]) / (2.0 * T)
            over = np.abs(v) - self.limit
            bad = over > 0
            if bad.any():
                change = np.where(bad, -np.sign(v) * fraction * over * 2.0 * T, 0.0)
                p[k + 2] = self.angle.clamp(p[k + 2] + change)
        if k >= 1 and (free is None or free[k + 1]):
            if self.check == "peak":
                v, u = _peak_and_parameter(p[k - 1 : k + 3], T)
            else:
                v, u = (p[k + 2] + 5.0 * p[k + 1] - 5.0 * p[k] - p[k - 1]) / (8.0 * T), 0.5
            over = np.abs(v) - self.limit
            bad = (over > 0) & (u < 1.0)  # a peak at u = 1 is the next knot's: eq. (3)
            if bad.any():
                # d v(u) / d p1 = (1 - u)(1 + 3u) / 2T, floored so a peak near the period's
                # end cannot ask for a huge change (the next passes finish the job)
                weight = np.maximum((1.0 - u) * (1.0 + 3.0 * u), 0.5) / (2.0 * T)
                change = np.where(bad, -np.sign(v) * fraction * over / weight, 0.0)
                p[k + 1] = self.angle.clamp(p[k + 1] + change)

    def _bounds(self, window: np.ndarray, inside: bool) -> tuple[np.ndarray, np.ndarray]:
        """Interval of the newest point: the hull's derivative point, or eq. (3) at the knot
        it completes (the paper's online velocity limit: eq. 4 alters p1, which is final
        online, and solved for the newest point instead it is an unstable recursion,
        p3 = -5 p2 + 5 p1 + p0 + c)."""
        T, limit = self.knot_period, self.limit
        if self.check == "hull":
            return window[2] - limit * T, window[2] + limit * T
        return window[1] - 2.0 * T * limit, window[1] + 2.0 * T * limit  # eq. (3)

    def online(self, window: np.ndarray, inside: bool = True) -> None:
        lower, upper = self._bounds(window, inside)
        window[3] = self.angle.clamp(np.clip(window[3], lower, upper))

    def linearized(self, window: np.ndarray, inside: bool = True) -> Rows:
        """The interval within the angle limits (never empty: both contain the previous
        point for the hull, the point before it for eq. 3)."""
        lower, upper = self._bounds(window, inside)
        return Rows(None, np.maximum(lower, self.angle.lower),
                    np.minimum(upper, self.angle.upper), [])


def _peak_and_parameter(p: np.ndarray, knot_period: float):
    """Eq. (5) on one period (4 control points): signed peak velocity and its parameter u (as
    ``bspline.peak_velocities``, for one segment, with the u of the chosen candidate)."""
    a, b, c, d = p
    begin, end = (c - a) / (2.0 * knot_period), (d - b) / (2.0 * knot_period)
    curvature, linear = -a + 3.0 * b - 3.0 * c + d, a - 2.0 * b + c
    proper = np.abs(curvature) > 1e-12 * max(float(np.abs(p).max()), 1.0)
    safe = np.where(proper, curvature, 1.0)
    u_star = -linear / safe
    vertex = np.where(proper & (u_star > 0.0) & (u_star < 1.0),
                      ((c - a) - linear**2 / safe) / (2.0 * knot_period), 0.0)
    later = np.abs(end) > np.abs(begin)  # ties: the first candidate
    ends, u_ends = np.where(later, end, begin), np.where(later, 1.0, 0.0)
    at_vertex = np.abs(vertex) > np.abs(ends)
    return np.where(at_vertex, vertex, ends), np.where(at_vertex, u_star, u_ends)
