"""The optimization approach (Section 4.1): control points as decision variables, the limits
as hard constraints, solved by the banded interior point (``interior``, the default
``solver``) or by CasADi + IPOPT (``ipopt``: the problem built as a CasADi NLP).

- angle: bounds on every control point (holds for all t: convex hull);
- velocity: ``guaranteed`` bounds the derivative control points (p[k+1] - p[k]) / T, which
  holds for all t; ``knots`` is the paper's eqs. (3) and (4), at knots and mid-periods only;
- torque: the symbolic inverse dynamics of ``dynamics`` (RNEA + armature) at every knot and
  at ``torque_points - 1`` more points per period, |tau| <= (1 - ``torque_margin``) x limit
  there (the margin leaves room for the peaks between the points); points where the 1 kHz
  re-check still finds a violation are added and the problem re-solved (warm start);
- objective (12): the *squared* angle error at every reference sample (the paper's plain
  norm is not differentiable at zero error; the square keeps the kinematic part a convex QP
  and has the same minimizer when the limits are inactive), plus ``weight`` w times the
  squared hand-position error of objective (13) (forward kinematics at every
  ``hand_stride``-th sample; w = 30 by default, 0 for objective 12 alone).

- self-collision: the capsule model's clearance >= ``collision_margin`` at the (pair, time)
  contacts (pairs nearer than ``contact_lookahead``) of the clip itself and of the sweep
  filter's collision-free curve, from the first round (which starts from that curve), and
  wherever the 1 kHz re-check finds a contact, added round after round (at each instant the
  pairs within ``contact_band`` of their capsule's deepest contact).
"""

from __future__ import annotations

import functools
import sys
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import numpy as np
import pinocchio as pin
import scipy.sparse

from splinemotion import bspline, interior
from splinemotion.bspline import Spline
from splinemotion.collision import CollisionModel, Evaluator
from splinemotion.dynamics import frame_placements, inverse_dynamics
from splinemotion.errors import UserError
from splinemotion.filtering import FilterSettings, filter_motion
from splinemotion.limits.rows import linear_rows
from splinemotion.robot import Robot, mirror_upper_triangle
from splinemotion.trajectory_windows import TrajectoryWindows
from splinemotion.validation import CONTROL_RATE, Range, at_least, check_ranges
from splinemotion.verify import sample_times, torques

GOOD_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "solved", "acceptable")
AUTO_OBJECTIVE_ITERATIONS = 60  # "auto" Hessian: switch to L-BFGS after these
# L-BFGS pairs IPOPT keeps (its default 6): each costs two KKT backsolves per iteration, half
# an L-BFGS iteration's time at 10 s of motion; 3 reaches the same optimum on the CMU clips at
# half torque in 33 % less time (bench/README.md)
LBFGS_HISTORY = 3
HESSIANS = ("auto", "objective", "exact", "lbfgs")
VELOCITY_MODES = ("guaranteed", "knots")
# "interior": the banded primal-dual interior point (``interior``); "ipopt": IPOPT + MUMPS
# on the CasADi NLP (the reference)
SOLVERS = ("interior", "ipopt")
INTERIOR_CONTACTS = ("exact", "sequential")
#: interior: iterations a lazy round's local re-solve may take before the whole curve is
#: re-solved instead (held neighbours can leave a window all but infeasible: CMU 05_05 at
#: half torque, 500 local iterations without converging where the whole curve took 21)
LOCAL_ITERATIONS = 50
#: interior: a lazy round whose re-solve would free more than this share of the free control
#: points re-solves the whole curve (CMU motion at half torque: local re-solves freeing 87 %
#: of a 29 s curve ran into LOCAL_ITERATIONS, then the whole curve took 75 iterations)
LOCAL_SHARE = 0.5
#: interior: a round whose result has a check point this near its capsule's axis (the share
#: of its pair's critical distance it is inside) is followed by a whole re-solve from the
#: sweep's curve
DEEP_CONTACT = 0.9
#: samples per knot period at which the start curves' contacts are looked for (twice the
#: contact rows' quarter-period grid; the 1 kHz re-check finds any shorter ones): 3 of the 7
#: contact checks of 10 s of CMU motion, 114 ms each at 1 kHz
SEED_SAMPLES = 8


