"""Hierarchical refinement (Section 4.2): find the periods a solution cannot represent, double
the control points there (eqs. 17-18) and re-optimize only those.

Two detectors mark a period:

- knot density (eqs. 14-15): the reference velocity, smoothed by a low-order linear-phase FIR
  filter, crosses zero twice within less than one knot period (a swing the B-spline cannot
  follow); the crossing times are corrected by the filter's constant group delay;
- error (eq. 11): a reference sample more than ``threshold`` from the curve; the reference is
  clipped to the angle limits first, since no refinement can follow it beyond them.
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
from splinemotion.optimization import OptimizationReport, OptimizationSettings, optimize
from splinemotion.robot import Robot
from splinemotion.validation import Range, at_least, check_ranges


@dataclass
class HierarchySettings:
    levels: int = 0  # refinements after the first solve (0: none)
    error_threshold: float = 0.05  # thErr of eq. (11), rad
    fir_taps: int = 9  # odd: a type-I linear-phase FIR
    fir_cutoff: float = 6.0  # Hz

    RANGES: ClassVar[dict[str, Range]] = {
        "levels": at_least(0, 10), "error_threshold": Range(0.0, 10.0, unit="rad"),
        "fir_taps": at_least(1, 1001), "fir_cutoff": Range(0.0, 1000.0, unit="Hz")}

    def check(self) -> None:
        check_ranges(self, self.RANGES, "hierarchy")
        if self.fir_taps % 2 == 0:
            raise UserError(f"hierarchy.fir_taps must be odd (a type-I FIR), got "
                            f"{self.fir_taps}")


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
    bad = bspline.tracking_error(spline, times, angles).max(axis=1) > threshold
    k, _ = bspline.locate(times[bad], spline.start_time, spline.knot_period, spline.n_segments)
    marks = np.zeros(spline.n_segments, dtype=bool)
    marks[k] = True
    return marks


def refine(robot: Robot, times: np.ndarray, angles: np.ndarray,
           settings: OptimizationSettings | None = None,
           hierarchy: HierarchySettings | None = None, **optimize_kw
           ) -> tuple[Spline, OptimizationReport, list[dict]]:
    """Optimize ``angles`` (N, J) rad at ``times`` (N,) s, then per level: mark periods,
    subdivide (the same curve), re-optimize only the control points of the marked periods.
    Returns the last spline and solve report and one row per level (marked periods, control
    points, error, time)."""
    settings = settings or OptimizationSettings()
    hierarchy = hierarchy or HierarchySettings()
    hierarchy.check()
    started = time.perf_counter()
    spline, report = optimize(robot, times, angles, settings, **optimize_kw)
    crossings = velocity_zero_crossings(times, angles, hierarchy.fir_taps, hierarchy.fir_cutoff)
    levels = []

    def row(level, marked):
        error = bspline.tracking_error(spline, times, angles)
        levels.append({"level": level, "marked_periods": int(marked),
                       "control_points": int(spline.control_points.shape[0]),
                       "knot_period": spline.knot_period, "status": report.status,
                       "rms_error": float(np.sqrt((error**2).mean())),
                       "max_error": float(error.max()),
                       "elapsed_s": time.perf_counter() - started})

    reachable = np.clip(angles, robot.position_lower, robot.position_upper)
    for level in range(hierarchy.levels + 1):
        marks = (density_marks(spline, crossings)
                 | error_marks(spline, times, reachable, hierarchy.error_threshold))
        row(level, marks.sum())
        if level == hierarchy.levels or not marks.any() or not report.success:
            break
        fine = bspline.subdivide(spline)
        free = np.zeros(fine.control_points.shape[0], dtype=bool)
        for k in np.flatnonzero(marks):  # coarse period k = fine periods 2k, 2k+1
            free[2 * k : 2 * k + 5] = True
        # solved tightly: the start is the previous level's optimum (the same curve), and
        # a loose interior-point stop can end a little above its error
        spline, report = optimize(robot, times, angles,
                                  replace(settings, rate=1.0 / fine.knot_period,
                                          tolerance=min(settings.tolerance, 1e-6)),
                                  initial=fine, frozen=~free, **optimize_kw)
    return spline, report, levels
