"""The banded interior point against independent solvers: DAQP on a convex QP, IPOPT (through
CasADi, dense) on a problem with a curved row."""

import warnings

import casadi as ca
import daqp
import numpy as np
import pytest

from splinemotion.banded import WIDTH, BandMatrix, Windows
from splinemotion.interior import Evaluation, InteriorSettings, solve


class WindowedProblem:
    """min sum |R_i P[k_i:k_i+4] - t_i|^2 s.t. box, |p[k+1] - p[k]| <= step_limit and,
    with ``ball``, |P[k:k+4]|^2 <= ball per window."""

    def __init__(self, seed: int, K: int = 24, J: int = 3, ball: float | None = None):
        rng = np.random.default_rng(seed)
        self.shape, self.ball = (K, J), ball
        self.lower, self.upper = np.full((K, J), -0.5), np.full((K, J), 0.6)
        self.first = np.arange(K - WIDTH + 1)
        n = len(self.first)
        self.residual_jacobian = rng.normal(size=(n, J, WIDTH, J))
        self.target = 2.0 * rng.normal(size=(n, J))
        self.step_first = np.minimum(np.arange(K - 1), K - WIDTH)
        self.step_jacobian = np.zeros((K - 1, J, WIDTH, J))
        shift = np.arange(K - 1) - self.step_first
        for j in range(J):
            self.step_jacobian[np.arange(K - 1), j, shift, j] = -1.0
            self.step_jacobian[np.arange(K - 1), j, shift + 1, j] = 1.0
        self.step_limit = 0.3

    def row_bounds(self):
        K, J = self.shape
        out = [(np.full((K - 1, J), -self.step_limit), np.full((K - 1, J), self.step_limit))]
        if self.ball is not None:
            n = len(self.first)
            out.append((np.full((n, 1), -np.inf), np.full((n, 1), self.ball)))
        return out

    def evaluate(self, x, derivatives):
        gather = self.first[:, None] + np.arange(WIDTH)
        residual = Windows(self.first, np.einsum("nrcj,ncj->nr", self.residual_jacobian,
                                                 x[gather]) - self.target,
                           self.residual_jacobian)
        steps = Windows(self.step_first,
                        np.einsum("nrcj,ncj->nr", self.step_jacobian,
                                  x[self.step_first[:, None] + np.arange(WIDTH)]),
                        self.step_jacobian, linear=True)
        rows = [steps]
        if self.ball is not None:
            rows.append(Windows(self.first, (x[gather] ** 2).sum(axis=(1, 2))[:, None],
                                2.0 * x[gather][:, None]))
        value = float((residual.value ** 2).sum())
        if not derivatives:
            return Evaluation(value, rows)
        hessian = BandMatrix(self.shape)
        hessian.add_gram(residual, np.full(residual.value.shape, 2.0))
        return Evaluation(value, rows, residual.transpose_apply(2.0 * residual.value,
                                                                self.shape), hessian)

    def dense_quadratic(self):
        """0.5 x' H x + f' x + const of the objective, dense (for DAQP)."""
        K, J = self.shape
        A = np.zeros((len(self.first) * J, K * J))
        for i, k in enumerate(self.first):
            A[i * J : (i + 1) * J, k * J : (k + WIDTH) * J] = (
                self.residual_jacobian[i].reshape(J, WIDTH * J))
        return 2.0 * A.T @ A, -2.0 * A.T @ self.target.ravel(), A


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_convex_qp_reaches_daqps_optimum(seed):
    problem = WindowedProblem(seed)
    result = solve(problem, np.zeros(problem.shape), InteriorSettings(tolerance=1e-9,
                                                                      feasibility=1e-9))
    assert result.success, result.status
    K, J = problem.shape
    H, f, _ = problem.dense_quadratic()
    D = np.zeros(((K - 1) * J, K * J))  # p[k+1] - p[k], joint by joint
    for k in range(K - 1):
        for j in range(J):
            D[k * J + j, k * J + j], D[k * J + j, (k + 1) * J + j] = -1.0, 1.0
    upper = np.concatenate([problem.upper.ravel(), np.full(len(D), problem.step_limit)])
    lower = np.concatenate([problem.lower.ravel(), np.full(len(D), -problem.step_limit)])
    x, _, flag, _ = daqp.solve(H, f, D, upper, lower, np.zeros(len(upper), np.int32))
    assert flag == 1
    constant = float(problem.target.ravel() @ problem.target.ravel())
    best = 0.5 * x @ H @ x + f @ x + constant
    assert result.objective == pytest.approx(best, rel=1e-7)
    # (the minimizer need not be unique: fewer residual rows than unknowns) within the limits
    assert (result.x >= problem.lower).all() and (result.x <= problem.upper).all()
    assert np.abs(np.diff(result.x, axis=0)).max() <= problem.step_limit + 1e-9
    assert result.violation <= 1e-9


