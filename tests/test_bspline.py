"""B-spline math against scipy.interpolate.BSpline, finite differences and closed forms."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.interpolate import BSpline

from splinemotion import bspline
from splinemotion.bspline import Spline
from splinemotion.errors import UserError


def scipy_curve(spline: Spline) -> BSpline:
    k = spline.control_points.shape[0]
    knots = spline.start_time + spline.knot_period * np.arange(-3, k + 1)
    return BSpline(knots, spline.control_points, 3)


@pytest.fixture
def curve():
    rng = np.random.default_rng(0)
    return Spline(rng.normal(size=(12, 4)), 0.05, 0.3)


def interior_times(spline, n=400, seed=1):
    """Times strictly inside segments (the jerk jumps at knots)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(0, spline.n_segments, n)
    return spline.start_time + (k + rng.uniform(0.01, 0.99, n)) * spline.knot_period


@pytest.mark.parametrize("derivative", [0, 1, 2, 3])
def test_evaluate_matches_scipy(curve, derivative):
    t = interior_times(curve)
    ref = scipy_curve(curve)(t, nu=derivative)
    scale = curve.knot_period ** -derivative
    assert np.abs(curve.evaluate(t, derivative) - ref).max() <= 1e-12 * max(1.0, scale)


def test_evaluate_at_knots_and_ends_matches_scipy(curve):
    t = curve.knot_times
    for d in range(3):
        assert np.allclose(curve.evaluate(t, d), scipy_curve(curve)(t, nu=d), atol=1e-10)


def test_state_weights_match_scipy(curve):
    """Angle, velocity and acceleration weights of one segment at once (the stream's drive
    samples): the segment's 4 control points weighted equal scipy's curve there."""
    u = np.linspace(0.0, 1.0, 11)
    weights = bspline.state_weights(u, curve.knot_period)  # (3, N, 4)
    segment = 5
    times = curve.start_time + (segment + u) * curve.knot_period
    for d in range(3):
        values = weights[d] @ curve.control_points[segment:segment + 4]
        ref = scipy_curve(curve)(times, nu=d)
        assert np.abs(values - ref).max() <= 1e-11 * curve.knot_period ** -d


def test_collocation_matrix_matches_evaluate(curve):
    t = interior_times(curve)
    for d in range(4):
        basis = bspline.collocation_matrix(t, curve.start_time, curve.knot_period,
                                           curve.control_points.shape[0], d)
        assert np.allclose(basis @ curve.control_points, curve.evaluate(t, d), atol=1e-9)


def test_derivatives_match_finite_differences(curve):
    t = interior_times(curve, 200)
    h = 1e-6
    for d in range(3):
        fd = (curve.evaluate(t + h, d) - curve.evaluate(t - h, d)) / (2 * h)
        assert np.allclose(curve.evaluate(t, d + 1), fd, rtol=1e-5, atol=1e-2)


def test_knot_closed_forms(curve):
    p, T = curve.control_points, curve.knot_period
    t = curve.knot_times
    assert np.allclose(bspline.knot_angles(p), curve.evaluate(t, 0), atol=1e-12)
    assert np.allclose(bspline.knot_velocities(p, T), curve.evaluate(t, 1), atol=1e-10)
    assert np.allclose(bspline.knot_accelerations(p, T), curve.evaluate(t, 2), atol=1e-8)
    mid = curve.start_time + (np.arange(curve.n_segments) + 0.5) * T
    assert np.allclose(bspline.mid_velocities(p, T), curve.evaluate(mid, 1), atol=1e-10)


def test_peak_velocity_is_the_dense_maximum(curve):
    peaks = bspline.peak_velocities(curve.control_points, curve.knot_period)
    u = np.linspace(0, 1, 20001)
    for k in range(curve.n_segments):
        v = curve.evaluate(curve.start_time + (k + u) * curve.knot_period, 1)
        dense = v[np.abs(v).argmax(axis=0), np.arange(v.shape[1])]
        assert np.allclose(peaks[k], dense, rtol=1e-6, atol=1e-9)


def test_peak_velocity_degenerate_denominator():
    # a quadratic trajectory: constant acceleration, the eq. (5) denominator is exactly zero
    t = np.arange(-1, 7) * 0.1
    p = (t**2)[:, None]
    curve = Spline(p, 0.1)
    peaks = bspline.peak_velocities(p, 0.1)
    assert np.all(np.isfinite(peaks))
    ends = curve.evaluate(curve.start_time + 0.1 * np.arange(1, curve.n_segments + 1), 1)
    assert np.allclose(peaks, ends)


