"""The acceleration limit (limits/acceleration.py) and every approach that enforces it: the
filter's sweep, the stream, the optimization (IPOPT and the banded interior point), checked by
the verifier at 1 kHz."""

from functools import cache

import numpy as np
import pytest
from scipy.interpolate import BSpline

from conftest import excerpt_motion
from splinemotion.bspline import knot_accelerations as second_differences
from splinemotion.collision import default_model
from splinemotion.errors import UserError
from splinemotion.filtering import FilterSettings, filter_motion
from splinemotion.limits import AngleLimit, Limit
from splinemotion.limits.acceleration import AccelerationLimit, stopping_reach
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.realtime import StreamSettings, stream_motion
from splinemotion.result import Result
from splinemotion.robot import load_robot
from splinemotion.verify import verify

LIMIT = 6.0  # rad/s^2 on every joint: well below the clip's own accelerations (asserted)


def braked_distance(step: float, brake: float) -> float:
    """Oracle: the distance covered from a control-point step, shortening it by ``brake``
    per period until it is zero, summed step by step."""
    total = 0.0
    while step > 0.0:
        total += step
        step -= brake
    return total


def test_stopping_reach_is_the_largest_step_that_brakes_within_the_room():
    rng = np.random.default_rng(3)
    brake = rng.uniform(0.001, 0.05, 200)
    room = rng.uniform(0.0, 2.0, 200)
    reach = stopping_reach(room, brake)
    for r, b, d in zip(room, brake, reach):
        assert braked_distance(d * (1 - 1e-9), b) <= r + 1e-12
        assert braked_distance(d * (1 + 1e-6) + 1e-12, b) > r
    np.testing.assert_allclose(stopping_reach(room, np.full(200, np.inf)), room)
    assert stopping_reach(np.array([-0.1]), np.array([0.01]))[0] == 0.0


def test_second_differences_are_scipys_acceleration_at_the_knots_and_bound_it_for_all_t():
    rng = np.random.default_rng(0)
    T, P = 0.05, rng.normal(size=(12, 3))
    knots = T * (np.arange(-3, len(P) + 1))  # uniform: segment k on [k T, (k + 1) T]
    curve = BSpline(knots, P, 3).derivative(2)
    at = T * np.arange(len(P) - 2)
    np.testing.assert_allclose(second_differences(P, T), curve(at), atol=1e-9)
    dense = curve(np.linspace(0.0, at[-1], 1000 * (len(at) - 1) + 1))  # knots included
    np.testing.assert_allclose(np.abs(dense).max(axis=0),
                               np.abs(second_differences(P, T)).max(axis=0), rtol=1e-12)


def test_braking_stays_within_the_limits_and_its_tail_is_the_next_points_braking():
    angle = AngleLimit(np.full(2, -1.0), np.full(2, 1.0))
    limit = AccelerationLimit(np.array([8.0, np.inf]), 0.05, angle)
    assert isinstance(limit, Limit)
    previous, point = np.array([0.30, 0.1]), np.array([0.40, 0.3])  # brakes to 0.60
    assert limit.can_start(np.array([previous, point]))
    continuation = limit.braking(previous, point)
    curve = np.vstack([previous, point, continuation])
    assert np.abs(second_differences(curve, 0.05)[:, 0]).max() <= 8.0 * (1 + 1e-12)
    assert (curve[:, 0] <= 1.0 + 1e-12).all() and np.ptp(continuation[-3:], axis=0).max() == 0
    assert (continuation[:, 1] == 0.3).all()  # no limit: it stops at once
    following = limit.braking(point, limit.brake(previous, point))
    np.testing.assert_allclose(following, continuation[1:], atol=1e-15)
    # a step it cannot brake from before the angle limit; a start that bends too sharply
    assert not limit.can_start(np.array([[0.80, 0.0], [0.95, 0.0]]))
    assert not limit.can_start(np.array([[0.0, 0.0], [0.0, 0.0], [0.05, 0.0]]))
    assert limit.can_start(np.array([[0.0, 0.0], [0.01, 0.0], [0.03, 0.0]]))


def test_online_bounds_are_never_empty_and_stop_at_the_angle_limit():
    """A target far beyond the angle limit, pushed point by point: the curve brakes in time,
    never leaving the limits or the acceleration bound, from any start the box allowed."""
    angle = AngleLimit(np.array([-1.0]), np.array([1.0]))
    limit = AccelerationLimit(np.array([5.0]), 0.05, angle)
    points = [np.array([-0.5]), np.array([-0.5])]
    for _ in range(200):
        window = np.vstack([points[-2], points[-2], points[-1], [5.0]])
        lower, upper = (rows := limit.linearized(window)).lower, rows.upper
        assert lower <= upper
        limit.online(window)
        points.append(window[3].copy())
    curve = np.array(points)
    assert curve.max() <= 1.0 + 1e-12 and curve[-1, 0] == pytest.approx(1.0, abs=1e-6)
    assert np.abs(second_differences(curve, 0.05)).max() <= 5.0 * (1 + 1e-9)


