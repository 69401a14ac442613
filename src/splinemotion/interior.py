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
    """The longest step in (0, 1] that keeps ``value + step change`` at least ``1 -
    fraction`` of ``value`` (> 0) on every entry."""
    shrink = float((-change / value).max(initial=0.0))
    return 1.0 if shrink <= fraction else fraction / shrink


class _Sides:
    """The lower and upper bounds of a vector that exist (finite), as one flat vector of
    sides: the lower ones, then the upper ones. A vector's distances to its sides, a change
    of it as the sides' changes, and per-side values gathered back onto the vector."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray):
        lower, upper = np.ravel(lower), np.ravel(upper)
        self.size = len(lower)
        self.has_lower, self.has_upper = np.isfinite(lower), np.isfinite(upper)
        self.lower_index = np.flatnonzero(self.has_lower)
        self.upper_index = np.flatnonzero(self.has_upper)
        self.lower, self.upper = lower[self.lower_index], upper[self.upper_index]
        self.split = len(self.lower_index)
        self.count = self.split + len(self.upper_index)

    def slacks(self, value: np.ndarray) -> np.ndarray:
        """Distances (count,) of ``value`` (flattened) to its sides."""
        value = np.ravel(value)
        return np.concatenate([value[self.lower_index] - self.lower,
                               self.upper - value[self.upper_index]])

    def changes(self, change: np.ndarray) -> np.ndarray:
        """The distances' change (count,) for a change of the vector."""
        change = np.ravel(change)
        return np.concatenate([change[self.lower_index], -change[self.upper_index]])

    def signed(self, per_side: np.ndarray) -> np.ndarray:
        """Per element (size,): its lower side's value minus its upper side's (a bound's
        multiplier: z_lower - z_upper)."""
        return self._gather(per_side, -1.0)

    def total(self, per_side: np.ndarray) -> np.ndarray:
        """Per element (size,): the sum of its sides' values."""
        return self._gather(per_side, 1.0)

    def _gather(self, per_side: np.ndarray, sign: float) -> np.ndarray:
        out = np.zeros(self.size)
        out[self.lower_index] = per_side[: self.split]
        out[self.upper_index] += sign * per_side[self.split:]
        return out

    def push_inside(self, value: np.ndarray, push: np.ndarray) -> np.ndarray:
        """``value`` (size,) moved at least ``push`` inside each side (the middle if too
        narrow)."""
        lower = np.full(self.size, -np.inf)
        upper = np.full(self.size, np.inf)
        lower[self.lower_index], upper[self.upper_index] = self.lower, self.upper
        both = self.has_lower & self.has_upper
        room = np.where(both, np.minimum(push, 0.5 * (upper - lower)), push)
        value = np.where(self.has_lower, np.maximum(value, lower + room), value)
        return np.where(self.has_upper, np.minimum(value, upper - room), value)

    def excess(self, value: np.ndarray) -> float:
        """Largest excess of ``value`` past its sides (0 inside; NaN if a value is NaN:
        never read as within the bounds)."""
        return float(np.max(-self.slacks(value), initial=0.0))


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
class _Bounds:
    """The sides of the rows (g(x) against their bounds, through the slacks) and of the box,
    one flat vector of sides: the rows' (``rows.count``), then the box's."""

    rows: _Sides
    box: _Sides

    @property
    def count(self) -> int:
        return self.rows.count + self.box.count

    def slacks(self, slack: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.concatenate([self.rows.slacks(slack), self.box.slacks(x)])

    def changes(self, ds: np.ndarray, dx: np.ndarray) -> np.ndarray:
        return np.concatenate([self.rows.changes(ds), self.box.changes(dx)])

    def parts(self, per_side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return per_side[: self.rows.count], per_side[self.rows.count:]


@dataclass
class _Newton:
    """One iteration's factored Newton matrix and the terms of its right-hand sides."""

    factor: Factor
    layout: _Layout
    bounds: _Bounds
    rows: list[Windows]
    residual: np.ndarray  # the dual residual (K, J)
    sides: np.ndarray  # the distances to the rows' and the box's sides (``_Bounds``)
    z: np.ndarray  # their multipliers
    sigma_rows: np.ndarray  # z / s of the rows, both sides
    fixed: np.ndarray  # the held control points

    def direction(self, c: np.ndarray, gap: np.ndarray):
        """The step for complementarity targets ``c`` (per side: target - s z) and row
        residual ``gap`` (g - s): dx, the slacks' step, the sides' changes and the duals'
        changes."""
        bounds, layout = self.bounds, self.layout
        on_rows, on_box = bounds.parts(c / self.sides)
        rhs = (-self.residual + layout.transpose_apply(
            self.rows, bounds.rows.signed(on_rows) - self.sigma_rows * gap)
            + bounds.box.signed(on_box).reshape(self.residual.shape))
        rhs[self.fixed] = 0.0
        dx = self.factor.solve(rhs)
        dx[self.fixed] = 0.0
        ds = layout.apply(self.rows, dx) + gap
        steps = bounds.changes(ds, dx)
        return dx, ds, steps, (c - self.z * steps) / self.sides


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
    x = np.where(fixed, lower, box.push_inside(np.asarray(start, float).ravel(),
                                                 s.box_push * span.ravel()).reshape(shape))

    def evaluate(point, derivatives):
        tick = time.perf_counter()
        out = problem.evaluate(point, derivatives)
        timings["evaluations_s"] += time.perf_counter() - tick
        return out

    row_bounds = problem.row_bounds()
    row_lower, row_upper = (np.concatenate([b[i].ravel() for b in row_bounds] or
                                           [np.zeros(0)]) for i in (0, 1))
    rows = _Sides(row_lower, row_upper)
    bounds = _Bounds(rows, box)

    layout = _Layout(shape, row_bounds)
    flat, split = layout.flat, layout.split

    evaluation = evaluate(x, True)
    value = flat([w.value for w in evaluation.rows])
    row_span = np.where(rows.has_lower & rows.has_upper, row_upper - row_lower, 1.0)
    slack = rows.push_inside(value, s.box_push * row_span)
    mu = s.mu_init
    sides = bounds.slacks(slack, x)
    z = mu / sides
    count = max(bounds.count, 1)
    weight = 0.0  # of the merit's l1 term
    history: list[float] = []  # the objective at each iteration
    trust = s.max_step
    status, iteration = "max_iter", 0
    for iteration in range(1, s.max_iter + 1):
        sides = bounds.slacks(slack, x)
        z_rows, z_box = bounds.parts(z)
        y = rows.signed(z_rows)  # the rows' multipliers
        residual = (evaluation.gradient - layout.transpose_apply(evaluation.rows, y)
                    - box.signed(z_box).reshape(shape))
        residual[fixed] = 0.0
        primal = value - slack
        mu_now = float(sides @ z) / count
        dual_error = float(np.abs(residual).max(initial=0.0))
        infeasibility = float(np.abs(primal).max(initial=0.0))
        if dual_error <= s.tolerance and mu_now <= s.complementarity \
                and infeasibility <= s.feasibility:
            status = "solved"
            break
        history.append(evaluation.objective)
        if (s.acceptable_decrease > 0 and len(history) > s.acceptable_window
                and rows.excess(value) <= s.acceptable_feasibility
                and mu_now <= s.acceptable_complementarity
                and history[-1 - s.acceptable_window] - history[-1]
                <= s.acceptable_decrease * abs(history[-1])):
            status = "acceptable"  # the tail: the objective no longer moves
            break
        if s.mu_strategy == "monotone":
            # held until its barrier problem is solved, then decreased (IPOPT's rule)
            while (max(dual_error, infeasibility,
                       float(np.abs(sides * z - mu).max(initial=0.0))) <= 10.0 * mu
                   and mu > 0.1 * s.complementarity):
                mu = max(0.1 * s.complementarity, min(0.2 * mu, mu**1.5))
        tick = time.perf_counter()
        matrix = evaluation.hessian.copy()
        with np.errstate(over="ignore", invalid="ignore"):  # checked below
            sigma_rows, sigma_box = bounds.parts(z / sides)
            sigma_rows = rows.total(sigma_rows)
            for w, part in zip(evaluation.rows, split(sigma_rows)):
                matrix.add_gram(w, part)
            matrix.add_diagonal(box.total(sigma_box))
        if not (matrix.finite() and np.isfinite(residual).all()):
            status = "diverged"  # a multiplier or a row's curvature overflowed
            break
        scale = max(matrix.diagonal_scale(), 1.0)
        matrix.add_diagonal(np.where(fixed, 1e12 * scale, 0.0))
        timings["assembly_s"] += time.perf_counter() - tick
        tick = time.perf_counter()
        factor = _factor(matrix, scale)

        newton = _Newton(factor, layout, bounds, evaluation.rows, residual, sides, z,
                         sigma_rows, fixed)
        direction = newton.direction
        centring = -(sides * z)
        if s.mu_strategy == "mehrotra":  # the affine step's products set mu and correct
            _, _, steps, dz = direction(centring, primal)
            a_p = _fraction_to_boundary(sides, steps, 1.0)
            a_d = _fraction_to_boundary(z, dz, 1.0)
            mu_affine = float((sides + a_p * steps) @ (z + a_d * dz)) / count
            mu = max(mu_now * min(1.0, (mu_affine / max(mu_now, 1e-300)) ** 3),
                     0.1 * s.complementarity)
            c = mu + centring - steps * dz
        else:
            c = mu + centring
        dx, ds, steps, dz = direction(c, primal)
        timings["factor_solve_s"] += time.perf_counter() - tick
        fraction = max(s.fraction, 1.0 - mu)
        step = _fraction_to_boundary(sides, steps, fraction)
        dual_step = _fraction_to_boundary(z, dz, fraction)
        # the l1 merit; its weight above the multipliers makes the step a descent direction
        weight = max(weight, 1.1 * float(np.abs(
            y + dual_step * rows.signed(bounds.parts(dz)[0])).max(initial=0.0)) + 1e-6)
        slope = _slope(evaluation.gradient, dx, steps, sides, mu, weight, primal)
        if slope >= 0 and s.mu_strategy == "mehrotra":  # the corrector spoiled descent
            c = mu + centring
            dx, ds, steps, dz = direction(c, primal)
            step = _fraction_to_boundary(sides, steps, fraction)
            dual_step = _fraction_to_boundary(z, dz, fraction)
            slope = _slope(evaluation.gradient, dx, steps, sides, mu, weight, primal)
        # the trust region: no control point moves more than ``trust`` at the first trial
        largest = float(np.abs(dx).max(initial=0.0))
        first_step = min(step, trust / largest) if largest > 0 else step
        current = _merit(evaluation.objective, value, slack, x, bounds, mu, weight)
        accepted, trial_step, corrected = _line_search(
            evaluate, layout, direction, x, slack, dx, ds, primal, c, sides, bounds, mu,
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
        sides = bounds.slacks(slack, x)
        # the duals, kept within [mu / (kappa s), kappa mu / s] (IPOPT's safeguard)
        z = np.clip(z + dual_step * dz, mu / (KAPPA_DUAL * sides), KAPPA_DUAL * mu / sides)
        if progress is not None:
            progress(Progress(iteration, evaluation.objective, rows.excess(value),
                              dual_error, mu_now, time.perf_counter() - began))
    timings["total_s"] = time.perf_counter() - began
    return InteriorResult(x, status, iteration, evaluation.objective, rows.excess(value),
                          timings)


def _line_search(evaluate, layout, direction, x, slack, dx, ds, primal, c, sides, bounds,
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
        if _merit(trial.objective, trial_value, trial_slack, trial_x, bounds, mu,
                  weight) <= current + 1e-4 * trial_step * min(slope, 0.0):
            return (trial_x, trial_slack), trial_step, corrected
        if not corrected:
            corrected = True
            soc_dx, soc_ds, soc_steps, _ = direction(
                c, trial_step * primal + trial_value - trial_slack)
            soc_step = _fraction_to_boundary(sides, soc_steps, fraction)
            soc_x, soc_slack = x + soc_step * soc_dx, slack + soc_step * soc_ds
            soc = evaluate(soc_x, False)
            if _merit(soc.objective, layout.flat([w.value for w in soc.rows]), soc_slack,
                      soc_x, bounds, mu, weight) <= current + 1e-4 * first_step * min(
                          slope, 0.0):
                return (soc_x, soc_slack), soc_step, corrected
        trial_step *= 0.5
    return None, trial_step, corrected


def _slope(gradient, dx, steps, sides, mu, weight, primal) -> float:
    """The merit's directional derivative along the step (the rows' residual vanishing at a
    full step)."""
    return (float((gradient * dx).sum()) - mu * float((steps / sides).sum())
            - weight * float(np.abs(primal).sum()))


def _merit(objective: float, value: np.ndarray, slack: np.ndarray, x: np.ndarray,
           bounds: _Bounds, mu: float, weight: float) -> float:
    """f - mu (log barrier of the slacks and the box) + weight |g(x) - s|_1 (inf outside
    the bounds)."""
    sides = bounds.slacks(slack, x)
    if not (sides > 0).all():
        return np.inf
    return objective - mu * float(np.log(sides).sum()) + weight * float(
        np.abs(value - slack).sum())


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
