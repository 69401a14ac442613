"""Torque-aware preview (beyond the paper): the reference bent, ahead of time, into a curve the
robot can nearly follow, for the per-point limiter to track.

The per-point limiter (``limiter``) chooses each control point from the past alone: where the
reference asks for more torque than the robot has (CMU 05_03 on Talos at its real limits:
16 x the torso's, 10 x the shoulders'), it accelerates towards the reference as far as the
torque rows allow, overshoots, and chases it, 0.3-0.6 rad RMS behind on every arm joint (the
hands 50-65 cm from the performer's) while the best curve within the limits stays within 20
cm. The preview plans ahead instead: over the whole curve (the sweep filter), the control
points x (K, J) that minimize

    sum_k |x_k - r_k|^2 + weight * sum over the rows of max(0, |row| - share)^2

within the angle limits, where r are the reference's control points and the rows are the
torque |tau| / limit (Pinocchio's RNEA with armature, eq. 6) at ``torque_points`` per period
and the velocity (and acceleration) derivative control points over their limits; a projected
Gauss-Newton method on the banded normal equations (``banded``: each row touches 4
consecutive control points). The limiter then takes the preview as its incoming points and
keeps every guarantee it states: the preview itself guarantees nothing (its rows are
penalties, checked at its points only).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import ClassVar, Protocol

import numpy as np

from splinemotion import bspline
from splinemotion.banded import WIDTH, BandMatrix, Windows
from splinemotion.collision import Evaluator
from splinemotion.errors import UserError
from splinemotion.limits.rows import linear_rows
from splinemotion.robot import Robot
from splinemotion.trajectory_windows import (
    CLEARANCE_UNIT,
    CurvePoints,
    HoldRows,
    LinearRows,
    TorqueRows,
)
from splinemotion.validation import Range, at_least, check_ranges

#: Levenberg-Marquardt: the damping's change on success (divided) and failure (squared,
#: multiplied), and the failures one step may have
DAMPING_FACTOR = 3.0
RETRIES = 12
#: the penalty weight's schedule: from FIRST_WEIGHT up by WEIGHT_GROWTH to the settings'
#: (each stage warm-starts the next: started at the full weight, the first steps reduce the
#: torque at any cost and end in a poor local optimum, CMU 05_03 Talos: 0.34 against 0.21
#: rad from the reference, hands 38 against 22 cm)
FIRST_WEIGHT = 1.0
WEIGHT_GROWTH = 10.0
#: a stage ends when a step lowers the objective by less than this share
STALL = 1e-4
#: the Hessian diagonal that keeps a control point's joint in place for a step
FROZEN = 1e12


@dataclass
class PreviewSettings:
    """How the preview bends the reference (see the module)."""

    #: rows aim at this share of each limit: below the limiter's torque rows (0.9 x), so that
    #: what the preview leaves between its points stays within what the limiter allows
    torque_share: float = 0.8
    velocity_share: float = 0.95
    torque: bool = True  # the torque rows (false: velocity and contacts only)
    margin: float = 0.01  # m: capsule clearance the contact rows ask for
    activation: float = 0.05  # m: (point, pair) nearer than this get a contact row
    #: the last penalty weight, per squared relative excess (torque, velocity) or squared
    #: centimetre (contacts), against the squared distance (rad^2) of one control point to
    #: the reference's
    weight: float = 1e5
    torque_points: int = 3  # per period
    contact_points: int = 1  # per period
    iterations: int = 5  # Gauss-Newton steps per weight at most
    damping: float = 1.0  # Levenberg-Marquardt's least and first, per squared rad

    RANGES: ClassVar[dict[str, Range]] = {
        "torque_share": Range(0.0, 1.0), "velocity_share": Range(0.0, 1.0),
        "margin": at_least(0.0, 0.1, "m"), "activation": Range(0.0, 1.0, unit="m"),
        "weight": Range(FIRST_WEIGHT, 1e12), "torque_points": at_least(1, 100),
        "contact_points": at_least(1, 100),
        "iterations": at_least(0, 10_000), "damping": at_least(1e-12, 1e6)}

    def check(self, prefix: str = "preview") -> None:
        check_ranges(self, self.RANGES, prefix)
        if self.activation <= self.margin:
            raise UserError(f"{prefix}.activation ({self.activation:g} m) must exceed "
                            f"{prefix}.margin ({self.margin:g} m)")


@dataclass
class PreviewReport:
    iterations: int  # Gauss-Newton steps taken, over every weight
    excess: float  # the largest relative excess (contacts: cm) past a row's bound (<= 0: none)
    distance: float  # RMS distance (rad) of the free control points from the reference's
    seconds: float


class _Contacts:
    """Capsule clearance >= margin (cm) of every (point, pair) nearer than ``activation`` at
    the curve's points; which rows exist changes with x (each row's penalty is zero where it
    appears or goes). Every pair is measured at every point once; later, only the (point,
    pair) entries whose clearance could have come within ``activation`` since (the measured
    clearance less the joints' lever times their change, ``Evaluator.pair_lever``), until
    those are ``REFRESH`` of all."""

    REFRESH = 0.1

    def __init__(self, evaluator: Evaluator, points: CurvePoints, activation: float):
        self.evaluator, self.points, self.activation = evaluator, points, activation
        self._measured: tuple[np.ndarray, np.ndarray] | None = None  # q (n, J), clear (n, P)

    def _near(self, q: np.ndarray, bodies) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(posture, pair, clearance m) of the entries nearer than ``activation`` at q."""
        evaluator = self.evaluator
        if self._measured is not None:
            at, clear = self._measured
            reach = np.abs(q - at) @ evaluator.pair_lever.T  # (n, P), m
            posture, pair = np.nonzero(clear - reach < self.activation)
            if len(posture) <= self.REFRESH * clear.size:
                near = evaluator.entry_clearances(bodies, posture, pair)
                keep = near < self.activation
                return posture[keep], pair[keep], near[keep]
        clear = evaluator.pair_clearances(bodies)
        self._measured = (q, clear)
        posture, pair = np.nonzero(clear < self.activation)
        return posture, pair, clear[posture, pair]

    def windows(self, x: np.ndarray, derivatives: bool) -> Windows:
        q = self.points.state(x, 0)
        bodies = self.evaluator.bodies(q, jacobians=derivatives)
        posture, pair, clear = self._near(q, bodies)
        value = clear[:, None] / CLEARANCE_UNIT
        if not derivatives:
            return Windows(self.points.first[posture], value)
        _, gradient = self.evaluator.pair_gradients(bodies, posture, pair)
        return Windows(self.points.first[posture], value,
                       posture=(self.points.weights[0][posture],
                                gradient[:, None, :] / CLEARANCE_UNIT))


class Preview:
    """The preview's rows for K control points of one robot at one knot period (and its
    capsule model, if any); ``held`` control points keep their values; ``extra``: the
    caller's own row groups with their (lower, upper) bounds.

    >>> preview = Preview(robot, knot_period, count, PreviewSettings(), evaluator)
    >>> points, report = preview.bend(reference_points)
    """

    def __init__(self, robot: Robot, knot_period: float, count: int,
                 settings: PreviewSettings, evaluator: Evaluator | None = None,
                 held: np.ndarray | None = None,
                 extra: Sequence[tuple[_Rows, float, float]] = ()):
        settings.check()
        if count < WIDTH:
            raise ValueError(f"a preview needs at least {WIDTH} control points, got {count}")
        self.robot, self.settings, self.shape = robot, settings, (count, robot.n_joints)
        self.held = np.zeros(count, bool) if held is None else np.asarray(held, bool)
        self.lower, self.upper = robot.position_lower, robot.position_upper
        share, data = settings.torque_share, robot.model.createData()
        self.groups: list[tuple[_Rows, float, float]] = [
            (TorqueRows(*self._points(settings.torque_points, knot_period), robot, data, 1.0),
             -share, share)
        ] if settings.torque else []
        if settings.torque and not self.held[:3].all():
            # the first posture, where the robot stands before the motion: its gravity
            self.groups.append((HoldRows(0.0, knot_period, count, robot, data, 1.0), -share,
                                share))
        share = settings.velocity_share
        for _, stencil, limit in linear_rows("guaranteed", robot.velocity_limit,
                                             robot.acceleration_limit, knot_period):
            self.groups.append((LinearRows(stencil, limit, self.held), -share, share))
        if not self.held[:3].all():  # the redundant start point on the line (Fig. 9)
            self.groups.append((_start_line(knot_period, robot.velocity_limit), 0.0, 0.0))
        if evaluator is not None and len(evaluator.critical):
            _, points = self._points(settings.contact_points, knot_period)
            self.groups.append((_Contacts(evaluator, points, settings.activation),
                                settings.margin / CLEARANCE_UNIT, np.inf))
        self.groups += extra  # the caller's own rows, with their bounds

    def _points(self, per_period: int, knot_period: float
                ) -> tuple[np.ndarray, CurvePoints]:
        """Times (s from the first knot) ``per_period`` evenly in every period and at the
        end, where a free control point moves the curve, and their ``CurvePoints``."""
        count = self.shape[0]
        at = (np.arange(count - 3)[:, None] + np.arange(per_period) / per_period).ravel()
        at = np.r_[at, count - 3] * knot_period
        first, _ = bspline.locate(at, 0.0, knot_period, count - 3)
        at = at[~self.held[first[:, None] + np.arange(WIDTH)].all(axis=1)]
        return at, CurvePoints.at(at, 0.0, knot_period, count)

    def bend(self, reference: np.ndarray, start: np.ndarray | None = None
             ) -> tuple[np.ndarray, PreviewReport]:
        """The preview of ``reference`` (K, J) control points (rad), from ``start`` (K, J;
        default: the reference within the angle limits); held control points keep
        ``start``'s values (default: the reference's). Returns the (K, J) control points and
        a report."""
        tick = time.perf_counter()
        s = self.settings
        given = reference if start is None else start
        x = np.clip(given, self.lower, self.upper)
        x[self.held] = given[self.held]
        steps, weight = 0, FIRST_WEIGHT
        while True:
            x, taken, excess = self._stage(x, reference, weight)
            steps += taken
            if weight >= s.weight or excess <= 0.0:
                break
            weight = min(weight * WEIGHT_GROWTH, s.weight)
        free = ~self.held
        distance = float(np.sqrt(((x - reference)[free] ** 2).mean())) if free.any() else 0.0
        return x, PreviewReport(steps, excess, distance, time.perf_counter() - tick)

    def _stage(self, x: np.ndarray, reference: np.ndarray, weight: float
               ) -> tuple[np.ndarray, int, float]:
        """Levenberg-Marquardt steps at one penalty ``weight``: (x, steps, excess)."""
        s = self.settings
        damping = s.damping
        value, gradient, hessian, excess = self.objective(x, reference, weight, True)
        for step_count in range(s.iterations):
            if excess <= 0.0:
                return x, step_count, excess
            # held control points, and joints at an angle limit that the gradient pushes
            # past it, stay (a projected Newton step: clipping alone stalls there)
            stay = self.held[:, None] | ((x <= self.lower) & (gradient > 0.0)) \
                | ((x >= self.upper) & (gradient < 0.0))
            pushed = np.where(stay, 0.0, gradient)
            for _ in range(RETRIES):  # more damping until the objective decreases
                damped = hessian.copy()
                damped.add_diagonal(np.where(stay, FROZEN, damping))
                step = -damped.factor().solve(pushed)
                trial = np.where(stay, x, np.clip(x + step, self.lower, self.upper))
                trial_value = self.objective(trial, reference, weight, False)[0]
                if trial_value < value:
                    damping = max(damping / DAMPING_FACTOR, s.damping)
                    break
                damping *= DAMPING_FACTOR**2
            else:  # no decrease: as good as this method gets
                return x, step_count, excess
            stalled = value - trial_value < STALL * value
            x = trial
            value, gradient, hessian, excess = self.objective(x, reference, weight, True)
            if stalled:
                return x, step_count + 1, excess
        return x, s.iterations, excess

    def objective(self, x: np.ndarray, reference: np.ndarray, weight: float,
                  derivatives: bool):
        """The penalized objective at x (K, J) for the penalty ``weight``; with
        ``derivatives`` its gradient (K, J) and Gauss-Newton Hessian (``BandMatrix``, held
        control points' columns left out; else None); and the largest excess past a row's
        bound (relative, contacts in cm)."""
        free = ~self.held[:, None]
        difference = (x - reference) * free
        value = float((difference**2).sum())
        gradient = 2.0 * difference if derivatives else None
        hessian = BandMatrix(self.shape) if derivatives else None
        if hessian is not None:
            hessian.add_diagonal(2.0 * free * np.ones(self.shape))
        worst = -np.inf
        for group, lower, upper in self.groups:
            rows = group.windows(x, derivatives)
            if not rows.value.size:
                continue
            residual = np.minimum(rows.value - lower, 0.0) + np.maximum(rows.value - upper, 0.0)
            worst = max(worst, float(np.maximum(lower - rows.value, rows.value - upper).max()))
            value += weight * float((residual**2).sum())
            if gradient is not None and hessian is not None:
                past = (residual != 0.0).any(axis=1)  # the windows with a row past its bound
                rows = _free_columns(rows, self.held, past)
                gradient += rows.transpose_apply(2.0 * weight * residual[past], self.shape)
                hessian.add_gram(rows, 2.0 * weight * (residual[past] != 0.0))
        return value, gradient, hessian, worst


class WindowRows:
    """Linear rows sum_c stencil[i, c] p[first + c] / scale (one row per joint and stencil
    row i) on the one window of control points ``first .. first + 3``: ``stencil`` (n, 4),
    ``scale`` (J,)."""

    def __init__(self, first: int, stencil: np.ndarray, scale: np.ndarray):
        self.per_joint = np.asarray(stencil, float)[:, :, None] / scale
        self.first = np.full(len(self.per_joint), first)
        self.at = slice(first, first + WIDTH)

    def windows(self, x: np.ndarray, derivatives: bool) -> Windows:
        value = np.einsum("ncj,cj->nj", self.per_joint, x[self.at])
        return Windows(self.first, value, per_joint=self.per_joint, linear=True)


def _start_line(knot_period: float, velocity_limit: np.ndarray) -> WindowRows:
    """p0 - 2 p1 + p2 = 0 (relative to the velocity limit per period): the redundant first
    point on the line through the next two, as the limiter's seeds rebuild it (Fig. 9), so
    the sweep starts where the preview does."""
    return WindowRows(0, np.array([[1.0, -2.0, 1.0, 0.0]]), knot_period * velocity_limit)


class _Rows(Protocol):
    def windows(self, x: np.ndarray, derivatives: bool) -> Windows: ...


def _free_columns(rows: Windows, held: np.ndarray, chosen: np.ndarray) -> Windows:
    """The ``chosen`` windows (n,) of ``rows``, their Jacobian with the held control points'
    columns zeroed."""
    first = rows.first[chosen]
    mask = ~held[first[:, None] + np.arange(WIDTH)]  # (n, 4)
    if rows.per_joint is not None:
        return Windows(first, rows.value[chosen],
                       per_joint=rows.per_joint[chosen] * mask[:, :, None], linear=rows.linear)
    if rows.posture is not None:
        w, G = rows.posture
        return Windows(first, rows.value[chosen], posture=(w[chosen] * mask, G[chosen]))
    return Windows(first, rows.value[chosen],
                   rows.dense_jacobian()[chosen] * mask[:, None, :, None])


class Rebend:
    """``limiter.limit_curve``'s repair for a previewed curve: where the limiter cannot take
    the preview's point, the preview is bent again over ``span_s`` from the point it backs
    up to, the limited points before it held, each time near the same place with more room
    (margin, and shares lowered by ``LOOSER`` per attempt), at most ``REPAIRS`` times."""

    REPAIRS = 3
    LOOSER = 0.1

    def __init__(self, robot: Robot, knot_period: float, settings: PreviewSettings,
                 reference: np.ndarray, curve: np.ndarray, evaluator: Evaluator | None = None,
                 held: np.ndarray | None = None, span_s: float = 2.0):
        self.robot, self.knot_period, self.settings = robot, knot_period, settings
        self.reference, self.curve, self.evaluator = reference, curve.copy(), evaluator
        self.held = np.zeros(len(curve), bool) if held is None else held
        self.span = max(int(round(span_s / knot_period)), 2 * WIDTH)
        self.repairs: list[int] = []  # the first control point each repair bent from

    def __call__(self, first: int, committed: np.ndarray) -> np.ndarray | None:
        attempt = sum(abs(f - first) <= self.span // 2 for f in self.repairs)
        if attempt >= self.REPAIRS:
            return None
        self.repairs.append(first)
        room = 1 + attempt
        s = self.settings
        looser = replace(s, margin=s.margin * (1 + room), activation=s.activation
                         + s.margin * room, torque_share=max(s.torque_share
                                                             - self.LOOSER * room, 0.1),
                         velocity_share=max(s.velocity_share - self.LOOSER * room, 0.1))
        count = len(self.curve)
        low, high = max(first - 3, 0), min(first + self.span, count)
        if high - low < WIDTH:
            return None
        start = self.curve[low:high].copy()
        start[: first - low] = committed[low:first]
        held = self.held[low:high].copy()
        held[: first - low] = True
        if high < count:
            held[-3:] = True
        bent, _ = Preview(self.robot, self.knot_period, high - low, looser, self.evaluator,
                          held).bend(self.reference[low:high], start)
        self.curve[low:high] = bent
        return self.curve.copy()
