"""Hierarchical refinement: the FIR knot-density detector, the error detector, refinement."""

import numpy as np

from conftest import excerpt_motion
from splinemotion import bspline
from splinemotion.hierarchy import (
    HierarchySettings,
    density_marks,
    error_marks,
    refine,
    velocity_zero_crossings,
)
from splinemotion.optimization import OptimizationSettings
from splinemotion.result import Result
from splinemotion.robot import load_robot
from splinemotion.verify import verify


def test_zero_crossings_are_corrected_by_the_group_delay():
    t = np.arange(0, 2, 1 / 120)
    f = 1.5
    theta = np.sin(2 * np.pi * f * t)[:, None]  # velocity zero at t = (k + 1/2) / (2 f)
    found = velocity_zero_crossings(t, theta, taps=9, cutoff=6.0)[0]
    truth = (np.arange(6) + 0.5) / (2 * f)
    truth = truth[truth > found.min() - 0.05]
    assert len(found) == len(truth)
    assert np.abs(found - truth).max() <= 1.5 / 120  # within a sample and a half


def test_density_marks_fast_swings_only():
    t = np.arange(0, 2, 1 / 120)
    slow = np.sin(2 * np.pi * 0.5 * t)
    fast = np.where(t > 1.0, 0.1 * np.sin(2 * np.pi * 8 * t), 0.0) + slow
    spline = bspline.decompose_redundant(t, np.column_stack([slow, fast]), 10)
    marks = density_marks(spline, velocity_zero_crossings(t, np.column_stack([slow, fast])))
    segment = (spline.knot_times[:-1] - spline.start_time) / spline.knot_period
    assert marks[segment > 11].all() and not marks[segment < 9].any()


def test_error_marks_follow_eq11():
    t = np.arange(0, 1, 1 / 120)
    theta = np.zeros((len(t), 1))
    theta[60, 0] = 1.0  # one spike the curve cannot follow
    spline = bspline.Spline(np.zeros((13, 1)), 0.1)
    marks = error_marks(spline, t, theta, 0.5)
    assert np.flatnonzero(marks).tolist() == [5]


def test_refine_doubles_the_control_points_of_marked_periods():
    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", 1.0)
    spline, report, levels = refine(r, motion.times, motion.angles,
                                    OptimizationSettings(rate=10.0),
                                    HierarchySettings(levels=1, error_threshold=0.02))
    assert report.success, report.status
    assert [row["level"] for row in levels] == [0, 1]
    assert levels[1]["control_points"] == 2 * levels[0]["control_points"] - 3
    assert 0 < levels[0]["marked_periods"]
    assert levels[1]["rms_error"] <= levels[0]["rms_error"] + 1e-9
    assert verify(Result.from_robot(r, spline, motion.times, motion.angles),
                  1000.0).summary()["worst_torque_ratio"] <= 1.01
