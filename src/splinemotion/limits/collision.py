"""The self-collision limit (Section 2.3, eq. 2): check points against arm capsules."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splinemotion import bspline
from splinemotion.collision import CollisionModel, Evaluator
from splinemotion.limits.angle import AngleLimit
from splinemotion.limits.rows import Rows, continuation_windows, online_checks
from splinemotion.robot import Robot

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
    _broad: tuple = field(default=(None, None, None), init=False, repr=False)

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
        weights = bspline.basis_weights(np.array([at - k]))[0]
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
            self._broad = (key, (near, clear[near]), clear)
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

    def online_excess(self, window: np.ndarray, inside: bool = True,
                      continuation: np.ndarray | None = None) -> float:
        """Largest clearance deficit (m, <= 0: ok) over the whole completed segment (and the
        stopping continuation, with ``look_ahead``: the newest point repeated, or the (M, J)
        ``continuation`` points), for all t on revolute chains: ``Evaluator.segment_floor``
        (an uncertified floor is negative, a deficit); with a prismatic joint at points 1/128
        of a period apart. Before the first segment: at its first knot and over the
        continuation."""
        candidates, clear = self._broad_phase(window)
        parts = [window[None]] if inside else []
        if continuation is not None:
            parts.append(continuation_windows(window, continuation))
            if not self.evaluator.any_prismatic:  # it may travel beyond the broad phase:
                # every pair, the lever bound below skips those it cannot bring close
                clear = self._broad[2]
                candidates = np.arange(len(clear))
        elif self.look_ahead:
            parts.append(window[np.array([(1, 2, 3, 3), (2, 3, 3, 3)])])
        if not len(candidates):
            return -self.broad_phase
        floor = np.inf
        if parts:
            segments = np.concatenate(parts)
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
