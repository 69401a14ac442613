"""Receding horizon (beyond the paper): each newest point from a plan that comes to rest.

The joint limiter keeps every point ready to stop within two periods (its look-ahead); a
torque-limited arm pays for that in speed: Talos at its real limits, streamed, keeps its hands
45-61 cm from the performer's on the fast CMU clips (bench/README.md). Here each step plans
instead. The preview's penalties (``splinemotion.preview``: torque, velocity, acceleration,
contacts) bend a window of control points towards the samples: the three final points held,
the newest point, the ``future`` samples the stream holds back (its latency) and ``stop``
periods more, the window's last three points at rest. The plan's first point becomes the
newest point when the whole plan passes the online checks (``Horizon.passes``: torque at the
torque limit's online points of every segment, collision for all t on the capsule model,
velocity hull, acceleration, angle); the plan is then that point's stopping continuation.
Otherwise the previous plan's next point is taken (checked with it) and the rest of that
plan is the continuation. So every committed segment has been checked and the curve can
always come to rest (the recursive feasibility of the joint limiter's hold point), along a
stop planned over ``stop`` periods instead of two.
"""

from __future__ import annotations

import numpy as np

from splinemotion import bspline
from splinemotion.banded import WIDTH
from splinemotion.limits.acceleration import AccelerationLimit
from splinemotion.limits.angle import AngleLimit
from splinemotion.limits.collision import CollisionLimit
from splinemotion.limits.torque import TorqueLimit
from splinemotion.preview import Preview, PreviewSettings, WindowRows
from splinemotion.robot import Robot

#: scale of the rest rows (the last three points' steps, relative to the velocity limit)
#: against the preview's: at 1 their penalty leaves 0.2 rad/s at the end, a jolt at the stop
REST_WEIGHT = 30.0


def _rest(count: int, knot_period: float, velocity_limit: np.ndarray) -> WindowRows:
    """The window's last three control points equal (the plan at rest at its end): its two
    last steps per joint, relative to the velocity limit x ``REST_WEIGHT``."""
    return WindowRows(count - WIDTH, np.array([[0.0, 1.0, -1.0, 0.0], [0.0, 0.0, 1.0, -1.0]]),
                      knot_period * velocity_limit / REST_WEIGHT)


class Horizon:
    """Plans of ``4 + future + stop`` control points for one robot at one knot period;
    ``torque``, ``collision`` and ``acceleration`` are limits the plans must pass besides the
    angle and velocity ones (None: not limited).

    >>> horizon = Horizon(robot, knot_period, future=4, stop=8, torque=torque_limit)
    >>> kept = horizon.next_point(window, future_samples)  # window[3] is now the point
    """

    def __init__(self, robot: Robot, knot_period: float, future: int, stop: int,
                 torque: TorqueLimit | None = None, collision: CollisionLimit | None = None,
                 acceleration: AccelerationLimit | None = None):
        self.robot, self.knot_period, self.future = robot, knot_period, future
        self.torque, self.collision, self.acceleration = torque, collision, acceleration
        self.angle = AngleLimit(robot.position_lower, robot.position_upper)
        count = WIDTH + future + stop
        held = np.zeros(count, bool)
        held[:3] = True
        evaluator = collision.evaluator if collision is not None else None
        self.preview = Preview(robot, knot_period, count,
                               PreviewSettings(torque=torque is not None), evaluator, held,
                               [(_rest(count, knot_period, robot.velocity_limit), 0.0, 0.0)])
        self.shape = (count, robot.n_joints)
        #: the stopping continuation (M >= 2, J) of the last point: the rest of its plan
        self.plan: np.ndarray | None = None

    def next_point(self, window: np.ndarray, future: np.ndarray) -> bool:
        """Set the newest point ``window[3]`` (the incoming sample on entry; ``window`` (4, J),
        rows 0-2 final) from a plan towards it and the ``future`` (F, J) samples after it
        (the first ``self.future`` are used). Returns whether the new plan passed; if not,
        the point is the previous plan's next one: ``plan`` must be the continuation the
        previous point was checked with (set by the caller for a point chosen otherwise;
        None: its repetition)."""
        reference = np.empty(self.shape)
        reference[:3] = window[:3]
        known = np.vstack([window[3:], future[: self.future]])
        reference[3:3 + len(known)] = known
        reference[3 + len(known):] = known[-1]
        bent, _ = self.preview.bend(reference)
        bent[3:] = self._within_velocity(window[2], bent[3:])
        plan = np.vstack([bent[4:], bent[-1:], bent[-1:]])
        trial = np.vstack([window[:3], bent[3]])
        if self.passes(trial, plan):
            window[3], self.plan = bent[3], plan
            return True
        window[3], self.plan = self._fallback(window[2])
        return False

    def passes(self, window: np.ndarray, plan: np.ndarray) -> bool:
        """Whether the segment ``window`` (4, J) completes and those through ``plan`` (M, J)
        keep every limit: angle and velocity hull (derivative control points) exactly,
        acceleration (second-derivative ones) where a joint has one, torque at the torque
        limit's online points, clearance for all t."""
        ahead = np.vstack([window[2:], plan])
        if (self.angle.excess(ahead) > 0.0).any() or (np.abs(bspline.derivative_control_points(
                ahead, self.knot_period)) > self.robot.velocity_limit).any():
            return False
        if self.acceleration is not None and (self.acceleration.excess(
                np.vstack([window[1:], plan])) > 0.0).any():
            return False
        if self.torque is not None and self.torque.online_excess(window, True, plan) > 0.0:
            return False
        return self.collision is None or self.collision.online_excess(window, True, plan) <= 0.0

    def _within_velocity(self, last: np.ndarray, points: np.ndarray) -> np.ndarray:
        """``points`` (n, J) after ``last`` (J,), each step clipped to the velocity limit
        (the preview's velocity rows are penalties) and within the angle limits. The clip
        stays a billionth inside the limit: (a + d) - a can round past d, and the check in
        ``passes`` is exact."""
        robot = self.robot
        bound = robot.velocity_limit * self.knot_period * (1.0 - 1e-9)
        out, previous = points.copy(), last
        for k in range(len(out)):
            out[k] = np.clip(previous + np.clip(out[k] - previous, -bound, bound),
                             robot.position_lower, robot.position_upper)
            previous = out[k]
        return out

    def _fallback(self, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The previous plan's next point and the rest of that plan; without a plan, the
        last point ``last`` (J,) again (its repetition was checked)."""
        if self.plan is None:
            return last.copy(), np.vstack([last, last])
        rest = self.plan[1:] if len(self.plan) > 2 else self.plan[-1:].repeat(2, axis=0)
        return self.plan[0].copy(), rest
