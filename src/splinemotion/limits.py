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


def _envelope(values: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """Per column, the smallest-magnitude curve that covers ``values`` (same sign, at least
    as large) and changes by at most ``slope`` per row: a slope-limited dilation, run
    separately on the positive and the negative parts."""
    out = np.zeros_like(values)
    for sign in (1.0, -1.0):
        env = np.maximum(sign * values, 0.0)
        for k in range(1, len(env)):
            env[k] = np.maximum(env[k], env[k - 1] - slope)
        for k in range(len(env) - 2, -1, -1):
            env[k] = np.maximum(env[k], env[k + 1] - slope)
        out += sign * env
    return out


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
    Pinocchio at the knot and held constant; p1 is solved for (eq. 8 is linear in p1 once
    M, C, G are held: solved exactly instead of by hill climbing)."""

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
        masses, biases, gravities = [], [], []
        for qk, vk in zip(q, v):
            mass = pin.crba(model, data, qk)
            masses.append(np.triu(mass) + np.triu(mass, 1).T)
            biases.append(pin.nonLinearEffects(model, data, qk, vk).copy())
            gravities.append(pin.computeGeneralizedGravity(model, data, qk).copy())
        self._held = {"mass": np.array(masses), "bias": np.array(biases),
                      "gravity": np.array(gravities)}

    def _slow_down(self, p, k, fraction, free, limit) -> None:
        """Beyond the paper: where the velocity terms C(q, qd) qd push a joint over its limit
        on their own (gravity within it), the knot velocity (eq. 3) is scaled down, like the
        velocity filter, by altering p2: the Coriolis and centrifugal load scales with the
        square of the velocity."""
        if free is not None and not free[k + 2]:
            return
        bias, gravity = self._held["bias"][k], self._held["gravity"][k]
        coriolis = bias - gravity
        over = (np.abs(bias) > limit) & (np.abs(gravity) < limit) & (bias * coriolis > 0)
        if not over.any():
            return
        squared = (np.sign(bias[over]) * limit[over] - gravity[over]) / coriolis[over]
        scale = float(np.sqrt(np.clip(squared.min(), 0.25, 1.0)))
        scale = 1.0 - fraction * (1.0 - scale)
        p[k + 2] = self.angle.clamp(p[k] + scale * (p[k + 2] - p[k]))
        self._held["bias"][k] = gravity + scale**2 * coriolis

    def filter_posture(self, control_points: np.ndarray, free=None,
                       margin: float = 0.9) -> int:
        """Beyond the paper: where gravity alone needs more than ``margin`` x the limit at a
        knot, no acceleration (p1) can help; the posture must change. The least-norm change
        of the knot posture that brings |G(q)| within the margin (Gauss-Newton on dG/dq) is
        computed at every such knot and covered by an envelope that changes no faster than
        half the velocity limit, then added to the control points: a slow posture shift.
        Returns the number of knots that needed it."""
        model, data = self.robot.model, self.robot.data
        limit = margin * self.robot.torque_limit
        q = bspline.knot_angles(control_points)
        shift = np.zeros_like(q)
        for k, qk in enumerate(q):
            target = qk.copy()
            for _ in range(8):
                gravity = pin.computeGeneralizedGravity(model, data, target)
                over = np.abs(gravity) > limit
                if not over.any():
                    break
                jac = pin.computeGeneralizedGravityDerivatives(model, data, target)[over]
                goal = np.clip(gravity, -limit, limit)[over] - gravity[over]
                step = jac.T @ np.linalg.lstsq(jac @ jac.T, goal, rcond=None)[0]
                target = np.clip(target + step, self.angle.lower, self.angle.upper)
            shift[k] = target - qk
        needed = int((np.abs(shift) > 1e-9).any(axis=1).sum())
        if needed:
            # at most half the velocity limit: the shift itself must stay executable
            spread = _envelope(shift, 0.5 * self.robot.velocity_limit * self.knot_period)
            change = np.vstack([spread[:1], spread, spread[-1:]])  # control point k+1: knot k
            if free is not None:
                change[~free] = 0.0
            control_points[:] = self.angle.clamp(control_points + change)
        return needed

    def torques(self, control_points: np.ndarray) -> np.ndarray:
        """tau at every knot with the held M and h, shape (K-2, J)."""
        _, _, a = self.knot_state(control_points)
        return np.einsum("kij,kj->ki", self._held["mass"], a) + self._held["bias"]

    def excess(self, control_points: np.ndarray) -> np.ndarray:
        """|tau| - limit at every knot, with the model held by the last ``hold``."""
        return np.abs(self.torques(control_points)) - self.robot.torque_limit

    def filter_knot(self, control_points, k, fraction=1.0, free=None) -> None:
        """Eq. (8): each violating joint's p1, most violating first, solved for with M held
        (the torques of the other joints follow through M's column); when p1 reaches its
        angle limit, p0 and p2 take the rest."""
        if free is not None and not free[k + 1]:
            return
        p, T = control_points, self.knot_period
        mass, bias = self._held["mass"][k], self._held["bias"][k]
        limit = self.robot.torque_limit
        self._slow_down(p, k, fraction, free, limit)
        tau = mass @ ((p[k + 2] - 2.0 * p[k + 1] + p[k]) / T**2) + bias
        # a static overload (gravity and Coriolis alone above the limit) cannot be fixed by
        # acceleration: there the target is the static load, i.e. no dynamic part on top
        limit = np.maximum(limit, np.abs(bias))
        for j in np.argsort(-(np.abs(tau) - limit)):
            over = abs(tau[j]) - limit[j]
            if over <= 0:
                break
            step = fraction * np.sign(tau[j]) * over * T**2 / (2.0 * mass[j, j])
            new = float(np.clip(p[k + 1, j] + step, self.angle.lower[j], self.angle.upper[j]))
            clamped = abs(new - (p[k + 1, j] + step)) > 1e-12
            tau -= mass[:, j] * (-2.0 / T**2) * (new - p[k + 1, j])
            p[k + 1, j] = new
            outer = [i for i in (k, k + 2) if free is None or free[i]]
            if not clamped or not outer:
                continue
            rest = np.sign(tau[j]) * max(abs(tau[j]) - (1.0 - fraction) * over - limit[j], 0.0)
            # p1 is at its angle limit: p0 and p2 act on the acceleration with weight 1/T^2
            for i in outer:
                moved = float(np.clip(p[i, j] - rest * T**2 / (len(outer) * mass[j, j]),
                                      self.angle.lower[j], self.angle.upper[j]))
                tau += mass[:, j] * (moved - p[i, j]) / T**2
                p[i, j] = moved


#: Largest change (rad) of one control point per step of the collision filter (a trust region:
#: the clearances are linearized).
MAX_COLLISION_STEP = 0.1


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
        """Clear every colliding pair at local time ``at`` by moving the control point that
        weighs most there; False if they cannot all be cleared.

        Eq. (2) ranks the joints by d(clearance)/d(p): for all colliding pairs at once, the
        least change of that control point which clears them (to first order) moves each
        joint in proportion to those sensitivities; a few such steps, each within the angle
        limits, replace the paper's one-joint-at-a-time search, which can push a joint to
        its limit for one pair and collide another."""
        k = min(int(np.floor(at)), control_points.shape[0] - 4)
        weights = bspline.basis_weights(at - k)[0]
        n = k + int(np.argmax(weights))
        if free is not None and not free[n]:
            return False
        p, here = control_points, np.array([at])
        for _ in range(20):
            clear = self.clearances(p, here)[0]
            active = np.flatnonzero(clear < 0)
            if active.size == 0:
                return True
            joints = sorted({j for pair in active for j in self._movers[pair]})
            gradient = np.zeros((active.size, len(joints)))
            for c, j in enumerate(joints):
                keep = p[n, j]
                p[n, j] = keep + 1e-4
                gradient[:, c] = (self.clearances(p, here, active)[0] - clear[active]) / 1e-4
                p[n, j] = keep
            goal = -1.05 * clear[active] + 1e-3  # a little past zero
            step = gradient.T @ np.linalg.solve(gradient @ gradient.T
                                                + 1e-8 * np.eye(active.size), goal)
            step *= min(1.0, MAX_COLLISION_STEP / max(np.abs(step).max(), 1e-12))
            p[n, joints] = self.angle.clamp(p[n] + np.bincount(
                joints, step, minlength=p.shape[1]))[joints]
        return bool(self.clearances(p, here)[0].min() >= 0)
