"""A primal-dual interior-point method for problems on a B-spline's control points whose
terms are windows of 4 consecutive control points (``banded``).

The problem: minimize f(x) over the control points x (K, J) subject to box bounds
``lower <= x <= upper`` (equal bounds hold a control point) and rows
``row_lower <= g(x) <= row_upper``, each a window. As in IPOPT, each row has a slack s
(g(x) = s, s within the row's bounds), the box and the slacks are kept strictly inside by
a log barrier, and each iteration takes the Newton step of the perturbed KKT conditions
with the slacks and multipliers eliminated:

    (H + A' Sigma A) dx = -(grad f - A' y) + A' (centring terms) - A' Sigma (g - s)

H the problem's positive semidefinite Hessian of f (Gauss-Newton; the rows' own curvature
is left out: a damped BFGS of it per window, tried, made the CMU solves slower), A the
rows' Jacobian, Sigma = Z/S:
a band matrix, factored by the banded Cholesky. The barrier parameter is held until its
barrier problem is solved, then decreased (IPOPT's monotone strategy); the step is
backtracked on the l1 merit f - mu sum(log slacks) + nu |g(x) - s|_1, nu above the
multipliers so that the step descends it. The iterates need not satisfy the rows (a start
outside them is fine); a solve is ``"solved"`` only when the dual residual, the
complementarity and the rows' violation are all within the tolerances. A problem whose rows
are linearizations of curved ones can move their point to each accepted iterate
(``relinearize``): the slacks and multipliers carry on, so the solve stays one solve (a
restart from each re-linearized point's optimum, warm or cold, cost 2-4x the iterations on
the CMU motions: bench/README.md). That suits rows like clearances, convex functions bounded
below, whose linearization lies inside what the rows allow; rows bounded above by a convex
function can cycle that way (the linearization lets each step overshoot).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from splinemotion.banded import BandMatrix, Factor, Windows

KAPPA_DUAL = 1e10  # duals kept within [mu / (kappa s), kappa mu / s] (IPOPT's kappa_Sigma)


@dataclass
class Evaluation:
    """f, its gradient (K, J) and Gauss-Newton Hessian (read only: the method copies it),
    and the rows (one ``Windows`` per group, in a fixed order); the derivatives are None
    when not asked for."""

    objective: float
    rows: list[Windows]
    gradient: np.ndarray | None = None
    hessian: BandMatrix | None = None


class BandedProblem(Protocol):
    """What the method needs of a problem."""

    shape: tuple[int, int]  # (K, J)
    lower: np.ndarray  # (K, J) box bounds; lower == upper holds a control point
    upper: np.ndarray

    def row_bounds(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per row group, (lower, upper) (n, r), infinite where a side is absent."""
        ...

    def evaluate(self, x: np.ndarray, derivatives: bool) -> Evaluation: ...


@dataclass
class InteriorSettings:
    tolerance: float = 1e-6  # dual residual at which it stops (objective units)
    complementarity: float = 1e-7  # mean complementarity at which it stops (the barrier
    # parameter's floor is a tenth of it)
    feasibility: float = 1e-4  # largest row residual |g(x) - s| it accepts (row units:
    # a share of a velocity or torque limit, cm of clearance)
    max_iter: int = 300
    # "acceptable" (IPOPT's Solved_To_Acceptable_Level): the rows within this of their
    # bounds, mu below this, and the objective down by less than this share over the last
    # acceptable_window iterations: the linear tail the rows' missing curvature leaves
    # (acceptable_decrease 0: never)
    acceptable_feasibility: float = 1e-3
    acceptable_complementarity: float = 1e-5
    acceptable_decrease: float = 1e-4
    acceptable_window: int = 10
    mu_init: float = 1e-1  # barrier parameter at the start
    box_push: float = 1e-2  # share of a bound's range the start is pushed inside it
    fraction: float = 0.995  # fraction to the boundary
    max_backtracks: int = 30
    # largest change of a control point a first trial step makes at the start (x's units:
    # rad): the rows' linearization holds that far; doubled after an accepted first trial,
    # else what the line search accepted, never below this (a bound that followed the line
    # search down held the tail of CMU motions to a tenth of the Newton step: 10 s of motion
    # at the real limits 86 iterations at the rate where 38 reach the same optimum,
    # bench/README.md)
    max_step: float = 0.1
    # "mehrotra": predictor-corrector; "monotone": mu held until its barrier problem is
    # solved, then decreased (IPOPT's default)
    mu_strategy: str = "mehrotra"


