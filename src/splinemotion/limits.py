"""The physical limits of Section 2, written on the B-spline's control points.

Every limit has the same small interface:

- ``holds``: where the limit is guaranteed once enforced (for all t, or only at the points
  where it is checked);
- ``excess(control_points)``: how far past the limit the curve is at those points, per knot
  and joint (<= 0 when satisfied);
- ``filter_knot(control_points, k, fraction, free)``: the filter form of Section 3, altering
  the control points of knot ``k`` in place to remove ``fraction`` of the excess there
  (``fraction < 1`` is the iterative soft limit of Section 2.6, eqs. 9-10); only control
  points marked in ``free`` may change, and never beyond the angle limits.

Knot ``k`` is the start of segment ``k``; it is centred on control point ``k + 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.collision import CollisionModel, Evaluator
from splinemotion.robot import Robot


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


@dataclass
class VelocityLimit:
    """Section 2.4: eq. (3) at every knot (altering p2), then the previous period (altering
    p1): at its middle, eq. (4), as in the paper (``check="mid"``), or at its exact peak,
    eq. (5) (``check="peak"``, the default: the peak is where the velocity is largest, and
    p1 acts on it with weight (1 + 2u - 3u^2) / 2T at the peak's parameter u)."""

    limit: np.ndarray
    knot_period: float
    angle: AngleLimit
    check: str = "peak"
    name: str = "velocity"

    @property
    def holds(self) -> str:
        if self.check == "peak":
            return "for all t (eq. 5 gives each period's exact peak)"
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


def _peak_and_parameter(p: np.ndarray, knot_period: float):
    """Eq. (5) on one period (4 control points): signed peak velocity and its parameter u."""
    peak = bspline.peak_velocities(p, knot_period)[0]
    a, b, c, d = p
    curvature, linear = -a + 3.0 * b - 3.0 * c + d, a - 2.0 * b + c
    u = np.where(np.abs(curvature) > 1e-12, -linear / np.where(curvature == 0, 1.0, curvature),
                 0.5)
    begin, end = (c - a) / (2.0 * knot_period), (d - b) / (2.0 * knot_period)
    u = np.where(peak == begin, 0.0, np.where(peak == end, 1.0, np.clip(u, 0.0, 1.0)))
    return peak, u


@dataclass
class TorqueLimit:
    """Section 2.5: eq. (7) at every knot with M (armature included), C and G evaluated by
    Pinocchio at the knot and held constant; each violating joint's p1 is solved for (eq. 8,
    linear in p1 once M, C, G are held: solved exactly instead of by hill climbing)."""

    robot: Robot
    knot_period: float
    angle: AngleLimit
    name: str = "torque"
    holds: str = "at knots only, with M, C, G linearized at the knot (small spikes remain)"
    _held: dict = field(default_factory=dict, repr=False)

    def knot_state(self, control_points: np.ndarray):
        T = self.knot_period
        return (bspline.knot_angles(control_points),
                bspline.knot_velocities(control_points, T),
                bspline.knot_accelerations(control_points, T))

    def hold(self, control_points: np.ndarray) -> None:
        """Evaluate M(q) and h(q, qd) = C qd + G at every knot and keep them for the pass."""
        model, data = self.robot.model, self.robot.data
        q, v, _ = self.knot_state(control_points)
        masses, biases = [], []
        for qk, vk in zip(q, v):
            mass = pin.crba(model, data, qk)
            masses.append(np.triu(mass) + np.triu(mass, 1).T)
            biases.append(pin.nonLinearEffects(model, data, qk, vk).copy())
        self._held = {"mass": np.array(masses), "bias": np.array(biases)}

    def torques(self, control_points: np.ndarray) -> np.ndarray:
        """tau at every knot with the held M and h, shape (K-2, J)."""
        _, _, a = self.knot_state(control_points)
        return np.einsum("kij,kj->ki", self._held["mass"], a) + self._held["bias"]

    def excess(self, control_points: np.ndarray) -> np.ndarray:
        self.hold(control_points)
        return np.abs(self.torques(control_points)) - self.robot.torque_limit

    def filter_knot(self, control_points, k, fraction=1.0, free=None) -> None:
        if free is not None and not free[k + 1]:
            return
        p, T = control_points, self.knot_period
        mass, bias = self._held["mass"][k], self._held["bias"][k]
        tau = mass @ ((p[k + 2] - 2.0 * p[k + 1] + p[k]) / T**2) + bias
        limit = self.robot.torque_limit
        for j in np.argsort(-(np.abs(tau) - limit)):
            over = abs(tau[j]) - limit[j]
            if over <= 0:
                break
            step = fraction * np.sign(tau[j]) * over * T**2 / (2.0 * mass[j, j])
            new = float(np.clip(p[k + 1, j] + step, self.angle.lower[j], self.angle.upper[j]))
            tau -= mass[:, j] * (-2.0 / T**2) * (new - p[k + 1, j])
            p[k + 1, j] = new


@dataclass
class CollisionLimit:
    """Section 2.3: check points against arm capsules, clearance >= margin. A colliding knot
    or in-period sample alters the control point that weighs most there: the joints that
    move the pair are tried in order of sensitivity (eq. 2), each searched until the pair
    clears or the joint reaches its angle limit."""

    robot: Robot
    model: CollisionModel
    knot_period: float
    angle: AngleLimit
    samples_per_period: int = 4
    margin: np.ndarray | None = None  # extra critical distance per segment (raised by runs)
    name: str = "collision"
    holds: str = "at knots and at the checked points inside each period only"
    evaluator: Evaluator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.evaluator = Evaluator(self.robot, self.model)
        model = self.robot.model
        self._movers = []  # joints (columns) moving each pair: ancestors of its frames
        for i, j in self.model.pairs:
            frames = (self.model.points[i].frame, self.model.capsules[j].frame_a,
                      self.model.capsules[j].frame_b)
            joints = set()
            for frame in frames:
                joint = model.frames[model.getFrameId(frame)].parentJoint
                while joint > 0:
                    joints.add(model.joints[joint].idx_v)
                    joint = model.parents[joint]
            self._movers.append(sorted(joints))

    def sample_times(self, n_segments: int) -> np.ndarray:
        """Local times (in knot periods from the start) where the limit is checked."""
        per = np.arange(self.samples_per_period) / self.samples_per_period
        return np.concatenate([(np.arange(n_segments)[:, None] + per).ravel(), [n_segments]])

    def clearances(self, control_points: np.ndarray, at: np.ndarray,
                   pairs: np.ndarray | None = None) -> np.ndarray:
        """Clearance minus margin of the ``pairs`` (default all) at local times ``at``."""
        q = bspline.evaluate(control_points, 1.0, at)
        clear = self.evaluator.clearances(q, pairs)
        if self.margin is not None:
            segment = np.minimum(np.floor(at).astype(int), len(self.margin) - 1)
            clear = clear - self.margin[segment][:, None]
        return clear

    def excess(self, control_points: np.ndarray) -> np.ndarray:
        """Worst clearance deficit at every checked sample, shape (samples,)."""
        at = self.sample_times(control_points.shape[0] - 3)
        return -self.clearances(control_points, at).min(axis=1)

    def filter_sample(self, control_points, at: float, free=None) -> bool:
        """Clear every colliding pair at local time ``at``; False if some pair cannot be."""
        k = min(int(np.floor(at)), control_points.shape[0] - 4)
        weights = bspline._power_row(np.array([at - k]), 0) @ bspline.BASIS
        n = k + int(np.argmax(weights))
        if free is not None and not free[n]:
            return False
        cleared = True
        here = np.array([at])
        for pair in np.flatnonzero(self.clearances(control_points, here)[0] < 0):
            if self.clearances(control_points, here)[0, pair] >= 0:
                continue
            cleared &= self._clear_pair(control_points, here, n, pair)
        return cleared

    def _clear_pair(self, p, here, n, pair) -> bool:
        one = np.array([pair])

        def clearance():
            return self.clearances(p, here, one)[0, 0]

        base = clearance()
        sensitivity = []
        for j in self._movers[pair]:
            keep = p[n, j]
            p[n, j] = keep + 1e-3
            sensitivity.append((clearance() - base) / 1e-3)
            p[n, j] = keep
        for idx in np.argsort(-np.abs(sensitivity)):  # eq. (2): largest d per change first
            j, slope = self._movers[pair][idx], sensitivity[idx]
            if abs(slope) < 1e-9:
                break
            bound = self.angle.upper[j] if slope > 0 else self.angle.lower[j]
            start, best, best_clear = p[n, j], p[n, j], clearance()
            previous = start
            for value in np.linspace(start, bound, 17)[1:]:  # search towards the limit
                p[n, j] = value
                c = clearance()
                if c >= 0:
                    lo, hi = previous, value  # least change that clears: bisection
                    for _ in range(20):
                        p[n, j] = 0.5 * (lo + hi)
                        lo, hi = (lo, p[n, j]) if clearance() >= 0 else (p[n, j], hi)
                    p[n, j] = hi
                    return True
                if c > best_clear:
                    best, best_clear = value, c
                previous = value
            p[n, j] = best  # the joint alone cannot clear it: keep its best, try the next
        return clearance() >= 0
