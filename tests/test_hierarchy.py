"""Hierarchical refinement: the FIR knot-density detector, the error detector, the
representation gate, refinement and the coarse start."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import excerpt_motion
from splinemotion import bspline
from splinemotion.collision import default_model
from splinemotion.hierarchy import (
    COARSE_ACCEPTABLE,
    COARSE_COMPLEMENTARITY,
    MIN_COARSE_PERIODS,
    HierarchySettings,
    density_marks,
    error_marks,
    refine,
    representation_marks,
    velocity_zero_crossings,
)
from splinemotion.optimization import GOOD_STATUS, OptimizationSettings, optimize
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
                                    OptimizationSettings(rate=10.0, solver="ipopt"),
                                    HierarchySettings(levels=1, error_threshold=0.02))
    assert report.success, report.status
    assert [row["level"] for row in levels] == [0, 1]
    assert levels[1]["kind"] == "marked"
    assert levels[1]["control_points"] == 2 * levels[0]["control_points"] - 3
    assert 0 < levels[0]["marked_periods"]
    assert levels[1]["rms_error"] <= levels[0]["rms_error"] + 1e-9
    assert verify(Result.from_robot(r, spline, motion.times, motion.angles),
                  1000.0).summary()["worst_torque_ratio"] <= 1.01


def test_a_marked_level_that_cannot_be_solved_is_not_kept():
    """The same motion with the interior point: its level-0 curve, held in the unmarked
    periods, leaves the finer level's torque points (3 per period) no feasible curve (IPOPT
    from there: infeasible too); the level-0 curve stands, solved and within the limits."""
    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", 1.0)
    spline, report, levels = refine(r, motion.times, motion.angles,
                                    OptimizationSettings(rate=10.0, solver="interior"),
                                    HierarchySettings(levels=1, error_threshold=0.02))
    assert [row["kind"] for row in levels] == ["marked", "marked, not kept"]
    assert levels[1]["status"] not in GOOD_STATUS
    assert report.success, report.status
    assert spline.control_points.shape[0] == levels[0]["control_points"]
    assert bspline.rms_error(spline, motion.times, motion.angles) == pytest.approx(
        levels[0]["rms_error"], abs=1e-12)
    assert verify(Result.from_robot(r, spline, motion.times, motion.angles),
                  1000.0).summary()["worst_torque_ratio"] <= 1.01


def test_representation_marks_the_fast_burst_not_what_the_limits_clip():
    t = np.arange(0, 2.5, 1 / 120)
    burst = (t >= 1.2) & (t < 1.5)
    # joint 0: a slow swing and an 8 Hz burst in [1.2, 1.5) s that 10 knots/s cannot follow;
    # joint 1: the same burst far beyond an upper limit of 1 rad (clipped: a constant)
    joint0 = 0.5 * np.sin(2 * np.pi * 0.4 * t) + np.where(burst, 0.3 * np.sin(
        2 * np.pi * 8 * (t - 1.2)), 0.0)
    joint1 = np.where(t < 0.8, 2.0 + 0.3 * np.sin(2 * np.pi * 8 * t), 1.5)
    reachable = np.clip(np.column_stack([joint0, joint1]), -1.0, 1.0)
    spline = bspline.Spline(np.zeros((28, 2)), 0.1)  # 25 periods over [0, 2.5] s
    marks = representation_marks(spline, t, reachable, 0.05)
    marked = np.flatnonzero(marks)
    assert {12, 13, 14} <= set(marked.tolist())  # the burst's periods
    assert marked.min() >= 11 and marked.max() <= 15  # and at most one either side
    # the burst of joint 1 alone, within the limits, is marked where it is
    alone = np.column_stack([np.zeros_like(t), np.where(t < 0.8, 0.3 * np.sin(
        2 * np.pi * 8 * t), 0.0)])
    assert np.flatnonzero(representation_marks(spline, t, alone, 0.05)).max() <= 8


def test_coarse_levels_default_per_solver_and_shrink_on_short_clips():
    interior, ipopt = OptimizationSettings(), OptimizationSettings(solver="ipopt")
    assert HierarchySettings().coarse_for(interior, 10.0) == 1
    assert HierarchySettings().coarse_for(ipopt, 10.0) == 0
    assert HierarchySettings(coarse_levels=3).coarse_for(ipopt, 10.0) == 3  # 25 periods
    # 20 / s over 0.6 s: 6 periods at half the rate, fewer than the minimum
    assert round(0.6 * 20 / 2) < MIN_COARSE_PERIODS
    assert HierarchySettings(coarse_levels=2).coarse_for(interior, 0.6) == 0
    assert HierarchySettings(coarse_levels=2).coarse_for(interior, 1.0) == 1  # 10, then 5


def test_coarse_start_reaches_the_direct_solve_optimum():
    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", 1.5)
    settings = OptimizationSettings(solver="interior", rate=20.0)
    direct, direct_report, _ = refine(r, motion.times, motion.angles, settings,
                                      HierarchySettings(coarse_levels=0))
    spline, report, levels = refine(r, motion.times, motion.angles, settings,
                                    HierarchySettings(coarse_levels=1))
    assert direct_report.success and report.success, (direct_report.status, report.status)
    assert [row["kind"] for row in levels] == ["coarse", "marked"]
    assert levels[0]["control_points"] == 15 + 3  # 1.5 s at 10 / s
    assert spline.control_points.shape == direct.control_points.shape
    assert spline.knot_period == direct.knot_period
    rms = bspline.rms_error(spline, motion.times, motion.angles)
    assert rms <= 1.01 * bspline.rms_error(direct, motion.times, motion.angles)
    assert levels[-1]["rms_error"] == rms
    summary = verify(Result.from_robot(r, spline, motion.times, motion.angles),
                     1000.0).summary()
    assert summary["passed"], summary


def test_the_coarse_level_stops_loosely_and_its_rows_start_the_fine_level():
    """The coarse level (only the start of the level at the rate) stops at the looser
    acceptable level (COARSE_ACCEPTABLE, COARSE_COMPLEMENTARITY: fewer iterations than the
    rate's own stop), the level at the rate at the settings' own; the torque points and
    contacts the coarse level's rounds added constrain the level at the rate from its first
    round (the fine level otherwise found them again, or, at half torque on 29 s of CMU
    motion, pushed a hand 11.7 cm into a capsule no row knew of there)."""
    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", 2.0, clip="cmu_05_10")
    model = default_model("talos")
    settings = OptimizationSettings(solver="interior")
    loose = replace(settings, rate=10.0, interior_acceptable=COARSE_ACCEPTABLE,
                    interior_acceptable_complementarity=COARSE_COMPLEMENTARITY)
    _, coarse = optimize(r, motion.times, motion.angles, loose, collision=model)
    _, tight = optimize(r, motion.times, motion.angles, replace(settings, rate=10.0),
                        collision=model)
    assert len(coarse.constraints.torque_times) and coarse.constraints.contacts
    spline, report, levels = refine(r, motion.times, motion.angles, settings,
                                    HierarchySettings(coarse_levels=1), collision=model)
    assert report.success and levels[0]["kind"] == "coarse"
    assert levels[0]["iterations"] == sum(round_["iterations"] for round_ in coarse.rounds) \
        < sum(round_["iterations"] for round_ in tight.rounds)
    assert np.isin(coarse.constraints.torque_times, report.constraints.torque_times).all()
    for pair, at in coarse.constraints.contacts.items():
        assert np.isin(at, report.constraints.contacts[pair]).all(), pair
    assert report.rounds[0]["contact_constraints"] >= sum(
        len(at) for at in coarse.constraints.contacts.values())
    summary = verify(Result.from_robot(r, spline, motion.times, motion.angles,
                                       collision_model=model), 1000.0).summary()
    assert summary["passed"], summary


def test_a_coarse_level_whose_rounds_run_out_still_starts_the_level_at_the_rate():
    """A coarse level solved, but with contacts or torque points left between its rows when
    its lazy rounds run out, starts the level at the rate all the same (its curve and every
    row it found; from scratch, CMU 05_10 at half torque took 6 rounds and 858 iterations at
    the rate), whose rounds then add what was left: from there the result passes the 1 kHz
    check (with one lazy round at the rate too, as the coarse level's, whether that one
    round closes the last gaps depends on rounding: more rounds from its result)."""
    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", 2.0, clip="cmu_05_10")
    model = default_model("talos")
    settings = OptimizationSettings(solver="interior", lazy_rounds=1)
    _, coarse = optimize(r, motion.times, motion.angles,
                         replace(settings, rate=10.0, interior_acceptable=COARSE_ACCEPTABLE,
                                 interior_acceptable_complementarity=COARSE_COMPLEMENTARITY),
                         collision=model)
    assert not coarse.success and coarse.rounds[-1]["status"] in GOOD_STATUS, coarse.status
    spline, report, levels = refine(r, motion.times, motion.angles, settings,
                                    HierarchySettings(coarse_levels=1), collision=model)
    assert levels[0]["status"] == coarse.status
    assert levels[1]["control_points"] == 2 * levels[0]["control_points"] - 3
    assert report.rounds[0]["contact_constraints"] >= sum(
        len(at) for at in coarse.constraints.contacts.values())
    assert np.isin(coarse.constraints.torque_times, report.constraints.torque_times).all()
    if not report.success:
        spline, report = optimize(r, motion.times, motion.angles, replace(settings,
                                                                          lazy_rounds=6),
                                  initial=spline, constraints=report.constraints,
                                  collision=model)
    assert report.success, report.status
    summary = verify(Result.from_robot(r, spline, motion.times, motion.angles,
                                       collision_model=model), 1000.0).summary()
    assert summary["passed"], summary
