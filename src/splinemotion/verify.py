"""Independent re-check of a result file: dense sampling with Pinocchio's numeric algorithms.

Nothing here uses the CasADi expressions the approaches optimize with: the curve is rebuilt
from ``trajectory.npz`` alone, the torque comes from ``pinocchio.rnea`` (armature included),
and the self-collision check runs on the URDF's own collision meshes through coal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.collision import Evaluator
from splinemotion.errors import UserError
from splinemotion.mesh_check import PairCheck, mesh_distances
from splinemotion.result import Result
from splinemotion.robot import Robot, load_robot, looser_than_urdf
from splinemotion.validation import SAMPLE_RATE, Range, at_least, check_number

MAX_SAMPLE_VALUES = 50_000_000  # samples x joints the dense re-check may hold (400 MB/array)


@dataclass(frozen=True)
class Tolerances:
    """How far past a limit a sample may go before the check fails; each must be finite and
    within the range below (a looser tolerance would hide a violation)."""

    angle: float = 1e-6  # rad beyond the position limits, in [0, 0.1]
    velocity: float = 1.005  # ratio |qd| / limit, in (0, 1.5]
    torque: float = 1.01  # ratio |tau| / limit, in (0, 1.5]
    distance: float = 0.0  # m: mesh pairs must stay farther apart than this, in [0, 0.1]
    acceleration: float = 1.005  # ratio |qdd| / limit (where a joint has one), in (0, 1.5]

    RANGES: ClassVar[dict[str, Range]] = {
        "angle": at_least(0.0, 0.1, "rad"), "velocity": Range(0.0, 1.5),
        "acceleration": Range(0.0, 1.5),
        "torque": Range(0.0, 1.5), "distance": at_least(0.0, 0.1, "m")}

    def __post_init__(self) -> None:
        for name, allowed in self.RANGES.items():
            check_number(f"{name} tolerance", getattr(self, name), allowed)


@dataclass
class JointCheck:
    name: str
    angle_min: float
    angle_max: float
    lower: float
    upper: float
    angle_excess: float  # rad beyond the nearest limit (<= 0 when inside)
    angle_excess_time: float
    velocity_ratio: float  # max |qd| / limit
    velocity_time: float
    torque_ratio: float  # max |tau| / limit
    torque_time: float
    acceleration_ratio: float | None = None  # max |qdd| / limit (None: the joint has none)
    acceleration_time: float | None = None


@dataclass
class CapsuleCheck:
    pair: str  # "check point / capsule"
    min_clearance: float  # m: distance minus critical distance (< 0: collision)
    time: float


LIMITS = ("angle", "velocity", "torque", "collision")


@dataclass
class Verification:
    """What the dense re-check found. ``passed``: no limit it checked is exceeded and nothing
    stopped it from checking; ``complete``: it checked all four limits (``LIMITS``)."""

    rate: float
    samples: int
    tolerances: Tolerances
    joints: list[JointCheck]
    pairs: list[PairCheck] | None = None
    skipped_pairs: list[tuple[str, str]] = field(default_factory=list)
    capsules: list[CapsuleCheck] | None = None
    problems: list[str] = field(default_factory=list)  # why (part of) the curve is uncheckable
    looser: list[str] = field(default_factory=list)  # limits looser than the URDF's
    allow_looser: bool = False  # ... which the run asked for explicitly

    @property
    def unchecked(self) -> dict[str, str]:
        """Limit -> why it was not checked."""
        if self.problems:
            return {limit: "the file cannot be checked" for limit in LIMITS}
        if self.capsules is None and self.pairs is None:
            return {"collision": "not checked: the result carries no capsule model and the "
                                 "meshes were not asked for (verify --meshes)"}
        return {}

    @property
    def acceleration_checked(self) -> bool:
        """Whether a joint has an acceleration limit (then checked, like the others)."""
        return any(j.acceleration_ratio is not None for j in self.joints)

    @property
    def checked(self) -> list[str]:
        """The limits checked: ``LIMITS`` but the unchecked, and acceleration where a joint
        has a limit."""
        out = [k for k in LIMITS if k not in self.unchecked]
        if not self.problems and self.acceleration_checked:
            out.insert(2, "acceleration")
        return out

    @property
    def complete(self) -> bool:
        return not self.unchecked

    def failures(self) -> list[str]:
        """One line per exceeded limit or reason the check cannot pass (empty when every
        limit it checked holds)."""
        tol, out = self.tolerances, list(self.problems)
        if not self.allow_looser:
            out += [f"{line}; limits looser than the URDF's need limits.allow_looser: true"
                    for line in self.looser]
        for j in self.joints:
            if j.angle_excess > tol.angle:
                out.append(f"{j.name}: angle {j.angle_excess:.3g} rad beyond its limit at "
                           f"t={j.angle_excess_time:.3f} s")
            if j.velocity_ratio > tol.velocity:
                out.append(f"{j.name}: velocity {j.velocity_ratio:.3f} x limit at "
                           f"t={j.velocity_time:.3f} s")
            if j.torque_ratio > tol.torque:
                out.append(f"{j.name}: torque {j.torque_ratio:.3f} x limit at "
                           f"t={j.torque_time:.3f} s")
            if j.acceleration_ratio is not None and j.acceleration_ratio > tol.acceleration:
                out.append(f"{j.name}: acceleration {j.acceleration_ratio:.3f} x limit at "
                           f"t={j.acceleration_time:.3f} s")
        for c in self.capsules or []:
            if c.min_clearance < -tol.distance:
                out.append(f"capsule model: {c.pair} {-c.min_clearance:.4f} m too close at "
                           f"t={c.time:.3f} s")
        for p in self.pairs or []:
            if p.contact_samples and p.min_distance <= tol.distance:
                out.append(f"collision {p.first} / {p.second}: meshes intersect in "
                           f"{p.contact_samples} samples, first near t={p.time:.3f} s")
        return out

    @property
    def passed(self) -> bool:
        return not self.failures()

    def verdict(self) -> str:
        """``PASS`` only when all four limits were checked and hold."""
        failures = self.failures()
        if failures:
            return f"FAIL: {len(failures)} limit(s) exceeded or not checkable"
        if not self.complete:
            return ("NOT VERIFIED: " + ", ".join(self.checked) + " hold; "
                    + "; ".join(f"{k} {v}" for k, v in self.unchecked.items()))
        return "PASS"

    def summary(self) -> dict:
        """Worst ratios and per-joint maxima for report.json (finite numbers only: a value
        the check could not compute is null)."""
        def worst(values) -> float | None:
            return max(values) if self.joints else None

        out = {"rate": self.rate, "samples": self.samples, "passed": self.passed,
               "complete": self.complete,
               "checked": self.checked,
               "not_checked": self.unchecked,
               "limits_looser_than_urdf": self.looser, "allow_looser": self.allow_looser,
               "worst_angle_excess": worst(j.angle_excess for j in self.joints),
               "worst_velocity_ratio": worst(j.velocity_ratio for j in self.joints),
               "worst_torque_ratio": worst(j.torque_ratio for j in self.joints),
               "worst_acceleration_ratio": max(
                   (j.acceleration_ratio for j in self.joints
                    if j.acceleration_ratio is not None), default=None),
               "per_joint": {j.name: {"angle_min": j.angle_min, "angle_max": j.angle_max,
                                      "angle_excess": j.angle_excess,
                                      "velocity_ratio": j.velocity_ratio,
                                      "torque_ratio": j.torque_ratio,
                                      "acceleration_ratio": j.acceleration_ratio}
                             for j in self.joints},
               "failures": self.failures()}
        if self.pairs is not None:
            out["min_mesh_distance"] = min((p.min_distance for p in self.pairs), default=None)
            out["mesh_contacts"] = sum(p.contact_samples > 0 for p in self.pairs)
        if self.capsules is not None:
            out["min_capsule_clearance"] = min((c.min_clearance for c in self.capsules),
                                               default=None)
        return out

    def table(self) -> str:
        accelerations = self.acceleration_checked
        lines = [f"{'joint':<28}{'angle min..max':>17}{'limits':>17}{'excess':>10}"
                 f"{'|qd|/lim':>10}{'|tau|/lim':>11}"
                 + (f"{'|qdd|/lim':>11}" if accelerations else "") + "  status"]
        tol = self.tolerances
        for j in self.joints:
            ratio = j.acceleration_ratio
            bad = (j.angle_excess > tol.angle or j.velocity_ratio > tol.velocity
                   or j.torque_ratio > tol.torque
                   or (ratio is not None and ratio > tol.acceleration))
            column = "" if not accelerations else f"{'-':>11}" if ratio is None \
                else f"{ratio:>11.3f}"
            lines.append(f"{j.name:<28}{j.angle_min:>8.3f}..{j.angle_max:<7.3f}"
                         f"{j.lower:>8.3f}..{j.upper:<7.3f}{max(j.angle_excess, 0):>10.2e}"
                         f"{j.velocity_ratio:>10.3f}{j.torque_ratio:>11.3f}{column}  "
                         f"{'FAIL' if bad else 'ok'}")
        if self.capsules is not None:
            lines.append("")
            lines.append(f"{'closest capsule-model pairs (clearance)':<60}{'m':>10}{'t [s]':>9}")
            for c in sorted(self.capsules, key=lambda c: c.min_clearance)[:5]:
                lines.append(f"{c.pair:<60}{c.min_clearance:>10.4f}{c.time:>9.3f}")
        if self.pairs is not None:
            lines.append("")
            lines.append(f"{'closest mesh pairs (convex-hull distance, a lower bound)':<60}"
                         f"{'dist [m]':>10}{'t [s]':>9}  contact samples")
            for p in sorted(self.pairs, key=lambda p: p.min_distance)[:10]:
                lines.append(f"{p.first + ' / ' + p.second:<60}{p.min_distance:>10.4f}"
                             f"{p.time:>9.3f}  {p.contact_samples}")
            if self.skipped_pairs:
                lines.append(f"({len(self.skipped_pairs)} pairs that touch in almost every "
                             "posture were skipped: " + ", ".join(" / ".join(p) for p in
                                                                   self.skipped_pairs) + ")")
        lines.append("")
        lines.append(f"{self.samples} samples at {self.rate:g} Hz; tolerances: angle "
                     f"{tol.angle:g} rad, velocity {tol.velocity:g} x, torque {tol.torque:g} x"
                     + (f", acceleration {tol.acceleration:g} x" if accelerations else ""))
        collision = ("capsule model" if self.capsules is not None else "") + \
            (" + meshes" if self.capsules is not None and self.pairs is not None else
             "meshes" if self.pairs is not None else "")
        lines.append("checked: " + ", ".join(
            (f"collision ({collision})" if k == "collision" else k)
            for k in self.checked)
            + "".join(f"; {k}: {v}" for k, v in self.unchecked.items()))
        if self.looser and self.allow_looser:
            lines.append(f"limits looser than the URDF's, as the run asked "
                         f"(limits.allow_looser): {'; '.join(self.looser)}")
        failures = self.failures()
        lines.append(self.verdict())
        lines += [f"  {f}" for f in failures]
        return "\n".join(lines)


def robot_of(result: Result) -> Robot:
    """The result's robot with its recorded joints, locked posture, limits and armature."""
    robot = load_robot(result.robot, joints=result.joint_names,
                       locked_values=dict(zip(result.locked_joint_names,
                                              result.locked_joint_values, strict=True)))
    robot.position_lower = np.asarray(result.position_lower, float)
    robot.position_upper = np.asarray(result.position_upper, float)
    robot.velocity_limit = np.asarray(result.velocity_limit, float)
    robot.torque_limit = np.asarray(result.torque_limit, float)
    robot.acceleration_limit = result.acceleration_limits
    robot.model.armature = np.asarray(result.armature, float)
    robot.allow_looser = result.allow_looser
    return robot


