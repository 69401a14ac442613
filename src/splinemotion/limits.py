"""The physical limits of Section 2, written on the B-spline's control points.

Every limit has the same small interface:

- ``holds``: where the limit is guaranteed once enforced (for all t, or only at the points
  where it is checked);
- ``excess(control_points)``: how far past the limit the curve is at those points, per knot
  and joint (<= 0 when satisfied);
- ``filter_knot(control_points, k, fraction, free)``: the filter form of Section 3, altering
  the control points of knot ``k`` in place to remove ``fraction`` of the excess there
  (``fraction < 1`` is the iterative soft limit of Section 2.6, eqs. 9-10); only control
  points marked in ``free`` may change, and never beyond the angle limits;
- ``online(window, inside)``: the online form of Section 5.2 on the four control points
  ``window`` of the segment that the newest control point ``window[3]`` completes: only that
  point may change (the others are final); with ``inside`` False (the stream's first
  point) there is no segment yet and only its first knot (``u = 1`` of the window) counts;
- ``linearized(window, inside)``: the same limit as rows ``lower <= A @ x <= upper`` on the
  newest point ``x`` (``A`` None: bounds on ``x`` itself), linearized at ``window[3]``; the
  real-time joint limiter stacks every limit's rows into one QP. Torque and collision also
  take ``secant=True``: rows for a nearby point of the same window, where a limit may update
  its previous linearization instead of evaluating derivatives again.

Knot ``k`` is the start of segment ``k``; it is centred on control point ``k + 1``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.collision import CollisionModel, Evaluator
from splinemotion.robot import Robot, mirror_upper_triangle


@dataclass
class Rows:
    """Linear rows ``lower <= A @ x <= upper`` on the newest control point (``A`` None: bounds
    on ``x``), each tagged with the joint or pair it limits (``labels``)."""

    A: np.ndarray | None
    lower: np.ndarray
    upper: np.ndarray
    labels: Sequence[str]


class OnlineChecks(NamedTuple):
    fixed: np.ndarray  # (3, N, 3): weights of window[:3] in angle, velocity, acceleration
    newest: np.ndarray  # (3, N): weight of the newest point
    segment: np.ndarray  # (N,): which segment (0: completed, 1-2: continuation) each is on


@functools.cache
def online_checks(inside: bool, count: int, look_ahead: bool, knot_period: float = 1.0
                  ) -> OnlineChecks:
    """Where the online forms check a limit, as eq. (1) coefficients: the posture (d = 0),
    velocity (1) and acceleration (2) at check ``n`` are ``fixed[d, n] @ window[:3] +
    newest[d, n] * x``, with x the newest point. The checks are ``count`` parameters in
    (0, 1] of the segment x completes (u = 0 was checked with the previous point; only u = 1,
    its first knot, when the stream has no segment yet) and, with ``look_ahead``, the
    stopping continuation that repeats x: the next two segments at the same parameters, the
    last one ending at rest at x. Keeping the continuation within the limits keeps the next
    point feasible: it may repeat this one, whose own continuation was checked here."""
    u = np.arange(1, count + 1) / count if inside else np.array([1.0])
    # each check: window rows (0..2, or 3 for x) of its segment's 4 control points, and u
    checks = [((0, 1, 2, 3), u)]
    if look_ahead:  # the next check is the same as this one once x is repeated
        every = np.arange(1, count + 1) / count
        checks += [((1, 2, 3, 3), every), ((2, 3, 3, 3), every)]
    fixed, newest = [], []
    segment = np.concatenate([np.full(len(params), i) for i, (_, params) in enumerate(checks)])
    for d in range(3):
        rows_d, x_d = [], []
        for rows, params in checks:
            weights = bspline.basis_weights(params, d, knot_period)
            spread = np.zeros((len(params), 4))
            for slot, row in enumerate(rows):
                spread[:, row] += weights[:, slot]
            rows_d.append(spread[:, :3])
            x_d.append(spread[:, 3])
        fixed.append(np.vstack(rows_d))
        newest.append(np.concatenate(x_d))
    return OnlineChecks(np.array(fixed), np.array(newest), segment)


@functools.cache
def _derived_checks(count: int, stride: int) -> dict[int, int]:
    """Checks where the torque limit evaluates RNEA derivatives (every ``stride``-th and the
    last), each mapped to its slot: the checks of slot g are g x stride .. (g+1) x stride - 1."""
    slots = -(-count // stride)
    return {min((g + 1) * stride, count) - 1: g for g in range(slots)}


def online_states(window: np.ndarray, x: np.ndarray, checks) -> np.ndarray:
    """(3, N, J) posture, velocity, acceleration at the ``checks`` of ``online_checks``."""
    return checks.fixed @ window[:3] + checks.newest[:, :, None] * x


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


@dataclass
class TorqueLimit:
    """Section 2.5: eq. (7) at every knot with M (armature included), C and G evaluated by
    Pinocchio at the knot and held constant; p1 is solved for (eq. 8 is linear in p1 once
    M, C, G are held: solved exactly instead of by hill climbing)."""

    robot: Robot
    knot_period: float
    angle: AngleLimit
    online_points: int = 3  # parameters per segment the online checks bound
    online_margin: float = 0.9  # the rows aim at this fraction of the limit
    online_tolerance: float = 3e-3  # the online re-check accepts |tau| <= (1 + this) limit
    online_derivative_stride: int = 2  # RNEA derivatives at every n-th online check
    look_ahead: bool = True  # online rows also bound the stopping continuation
    name: str = "torque"
    holds: str = "at knots only, with M, C, G linearized at the knot (small spikes remain)"
    _held: dict = field(default_factory=dict, repr=False)
    _last_online: tuple = field(default=(None, None), repr=False)
    _last_linear: tuple | None = field(default=None, repr=False)

    def knot_state(self, control_points: np.ndarray):
        T = self.knot_period
        return (bspline.knot_angles(control_points),
                bspline.knot_velocities(control_points, T),
                bspline.knot_accelerations(control_points, T))

    def hold(self, control_points: np.ndarray) -> None:
        """Evaluate M(q) and h(q, qd) = C qd + G at every knot and keep them for the pass."""
        model, data = self.robot.model, self.robot.data
        q, v, _ = self.knot_state(control_points)
        masses = mirror_upper_triangle(np.array([pin.crba(model, data, qk) for qk in q]))
        self._held = {
            "mass": masses,
            "bias": np.array([pin.nonLinearEffects(model, data, qk, vk) for qk, vk in zip(q, v)]),
            "gravity": np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in q])}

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

    def _checks(self, inside: bool) -> OnlineChecks:
        return online_checks(inside, self.online_points, self.look_ahead, self.knot_period)

    def online(self, window: np.ndarray, inside: bool = True) -> None:
        """Eq. (19): at the completed knot (u = 1), the newest point p2 of each joint over its
        limit is solved for, one joint after the other, most violating first (Newton on the
        inverse dynamics instead of hill climbing); as in the paper nothing clamps it
        afterwards, so the angle limit may break (Fig. 14). As in the filter form, a static
        overload (gravity and Coriolis alone over the limit) is only brought down to itself."""
        model, data = self.robot.model, self.robot.data
        x = window[3].copy()
        checks = online_checks(inside, 1, False, self.knot_period)  # u = 1: the knot
        (wq, wv, wa) = checks.newest[:, 0]
        for _ in range(10):
            q, v, a = online_states(window, x, checks)
            tau = pin.rnea(model, data, q[0], v[0], a[0])
            static = np.abs(pin.rnea(model, data, q[0], v[0], np.zeros_like(x)))
            limit = np.maximum(self.robot.torque_limit, static)
            over = np.abs(tau) - limit
            if not (over > 1e-9 * limit).any():
                break
            j = int(np.argmax(over / limit))
            pin.computeRNEADerivatives(model, data, q[0], v[0], a[0])
            slope = wq * data.dtau_dq[j, j] + wv * data.dtau_dv[j, j] + wa * data.M[j, j]
            x[j] -= np.sign(tau[j]) * over[j] / slope
        window[3] = x

    def _online_torques(self, window: np.ndarray, inside: bool) -> np.ndarray:
        """tau (n, J) at the online checks; the last evaluation is kept (the joint limiter
        re-checks a point, then updates its rows there)."""
        key = (window.tobytes(), inside)
        if self._last_online[0] != key:
            q, v, a = online_states(window, window[3], self._checks(inside))
            model, data, rnea = self.robot.model, self.robot.data, pin.rnea
            tau = np.empty(q.shape)
            for n in range(len(q)):
                tau[n] = rnea(model, data, q[n], v[n], a[n])
            self._last_online = (key, tau)
        return self._last_online[1]

    def online_excess(self, window: np.ndarray, inside: bool = True) -> float:
        """Largest |tau| / limit - 1 - ``online_tolerance`` at the online checks (<= 0: ok)."""
        return float((np.abs(self._online_torques(window, inside))
                      / self.robot.torque_limit).max() - 1.0 - self.online_tolerance)

    def linearized(self, window: np.ndarray, inside: bool = True,
                   secant: bool = False) -> Rows:
        """|tau| <= ``online_margin`` x limit at the online checks, tau linearized in the
        newest point (rows scaled by the limit). With ``secant``, the previous call's Jacobian
        is corrected along the step from its point to ``window[3]`` (Broyden's rank-one
        update: exact for the torque change along that step) instead of evaluated again."""
        limit, x0 = self.robot.torque_limit, window[3].copy()
        segment = (inside, window[:3].tobytes())  # a secant only along the same segment
        previous = self._last_linear
        if secant and previous is not None and previous[0] == segment:
            _, x_prev, slope, scaled_prev = previous
            scaled = self._online_torques(window, inside) / limit
            step = x0 - x_prev
            norm = float(step @ step)
            if norm > 0.0:
                miss = scaled - scaled_prev - slope @ step  # (n, J)
                slope = slope + miss[:, :, None] * (step / norm)
        else:
            scaled, slope = self._derivatives(window, inside)
        self._last_linear = (segment, x0, slope, scaled)
        n, J = scaled.shape
        A = slope.reshape(n * J, J)
        offset = scaled.ravel() - A @ x0
        bound = self.online_margin
        return Rows(A, -bound - offset, bound - offset, list(self.robot.joint_names) * n)

    def _derivatives(self, window: np.ndarray, inside: bool):
        """tau / limit (n, J) at every online check and its derivative in the newest point
        (n, J, J), from Pinocchio's RNEA derivatives (which fill ``data.tau`` too) at every
        ``online_derivative_stride``-th check: each serves the checks before it (a fraction
        of a period away; the re-check and the secant rows correct what that misses)."""
        model, data, limit = self.robot.model, self.robot.data, self.robot.torque_limit
        checks = self._checks(inside)
        q, v, a = online_states(window, window[3], checks)
        n, J = q.shape
        stride = self.online_derivative_stride
        derived = _derived_checks(n, stride)
        partials, tau = np.empty((len(derived), 3, J, J)), np.empty((n, J))
        for i in range(n):
            if i in derived:  # copied: Pinocchio returns views of its data
                partial = partials[derived[i]]  # (a tuple assigned at once converts slowly)
                partial[0], partial[1], partial[2] = pin.computeRNEADerivatives(
                    model, data, q[i], v[i], a[i])
                tau[i] = data.tau
            else:
                tau[i] = pin.rnea(model, data, q[i], v[i], a[i])
        self._last_online = ((window.tobytes(), inside), tau)
        mirror_upper_triangle(partials[:, 2])  # the mass matrices
        weights = np.zeros((len(derived) * stride, 3))  # (check, q/v/a), by serving check
        weights[:n] = checks.newest.T
        slope = (weights.reshape(len(derived), stride, 3)
                 @ partials.reshape(len(derived), 3, J * J)).reshape(-1, J, J)[:n]
        return tau / limit, slope / limit[:, None]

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
    online_samples: int = 2  # parameters per completed segment of the online rows
    look_ahead: bool = True  # linearized rows also keep the stopping continuation clear
    activation: float = 0.05  # m: pairs closer than this get a linearized row
    online_clearance: float = 2e-3  # m: the rows ask this much (between-sample margin)
    # m: online, pairs farther apart than this at the previous control point are skipped for
    # the step (they cannot close it within one period below 7 m/s of relative speed)
    broad_phase: float = 0.35
    name: str = "collision"
    holds: str = "at knots and at the checked points inside each period only"
    evaluator: Evaluator = field(init=False, repr=False)
    _broad: tuple = field(default=(None, None), init=False, repr=False)

    def __post_init__(self) -> None:
        self.evaluator = Evaluator(self.robot, self.model)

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
            joints = list(np.flatnonzero(self.evaluator.pair_movers(active).any(axis=0)))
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

    def _postures(self, window, inside, look_ahead):
        checks = online_checks(inside, self.online_samples, look_ahead)
        return checks.fixed[0] @ window[:3], checks.newest[0]

    def _candidates(self, window: np.ndarray) -> np.ndarray:
        """The broad phase of a step: pairs within ``broad_phase`` at the previous point."""
        return self._broad_phase(window)[0]

    def _broad_phase(self, window: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The candidate pairs and their clearances at the previous point, ``window[2]``."""
        key = window[:3].tobytes()
        if self._broad[0] != key:
            clear = self.evaluator.clearances(window[2])[0]
            near = np.flatnonzero(clear < self.broad_phase)
            self._broad = (key, (near, clear[near]))
        return self._broad[1]

    def _rows(self, window, inside, look_ahead, activation) -> Rows:
        fixed, weight = self._postures(window, inside, look_ahead)
        return self.posture_rows(fixed, weight, window[3], activation,
                                 self._candidates(window))

    def posture_rows(self, fixed: np.ndarray, weight: np.ndarray, x0: np.ndarray,
                     activation: float, candidates: np.ndarray | None = None) -> Rows:
        """clearance >= 0, linearized at ``x0``, of the pairs (among ``candidates``, default
        all) closer than ``activation`` at postures ``fixed + weight * x``."""
        evaluator = self.evaluator
        bodies = evaluator.bodies(fixed + weight[:, None] * x0, jacobians=True)
        if candidates is None:
            candidates = np.arange(len(evaluator.critical))
        postures, near = np.nonzero(evaluator.pair_clearances(bodies, candidates)
                                    < activation)
        pairs = candidates[near]
        clear, gradient = evaluator.pair_gradients(bodies, postures, pairs)
        A = weight[postures, None] * gradient
        return Rows(A, A @ x0 - clear + self.online_clearance, np.full(len(pairs), np.inf),
                    list(evaluator.pair_names[pairs]))

    def online(self, window: np.ndarray, inside: bool = True) -> None:
        """Eq. (2) online: the colliding pairs at the completed segment's samples move the
        newest point along their sensitivities (least change clearing them all to first
        order, within the angle limits), a few steps."""
        for _ in range(10):
            rows = self._rows(window, inside, False, 0.0)
            if not len(rows.labels) or rows.A is None:
                return
            goal = 1.05 * (rows.lower - rows.A @ window[3]) + 1e-3
            step = rows.A.T @ np.linalg.solve(rows.A @ rows.A.T + 1e-8 * np.eye(len(goal)),
                                              goal)
            step *= min(1.0, MAX_COLLISION_STEP / max(np.abs(step).max(), 1e-12))
            window[3] = self.angle.clamp(window[3] + step)

    def online_excess(self, window: np.ndarray, inside: bool = True) -> float:
        """Largest clearance deficit (m, <= 0: ok) over the whole completed segment (and the
        stopping continuation, with ``look_ahead``), for all t on revolute chains:
        ``Evaluator.segment_floor`` (an uncertified floor is negative, a deficit); with a
        prismatic joint at points 1/128 of a period apart. Before the first segment: at its
        first knot and over the continuation."""
        candidates, clear = self._broad_phase(window)
        if not len(candidates):
            return -self.broad_phase
        rows = [(0, 1, 2, 3)] if inside else []
        rows += [(1, 2, 3, 3), (2, 3, 3, 3)] if self.look_ahead else []
        floor = np.inf
        if rows:
            segments = window[np.array(rows)]
            # the curve stays in its control points' hull, so no joint gets farther from
            # window[2] than they do: with the lever bound, pairs that cannot close that gap
            # are clear for all t without a measurement (revolute chains)
            if not self.evaluator.any_prismatic:
                reach = np.abs(segments - window[2]).max(axis=(0, 1))
                bound = clear - self.evaluator.pair_lever[candidates] @ reach
                certified = bound >= 0.0
                floor = float(bound[certified].min()) if certified.any() else np.inf
                candidates = candidates[~certified]
            if len(candidates):
                measured, _ = self.evaluator.segment_floor(segments, self.knot_period,
                                                           candidates)
                floor = min(floor, measured)
        if not inside and len(candidates):  # (the knot lies in the hull of rows 1-3 too)
            knot = bspline.basis_weights(np.array([1.0]))[0] @ window
            floor = min(floor, float(self.evaluator.clearances(knot, candidates).min()))
        return -float(floor)

    def linearized(self, window: np.ndarray, inside: bool = True,
                   secant: bool = False) -> Rows:
        """clearance >= 0 for every pair closer than ``activation`` at the checked postures
        (and the stopping continuation), linearized in the newest point (always afresh: the
        pairs near contact change from one point to the next, ``secant`` is ignored)."""
        return self._rows(window, inside, self.look_ahead, self.activation)
