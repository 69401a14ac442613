"""Retargeting a performer's BVH motion to a robot's upper body by per-frame inverse kinematics.

Everything is expressed in the performer's *hips frame* (x forward, y left, z up, built from the
skeleton's rest pose), which is mapped onto the robot's fixed pelvis frame. Per frame the IK
matches, in the least-squares sense:

- the torso (chest) orientation relative to the hips, and the head orientation;
- per arm the upper-arm, forearm and hand *directions* (so elbow and wrist land where the
  performer's would after scaling each segment to the robot's length), and the elbow's
  flexion axis. The performer's flexion axis is upper arm x forearm; where the arm is nearly
  straight it blends into a hinge axis fixed in the upper arm (estimated once from the bent
  frames and carried by the upper arm's rotation), so it stays defined. It fixes the humeral
  rotation and the side the robot's elbow bends to: no flip through a straight arm.

The raw angles Theta(n) are NOT clipped to the robot's limits: enforcing them is the job of the
approaches. Continuity comes from warm-starting every frame at the previous solution with a
small pull towards it (no branch flips where a direction is degenerate, e.g. a straight arm).
The scaled hand positions Pos(n) of objective (13) are the robot's shoulder plus the performer's
shoulder-to-wrist vector scaled by the ratio of arm lengths.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
import scipy.ndimage

from splinemotion import bvh
from splinemotion.collision import CollisionModel, default_model, joint_frame
from splinemotion.dynamics import joint_axis
from splinemotion.errors import UserError
from splinemotion.feasible import FeasibleIk, FeasibleSettings, feasible_settings
from splinemotion.ik_function import IkRows, normal_equations
from splinemotion.output import atomic_savez
from splinemotion.result import check_names, check_numeric, check_performer, load_npz
from splinemotion.robot import Robot, load_spec
from splinemotion.skeleton import SkeletonMap, pick

#: Weight of the upper-arm hinge axis in the elbow axis: it takes over below ~10 deg of bend.
HINGE_BLEND = np.sin(np.radians(10.0))


@dataclass(frozen=True)
class HumanFeatures:
    """What the IK matches, per frame, in the performer's hips frame (x forward, y left, z
    up), or the robot's base frame after ``in_base``."""

    times: np.ndarray  # (N,)
    torso: np.ndarray  # (N, 3, 3) chest frame relative to the hips frame
    head: np.ndarray  # (N, 3, 3) head frame relative to the hips frame
    directions: dict[str, np.ndarray]  # "<side>_<segment>" -> (N, 3) unit vectors
    elbow_axes: dict[str, np.ndarray]  # side -> (N, 3) unit flexion axis (upper x forearm)
    shoulder_to_wrist: dict[str, np.ndarray]  # side -> (N, 3), performer's length unit
    arm_length: dict[str, float]  # side -> upper arm + forearm at rest, same unit
    skeleton: SkeletonMap  # the map that read the BVH (its unit: metres_per_unit)
    body: np.ndarray  # (N, B, 3) every BVH joint, from the first frame's shoulder midpoint
    body_parents: np.ndarray  # (B,) parent joint of each, -1 for the root

    def in_base(self, rotation: np.ndarray) -> HumanFeatures:
        """The same features in a robot base frame whose axes are ``rotation`` (3, 3) @ the
        hips frame's (columns: the base's forward, left and up in its own coordinates)."""
        if np.array_equal(rotation, np.eye(3)):
            return self
        return replace(self, torso=rotation @ self.torso @ rotation.T,
                       head=rotation @ self.head @ rotation.T,
                       directions={k: v @ rotation.T for k, v in self.directions.items()},
                       elbow_axes={k: v @ rotation.T for k, v in self.elbow_axes.items()},
                       shoulder_to_wrist={k: v @ rotation.T
                                          for k, v in self.shoulder_to_wrist.items()},
                       body=self.body @ rotation.T)


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise UserError("degenerate skeleton: two mapped joints coincide")
    return v / norm