@dataclass
class Progress:
    """Where a solve stands after an iteration (the errors are those it started from)."""

    iteration: int
    objective: float
    violation: float  # largest row excess past its bounds (row units)
    dual_residual: float
    complementarity: float
    elapsed_s: float


@dataclass
class InteriorResult:
    x: np.ndarray
    status: str  # "solved", "acceptable", "max_iter", "stalled" or "diverged"
    iterations: int
    objective: float
    violation: float  # largest row violation past its bounds at x (row units)
    timings: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status in ("solved", "acceptable")


def _fraction_to_boundary(value: np.ndarray, change: np.ndarray, fraction: float) -> float:
    shrinking = change < 0
    if not shrinking.any():
        return 1.0
    return float(min(1.0, fraction * np.min(-value[shrinking] / change[shrinking])))


class _Sides:
    """Lower and upper bounds of a vector, the sides that exist, and the vector's
    distances to them (1 where a side is absent)."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray):
        self.has_lower, self.has_upper = np.isfinite(lower), np.isfinite(upper)
        self.lower = np.where(self.has_lower, lower, 0.0)
        self.upper = np.where(self.has_upper, upper, 0.0)
        self.count = int(self.has_lower.sum() + self.has_upper.sum())

    def slacks(self, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (np.where(self.has_lower, value - self.lower, 1.0),
                np.where(self.has_upper, self.upper - value, 1.0))

    def push_inside(self, value: np.ndarray, push: np.ndarray) -> np.ndarray:
        """``value`` moved at least ``push`` inside each side (the middle if too narrow)."""
        both = self.has_lower & self.has_upper
        room = np.where(both, np.minimum(push, 0.5 * (self.upper - self.lower)), push)
        value = np.where(self.has_lower, np.maximum(value, self.lower + room), value)
        return np.where(self.has_upper, np.minimum(value, self.upper - room), value)

    def inside(self, value: np.ndarray) -> bool:
        low, high = self.slacks(value)
        return bool((low > 0).all() and (high > 0).all())

    def log_barrier(self, value: np.ndarray) -> float:
        low, high = self.slacks(value)
        return float(np.log(low[self.has_lower]).sum() + np.log(high[self.has_upper]).sum())


class _Layout:
    """The row groups' shapes: flattening, splitting, and the stacked Jacobian's products."""

    def __init__(self, shape: tuple[int, int], bounds: list[tuple[np.ndarray, np.ndarray]]):
        self.shape, self.shapes = shape, [b[0].shape for b in bounds]
        self.cuts = np.cumsum([b[0].size for b in bounds])[:-1]

    @staticmethod
    def flat(parts: list[np.ndarray]) -> np.ndarray:
        return np.concatenate([p.ravel() for p in parts] or [np.zeros(0)])

    def split(self, values: np.ndarray) -> list[np.ndarray]:
        return [part.reshape(shape) for part, shape in zip(np.split(values, self.cuts),
                                                            self.shapes)]

    def apply(self, windows: list[Windows], step: np.ndarray) -> np.ndarray:
        return self.flat([w.apply(step) for w in windows])

    def transpose_apply(self, windows: list[Windows], weights: np.ndarray) -> np.ndarray:
        out = np.zeros(self.shape)
        for w, part in zip(windows, self.split(weights)):
            if part.size:
                out += w.transpose_apply(part, self.shape)
        return out


@dataclass
class _Newton:
    """One iteration's factored Newton matrix and the terms of its right-hand sides."""

    factor: Factor
    layout: _Layout
    rows: list[Windows]
    residual: np.ndarray  # the dual residual (K, J)
    sides: list[np.ndarray]  # the slacks of the rows' and the box's lower and upper sides
    z: list[np.ndarray]  # their multipliers
    has: list[np.ndarray]  # which sides exist
    sigma_rows: np.ndarray  # z / s of the rows, both sides
    fixed: np.ndarray  # the held control points

    def direction(self, c: list[np.ndarray], gap: np.ndarray):
        """The step for complementarity targets ``c`` (per side: target - s z) and row
        residual ``gap`` (g - s): dx, the slacks' step, the sides' changes and the duals'
        changes."""
        sides, layout = self.sides, self.layout
        rhs = (-self.residual + layout.transpose_apply(
            self.rows, c[0] / sides[0] - c[1] / sides[1] - self.sigma_rows * gap)
            + c[2] / sides[2] - c[3] / sides[3])
        rhs[self.fixed] = 0.0
        dx = self.factor.solve(rhs)
        dx[self.fixed] = 0.0
        ds = layout.apply(self.rows, dx) + gap
        has = self.has
        steps = [ds * has[0], -ds * has[1], dx * has[2], -dx * has[3]]
        return dx, ds, steps, [(ci - zi * d) / v for ci, zi, d, v in
                               zip(c, self.z, steps, sides)]


