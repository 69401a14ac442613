"""The real-time approach: streaming decomposition, online limits, commands, delays."""

from functools import cache

import numpy as np
import pinocchio as pin
import pytest

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.collision import Evaluator, default_model
from splinemotion.errors import UserError
from splinemotion.limits import online_checks, online_states
from splinemotion.realtime import (
    Stream,
    StreamSettings,
    knot_period,
    stream_motion,
)
from splinemotion.result import Result
from splinemotion.robot import load_robot
from splinemotion.verify import verify

FRAME = 1.0 / 120.0


def smooth_motion(rob, duration=2.0, amplitude=0.15):
    """Slow sines well inside the angle limits (no limit binds)."""
    times = np.arange(int(duration / FRAME) + 1) * FRAME
    middle = 0.5 * (rob.position_lower + rob.position_upper)
    phase = np.linspace(0, np.pi, rob.n_joints)
    angles = middle + amplitude * np.sin(2 * np.pi * 0.5 * times[:, None] + phase)
    return times, angles


@cache
def streamed(limiter: str, collision: bool = False):
    """The bundled excerpt streamed; verified with the capsule model in any case."""
    motion = excerpt_motion("talos")
    model = default_model("talos")
    stream, commands = stream_motion(robot("talos"), motion.times, motion.angles,
                                     StreamSettings(limiter=limiter),
                                     model if collision else None)
    result = Result.from_robot(robot("talos"), stream.spline, motion.times, motion.angles,
                               motion.hand_frames, motion.hand_positions, model)
    return stream, commands, verify(result, 1000.0)


def test_knot_period_snaps_to_whole_frames_only_when_close():
    assert knot_period(20.0, 1 / 120) == pytest.approx(6 / 120, abs=1e-15)
    assert knot_period(20.0, 0.0083333) == pytest.approx(6 * 0.0083333, abs=1e-15)
    assert knot_period(20.0, 1 / 30) == pytest.approx(0.05)  # 1.5 frames: interpolated
    assert knot_period(20.0) == pytest.approx(0.05)


def test_unlimited_stream_is_the_offline_redundant_decomposition():
    """Section 5.1 with nothing to limit: the same control points as Fig. 2's offline
    decomposition of the same samples (the stream ends at the last whole period)."""
    rob = load_robot("talos", velocity_scale=100.0, allow_looser=True)
    times, angles = smooth_motion(rob)
    stream, commands = stream_motion(rob, times, angles, StreamSettings(limiter="paper"))
    offline = bspline.decompose_redundant(times, angles, 20.0)
    np.testing.assert_allclose(stream.spline.control_points, offline.control_points,
                               atol=1e-12)
    assert stream.spline.start_time == times[0]
    assert stream.spline.end_time == pytest.approx(times[-1])


def test_commands_are_the_final_curve_on_the_drive_grid():
    rob = load_robot("talos", velocity_scale=100.0, allow_looser=True)
    times, angles = smooth_motion(rob, 1.0)
    settings = StreamSettings(limiter="paper", drive_rate=1000.0)
    stream, commands = stream_motion(rob, times, angles, settings)
    spline = stream.spline
    np.testing.assert_allclose(np.diff(commands.times), 1e-3, atol=1e-12)
    assert commands.times[0] == spline.start_time
    assert commands.times[-1] == pytest.approx(spline.end_time)
    for values, d in ((commands.angles, 0), (commands.velocities, 1),
                      (commands.accelerations, 2)):
        np.testing.assert_allclose(values, spline.evaluate(commands.times, d), atol=1e-9)


@pytest.mark.parametrize("decomposition, lag_periods, shift_periods",
                         [("redundant", 1, 0), ("two_redundant", 0, 1)])
def test_output_delay_is_measured(decomposition, lag_periods, shift_periods):
    """Fig. 9: a segment becomes final one control-point period after it ends (processing
    delay), on the input's time axis. Fig. 10: final as it ends, but the curve itself runs
    one period late (physical delay), found here as the best-fitting time shift."""
    rob = load_robot("talos", velocity_scale=100.0, allow_looser=True)
    times, angles = smooth_motion(rob, 3.0, amplitude=0.3)
    stream, commands = stream_motion(rob, times, angles,
                                     StreamSettings(limiter="paper", decomposition=decomposition))
    T = stream.knot_period
    lags = np.array(stream.status.segment_lags)
    np.testing.assert_allclose(lags, lag_periods * T, atol=1e-9)
    # every command waited at most (lag + one period) after its own time
    assert (commands.final_at - commands.times).max() <= (lag_periods + 1) * T + 1e-9
    inside = (times > 0.5) & (times < 2.5)
    shifts = np.arange(0, 2 * T + 1e-9, FRAME)
    errors = [np.abs(stream.spline.evaluate(times[inside] + s) - angles[inside]).mean()
              for s in shifts]
    assert shifts[int(np.argmin(errors))] == pytest.approx(shift_periods * T, abs=FRAME)