def human_features(motion: bvh.Motion, skeleton: SkeletonMap | None = None) -> HumanFeatures:
    """Torso/head orientations and arm directions of every frame (vectorized over frames),
    the BVH read through ``skeleton`` (default: the built-in map that fits, ``pick``)."""
    skeleton = skeleton or pick(motion)
    points = skeleton.resolve(motion)
    rest = bvh.rest_positions(motion)
    up = _unit(rest[points["chest"]] - rest[points["hips"]])
    left = rest[points["left_hip"]] - rest[points["right_hip"]]
    left = _unit(left - left.dot(up) * up)
    canonical = np.column_stack([np.cross(left, up), left, up])  # rest x-fwd, y-left, z-up
    positions, rotations = bvh.forward_kinematics(motion)
    hips = rotations[:, points["hips"]] @ canonical  # (N, 3, 3) hips frame in the BVH world

    def relative(point: str) -> np.ndarray:
        return np.swapaxes(hips, 1, 2) @ rotations[:, points[point]] @ canonical

    def in_hips(vectors: np.ndarray) -> np.ndarray:
        return np.einsum("nji,nj->ni", hips, vectors)

    directions, elbow_axes, shoulder_to_wrist, arm_length = {}, {}, {}, {}
    for side in ("left", "right"):
        chain = [points[f"{side}_{p}"] for p in ("shoulder", "elbow", "wrist", "hand")]
        for segment, (a, b) in zip(("upper_arm", "forearm", "hand"), zip(chain, chain[1:])):
            directions[f"{side}_{segment}"] = _unit(in_hips(positions[:, b] - positions[:, a]))
        flexion = np.cross(directions[f"{side}_upper_arm"], directions[f"{side}_forearm"])
        bent = np.linalg.norm(flexion, axis=1) > np.sin(np.radians(20.0))
        if not bent.any():
            bent = np.linalg.norm(flexion, axis=1) >= np.linalg.norm(flexion, axis=1).max()
        upper = np.swapaxes(hips, 1, 2) @ rotations[:, chain[0]]  # upper arm in the hips frame
        hinge = upper @ _unit(np.einsum("nji,nj->i", upper[bent], _unit(flexion[bent])))
        elbow_axes[side] = _unit(flexion + HINGE_BLEND * hinge)
        shoulder_to_wrist[side] = in_hips(positions[:, chain[2]] - positions[:, chain[0]])
        arm_length[side] = float(np.linalg.norm(rest[chain[1]] - rest[chain[0]])
                                 + np.linalg.norm(rest[chain[2]] - rest[chain[1]]))
    body = np.einsum("nji,nbj->nbi", hips, positions - positions[:, points["hips"], None])
    body -= 0.5 * (body[0, points["left_shoulder"]] + body[0, points["right_shoulder"]])
    return HumanFeatures(motion.times, relative("chest"), relative("head"), directions,
                         elbow_axes, shoulder_to_wrist, arm_length, skeleton, body,
                         np.asarray(motion.parents, int))


@dataclass
class IkSettings:
    """Weights of the per-frame IK (dimensionless residuals: radians and unit vectors)."""

    torso: float = 1.0
    head: float = 0.7
    arm: float = 1.0
    hand: float = 0.3
    #: scaled shoulder-to-wrist vector (per arm length; 0: not matched, the paper's Theta(n))
    hand_position: float = 0.0
    guide: float = 0.0  # pull (per squared rad) towards targets["guide"], when given
    previous: float = 1e-2  # pull towards the previous frame's solution (continuity)
    rest: float = 1e-4  # pull towards the initial posture (redundant directions)
    elbow: float = 1.0
    limits: float = 1e-2  # beyond a limit only: breaks ties between poses alike (branches)
    iterations: int = 30
    first_iterations: int = 300
    first_starts: int = 16  # the first frame is solved from this many postures, best kept
    step_margin: float = 0.02  # rad a joint may step per frame beyond the performer's step
    step_window: float = 0.1  # s around a frame where the performer's step is looked up
    tolerance: float = 1e-9


#: The arm segments whose directions the IK matches, in the order of ``arm_directions``.
ARM_SEGMENTS = tuple(f"{side}_{segment}" for side in ("left", "right")
                     for segment in ("upper_arm", "forearm", "hand"))