@dataclass
class OptimizationSettings:
    rate: float = 20.0  # control points per second
    velocity_mode: str = "guaranteed"  # "guaranteed" (all t) or "knots" (eqs. 3-4)
    torque: bool = True
    # per period: the knot and evenly spaced points after it; None: the solver's own (IPOPT
    # 2; interior 3: one more point per period usually leaves nothing for the 1 kHz check
    # to add, and a warm-started lazy round is where an interior point is slow)
    torque_points: int | None = None
    # share of the limit kept free at the constraint points, for the peaks between them:
    # 0.03 halves the rounds the 1 kHz re-check asks for on the CMU clips (bench/README.md)
    torque_margin: float = 0.03
    # the run's capsule model's contacts as constraints, added lazily (``splinemotion run``;
    # ``optimize`` takes the model itself): false trades the self-collision guarantee for
    # speed (bench/README.md)
    collision: bool = True
    collision_margin: float = 0.002  # m of clearance asked at those constraint points
    contact_band: float = 0.01  # m: pairs this near their capsule's deepest contact count
    # m: pairs this near on the first round's start curves (the clipped decomposition and
    # the sweep filter's curve) are constrained from the first round too
    contact_lookahead: float = 0.005
    # w of objective (13), rad^2 per m^2 of squared hand error per sample (0: objective
    # 12, the paper's angles alone; a motion without hand positions has no hand term):
    # the knee of notebooks/weight_w.ipynb's sweep; on the 36 CMU runs of the feasible
    # reference (before its velocity bound) it brought the hands' median RMS from 14.5 to
    # 9.1 cm at about the same time (bench/README.md, session 22)
    weight: float = 30.0
    hand_stride: int = 4
    fixed_end: bool = False
    # "objective": the objective's Hessian only (cheap iterations, but a long tail where the
    # constraints' curvature matters); "exact": with the dynamics' curvature; "lbfgs":
    # IPOPT's limited-memory quasi-Newton (about 3x the cost per iteration); "auto":
    # objective first, L-BFGS from there if it has not converged in 60 iterations (the 12
    # CMU runs with collision: "objective" and a switch at 200 each won on some clips and
    # lost up to 7x on others, bench/README.md)
    hessian: str = "auto"
    lazy_rounds: int = 6  # re-solves adding the torque points the 1 kHz check flags
    # control points either side of the points a round adds that the next round re-solves,
    # the others held (the B-spline's support is local; 0: the whole curve every round)
    lazy_reach: int = 10
    lazy_tolerance: float = 1.005  # torque ratio that triggers adding a point
    torque_tolerance: float = 1.01  # torque ratio the result must meet (the verifier's)
    max_iter: int = 500
    tolerance: float = 1e-4  # IPOPT tol: 1e-6 took 5-10x the iterations for < 0.3 % RMS
    print_level: int = 0
    # "interior": the banded interior point (``interior``); "ipopt": CasADi + IPOPT, the
    # reference it is measured against (2-13x slower with all four limits, bench/README.md)
    solver: str = "interior"
    # the interior point's dual residual at which it stops (scaled objective units, see
    # trajectory_windows: 1e-2 is about IPOPT's tol 1e-4 on the unscaled objective at 5 s)
    interior_tolerance: float = 1e-2
    # it also stops ("acceptable") once the objective falls by less than this share over
    # 10 iterations with the rows within 1e-3 of their bounds (0: only at the tolerance):
    # the tail the rows' missing curvature leaves; 1e-4 took 38 more iterations on 10 s of
    # CMU motion for the same RMS to 4 digits (bench/README.md, session 23)
    interior_acceptable: float = 1e-3
    # ... and the mean complementarity is below this
    interior_acceptable_complementarity: float = 1e-5
    # interior: the contact rows linear, moved to each accepted iterate ("sequential": the
    # line search sees no curvature of theirs) or with their curvature ("exact"; more
    # iterations, steps cut short: bench/README.md)
    interior_contacts: str = "sequential"
    progress: bool = False  # one updating line per iteration on stderr

    RANGES: ClassVar[dict[str, Range]] = {
        "rate": CONTROL_RATE, "torque_points": at_least(1, 100),
        "torque_margin": at_least(0.0, 0.99), "collision_margin": at_least(0.0, 0.1, "m"),
        "contact_band": at_least(0.0, 0.5, "m"), "contact_lookahead": at_least(0.0, 0.5, "m"),
        "weight": at_least(0.0, 1e6), "hand_stride": at_least(1, 1000),
        "lazy_rounds": at_least(0, 100), "lazy_reach": at_least(0, 1_000_000),
        "lazy_tolerance": Range(0.0, 1.5), "torque_tolerance": Range(0.0, 1.5),
        "max_iter": at_least(1, 1_000_000), "tolerance": Range(0.0, 1.0),
        "print_level": at_least(0, 12), "interior_tolerance": Range(0.0, 1.0),
        "interior_acceptable": at_least(0.0, 1.0),
        "interior_acceptable_complementarity": Range(0.0, 1.0)}

    def __post_init__(self) -> None:
        if self.torque_points is None:
            self.torque_points = 3 if self.solver == "interior" else 2

    def check(self) -> None:
        check_ranges(self, self.RANGES, "optimization")
        for key, value, allowed in (("hessian", self.hessian, HESSIANS),
                                    ("solver", self.solver, SOLVERS),
                                    ("interior_contacts", self.interior_contacts,
                                     INTERIOR_CONTACTS),
                                    ("velocity_mode", self.velocity_mode, VELOCITY_MODES)):
            if value not in allowed:
                raise UserError(f"optimization.{key} must be one of {', '.join(allowed)}, "
                                f"got {value!r}")
        if not 0.0 <= self.torque_margin < 1.0:
            raise UserError("optimization.torque_margin must be in [0, 1) (a share of the "
                            f"limit), got {self.torque_margin}")
        for key in ("collision_margin", "contact_band", "contact_lookahead"):
            if getattr(self, key) < 0:
                raise UserError(f"optimization.{key} must be >= 0 m, got "
                                f"{getattr(self, key)}")


@dataclass
class ConstraintPoints:
    """The rows a solve added to the defaults, round by round: the torque points the 1 kHz
    re-check flagged (absolute times (n,), s) and the contacts (capsule pair -> times (m,),
    s). Another solve of the same motion (another w, another start: ``optimize``'s
    ``constraints``) starts with them, so its rounds do not find them again."""

    torque_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contacts: dict[int, np.ndarray] = field(default_factory=dict)


@dataclass
class OptimizationReport:
    status: str = ""
    success: bool = False
    rounds: list[dict] = field(default_factory=list)
    holds: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    objective: str = ""  # which objective was minimized: (12), or (13) with its w
    constraints: ConstraintPoints = field(default_factory=ConstraintPoints)