def solve(problem: BandedProblem, start: np.ndarray, settings: InteriorSettings | None = None,
          progress: Callable[[Progress], None] | None = None,
          relinearize: Callable[[np.ndarray], object] | None = None) -> InteriorResult:
    """Minimize from ``start`` (K, J). ``progress`` is called after every iteration;
    ``relinearize`` with each accepted iterate (K, J) before the problem is evaluated there
    (the problem may move its linearized rows' point to it)."""
    s = settings or InteriorSettings()
    began = time.perf_counter()
    timings = {"evaluations_s": 0.0, "assembly_s": 0.0, "factor_solve_s": 0.0}
    shape = problem.shape
    lower, upper = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
    fixed = lower >= upper
    box = _Sides(np.where(fixed, -np.inf, lower), np.where(fixed, np.inf, upper))
    span = np.where(np.isfinite(upper - lower), upper - lower, 1.0)
    x = np.where(fixed, lower, box.push_inside(np.asarray(start, float), s.box_push * span))

    def evaluate(point, derivatives):
        tick = time.perf_counter()
        out = problem.evaluate(point, derivatives)
        timings["evaluations_s"] += time.perf_counter() - tick
        return out

    bounds = problem.row_bounds()
    rows = _Sides(np.concatenate([b[0].ravel() for b in bounds] or [np.zeros(0)]),
                  np.concatenate([b[1].ravel() for b in bounds] or [np.zeros(0)]))

    layout = _Layout(shape, bounds)
    flat, split = layout.flat, layout.split

    evaluation = evaluate(x, True)
    value = flat([w.value for w in evaluation.rows])
    row_span = np.where(rows.has_lower & rows.has_upper, rows.upper - rows.lower, 1.0)
    slack = rows.push_inside(value, s.box_push * row_span)
    mu = s.mu_init
    sides = [*rows.slacks(slack), *box.slacks(x)]
    has = [rows.has_lower, rows.has_upper, box.has_lower, box.has_upper]
    z = [mu / v * h for v, h in zip(sides, has)]
    count = max(rows.count + box.count, 1)
    weight = 0.0  # of the merit's l1 term
    history: list[float] = []  # the objective at each iteration
    trust = s.max_step
    status, iteration = "max_iter", 0
    for iteration in range(1, s.max_iter + 1):
        sides = [*rows.slacks(slack), *box.slacks(x)]
        y = z[0] - z[1]  # the rows' multipliers
        residual = (evaluation.gradient - layout.transpose_apply(evaluation.rows, y)
                    - (z[2] - z[3]))
        residual[fixed] = 0.0
        primal = value - slack
        mu_now = sum(float((v * zi).sum()) for v, zi in zip(sides, z)) / count
        dual_error = float(np.abs(residual).max(initial=0.0))
        infeasibility = float(np.abs(primal).max(initial=0.0))
        if dual_error <= s.tolerance and mu_now <= s.complementarity \
                and infeasibility <= s.feasibility:
            status = "solved"
            break
        history.append(evaluation.objective)
        if (s.acceptable_decrease > 0 and len(history) > s.acceptable_window
                and _violation(rows, value) <= s.acceptable_feasibility
                and mu_now <= s.acceptable_complementarity
                and history[-1 - s.acceptable_window] - history[-1]
                <= s.acceptable_decrease * abs(history[-1])):
            status = "acceptable"  # the tail: the objective no longer moves
            break
        if s.mu_strategy == "monotone":
            # held until its barrier problem is solved, then decreased (IPOPT's rule)
            while (max(dual_error, infeasibility, max(float(np.abs(v * zi - mu * h).max(
                    initial=0.0)) for v, zi, h in zip(sides, z, has))) <= 10.0 * mu
                   and mu > 0.1 * s.complementarity):
                mu = max(0.1 * s.complementarity, min(0.2 * mu, mu**1.5))
        tick = time.perf_counter()
        matrix = evaluation.hessian.copy()
        with np.errstate(over="ignore", invalid="ignore"):  # checked below
            sigma_rows = z[0] / sides[0] + z[1] / sides[1]
            for w, part in zip(evaluation.rows, split(sigma_rows)):
                matrix.add_gram(w, part)
            box_sigma = np.where(fixed, 0.0, z[2] / sides[2] + z[3] / sides[3])
            matrix.add_diagonal(box_sigma)
        if not (np.isfinite(matrix.blocks).all() and np.isfinite(residual).all()):
            status = "diverged"  # a multiplier or a row's curvature overflowed
            break
        scale = max(float(np.abs(matrix.blocks[:, 0]).max(initial=1.0)), 1.0)
        matrix.add_diagonal(np.where(fixed, 1e12 * scale, 0.0))
        timings["assembly_s"] += time.perf_counter() - tick
        tick = time.perf_counter()
        factor = _factor(matrix, scale)

        newton = _Newton(factor, layout, evaluation.rows, residual, sides, z, has,
                         sigma_rows, fixed)
        direction = newton.direction
        centring = [-(v * zi) * h for v, zi, h in zip(sides, z, has)]
        if s.mu_strategy == "mehrotra":  # the affine step's products set mu and correct
            _, _, steps, dz = direction(centring, primal)
            a_p = min(_fraction_to_boundary(v, d, 1.0) for v, d in zip(sides, steps))
            a_d = min(_fraction_to_boundary(zi, d, 1.0) for zi, d in zip(z, dz))
            mu_affine = sum(float(((v + a_p * d) * (zi + a_d * e)).sum()) for v, d, zi, e in
                            zip(sides, steps, z, dz)) / count
            mu = max(mu_now * min(1.0, (mu_affine / max(mu_now, 1e-300)) ** 3),
                     0.1 * s.complementarity)
            c = [(mu + ci - d * e) * h for ci, d, e, h in zip(centring, steps, dz, has)]
        else:
            c = [(mu + ci) * h for ci, h in zip(centring, has)]
        dx, ds, steps, dz = direction(c, primal)
        timings["factor_solve_s"] += time.perf_counter() - tick
        fraction = max(s.fraction, 1.0 - mu)
        step = min(_fraction_to_boundary(v, d, fraction) for v, d in zip(sides, steps))
        dual_step = min(_fraction_to_boundary(zi, d, fraction) for zi, d in zip(z, dz))
        # the l1 merit; its weight above the multipliers makes the step a descent direction
        weight = max(weight, 1.1 * float(np.abs(y + dual_step * (dz[0] - dz[1])).max(
            initial=0.0)) + 1e-6)
        slope = _slope(evaluation.gradient, dx, steps, sides, has, mu, weight, primal)
        if slope >= 0 and s.mu_strategy == "mehrotra":  # the corrector spoiled descent
            c = [(mu + ci) * h for ci, h in zip(centring, has)]
            dx, ds, steps, dz = direction(c, primal)
            step = min(_fraction_to_boundary(v, d, fraction) for v, d in zip(sides, steps))
            dual_step = min(_fraction_to_boundary(zi, d, fraction) for zi, d in zip(z, dz))
            slope = _slope(evaluation.gradient, dx, steps, sides, has, mu, weight, primal)
        # the trust region: no control point moves more than ``trust`` at the first trial
        largest = float(np.abs(dx).max(initial=0.0))
        first_step = min(step, trust / largest) if largest > 0 else step
        current = _merit(evaluation.objective, value, slack, x, rows, box, mu, weight)
        accepted, trial_step, corrected = _line_search(
            evaluate, layout, direction, x, slack, dx, ds, primal, c, sides, rows, box, mu,
            weight, current, slope, first_step, fraction, s.max_backtracks)
        if accepted is None:
            status = "stalled"
            break
        x, slack = accepted
        moved = trial_step * largest
        trust = (max(2.0 * trust, 2.0 * moved) if trial_step == first_step
                 else max(moved, s.max_step))
        if relinearize is not None:
            relinearize(x)
        evaluation = evaluate(x, True)
        value = flat([w.value for w in evaluation.rows])
        sides = [*rows.slacks(slack), *box.slacks(x)]
        # the duals, kept within [mu / (kappa s), kappa mu / s] (IPOPT's safeguard)
        z = [np.where(h, np.clip(zi + dual_step * d, mu / (KAPPA_DUAL * v),
                                 KAPPA_DUAL * mu / v), 0.0)
             for zi, d, v, h in zip(z, dz, sides, has)]
        if progress is not None:
            progress(Progress(iteration, evaluation.objective, _violation(rows, value),
                              dual_error, mu_now, time.perf_counter() - began))
    timings["total_s"] = time.perf_counter() - began
    return InteriorResult(x, status, iteration, evaluation.objective,
                          _violation(rows, value), timings)