def sample_count(spline, rate: float) -> int:
    """How many samples ``rate`` per second over the spline's domain makes (both ends
    included), checked against ``MAX_SAMPLE_VALUES`` before anything is allocated."""
    check_number("rate", rate, SAMPLE_RATE)
    duration = spline.end_time - spline.start_time
    count = np.ceil(duration * rate) + 1
    joints = spline.control_points.shape[1]
    if not count * joints <= MAX_SAMPLE_VALUES:
        raise UserError(f"a {duration:.6g} s curve at {rate:g} Hz is {count:.3g} samples of "
                        f"{joints} joints, more than the {MAX_SAMPLE_VALUES:.0e} values the "
                        "check holds (lower the rate or check an excerpt)")
    return max(int(count), 2)


def sample_times(spline, rate: float) -> np.ndarray:
    """Evenly spaced times over the spline's domain, ``rate`` per second, both ends
    included (``sample_count`` of them)."""
    return np.linspace(spline.start_time, spline.end_time, sample_count(spline, rate))


def torques(model: pin.Model, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Inverse dynamics (armature included) at every sample, (N, J), by ``pinocchio.rnea``."""
    data = model.createData()
    return np.array([pin.rnea(model, data, qi, vi, ai) for qi, vi, ai in zip(q, v, a)])


def _extreme(values: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    i = values.argmax(axis=0)
    return values[i, np.arange(values.shape[1])], times[i]


def verify(result: Result, rate: float = 1000.0, meshes: bool = False,
           tolerances: Tolerances | None = None) -> Verification:
    """Sample the curve at ``rate`` and check angle, velocity, torque, acceleration where a
    joint has a limit (the samples and every knot: the acceleration is linear between knots,
    so its extremes are there) and collisions (capsule model, meshes)."""
    tolerances = tolerances or Tolerances()
    problems = result.problems()
    if problems:
        return Verification(rate, 0, tolerances, [], problems=problems)
    robot = robot_of(result)
    t = sample_times(result.spline, rate)
    q, v, a = (result.spline.evaluate(t, d) for d in range(3))
    tau = torques(robot.model, q, v, a)
    for name, values in (("angle", q), ("velocity", v), ("acceleration", a),
                         ("torque", tau)):
        if not np.all(np.isfinite(values)):
            return Verification(rate, len(t), tolerances, [], problems=[
                f"the curve's {name} samples are not finite (control points too large?)"])
    excess = np.maximum(q - robot.position_upper, robot.position_lower - q)
    angle_excess, angle_time = _extreme(excess, t)
    with np.errstate(over="ignore"):  # a huge finite sample's ratio is inf: a failure
        vel_ratio, vel_time = _extreme(np.abs(v) / robot.velocity_limit, t)
        tau_ratio, tau_time = _extreme(np.abs(tau) / robot.torque_limit, t)
    spline = result.spline
    knots = spline.start_time + spline.knot_period * np.arange(len(spline.control_points) - 2)
    at = np.concatenate([t, knots])
    with np.errstate(over="ignore"):
        acc_ratio, acc_time = _extreme(np.abs(np.vstack([a, spline.evaluate(knots, 2)]))
                                       / robot.acceleration_limit, at)
    limited = np.isfinite(robot.acceleration_limit)
    joints = [JointCheck(name, float(q[:, j].min()), float(q[:, j].max()),
                         float(robot.position_lower[j]), float(robot.position_upper[j]),
                         float(angle_excess[j]), float(angle_time[j]), float(vel_ratio[j]),
                         float(vel_time[j]), float(tau_ratio[j]), float(tau_time[j]),
                         float(acc_ratio[j]) if limited[j] else None,
                         float(acc_time[j]) if limited[j] else None)
              for j, name in enumerate(robot.joint_names)]
    check = Verification(rate, len(t), tolerances, joints, looser=looser_than_urdf(robot),
                         allow_looser=result.allow_looser)
    if result.collision_model is not None and result.collision_model.pairs:
        evaluator = Evaluator(robot, result.collision_model)
        clear = evaluator.clearances(q)
        worst = clear.argmin(axis=0)
        check.capsules = [CapsuleCheck(evaluator.pair_name(k), float(clear[worst[k], k]),
                                       float(t[worst[k]])) for k in range(clear.shape[1])]
    if meshes:
        check.pairs, check.skipped_pairs = mesh_distances(robot, q, t)
    return check


# --- self-collision on the URDF's collision meshes -------------------------------------------

def _frame_positions(result: Result, frames: list[str]) -> np.ndarray:
    """World positions (M, F, 3) of robot ``frames`` along the curve at the reference times
    it covers (the first M), by Pinocchio's forward kinematics."""
    robot = robot_of(result)
    model, data = robot.model, robot.data
    ids = [robot.frame_id(name) for name in frames]
    inside = result.reference_time <= result.spline.end_time + 1e-9
    out = np.empty((int(inside.sum()), len(ids), 3))
    for n, q in enumerate(result.spline.evaluate(result.reference_time[inside])):
        pin.framesForwardKinematics(model, data, q)
        out[n] = [data.oMf[f].translation for f in ids]
    return out


def hand_errors(result: Result) -> dict[str, dict[str, float]]:
    """Per hand frame, RMS and largest distance (m) between the hand along the curve and the
    reference hand positions Pos(n) (the performer's, scaled; objective (13)); empty when the
    result has none."""
    if result.reference_hand_positions is None or not result.hand_frames:
        return {}
    positions = _frame_positions(result, result.hand_frames)
    distance = np.linalg.norm(positions
                              - result.reference_hand_positions[:len(positions)], axis=2)
    return {name: {"rms": float(np.sqrt((distance[:, h] ** 2).mean())),
                   "max": float(distance[:, h].max())}
            for h, name in enumerate(result.hand_frames)}


def arm_direction_errors(result: Result) -> dict[str, dict[str, float]]:
    """Per arm segment (``retarget.ARM_SEGMENTS``), RMS and largest angle (deg) between the
    robot's segment along the curve and the performer's; empty when the result does not
    record the performer's directions."""
    if result.reference_arm_directions is None:
        return {}
    arms = robot_of(result).spec.arms
    frames = [f for arm in arms for f in (arm.shoulder, arm.elbow, arm.wrist, arm.hand)]
    points = _frame_positions(result, frames).reshape(-1, len(arms), 4, 3)
    segment = np.diff(points, axis=2).reshape(len(points), -1, 3)  # (M, 6, 3)
    segment /= np.maximum(np.linalg.norm(segment, axis=2, keepdims=True), 1e-12)
    cos = np.einsum("msi,msi->ms", segment, result.reference_arm_directions[:len(points)])
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    names = [f"{arm.side}_{s}" for arm in arms for s in ("upper_arm", "forearm", "hand")]
    return {name: {"rms": float(np.sqrt((angle[:, k] ** 2).mean())),
                   "max": float(angle[:, k].max())} for k, name in enumerate(names)}


def fidelity_table(result: Result) -> str:
    """How close the curve stays to the performer: hands (cm) and arm directions (deg)."""
    lines = [f"reference: {result.reference_mode} retargeting"]
    for name, e in hand_errors(result).items():
        lines.append(f"  hand {name:<34} {100 * e['rms']:6.1f} cm RMS {100 * e['max']:6.1f} "
                     "cm max (from the performer's, scaled)")
    for name, e in arm_direction_errors(result).items():
        lines.append(f"  arm direction {name:<25} {e['rms']:6.1f} deg RMS {e['max']:6.1f} "
                     "deg max")
    return "\n".join(lines)


def clip_only_fit(times: np.ndarray, angles: np.ndarray, lower: np.ndarray,
                  upper: np.ndarray, rate: float) -> bspline.Spline:
    """Issue 3's tracking yardstick: the redundant decomposition at ``rate`` with its control
    points clipped to the angle limits (no other limit)."""
    fit = bspline.decompose_redundant(times, angles, rate)
    return bspline.Spline(np.clip(fit.control_points, lower, upper), fit.knot_period,
                          fit.start_time)


def against_clip_only(result: Result) -> dict[str, float]:
    """The result's RMS angle error against that of ``clip_only_fit`` at the result's rate,
    and the share of that fit's 100 Hz samples where the result's capsule model finds a pair
    overlapping (a reference that collides must be left to be clear)."""
    clipped = clip_only_fit(result.reference_time, result.reference_angles,
                            result.position_lower, result.position_upper,
                            1.0 / result.spline.knot_period)
    reference = result.reference_time, result.reference_angles
    out = {"clip_only_rms": bspline.rms_error(clipped, *reference)}
    if out["clip_only_rms"] > 1e-9:  # (else the reference is within the limits and the
        # spline's reach: a ratio to ~0 says nothing)
        out["ratio"] = bspline.rms_error(result.spline, *reference) / out["clip_only_rms"]
    if result.collision_model is not None:
        clear = Evaluator(robot_of(result), result.collision_model).clearances(
            clipped.evaluate(sample_times(clipped, 100.0)))
        out["clip_only_in_collision"] = float((clear.min(axis=1) < 0).mean())
    return out