def test_paper_limiter_holds_angle_and_velocity_but_not_torque():
    _, _, check = streamed("paper")
    summary = check.summary()
    assert summary["worst_angle_excess"] <= 1e-9
    assert summary["worst_velocity_ratio"] <= 1.0 + 1e-9  # the hull: for all t
    assert summary["worst_torque_ratio"] > 1.2  # the clip asks more than Talos can give


def test_eq19_limits_torque_at_knots_but_breaks_the_angle_limit():
    """Section 5.2, Fig. 14: changing p2 for torque pushes it past the angle limit."""
    stream, _, check = streamed("eq19")
    paper = streamed("paper")[2].summary()
    assert check.summary()["worst_angle_excess"] > 1e-3
    assert stream.report()["control_point_angle_excess"] > 1e-3
    assert check.summary()["worst_torque_ratio"] < paper["worst_torque_ratio"]


def test_joint_limiter_holds_angle_velocity_and_torque_at_1khz():
    stream, _, check = streamed("joint")
    summary = check.summary()
    assert summary["worst_angle_excess"] <= 1e-9
    assert summary["worst_velocity_ratio"] <= 1.0 + 1e-9
    assert summary["worst_torque_ratio"] <= 1.01
    assert stream.status.relaxed == []


def test_joint_limiter_keeps_the_capsules_apart():
    without = min(c.min_clearance for c in streamed("joint")[2].capsules)
    stream, _, check = streamed("joint", collision=True)
    assert without < -0.05  # the clip collides with the capsule model
    assert min(c.min_clearance for c in check.capsules) >= -1e-3
    assert check.summary()["worst_torque_ratio"] <= 1.01
    assert stream.status.relaxed == []


def test_velocity_knots_mode_is_eq_3_and_leaves_the_mid_periods_open():
    """The paper's online velocity limit, eq. (3) on the newest point: it holds at every knot
    only; between knots the clip still goes over (why ``hull`` is the default)."""
    motion = excerpt_motion("talos")
    stream, _ = stream_motion(robot("talos"), motion.times, motion.angles,
                              StreamSettings(limiter="paper", velocity_check="knots"))
    points, T = stream.spline.control_points, stream.knot_period
    limit = robot("talos").velocity_limit
    assert (np.abs(bspline.knot_velocities(points, T)) <= limit * (1 + 1e-9)).all()
    assert (np.abs(bspline.peak_velocities(points, T)) / limit).max() > 1.005
    assert "knots" in stream.limiter.velocity.holds


