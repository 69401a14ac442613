"""The filtering approach (Section 3): decompose, then filter the control points.

Modes:

- ``paper``: the paper's order (Section 3.2): angle, then collision, then velocity and torque
  together under the iterative soft limits (Section 2.6): each pass removes ``fraction`` of
  every remaining excess, knot by knot, alternately forward and backward. Angle and
  collision win over a fixed end. Collisions that survive (between the checked samples, or
  created by the velocity/torque passes) raise the critical distance of their periods and
  the filter runs again. Its torque rule (p1 of one joint, M, C, G held) leaves sustained
  overloads (gravity, Coriolis, coupling) and its collision step leaves contacts.
- ``sweep`` (beyond the paper): one pass over the control points in time order, each moved by
  the per-point joint limiter's QP (``splinemotion.limiter``; all joints of one point
  together: angle, velocity and acceleration as bounds, torque and capsule clearance at
  points of its segment and of the stopping continuation as linearized rows, re-checked
  nonlinearly), so the limits hold together without soft-limit passes. With ``preview``
  (default) the points swept are the torque-aware preview's (``splinemotion.preview``) and
  the torque rows leave out the stopping continuation, which holds a torque-limited robot
  far behind a fast dance (see ``_sweep``). The other modes have no acceleration limit (a
  robot with one is refused).
- ``pollard``: the comparison baseline of Pollard et al. (2002).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from splinemotion import bspline
from splinemotion.bspline import Spline
from splinemotion.collision import CollisionModel
from splinemotion.errors import UserError
from splinemotion.limiter import Limiter, LimiterSettings, limit_curve
from splinemotion.limits import AngleLimit, CollisionLimit, TorqueLimit, VelocityLimit
from splinemotion.preview import Preview, PreviewReport, PreviewSettings, Rebend
from splinemotion.robot import Robot
from splinemotion.validation import CONTROL_RATE, SAMPLE_RATE, Range, at_least, check_ranges

#: A preview that leaves a row further past its share than this (relative torque or velocity,
#: contacts in cm) is not followed: the reference itself is swept. Where the preview cannot
#: bring a posture's gravity within the torque (CMU 05_01 on Talos at half torque: the
#: performer's forward lean asks 1.6 x the torso's) it stays 0.4-0.9 past and its sweep ends
#: farther from the performer (54.6 against 34.3 cm) at 150 x the time; on every robot at
#: its real limits it leaves 0.11 at most (bench/README.md)
PREVIEW_TRUST = 0.25
#: QP solves per point of the sweep's limiter without the stopping continuation (later ones
#: with secant rows): where the first misses, a point it fails sends the sweep back
QUICK_SOLVES = 3


@dataclass
class FilterSettings:
    mode: str = "sweep"  # "sweep", "paper" (Section 3), "pollard" (the 2002 baseline)
    decomposition: str = "redundant"  # "redundant" (Fig. 2) or "conventional" (Fig. 3a)
    rate: float | None = 20.0  # control points per second; None: chosen by eq. (11)
    threshold: float = 0.02  # thErr of eq. (11) when the rate is chosen
    fixed_end: bool = False  # pin the first and last three control points (Fig. 4)
    velocity_check: str = "peak"  # "peak" (eq. 5, all t) or "mid" (eq. 4, the paper's)
    fraction: float = 0.5  # x of eq. (9)
    passes: int = 46
    tolerance: float = 1e-4  # stop the passes once every relative excess is below this
    collision: bool = True
    velocity: bool = True
    torque: bool = True
    samples_per_period: int = 4  # collision checks inside each period
    #: sweep: torque checks per period (4 let G1's waist reach 1.011 x the limit between
    #: them, CMU 05_03 at half torque; the stream's default is 5)
    torque_points: int = 6
    #: sweep: bend the reference ahead of time into a curve within the torque, velocity and
    #: capsule rows (``splinemotion.preview``) and sweep that, ready to stop only where it
    #: must (``limiter.limit_curve``'s careful steps); false: the reference itself, every
    #: point ready to stop within two periods
    preview: bool = True
    collision_rounds: int = 4  # critical-distance raises for periods that still collide
    dense_rate: float = 1000.0  # Hz of the collision re-check that drives the raises

    RANGES: ClassVar[dict[str, Range]] = {
        "rate": CONTROL_RATE, "threshold": Range(0.0, 10.0, unit="rad"),
        "fraction": Range(0.0, 1.0), "passes": at_least(0, 10_000),
        "tolerance": Range(0.0, 1.0), "samples_per_period": at_least(1, 100),
        "torque_points": at_least(1, 100), "collision_rounds": at_least(0, 100),
        "dense_rate": SAMPLE_RATE}
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {
        "mode": ("sweep", "paper", "pollard"), "decomposition": ("redundant", "conventional"),
        "velocity_check": ("peak", "mid")}

    def check(self) -> None:
        """Every value in its range or among its choices (errors name ``filter.<key>``)."""
        check_ranges(self, self.RANGES, "filter")
        for key, allowed in self.CHOICES.items():
            if getattr(self, key) not in allowed:
                raise UserError(f"filter.{key} must be one of {', '.join(allowed)}, got "
                                f"{getattr(self, key)!r}")

    def check_robot(self, robot: Robot) -> None:
        """The mode can enforce the robot's limits: only the sweep has an acceleration form."""
        if self.mode != "sweep" and np.isfinite(robot.acceleration_limit).any():
            joint = robot.joint_names[int(np.argmax(np.isfinite(robot.acceleration_limit)))]
            raise UserError(f"filter.mode {self.mode} has no acceleration limit (joint "
                            f"{joint!r} has one): use filter.mode sweep")


