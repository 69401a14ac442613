"""Feasible retargeting: per frame, the posture nearest the performer's within the robot's limits.

The raw IK of ``retarget`` (the paper's Theta(n)) matches the performer's torso, head, arm
directions and elbow axis with no regard for the robot's range: on CMU 05_01 Talos' arm
joints sit up to 1.4 rad past their limits, and every approach then tracks those angles
joint by joint, the shoulder held at its limit while elbow and wrist replay the raw angles and
point the forearm elsewhere. Here each frame is instead one small QP (a Gauss-Newton step on
the same weighted residuals plus the scaled shoulder-to-wrist vector within a trust region,
mink-style velocity IK; ``iterations`` for more) subject to

- the angle limits (hard bounds), and a step from the previous frame of at most the
  performer's own step (``retarget.step_bounds``: hard bounds), so the reference is as
  continuous as the dancer, and of at most ``velocity_share`` x the joint's velocity limit
  x the frame period: where the dance is faster than the robot's joints, the frame is the
  posture nearest the performer's among those the robot can reach from the last one (the
  joints fall behind together, as the task asks, not one by one as a tracker clamps them);
- the capsule model (``collision``): every pair nearer than ``activation`` gets the row
  clearance >= ``margin``, linearized at the iterate (soft, weighted far above the task);
- optionally the posture's static gravity torque within ``gravity_ratio`` x the torque limit
  (soft), so the robot could hold every frame of the reference: the first frame is chosen
  within it where any start reaches it, a later posture past it is brought back at
  ``gravity_recovery`` (see ``_gravity_rows``).

Where it holds: at every frame, angle limits exactly, the step within its bounds exactly
(so the frame-to-frame velocity within ``velocity_share`` x the limit), and capsule
clearance >= 0 exactly (a
QP's posture is accepted only after a nonlinear re-check of every pair that could be near;
a rejected one halves the trust region, and every frame starts from the previous, accepted,
posture). Between frames nothing is claimed. The gravity rows are soft: not re-checked. A
frame is solved from the previous frame's posture, so the same code runs online
(``FeasibleIk.track``), one frame at a time.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import pinocchio as pin

from splinemotion import qp
from splinemotion.collision import CollisionModel, Evaluator
from splinemotion.errors import InfeasibleError, UserError
from splinemotion.limits import Rows
from splinemotion.posture_clearance import BroadPhase, Frames, PostureClearance
from splinemotion.robot import Robot
from splinemotion.validation import Range, at_least, check_ranges

#: Weights of the soft rows (per squared metre of clearance, per squared relative torque)
#: against the task's squared residuals: the limits first.
COLLISION_WEIGHT = 1e8
GRAVITY_WEIGHT = 1e6
#: Gravity excess (share of the limit) the first frame's choice among its starts ignores
GRAVITY_TOLERANCE = 0.01
#: QP postures the nonlinear re-check may turn down per frame (each halves the trust region)
REJECTIONS = 4


@dataclass
class FeasibleSettings:
    """How the feasible reference is found (``retarget.mode: feasible``)."""

    #: weight of the scaled shoulder-to-wrist vector (per arm length) against the segment
    #: directions' 1: where the limits keep the arm from the performer's directions, the
    #: hand still goes where the performer's goes
    hand_position: float = 10.0
    margin: float = 0.01  # m: clearance the capsule rows ask for (room between frames)
    activation: float = 0.05  # m: pairs nearer than this get a row
    gravity: bool = True  # the posture's gravity torque within gravity_ratio x the limit
    gravity_ratio: float = 0.9
    #: share of the torque limit per second by which a posture's gravity torque past the
    #: bound must come down (the first frame: all of it, when it can)
    gravity_recovery: float = 1.2
    #: share of each joint's velocity limit a frame's step may use (x the frame period; 0:
    #: no such bound, only the performer's step): a reference the robot can follow at its
    #: speed. On the CMU clips the performer moves Talos' and Romeo's arm joints 3-4 x faster
    #: than their limits (median over frames of the fastest joint, 0.1 s differences)
    velocity_share: float = 1.0
    iterations: int = 1  # accepted QPs per frame, each linearized afresh
    first_iterations: int = 60  # QPs for the first frame (from the raw IK's posture)
    trust_region: float = 0.2  # rad: largest joint change of one QP (halved on rejection)
    damping: float = 1e-3  # Levenberg-Marquardt damping (per squared rad)
    #: pull (per squared rad) towards the guide: the same IK within the angle limits alone,
    #: run alongside. Where the task is degenerate (a straight arm leaves the humeral
    #: rotation free) it keeps the posture on the performer's branch, which the capsule rows
    #: alone can lose (CMU 05_10: Talos' right arm stuck straight, rotated 3.7 rad away)
    guide: float = 0.1

    RANGES: ClassVar[dict[str, Range]] = {
        "hand_position": at_least(0.0, 1e6), "margin": at_least(0.0, 0.1, "m"),
        "activation": Range(0.0, 1.0, unit="m"), "gravity_ratio": Range(0.0, 1.0),
        "velocity_share": at_least(0.0, 1e6),
        "iterations": at_least(1, 1000), "first_iterations": at_least(1, 10_000),
        "trust_region": Range(0.0, 3.2, unit="rad"), "gravity_recovery": at_least(0.0, 1e6),
        "damping": at_least(0.0, 1e6),
        "guide": at_least(0.0, 1e6)}

    def check(self) -> None:
        check_ranges(self, self.RANGES, "retarget")
        if self.activation <= self.margin:
            raise UserError("retarget.activation must be larger than retarget.margin")


class FeasibleIk:
    """The per-frame QP IK of the module docstring, for one robot and capsule model."""

    def __init__(self, ik, collision: CollisionModel, settings: FeasibleSettings):
        settings.check()
        self.ik, self.settings = ik, settings
        self.robot: Robot = ik.robot
        self.evaluator = Evaluator(self.robot, collision)
        self.clearance = PostureClearance(self.evaluator)
        self.broad = BroadPhase(self.clearance, settings.activation)
        self._placed: tuple[np.ndarray, Frames] | None = None  # (posture, model there)
        self.gravity_data = self.robot.model.createData()
        self.rejected = 0  # QP postures the nonlinear re-check turned down, frame to frame
        self.relaxed: list[dict] = []
        self.guide: FeasibleIk | None = None
        self.guide_posture = np.zeros(self.robot.n_joints)
        if settings.guide > 0.0:
            free = CollisionModel(collision.points, collision.capsules, ())
            self.guide = FeasibleIk(type(ik)(self.robot, replace(ik.s, guide=0.0)), free,
                                    replace(settings, guide=0.0, gravity=False))

    def _guided(self, targets: dict, bound: float | None, seconds: float = 0.0) -> dict:
        """``targets`` with the guide's posture for this frame (first frame: ``bound``
        None), when there is a guide."""
        if self.guide is None:
            return targets
        if bound is None:
            self.guide_posture = self.guide.first(targets, [targets["previous"]])
        else:
            self.guide_posture = self.guide.track(self.guide_posture, {
                **targets, "previous": self.guide_posture}, bound, seconds)
        return {**targets, "guide": self.guide_posture}

    # --- one QP -------------------------------------------------------------------------

    def _frames(self, q: np.ndarray) -> Frames:
        """The capsule model placed at ``q``, with Jacobians, once per posture: the
        re-check of a posture and the next QP from it share it."""
        if self._placed is None or not np.array_equal(self._placed[0], q):
            self._placed = (q.copy(), self.clearance.frames(q=q, jacobians=True))
        return self._placed[1]

    def _collision_rows(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> Rows:
        """clearance >= margin, linearized at ``q``, for every pair nearer than
        ``activation`` at ``q`` whose linearization can reach the margin within [lower,
        upper] (the others cannot be active: the QP is the same without them). A pair
        farther away that the step brings into contact is caught by the nonlinear re-check
        (``deficit``)."""
        ev, s = self.evaluator, self.settings
        if not len(ev.pair_point):
            return Rows(np.zeros((0, len(q))), np.zeros(0), np.zeros(0), [])
        frames = self._frames(q)
        candidates = self.broad.candidates(q, frames=frames)
        near = candidates[self.clearance.clearances(frames, candidates) < s.activation]
        clear, gradient = self.clearance.gradients(frames, near)
        least = clear + np.minimum(gradient * (lower - q), gradient * (upper - q)).sum(axis=1)
        keep = least < s.margin
        clear, gradient = clear[keep], gradient[keep]
        return Rows(gradient, gradient @ q - clear + s.margin, np.full(len(clear), np.inf),
                    ev.pair_names[near[keep]])

    def _gravity_rows(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      recovery: float) -> Rows:
        """|gravity torque| <= gravity_ratio x the torque limit, linearized at ``q``, for the
        joints whose linearization can reach the bound within [lower, upper]. Where ``q``
        is past the bound already the row asks only that it come down by ``recovery`` x the
        limit: asked to get back at once, it pushed every QP (into the capsule model, where
        the task would not go) and the reference froze; asked only not to grow, a first
        frame past the bound kept the whole reference there (Talos at half torque, CMU
        05_01: 1.49 x the torso's limit at the first frame, 69 % of the frames past 0.9)."""
        model, data = self.robot.model, self.gravity_data
        gravity = pin.computeGeneralizedGravity(model, data, q)
        limit = self.robot.torque_limit
        bound = np.maximum(self.settings.gravity_ratio * limit,
                           np.abs(gravity) - recovery * limit)
        slope = pin.computeGeneralizedGravityDerivatives(model, data, q)
        low, high = slope * (lower - q), slope * (upper - q)
        keep = ((gravity + np.maximum(low, high).sum(axis=1) > bound)
                | (gravity + np.minimum(low, high).sum(axis=1) < -bound))
        slope, offset = slope[keep], (gravity - slope @ q)[keep]
        return Rows(slope, -bound[keep] - offset, bound[keep] - offset,
                    [name for name, k in zip(self.robot.joint_names, keep) if k])

    def _solve(self, q: np.ndarray, targets: dict, lower: np.ndarray, upper: np.ndarray,
               recovery: float, previous_weight: float | None = None) -> np.ndarray:
        """One Gauss-Newton QP from ``q``: min |r + J (x - q)|^2 + damping |x - q|^2 within
        [lower, upper] and the soft limit rows linearized at ``q``."""
        normal = self.ik.residual(q, targets, previous_weight=previous_weight)
        hessian = normal.hessian
        hessian.flat[:: len(q) + 1] += self.settings.damping  # the diagonal
        linear = normal.gradient - hessian @ q
        soft = [("collision", self._collision_rows(q, lower, upper), COLLISION_WEIGHT)]
        if self.settings.gravity:
            gravity = self._gravity_rows(q, lower, upper, recovery)
            if len(gravity.lower):
                soft.append(("gravity", gravity, GRAVITY_WEIGHT))
        x, _, relaxed = qp.solve(hessian, linear, Rows(None, lower, upper, []), soft)
        if relaxed is not None:
            self.relaxed.append(relaxed)
        return x

    # --- frames -------------------------------------------------------------------------

    def deficit(self, q: np.ndarray) -> float:
        """Largest capsule-model overlap (m, <= 0: every pair clear) at posture ``q``: the
        nonlinear re-check (the pairs the broad phase cannot rule out, measured exactly)."""
        if not len(self.evaluator.pair_point):
            return -self.settings.activation
        frames = self._frames(q)
        candidates = self.broad.candidates(q, frames=frames)
        if not len(candidates):
            return -self.settings.activation
        return float(-self.clearance.clearances(frames, candidates).min())

    def track(self, previous: np.ndarray, targets: dict, bound: float, seconds: float
              ) -> np.ndarray:
        """The frame ``seconds`` s after ``previous`` (a feasible posture): each joint
        within ``bound`` rad of ``previous``, within ``velocity_share`` x its velocity limit
        x ``seconds`` of it (when the share is > 0) and within its limits, ``iterations``
        trust-region QPs."""
        share = self.settings.velocity_share
        step = (np.minimum(bound, share * self.robot.velocity_limit * seconds) if share > 0.0
                else np.full(self.robot.n_joints, bound))
        lower = np.maximum(self.robot.position_lower, previous - step)
        upper = np.minimum(self.robot.position_upper, previous + step)
        return self._descend(previous, self._guided(targets, bound, seconds), lower, upper,
                             self.settings.iterations, self.settings.gravity_recovery * seconds)

    def _descend(self, q: np.ndarray, targets: dict, lower: np.ndarray, upper: np.ndarray,
                 iterations: int, recovery: float, recentre: bool = False) -> np.ndarray:
        """Trust-region QPs from the feasible posture ``q`` within [lower, upper]: a QP's
        posture is accepted only when it passes the nonlinear re-check (``deficit``), else
        the trust region halves. Every accepted posture is feasible, so the result is.
        ``recovery``: how far (share of the limit) a gravity torque past its bound must come
        down (``_gravity_rows``).
        ``recentre``: the pull towards the previous frame follows the iterate (first frame)."""
        radius, accepted, rejected = self.settings.trust_region, 0, 0
        while accepted < iterations and rejected <= REJECTIONS:
            if recentre:
                targets = {**targets, "previous": q}
            try:
                trial = self._solve(q, targets, np.maximum(lower, q - radius),
                                    np.minimum(upper, q + radius), recovery)
            except qp.QpError:  # (DAQP cycling on near-duplicate rows): a smaller step
                trial = None
            if trial is not None and self.deficit(trial) <= 0.0:
                accepted += 1
                if np.abs(trial - q).max() < 1e-6:
                    return trial
                q = trial
            else:
                self.rejected += 1
                rejected += 1
                radius *= 0.5
        return q

    def first(self, targets: dict, starts: list[np.ndarray]) -> np.ndarray:
        """The first frame: from each of ``starts`` clipped into the limits and, when it
        overlaps, pushed out of the capsule model, trust-region QPs until they settle; the
        feasible posture of least gravity excess (``gravity_excess``), then of least task
        residual. Raises UserError when none clears the capsule model."""
        robot, s, rejected = self.robot, self.settings, self.rejected
        targets = self._guided({**targets, "previous": starts[0]}, None)
        best, best_cost, worst = None, (np.inf, np.inf), np.inf
        for start in starts:
            q = self._clear(np.clip(start, robot.position_lower, robot.position_upper))
            deficit = self.deficit(q)
            worst = min(worst, deficit)
            if deficit > 0.0:
                continue
            q = self._descend(q, targets, robot.position_lower, robot.position_upper,
                              s.first_iterations, np.inf, recentre=True)
            cost = (self.gravity_excess(q),
                    self.ik.residual(q, {**targets, "previous": q}).cost)
            if cost < best_cost:
                best, best_cost = q, cost
        if best is None:
            raise InfeasibleError(f"{robot.spec.name}: no posture within the angle limits "
                                  "found that clears the capsule model at the first frame "
                                  f"(nearest attempt {worst * 1e3:.1f} mm inside)")
        self.rejected = rejected  # (the starts' descents are not steps)
        return best

    def gravity_excess(self, q: np.ndarray) -> float:
        """How far (share of the torque limit, past a tolerance of ``GRAVITY_TOLERANCE``)
        the static gravity torque at ``q`` is over ``gravity_ratio`` x the limit (0 without
        the gravity rows)."""
        if not self.settings.gravity:
            return 0.0
        gravity = pin.computeGeneralizedGravity(self.robot.model, self.gravity_data, q)
        ratio = float((np.abs(gravity) / self.robot.torque_limit).max())
        return max(ratio - self.settings.gravity_ratio - GRAVITY_TOLERANCE, 0.0)

    def _clear(self, q: np.ndarray) -> np.ndarray:
        """``q`` moved (least change, steps of at most ``trust_region``) until every capsule
        pair is clear; ``q`` unchanged if it is already."""
        robot, s = self.robot, self.settings
        for _ in range(s.first_iterations):
            if self.deficit(q) <= 0.0:
                break
            lower = np.maximum(robot.position_lower, q - s.trust_region)
            upper = np.minimum(robot.position_upper, q + s.trust_region)
            try:
                q, _, _ = qp.nearest_point(q, Rows(None, lower, upper, []), [
                    ("collision", self._collision_rows(q, lower, upper),
                     COLLISION_WEIGHT)])
            except qp.QpError:
                break  # this start is left (first() tries the others)
        return q


def feasible_settings(ik_settings, feasible: FeasibleSettings):
    """The IK weights of the feasible mode: the raw IK's, plus the hand position."""
    return replace(ik_settings, hand_position=feasible.hand_position, guide=feasible.guide)