@dataclass
class RetargetedMotion:
    """The reference joint angles (feasible or the raw Theta(n)), the scaled hand positions
    Pos(n) and the performer's arm directions (motion.npz)."""

    robot: str
    joint_names: list[str]
    times: np.ndarray  # (N,)
    angles: np.ndarray  # (N, J), rad
    hand_frames: list[str]
    hand_positions: np.ndarray  # (N, H, 3), m, robot base frame
    source: str
    stats: dict = field(default_factory=dict)
    mode: str = "raw"  # "feasible" (within the limits) or "raw" (the paper's Theta(n))
    arm_directions: np.ndarray | None = None  # (N, 6, 3) performer's, ARM_SEGMENTS order
    performer_points: np.ndarray | None = None  # (N, B, 3) m, base frame, see result.py
    performer_parents: np.ndarray | None = None  # (B,)

    def save(self, path: str | Path) -> None:
        extra = {} if self.arm_directions is None else {"arm_directions": self.arm_directions}
        if self.performer_points is not None and self.performer_parents is not None:
            extra.update(performer_points=self.performer_points,
                         performer_parents=self.performer_parents)
        atomic_savez(path, robot=self.robot, joint_names=np.array(self.joint_names),
                     time=self.times, angles=self.angles,
                     hand_frames=np.array(self.hand_frames),
                     hand_positions=self.hand_positions, source=self.source,
                     mode=self.mode, **extra)

    @classmethod
    def load(cls, path: str | Path) -> RetargetedMotion:
        """Read motion.npz; shapes, finiteness, increasing times and the robot's name are
        checked (a :class:`UserError` names the file and the field)."""
        data = load_npz(path, ("robot", "joint_names", "time", "angles", "hand_frames",
                               "hand_positions", "source"))
        mode = str(data.get("mode", "raw"))
        if mode not in MODES:
            raise UserError(f"{path}: mode {mode!r} unknown; allowed: {', '.join(MODES)}")
        robot = str(data["robot"])
        if data["robot"].ndim != 0:
            raise UserError(f"{path}: robot must be a text")
        try:
            load_spec(robot)  # a bundled robot or a spec file that still loads
        except UserError as exc:
            raise UserError(f"{path}: {exc}") from None
        check_names(path, data, ("joint_names", "hand_frames"))
        check_numeric(path, data, ("time", "angles", "hand_positions", "arm_directions",
                                   "performer_points", "performer_parents"))
        n, joints, hands = len(data["time"]), len(data["joint_names"]), len(data["hand_frames"])
        shapes = {"time": (n,), "angles": (n, joints), "hand_positions": (n, hands, 3)}
        if "arm_directions" in data:
            shapes["arm_directions"] = (n, 6, 3)
        for key, shape in shapes.items():
            if data[key].shape != shape:
                raise UserError(f"{path}: {key} has shape {data[key].shape}, expected {shape}")
            if not np.all(np.isfinite(data[key])):
                raise UserError(f"{path}: {key} holds a non-finite value")
        if n < 2 or np.any(np.diff(data["time"]) <= 0):
            raise UserError(f"{path}: time must hold at least 2 samples, increasing")
        check_performer(path, data.get("performer_points"), data.get("performer_parents"), n)
        return cls(str(data["robot"]), [str(n) for n in data["joint_names"]], data["time"],
                   data["angles"], [str(n) for n in data["hand_frames"]],
                   data["hand_positions"], str(data["source"]), mode=mode,
                   arm_directions=data.get("arm_directions"),
                   performer_points=data.get("performer_points"),
                   performer_parents=data.get("performer_parents"))


@dataclass
class Normal:
    """A least-squares cost |r(q)|^2 at one posture and its Gauss-Newton model: the half
    gradient J' r (J,) and J' J (J, J)."""

    cost: float
    gradient: np.ndarray
    hessian: np.ndarray