@dataclass
class FilterReport:
    rate: float
    control_points: int
    passes_run: int = 0
    collision_rounds: int = 0
    unresolved_collisions: int = 0
    timings: dict = field(default_factory=dict)
    holds: dict = field(default_factory=dict)
    relaxed: list = field(default_factory=list)  # sweep: points where a limit had to give
    preview: PreviewReport | None = None  # sweep with ``preview``
    repairs: int = 0  # sweep with ``preview``: how often it was bent again

    @property
    def followed(self) -> bool:
        """Whether the sweep ran on the preview (else on the reference itself)."""
        return self.preview is not None and self.preview.excess <= PREVIEW_TRUST


def decompose(times, angles, settings: FilterSettings) -> tuple[Spline, float]:
    """Theta(n) as the settings' decomposition (already checked), at its rate or eq. (11)'s."""
    method = bspline.DECOMPOSITIONS[settings.decomposition]
    rate = settings.rate
    if rate is None:
        rate = float(bspline.choose_rate(times, angles, settings.threshold,
                                         settings.decomposition))
    return method(times, angles, rate), rate


def filter_motion(times: np.ndarray, angles: np.ndarray, robot: Robot,
                  collision_model: CollisionModel | None,
                  settings: FilterSettings | None = None) -> tuple[Spline, FilterReport]:
    """Decompose Theta(n) and filter its control points (``settings.mode``, see above)."""
    settings = settings or FilterSettings()
    settings.check()
    started = time.perf_counter()
    if settings.mode == "pollard":
        angles = pollard_baseline(times, angles, robot)
    spline, rate = decompose(times, angles, settings)
    p = spline.control_points.copy()
    T = spline.knot_period
    report = FilterReport(rate, p.shape[0])
    report.timings["decompose_s"] = time.perf_counter() - started

    settings.check_robot(robot)
    angle = AngleLimit(robot.position_lower, robot.position_upper)
    p[:] = angle.clamp(p)  # angle wins over the fixed end
    if settings.mode == "sweep":
        p = _sweep(p, T, spline.start_time, robot,
                   collision_model if settings.collision else None, settings, report)
        report.timings["total_s"] = time.perf_counter() - started
        return Spline(p, T, spline.start_time), report

    free = np.ones(p.shape[0], dtype=bool)
    if settings.fixed_end:
        free[:3] = free[-3:] = False
    velocity = VelocityLimit(robot.velocity_limit, T, angle, settings.velocity_check)
    torque = TorqueLimit(robot, T, angle)
    collision, margin = None, np.zeros(p.shape[0] - 3)  # (m, per segment: raised below)
    if settings.collision and collision_model is not None:
        collision = CollisionLimit(robot, collision_model, T, angle,
                                   settings.samples_per_period, margin)
    report.holds = {"angle": angle.holds, "velocity": velocity.holds, "torque": torque.holds,
                    **({"collision": collision.holds} if collision else {})}
    if settings.mode == "pollard":
        report.timings["total_s"] = time.perf_counter() - started
        return Spline(p, T, spline.start_time), report
    for round_ in range(settings.collision_rounds + 1):
        if collision is not None:
            tick = time.perf_counter()
            _collision_pass(collision, p)
            report.timings["collision_s"] = report.timings.get("collision_s", 0.0) + (
                time.perf_counter() - tick)
        tick = time.perf_counter()
        report.passes_run += _soft_passes(p, free, settings,
                                          velocity if settings.velocity else None,
                                          torque if settings.torque else None)
        if settings.velocity:  # what the soft passes left of the velocity excess, in full
            _soft_passes(p, free, replace(settings, fraction=1.0, passes=4), velocity, None)
        report.timings["velocity_torque_s"] = report.timings.get("velocity_torque_s", 0.0) + (
            time.perf_counter() - tick)
        if collision is None:
            break
        tick = time.perf_counter()
        colliding = _dense_collisions(collision, p, settings.dense_rate * T)
        report.timings["collision_s"] += time.perf_counter() - tick
        report.unresolved_collisions = int(colliding.sum())
        if not colliding.any() or round_ == settings.collision_rounds:
            break
        report.collision_rounds += 1
        margin[colliding] += 0.01  # raise the critical distance of those periods
    report.timings["total_s"] = time.perf_counter() - started
    return Spline(p, T, spline.start_time), report


