"""Hierarchical refinement (Section 4.2): find the periods a solution cannot represent, double
the control points there (eqs. 17-18) and re-optimize only those; and a coarse start, the
same ladder climbed from below: solve at a half (quarter, ...) of the control-point rate,
subdivide every period, re-solve the whole curve from there.

A period is marked where the knots, not the limits, hold the error (``representation_marks``:
the least-squares fit of the reference within the angle limits at this knot period misses a
sample by more than ``threshold`` beyond the fit at half the period) and one of the paper's
two detectors fires:

- knot density (eqs. 14-15): the reference velocity, smoothed by a low-order linear-phase FIR
  filter, crosses zero twice within less than one knot period (a swing the B-spline cannot
  follow); the crossing times are corrected by the filter's constant group delay;
- error (eq. 11): a reference sample more than ``threshold`` from the curve; the reference is
  clipped to the angle limits first, since no refinement can follow it beyond them.

Without the first condition every period of a dance the velocity and torque limits hold back
is marked (both detectors fire everywhere on the CMU clips at 10-20 control points per
second), and refining them buys nothing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import scipy.signal

from splinemotion import bspline
from splinemotion.bspline import Spline
from splinemotion.errors import UserError
from splinemotion.optimization import (
    GOOD_STATUS,
    OptimizationReport,
    OptimizationSettings,
    optimize,
)
from splinemotion.robot import Robot
from splinemotion.validation import Range, at_least, check_ranges

MIN_COARSE_PERIODS = 8  # knot periods of the coarsest grid (fewer: fewer coarse solves)
#: the interior point's acceptable stop on a coarse level (its result is re-solved whole at the
#: next rate): the objective down by less than this share over 10 iterations, the mean
#: complementarity below COARSE_COMPLEMENTARITY (the rate's own solve: 1e-3 and 1e-5). Each
#: of the level's lazy rounds stops there: on CMU motion at half torque 194 -> 111 coarse
#: iterations at 10 s, 183 -> 93 at 5 s, the same RMS to 3 digits at the rate
#: (bench/README.md, session 23; 1e-3 and 1e-4 before)
COARSE_ACCEPTABLE = 1e-2
COARSE_COMPLEMENTARITY = 1e-3


@dataclass
class HierarchySettings:
    levels: int = 0  # refinements of the marked periods after the first solve (0: none)
    # solves at rate / 2, rate / 4, ... before the one at the rate, each from the previous
    # one's curve subdivided (all periods free): None, the solver's own (interior 1: 1.1-3.6x
    # faster to the same optimum on the CMU motions of bench/README.md, and it converges
    # where one solve at the rate stalls; ipopt 0: its barrier restart gains nothing)
    coarse_levels: int | None = None
    error_threshold: float = 0.05  # thErr of eq. (11), rad
    fir_taps: int = 9  # odd: a type-I linear-phase FIR
    fir_cutoff: float = 6.0  # Hz

    RANGES: ClassVar[dict[str, Range]] = {
        "levels": at_least(0, 10), "coarse_levels": at_least(0, 4),
        "error_threshold": Range(0.0, 10.0, unit="rad"),
        "fir_taps": at_least(1, 1001), "fir_cutoff": Range(0.0, 1000.0, unit="Hz")}

    def check(self) -> None:
        check_ranges(self, self.RANGES, "hierarchy")
        if self.fir_taps % 2 == 0:
            raise UserError(f"hierarchy.fir_taps must be odd (a type-I FIR), got "
                            f"{self.fir_taps}")

    def coarse_for(self, settings: OptimizationSettings, duration: float) -> int:
        """The coarse solves a run makes: ``coarse_levels`` (the solver's own if None),
        fewer if the coarsest grid would have less than ``MIN_COARSE_PERIODS`` periods."""
        wanted = self.coarse_levels
        if wanted is None:
            wanted = 1 if settings.solver == "interior" else 0
        while wanted and round(duration * settings.rate / 2**wanted) < MIN_COARSE_PERIODS:
            wanted -= 1
        return wanted


def _level_settings(settings: OptimizationSettings, rate: float,
                    coarse: bool) -> OptimizationSettings:
    """``settings`` at ``rate`` control points per second; on a ``coarse`` level (only the
    start of the next) the interior point stops as acceptable once the objective falls by
    less than COARSE_ACCEPTABLE over 10 iterations and the mean complementarity is below
    COARSE_COMPLEMENTARITY (unless its acceptable stop is off)."""
    if not coarse or settings.interior_acceptable == 0.0:
        return replace(settings, rate=rate)
    return replace(settings, rate=rate,
                   interior_acceptable=max(settings.interior_acceptable, COARSE_ACCEPTABLE),
                   interior_acceptable_complementarity=max(
                       settings.interior_acceptable_complementarity, COARSE_COMPLEMENTARITY))


def velocity_zero_crossings(times: np.ndarray, angles: np.ndarray, taps: int = 9,
                            cutoff: float = 6.0) -> list[np.ndarray]:
    """Per joint, the times where the FIR-smoothed velocity changes sign (eqs. 14-15)."""
    rate = 1.0 / np.median(np.diff(times))
    velocity = np.gradient(angles, times, axis=0)
    fir = scipy.signal.firwin(taps, cutoff, fs=rate)  # symmetric: constant group delay
    smooth = scipy.signal.lfilter(fir, 1.0, velocity, axis=0)
    delay = (taps - 1) / 2 / rate  # eq. (14): d arg H / d omega of a symmetric FIR
    out = []
    for j in range(angles.shape[1]):
        sign = np.signbit(smooth[taps - 1 :, j])
        index = np.flatnonzero(sign[1:] != sign[:-1]) + taps  # first sample after the change
        out.append(times[np.minimum(index, len(times) - 1)] - delay)  # eq. (15)
    return out


def density_marks(spline: Spline, crossings: list[np.ndarray]) -> np.ndarray:
    """Periods holding two zero crossings (of one joint) less than a knot period apart."""
    marks = np.zeros(spline.n_segments, dtype=bool)
    for c in crossings:
        close = np.flatnonzero(np.diff(c) < spline.knot_period)
        for t in np.concatenate([c[close], c[close + 1]]):
            k = int(np.clip((t - spline.start_time) // spline.knot_period, 0,
                            spline.n_segments - 1))
            marks[k] = True
    return marks


def error_marks(spline: Spline, times: np.ndarray, angles: np.ndarray,
                threshold: float) -> np.ndarray:
    """Periods holding a sample whose error (eq. 11) exceeds ``threshold``."""
    return _periods_holding(spline, times[
        bspline.tracking_error(spline, times, angles).max(axis=1) > threshold])


def _periods_holding(spline: Spline, times: np.ndarray) -> np.ndarray:
    """(n_segments,) True for the periods that hold one of ``times``."""
    k, _ = bspline.locate(times, spline.start_time, spline.knot_period, spline.n_segments)
    marks = np.zeros(spline.n_segments, dtype=bool)
    marks[k] = True
    return marks


def representation_marks(spline: Spline, times: np.ndarray, reachable: np.ndarray,
                         threshold: float) -> np.ndarray:
    """Periods where the knots, not the limits, hold the error: a sample whose error
    (eq. 11) under the least-squares fit of ``reachable`` (N, J) rad (the reference within
    the angle limits) at the spline's knot period exceeds that at half the period by more
    than ``threshold`` rad."""
    rate = 1.0 / spline.knot_period
    coarse = bspline.tracking_error(bspline.fit_least_squares(times, reachable, rate), times,
                                    reachable)
    fine = bspline.tracking_error(bspline.fit_least_squares(times, reachable, 2.0 * rate),
                                  times, reachable)
    return _periods_holding(spline, times[(coarse - fine).max(axis=1) > threshold])


def refine(robot: Robot, times: np.ndarray, angles: np.ndarray,
           settings: OptimizationSettings | None = None,
           hierarchy: HierarchySettings | None = None, **optimize_kw
           ) -> tuple[Spline, OptimizationReport, list[dict]]:
    """Optimize ``angles`` (N, J) rad at ``times`` (N,) s: first at ``settings.rate`` /
    2^c (c = ``hierarchy.coarse_levels``), subdividing every period and re-optimizing the
    whole curve from there c times (the rate again), then per level: mark periods,
    subdivide (the same curve), re-optimize only the control points of the marked periods
    (a level that solve does not solve is not kept: the last solved level's curve stands).
    Returns the last spline and solve report and one row per solve (marked periods,
    control points, the solve's rounds, iterations and time split, error, time since the
    start)."""
    settings = settings or OptimizationSettings()
    hierarchy = hierarchy or HierarchySettings()
    hierarchy.check()
    started = time.perf_counter()
    coarse = hierarchy.coarse_for(settings, float(times[-1] - times[0]))
    spline, report = optimize(robot, times, angles,
                              _level_settings(settings, settings.rate / 2**coarse, coarse > 0),
                              **optimize_kw)
    crossings = velocity_zero_crossings(times, angles, hierarchy.fir_taps, hierarchy.fir_cutoff)
    levels = []

    def row(level, kind, marked):
        error = bspline.tracking_error(spline, times, angles)
        rounds = report.rounds
        levels.append({"level": level, "kind": kind, "marked_periods": int(marked),
                       "control_points": int(spline.control_points.shape[0]),
                       "knot_period": spline.knot_period, "status": report.status,
                       "rounds": len(rounds),
                       "rounds_finished_by_ipopt": sum(r["finished_by_ipopt"] for r in rounds),
                       "iterations": sum(r["iterations"] for r in rounds),
                       "function_evaluations_s": sum(r["function_evaluations_s"]
                                                     for r in rounds),
                       "linear_algebra_s": sum(r["linear_algebra_s"] for r in rounds),
                       "rms_error": float(np.sqrt((error**2).mean())),
                       "max_error": float(error.max()),
                       "elapsed_s": time.perf_counter() - started})

    for level in range(coarse):
        row(level, "coarse", spline.n_segments)
        if not (report.rounds and report.rounds[-1]["status"] in GOOD_STATUS):
            # not solved: from scratch at the rate, with the rows its rounds found
            spline, report = optimize(robot, times, angles, settings,
                                      constraints=report.constraints, **optimize_kw)
            break
        # solved (if its rounds ran out with contacts or torque points left between the
        # rows, the next rate's rounds add them: CMU 05_10 on Talos at half torque, from
        # scratch at the rate instead, 6 rounds and 858 iterations)
        fine = bspline.subdivide(spline)
        spline, report = optimize(robot, times, angles,
                                  _level_settings(settings, 1.0 / fine.knot_period,
                                                  level < coarse - 1),
                                  initial=fine, constraints=report.constraints,
                                  **optimize_kw)
    reachable = np.clip(angles, robot.position_lower, robot.position_upper)
    for level in range(hierarchy.levels + 1):
        marks = representation_marks(spline, times, reachable, hierarchy.error_threshold) & (
            density_marks(spline, crossings)
            | error_marks(spline, times, reachable, hierarchy.error_threshold))
        row(coarse + level, "marked", marks.sum())
        if level == hierarchy.levels or not marks.any() or not report.success:
            break
        fine = bspline.subdivide(spline)
        free = np.zeros(fine.control_points.shape[0], dtype=bool)
        for k in np.flatnonzero(marks):  # coarse period k = fine periods 2k, 2k+1
            free[2 * k : 2 * k + 5] = True
        # solved tightly: the start is the previous level's optimum (the same curve), and
        # a loose interior-point stop can end a little above its error
        previous = spline, report
        spline, report = optimize(robot, times, angles,
                                  replace(settings, rate=1.0 / fine.knot_period,
                                          tolerance=min(settings.tolerance, 1e-6)),
                                  initial=fine, frozen=~free, **optimize_kw)
        if not report.success:
            # the held periods' curve can leave the finer torque points no room (the
            # previous level met its limits only at its own points): that level's curve,
            # solved and re-checked, stands
            row(coarse + level + 1, "marked, not kept", marks.sum())
            spline, report = previous
            break
    return spline, report, levels