def _line_search(evaluate, layout, direction, x, slack, dx, ds, primal, c, sides, rows, box,
                 mu, weight, current, slope, first_step, fraction, backtracks):
    """Backtracking from ``first_step`` on the merit (Armijo), with one second-order
    correction after the first trial (IPOPT's: the rows' residual after that step, added to
    the linearized one, corrects the curvature the Jacobian missed, from the same factor).
    Returns the accepted (x, slack) or None, the step length and whether it was corrected."""
    trial_step, corrected = first_step, False
    for _ in range(backtracks):
        trial_x, trial_slack = x + trial_step * dx, slack + trial_step * ds
        trial = evaluate(trial_x, False)
        trial_value = layout.flat([w.value for w in trial.rows])
        if _merit(trial.objective, trial_value, trial_slack, trial_x, rows, box, mu,
                  weight) <= current + 1e-4 * trial_step * min(slope, 0.0):
            return (trial_x, trial_slack), trial_step, corrected
        if not corrected:
            corrected = True
            soc_dx, soc_ds, soc_steps, _ = direction(
                c, trial_step * primal + trial_value - trial_slack)
            soc_step = min(_fraction_to_boundary(v, d, fraction) for v, d in
                           zip(sides, soc_steps))
            soc_x, soc_slack = x + soc_step * soc_dx, slack + soc_step * soc_ds
            soc = evaluate(soc_x, False)
            if _merit(soc.objective, layout.flat([w.value for w in soc.rows]), soc_slack,
                      soc_x, rows, box, mu, weight) <= current + 1e-4 * first_step * min(
                          slope, 0.0):
                return (soc_x, soc_slack), soc_step, corrected
        trial_step *= 0.5
    return None, trial_step, corrected