def _sweep(p: np.ndarray, knot_period: float, start_time: float, robot: Robot,
           collision: CollisionModel | None, settings: FilterSettings,
           report: FilterReport) -> np.ndarray:
    """The ``sweep`` mode on the decomposed control points p (K, J): with ``preview``, the
    preview swept without the torque stopping continuation, bent again where a point fails
    (see ``limiter.limit_curve``); else, or when the preview is not to be trusted
    (``PREVIEW_TRUST``), p itself, every point ready to stop."""
    limits = LimiterSettings(torque=settings.torque, torque_points=settings.torque_points)
    careful = Limiter(robot, knot_period, limits, collision)
    report.holds = careful.guarantees()
    curve, bend = None, PreviewSettings(torque=settings.torque)
    held = np.zeros(len(p), bool)
    if settings.fixed_end:
        held[:3] = held[-3:] = True
    evaluator = careful.collision.evaluator if careful.collision is not None else None
    if settings.preview:
        tick = time.perf_counter()
        curve, report.preview = Preview(robot, knot_period, len(p), bend, evaluator,
                                        held).bend(p)
        report.timings["preview_s"] = time.perf_counter() - tick
        if not report.followed:  # not a curve the robot could nearly follow
            curve = None
    tick = time.perf_counter()
    if curve is None:
        limited = limit_curve(careful, p, settings.fixed_end, start_time)
        report.relaxed = careful.relaxed
    else:
        quick = Limiter(robot, knot_period, replace(limits, torque_look_ahead=False,
                                                    relinearizations=QUICK_SOLVES), collision)
        repair = Rebend(robot, knot_period, bend, p, curve, evaluator, held)
        limited = limit_curve(quick, curve, settings.fixed_end, start_time, careful, repair)
        report.relaxed = quick.relaxed + careful.relaxed
        report.repairs = len(repair.repairs)
    report.timings["sweep_s"] = time.perf_counter() - tick
    return limited


def pollard_baseline(times: np.ndarray, angles: np.ndarray, robot: Robot) -> np.ndarray:
    """The comparison baseline of Pollard et al. (2002), on the raw samples: each joint's
    trajectory is scaled about the middle of its range to fit the angle limits, then its
    velocity is clipped sample by sample (forward, then backward for symmetry)."""
    angles = np.array(angles, float)
    low, high = angles.min(axis=0), angles.max(axis=0)
    centre = np.clip(0.5 * (low + high), robot.position_lower, robot.position_upper)
    room = np.minimum(robot.position_upper - centre, centre - robot.position_lower)
    half = np.maximum(0.5 * (high - low), 1e-12)
    scaled = centre + np.minimum(1.0, room / half) * (angles - 0.5 * (low + high))
    step = robot.velocity_limit * np.diff(times)[:, None]
    for order in (slice(None), slice(None, None, -1)):
        x, limit = scaled[order], step[order] if order.step is None else step[::-1]
        for n in range(1, len(x)):
            x[n] = x[n - 1] + np.clip(x[n] - x[n - 1], -limit[n - 1], limit[n - 1])
    return scaled


def _collision_pass(collision: CollisionLimit, p: np.ndarray) -> None:
    """Clear every colliding checked sample (angle and collision win over a fixed end)."""
    at = collision.sample_times(p.shape[0] - 3)
    for t in at[collision.excess(p) > 0]:
        collision.filter_sample(p, t)


def _dense_collisions(collision: CollisionLimit, p: np.ndarray, per_period: float):
    """Segments with a capsule-model collision at the dense re-check rate."""
    segments = p.shape[0] - 3
    at = np.linspace(0.0, segments, int(np.ceil(segments * per_period)) + 1)
    q = bspline.evaluate(p, 1.0, at)
    bad = collision.evaluator.clearances(q).min(axis=1) < 0  # the model itself, no margin
    out = np.zeros(segments, dtype=bool)
    out[np.minimum(np.floor(at[bad]).astype(int), segments - 1)] = True
    return out


def _soft_passes(p, free, settings: FilterSettings, velocity, torque) -> int:
    """Eqs. (9)-(10): passes removing ``fraction`` of the excess, alternately forward and
    backward, for velocity and torque together. Returns the number of passes run."""
    if velocity is None and torque is None:
        return 0
    knots = p.shape[0] - 2
    for n in range(settings.passes):
        if torque is not None:
            if n % 4 == 0:
                torque.filter_posture(p, free)
            torque.hold(p)
        relative = []
        if velocity is not None:
            relative.append((velocity.excess(p) / velocity.limit).max())
        if torque is not None:
            relative.append((torque.excess(p) / torque.robot.torque_limit).max())
        if max(relative) <= settings.tolerance:
            return n
        forward = n % 2 == 0
        if forward:
            order, q, mask = range(knots), p, free
        else:  # the same rule on the time-reversed curve
            order, q, mask = range(knots), p[::-1], free[::-1]
            if torque is not None:
                torque._held = {key: value[::-1] for key, value in torque._held.items()}
        for k in order:
            if velocity is not None:
                velocity.filter_knot(q, k, settings.fraction, mask)
            if torque is not None:
                torque.filter_knot(q, k, settings.fraction, mask)
    return settings.passes