class _Ik:
    """Levenberg-Marquardt on stacked weighted residuals, with Pinocchio's Jacobians."""

    def __init__(self, robot: Robot, settings: IkSettings):
        self.robot, self.s = robot, settings
        self.model, self.data = robot.model, robot.model.createData()
        spec = robot.spec
        self.torso = robot.frame_id(spec.torso_frame)
        self.head = robot.frame_id(spec.head_frame) if spec.head_frame else None
        self.arms = {a.side: [robot.frame_id(f) for f in (a.shoulder, a.elbow, a.wrist, a.hand)]
                     for a in spec.arms}
        span = robot.position_upper - robot.position_lower
        self.q_init = np.clip(np.zeros(robot.n_joints), robot.position_lower + 0.15 * span,
                              robot.position_upper - 0.15 * span)
        pin.framesForwardKinematics(self.model, self.data, np.zeros(robot.n_joints))
        self.rest_rotation = {f: self.data.oMf[f].rotation.copy()
                              for f in (self.torso, self.head) if f is not None}
        self.lengths = {side: [np.linalg.norm(self.data.oMf[b].translation
                                              - self.data.oMf[a].translation)
                               for a, b in zip(ids, ids[1:])] for side, ids in self.arms.items()}
        self.elbows = {arm.side: self._elbow(arm) for arm in spec.arms}
        # the arm rows are linear in the arm frames' positions (shoulder, elbow, wrist, hand
        # of each arm, stacked): per arm its three segment vectors per their length (against
        # the performer's unit directions) and, with hand_position, the shoulder-to-wrist
        # vector per the arm's length (against the performer's, scaled)
        self.arm_frames = [f for ids in self.arms.values() for f in ids]
        rows, weights = [], []
        for k, lengths in enumerate(self.lengths.values()):
            goal = [settings.arm, settings.arm, settings.hand]  # per unit direction
            block = np.zeros((3 + (settings.hand_position > 0), len(self.arm_frames)))
            for segment, length in enumerate(lengths):
                block[segment, 4 * k + segment + np.array([1, 0])] = np.array(
                    [1.0, -1.0]) * goal[segment] / length
            if settings.hand_position > 0:
                goal.append(settings.hand_position / float(lengths[0] + lengths[1]))  # per metre
                block[3, 4 * k + np.array([2, 0])] = np.array([1.0, -1.0]) * goal[3]
            rows.append(block)
            weights += goal
        self.goal_weights = np.array(weights)  # (rows,): of the performer's vectors
        self.arm_map = np.vstack(rows)  # (rows, arm frames)
        self._build_residual()

    def _build_residual(self) -> None:
        """The CasADi normal equations (``ik_function``), evaluated in place: one input
        vector (its slots by argument name), one dense output [r; J' r; vec(J' J)]."""
        model, s = self.model, self.s
        orientation = [self.torso] + ([self.head] if self.head is not None else [])
        names = [model.frames[f].name for f in (*orientation, *self.arm_frames)]
        rows = IkRows(tuple(names[:len(orientation)]), (s.torso, s.head)[:len(orientation)],
                      tuple(names[len(orientation):]), self.arm_map,
                      tuple(joint_frame(model, joint) for joint, _, _ in self.elbows.values()),
                      np.array([sign * axis for _, axis, sign in self.elbows.values()]),
                      s.elbow, s.rest, self.q_init, s.limits, self.robot.position_lower,
                      self.robot.position_upper)
        function = normal_equations(model, rows)
        self._rows = function.size1_out(0)
        sizes = [function.numel_in(k) for k in range(function.n_in())]
        edges = np.cumsum([0, *sizes])
        self._slots = {function.name_in(k): slice(edges[k], edges[k + 1])
                       for k in range(function.n_in())}
        inputs = [ca.SX.sym(function.name_in(k), function.sparsity_in(k))
                  for k in range(function.n_in())]
        packed = ca.Function("ik_packed", [ca.vertcat(*[ca.vec(x) for x in inputs])],
                             [ca.densify(ca.vertcat(*[ca.vec(y) for y in function(*inputs)]))])
        self._input, self._output = np.zeros(edges[-1]), np.zeros(packed.numel_out(0))
        buffer, self._evaluate = packed.buffer()
        # (casadi's stubs ask for a byte size its binding does not take)
        bind: Any = buffer
        bind.set_arg(0, self._input.data)
        bind.set_res(0, self._output.data)
        self._buffer = buffer  # kept alive with the arrays it points to

    def arm_scale(self, side: str, human: HumanFeatures) -> float:
        """Robot arm length (upper arm + forearm) over the performer's."""
        return float(self.lengths[side][0] + self.lengths[side][1]) / human.arm_length[side]

    def _elbow(self, arm):
        """(joint id, axis in the joint frame, sign) of the elbow: the sign makes
        ``sign * axis`` the flexion axis (upper arm x forearm) when the elbow bends the way
        its limits allow (at mid-range)."""
        model, data = self.model, self.data
        if arm.elbow_joint not in self.robot.joint_names:
            raise UserError(f"the elbow joint {arm.elbow_joint!r} must be controlled to "
                            "retarget the arms")
        joint = model.getJointId(arm.elbow_joint)
        kind, axis = joint_axis(model.joints[joint])
        q = self.q_init.copy()
        j = self.robot.joint_names.index(arm.elbow_joint)
        q[j] = 0.5 * (self.robot.position_lower[j] + self.robot.position_upper[j])
        pin.framesForwardKinematics(model, data, q)
        s, e, w = (data.oMf[f].translation for f in self.arms[arm.side][:3])
        flexion = np.cross(e - s, w - e)
        return joint, axis, float(np.sign(flexion @ data.oMi[joint].rotation @ axis))

    def residual(self, q: np.ndarray, targets: dict,
                 previous_weight: float | None = None) -> Normal:
        """The IK's weighted least squares at posture ``q`` (J,) rad, as :class:`Normal`:
        the task rows (orientations, arm segments, hand vector, elbow axes) plus the
        diagonal pulls (previous frame, rest, past a limit, guide), one evaluation of
        ``ik_function.normal_equations`` (the derivatives come with the cost: one call)."""
        s, buffer, at = self.s, self._input, self._slots
        buffer[at["q"]] = q
        for key in ("orientation_targets", "arm_goal", "elbow_targets", "previous"):
            buffer[at[key]] = targets[key]
        guided = "guide" in targets and s.guide > 0.0
        buffer[at["guide"]] = targets["guide"] if guided else q
        buffer[at["pull_weights"]] = (s.previous if previous_weight is None
                                      else previous_weight, s.guide if guided else 0.0)
        self._evaluate()
        r = self._output[: self._rows]
        n = len(q)
        return Normal(float(r @ r), self._output[self._rows:self._rows + n].copy(),
                      self._output[self._rows + n:].reshape(n, n).copy())

    def starts(self) -> list[np.ndarray]:
        """The first frame's starting postures: q_init, then random postures in the limits
        (the same every run)."""
        rng = np.random.default_rng(0)
        return [self.q_init] + [rng.uniform(self.robot.position_lower,
                                            self.robot.position_upper)
                                for _ in range(self.s.first_starts - 1)]

    def first_frame(self, targets) -> np.ndarray:
        """Best of several starts (``starts``): the first frame picks the branch every later
        frame continues."""
        best, best_cost = self.q_init, np.inf
        for q0 in self.starts():
            q = self.q_init.copy()
            for _ in range(3):  # re-centre the pull on the solution: only the task counts
                targets["previous"] = q0
                q = self.solve(q0, targets, self.s.first_iterations)
                q0 = q
            cost = self.residual(q, targets).cost
            if cost < best_cost:
                best, best_cost = q, cost
        return best

    def track(self, previous, targets, bound):
        """Solve one frame, its largest joint step at most ``bound``: near a singularity the
        pull towards the previous frame is raised (damped least squares) until it is, and the
        step is capped as a last resort. No jump, no branch flip."""
        weight = self.s.previous
        for _ in range(12):
            q = self.solve(previous, targets, self.s.iterations, weight)
            if np.abs(q - previous).max() <= bound:
                return q
            weight *= 4.0
        return previous + np.clip(q - previous, -bound, bound)

    def solve(self, q, targets, iterations, previous_weight=None):
        damping = 1e-4
        normal = self.residual(q, targets, previous_weight=previous_weight)
        for _ in range(iterations):
            hessian = normal.hessian
            step = -np.linalg.solve(hessian + damping * np.diag(np.diag(hessian) + 1e-9),
                                    normal.gradient)
            trial = q + step
            tried = self.residual(trial, targets, previous_weight)  # J'r and J'J with it
            if tried.cost < normal.cost:
                q, damping = trial, max(damping / 3.0, 1e-7)
                improvement, normal = normal.cost - tried.cost, tried
                if np.abs(step).max() < self.s.tolerance or improvement < 1e-14:
                    break
            else:
                damping *= 4.0
                if damping > 1e8:
                    break
        return q


