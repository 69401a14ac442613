"""The optimization problem of Section 4.1 as windows of 4 control points (``banded``), for
the interior-point backend (``interior``): objective (12) and the hand term of (13), and
the angle, velocity, torque and contact limits, evaluated numerically (Pinocchio's RNEA
and its analytic derivatives, the capsule model's clearance gradients, frame Jacobians).

Everything is scaled to be of order one: velocities and torques as shares of their
limits, clearances in centimetres, and the objective times K, the number of control points
(each control point then carries a Hessian diagonal of about one: the interior point's
barrier parameter and tolerances mean the same on every clip).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.banded import WIDTH, BandMatrix, Windows
from splinemotion.collision import Evaluator
from splinemotion.interior import Evaluation
from splinemotion.kinematics import TreeKinematics
from splinemotion.limits.rows import linear_rows
from splinemotion.robot import mirror_upper_triangle

if TYPE_CHECKING:
    from splinemotion.optimization import Problem

CLEARANCE_UNIT = 0.01  # m: contact rows in centimetres


@dataclass
class CurvePoints:
    """Times on the curve: each one's window (first control point) and state weights."""

    first: np.ndarray  # (n,)
    weights: np.ndarray  # (3, n, 4): angle, velocity, acceleration

    @classmethod
    def at(cls, times: np.ndarray, start: float, knot_period: float, count: int) -> CurvePoints:
        k, u = bspline.locate(times, start, knot_period, count - 3)
        return cls(k, bspline.state_weights(u, knot_period))

    def state(self, x: np.ndarray, order: int) -> np.ndarray:
        """(n, J) angle (0), velocity (1) or acceleration (2) at the points."""
        return np.einsum("nc,ncj->nj", self.weights[order],
                         x[self.first[:, None] + np.arange(WIDTH)])


