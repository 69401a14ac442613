"""The torque limit (Section 2.5, eqs. 6-8 and 19) on the control points, with
Pinocchio's dynamics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.limits.angle import AngleLimit
from splinemotion.limits.rows import (
    OnlineChecks,
    Rows,
    continuation_windows,
    derived_checks,
    online_checks,
    online_states,
)
from splinemotion.robot import Robot, mirror_upper_triangle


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
            self._last_online = (key, self._rnea(*online_states(window, window[3],
                                                                 self._checks(inside))))
        return self._last_online[1]

    def online_excess(self, window: np.ndarray, inside: bool = True,
                      continuation: np.ndarray | None = None) -> float:
        """Largest |tau| / limit - 1 - ``online_tolerance`` at the online checks (<= 0: ok).
        ``continuation`` (M, J): the stopping continuation's points (default, with
        ``look_ahead``: the newest point twice), checked at the same parameters."""
        tau = self._online_torques(window, inside) if continuation is None \
            else self._continued_torques(window, inside, continuation)
        return float((np.abs(tau) / self.robot.torque_limit).max() - 1.0
                     - self.online_tolerance)

    def _continued_torques(self, window: np.ndarray, inside: bool,
                           continuation: np.ndarray) -> np.ndarray:
        """tau (n, J) at the completed segment's online checks and at the same parameters
        of every segment through ``continuation``."""
        own = online_states(window, window[3], online_checks(inside, self.online_points, False,
                                                             self.knot_period))
        segments = continuation_windows(window, continuation)
        weights = bspline.state_weights(np.arange(1, self.online_points + 1)
                                        / self.online_points, self.knot_period)
        later = np.einsum("dpc,mcj->dmpj", weights, segments).reshape(3, -1, own.shape[2])
        return self._rnea(*np.concatenate([own, later], axis=1))

    def _rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """tau (n, J) by ``pinocchio.rnea`` (armature included) at n states (n, J) each."""
        model, data, rnea = self.robot.model, self.robot.data, pin.rnea
        tau = np.empty(q.shape)
        for n in range(len(q)):
            tau[n] = rnea(model, data, q[n], v[n], a[n])
        return tau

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
        derived = derived_checks(n, stride)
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
