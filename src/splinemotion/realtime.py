"""The real-time approach (Section 5): streaming decomposition and online limits.

Frames arrive one at a time. Every ``1 / rate`` seconds the incoming joint angles become the
newest control point (Section 5.1); the limiter alters that point alone (the earlier ones are
final, Section 5.2) and the segment it completes is sent out as commands at the drive rate.

Decompositions (the stream's first control points):

- ``redundant`` (Fig. 9): one redundant point 2 s0 - s1 before the first sample; the curve is
  on the input's time axis and a segment is final one control-point period after it ends
  (the third sample completes the first segment);
- ``two_redundant`` (Fig. 10): two redundant points, so the second sample already completes a
  segment, but the curve itself runs one period behind the input.

A redundant point 2 s_M - s_{M-1} closes the curve at ``finish()``.

Limiters:

- ``paper``: angle, collision, velocity as in the paper, each altering the newest point in
  turn (the last one applied wins);
- ``eq19``: ``paper`` followed by the real-time torque limit of eq. (19), which changes the
  newest point without clamping it (the paper's Fig. 14: the angle limit breaks);
- ``joint``: beyond the paper (its open problems 1 and 2): one small QP over all joints of the
  newest point, the distance to the incoming point as objective, angle and velocity as bounds,
  torque at ``torque_points`` parameters of the completed segment and every nearby collision
  pair (and the stopping continuation) as linearized rows. The rows are linearized where the
  curve would go on at its present velocity, then corrected along each QP step (a secant
  update: no new derivatives) and re-solved; a point is accepted only when the nonlinear
  check passes, else it backs off towards the previous point (which its own continuation
  made safe to repeat). When the rows leave no room, angle and velocity stay hard and the
  torque (then collision) rows give the least (DAQP's weighted soft constraints): the status
  says where.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.bspline import Spline
from splinemotion.collision import CollisionModel
from splinemotion.errors import UserError
from splinemotion.limits import AngleLimit, CollisionLimit, Rows, TorqueLimit, VelocityLimit
from splinemotion.qp import nearest_point
from splinemotion.robot import Robot
from splinemotion.validation import CONTROL_RATE, SAMPLE_RATE, Range, at_least, check_ranges

LIMITERS = ("paper", "eq19", "joint")
DECOMPOSITIONS = ("redundant", "two_redundant")
VELOCITY_CHECKS = ("hull", "knots")

#: Slack weights of the joint limiter (per squared relative torque excess, per squared metre
#: of clearance) against the squared distance (rad^2) to the incoming point: lexicographic in
#: practice, collision above torque.
TORQUE_SLACK_WEIGHT = 1e6
COLLISION_SLACK_WEIGHT = 1e8
#: Nonlinear re-checks of the joint limiter's back-off towards the previous point, and the
#: fraction of the chord estimate each one tries (the excess, a maximum of nearly linear
#: functions of the step, is nearly convex: its chord lies above it)
BACK_OFF_CHECKS = 3
BACK_OFF_FRACTION = 0.9
#: Linearized solves that project the stream's first posture onto the torque and collision rows
START_SOLVES = 20
START_STEP = 0.1  # rad: the largest change per solve


@dataclass
class StreamSettings:
    rate: float = 20.0  # control points per second (Section 5.1: set, not chosen by eq. 11)
    drive_rate: float = 200.0  # commands per second
    limiter: str = "joint"  # paper | eq19 | joint
    decomposition: str = "redundant"  # redundant (Fig. 9) | two_redundant (Fig. 10)
    velocity_check: str = "hull"  # hull (for all t) | knots (eq. 3, at knots only)
    torque: bool = True  # the joint limiter's torque rows
    torque_points: int = 3  # parameters per segment where the joint limiter bounds torque
    collision_samples: int = 2  # parameters per segment of the linearized collision rows
    look_ahead: bool = True  # joint limiter: keep the stopping continuation feasible too
    relinearizations: int = 1  # joint limiter: QP solves per point (later ones: secant rows)
    collision: bool = False  # runs: limit the run's collision model too (slow with the default)

    RANGES: ClassVar[dict[str, Range]] = {
        "rate": CONTROL_RATE, "drive_rate": SAMPLE_RATE, "torque_points": at_least(1, 100),
        "collision_samples": at_least(1, 100), "relinearizations": at_least(1, 100)}

    def check(self) -> None:
        check_ranges(self, self.RANGES, "stream")
        for key, value, allowed in (("limiter", self.limiter, LIMITERS),
                                    ("decomposition", self.decomposition, DECOMPOSITIONS),
                                    ("velocity_check", self.velocity_check, VELOCITY_CHECKS)):
            if value not in allowed:
                raise UserError(f"stream.{key} must be one of {', '.join(allowed)}, got "
                                f"{value!r}")


@dataclass
class Commands:
    """Robot commands that became final: curve time, the input time at which each became
    final, and angle, velocity, acceleration per joint."""

    times: np.ndarray  # (N,)
    final_at: np.ndarray  # (N,)
    angles: np.ndarray  # (N, J)
    velocities: np.ndarray
    accelerations: np.ndarray

    @classmethod
    def empty(cls, n_joints: int) -> Commands:
        return cls(np.zeros(0), np.zeros(0), *(np.zeros((0, n_joints)) for _ in range(3)))

    @classmethod
    def concatenate(cls, parts: list[Commands]) -> Commands:
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                     ("times", "final_at", "angles", "velocities", "accelerations")))


@dataclass
class StreamStatus:
    control_points: int = 0
    step_seconds: list[float] = field(default_factory=list)  # limiter + commands, per point
    start_seconds: float = 0.0  # once: the redundant start point(s) and the held posture
    relaxed: list[dict] = field(default_factory=list)  # joint limiter: rows it had to relax
    segment_lags: list[float] = field(default_factory=list)  # final_at - end, per segment

    def summary(self) -> dict:
        steps = np.array(self.step_seconds) * 1e3 if self.step_seconds else np.zeros(1)
        return {"control_points": self.control_points,
                "step_ms": {"p50": float(np.percentile(steps, 50)),
                            "p99": float(np.percentile(steps, 99)), "max": float(steps.max())},
                "start_ms": 1e3 * self.start_seconds,
                "relaxed_steps": len(self.relaxed), "relaxed": self.relaxed[:20],
                "segment_lag_s": {"min": float(min(self.segment_lags, default=0.0)),
                                  "max": float(max(self.segment_lags, default=0.0))}}


def knot_period(rate: float, frame_period: float | None = None) -> float:
    """``1 / rate``, snapped to a whole number of input frames when that is within 1 % (the
    paper downsamples: every n-th frame becomes a control point, no interpolation, no wait
    for the next frame); otherwise control points are interpolated between frames."""
    period = 1.0 / rate
    if frame_period:
        frames = max(1, round(period / frame_period))
        if abs(frames * frame_period - period) <= 0.01 * period:
            return frames * frame_period
    return period


class Stream:
    """Push frames (time, joint angles) one by one; get back the commands that became final.

    >>> stream = Stream(robot)
    >>> for t, q in zip(times, angles):
    ...     commands = stream.push(t, q)
    >>> tail = stream.finish()
    >>> stream.spline  # the final curve, for the verifier
    """

    def __init__(self, robot: Robot, settings: StreamSettings | None = None,
                 collision: CollisionModel | None = None, frame_period: float | None = None):
        self.robot, self.settings = robot, settings or StreamSettings()
        self.settings.check()
        s = self.settings
        self.knot_period = T = knot_period(s.rate, frame_period)
        self.angle = AngleLimit(robot.position_lower, robot.position_upper)
        self.velocity = VelocityLimit(robot.velocity_limit, T, self.angle,
                                      "hull" if s.velocity_check == "hull" else "mid")
        self.torque = TorqueLimit(robot, T, self.angle, online_points=s.torque_points,
                                  look_ahead=s.look_ahead)
        self.collision = (CollisionLimit(robot, collision, T, self.angle,
                                         online_samples=s.collision_samples,
                                         look_ahead=s.look_ahead)
                          if collision is not None and collision.pairs else None)
        self.status = StreamStatus()
        self._points: list[np.ndarray] = []
        self._samples: list[np.ndarray] = []  # raw control-point samples (before limiting)
        self._start: float | None = None
        self._last: tuple[float, np.ndarray] | None = None
        self._emitted = 0  # drive samples sent
        self._active: dict[str, np.ndarray] | None = None  # the joint limiter's last QP
        self._hold_excess: np.ndarray | None = None  # repeating this point: at most these
        self._finished = False

    # --- the stream ------------------------------------------------------------------------

    @property
    def spline(self) -> Spline:
        """The final curve so far (every control point decided)."""
        if len(self._points) < 4:
            raise UserError("the stream has no complete segment yet: push frames over "
                            f"{2 if self.settings.decomposition == 'redundant' else 1} "
                            "control-point periods (or finish())")
        return Spline(np.array(self._points), self.knot_period, self._origin)

    @property
    def _origin(self) -> float:
        """The curve's start time (s): the first frame's, or ``limit``'s ``start_time``."""
        if self._start is None:
            raise UserError("the stream has no frame yet: push one first")
        return self._start

    def push(self, time_s: float, angles: np.ndarray) -> Commands:
        """One input frame; returns the commands that became final with it."""
        if self._finished:
            raise UserError("the stream is finished: no frames after finish()")
        angles = np.asarray(angles, float)
        if angles.shape != (self.robot.n_joints,):
            raise UserError(f"a frame has {angles.shape} angles, the robot controls "
                            f"{self.robot.n_joints} joints")
        if not np.isfinite(angles).all() or not np.isfinite(time_s):
            raise UserError(f"the frame at t={time_s} has non-finite values")
        parts = []
        if self._last is None:
            self._start = float(time_s)
            parts.append(self._sample(angles, time_s))
        else:
            last_time, last_angles = self._last
            if not time_s > last_time:
                raise UserError(f"frame times must increase: {time_s} after {last_time}")
            while True:
                due = self._origin + len(self._samples) * self.knot_period
                if due > time_s + 1e-9:
                    break
                w = (due - last_time) / (time_s - last_time)
                parts.append(self._sample((1 - w) * last_angles + w * angles, time_s))
        self._last = (float(time_s), angles)
        if len(parts) == 1:
            return parts[0]
        return Commands.concatenate(parts) if parts else Commands.empty(self.robot.n_joints)

    def finish(self) -> Commands:
        """Close the curve with the redundant end point; returns the last commands."""
        self._finished = True
        if len(self._points) < 3 or self._last is None:
            raise UserError("the stream needs frames over at least one control-point period "
                            f"({self.knot_period:.3f} s) before finish()")
        target = 2.0 * self._points[-1] - self._points[-2]
        final_at = self._last[0]
        commands = self._add(target, final_at, closing=True)
        end = self._origin + (len(self._points) - 4) * self.knot_period
        return Commands.concatenate([commands, self._commands(end, final_at, last=True)])

    def limit(self, control_points: np.ndarray, fixed_end: bool = False,
              start_time: float = 0.0) -> np.ndarray:
        """Offline use (the filter's ``sweep`` mode): the limiter on a decomposed curve's
        control points in time order, each the incoming point of one step. The redundant
        start and end points are rebuilt as the stream builds them, or, with ``fixed_end``,
        the first and last three points are kept as they are (the stream then starts from
        them as given). Returns the limited control points (as many as given); the status
        times are those of each point's knot (``start_time`` + (index - 1) x period)."""
        if self._points or self._finished:
            raise UserError("Stream.limit needs a fresh stream")
        points = np.asarray(control_points, float)
        if len(points) < 7:
            raise UserError(f"Stream.limit needs at least 7 control points, got {len(points)}")
        self._start = start_time
        self._last = (start_time + (len(points) - 3) * self.knot_period, points[-2])
        if fixed_end:
            self._points = [p.copy() for p in points[:3]]
            targets = points[3:-3]
        else:
            self._points = self._seeds(points[1], points[2])
            targets = points[2:-1]
        for target in targets:
            self._add(target, start_time + (len(self._points) - 1) * self.knot_period)
        if fixed_end:
            self._finished = True
            return np.vstack([self._points, points[-3:]])
        self.finish()
        return np.array(self._points)

    # --- decomposition (Section 5.1) -------------------------------------------------------

    def _sample(self, sample: np.ndarray, final_at: float) -> Commands:
        self._samples.append(sample)
        n = len(self._samples)
        if n < 2:
            return Commands.empty(self.robot.n_joints)
        if n == 2:  # the redundant start point(s), now that the direction is known
            self._points = self._seeds(*self._samples)
        return self._add(sample, final_at)

    def _seeds(self, first: np.ndarray, second: np.ndarray) -> list[np.ndarray]:
        """The redundant point(s) before ``first``, continuing the line from ``second`` back
        (Fig. 9 / Fig. 10), within the angle limits and the velocity hull. The joint limiter
        shortens the line (halving it) until the robot could stop from it within the torque
        limits: the first control points are never limited again."""
        tick = time.perf_counter()
        bound = self.robot.velocity_limit * self.knot_period
        slope = np.clip(first - second, -bound, bound)
        count = 1 if self.settings.decomposition == "redundant" else 2
        joint = self.settings.limiter == "joint" and bool(self._soft_limits())
        start = self._feasible_start(self.angle.clamp(first)) if joint \
            else self.angle.clamp(first)
        for scale in (1.0, 0.5, 0.25, 0.125, 0.0):
            seeds = [start]
            for _ in range(count):
                seeds.insert(0, self.angle.clamp(seeds[0] + scale * slope))
            if not joint:
                break
            window = np.vstack([seeds[0]] * (3 - len(seeds)) + seeds + [seeds[-1]])
            if self._excesses(self._soft_limits(), window, len(seeds) == 3).max() <= 0.0:
                break
        self.status.start_seconds = time.perf_counter() - tick
        return seeds

    def _feasible_start(self, posture: np.ndarray) -> np.ndarray:
        """The posture nearest ``posture`` in the angle limits that the robot can hold: its
        gravity torque within the torque rows' margin and (with a collision model) every
        pair clear. Linearized rows, re-solved; when the full steps cycle (gravity and
        clearance pull apart), again in steps of at most ``START_STEP`` (a trust region);
        the better of the two."""
        full = self._projected_start(posture, None)
        full_excess = self._start_excess(full)
        if full_excess <= 0.0:
            return full
        damped = self._projected_start(posture, START_STEP)
        return damped if self._start_excess(damped) < full_excess else full

    def _start_excess(self, x: np.ndarray) -> float:
        """How far a held posture ``x`` is past the torque (relative) or collision (m) rows."""
        return float(self._excesses(self._soft_limits(), np.array([x] * 4), True).max())

    def _projected_start(self, posture: np.ndarray, step: float | None) -> np.ndarray:
        model, data, limit = self.robot.model, self.robot.data, self.robot.torque_limit
        bound = self.torque.online_margin * limit
        box = self.angle.linearized(np.zeros((4, self.robot.n_joints)))
        x, binding = posture.copy(), set()  # a limit once violated keeps its rows
        for _ in range(START_SOLVES):
            rows, violated = [], False
            if self.settings.torque:
                gravity = pin.computeGeneralizedGravity(model, data, x)
                over = (np.abs(gravity) > limit * (1.0 + self.torque.online_tolerance)).any()
                if over or "torque" in binding:
                    slope = pin.computeGeneralizedGravityDerivatives(model, data, x)
                    offset = gravity - slope @ x
                    rows.append(("torque", Rows(slope, -bound - offset, bound - offset,
                                                list(self.robot.joint_names)),
                                 TORQUE_SLACK_WEIGHT))
                violated |= over
            if self.collision:
                clear = self.collision.posture_rows(np.zeros((1, len(x))), np.ones(1), x,
                                                    self.collision.activation)
                over = bool((clear.A @ x < clear.lower).any())
                if over or "collision" in binding:
                    rows.append(("collision", clear, COLLISION_SLACK_WEIGHT))
                violated |= over
            if not violated:
                break
            binding |= {name for name, _, _ in rows}
            region = box if step is None else Rows(  # the rows are linearized at x
                None, np.maximum(box.lower, x - step), np.minimum(box.upper, x + step), [])
            x, _, _ = nearest_point(posture, region, rows)
        return x

    # --- limiting (Section 5.2) ------------------------------------------------------------

    def _add(self, target: np.ndarray, final_at: float, closing: bool = False) -> Commands:
        tick = time.perf_counter()
        inside = len(self._points) >= 3  # else: the first knot only (window[0] unused)
        previous = self._points[-3:] if inside else [self._points[0], *self._points]
        window = np.vstack([*previous, target])
        if self.settings.limiter == "joint":
            self._joint_limiter(window, inside, target, final_at)
        else:
            for limit in self._paper_limits():
                limit.online(window, inside)
        self._points.append(window[3].copy())
        self.status.control_points = len(self._points)
        if len(self._points) < 4:
            commands = Commands.empty(self.robot.n_joints)
        else:
            begin = self._origin + (len(self._points) - 4) * self.knot_period
            if not closing:  # the closing segment is final when the stream ends
                self.status.segment_lags.append(final_at - (begin + self.knot_period))
            commands = self._commands(begin, final_at)
        self.status.step_seconds.append(time.perf_counter() - tick)  # limiter + commands
        return commands

    def _paper_limits(self) -> list:
        limits = [self.angle] + ([self.collision] if self.collision else []) + [self.velocity]
        return limits + ([self.torque] if self.settings.limiter == "eq19" else [])

    def _soft_limits(self) -> list[tuple[TorqueLimit | CollisionLimit, float]]:
        limits = [(self.torque, TORQUE_SLACK_WEIGHT)] if self.settings.torque else []
        return limits + ([(self.collision, COLLISION_SLACK_WEIGHT)] if self.collision else [])

    def _joint_limiter(self, window: np.ndarray, inside: bool, target: np.ndarray,
                       final_at: float) -> None:
        """The QP of the module docstring, linearized first where the curve would go on at
        its present velocity (2 p2 - p1, in the box), then updated along each step (secant)
        and re-solved; if the nonlinear re-check still fails, the point backs off towards the
        previous one (repeating it is feasible: its continuation was checked)."""
        box = self.velocity.linearized(window, inside)  # angle and velocity: hard bounds
        soft = self._soft_limits()
        if not soft:
            window[3] = np.clip(target, box.lower, box.upper)
            return
        hold = np.clip(window[2], box.lower, box.upper)
        window[3] = np.clip(2.0 * window[2] - window[1], box.lower, box.upper)
        for solve in range(self.settings.relinearizations):
            rows = [(limit.name, limit.linearized(window, inside, secant=solve > 0), weight)
                    for limit, weight in soft]
            window[3], self._active, relaxed = nearest_point(target, box, rows, self._active)
            excesses = self._excesses(soft, window, inside)
            if excesses.max() <= 0.0:
                break
        else:
            solution = window[3].copy()
            window[3] = hold
            # repeating the previous point passes when its continuation was checked
            held = self._excesses(soft, window, inside) if self._hold_excess is None \
                else self._hold_excess
            if held.max() <= 0.0:
                window[3], excesses = self._back_off(soft, window, inside, hold, held,
                                                     solution, excesses)
            else:  # even repeating the previous point breaks a limit: say so
                window[3] = solution
                relaxed = {"limit": "/".join(limit.name for limit, _ in soft),
                           "where": "previous point infeasible",
                           "relaxed_by": float(excesses.max())}
        excess = float(excesses.max())
        if relaxed is not None and excess > 0.0:
            self.status.relaxed.append({"time": final_at, **relaxed, "excess": excess})
        self._hold_excess = excesses if inside and self.settings.look_ahead and excess <= 0.0 \
            else None

    def _back_off(self, soft, window, inside, hold, held, solution, excesses):
        """The point on the line from ``hold`` (excesses ``held`` <= 0, one per limit) to
        ``solution`` where the chord of the first limit it breaks crosses zero (each limit's
        excess, a maximum of nearly linear functions of the step, is nearly convex: its chord
        lies above it), scaled by ``BACK_OFF_FRACTION``; re-checked, and on failure again on
        the chords to the failed point. Returns the point and its excesses (the hold itself
        when every check fails)."""
        step, reach = solution - hold, 1.0
        for _ in range(BACK_OFF_CHECKS):
            broken = excesses > 0.0
            reach *= BACK_OFF_FRACTION * (held[broken] / (held[broken]
                                                           - excesses[broken])).min()
            window[3] = hold + reach * step
            excesses = self._excesses(soft, window, inside)
            if excesses.max() <= 0.0:
                return window[3], excesses
        return hold, held

    @staticmethod
    def _excesses(soft, window, inside) -> np.ndarray:
        """Each soft limit's online excess (<= 0: it holds)."""
        return np.array([limit.online_excess(window, inside) for limit, _ in soft])

    # --- commands ---------------------------------------------------------------------------

    def _commands(self, begin: float, final_at: float, last: bool = False) -> Commands:
        """Drive samples of the newest segment [begin, begin + T) (its end too when
        ``last``)."""
        rate, first = self.settings.drive_rate, self._emitted
        end = (begin + self.knot_period - self._origin) * rate
        count = int(np.floor(end + 1e-9) if last else np.ceil(end - 1e-9)) + (1 if last else 0)
        count -= first
        if count <= 0:
            return Commands.empty(self.robot.n_joints)
        times = self._origin + np.arange(first, first + count) / rate
        self._emitted += count
        u = np.clip((times - begin) / self.knot_period, 0.0, 1.0)
        values = bspline.state_weights(u, self.knot_period) @ np.array(self._points[-4:])
        return Commands(times, np.full(count, final_at), *values)

    def report(self) -> dict:
        """Settings, the guarantees, timings, relaxations and lags of the stream so far."""
        points = np.array(self._points)
        return {"settings": vars(self.settings), "knot_period": self.knot_period,
                "guarantees": self.guarantees(),
                "control_point_angle_excess": float(self.angle.excess(points).max()),
                **self.status.summary()}

    def guarantees(self) -> dict:
        holds = {"angle": self.angle.holds,
                 "velocity": self.velocity.holds if self.settings.velocity_check == "hull"
                 else "at knots only (eq. 3)"}
        if self.settings.limiter == "eq19":
            holds["angle"] = "not guaranteed: eq. (19) moves the newest point past it"
            holds["torque"] = "at knots only (eq. 19)"
        if self.settings.limiter == "joint" and self.settings.torque:
            holds["torque"] = (f"at {self.settings.torque_points} points per period "
                               "(linearized, re-checked), unless the status reports it relaxed")
        if self.collision:
            holds["collision"] = (
                "at points 1/128 of a period apart (a prismatic joint: no lever bound), "
                "unless relaxed" if self.collision.evaluator.any_prismatic else
                "for all t (capsule model: each segment's re-check bounds the clearance "
                "between its samples by the joints' lever and speed), unless relaxed")
        return holds


def uniform_frame_period(times: np.ndarray) -> float | None:
    """The frame period of evenly spaced ``times`` (None when they are not)."""
    steps = np.diff(np.asarray(times, float))
    if len(steps) and np.ptp(steps) <= 1e-6 * steps.max():
        return float(steps[0])
    return None


def stream_motion(robot: Robot, times: np.ndarray, angles: np.ndarray,
                  settings: StreamSettings | None = None,
                  collision: CollisionModel | None = None) -> tuple[Stream, Commands]:
    """Feed a whole motion through a :class:`Stream` as fast as possible."""
    stream = Stream(robot, settings, collision, uniform_frame_period(times))
    parts = [stream.push(t, q) for t, q in zip(times, angles)]
    parts.append(stream.finish())
    return stream, Commands.concatenate(parts)
