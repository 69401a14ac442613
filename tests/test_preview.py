"""The torque-aware preview on real clips: its objective's gradient against central
differences, what it leaves of the limits at 1 kHz (Pinocchio's RNEA), held points, and the
repair that bends it again."""

import numpy as np
import pytest

from conftest import clip_path
from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import Evaluator, default_model
from splinemotion.feasible import FeasibleSettings
from splinemotion.filtering import PREVIEW_TRUST
from splinemotion.preview import Preview, PreviewSettings, Rebend
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import sample_times, torques

RATE = 20.0


def reference(robot, clip="cmu_05_03", start=1.0, duration=1.5):
    """A fast excerpt's feasible reference decomposed at 20 control points/s, within the
    angle limits but not the velocity limits (``velocity_share`` 0: the dancer's speed, what
    the preview has to bend): (control points (K, J), knot period s)."""
    motion = retarget(load_clip(str(clip_path(clip)), start, duration), robot,
                      feasible=FeasibleSettings(velocity_share=0.0))
    fit = bspline.decompose_redundant(motion.times, motion.angles, RATE)
    points = np.clip(fit.control_points, robot.position_lower, robot.position_upper)
    return points, fit.knot_period


def dense_ratios(robot, points, knot_period):
    """Largest |tau| / limit and |v| / limit over the curve at 1 kHz (``pinocchio.rnea``)."""
    spline = bspline.Spline(points, knot_period, 0.0)
    t = sample_times(spline, 1000.0)
    q, v, a = (spline.evaluate(t, d) for d in range(3))
    tau = torques(robot.model, q, v, a)
    return (float((np.abs(tau) / robot.torque_limit).max()),
            float((np.abs(v) / robot.velocity_limit).max()))


def test_the_objective_gradient_matches_central_differences():
    """The penalized objective's gradient (torque, velocity and contact rows past their
    bounds, the distance term) against central differences along random directions, at a
    point where every kind of row is past its bound."""
    robot = load_robot("talos", torque_scale=0.5)
    points, period = reference(robot, duration=0.8)
    preview = Preview(robot, period, len(points), PreviewSettings(),
                      Evaluator(robot, default_model("talos")))
    x = points + 0.01 * np.random.default_rng(1).standard_normal(points.shape)
    value, gradient, _, excess = preview.objective(x, points, 100.0, True)
    assert excess > 0.0 and value > 0.0
    rng = np.random.default_rng(2)
    for _ in range(3):
        direction = rng.standard_normal(points.shape)
        h = 1e-6
        slope = (preview.objective(x + h * direction, points, 100.0, False)[0]
                 - preview.objective(x - h * direction, points, 100.0, False)[0]) / (2 * h)
        assert slope == pytest.approx(float((gradient * direction).sum()), rel=1e-4)


def test_bending_brings_torque_and_velocity_within_the_limits_at_1khz():
    """On 1.5 s of CMU 05_03 on Talos at its real limits (the reference asks 14 x the torque
    limit and 7 x the velocity limit), the preview's curve at 1 kHz stays within both limits
    (RNEA; its rows are penalties at its points only, and the limiter it is made for
    guarantees them), its capsule clearance at 200 Hz within the model, its control points
    within the angle limits, and it stays nearer the reference than standing still would."""
    robot = load_robot("talos")
    model = default_model("talos")
    points, period = reference(robot)
    torque_before, velocity_before = dense_ratios(robot, points, period)
    assert torque_before > 5.0 and velocity_before > 2.0
    bent, report = Preview(robot, period, len(points), PreviewSettings(),
                           Evaluator(robot, model)).bend(points)
    torque_after, velocity_after = dense_ratios(robot, bent, period)
    assert torque_after <= 1.0 and velocity_after <= 1.0
    assert report.excess <= PREVIEW_TRUST and report.iterations > 0
    spline = bspline.Spline(bent, period, 0.0)
    clear = Evaluator(robot, model).clearances(spline.evaluate(sample_times(spline, 200.0)))
    assert clear.min() >= 0.0
    assert np.all(bent >= robot.position_lower) and np.all(bent <= robot.position_upper)
    stood = np.sqrt(((points - points[:1]) ** 2).mean())  # the distance of standing still
    assert report.distance < 0.8 * stood


def test_held_control_points_keep_their_values():
    robot = load_robot("talos", torque_scale=0.5)
    points, period = reference(robot, duration=1.0)
    held = np.zeros(len(points), bool)
    held[:3] = held[-3:] = True
    start = points.copy()
    start[:3] += 0.01  # held at the start's values, not the reference's
    bent, _ = Preview(robot, period, len(points), PreviewSettings(), None, held).bend(
        points, start)
    assert np.array_equal(bent[held], start[held])
    assert not np.allclose(bent[~held], points[~held])


def test_rebend_keeps_the_committed_points_and_the_join_and_gives_up():
    """A repair from control point 10 holds the limited points before it and the last three
    of its window (it joins the curve there), bends with more room each time near the same
    place, and gives none after ``REPAIRS``."""
    robot = load_robot("talos", torque_scale=0.5)
    points, period = reference(robot, duration=1.5)
    settings = PreviewSettings()
    curve, _ = Preview(robot, period, len(points), settings).bend(points)
    repair = Rebend(robot, period, settings, points, curve, span_s=0.4)
    committed = curve[:10] + 0.001
    span = repair.span
    for _ in range(Rebend.REPAIRS):
        bent = repair(10, committed)
        assert bent is not None
        assert np.array_equal(bent[7:10], committed[7:10])  # the three before: held
        assert np.array_equal(bent[10 + span - 3:], curve[10 + span - 3:])  # the join
        assert not np.allclose(bent[10:10 + span - 3], curve[10:10 + span - 3])
    assert repair(11, committed) is None  # the same place again: no more room
    assert repair(10 + 2 * span, curve[:10 + 2 * span]) is not None  # elsewhere: again