@cache
def limited_robot():
    return load_robot("talos", acceleration=LIMIT)


def solve(approach: str, robot, motion):
    """The approach's curve for ``motion`` on ``robot`` (collision: the capsule model for the
    filter and the stream; the optimization without it, to stay quick)."""
    collision = default_model("talos") if approach.startswith(("filter", "stream")) else None
    if approach == "filter":
        return filter_motion(motion.times, motion.angles, robot, collision)[0], collision
    if approach.startswith("stream"):
        settings = StreamSettings(limiter="horizon" if approach == "stream-horizon" else "joint")
        return stream_motion(robot, motion.times, motion.angles, settings,
                             collision)[0].spline, collision
    settings = OptimizationSettings(solver=approach, collision=False)
    return optimize(robot, motion.times, motion.angles, settings)[0], collision


@pytest.mark.parametrize("approach", ["filter", "stream", "stream-horizon", "ipopt",
                                      "interior"])
def test_each_approach_keeps_the_limit_and_without_it_the_verifier_fails(approach):
    motion = excerpt_motion("talos", 2.0)
    capped = limited_robot()
    checks = {}
    for name, robot in (("without", load_robot("talos")), ("with", capped)):
        spline, collision = solve(approach, robot, motion)
        # both checked against the limit: the result file records the capped robot's limits
        checks[name] = verify(Result.of_motion(capped, spline, motion, collision))
        if name == "with":
            exact = np.abs(second_differences(spline.control_points, spline.knot_period))
            assert exact.max() <= LIMIT * (1 + 1e-4)
    assert any("acceleration" in line for line in checks["without"].failures())
    assert checks["without"].summary()["worst_acceleration_ratio"] > 1.5
    assert checks["with"].passed, checks["with"].failures()
    assert "acceleration" in checks["with"].checked
    assert checks["with"].summary()["worst_acceleration_ratio"] <= 1.0 + 1e-4


def test_the_paper_filter_refuses_a_robot_with_an_acceleration_limit():
    motion = excerpt_motion("talos", 2.0)
    with pytest.raises(UserError, match="acceleration limit .* use filter.mode sweep"):
        filter_motion(motion.times, motion.angles, limited_robot(), None,
                      FilterSettings(mode="paper"))


def test_limits_come_from_the_config_the_overrides_and_must_be_positive():
    robot = load_robot("talos", overrides={"arm_left_1_joint": {"acceleration": 3.0}})
    assert robot.acceleration_limit[robot.joint_names.index("arm_left_1_joint")] == 3.0
    assert np.isinf(np.delete(robot.acceleration_limit,
                              robot.joint_names.index("arm_left_1_joint"))).all()
    both = load_robot("talos", acceleration=LIMIT,
                      overrides={"arm_left_1_joint": {"acceleration": 3.0}})
    assert sorted(set(both.acceleration_limit)) == [3.0, LIMIT]
    with pytest.raises(UserError, match="acceleration limit .* must be > 0"):
        load_robot("talos", overrides={"arm_left_1_joint": {"acceleration": -1.0}})
    with pytest.raises(UserError, match="limits.acceleration"):
        load_robot("talos", acceleration=0.0)


def test_the_result_file_keeps_the_limit_and_refuses_nonsense(tmp_path):
    motion = excerpt_motion("talos", 2.0)
    robot = load_robot("talos", overrides={"arm_left_1_joint": {"acceleration": 3.0}})
    spline, _ = solve("stream", robot, motion)
    path = tmp_path / "trajectory.npz"
    Result.of_motion(robot, spline, motion).save(path)
    loaded = Result.load(path)
    np.testing.assert_array_equal(loaded.acceleration_limits, robot.acceleration_limit)
    assert verify(loaded).summary()["per_joint"]["arm_left_2_joint"]["acceleration_ratio"] \
        is None
    for bad in (np.nan, -2.0, -np.inf):
        data = dict(np.load(path))
        data["acceleration_limit"] = np.where(np.isfinite(robot.acceleration_limit), bad,
                                              np.inf)
        np.savez(tmp_path / "bad.npz", **data)
        with pytest.raises(UserError, match="acceleration_limit"):
            Result.load(tmp_path / "bad.npz")
