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

A redundant point 2 s_M - s_{M-1} closes the curve at ``finish()`` (the ``horizon`` limiter:
the last point's plan, which comes to rest).

The limiter (``splinemotion.limiter``: ``paper``, ``eq19``, the ``joint`` QP or the
``horizon`` plans) alters the newest point; this module decomposes the stream and sends the
commands. With ``latency`` the stream holds that many seconds of samples back and the
horizon limiter plans with them: every command is final that much later.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from splinemotion import bspline
from splinemotion.bspline import Spline
from splinemotion.collision import CollisionModel
from splinemotion.errors import UserError
from splinemotion.limiter import Limiter, LimiterSettings
from splinemotion.robot import Robot
from splinemotion.validation import CONTROL_RATE, SAMPLE_RATE, Range, at_least

DECOMPOSITIONS = ("redundant", "two_redundant")


@dataclass
class StreamSettings(LimiterSettings):
    """The limiter's settings (``LimiterSettings``) and the stream's own."""

    rate: float = 20.0  # control points per second (Section 5.1: set, not chosen by eq. 11)
    drive_rate: float = 200.0  # commands per second
    decomposition: str = "redundant"  # redundant (Fig. 9) | two_redundant (Fig. 10)
    collision: bool = False  # runs: limit the run's collision model too (slow with the default)
    #: s of samples held back before the newest point is chosen, for the horizon limiter to
    #: plan with (a delay of as much, rounded to whole periods)
    latency: float = 0.0

    RANGES: ClassVar[dict[str, Range]] = {
        **LimiterSettings.RANGES, "rate": CONTROL_RATE, "drive_rate": SAMPLE_RATE,
        "latency": at_least(0.0, 2.0, "s")}
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {
        **LimiterSettings.CHOICES, "decomposition": DECOMPOSITIONS}

    def check(self, prefix: str = "stream") -> None:
        super().check(prefix)
        if self.limiter == "horizon" and self.velocity_check != "hull":
            raise UserError(f"{prefix}.velocity_check {self.velocity_check!r}: the horizon "
                            "limiter checks the velocity for all t (hull) on every plan")
        if self.latency > 0.0 and self.limiter != "horizon":
            raise UserError(f"{prefix}.latency ({self.latency:g} s) is for the horizon "
                            f"limiter, which plans with the samples held back; "
                            f"{prefix}.limiter is {self.limiter!r}")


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
    #: horizon limiter: times (s) where a new plan failed its check and the previous
    #: plan's next point was sent
    fallbacks: list[float] = field(default_factory=list)
    segment_lags: list[float] = field(default_factory=list)  # final_at - end, per segment

    def summary(self) -> dict:
        steps = np.array(self.step_seconds) * 1e3 if self.step_seconds else np.zeros(1)
        return {"control_points": self.control_points,
                "step_ms": {"p50": float(np.percentile(steps, 50)),
                            "p99": float(np.percentile(steps, 99)), "max": float(steps.max())},
                "start_ms": 1e3 * self.start_seconds,
                "relaxed_steps": len(self.relaxed), "relaxed": self.relaxed[:20],
                "fallback_steps": len(self.fallbacks), "fallbacks": self.fallbacks[:20],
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
        self.knot_period = knot_period(s.rate, frame_period)
        self.held_back = int(round(s.latency / self.knot_period))  # samples (latency)
        self.limiter = Limiter(robot, self.knot_period, s, collision, future=self.held_back)
        self.status = StreamStatus(relaxed=self.limiter.relaxed,
                                   fallbacks=self.limiter.fallbacks)
        self._points: list[np.ndarray] = []
        self._samples: list[np.ndarray] = []  # raw control-point samples (before limiting)
        self._start: float | None = None
        self._last: tuple[float, np.ndarray] | None = None
        self._emitted = 0  # drive samples sent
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
        """One input frame (``time_s`` s, ``angles`` (J,) rad); returns the commands that
        became final with it."""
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
        """Close the curve: the points of the samples held back, then the redundant end
        point (the horizon limiter: the last point's plan to rest); returns the last
        commands."""
        self._finished = True
        if len(self._samples) < 2 or self._last is None:
            raise UserError("the stream needs frames over at least one control-point period "
                            f"({self.knot_period:.3f} s) before finish()")
        final_at = self._last[0]
        parts = [self._add_due(due, final_at)  # the samples held back
                 for due in range(max(len(self._samples) - self.held_back, 1),
                                  len(self._samples))]
        plan = self.limiter.horizon.plan if self.limiter.horizon is not None else None
        if plan is None:
            parts.append(self._add(2.0 * self._points[-1] - self._points[-2], final_at,
                                   closing=True))
        else:  # the last point's plan to rest, checked with it: the curve ends at rest
            parts += [self._append(point, final_at, closing=True) for point in plan]
        end = self._origin + (len(self._points) - 4) * self.knot_period
        return Commands.concatenate([*parts, self._commands(end, final_at, last=True)])

    # --- decomposition (Section 5.1) -------------------------------------------------------

    def _sample(self, sample: np.ndarray, final_at: float) -> Commands:
        self._samples.append(sample)
        return self._add_due(len(self._samples) - 1 - self.held_back, final_at)

    def _add_due(self, due: int, final_at: float) -> Commands:
        """The point of sample ``due``, planned with the samples after it."""
        if due < 1:
            return Commands.empty(self.robot.n_joints)
        if due == 1:  # the redundant start point(s), now that the direction is known
            self._points = self._seeds(self._samples[0], self._samples[1])
        return self._add(self._samples[due], final_at, np.array(self._samples[due + 1:]))

    def _seeds(self, first: np.ndarray, second: np.ndarray) -> list[np.ndarray]:
        """The redundant point(s) before ``first`` (Fig. 9: one, Fig. 10: two), then
        ``first`` (``Limiter.seeds``)."""
        tick = time.perf_counter()
        count = 1 if self.settings.decomposition == "redundant" else 2
        seeds = self.limiter.seeds(first, second, count)
        self.status.start_seconds = time.perf_counter() - tick
        return seeds

    # --- limiting (Section 5.2) ------------------------------------------------------------

    def _add(self, target: np.ndarray, final_at: float, future: np.ndarray | None = None,
             closing: bool = False) -> Commands:
        tick = time.perf_counter()
        point = self.limiter.next_point(self._points, target, final_at, future)
        return self._append(point, final_at, closing, tick)

    def _append(self, point: np.ndarray, final_at: float, closing: bool = False,
                tick: float | None = None) -> Commands:
        """``point`` as the newest control point, and the commands it makes final; with
        ``tick`` (when the limiter's step began) the step's time is recorded (a point of the
        last plan, appended at ``finish``, is no step)."""
        self._points.append(point)
        self.status.control_points = len(self._points)
        if len(self._points) < 4:
            commands = Commands.empty(self.robot.n_joints)
        else:
            begin = self._origin + (len(self._points) - 4) * self.knot_period
            if not closing:  # the closing segment is final when the stream ends
                self.status.segment_lags.append(final_at - (begin + self.knot_period))
            commands = self._commands(begin, final_at)
        if tick is not None:
            self.status.step_seconds.append(time.perf_counter() - tick)  # limiter + commands
        return commands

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
                "control_point_angle_excess": float(
                    self.limiter.angle.excess(points).max()),
                **self.status.summary()}

    def guarantees(self) -> dict:
        return self.limiter.guarantees()


def uniform_frame_period(times: np.ndarray) -> float | None:
    """The frame period of evenly spaced ``times`` (None when they are not)."""
    steps = np.diff(np.asarray(times, float))
    if len(steps) and np.ptp(steps) <= 1e-6 * steps.max():
        return float(steps[0])
    return None


def stream_motion(robot: Robot, times: np.ndarray, angles: np.ndarray,
                  settings: StreamSettings | None = None,
                  collision: CollisionModel | None = None) -> tuple[Stream, Commands]:
    """Feed a whole motion (``times`` (N,) s, ``angles`` (N, J) rad) through a
    :class:`Stream` as fast as possible; returns the stream (``stream.spline``: the curve)
    and every command it sent."""
    stream = Stream(robot, settings, collision, uniform_frame_period(times))
    parts = [stream.push(t, q) for t, q in zip(times, angles)]
    parts.append(stream.finish())
    return stream, Commands.concatenate(parts)
