"""The horizon limiter: plans that come to rest, checked whole, on real Talos dynamics."""

from functools import cache

import numpy as np
import pytest

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.collision import default_model
from splinemotion.errors import UserError
from splinemotion.horizon import Horizon
from splinemotion.limits import TorqueLimit
from splinemotion.limits.angle import AngleLimit
from splinemotion.realtime import Stream, StreamSettings, stream_motion
from splinemotion.result import Result
from splinemotion.robot import load_robot
from splinemotion.verify import hand_errors, verify

#: 1.5 s of CMU 05_10 on Talos at its real limits: the arms swing up faster than the
#: shoulders' torque lets the joint limiter follow while ready to stop within two periods
CLIP, SECONDS = "cmu_05_10", 1.5


@cache
def streamed(limiter: str, latency: float = 0.0, collision: bool = True):
    motion = excerpt_motion("talos", SECONDS, mode="feasible", clip=CLIP)
    model = default_model("talos")
    stream, commands = stream_motion(robot("talos"), motion.times, motion.angles,
                                     StreamSettings(limiter=limiter, latency=latency),
                                     model if collision else None)
    result = Result.from_robot(robot("talos"), stream.spline, motion.times, motion.angles,
                               motion.hand_frames, motion.hand_positions, model)
    return stream, commands, result


def worst_hand(result: Result) -> float:
    return max(e["rms"] for e in hand_errors(result).values())


def test_horizon_stream_keeps_every_limit_at_1khz_and_ends_at_rest():
    stream, commands, result = streamed("horizon", 0.2)
    summary = verify(result, 1000.0).summary()
    assert summary["worst_angle_excess"] <= 1e-9
    assert summary["worst_velocity_ratio"] <= 1.0 + 1e-9
    assert summary["worst_torque_ratio"] <= 1.01
    assert min(c.min_clearance for c in verify(result, 1000.0).capsules) >= -1e-3
    assert stream.status.relaxed == []
    # the curve ends on its last plan, at rest: velocity and acceleration zero at the end
    end = stream.spline.end_time
    assert np.abs(stream.spline.evaluate(np.array([end]), 1)).max() <= 1e-9
    assert np.abs(stream.spline.evaluate(np.array([end]), 2)).max() <= 1e-9
    np.testing.assert_allclose(commands.velocities[-1], 0.0, atol=1e-9)


def test_horizon_tracks_the_hands_closer_than_the_joint_limiter_where_torque_binds():
    joint = worst_hand(streamed("joint")[2])
    horizon = worst_hand(streamed("horizon", 0.2)[2])
    assert joint > 0.3  # the joint limiter: the arms left behind (m)
    assert horizon < 0.75 * joint


def test_every_point_sent_has_a_checked_plan_to_rest():
    """Recursive feasibility: after every step the kept plan passes the checks from the
    point just sent, whether the new plan passed or the previous plan's point was taken."""
    motion = excerpt_motion("talos", 1.0, mode="feasible", clip=CLIP)
    rob = load_robot("talos", torque_scale=0.5)  # more steps where a new plan fails
    stream = Stream(rob, StreamSettings(limiter="horizon", latency=0.1))
    horizon = stream.limiter.horizon
    checked = 0
    for t, q in zip(motion.times, motion.angles):
        before = len(stream._points)
        stream.push(t, q)
        if len(stream._points) > max(before, 3) and horizon.plan is not None:
            window = np.array(stream._points[-4:])
            assert horizon.passes(window, horizon.plan)
            checked += 1
    assert checked >= 15


def test_a_plan_that_fails_its_check_sends_the_previous_plans_next_point():
    """With the torque limit lowered under the new plan (a real limit on the same robot),
    the newest point is the previous plan's next one and the continuation its rest."""
    rob = robot("talos")
    T = 0.05
    torque = TorqueLimit(rob, T, AngleLimit(rob.position_lower, rob.position_upper),
                         online_points=5)
    horizon = Horizon(rob, T, future=2, stop=4, torque=torque)
    middle = 0.5 * (rob.position_lower + rob.position_upper)
    window = np.vstack([middle, middle, middle, middle + 0.02])
    assert horizon.next_point(window, np.vstack([middle + 0.04, middle + 0.06]))
    previous = horizon.plan.copy()
    weak = load_robot("talos", torque_scale=0.01)  # not even gravity fits
    horizon.torque = TorqueLimit(weak, T, torque.angle, online_points=5)
    window = np.vstack([window[1:], middle + 0.5])
    assert not horizon.next_point(window, np.zeros((0, rob.n_joints)))
    np.testing.assert_array_equal(window[3], previous[0])
    np.testing.assert_array_equal(horizon.plan, previous[1:])


def test_latency_delays_the_commands_not_the_curve():
    """Nothing to limit: each point is its sample, as in Fig. 9's decomposition, on the
    input's time axis; with 0.2 s held back each segment is final 4 periods later than
    Fig. 9's one period."""
    rob = load_robot("talos", velocity_scale=100.0, allow_looser=True)
    times = np.arange(241) / 120.0
    angles = 0.5 * (rob.position_lower + rob.position_upper) \
        + 0.1 * np.sin(np.pi * times[:, None] + np.linspace(0, 3, rob.n_joints))
    stream, commands = stream_motion(rob, times, angles,
                                     StreamSettings(limiter="horizon", latency=0.2,
                                                    torque=False))
    T = stream.knot_period
    lags = np.array(stream.status.segment_lags)
    np.testing.assert_allclose(np.median(lags), 5 * T, atol=1e-9)
    assert (commands.final_at - commands.times).max() <= 6 * T + 1e-9
    offline = bspline.decompose_redundant(times, angles, 20.0)
    assert stream.spline.start_time == offline.start_time
    sent = len(offline.control_points) - 1  # (the offline curve's closing point: not sent)
    np.testing.assert_allclose(stream.spline.control_points[:sent],
                               offline.control_points[:sent], atol=1e-12)
    # one limiter step per sample after the first (the plan appended at the end is none)
    assert len(stream.status.step_seconds) == len(offline.control_points) - 3
    # then the last point's plan to rest
    np.testing.assert_allclose(stream.spline.control_points[-3:],
                               stream.spline.control_points[-1:].repeat(3, axis=0))


@pytest.mark.parametrize("settings, message", [
    (dict(limiter="joint", latency=0.2), "stream.latency (0.2 s) is for the horizon"),
    (dict(limiter="horizon", latency=-0.1), "stream.latency must be a finite number"),
    (dict(limiter="horizon", latency=float("nan")), "stream.latency must be a finite number"),
    (dict(limiter="horizon", horizon_stop=float("inf")),
     "stream.horizon_stop must be a finite number"),
    (dict(limiter="horizon", velocity_check="knots"), "stream.velocity_check 'knots': the"),
])
def test_horizon_settings_are_checked(settings, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Stream(robot("talos"), StreamSettings(**settings))
