"""The per-control-point limiter (Section 5.2) that the stream and the sweep filter run.

Control points arrive in time order; each incoming one becomes the newest point of the curve,
which the limiter alone may alter (the earlier ones are final). Kinds (``LIMITERS``):

- ``paper``: angle, collision, velocity (and acceleration, when the robot has one) as in the
  paper, each altering the newest point in turn (the last one applied wins);
- ``eq19``: ``paper`` followed by the real-time torque limit of eq. (19), which changes the
  newest point without clamping it (the paper's Fig. 14: the angle limit breaks);
- ``joint``: beyond the paper (its open problems 1 and 2): one small QP over all joints of the
  newest point, the distance to the incoming point as objective, angle, velocity and
  acceleration as bounds, torque at ``torque_points`` parameters of the completed segment and
  every nearby collision pair (and the stopping continuation) as linearized rows. The rows are
  linearized where the curve would go on at its present velocity, then corrected along each
  QP step (a secant update: no new derivatives) and re-solved; a point is accepted only when
  the nonlinear check passes, else it backs off towards the hold point (the previous point, or
  with an acceleration limit the first point of its braking, which its own continuation made
  safe). When the rows leave no room, the bounds stay hard and the torque (then collision)
  rows give the least (DAQP's weighted soft constraints): ``relaxed`` says where;
- ``horizon``: each newest point from a plan over the next periods that comes to rest
  (``splinemotion.horizon``), checked whole before the point is kept, else the previous
  plan's next point: no stop within two periods, and the stream may hold samples back to
  plan with them (``latency``). The first point is the ``joint`` limiter's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin

from splinemotion.collision import CollisionModel
from splinemotion.errors import UserError
from splinemotion.horizon import Horizon
from splinemotion.limits import (
    AngleLimit,
    CollisionLimit,
    Limit,
    Rows,
    TorqueLimit,
    VelocityLimit,
)
from splinemotion.limits.acceleration import acceleration_limit
from splinemotion.qp import nearest_point
from splinemotion.robot import Robot
from splinemotion.validation import Range, at_least, check_ranges

LIMITERS = ("paper", "eq19", "joint", "horizon")
VELOCITY_CHECKS = ("hull", "knots")

#: Slack weights of the joint limiter (per squared relative torque excess, per squared metre
#: of clearance) against the squared distance (rad^2) to the incoming point: lexicographic in
#: practice, collision above torque.
TORQUE_SLACK_WEIGHT = 1e6
COLLISION_SLACK_WEIGHT = 1e8
#: Nonlinear re-checks of the joint limiter's back-off towards the hold point, and the
#: fraction of the chord estimate each one tries (the excess, a maximum of nearly linear
#: functions of the step, is nearly convex: its chord lies above it)
BACK_OFF_CHECKS = 3
BACK_OFF_FRACTION = 0.9
#: Linearized solves that project the first posture onto the torque and collision rows
START_SOLVES = 20
START_STEP = 0.1  # rad: the largest change per solve


@dataclass
class LimiterSettings:
    limiter: str = "joint"  # paper | eq19 | joint
    velocity_check: str = "hull"  # hull (for all t) | knots (eq. 3, at knots only)
    torque: bool = True  # the joint limiter's torque rows
    #: parameters per segment where the joint limiter bounds torque (3 let it reach 1.011 x
    #: the limit between them on CMU 05_05 Talos, past the verifier's 1.01)
    torque_points: int = 5
    collision_samples: int = 2  # parameters per segment of the linearized collision rows
    look_ahead: bool = True  # joint limiter: keep the stopping continuation feasible too
    #: the torque rows too keep the stopping continuation (false, offline: the curve may go
    #: faster than it could stop within two periods; the sweep's quick steps, see
    #: ``limit_curve``)
    torque_look_ahead: bool = True
    relinearizations: int = 1  # joint limiter: QP solves per point (later ones: secant rows)
    #: horizon limiter: how long (s) each plan takes to come to rest after the samples it
    #: knows (at least 3 periods)
    horizon_stop: float = 0.4

    RANGES: ClassVar[dict[str, Range]] = {
        "torque_points": at_least(1, 100), "collision_samples": at_least(1, 100),
        "relinearizations": at_least(1, 100), "horizon_stop": at_least(0.0, 5.0, "s")}
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"limiter": LIMITERS,
                                                     "velocity_check": VELOCITY_CHECKS}

    def check(self, prefix: str = "stream") -> None:
        check_ranges(self, self.RANGES, prefix)
        for key, allowed in self.CHOICES.items():
            if getattr(self, key) not in allowed:
                raise UserError(f"{prefix}.{key} must be one of {', '.join(allowed)}, got "
                                f"{getattr(self, key)!r}")


class Limiter:
    """The limits of one robot at one knot period, applied one newest point at a time.

    >>> limiter = Limiter(robot, knot_period, LimiterSettings(), collision_model)
    >>> points = limiter.seeds(first, second, count=1)
    >>> points.append(limiter.next_point(points, incoming, time_s))

    ``future``: how many samples after the incoming one the ``horizon`` limiter plans with
    (``next_point``'s ``future``).
    """

    def __init__(self, robot: Robot, knot_period: float, settings: LimiterSettings,
                 collision: CollisionModel | None = None, future: int = 0):
        settings.check()
        self.robot, self.settings, self.knot_period = robot, settings, knot_period
        s, T = settings, knot_period
        self.angle = AngleLimit(robot.position_lower, robot.position_upper)
        self.velocity = VelocityLimit(robot.velocity_limit, T, self.angle,
                                      "hull" if s.velocity_check == "hull" else "mid")
        self.acceleration = acceleration_limit(robot.acceleration_limit, T, self.angle)
        if self.acceleration is not None and s.velocity_check != "hull":
            raise UserError("velocity_check knots cannot keep a braking continuation within "
                            "the velocity limit: with acceleration limits use hull")
        self.torque = TorqueLimit(robot, T, self.angle, online_points=s.torque_points,
                                  look_ahead=s.look_ahead and s.torque_look_ahead)
        self.collision = (CollisionLimit(robot, collision, T, self.angle,
                                         online_samples=s.collision_samples,
                                         look_ahead=s.look_ahead)
                          if collision is not None and collision.pairs else None)
        self.horizon = Horizon(
            robot, T, future, max(int(np.ceil(s.horizon_stop / T - 1e-9)), 3),
            self.torque if s.torque else None, self.collision, self.acceleration) \
            if s.limiter == "horizon" else None
        #: horizon limiter: the times of the points whose new plan failed its check (the
        #: previous plan's next point was taken)
        self.fallbacks: list[float] = []
        self.relaxed: list[dict] = []  # joint limiter: rows it had to relax, and where
        self._active: dict[str, np.ndarray] | None = None  # the joint limiter's last QP
        self._hold_excess: np.ndarray | None = None  # repeating this point: at most these

    def next_point(self, points: list[np.ndarray], target: np.ndarray, time_s: float,
                   future: np.ndarray | None = None) -> np.ndarray:
        """The limited newest point after the final ``points`` (at least 2) for the incoming
        ``target`` (J,); ``time_s`` tags what ``relaxed`` records. ``future`` (F, J): the
        samples after ``target`` that the ``horizon`` limiter plans with (none: it plans
        towards ``target`` alone)."""
        inside = len(points) >= 3  # else: the first knot only (window[0] unused)
        previous = points[-3:] if inside else [points[0], *points]
        window = np.vstack([*previous, target])
        if self.horizon is not None and inside:
            ahead = np.zeros((0, len(target))) if future is None else np.asarray(future, float)
            if not self.horizon.next_point(window, ahead.reshape(-1, len(target))):
                self.fallbacks.append(time_s)
        elif self.settings.limiter in ("joint", "horizon"):
            self._joint_limiter(window, inside, target, time_s)
            if self.horizon is not None:  # the continuation that point was checked with
                self.horizon.plan = np.vstack([window[3], window[3]]) \
                    if self.acceleration is None else \
                    self.acceleration.braking(window[2], window[3])
        else:
            for limit in self._paper_limits():
                limit.online(window, inside)
        return window[3].copy()

    def seeds(self, first: np.ndarray, second: np.ndarray, count: int) -> list[np.ndarray]:
        """The ``count`` redundant point(s) before ``first``, continuing the line from
        ``second`` back (Fig. 9 / Fig. 10), within the angle limits and the velocity hull,
        then ``first``. The line is shortened (halved) until the robot could brake from it
        within the acceleration limit and, for the joint limiter, stop within the torque and
        collision rows: the first control points are never limited again."""
        bound = self.robot.velocity_limit * self.knot_period
        slope = np.clip(first - second, -bound, bound)
        joint = self.settings.limiter in ("joint", "horizon") and bool(self._soft_limits())
        start = self._feasible_start(self.angle.clamp(first)) if joint \
            else self.angle.clamp(first)
        for scale in (1.0, 0.5, 0.25, 0.125, 0.0):
            seeds = [start]
            for _ in range(count):
                seeds.insert(0, self.angle.clamp(seeds[0] + scale * slope))
            if self.acceleration is not None and scale > 0.0 \
                    and not self.acceleration.can_start(np.array(seeds)):
                continue
            if not joint:
                break
            # the first step's hold point: what the next point may always be
            window = np.vstack([seeds[0]] * (3 - len(seeds)) + seeds
                               + [self._hold(seeds[-2], seeds[-1])])
            if self._excesses(self._soft_limits(), window, len(seeds) == 3).max() <= 0.0:
                break
        return seeds

    def forget(self) -> None:
        """Drop what the last steps left (the QP's active set, the hold point's excesses):
        the next point belongs to another curve, or to this one from another limiter."""
        self._active, self._hold_excess = None, None
        if self.horizon is not None:
            self.horizon.plan = None

    def guarantees(self) -> dict:
        """Per limit, where it holds on the curve this limiter makes."""
        holds = {"angle": self.angle.holds,
                 "velocity": self.velocity.holds if self.settings.velocity_check == "hull"
                 else "at knots only (eq. 3)"}
        if self.acceleration is not None:
            holds["acceleration"] = self.acceleration.holds
        if self.settings.limiter == "eq19":
            holds["angle"] = "not guaranteed: eq. (19) moves the newest point past it"
            holds["torque"] = "at knots only (eq. 19)"
        if self.settings.limiter == "joint" and self.settings.torque:
            holds["torque"] = (f"at {self.settings.torque_points} points per period "
                               "(linearized, re-checked), unless the status reports it relaxed")
        if self.settings.limiter == "horizon" and self.settings.torque:
            holds["torque"] = (f"at {self.settings.torque_points} points per period (each "
                               "point's segment and the plan it can stop along, checked "
                               "before the point is kept)")
        if self.collision:
            holds["collision"] = (
                "at points 1/128 of a period apart (a prismatic joint: no lever bound), "
                "unless relaxed" if self.collision.evaluator.any_prismatic else
                "for all t (capsule model: each segment's re-check bounds the clearance "
                "between its samples by the joints' lever and speed), unless relaxed")
        return holds

    # --- the first posture -----------------------------------------------------------------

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

    # --- one newest point -------------------------------------------------------------------

    def _paper_limits(self) -> list[Limit]:
        limits: list[Limit] = [self.angle, *([self.collision] if self.collision else []),
                               self.velocity]
        limits += [self.acceleration] if self.acceleration is not None else []
        return limits + ([self.torque] if self.settings.limiter == "eq19" else [])

    def _soft_limits(self) -> list[tuple[TorqueLimit | CollisionLimit, float]]:
        limits = [(self.torque, TORQUE_SLACK_WEIGHT)] if self.settings.torque else []
        return limits + ([(self.collision, COLLISION_SLACK_WEIGHT)] if self.collision else [])

    def _bounds(self, window: np.ndarray, inside: bool) -> Rows:
        """The hard bounds on the newest point: angle, velocity and acceleration."""
        box = self.velocity.linearized(window, inside)
        if self.acceleration is None:
            return box
        braking = self.acceleration.linearized(window, inside)
        lower = np.maximum(box.lower, braking.lower)
        return Rows(None, lower, np.maximum(np.minimum(box.upper, braking.upper), lower), [])

    def _joint_limiter(self, window: np.ndarray, inside: bool, target: np.ndarray,
                       time_s: float) -> None:
        """The QP of the module docstring, linearized first where the curve would go on at
        its present velocity (2 p2 - p1, in the box), then updated along each step (secant)
        and re-solved; if the nonlinear re-check still fails, the point backs off towards the
        hold point (repeating the previous point, or braking: feasible by the look-ahead)."""
        box = self._bounds(window, inside)
        soft = self._soft_limits()
        if not soft:
            window[3] = np.clip(target, box.lower, box.upper)
            return
        hold = np.clip(self._hold(window[1], window[2]), box.lower, box.upper)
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
            # repeating the previous point passes when its continuation was checked; a
            # braking hold point is checked here
            held = self._hold_excess
            if held is None or not np.array_equal(hold, window[2]):
                held = self._excesses(soft, window, inside)
            # towards the hold point when it keeps what the solution breaks
            keeps = held[excesses > 0.0].max() <= 0.0
            point, after = self._back_off(soft, window, inside, hold, held, solution,
                                          excesses) if keeps else (hold, held)
            if after.max() <= 0.0:
                window[3], excesses = point, after
            else:  # no point on that line keeps every limit: say so
                window[3] = solution
                relaxed = {"limit": "/".join(limit.name for (limit, _), over
                                             in zip(soft, excesses) if over > 0.0),
                           "where": "previous point infeasible",
                           "relaxed_by": float(excesses.max())}
        excess = float(excesses.max())
        if relaxed is not None and excess > 0.0:
            self.relaxed.append({"time": time_s, **relaxed, "excess": excess})
        # (the torque limit looks ahead only when the limiter does)
        self._hold_excess = excesses if inside and self.torque.look_ahead and excess <= 0.0 \
            else None

    def _back_off(self, soft, window, inside, hold, held, solution, excesses):
        """The point on the line from ``hold`` (excesses ``held``, one per limit, <= 0 for
        those ``solution`` breaks) to ``solution`` where the chord of the first limit it
        breaks crosses zero (each limit's excess, a maximum of nearly linear functions of the
        step, is nearly convex: its chord lies above it), scaled by ``BACK_OFF_FRACTION``;
        re-checked, and on failure again on the chords to the failed point. Returns the point
        and its excesses (the hold itself when every check fails, or when a broken limit is
        one the hold breaks too)."""
        step, reach = solution - hold, 1.0
        for _ in range(BACK_OFF_CHECKS):
            broken = excesses > 0.0
            if (held[broken] > 0.0).any():  # a limit the hold breaks too: no chord to follow
                break
            reach *= BACK_OFF_FRACTION * (held[broken] / (held[broken]
                                                           - excesses[broken])).min()
            window[3] = hold + reach * step
            excesses = self._excesses(soft, window, inside)
            if excesses.max() <= 0.0:
                return window[3], excesses
        return hold, held

    def _hold(self, previous: np.ndarray, point: np.ndarray) -> np.ndarray:
        """The point after ``point`` that its checked continuation makes feasible: ``point``
        again, or with an acceleration limit the first point of its braking."""
        return point if self.acceleration is None else self.acceleration.brake(previous,
                                                                               point)

    def _excesses(self, soft, window, inside) -> np.ndarray:
        """Each soft limit's online excess (<= 0: it holds), over the stopping continuation
        too (with ``look_ahead``): the newest point repeated, or with an acceleration limit
        its braking (``AccelerationLimit.braking``)."""
        continuation = None
        if self.acceleration is not None and self.settings.look_ahead:
            continuation = self.acceleration.braking(window[2], window[3])
        return np.array([limit.online_excess(window, inside,
                                             continuation if limit.look_ahead else None)
                         for limit, _ in soft])


#: ``limit_curve(repair=...)``: the new incoming points (K, J) from control point ``first``
#: on, given the limited points before it (first, J); None: no repair left
Repair = Callable[[int, np.ndarray], np.ndarray | None]


def limit_curve(limiter: Limiter, control_points: np.ndarray, fixed_end: bool = False,
                start_time: float = 0.0, careful: Limiter | None = None,
                repair: Repair | None = None, back_up: int = 10) -> np.ndarray:
    """Offline use (the filter's ``sweep`` mode): the limiter on a decomposed curve's (K, J)
    control points (rad) in time order, each the incoming point of one step. The redundant
    start and end points are rebuilt as the stream builds them, or, with ``fixed_end``, the
    first and last three points are kept as they are. Returns the limited (K, J) control
    points (point n is control point n); ``relaxed`` records each point's knot time
    (``start_time`` + (index - 1) x period, s).

    With a ``careful`` limiter (the same limits with ``look_ahead``, ``limiter`` without:
    offline, a curve that the robot can follow need not be ready to stop at every point, and
    stopping within two periods is what holds a torque-limited robot back), a point that
    ``limiter`` must relax is not kept. The sweep backs up ``back_up`` points and goes on
    from there with the incoming points ``repair`` gives (a curve bent again, with more
    room), or when it gives none, with ``careful`` up to ``back_up`` points past the
    failure. Where ``careful`` must relax a point, it backs up ``back_up`` points before the
    start of that careful stretch, until the careful steps run from the first point (what
    they relax then is kept, in ``careful.relaxed``). Every segment is checked as it is
    completed, by either limiter."""
    points_in = np.array(control_points, float)
    if len(points_in) < 7:
        raise UserError(f"limiting a curve needs at least 7 control points, got "
                        f"{len(points_in)}")
    period = limiter.knot_period
    seeded = 3 if fixed_end else 2  # points[n] is control point n; step i sets seeded + i
    steps = len(points_in) - (6 if fixed_end else 2)  # (open: the closing point's too)
    cautious = np.zeros(steps, bool)  # the steps ``careful`` takes

    def seeds(chosen: Limiter) -> list[np.ndarray]:
        chosen.forget()
        if fixed_end:
            return [p.copy() for p in points_in[:3]]
        return chosen.seeds(points_in[1], points_in[2], 1)

    chosen = limiter
    points = seeds(chosen)
    step = 0
    while step < steps:
        use = careful if careful is not None and cautious[step] else limiter
        if use is not chosen:  # its caches belong to another curve
            use.forget()
            chosen = use
        n = seeded + step
        closing = not fixed_end and step == steps - 1  # the redundant end point, limited
        target = 2.0 * points[-1] - points[-2] if closing else points_in[n]
        relaxed = len(use.relaxed)
        point = use.next_point(points, target,
                               start_time + min(n - 1, len(points_in) - 3) * period)
        plain = np.flatnonzero(~cautious[:step + 1])
        earlier = step if use is limiter else (plain[-1] + 1 if len(plain) else 0)
        if careful is None or len(use.relaxed) == relaxed or (use is careful and earlier == 0):
            points.append(point)
            step += 1
            continue
        back = max(earlier - back_up, 0)  # again from an earlier point: what is redone
        redone = start_time + (seeded + back - 1.5) * period  # (this one too) is not relaxed
        for each in (limiter, careful):
            each.relaxed[:] = [r for r in each.relaxed if r["time"] < redone]
        bent = repair(seeded + back, np.array(points[:seeded + back])) \
            if repair is not None and use is limiter else None
        if bent is not None:
            points_in[seeded + back:] = bent[seeded + back:]
        else:
            cautious[back:step + back_up + 1] = True
        if back == 0 and not fixed_end:
            chosen = careful if cautious[0] else limiter
            points = seeds(chosen)
        else:
            del points[seeded + back:]
        step = back
    if fixed_end:
        return np.vstack([points, points_in[-3:]])
    return np.array(points)