class Problem:
    """One NLP over the control points of a uniform cubic B-spline (K x J)."""

    def __init__(self, robot: Robot, times: np.ndarray, angles: np.ndarray,
                 settings: OptimizationSettings, hand_frames=None, hand_positions=None,
                 collision: CollisionModel | None = None, initial: Spline | None = None,
                 frozen: np.ndarray | None = None):
        settings.check()
        self.robot, self.settings = robot, settings
        self.times, self.angles = np.asarray(times, float), np.asarray(angles, float)
        self.initial = initial or bspline.decompose_redundant(self.times, self.angles,
                                                              settings.rate)
        self.frozen = frozen  # rows of control points held (at the start values of a solve)
        self.K, self.J = self.initial.control_points.shape
        self.T, self.start = self.initial.knot_period, self.initial.start_time
        self.hand_frames, self.hand_positions = hand_frames, hand_positions
        # objective (13)'s hand term: a weight and the hands to track
        self.hand_term = settings.weight > 0 and hand_positions is not None
        self.extra_times = np.zeros(0)  # torque points added lazily (absolute times)
        self.collision = collision
        self.contacts: dict[int, np.ndarray] = {}  # pair -> times, added lazily
        self._clearance_functions: dict[int, tuple[ca.Function, np.ndarray]] = {}

    @functools.cached_property
    def tau(self) -> ca.Function:
        """The symbolic dynamics, built on first use (by the IPOPT backend only)."""
        return inverse_dynamics(self.robot.model)

    @functools.cached_property
    def torque_structure(self) -> np.ndarray | None:
        return torque_structure(self.tau) if self.settings.torque else None

    def torque_times(self) -> np.ndarray:
        """Knots and ``torque_points - 1`` more points per period (none when 0: lazy only),
        plus the points added from the 1 kHz re-check."""
        segments, count = self.K - 3, self.settings.torque_points or 0
        local = np.zeros(0)
        if count > 0:
            per = np.arange(count) / count
            local = np.concatenate([(np.arange(segments)[:, None] + per).ravel(), [segments]])
        return np.unique(np.concatenate([self.start + local * self.T, self.extra_times]))

    def clipped_start(self) -> np.ndarray:
        """The decomposition clipped to the angle limits, the held rows as they are."""
        start = np.clip(self.initial.control_points, self.robot.position_lower,
                        self.robot.position_upper)
        if self.frozen is not None:
            start[self.frozen] = self.initial.control_points[self.frozen]
        return start

    def _counted(self, first: np.ndarray, width: int = 4) -> np.ndarray:
        """Which terms, each on the rows ``first .. first + width - 1`` of control points,
        the problem counts: those a free row moves (the others are constants)."""
        if self.frozen is None:
            return np.ones(len(first), bool)
        return np.asarray(~self.frozen[np.asarray(first)[:, None]
                                       + np.arange(width)].all(axis=1))

    def _moving(self, at: np.ndarray) -> np.ndarray:
        """The times among ``at`` whose rows the problem counts."""
        return at[self._counted(bspline.locate(at, self.start, self.T, self.K - 3)[0])]

    def _matrix(self, at: np.ndarray, derivative: int) -> ca.DM:
        return _dm(bspline.collocation_matrix(at, self.start, self.T, self.K, derivative))

    def build(self, start: np.ndarray, hessian: str = "exact", max_iter: int | None = None,
              warm_start: bool = False, feasible: bool = False):
        """The IPOPT solver and its bounds; the held rows stay at ``start``. ``feasible``:
        ``start`` is within the limits (the sweep filter's curve): a small barrier
        parameter keeps IPOPT near it (2-3x fewer iterations on CMU 05_01, 05_05, 05_10,
        93_03, bench/README.md); ``warm_start``: from a previous solve's duals too."""
        s, robot = self.settings, self.robot
        # decision variables time-major (each control point's joints together, the numpy
        # row-major layout of the control points); MUMPS's own ordering makes the KKT
        # factorization as fast as with the joint-major layout (measured)
        x = ca.MX.sym("x", self.K * self.J)
        P = ca.reshape(x, self.J, self.K).T
        # the samples the free rows move (the others' error is a constant)
        counted = self._counted(bspline.locate(self.times, self.start, self.T, self.K - 3)[0])
        residual = self._matrix(self.times[counted], 0) @ P - ca.DM(self.angles[counted])
        objective = ca.sumsqr(residual) / len(self.times)
        if self.hand_term:
            stride = np.zeros(len(self.times), bool)
            stride[:: s.hand_stride] = True
            stride &= counted
            at, goal = self.times[stride], self.hand_positions[stride]
            fk = frame_placements(robot.model, self.hand_frames).map(len(at))
            positions, _ = fk((self._matrix(at, 0) @ P).T)
            for h in range(len(self.hand_frames)):
                error = positions[:, h::len(self.hand_frames)] - ca.DM(goal[:, h].T)
                objective += s.weight * ca.sumsqr(error) / len(self.times[:: s.hand_stride])
        g, jacobian, lbg, ubg = [], [], [], []
        self.row_keys: list[tuple] = []  # (kind, row label, column label) of every row

        def bound(expression, low, high, jac=None, kind="", rows=(), columns=()):
            self.row_keys += [(kind, r, c) for c in columns for r in rows]  # vec order
            g.append(ca.vec(expression))
            jacobian.append(ca.jacobian(g[-1], x) if jac is None else jac)
            lbg.append(np.broadcast_to(low, expression.shape).ravel(order="F"))
            ubg.append(np.broadcast_to(high, expression.shape).ravel(order="F"))

        joints = range(self.J)
        for kind, weights, limit in linear_rows(s.velocity_mode, robot.velocity_limit,
                                                 robot.acceleration_limit, self.T):
            first = np.flatnonzero(self._counted(np.arange(self.K - len(weights) + 1),
                                                 len(weights)))
            limited = np.flatnonzero(np.isfinite(limit))
            if len(first):
                rows = scipy.sparse.csc_matrix(
                    (np.tile(weights, len(first)),
                     (np.repeat(np.arange(len(first)), len(weights)),
                      (first[:, None] + np.arange(len(weights))).ravel())),
                    shape=(len(first), self.K))
                values = _dm(rows) @ P
                if len(limited) < self.J:
                    values = values[:, limited.tolist()]
                bound(values, -limit[limited], limit[limited], None, kind, first,
                      [joints[j] for j in limited])
        at = self._moving(self.torque_times()) if s.torque else np.zeros(0)
        limit = (1.0 - s.torque_margin) * robot.torque_limit
        if len(at):
            state = [(self._matrix(at, d) @ P).T for d in range(3)]
            tau = self.tau.map(len(at))(*state)  # (J, points)
            bound(tau.T, -limit, limit,
                  self._torque_jacobian(at, state), "torque", np.round(at, 9), joints)
        if s.torque and not s.fixed_end and len(self._moving(np.array([self.start]))):
            # the first posture (eq. 1 at u = 0), where the robot stands before it starts:
            # its gravity torque within the limit too
            posture = ((P[0, :] + 4.0 * P[1, :] + P[2, :]) / 6.0).T
            rest = ca.DM.zeros(self.J, 1)
            bound(self.tau(posture, rest, rest).T, -limit, limit, None, "hold",
                  [round(self.start, 9)], joints)
        for pair, contact_times in sorted(self.contacts.items()):
            at = self._moving(np.asarray(contact_times))
            if not len(at):
                continue
            function, moved = self._clearance(pair)
            clearance, gradient = function.map(len(at))((self._matrix(at, 0) @ P).T)
            bound(clearance.T, s.collision_margin, np.inf,
                  self._chain(at, [gradient], 1, moved), "contact", np.round(at, 9), [pair])
        lbx = np.tile(robot.position_lower, (self.K, 1))
        ubx = np.tile(robot.position_upper, (self.K, 1))
        if self.frozen is not None:
            lbx[self.frozen] = ubx[self.frozen] = start[self.frozen]
        if s.fixed_end:
            pinned = np.clip(self.initial.control_points, robot.position_lower,
                             robot.position_upper)
            for rows in (slice(0, 3), slice(-3, None)):
                lbx[rows] = ubx[rows] = pinned[rows]
        nlp = {"x": x, "f": objective, "g": ca.vertcat(*g)}
        options: dict[str, Any] = {"ipopt.print_level": s.print_level, "print_time": False,
                   "ipopt.max_iter": max_iter or s.max_iter, "ipopt.tol": s.tolerance,
                   "ipopt.acceptable_tol": 1e-4, "ipopt.sb": "yes",
                   "jac_g": ca.Function("nlp_jac_g", [x, ca.MX.sym("p", 0)],
                                        [nlp["g"], ca.vertcat(*jacobian)])}
        if hessian == "lbfgs":
            options["ipopt.hessian_approximation"] = "limited-memory"
            options["ipopt.limited_memory_max_history"] = LBFGS_HISTORY
        pushes = ("bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac")
        if warm_start:  # from a previous round's primal and dual solution: stay near it
            options.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-4,
                            **{f"ipopt.warm_start_{push}": 1e-6 for push in (
                                *pushes, "mult_bound_push")}})
        elif feasible:
            options.update({"ipopt.mu_init": 1e-4,
                            **{f"ipopt.{push}": 1e-6 for push in pushes}})
        if hessian == "objective":
            # the objective's Hessian only (exact for objective 12, a quadratic): IPOPT then
            # never differentiates the dynamics twice, the bulk of an exact Hessian's cost
            lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].shape[0])
            upper = ca.triu(ca.hessian(objective, x)[0])
            options["hess_lag"] = ca.Function(  # type: ignore[call-overload]  # (MX: fine)
                "nlp_hess_l", [x, ca.MX.sym("p", 0), lam_f, lam_g], [lam_f * upper])
        solver = ca.nlpsol("splinemotion", "ipopt", nlp, options)
        bounds = dict(lbx=lbx.ravel(), ubx=ubx.ravel(),
                      lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
        return solver, bounds

    def _torque_jacobian(self, at: np.ndarray, state) -> ca.MX:
        """d tau / d x at the points ``at`` from the per-point Jacobians d tau / d(q, qd, qdd)
        (Pinocchio's analytic RNEA derivatives, 10x faster than the symbolic Jacobian of the
        same dynamics). Rows follow ``vec(tau.T)`` (joint-major)."""
        # kept on the problem: CasADi holds no reference to the Python object it calls
        self._rnea_derivatives = RneaDerivatives(self.robot, len(at))
        return self._chain(at, self._rnea_derivatives(*state), self.J, np.arange(self.J),
                           self.torque_structure)

    def _chain(self, at: np.ndarray, parts, outputs: int, joints: np.ndarray,
               structure: np.ndarray | None = None) -> ca.MX:
        """d y / d x of ``outputs`` values y per point at the points ``at`` from their
        derivatives ``parts[d]`` with respect to the ``joints`` of the curve's d-th derivative
        there (each an MX whose column-major entries run output, joint, point) and the
        constant B-spline weights: each point depends on 4 control-point rows only. Rows:
        output-major (``vec(y.T)``); columns x (time-major: control point k, joint j at
        k J + j); only the ``joints`` columns are structural nonzeros, and of those only
        the (output, joint) entries ``structure`` marks (default all)."""
        n, J, K, orders, m = len(at), self.J, self.K, len(parts), len(joints)
        flat = ca.vertcat(*[ca.vec(part) for part in parts])
        k, u = bspline.locate(at, self.start, self.T, K - 3)
        weights = bspline.state_weights(u, self.T)  # (3, n, 4)
        d, i, o, jp, r = np.meshgrid(np.arange(orders), np.arange(n), np.arange(outputs),
                                     np.arange(m), np.arange(4), indexing="ij")
        value = weights[d, i, r].ravel()
        kept = np.abs(value) > 1e-10  # the 4th row's weights vanish at a knot: no nonzero
        if structure is not None:
            kept &= structure[o, jp].ravel()
        row = (o * n + i).ravel()[kept]
        col = ((k[i] + r) * J + joints[jp]).ravel()[kept]
        source = (d * outputs * m * n + (i * m + jp) * outputs + o).ravel()[kept]
        value = value[kept]
        keys, nz = np.unique(col * (n * outputs) + row, return_inverse=True)
        mix = scipy.sparse.csc_matrix((value, (nz, source)),
                                      shape=(len(keys), orders * outputs * m * n))
        pattern = ca.Sparsity.triplet(n * outputs, K * J, (keys % (n * outputs)).tolist(),
                                      (keys // (n * outputs)).tolist())
        return ca.MX(pattern, _dm(mix) @ flat)

    def _clearance(self, pair: int) -> tuple[ca.Function, np.ndarray]:
        """q -> (clearance, its gradient in the joints it depends on) of one (check point,
        capsule) pair, an SX function, and those joints."""
        if pair not in self._clearance_functions:
            model = self.collision
            if model is None:
                raise ValueError("a contact row needs the problem's collision model")
            i, j = model.pairs[pair]
            point, capsule = model.points[i], model.capsules[j]
            frames = [point.frame, capsule.frame_a, capsule.frame_b]
            q = ca.SX.sym("q", self.J)
            positions, rotations = frame_placements(self.robot.model, frames)(q)

            def world(k, offset):
                return positions[:, k] + rotations[:, 3 * k : 3 * k + 3] @ ca.DM(offset)

            c, a, b = world(0, point.offset), world(1, capsule.offset_a), world(2,
                                                                             capsule.offset_b)
            s = ca.fmin(ca.fmax(ca.dot(c - a, b - a) / ca.dot(b - a, b - a), 0.0), 1.0)
            distance = ca.sqrt(ca.sumsqr(c - (a + s * (b - a))) + 1e-12)
            clearance = distance - point.radius - capsule.radius
            jacobian = ca.jacobian(clearance, q)
            joints = np.array(jacobian.sparsity().get_col(), int)  # those the pair moves with
            self._clearance_functions[pair] = (ca.Function(
                "clearance", [q], [clearance, ca.densify(jacobian[:, joints]).T]), joints)
        return self._clearance_functions[pair]

    def solve(self, warm: np.ndarray | None, hessian: str, max_iter: int | None = None,
              duals: tuple | None = None, feasible: bool = False):
        """Solve from ``warm`` (a previous round's control points) or from the clipped
        decomposition; with ``duals`` (a previous solve's bound multipliers and its
        constraint multipliers by row key) IPOPT warm-starts from them (new rows at 0);
        ``feasible``: ``warm`` is within the limits (``build``). Returns the control
        points, IPOPT's statistics, the time and this solve's duals."""
        if warm is None:
            warm = self.clipped_start()
        solver, bounds = self.build(warm, hessian, max_iter, duals is not None, feasible)
        start = {"x0": warm.ravel()}
        if duals is not None:
            start["lam_x0"] = duals[0]
            start["lam_g0"] = np.array([duals[1].get(key, 0.0) for key in self.row_keys])
        started = time.perf_counter()
        out = solver(**start, **bounds)
        stats = solver.stats()
        x = np.array(out["x"]).reshape(self.K, self.J)
        lam_g = np.array(out["lam_g"]).ravel()
        return (x, stats, time.perf_counter() - started,
                (np.array(out["lam_x"]).ravel(), dict(zip(self.row_keys, lam_g))))


def optimize(robot: Robot, times: np.ndarray, angles: np.ndarray,
             settings: OptimizationSettings | None = None, hand_frames=None,
             hand_positions=None, collision: CollisionModel | None = None,
             initial: Spline | None = None, frozen: np.ndarray | None = None,
             constraints: ConstraintPoints | None = None
             ) -> tuple[Spline, OptimizationReport]:
    """Track ``angles`` (N, J) rad at ``times`` (N,) s (objective 12; with ``settings.weight``
    also ``hand_positions`` (N, H, 3) m of ``hand_frames``, objective 13) within the
    limits: solve, re-check at 1 kHz, add the flagged torque points and contacts of
    ``collision``, re-solve (warm start), until the re-check finds nothing or the rounds run
    out. ``initial``: a start curve; ``frozen`` (K,): control points held at it;
    ``constraints``: rows another solve of this motion added (its report's), constrained
    from the first round."""
    settings = settings or OptimizationSettings()
    started = time.perf_counter()
    problem = Problem(robot, times, angles, settings, hand_frames, hand_positions, collision,
                      initial, frozen)
    if constraints is not None:
        _check_constraints(constraints, problem, collision)
        problem.extra_times = np.unique(np.asarray(constraints.torque_times, float))
        if collision is not None:
            problem.contacts = {int(pair): np.unique(np.asarray(at, float)) for pair, at in
                                constraints.contacts.items()}
    evaluator = Evaluator(robot, collision) if collision is not None else None
    report = OptimizationReport(objective=_objective(problem))
    report.holds = {
        "angle": "for all t (control-point bounds, convex hull)",
        "velocity": ("for all t (derivative control points)" if settings.velocity_mode ==
                     "guaranteed" else "at knots (eq. 3) and mid-periods (eq. 4) only"),
    }
    if np.isfinite(robot.acceleration_limit).any():
        report.holds["acceleration"] = "for all t (second-derivative control points)"
    if settings.torque:
        report.holds["torque"] = (f"at knots and {(settings.torque_points or 1) - 1} more "
                                  "point(s) "
                                  "per period (within "
                                  f"{1 - settings.torque_margin:g} x the limit there), plus "
                                  "the points the 1 kHz re-check added; the first "
                                  "posture's gravity torque too (held before the start)")
    if collision is not None:
        report.holds["collision"] = ("at the (pair, time) contacts (nearer than "
                                     f"{settings.contact_lookahead:g} m) of the clip and of "
                                     "the sweep filter's curve and those the 1 kHz re-check "
                                     "found, added round by round")
    warm = duals = None
    swept = False  # warm is the sweep filter's curve, within every limit
    held = frozen  # rows of control points held in this round
    starts: list[Spline] = []  # the first round's start curves (the contacts' sources)
    fresh = initial is None and frozen is None
    stranded = fresh and not settings.fixed_end and not holdable_start(
        robot, problem.clipped_start(), evaluator, settings)
    if fresh and (evaluator is not None or (settings.solver == "interior" and settings.torque)
                  or stranded):
        # the first round starts from the sweep filter's curve, within every limit: from a
        # colliding start IPOPT needs several times the iterations, and the interior point
        # far more from the clipped decomposition with the torque rows (without them and
        # the contacts the problem is a convex QP: any start). The sweep of the reference
        # itself, not of its preview: as near a start, at a fifth of the time
        # (bench/README.md)
        sweep, _ = filter_motion(times, angles, robot, collision,
                                 FilterSettings(rate=settings.rate, preview=False))
        if sweep.control_points.shape == problem.initial.control_points.shape:
            warm, swept = sweep.control_points, True
            starts.append(sweep)

    if evaluator is not None:
        # the contacts (pairs nearer than contact_lookahead) of the clip itself and of the
        # sweep filter's curve constrained from the first round
        starts.insert(0, Spline(problem.clipped_start(), problem.T, problem.start))
        for curve in starts:
            near, _ = _contact_check(evaluator, curve, settings.contact_band,
                                     settings.contact_lookahead,
                                     rate=SEED_SAMPLES / problem.T)
            for pair, at in near.items():
                problem.contacts[pair] = np.union1d(problem.contacts.get(pair, []), at)
    if warm is None:
        warm = problem.clipped_start()
    # the curve the last 1 kHz re-check saw (K, J), its findings' times, its torque ratios
    checked: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None
    for round_ in range(settings.lazy_rounds + 1):
        resumed = bool(report.rounds) and report.rounds[-1]["status"] == "max_iter"
        x, phases, status, elapsed, duals = _solve_round(
            problem, warm, duals if round_ else None, settings, swept and not round_,
            evaluator, problem.frozen is not held, resumed)
        if status not in GOOD_STATUS and problem.frozen is not held:
            problem.frozen = held  # the local re-solve did not converge: the whole curve
            x, more_phases, status, more, duals = _solve_round(problem, warm, duals, settings,
                                                               False, evaluator,
                                                               resumed=resumed)
            phases, elapsed = phases + more_phases, elapsed + more
        spline = Spline(x, problem.T, problem.start)
        # the 1 kHz re-check: after the first round only where the curve moved and where
        # the last check found something (elsewhere the curve is the one that check passed)
        only, known = (None, None) if checked is None else (
            _recheck_samples(spline, x, checked[0], checked[1]), checked[2])
        ratio = _torque_ratios(robot, spline, only, known) if settings.torque else None
        worst, flagged = (_torque_check(robot, spline, settings.lazy_tolerance, ratio)
                          if settings.torque else (0.0, np.zeros(0)))
        contacts, depth = (_contact_check(evaluator, spline, settings.contact_band,
                                          only=only)
                           if evaluator is not None else ({}, 0.0))
        checked = (x.copy(), np.concatenate([flagged, *contacts.values()]), ratio)
        report.rounds.append({
            "round": round_, "status": status, "solves": len(phases),
            "free_control_points": _free_count(problem.K, problem.frozen),
            "finished_by_ipopt": any(p.get("solver") == "ipopt" for p in phases),
            "iterations": sum(p["iter_count"] for p in phases), "solve_s": elapsed,
            "function_evaluations_s": float(sum(p.get(f"t_wall_{k}", 0.0) for p in phases
                                                for k in ("nlp_f", "nlp_g", "nlp_grad_f",
                                                          "nlp_jac_g", "nlp_hess_l"))
                                            + sum(p.get("evaluations_s", 0.0)
                                                  for p in phases)),
            "linear_algebra_s": float(sum(p.get("assembly_s", 0.0) + p.get("factor_solve_s",
                                                                           0.0)
                                          for p in phases)),
            "torque_points": int(len(problem.torque_times())) if settings.torque else 0,
            "worst_torque_ratio_1kHz": worst,
            "contact_constraints": int(sum(len(t) for t in problem.contacts.values())),
            "contacts_found_1kHz": int(sum(len(t) for t in contacts.values())),
            "deepest_contact_share": depth})
        report.status = status
        report.success = status in GOOD_STATUS
        # out of iterations: one more round from there (warm, with what the check flags)
        resume = status in ("Maximum_Iterations_Exceeded", "max_iter")
        if not (report.success or resume) or (report.success and not flagged.size
                                              and not contacts):
            break
        if round_ == settings.lazy_rounds:  # the solver used gaps the rounds did not close
            if not report.success:
                break
            if worst <= settings.torque_tolerance and not contacts:
                break  # points still flagged, but within what the result must meet
            report.success = False
            report.status = (f"{status}, but the 1 kHz re-check still finds "
                             f"torque up to {worst:.3f} x its limit and "
                             f"{sum(len(t) for t in contacts.values())} contact(s) between "
                             "the constrained points")
            break
        added = [flagged]
        problem.extra_times = np.unique(np.concatenate([problem.extra_times, flagged]))
        for pair, at in contacts.items():
            known = problem.contacts.get(pair, np.zeros(0))
            merged = np.unique(np.concatenate([known, at]))
            if len(merged) == len(known):  # contacts between the points already there
                merged = np.unique(np.concatenate([known, 0.5 * (known[1:] + known[:-1])]))
            problem.contacts[pair] = merged
            added.append(np.setdiff1d(merged, known))
        warm = x
        if swept and settings.solver == "interior" and depth > DEEP_CONTACT:
            # a check point on a capsule's axis, where no row knew of the pair: there the
            # clearance's gradient points nowhere useful and a re-solve from it stalls (CMU
            # 05_05 at half torque: hands 13.5 of 13.6 cm into the thighs, 6 rounds out of
            # iterations; 0.77-0.83 deep on the bench motion resolved from there); the whole
            # curve again from the sweep's, clear of every capsule
            warm, problem.frozen = sweep.control_points, held
            continue
        # a solved round: the next one re-solves only around what it adds (the rest of the
        # curve is held where this round put it, within every limit there at 1 kHz)
        problem.frozen = held
        if report.success and settings.lazy_reach:
            local = _held_rows(problem, np.concatenate(added), settings.lazy_reach, held)
            # (interior) most of the curve moves: the whole of it, uncapped
            if settings.solver != "interior" or _free_count(problem.K, local) <= \
                    LOCAL_SHARE * _free_count(problem.K, held):
                problem.frozen = local
    report.timings["total_s"] = time.perf_counter() - started
    report.constraints = ConstraintPoints(problem.extra_times.copy(),
                                          {p: at.copy() for p, at in problem.contacts.items()})
    return spline, report


def _objective(problem: Problem) -> str:
    """What ``optimize`` minimizes, in words (the report's ``objective``)."""
    weight = problem.settings.weight
    if problem.hand_term:
        return f"(13): squared angle error + {weight:g} x squared hand-position error"
    if weight > 0.0:
        return (f"(12): squared angle error (w = {weight:g} asked, but the motion has no "
                "hand positions)")
    return "(12): squared angle error"


def _check_constraints(constraints: ConstraintPoints, problem: Problem,
                       collision: CollisionModel | None) -> None:
    """A ``UserError`` unless every time is finite and on the curve and every contact
    names a pair of ``collision``."""
    start, end = problem.initial.start_time, problem.initial.end_time
    times = [("torque_times", np.asarray(constraints.torque_times, float))]
    times += [(f"contacts[{pair}]", np.asarray(at, float))
              for pair, at in constraints.contacts.items()]
    for name, at in times:
        if not (np.isfinite(at).all() and (at >= start - 1e-9).all()
                and (at <= end + 1e-9).all()):
            raise UserError(f"constraints.{name}: times must be finite and within the curve "
                            f"[{start:g}, {end:g}] s")
    pairs = len(collision.pairs) if collision is not None else 0
    for pair in constraints.contacts:
        if not (isinstance(pair, (int, np.integer)) and 0 <= pair < pairs):
            raise UserError(f"constraints.contacts: pair {pair!r} is not one of the capsule "
                            f"model's {pairs} pairs")


def _solve_round(problem: Problem, warm: np.ndarray, duals: tuple | None,
                 settings: OptimizationSettings, feasible: bool = False,
                 evaluator: Evaluator | None = None, local: bool = False,
                 resumed: bool = False):
    """One solve by the chosen backend (``_interior_round`` or ``_ipopt_round``);
    ``local``: a lazy round's re-solve of some control points, the others held. A whole
    interior-point solve that stalls (its line search finds no descent), or runs out of
    iterations in a round that ``resumed`` one out of iterations, is finished by IPOPT from
    where it stopped (its phase says so): CMU 05_02's raw reference on Talos at half torque,
    where the interior point's re-solves of the fine level ran 500 iterations twice without
    converging, and a marked level of ``hierarchy.levels`` (its unmarked periods held) that
    ran 500 iterations and then stalled; IPOPT solved both."""
    if settings.solver != "interior":
        return _ipopt_round(problem, warm, duals, settings, feasible)
    if local:
        return _interior_round(problem, warm, settings, evaluator,
                               min(LOCAL_ITERATIONS, settings.max_iter))
    x, phases, status, elapsed, _ = _interior_round(problem, warm, settings, evaluator,
                                                    settings.max_iter)
    if status in GOOD_STATUS or (status == "max_iter" and not resumed):
        return x, phases, status, elapsed, None
    x, more, status, more_s, duals = _ipopt_round(problem, x, None, settings)
    return x, phases + [{**phase, "solver": "ipopt"} for phase in more], status, \
        elapsed + more_s, duals


def _interior_round(problem: Problem, warm: np.ndarray, settings: OptimizationSettings,
                    evaluator: Evaluator | None, max_iter: int):
    """One banded interior-point solve from ``warm``, its multipliers cold (a lazy round's
    new rows are violated at the warm start: with the last round's multipliers its first
    steps were blocked at the bounds, 2-3x the iterations on the CMU motions). With
    ``interior_contacts: sequential`` the contact rows are linear, moved to each accepted
    iterate. Returns as ``_ipopt_round`` (no duals), the statistics of the solve with the
    time split (evaluations, assembly, factor and solves)."""
    sequential = settings.interior_contacts == "sequential" and bool(problem.contacts) \
        and evaluator is not None
    nlp = TrajectoryWindows(problem, warm, evaluator, linear_contacts=sequential)
    result = interior.solve(nlp, warm, interior.InteriorSettings(
        tolerance=settings.interior_tolerance, max_iter=max_iter,
        acceptable_decrease=settings.interior_acceptable,
        acceptable_complementarity=settings.interior_acceptable_complementarity),
        _progress_line if settings.progress else None,
        nlp.relinearize if sequential else None)
    if settings.progress:
        print(file=sys.stderr)
    phase = {"iter_count": result.iterations, "return_status": result.status,
             **result.timings}
    return result.x, [phase], result.status, result.timings["total_s"], None


def _progress_line(state: interior.Progress) -> None:
    print(f"\r  iteration {state.iteration:4d}  objective {state.objective:.6g}  worst row "
          f"violation {state.violation:.2e}  dual residual {state.dual_residual:.2e}  "
          f"mu {state.complementarity:.1e}  {state.elapsed_s:6.2f} s", end="",
          file=sys.stderr, flush=True)


def _ipopt_round(problem: Problem, warm: np.ndarray, duals: tuple | None,
                 settings: OptimizationSettings, feasible: bool = False):
    """One IPOPT solve from ``warm`` (with ``hessian: auto``: the objective's Hessian, then
    L-BFGS from where it stopped if it did not converge). Returns the control points, the
    statistics of each phase, the last phase's status, the solve time and the duals."""
    if settings.hessian != "auto":
        x, stats, elapsed, duals = problem.solve(warm, settings.hessian, None, duals,
                                                 feasible)
        return x, [stats], stats["return_status"], elapsed, duals
    x, stats, elapsed, duals = problem.solve(warm, "objective", AUTO_OBJECTIVE_ITERATIONS,
                                             duals, feasible)
    phases = [stats]
    if stats["return_status"] not in GOOD_STATUS:
        x, stats, more, duals = problem.solve(x, "lbfgs", None, duals)
        elapsed += more
        phases.append(stats)
    return x, phases, stats["return_status"], elapsed, duals


def torque_structure(tau: ca.Function) -> np.ndarray:
    """(J, J): which joints' angle, velocity or acceleration each joint's torque depends
    on (its ancestors and its subtree: an arm's torques do not move with the other arm or
    the head), from the symbolic dynamics' Jacobian sparsity."""
    state = [ca.SX.sym(name, tau.size1_in(k)) for k, name in enumerate("qva")]
    out = tau(*state)
    return np.any([np.array(ca.DM(ca.jacobian(out, x).sparsity(), 1)) > 0 for x in state],
                  axis=0)


def _dm(matrix: scipy.sparse.spmatrix) -> ca.DM:
    """A sparse DM from a scipy matrix's CSC arrays (CasADi's own conversion of a 1M-entry
    matrix: 0.7 s)."""
    matrix = scipy.sparse.csc_matrix(matrix)
    matrix.sum_duplicates()
    matrix.sort_indices()
    rows, columns = (int(n) for n in matrix.shape)
    return ca.DM(ca.Sparsity(rows, columns, matrix.indptr.tolist(), matrix.indices.tolist()),
                 matrix.data)


def holdable_start(robot: Robot, control_points: np.ndarray,
                   evaluator: Evaluator | None, settings: OptimizationSettings) -> bool:
    """Whether the curve's first posture q(t0) = (p0 + 4 p1 + p2) / 6 (eq. 1 at u = 0) is
    one the robot can stand at before it starts: capsules apart (with an ``evaluator``) and
    its gravity torque within ``1 - torque_margin`` of the limit (with ``settings.torque``)."""
    posture = (control_points[0] + 4.0 * control_points[1] + control_points[2]) / 6.0
    if evaluator is not None and evaluator.clearances(posture[None]).min() < 0.0:
        return False
    if not settings.torque:
        return True
    gravity = pin.computeGeneralizedGravity(robot.model, robot.data, posture)
    return bool(np.all(np.abs(gravity) <= (1.0 - settings.torque_margin) * robot.torque_limit))


def _free_count(count: int, held: np.ndarray | None) -> int:
    """How many of ``count`` rows of control points ``held`` (K,) leaves free (None: all)."""
    return count - (0 if held is None else int(held.sum()))


def _held_rows(problem: Problem, at: np.ndarray, reach: int, held: np.ndarray | None
               ) -> np.ndarray:
    """Rows of control points farther than ``reach`` from the segments of the times ``at``
    (and those ``held`` anyway)."""
    k, _ = bspline.locate(at, problem.start, problem.T, problem.K - 3)
    near = np.zeros(problem.K + 1, int)  # +1 / -1 at each window's ends, then a running sum
    np.add.at(near, np.maximum(k - reach, 0), 1)
    np.add.at(near, np.minimum(k + 4 + reach, problem.K), -1)
    out = np.cumsum(near)[:-1] == 0
    return out if held is None else out | held


def _recheck_samples(spline: Spline, x: np.ndarray, seen: np.ndarray, found: np.ndarray
                     ) -> np.ndarray:
    """Which 1 kHz samples (``verify.sample_times``) a re-check of control points ``x``
    (K, J) must measure again after one of ``seen`` that found something at times
    ``found``: those of every segment one of whose 4 control points moved, and of every
    segment a finding lies in (elsewhere the curve is exactly the one that passed)."""
    at = sample_times(spline, 1000.0)
    count = len(x) - 3
    segment = bspline.locate(at, spline.start_time, spline.knot_period, count)[0]
    moved = (x != seen).any(axis=1)
    again = moved[segment[:, None] + np.arange(4)].any(axis=1)
    if len(found):
        flagged = np.zeros(count, bool)
        flagged[bspline.locate(found, spline.start_time, spline.knot_period, count)[0]] = True
        again |= flagged[segment]
    return again


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The [start, stop) index ranges of ``mask``'s runs of True."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _contact_check(evaluator: Evaluator, spline: Spline, band: float, within: float = 0.0,
                   only: np.ndarray | None = None, rate: float = 1000.0
                   ) -> tuple[dict[int, np.ndarray], float]:
    """Per pair in contact (nearer than ``within``) at ``rate`` Hz, constraint times
    covering each contact interval and a quarter period around it, a quarter period apart
    (the optimizer would otherwise slide the contact to the next unconstrained instant).
    At each sample only the pairs within ``band`` of their capsule's deepest contact count
    (neighbouring check points follow it; the next round's re-check adds any that do not):
    3,000 constraints instead of 20,000 on CMU 93_03. Also the deepest contact's depth as a
    share of its pair's critical distance (0 without contacts). ``only`` (samples at ``rate``,)
    bool: the samples measured (``_recheck_samples``), each run of them on its own."""
    at = sample_times(spline, rate)
    period = float(np.diff(at).max())
    found = []
    for low, high in _runs(np.ones(len(at), bool) if only is None else only):
        q, qd, qdd = (spline.evaluate(at[low:high], d) for d in range(3))
        run, pairs, clear = evaluator.close_pairs(q, qd, qdd, period, within)
        found.append((run + low, pairs, clear))
    samples, pairs, clear = (np.concatenate(parts) for parts in zip(*found)) if found else (
        np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    # each capsule's worst contacts only, per sample
    group = np.unique(samples * len(evaluator.model.capsules) + evaluator.pair_capsule[pairs],
                      return_inverse=True)[1]
    worst = np.full(group.max(initial=-1) + 1, np.inf)
    np.minimum.at(worst, group, clear)
    keep = clear <= worst[group] + band
    step = spline.knot_period / 4.0
    grid = np.unique(np.stack([pairs[keep], np.round(at[samples[keep]] / step)], axis=1),
                     axis=0)
    grid = np.unique(np.concatenate([grid + [0, shift] for shift in (-1, 0, 1)]), axis=0)
    out = {}
    cuts = np.flatnonzero(np.diff(grid[:, 0])) + 1
    for block in np.split(grid, cuts) if len(grid) else []:
        out[int(block[0, 0])] = np.clip(block[:, 1] * step, spline.start_time,
                                        spline.end_time)
    return out, float(np.max(-clear / evaluator.critical[pairs], initial=0.0))


class RneaDerivatives(ca.Callback):
    """(q, qd, qdd), each (J, n): the n points' d tau/dq, d tau/dqd, d tau/dqdd side by side,
    each (J, J n), from ``pinocchio.computeRNEADerivatives`` (armature included, as in
    ``dynamics.inverse_dynamics``)."""

    def __init__(self, robot: Robot, points: int):
        ca.Callback.__init__(self)
        self.model, self.data = robot.model, robot.model.createData()
        self.joints, self.points = robot.n_joints, points
        self.construct("rnea_derivatives", {"enable_fd": False})

    def get_n_in(self) -> int:
        return 3

    def get_n_out(self) -> int:
        return 3

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.joints, self.points)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.joints, self.joints * self.points)

    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg, res) -> int:
        """On CasADi's own (column-major) buffers: no DM conversions (7 ms per output for
        375 points otherwise)."""
        J, n = self.joints, self.points
        q, v, a = (np.frombuffer(x, dtype=np.float64).reshape(n, J) for x in arg)
        # output (J, J n) column-major: point i's block at [i], stored transposed
        out = [np.frombuffer(x, dtype=np.float64).reshape(n, J, J) for x in res]
        for i in range(n):
            partials = pin.computeRNEADerivatives(self.model, self.data, q[i], v[i], a[i])
            for block, partial in zip(out, partials):
                block[i] = partial.T
        mirror_upper_triangle(out[2].transpose(0, 2, 1))  # the mass matrices (untransposed)
        return 0