MODES = ("feasible", "raw")


def retarget(motion: bvh.Motion, robot: Robot, settings: IkSettings | None = None,
             mode: str = "feasible", collision: CollisionModel | None = None,
             feasible: FeasibleSettings | None = None, skeleton: SkeletonMap | None = None
             ) -> RetargetedMotion:
    """One posture per BVH frame for the robot's controlled joints, and Pos(n); the BVH read
    through ``skeleton`` (default: the built-in map that fits its joint names).

    ``mode="raw"``: the paper's Theta(n), the IK with no regard for the limits.
    ``mode="feasible"``: within the angle limits and the capsule model ``collision`` (default:
    the robot's own), see ``splinemotion.feasible``."""
    if mode not in MODES:
        raise UserError(f"retarget mode {mode!r} unknown; allowed: {', '.join(MODES)}")
    settings = settings or IkSettings()
    human = human_features(motion, skeleton).in_base(robot.spec.base_rotation)
    if mode == "feasible":
        feasible = feasible or FeasibleSettings()
        settings = feasible_settings(settings, feasible)
    ik = _Ik(robot, settings)
    solver = None
    if mode == "feasible" and feasible is not None:
        solver = FeasibleIk(ik, collision or default_model(robot.spec.source), feasible)
    n = len(human.times)
    angles = np.zeros((n, robot.n_joints))
    bounds = step_bounds(human, settings)
    frame_seconds = np.zeros(n)
    frame_targets = FrameTargets(ik, human)
    q = ik.q_init.copy()
    for i in range(n):
        tick = time.perf_counter()
        targets = frame_targets.at(i, q)
        if i == 0:
            q = ik.first_frame(targets)
            if solver is not None:
                q = solver.first(targets, [q, *ik.starts()])
        elif solver is None:
            q = ik.track(q, targets, bounds[i - 1])
        else:
            q = solver.track(q, targets, bounds[i - 1], human.times[i] - human.times[i - 1])
        angles[i] = q
        frame_seconds[i] = time.perf_counter() - tick
    points = _robot_points(robot, ik, angles)
    hand_frames, hand_positions = _hand_positions(ik, human, points)
    errors = direction_errors(human, points)
    stats = continuity(angles, human, settings, robot.velocity_limit)
    stats.update(skeleton_map=human.skeleton.name, performer_arm_length_m={
        side: length * human.skeleton.metres_per_unit
        for side, length in human.arm_length.items()})
    stats.update(arm_direction_error_rms_deg=float(np.degrees(np.sqrt((errors**2).mean()))),
                 arm_direction_error_max_deg=float(np.degrees(errors.max())),
                 frame_ms_median=float(1e3 * np.median(frame_seconds[1:]))
                 if n > 1 else 0.0,
                 frame_ms_p99=float(1e3 * np.percentile(frame_seconds[1:], 99))
                 if n > 1 else 0.0)
    if solver is not None:
        stats.update(rejected_steps=solver.rejected,
                     relaxed_rows=len(solver.relaxed))
    return RetargetedMotion(robot.spec.source, list(robot.joint_names), human.times, angles,
                            hand_frames, hand_positions, motion.path, stats, mode,
                            _arm_directions(human), _performer_points(ik, human, points),
                            human.body_parents)