def ipopt_optimum(problem: WindowedProblem, ball_lower: float, ball_upper: float,
                  center: float = 0.0) -> float:
    """IPOPT's objective (dense, through CasADi) on ``problem`` with its ball rows
    ``ball_lower <= |P[k:k+4] - center|^2 <= ball_upper``, curved."""
    K, J = problem.shape
    x = ca.SX.sym("x", K * J)
    P = ca.reshape(x, J, K).T
    H, f, _ = problem.dense_quadratic()
    objective = 0.5 * ca.dot(x, ca.mtimes(ca.DM(H), x)) + ca.dot(ca.DM(f), x) + float(
        problem.target.ravel() @ problem.target.ravel())
    steps = ca.vec((P[1:, :] - P[:-1, :]).T)
    balls = ca.vertcat(*[ca.sumsqr(P[k : k + WIDTH, :] - center) for k in problem.first])
    solver = ca.nlpsol("reference", "ipopt", {"x": x, "f": objective,
                                              "g": ca.vertcat(steps, balls)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10})
    n_steps, n_balls = (K - 1) * J, len(problem.first)
    out = solver(x0=np.zeros(K * J), lbx=problem.lower.ravel(), ubx=problem.upper.ravel(),
                 lbg=np.r_[np.full(n_steps, -0.3), np.full(n_balls, ball_lower)],
                 ubg=np.r_[np.full(n_steps, 0.3), np.full(n_balls, ball_upper)])
    assert solver.stats()["success"]
    return float(out["f"])


def test_curved_rows_reach_ipopts_optimum_from_an_infeasible_start():
    problem = WindowedProblem(4, K=16, ball=0.5)
    start = np.full(problem.shape, 0.55)  # every ball row violated (12 x 0.3025 > 0.5)
    # the rows' curvature is not in the Newton matrix: a linear tail, stopped at 1e-4
    result = solve(problem, start, InteriorSettings(tolerance=1e-4, feasibility=1e-7,
                                                    max_iter=1000, acceptable_decrease=0.0))
    assert result.success, result.status
    assert result.objective == pytest.approx(ipopt_optimum(problem, -np.inf, 0.5), rel=1e-6)
    assert result.violation <= 1e-8


class Exclusion(WindowedProblem):
    """The ball rows turned around, |P[k:k+4] - center|^2 >= radius (a clearance: a convex
    function bounded below), linearized at ``at`` (which ``relinearize`` moves)."""

    CENTER = 0.1

    def __init__(self, seed: int, radius: float, at: np.ndarray):
        super().__init__(seed, K=at.shape[0], J=at.shape[1], ball=radius)
        self.at = at.copy()

    def row_bounds(self):
        steps, (_, high) = super().row_bounds()
        return [steps, (np.full(high.shape, self.ball), np.full(high.shape, np.inf))]

    def relinearize(self, x):
        self.at = x.copy()

    def evaluate(self, x, derivatives):
        out = super().evaluate(x, derivatives)
        gap = self.at[self.first[:, None] + np.arange(WIDTH)] - self.CENTER
        curved = Windows(self.first, (gap**2).sum(axis=(1, 2))[:, None], 2.0 * gap[:, None])
        out.rows[1] = Windows(self.first, curved.value + curved.apply(x - self.at),
                              curved.jacobian, linear=True)
        return out