@pytest.mark.parametrize("stride", [1, 2])
def test_torque_rows_are_the_linearized_inverse_dynamics(stride):
    """The joint limiter's rows vs finite differences of pinocchio.rnea (the oracle): the
    torques at every check, the slopes from the RNEA derivatives at every ``stride``-th
    check (with each check's own eq. 1 weights of the newest point)."""
    rob = robot("talos")
    stream = Stream(rob)
    stream.limiter.torque.online_derivative_stride = stride
    rng = np.random.default_rng(3)
    window = (0.5 * (rob.position_lower + rob.position_upper)
              + rng.normal(0.0, 0.05, (4, rob.n_joints)))
    rows = stream.limiter.torque.linearized(window, True)
    checks = online_checks(True, stream.limiter.torque.online_points, True, stream.knot_period)
    q, v, a = online_states(window, window[3], checks)
    n, J = q.shape

    def scaled_torque(state, weights, dx):
        wq, wv, wa = weights
        return pin.rnea(rob.model, rob.data, q[state] + wq * dx, v[state] + wv * dx,
                        a[state] + wa * dx) / rob.torque_limit

    h = 1e-6
    for i in range(n):
        serving = min((i // stride + 1) * stride, n) - 1
        weights = checks.newest[:, i]
        jacobian = np.column_stack([(scaled_torque(serving, weights, h * e)
                                     - scaled_torque(serving, weights, -h * e)) / (2 * h)
                                    for e in np.eye(J)])
        block = rows.A[i * J:(i + 1) * J]
        np.testing.assert_allclose(block, jacobian, atol=1e-6 * np.abs(jacobian).max())
        margin = stream.limiter.torque.online_margin
        np.testing.assert_allclose(block @ window[3] + margin - rows.upper[i * J:(i + 1) * J],
                                   scaled_torque(i, weights, 0.0), atol=1e-12)
    np.testing.assert_allclose(rows.upper - rows.lower, 2 * stream.limiter.torque.online_margin)


def test_secant_rows_are_exact_at_both_points_of_the_step():
    """Broyden's update: after a step x0 -> x1 the rows reproduce pinocchio.rnea at x1 and
    still at x0 (the secant condition), without new derivatives."""
    rob = robot("talos")
    stream = Stream(rob)
    rng = np.random.default_rng(5)
    window = (0.5 * (rob.position_lower + rob.position_upper)
              + rng.normal(0.0, 0.05, (4, rob.n_joints)))
    checks = online_checks(True, stream.limiter.torque.online_points, True, stream.knot_period)

    def scaled_torques(x):
        q, v, a = online_states(window, x, checks)
        return np.concatenate([pin.rnea(rob.model, rob.data, q[n], v[n], a[n])
                               for n in range(len(q))]) / np.tile(rob.torque_limit, len(q))

    x0 = window[3].copy()
    exact = stream.limiter.torque.linearized(window, True)
    x1 = x0 + rng.normal(0.0, 0.05, rob.n_joints)
    window[3] = x1
    secant = stream.limiter.torque.linearized(window, True, secant=True)
    margin = stream.limiter.torque.online_margin
    for x in (x0, x1):
        np.testing.assert_allclose(secant.A @ x + margin - secant.upper, scaled_torques(x),
                                   atol=1e-10)
    # the exact rows at x0 miss the torque at x1 (the update is needed)
    assert np.abs(exact.A @ x1 + margin - exact.upper - scaled_torques(x1)).max() > 1e-3


def test_online_checks_place_the_newest_point_by_eq_1():
    """The stopping continuation repeats x: its last check is x at rest."""
    checks = online_checks(True, 4, True, 0.05)
    window = np.arange(12.0).reshape(4, 3) ** 1.5
    q, v, a = online_states(window, window[3], checks)
    np.testing.assert_allclose(q[3], bspline.evaluate(window, 0.05, [0.05])[0], atol=1e-12)
    np.testing.assert_allclose(v[1], bspline.evaluate(window, 0.05, [0.025], 0, 1)[0])
    np.testing.assert_allclose([q[-1], v[-1], a[-1]], [window[3], 0 * window[3],
                                                       0 * window[3]], atol=1e-9)
    assert list(checks.segment) == [0] * 4 + [1] * 4 + [2] * 4


def test_clearance_gradients_match_finite_differences():
    rob = robot("talos")
    evaluator = Evaluator(rob, default_model("talos"))
    rng = np.random.default_rng(5)
    q = rng.uniform(0.5 * rob.position_lower, 0.5 * rob.position_upper)
    pairs = np.arange(0, len(evaluator.critical), 37)
    clear, gradient = evaluator.clearance_gradients(q, pairs)
    np.testing.assert_allclose(clear, evaluator.clearances(q, pairs)[0], atol=1e-12)
    h = 1e-6
    numeric = np.column_stack([(evaluator.clearances(q + h * e, pairs)[0]
                                - evaluator.clearances(q - h * e, pairs)[0]) / (2 * h)
                               for e in np.eye(rob.n_joints)])
    np.testing.assert_allclose(gradient, numeric, atol=1e-6)


def test_stream_rejects_bad_input_with_one_line_errors():
    rob = robot("talos")
    with pytest.raises(UserError, match="stream.limiter must be one of paper, eq19, joint"):
        Stream(rob, StreamSettings(limiter="fast"))
    stream = Stream(rob)
    with pytest.raises(UserError, match="controls 18 joints"):
        stream.push(0.0, np.zeros(3))
    stream.push(0.0, np.zeros(rob.n_joints))
    with pytest.raises(UserError, match="frame times must increase"):
        stream.push(0.0, np.zeros(rob.n_joints))
    with pytest.raises(UserError, match="non-finite"):
        stream.push(0.1, np.full(rob.n_joints, np.nan))
    with pytest.raises(UserError, match="at least one control-point period"):
        stream.finish()