class FrameTargets:
    """What each frame's IK matches (see ``_Ik.residual``), for every frame at once, laid
    out as ``ik_function.normal_equations`` takes them (matrices column by column)."""

    def __init__(self, ik: _Ik, human: HumanFeatures):
        goal = []
        for side in ik.arms:
            goal += [human.directions[f"{side}_{segment}"]
                     for segment in ("upper_arm", "forearm", "hand")]
            if ik.s.hand_position > 0:
                goal.append(ik.arm_scale(side, human) * human.shoulder_to_wrist[side])
        # (N, rows, 3), weighted as ``_Ik.arm_map`` weighs the robot's; stored per column
        weighted = ik.goal_weights[None, :, None] * np.stack(goal, axis=1)
        self.arm_goal = weighted.transpose(0, 2, 1).reshape(len(human.times), -1)
        rotations = [human.torso @ ik.rest_rotation[ik.torso]]
        if ik.head is not None:
            rotations.append(human.head @ ik.rest_rotation[ik.head])
        self.orientation = np.concatenate([r.transpose(0, 2, 1).reshape(len(r), -1)
                                           for r in rotations], axis=1)
        self.elbow = np.concatenate([human.elbow_axes[side] for side in ik.elbows], axis=1)

    def at(self, i: int, previous: np.ndarray) -> dict:
        """Frame ``i``'s targets, pulled towards ``previous``."""
        return {"orientation_targets": self.orientation[i], "arm_goal": self.arm_goal[i],
                "elbow_targets": self.elbow[i], "previous": previous}