class TrajectoryWindows:
    """A ``Problem`` (its samples, limits, torque points and contacts as they stand) as a
    ``interior.BandedProblem``; ``start`` gives the held control points' values."""

    def __init__(self, problem: Problem, start: np.ndarray, evaluator: Evaluator | None,
                 linear_contacts: bool = False):
        s, robot = problem.settings, problem.robot
        self.robot, self.evaluator = robot, evaluator
        K, J = self.shape = (problem.K, problem.J)
        T, t0 = problem.T, problem.start
        self.lower = np.tile(robot.position_lower, (K, 1))
        self.upper = np.tile(robot.position_upper, (K, 1))
        held = np.zeros(K, bool) if problem.frozen is None else problem.frozen.copy()
        pinned = start.copy()
        if s.fixed_end:
            ends = np.clip(problem.initial.control_points, robot.position_lower,
                           robot.position_upper)
            held[:3] = held[-3:] = True
            pinned[:3], pinned[-3:] = ends[:3], ends[-3:]
        self.lower[held] = self.upper[held] = pinned[held]
        self.held = held
        # objective (12): sum over samples of |B P - theta|^2 / N, a constant band Hessian
        self.samples = len(problem.times)
        self.scale = float(K)  # objective multiplier (module docstring)
        self.collocation = bspline.collocation_matrix(problem.times, t0, T, K)
        self.angles = problem.angles
        gram = (self.collocation.T @ self.collocation).tocsr() * (2.0 * self.scale
                                                                  / self.samples)
        diagonals = np.zeros((K, WIDTH, J))
        for offset in range(WIDTH):  # (B'B)[k + d, k] on every joint's diagonal
            diagonals[: K - offset, offset] = gram.diagonal(-offset)[:, None]
        self._hessian = BandMatrix(self.shape, diagonals=diagonals)
        self.hand = None
        self.held_hands = 0.0  # the hand term of the samples on held control points alone
        if problem.hand_term:
            at = problem.times[:: s.hand_stride]
            goal = problem.hand_positions[:: s.hand_stride]
            scale = self.scale * s.weight / len(at)
            hands = HandTerm(scale, CurvePoints.at(at, t0, T, K), robot.model,
                             problem.hand_frames, goal)
            moving = self._moving(at, problem, mask=True)
            if not moving.all():  # a constant: evaluated once, where those points are held
                held_hands = hands.subset(~moving)
                error, _ = held_hands.errors(held_hands.points.state(pinned, 0), False)
                self.held_hands = scale * float((error**2).sum())
            if moving.any():
                self.hand = hands if moving.all() else hands.subset(moving)
        self.data = robot.model.createData()
        self.groups: list[_Group] = []
        # only the rows a free control point moves: a row on held ones alone is a constant
        # (and an active one, its slack pushed inside, a residual nothing could close)
        for _, stencil, limit in linear_rows(s.velocity_mode, robot.velocity_limit,
                                              robot.acceleration_limit, T):
            self.groups.append(LinearRows(stencil, limit, held))
        if s.torque:
            at = self._moving(problem.torque_times(), problem)
            self.groups.append(TorqueRows(at, CurvePoints.at(at, t0, T, K), robot, self.data,
                                       1.0 - s.torque_margin))
            if not held[:3].all():  # the first posture, held at rest before the start
                self.groups.append(HoldRows(t0, T, K, robot, self.data, 1.0 - s.torque_margin))
        if evaluator is not None and problem.contacts:
            pairs = np.concatenate([np.full(len(t), p) for p, t in problem.contacts.items()])
            at = np.concatenate(list(problem.contacts.values()))
            moving = self._moving(at, problem, mask=True)
            if moving.any():
                contacts = _Contacts(pairs[moving], at[moving],
                                     CurvePoints.at(at[moving], t0, T, K), evaluator,
                                     s.collision_margin)
                self.groups.append(_LinearContacts(contacts, start) if linear_contacts
                                   else contacts)

    def _moving(self, at: np.ndarray, problem: Problem, mask: bool = False) -> np.ndarray:
        """The times among ``at`` (or, with ``mask``, which of them) whose window a free
        control point is in."""
        first, _ = bspline.locate(at, problem.start, problem.T, problem.K - 3)
        keep = ~self.held[first[:, None] + np.arange(WIDTH)].all(axis=1)
        return keep if mask else at[keep]

    def relinearize(self, x: np.ndarray) -> float:
        """Move the linearized contact rows' point to x (K, J); returns the largest deficit
        (cm, >= 0) of the true clearances there below their bounds (0 without such rows)."""
        return max([group.move_to(x) for group in self.groups
                    if isinstance(group, _LinearContacts)], default=0.0)

    def row_bounds(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return [group.bounds for group in self.groups]

    def objective(self, x: np.ndarray, derivatives: bool):
        """The scaled objective (12) + w (13), its gradient (K, J) and Gauss-Newton
        Hessian."""
        residual = self.collocation @ x - self.angles
        value = self.scale * float((residual**2).sum()) / self.samples + self.held_hands
        gradient = (self.collocation.T @ residual) * (2.0 * self.scale / self.samples) \
            if derivatives else None
        # the constant Hessian of (12) itself without the hand term (the solver copies it)
        hessian = None if not derivatives else (
            self._hessian if self.hand is None else self._hessian.copy())
        if self.hand is not None:
            scale, points = self.hand.scale, self.hand.points
            error, jacobian = self.hand.errors(points.state(x, 0), derivatives)
            value += scale * float((error**2).sum())
            if gradient is not None and hessian is not None and jacobian is not None:
                windows = Windows(points.first, error.reshape(len(error), -1),
                                  posture=(points.weights[0], jacobian))
                gradient += windows.transpose_apply(2.0 * scale * windows.value, self.shape)
                hessian.add_gram(windows, np.full(windows.value.shape, 2.0 * scale))
        return value, gradient, hessian

    def evaluate(self, x: np.ndarray, derivatives: bool) -> Evaluation:
        value, gradient, hessian = self.objective(x, derivatives)
        return Evaluation(value, [group.windows(x, derivatives) for group in self.groups],
                          gradient, hessian)


class HandTerm:
    """The hand term of objective (13) at its sample points: each hand frame's position
    error (n, H, 3) m against the performer's scaled hands ``goal`` and its Jacobian with
    respect to the posture (n, 3 H, J), every posture placed at once
    (``kinematics.TreeKinematics``: Pinocchio one posture per call cost 2.7 ms per
    evaluation of 280 samples)."""

    def __init__(self, scale: float, points: CurvePoints, model: pin.Model,
                 frames: list[str], goal: np.ndarray):
        self.scale, self.points, self.goal = scale, points, goal
        self.tree = TreeKinematics(model, [model.getFrameId(f) for f in frames])

    def subset(self, keep: np.ndarray) -> HandTerm:
        """The term at the sample points ``keep`` (bool) selects, its scale and kinematics
        shared."""
        out = copy.copy(self)
        out.points = CurvePoints(self.points.first[keep], self.points.weights[:, keep])
        out.goal = self.goal[keep]
        return out

    def errors(self, q: np.ndarray, derivatives: bool
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """At postures q (n, J): the errors (n, H, 3) m and, with ``derivatives``, their
        Jacobian (n, 3 H, J) (else None)."""
        _, positions, motion = self.tree.placements(q, jacobians=derivatives)
        error = positions - self.goal
        if motion is None:
            return error, None
        jacobian = self.tree.origin_jacobians(positions, motion)
        return error, jacobian.reshape(len(q), -1, jacobian.shape[-1])


class _Group(Protocol):
    """A group of rows: bounds (n, r) and its windows at x."""

    bounds: tuple[np.ndarray, np.ndarray]

    def windows(self, x: np.ndarray, derivatives: bool) -> Windows: ...


class LinearRows:
    """Linear rows sum_c stencil[c] p[f + c] / limit (velocity: eqs. 3-4 or the derivative
    control points; acceleration: the second-derivative ones), each joint in [-1, 1] (a joint
    without a limit: a zero row)."""

    def __init__(self, stencil: np.ndarray, limit: np.ndarray, held: np.ndarray):
        length, J, K = len(stencil), len(limit), len(held)
        at = np.arange(K - length + 1)
        self.at = at[~held[at[:, None] + np.arange(length)].all(axis=1)]
        self.first = np.minimum(self.at, K - WIDTH)
        shift = self.at - self.first
        self.bounds = (np.full((len(self.at), J), -1.0), np.full((len(self.at), J), 1.0))
        self.per_joint = np.zeros((len(self.at), WIDTH, J))
        for c, weight in enumerate(stencil):
            self.per_joint[np.arange(len(self.at)), shift + c] = weight / limit
        self.stencil, self.limit = stencil, limit

    def windows(self, x, derivatives):
        value = sum(w * x[self.at + c] for c, w in enumerate(self.stencil)) / self.limit
        return Windows(self.first, value, per_joint=self.per_joint, linear=True)


class TorqueRows:
    """|tau| / limit <= share at the torque points (RNEA with armature, eq. 6)."""

    def __init__(self, times, points: CurvePoints, robot, data, share: float):
        self.points, self.model, self.data = points, robot.model, data
        self.limit = robot.torque_limit
        n = len(times)
        self.bounds = (np.full((n, len(self.limit)), -share), np.full((n, len(self.limit)),
                                                                      share))

    def windows(self, x, derivatives):
        q, v, a = (self.points.state(x, d) for d in range(3))
        model, data = self.model, self.data
        tau = np.empty_like(q)
        if not derivatives:
            for i in range(len(q)):
                tau[i] = pin.rnea(model, data, q[i], v[i], a[i])
            return Windows(self.points.first, tau / self.limit)
        partials = np.empty((len(q), 3, len(self.limit), model.nv))
        for i in range(len(q)):
            dq, dv, da = pin.computeRNEADerivatives(model, data, q[i], v[i], a[i])
            tau[i] = data.tau
            partials[i, 0], partials[i, 1], partials[i, 2] = dq, dv, da
        mirror_upper_triangle(partials[:, 2])
        partials /= self.limit[:, None]
        # d tau / d p[first + c] = sum_d weights[d, c] d tau / d(state_d): one stacked
        # (4 x 3) @ (3 x r J) product per point (an einsum cost 5x as much), held as
        # (n, 4, r, J) and viewed as the windows' (n, r, 4, J)
        n, r, J = len(q), len(self.limit), model.nv
        jacobian = np.matmul(self.points.weights.transpose(1, 2, 0),
                             partials.reshape(n, 3, r * J)).reshape(n, WIDTH, r, J)
        return Windows(self.points.first, tau / self.limit, jacobian.transpose(0, 2, 1, 3))


class HoldRows(TorqueRows):
    """|G(q(t0))| / limit <= share: the gravity torque of the first posture, where the
    robot stands before the motion starts (the torque rows with no velocity or
    acceleration)."""

    def __init__(self, start: float, knot_period: float, count: int, robot, data,
                 share: float):
        points = CurvePoints.at(np.array([start]), start, knot_period, count)
        points.weights[1:] = 0.0
        super().__init__(np.array([start]), points, robot, data, share)


class _Contacts:
    """Clearance >= margin of each (pair, time) contact, in centimetres. The bodies are
    placed once per distinct time; values alone need no Jacobians."""

    def __init__(self, pairs, times, points: CurvePoints, evaluator: Evaluator, margin: float):
        self.points = points
        self.bounds = (np.full((len(pairs), 1), margin / CLEARANCE_UNIT),
                       np.full((len(pairs), 1), np.inf))
        _, self.unique, self.posture = np.unique(np.round(times, 9), return_index=True,
                                                 return_inverse=True)
        # an evaluator of the contacts' pairs alone: only their frames and points placed
        distinct, self.pairs = np.unique(pairs, return_inverse=True)
        self.distinct = np.arange(len(distinct))
        self.evaluator = Evaluator(evaluator.robot, evaluator.model.subset(distinct))

    def windows(self, x, derivatives):
        q = self.points.state(x, 0)[self.unique]
        bodies = self.evaluator.bodies(q, jacobians=derivatives)
        if not derivatives:
            clear = self.evaluator.pair_clearances(bodies, self.distinct)
            value = clear[self.posture, self.pairs][:, None] / CLEARANCE_UNIT
            return Windows(self.points.first, value)
        clear, gradient = self.evaluator.pair_gradients(bodies, self.posture, self.pairs)
        return Windows(self.points.first, clear[:, None] / CLEARANCE_UNIT,
                       posture=(self.points.weights[0], gradient[:, None, :] / CLEARANCE_UNIT))


class _LinearContacts:
    """The contact rows linearized at a point x0 (K, J): clearance(x0) + its Jacobian times
    the step, linear in x (a sequential convexification of the contacts, see
    ``optimization``)."""

    def __init__(self, contacts: _Contacts, x0: np.ndarray):
        self.bounds, self.exact = contacts.bounds, contacts
        self.move_to(x0)

    def move_to(self, x0: np.ndarray) -> float:
        """Linearize at x0; returns the true clearances' largest deficit there (cm, >= 0)."""
        self.x0, self.at_x0 = x0.copy(), self.exact.windows(x0, True)
        return max(0.0, float((self.bounds[0] - self.at_x0.value).max()))

    def windows(self, x, derivatives):
        at = self.at_x0
        value = at.value + at.apply(x - self.x0)
        return Windows(at.first, value, linear=True,
                       posture=at.posture if derivatives else None)
