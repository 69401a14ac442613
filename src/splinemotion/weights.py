"""Sweeping the weight w of objective (13): one motion solved for several w, built once.

Each solve after the first starts from the previous one's curve (within every limit at
1 kHz) with the rows the previous rounds added (``optimization.ConstraintPoints``: the
torque points the 1 kHz re-check flagged and the contacts), so the sweep filter's start
and the contacts and torque points found are paid for once. Increasing w moves the hands a
little further each time: sweep in increasing order. Every result carries its own
re-check; the limits do not depend on w.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from splinemotion.bspline import Spline
from splinemotion.collision import CollisionModel
from splinemotion.optimization import OptimizationReport, OptimizationSettings, optimize
from splinemotion.robot import Robot


@dataclass
class WeightRun:
    """One solve of the sweep: its w, curve, report and wall time (s)."""

    weight: float
    spline: Spline
    report: OptimizationReport
    seconds: float


def sweep_weights(robot: Robot, times: np.ndarray, angles: np.ndarray,
                  weights: Sequence[float], hand_frames: Sequence[str],
                  hand_positions: np.ndarray, settings: OptimizationSettings | None = None,
                  collision: CollisionModel | None = None) -> list[WeightRun]:
    """``optimize`` for each w of ``weights`` in turn (objective 13: ``angles`` (N, J) rad at
    ``times`` (N,) s, ``hand_positions`` (N, H, 3) m of ``hand_frames``), each from the
    previous result's curve and rows; ``settings``' own weight is ignored. A solve that
    does not succeed is not a start for the next: that one starts afresh."""
    base = settings or OptimizationSettings()
    runs: list[WeightRun] = []
    previous: WeightRun | None = None
    for weight in weights:
        started = time.perf_counter()
        chosen = replace(base, weight=float(weight))
        spline, report = optimize(
            robot, times, angles, chosen, list(hand_frames), hand_positions, collision,
            initial=None if previous is None else previous.spline,
            constraints=None if previous is None else previous.report.constraints)
        run = WeightRun(float(weight), spline, report, time.perf_counter() - started)
        runs.append(run)
        previous = run if report.success else None
    return runs