def _arm_directions(human: HumanFeatures) -> np.ndarray:
    """The performer's arm-segment unit vectors (N, 6, 3), in ``ARM_SEGMENTS`` order."""
    return np.stack([human.directions[name] for name in ARM_SEGMENTS], axis=1)


def _performer_points(ik: _Ik, human: HumanFeatures, points: dict[str, np.ndarray]
                      ) -> np.ndarray:
    """The performer's whole skeleton (N, B, 3) in metres in the base frame: scaled by the
    mean of the arms' scales, its first shoulder midpoint on the robot's first one."""
    scale = np.mean([ik.arm_scale(side, human) for side in ik.arms])
    shoulders = np.mean([p[0, 0] for p in points.values()], axis=0)
    return scale * human.body + shoulders


def _robot_points(robot: Robot, ik: _Ik, angles: np.ndarray) -> dict[str, np.ndarray]:
    """Shoulder, elbow, wrist and hand positions (N, 4, 3) of each arm at every frame."""
    points = {side: np.zeros((len(angles), 4, 3)) for side in ik.arms}
    for i, q in enumerate(angles):
        pin.framesForwardKinematics(robot.model, robot.data, q)
        for side, ids in ik.arms.items():
            points[side][i] = [robot.data.oMf[f].translation for f in ids]
    return points


def _hand_positions(ik: _Ik, human: HumanFeatures, points: dict[str, np.ndarray]):
    """Pos(n): robot shoulder at the reference posture + the performer's shoulder-to-wrist
    vector scaled to the robot's arm."""
    frames, positions = [], []
    for side, ids in ik.arms.items():
        frames.append(ik.model.frames[ids[2]].name)
        positions.append(points[side][:, 0]
                         + ik.arm_scale(side, human) * human.shoulder_to_wrist[side])
    return frames, np.stack(positions, axis=1)


def direction_errors(human: HumanFeatures, points: dict[str, np.ndarray]) -> np.ndarray:
    """Angle (rad) between each robot arm segment and the performer's, shape (N, 6)."""
    errors = []
    for side, p in points.items():
        for k, segment in enumerate(("upper_arm", "forearm", "hand")):
            robot_dir = _unit(p[:, k + 1] - p[:, k])
            cos = np.einsum("ni,ni->n", robot_dir, human.directions[f"{side}_{segment}"])
            errors.append(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.column_stack(errors)


def human_steps(human: HumanFeatures) -> np.ndarray:
    """The performer's step between consecutive frames, shape (N-1,): the largest angle (rad)
    any matched quantity turns, i.e. the torso and head rotations (geodesic angle), each
    arm-segment direction and each elbow flexion axis."""
    vectors = [*human.directions.values(), *human.elbow_axes.values()]
    turns = [np.arccos(np.clip(np.einsum("ni,ni->n", d[1:], d[:-1]), -1.0, 1.0))
             for d in vectors]
    for rot in (human.torso, human.head):
        relative = np.einsum("nji,njk->nik", rot[:-1], rot[1:])
        cos = (np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0
        turns.append(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.max(turns, axis=0)


def step_bounds(human: HumanFeatures, settings: IkSettings) -> np.ndarray:
    """Largest joint step allowed between frames n and n+1, shape (N-1,): the performer's
    largest step within +-``step_window`` seconds, plus ``step_margin``, and never more than
    the performer's largest step in the clip."""
    steps = human_steps(human)
    frames = int(round(settings.step_window / np.median(np.diff(human.times))))
    local = scipy.ndimage.maximum_filter1d(steps, 2 * frames + 1, mode="nearest")
    return np.minimum(local + settings.step_margin, steps.max())


def continuity(angles: np.ndarray, human: HumanFeatures, settings: IkSettings,
               velocity_limit: np.ndarray) -> dict:
    """The robot's largest frame-to-frame joint change against the performer's, and its
    fastest frame-to-frame joint speed over ``velocity_limit`` (J,) rad/s (the feasible
    reference: at most ``velocity_share``)."""
    change = np.abs(np.diff(angles, axis=0))
    robot_step = change.max(axis=1)
    speed = change / np.diff(human.times)[:, None]
    return {"max_joint_step": float(robot_step.max()),
            "max_frame_velocity_ratio": float((speed / velocity_limit).max()),
            "max_human_step": float(human_steps(human).max()),
            "worst_step_frame": int(robot_step.argmax()),
            "max_step_over_bound": float((robot_step - step_bounds(human, settings)).max())}
