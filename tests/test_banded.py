"""Band matrices of windows against dense numpy."""

import numpy as np
import pytest

from splinemotion.banded import WIDTH, BandMatrix, Windows


def random_windows(rng, K, J, n, r):
    first = rng.integers(0, K - WIDTH + 1, size=n)
    return Windows(first, rng.normal(size=(n, r)), rng.normal(size=(n, r, WIDTH, J)))


def dense_jacobian(windows, K, J):
    """Each row's full (K J) Jacobian, built entry by entry."""
    n, r = windows.value.shape
    out = np.zeros((n * r, K * J))
    for i in range(n):
        for row in range(r):
            for c in range(WIDTH):
                out[i * r + row, (windows.first[i] + c) * J : (windows.first[i] + c + 1) * J] = (
                    windows.jacobian[i, row, c])
    return out


def test_gram_matches_dense_and_repeated_windows_add_up():
    rng = np.random.default_rng(1)
    K, J = 9, 3
    windows = random_windows(rng, K, J, 14, 2)  # several windows share a start
    weights = rng.uniform(0.1, 2.0, size=(14, 2))
    matrix = BandMatrix((K, J))
    matrix.add_gram(windows, weights)
    matrix.add_diagonal(np.arange(K * J, dtype=float))
    A = dense_jacobian(windows, K, J)
    expected = A.T @ np.diag(weights.ravel()) @ A + np.diag(np.arange(K * J, dtype=float))
    np.testing.assert_allclose(matrix.dense(), expected, atol=1e-12)


def test_factor_solves_like_numpy():
    rng = np.random.default_rng(2)
    K, J = 12, 4
    matrix = BandMatrix((K, J))
    matrix.add_gram(random_windows(rng, K, J, 30, 3), np.ones((30, 3)))
    matrix.add_diagonal(np.full((K, J), 0.5))
    rhs = rng.normal(size=(K, J))
    solution = matrix.factor().solve(rhs)
    np.testing.assert_allclose(matrix.dense() @ solution.ravel(), rhs.ravel(), atol=1e-9)


def test_joints_no_term_couples_are_factored_apart():
    """Rows that each move one joint (velocity-like) and a diagonal: the joint-major factor
    (half-bandwidth 3) solves like numpy; one coupling entry sends it to the full band."""
    rng = np.random.default_rng(5)
    K, J = 11, 3
    first = rng.integers(0, K - WIDTH + 1, size=25)
    matrix = BandMatrix((K, J))
    matrix.add_gram(Windows(first, np.zeros((25, J)), per_joint=rng.normal(size=(25, WIDTH, J))),
                    rng.uniform(0.5, 2.0, size=(25, J)))
    matrix.add_diagonal(rng.uniform(0.1, 1.0, size=(K, J)))
    rhs = rng.normal(size=(K, J))
    factor = matrix.factor()
    assert factor.joint_major
    np.testing.assert_allclose(matrix.dense() @ factor.solve(rhs).ravel(), rhs.ravel(),
                               atol=1e-10)
    matrix.add_gram(random_windows(rng, K, J, 1, 1), np.ones((1, 1)))  # couples joints
    factor = matrix.factor()
    assert not factor.joint_major
    np.testing.assert_allclose(matrix.dense() @ factor.solve(rhs).ravel(), rhs.ravel(),
                               atol=1e-10)


def test_apply_and_transpose_match_the_dense_jacobian():
    rng = np.random.default_rng(3)
    K, J = 8, 2
    windows = random_windows(rng, K, J, 10, 3)
    A = dense_jacobian(windows, K, J)
    step, weights = rng.normal(size=(K, J)), rng.normal(size=(10, 3))
    np.testing.assert_allclose(windows.apply(step).ravel(), A @ step.ravel(), atol=1e-12)
    np.testing.assert_allclose(windows.transpose_apply(weights, (K, J)).ravel(),
                               A.T @ weights.ravel(), atol=1e-12)


@pytest.mark.parametrize("rows", [1, 4])
@pytest.mark.parametrize("starts", ["shared", "mostly distinct"])
def test_rows_of_one_posture_match_the_dense_jacobian(rows, starts):
    """Contact- and hand-like windows (the rows of the posture sum_c w_c p[first + c], many
    on the same start (the Gram stacked per start) or fewer than two per start (one product
    per window)): the Gram, the product and its transpose equal the dense matrix's, with
    each row's Jacobian w_c G on control point first + c."""
    rng = np.random.default_rng(4)
    K, J = 10, 3
    if starts == "shared":
        n = 40
        first = rng.integers(0, K - WIDTH + 1, size=n)
    else:  # 7 starts, one of them twice
        first = np.r_[rng.permutation(K - WIDTH + 1), 2]
        n = len(first)
    w, G = rng.uniform(0.0, 1.0, size=(n, WIDTH)), rng.normal(size=(n, rows, J))
    windows = Windows(first, rng.normal(size=(n, rows)), posture=(w, G))
    full = Windows(first, windows.value, np.array(
        [[[w[i, c] * G[i, row] for c in range(WIDTH)] for row in range(rows)]
         for i in range(n)]))
    A = dense_jacobian(full, K, J)
    weights = rng.uniform(0.0, 3.0, size=(n, rows))
    matrix = BandMatrix((K, J))
    matrix.add_gram(windows, weights)
    np.testing.assert_allclose(matrix.dense(), A.T @ np.diag(weights.ravel()) @ A,
                               atol=1e-12)
    step = rng.normal(size=(K, J))
    np.testing.assert_allclose(windows.apply(step).ravel(), A @ step.ravel(), atol=1e-12)
    np.testing.assert_allclose(windows.transpose_apply(weights, (K, J)).ravel(),
                               A.T @ weights.ravel(), atol=1e-12)
    np.testing.assert_allclose(windows.dense_jacobian(), full.jacobian, atol=0)