def _torque_ratios(robot: Robot, spline: Spline, only: np.ndarray | None = None,
                   known: np.ndarray | None = None) -> np.ndarray:
    """The largest |tau| / limit over the joints at each 1 kHz sample (samples,), by
    ``pinocchio.rnea``; with ``only`` (samples,) bool measured there alone, the others
    taken from ``known`` (a check of the same curve there)."""
    at = sample_times(spline, 1000.0)
    if only is None or known is None:
        only, known = np.ones(len(at), bool), np.zeros(len(at))
    ratio = known.copy()
    if only.any():
        tau = torques(robot.model, *(spline.evaluate(at[only], d) for d in range(3)))
        ratio[only] = (np.abs(tau) / robot.torque_limit).max(axis=1)
    return ratio


def _torque_check(robot: Robot, spline: Spline, tolerance: float,
                  ratio: np.ndarray | None = None):
    """Worst |tau| / limit at 1 kHz (``ratio``: ``_torque_ratios``' values), and the times
    to constrain next: each local maximum above ``tolerance`` and the points an eighth of
    a period either side of it (a lone point lets the solver move the peak next to it)."""
    at = sample_times(spline, 1000.0)
    ratio = _torque_ratios(robot, spline) if ratio is None else ratio
    over = ratio > tolerance
    peaks = at[over & (ratio >= np.roll(ratio, 1)) & (ratio >= np.roll(ratio, -1))]
    side = spline.knot_period / 8.0
    flagged = np.concatenate([peaks - side, peaks, peaks + side])
    return float(ratio.max()), np.clip(flagged, spline.start_time, spline.end_time)