def _slope(gradient, dx, steps, sides, has, mu, weight, primal) -> float:
    """The merit's directional derivative along the step (the rows' residual vanishing at a
    full step)."""
    return (float((gradient * dx).sum())
            - mu * sum(float((d / v)[h].sum()) for d, v, h in zip(steps, sides, has))
            - weight * float(np.abs(primal).sum()))


def _merit(objective: float, value: np.ndarray, slack: np.ndarray, x: np.ndarray,
           rows: _Sides, box: _Sides, mu: float, weight: float) -> float:
    """f - mu (log barrier of the slacks and the box) + weight |g(x) - s|_1 (inf outside
    the bounds)."""
    if not (rows.inside(slack) and box.inside(x)):
        return np.inf
    return (objective - mu * (rows.log_barrier(slack) + box.log_barrier(x))
            + weight * float(np.abs(value - slack).sum()))


def _violation(rows: _Sides, value: np.ndarray) -> float:
    """Largest excess of the rows past their bounds (0 inside)."""
    over = np.maximum(np.where(rows.has_lower, rows.lower - value, 0.0),
                      np.where(rows.has_upper, value - rows.upper, 0.0))
    return float(over.max(initial=0.0))


def _factor(matrix: BandMatrix, scale: float) -> Factor:
    """The Cholesky factor, with a growing diagonal shift if rounding made the matrix
    indefinite."""
    import numpy.linalg

    shift = 0.0
    for _ in range(12):
        try:
            return matrix.factor()
        except numpy.linalg.LinAlgError:
            grown = max(1e-12 * scale, 10.0 * shift)
            matrix.add_diagonal(np.full(matrix.shape, grown - shift))
            shift = grown
    raise numpy.linalg.LinAlgError("the Newton matrix stayed indefinite")
