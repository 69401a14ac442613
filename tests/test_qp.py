"""The limiter QP: hard box, weighted soft rows, and the row that gives."""

import numpy as np
import pytest

from splinemotion.limiter import COLLISION_SLACK_WEIGHT, TORQUE_SLACK_WEIGHT
from splinemotion.limits import Rows
from splinemotion.qp import nearest_point, solve


def test_joint_limiter_qp_relaxes_the_lighter_limit_and_says_where():
    box = Rows(None, np.full(2, -2.0), np.full(2, 2.0), [])
    target = np.array([1.0, 1.0])
    # feasible: the projection of the target on x0 + x1 <= 0, nothing relaxed
    half = Rows(np.array([[1.0, 1.0]]), np.array([-np.inf]), np.array([0.0]), ["j"])
    x, _, relaxed = nearest_point(target, box, [("torque", half, TORQUE_SLACK_WEIGHT)])
    np.testing.assert_allclose(x, [0.0, 0.0], atol=1e-5)
    assert relaxed is None
    # x0 <= -1 (torque) against x0 >= 1 (collision, 100 x heavier): the torque row gives
    torque = Rows(np.array([[1.0, 0.0]]), np.array([-np.inf]), np.array([-1.0]), ["arm"])
    clear = Rows(np.array([[1.0, 0.0]]), np.array([1.0]), np.array([np.inf]), ["pair"])
    x, _, relaxed = nearest_point(target, box, [("torque", torque, TORQUE_SLACK_WEIGHT),
                                         ("collision", clear, COLLISION_SLACK_WEIGHT)])
    # min (x0 - 1)^2/2 + w_t (x0 + 1)^2/2 + w_c (x0 - 1)^2/2
    w_t, w_c = TORQUE_SLACK_WEIGHT, COLLISION_SLACK_WEIGHT
    x0 = (1.0 + w_c - w_t) / (1.0 + w_t + w_c)
    np.testing.assert_allclose(x, [x0, 1.0], atol=1e-6)
    assert relaxed["limit"] == "torque" and relaxed["where"] == "arm"
    assert relaxed["relaxed_by"] == pytest.approx(x0 + 1.0, abs=1e-6)


def test_solve_with_a_hessian_matches_the_closed_form_least_squares():
    # min |M x - b|^2 within a box that does not bind = M^+ b; a binding box row moves it
    rng = np.random.default_rng(3)
    M, b = rng.normal(size=(7, 3)), rng.normal(size=7)
    box = Rows(None, np.full(3, -10.0), np.full(3, 10.0), [])
    none = Rows(np.zeros((0, 3)), np.zeros(0), np.zeros(0), [])
    x, _, relaxed = solve(M.T @ M, -M.T @ b, box, [("rows", none, 1.0)])
    np.testing.assert_allclose(x, np.linalg.lstsq(M, b, rcond=None)[0], atol=1e-8)
    assert relaxed is None
    cap = np.linalg.lstsq(M, b, rcond=None)[0][0] - 0.5
    box = Rows(None, np.array([-10.0, -10, -10]), np.array([cap, 10, 10]), [])
    x, _, _ = solve(M.T @ M, -M.T @ b, box, [("rows", none, 1.0)])
    # the bound binds: x0 = cap, the rest is the least squares of the other two columns
    rest = np.linalg.lstsq(M[:, 1:], b - M[:, 0] * cap, rcond=None)[0]
    np.testing.assert_allclose(x, [cap, *rest], atol=1e-8)


def test_the_box_alone_is_the_clipped_target():
    """No soft row (the guide's QPs): the nearest point is the target clipped to the box,
    the active set says which bound holds each clipped coordinate."""
    box = Rows(None, np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 0.5]), [])
    empty = Rows(np.zeros((0, 3)), np.zeros(0), np.zeros(0), [])
    x, active, relaxed = nearest_point(np.array([2.0, -3.0, 0.2]), box,
                                       [("collision", empty, COLLISION_SLACK_WEIGHT)])
    np.testing.assert_allclose(x, [1.0, -1.0, 0.2], atol=1e-9)
    np.testing.assert_array_equal(active["box"], [1, -1, 0])
    assert relaxed is None and len(active["collision"]) == 0