@pytest.mark.parametrize("seed", [0, 1])
def test_rows_moved_to_each_iterate_reach_the_curved_rows_optimum(seed):
    """Clearance-like rows linearized at a start inside the excluded ball and moved to every
    accepted iterate end where the curved rows do (IPOPT's optimum); left at the start they
    do not."""
    start = Exclusion.CENTER + 0.02 * np.random.default_rng(seed).normal(size=(16, 3))
    settings = InteriorSettings(tolerance=1e-6, feasibility=1e-8, acceptable_decrease=0.0)
    best = ipopt_optimum(WindowedProblem(seed, K=16), 0.3, np.inf, Exclusion.CENTER)
    moved = Exclusion(seed, 0.3, start)
    result = solve(moved, start, settings, relinearize=moved.relinearize)
    assert result.success, result.status
    assert result.objective == pytest.approx(best, rel=1e-7)
    assert result.violation <= 1e-8
    held = Exclusion(seed, 0.3, start)
    assert solve(held, start, settings).objective != pytest.approx(best, rel=1e-2)


def test_an_iteration_cap_is_not_success():
    problem = WindowedProblem(5)
    result = solve(problem, np.zeros(problem.shape), InteriorSettings(max_iter=2))
    assert result.status == "max_iter" and not result.success


def test_an_overflowing_newton_matrix_stops_as_diverged_without_warnings():
    problem = WindowedProblem(5)
    problem.step_jacobian *= 1e160  # the rows' Gram overflows float64 (1e320)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning reaches the user
        result = solve(problem, np.zeros(problem.shape))
    assert result.status == "diverged" and not result.success
    assert result.iterations == 1


def test_an_acceptable_stop_has_the_rows_within_their_bounds_and_the_optimum_near():
    """"acceptable" (IPOPT's Solved_To_Acceptable_Level): the objective has stopped moving,
    mu is small and the rows are within ``acceptable_feasibility`` of their bounds (their
    violation, not the slacks' gap to the rows' values, which a row's missing curvature
    leaves open in the tail)."""
    problem = WindowedProblem(4, K=16, ball=0.5)
    start = np.full(problem.shape, 0.55)
    settings = InteriorSettings(tolerance=1e-9, feasibility=1e-12, max_iter=1000,
                                acceptable_feasibility=1e-3, acceptable_decrease=1e-4)
    result = solve(problem, start, settings)
    assert result.status == "acceptable"
    assert result.violation <= settings.acceptable_feasibility
    assert result.objective == pytest.approx(ipopt_optimum(problem, -np.inf, 0.5), rel=1e-3)


class NanRows:
    """A box-bounded least squares whose rows evaluate to NaN everywhere."""

    shape = (6, 1)
    lower, upper = np.full((6, 1), -1.0), np.full((6, 1), 1.0)

    def row_bounds(self):
        return [(np.full((3, 1), -1.0), np.full((3, 1), 1.0))]

    def evaluate(self, x, derivatives):
        target = np.linspace(-2.0, 2.0, 6)[:, None]
        hessian = BandMatrix(self.shape)
        hessian.add_diagonal(np.full(self.shape, 2.0))
        rows = Windows(np.arange(3), np.full((3, 1), np.nan), per_joint=np.ones((3, WIDTH, 1)),
                       linear=True)
        return Evaluation(float(((x - target) ** 2).sum()), [rows],
                          2.0 * (x - target) if derivatives else None,
                          hessian if derivatives else None)


def test_rows_that_evaluate_to_nan_are_neither_success_nor_within_their_bounds():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        result = solve(NanRows(), np.zeros((6, 1)))
    assert not result.success
    assert not result.violation <= 0.0  # NaN: never read as within the bounds