def test_derivative_control_points_bound_velocity_everywhere(curve):
    bound = np.abs(bspline.derivative_control_points(curve.control_points, curve.knot_period))
    t = np.linspace(curve.start_time, curve.end_time, 5001)
    assert np.all(np.abs(curve.evaluate(t, 1)) <= bound.max(axis=0) + 1e-12)


def test_subdivide_preserves_curve(curve):
    fine = bspline.subdivide(curve)
    assert fine.control_points.shape[0] == 2 * curve.control_points.shape[0] - 3
    assert fine.knot_period == curve.knot_period / 2
    t = np.linspace(curve.start_time, curve.end_time, 1001)
    for d in range(3):
        assert np.allclose(fine.evaluate(t, d), curve.evaluate(t, d), atol=1e-9)
    twice = bspline.subdivide(fine)
    assert np.abs(twice.evaluate(t) - curve.evaluate(t)).max() < 1e-12


def sine_data(rate=120.0, duration=2.0):
    t = np.arange(0, duration + 1e-9, 1 / rate)
    return t, np.column_stack([np.sin(2 * np.pi * 0.7 * t), 0.5 * np.cos(2 * np.pi * 1.3 * t) + t])


def test_redundant_decomposition_hits_ends_conventional_misses():
    t, theta = sine_data()
    redundant = bspline.decompose_redundant(t, theta, 20)
    conventional = bspline.decompose_conventional(t, theta, 20)
    assert redundant.start_time == t[0] and np.isclose(redundant.end_time, t[-1])
    assert np.allclose(redundant.evaluate(t[[0, -1]]), theta[[0, -1]], atol=1e-12)
    end_red = bspline.tracking_error(redundant, t, theta)[[0, -1]].max()
    end_conv = bspline.tracking_error(conventional, t, theta)[[0, -1]].max()
    assert end_conv > 10 * end_red


def test_least_squares_is_optimal():
    t, theta = sine_data()
    fit = bspline.fit_least_squares(t, theta, 10)
    rss = (bspline.tracking_error(fit, t, theta) ** 2).sum()
    rng = np.random.default_rng(3)
    for _ in range(5):
        other = Spline(fit.control_points + 1e-2 * rng.normal(size=fit.control_points.shape),
                       fit.knot_period, fit.start_time)
        assert (bspline.tracking_error(other, t, theta) ** 2).sum() > rss


def test_choose_rate_meets_threshold_and_is_minimal():
    t, theta = sine_data()
    rate = bspline.choose_rate(t, theta, 1e-2)
    def worst(r):
        return bspline.tracking_error(bspline.decompose_redundant(t, theta, r), t, theta).max()

    assert worst(rate) <= 1e-2 < worst(rate - 1)
    per_joint = bspline.choose_rate(t, theta, 1e-2, per_joint=True)
    assert per_joint.shape == (2,) and per_joint.max() == rate


def test_choose_rate_impossible_threshold_is_a_user_error():
    t, theta = sine_data()
    with pytest.raises(UserError, match=r"no control-point rate up to 10/s keeps the "
                       r"redundant decomposition within 0.0 rad for joint\(s\) 0, 1"):
        bspline.choose_rate(t, theta, 0.0, maximum=10)


points = arrays(np.float64, st.tuples(st.integers(4, 15), st.integers(1, 3)),
                elements=st.floats(-10, 10))


@settings(max_examples=60, deadline=None)
@given(points, st.floats(0.01, 1.0))
def test_property_convex_hull_and_subdivision(p, period):
    curve = Spline(p, period)
    t = np.linspace(0, curve.end_time, 257)
    q = curve.evaluate(t)
    for k in range(curve.n_segments):  # each segment lies in the hull of its 4 control points
        seg = (t >= k * period) & (t <= (k + 1) * period)
        assert np.all(q[seg] <= p[k : k + 4].max(axis=0) + 1e-9)
        assert np.all(q[seg] >= p[k : k + 4].min(axis=0) - 1e-9)
    fine = bspline.subdivide(curve)
    assert np.allclose(fine.evaluate(t), q, atol=1e-9)
    assert np.allclose(scipy_curve(curve)(t), q, atol=1e-9)
