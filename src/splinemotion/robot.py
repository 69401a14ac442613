"""Robots from ``example-robot-data``: controlled upper-body joints, locked rest, limits.

The pelvis is fixed in the world (upper-body motion, no balance: as in the paper). Every joint
that is not controlled is locked at the SRDF ``half_sitting`` posture (or zero), and the
resulting reduced :class:`pinocchio.Model` carries the enforced limits and the actuator inertia
``I`` of eq. (6) as Pinocchio's ``armature``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from splinemotion.errors import UserError


@dataclass(frozen=True)
class ArmSpec:
    """Frames of one arm used by the retargeting: joint centres and a point on the hand."""

    side: str  # "left" or "right"
    shoulder: str
    elbow: str
    wrist: str
    hand: str
    elbow_joint: str  # the joint that flexes the elbow


@dataclass(frozen=True)
class RobotSpec:
    """Where a bundled robot's files are and which joints drive its upper body."""

    name: str
    urdf: str  # relative to the example-robot-data robots folder
    srdf: str | None
    upper_body: tuple[str, ...]  # default controlled joints: torso, arms, head
    torso_frame: str
    head_frame: str | None
    arms: tuple[ArmSpec, ArmSpec]
    #: limits tighter than the URDF's (same layout as ``load_robot``'s ``overrides``, which
    #: still win): where the URDF range lets a collision mesh into a neighbour's
    limit_defaults: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


def mirror_upper_triangle(matrices: np.ndarray) -> np.ndarray:
    """Pinocchio's ``crba`` and RNEA derivatives fill only the upper triangle of the mass
    matrix: copy it below the diagonal, in place, for a stack (..., J, J); returns it."""
    lower = _lower_indices(matrices.shape[-1])
    matrices[..., lower[0], lower[1]] = matrices[..., lower[1], lower[0]]
    return matrices


@cache
def _lower_indices(size: int) -> tuple[np.ndarray, np.ndarray]:
    return np.tril_indices(size, -1)


def _arm_joints(prefix: str, count: int, suffix: str = "_joint") -> tuple[str, ...]:
    return tuple(f"{prefix}{i}{suffix}" for i in range(1, count + 1))


ROBOTS: dict[str, RobotSpec] = {
    "talos": RobotSpec(
        name="talos",
        urdf="talos_data/robots/talos_reduced.urdf",
        srdf="talos_data/srdf/talos.srdf",
        upper_body=("torso_1_joint", "torso_2_joint", *_arm_joints("arm_left_", 7),
                    *_arm_joints("arm_right_", 7), "head_1_joint", "head_2_joint"),
        torso_frame="torso_2_link",
        head_frame="head_2_link",
        arms=(ArmSpec("left", "arm_left_2_link", "arm_left_4_link", "arm_left_7_link",
                      "gripper_left_base_link", "arm_left_4_joint"),
              ArmSpec("right", "arm_right_2_link", "arm_right_4_link", "arm_right_7_link",
                      "gripper_right_base_link", "arm_right_4_joint")),
        # at both ends of the URDF's arm_*_1_joint range the shoulder's mesh (arm_*_2_link)
        # reaches 0.4-1.2 mm into torso_2_link's, whatever arm_*_2_joint: stop 2 mm short
        limit_defaults={"arm_left_1_joint": {"lower": -1.53, "upper": 0.49},
                        "arm_right_1_joint": {"lower": -0.49, "upper": 1.53}},
    ),
    "romeo": RobotSpec(
        name="romeo",
        urdf="romeo_description/urdf/romeo.urdf",
        srdf="romeo_description/srdf/romeo.srdf",
        upper_body=("TrunkYaw",
                    *(f"L{j}" for j in ("ShoulderPitch", "ShoulderYaw", "ElbowRoll", "ElbowYaw",
                                        "WristRoll", "WristYaw", "WristPitch")),
                    *(f"R{j}" for j in ("ShoulderPitch", "ShoulderYaw", "ElbowRoll", "ElbowYaw",
                                        "WristRoll", "WristYaw", "WristPitch")),
                    "NeckYaw", "NeckPitch", "HeadPitch", "HeadRoll"),
        torso_frame="torso",
        head_frame="HeadRoll",
        arms=(ArmSpec("left", "LShoulderPitch", "LElbowRoll", "l_wrist", "l_gripper", "LElbowYaw"),
              ArmSpec("right", "RShoulderPitch", "RElbowRoll", "r_wrist", "r_gripper",
                      "RElbowYaw")),
    ),
    "g1": RobotSpec(
        name="g1",
        urdf="g1_description/urdf/g1_29dof_rev_1_0.urdf",
        srdf=None,
        upper_body=("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
                    *(f"left_{j}_joint" for j in ("shoulder_pitch", "shoulder_roll",
                                                  "shoulder_yaw", "elbow", "wrist_roll",
                                                  "wrist_pitch", "wrist_yaw")),
                    *(f"right_{j}_joint" for j in ("shoulder_pitch", "shoulder_roll",
                                                   "shoulder_yaw", "elbow", "wrist_roll",
                                                   "wrist_pitch", "wrist_yaw"))),
        torso_frame="torso_link",
        head_frame=None,  # the G1 head is rigidly fixed to the torso
        arms=(ArmSpec("left", "left_shoulder_roll_joint", "left_elbow_joint",
                      "left_wrist_pitch_joint", "left_rubber_hand", "left_elbow_joint"),
              ArmSpec("right", "right_shoulder_roll_joint", "right_elbow_joint",
                      "right_wrist_pitch_joint", "right_rubber_hand", "right_elbow_joint")),
    ),
}

LIMIT_FIELDS = ("lower", "upper", "velocity", "effort", "armature")


@cache
def robots_directory() -> Path:
    """The installed ``cmeel.prefix/share/example-robot-data/robots`` folder."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            return candidate
    raise UserError("example-robot-data is not installed: pip install example-robot-data")


def robot_spec(name: str) -> RobotSpec:
    try:
        return ROBOTS[name]
    except KeyError:
        raise UserError(f"unknown robot {name!r}; valid robots: {', '.join(sorted(ROBOTS))}") \
            from None


@dataclass
class Robot:
    """A robot reduced to its controlled joints, with the limits a run enforces."""

    spec: RobotSpec
    model: pin.Model  # reduced model; armature = actuator inertia I of eq. (6)
    full_model: pin.Model
    joint_names: list[str]
    locked_joint_names: list[str]
    locked_joint_values: np.ndarray
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_limit: np.ndarray
    torque_limit: np.ndarray
    allow_looser: bool = False  # limits looser than the URDF's were asked for explicitly
    #: the URDF's own limits of the controlled joints (``LIMIT_FIELDS``; no defaults,
    #: overrides or scales; 0 where the URDF gives no velocity/effort limit)
    urdf: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    data: pin.Data = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.data = self.model.createData()

    @property
    def armature(self) -> np.ndarray:
        return np.array(self.model.armature)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise UserError(f"robot {self.spec.name!r} has no frame {name!r}")
        return self.model.getFrameId(name)

    def full_configuration(self, q: np.ndarray) -> np.ndarray:
        """The full model's configuration with the controlled joints at ``q``."""
        full = np.array(self.reference_configuration)
        for name, value in zip(self.joint_names, np.atleast_1d(q), strict=True):
            full[self.full_model.joints[self.full_model.getJointId(name)].idx_q] = value
        return full

    def geometry(self, kind: pin.GeometryType, prepare=None) -> pin.GeometryModel:
        """The URDF's visual or collision meshes on the reduced model (locked joints merged);
        ``prepare(full_model, geometry)`` runs first on the full tree (e.g. SRDF pairs)."""
        root = robots_directory()
        geometry = pin.buildGeomFromUrdf(self.full_model, str(root / self.spec.urdf), kind,
                                         package_dirs=[str(root.parent.parent)])
        if prepare is not None:
            prepare(self.full_model, geometry)
        locked = [self.full_model.getJointId(n) for n in self.locked_joint_names]
        _, geometry = pin.buildReducedModel(self.full_model, geometry, locked,
                                            self.reference_configuration)
        return geometry

    @property
    def reference_configuration(self) -> np.ndarray:
        q = pin.neutral(self.full_model)
        for name, value in zip(self.locked_joint_names, self.locked_joint_values, strict=True):
            q[self.full_model.joints[self.full_model.getJointId(name)].idx_q] = value
        return q


def _check_names(kind: str, names: Sequence[str], valid: Sequence[str], robot: str) -> None:
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise UserError(f"unknown {kind} {unknown[0]!r} for robot {robot!r}; "
                        f"valid: {', '.join(valid)}")


def _full_model(spec: RobotSpec) -> tuple[pin.Model, np.ndarray]:
    """Fixed-base model with rotor armature from the SRDF, and the rest posture."""
    root = robots_directory()
    model = pin.buildModelFromUrdf(str(root / spec.urdf))
    rest = pin.neutral(model)
    if spec.srdf is not None:
        srdf = str(root / spec.srdf)
        if "<rotor_params>" in Path(srdf).read_text():
            pin.loadRotorParameters(model, srdf, False)
            model.armature = model.rotorInertia * model.rotorGearRatio**2
        pin.loadReferenceConfigurations(model, srdf, False)
        if "half_sitting" in model.referenceConfigurations:
            rest = np.array(model.referenceConfigurations["half_sitting"])
    return model, rest


def load_robot(name: str, joints: Sequence[str] | None = None,
               overrides: Mapping[str, Mapping[str, float]] | None = None,
               velocity_scale: float = 1.0, torque_scale: float = 1.0,
               locked_values: Mapping[str, float] | None = None,
               allow_looser: bool = False) -> Robot:
    """Load a bundled robot, controlling ``joints`` (default: its upper body).

    ``overrides`` maps a joint to any of ``lower``, ``upper``, ``velocity``, ``effort`` (URDF
    units) and ``armature`` (kg m^2); the scale factors then multiply the velocity and torque
    limits (e.g. ``torque_scale=0.5`` as in the paper's Fig. 6). ``locked_values`` replaces
    the rest posture of locked joints (e.g. the values a result file recorded). Limits looser
    than the URDF's (a scale > 1, a widening override, a smaller armature) raise
    :class:`UserError` unless ``allow_looser`` (then recorded in ``Robot.allow_looser``).
    """
    spec = robot_spec(name)
    full, rest = _full_model(spec)
    movable = [full.names[i] for i in range(1, full.njoints) if full.joints[i].nv > 0]
    joints = list(spec.upper_body if joints is None else joints)
    _check_names("joint", joints, movable, name)
    if len(set(joints)) != len(joints):
        raise UserError(f"joint list for robot {name!r} repeats a joint")
    for joint in joints:
        nq = full.joints[full.getJointId(joint)].nq
        if nq != 1:
            raise UserError(f"joint {joint!r} of {name!r} has {nq} configuration variables; "
                            "only 1-dof joints can be controlled")
    joints.sort(key=full.getJointId)  # tree order: the order of the reduced model's dofs
    locked = [n for n in movable if n not in joints]
    locked_ids = [full.getJointId(n) for n in locked]
    for joint, value in (locked_values or {}).items():
        _check_names("locked joint", [joint], locked, name)
        rest[full.joints[full.getJointId(joint)].idx_q] = float(value)
    model = pin.buildReducedModel(full, locked_ids, rest)
    idx = np.array([model.joints[model.getJointId(n)].idx_v for n in joints])

    urdf = _urdf_limits(model, idx)
    lower, upper, velocity, effort, armature = (urdf[key].copy() for key in LIMIT_FIELDS)
    defaults = {j: v for j, v in spec.limit_defaults.items() if j in joints}
    for joint, values in (overrides or {}).items():
        _check_names("joint in limit overrides", [joint], joints, name)
        _check_names(f"limit field for joint {joint!r}", list(values), LIMIT_FIELDS, name)
    fields = {"lower": lower, "upper": upper, "velocity": velocity, "effort": effort,
              "armature": armature}
    for joint, values in (*defaults.items(), *(overrides or {}).items()):
        for key, value in values.items():
            if not isinstance(value, (int, float)) or isinstance(value, bool) \
                    or not np.isfinite(value):
                raise UserError(f"limit override {joint}.{key} must be a finite number, got "
                                f"{value!r}")
            fields[key][joints.index(joint)] = float(value)
    for label, scale in (("velocity_scale", velocity_scale), ("torque_scale", torque_scale)):
        if not (np.isfinite(scale) and scale > 0):
            raise UserError(f"{label} must be a finite number > 0, got {scale}")
    if np.any(armature < 0):
        j = int(np.argmax(armature < 0))
        raise UserError(f"joint {joints[j]!r}: armature {armature[j]} kg m^2 is negative")
    if np.any(lower > upper):
        j = int(np.argmax(lower > upper))
        raise UserError(f"joint {joints[j]!r}: lower limit {lower[j]} is above upper {upper[j]}")
    if np.any(velocity <= 0) or np.any(effort <= 0):
        j = int(np.argmax((velocity <= 0) | (effort <= 0)))
        raise UserError(f"joint {joints[j]!r} of {name!r} has no velocity/effort limit in its "
                        "URDF; give one in the limit overrides")
    model.armature[idx] = armature
    locked_values = np.array([rest[full.joints[i].idx_q] for i in locked_ids])
    robot = Robot(spec, model, full, joints, locked, locked_values, lower, upper,
                  velocity * velocity_scale, effort * torque_scale, allow_looser, urdf)
    looser = looser_than_urdf(robot)
    if looser and not allow_looser:
        raise UserError(f"{looser[0]} (allow_looser to run with limits looser than the "
                        "robot's own)")
    return robot


def _urdf_limits(model: pin.Model, idx: np.ndarray) -> dict[str, np.ndarray]:
    """The URDF's (and SRDF rotors') limits of the dofs ``idx``, keyed by ``LIMIT_FIELDS``."""
    return {"lower": np.array(model.lowerPositionLimit)[idx],
            "upper": np.array(model.upperPositionLimit)[idx],
            "velocity": np.array(model.velocityLimit)[idx],
            "effort": np.array(model.effortLimit)[idx],
            "armature": np.array(model.armature)[idx]}


def looser_than_urdf(robot: Robot) -> list[str]:
    """One line per limit of ``robot`` looser than its URDF's: a wider angle range, a higher
    velocity or effort limit (where the URDF gives one), a smaller armature (it lowers the
    torque eq. (6) predicts). Empty when every limit is the URDF's or tighter."""
    urdf = robot.urdf
    mine = {"lower": robot.position_lower, "upper": robot.position_upper,
            "velocity": robot.velocity_limit, "effort": robot.torque_limit,
            "armature": robot.armature}
    slack = 1e-9
    looser = {"lower": mine["lower"] < urdf["lower"] - slack,
              "upper": mine["upper"] > urdf["upper"] + slack,
              "velocity": (urdf["velocity"] > 0) & (mine["velocity"] > urdf["velocity"]
                                                    * (1 + slack)),
              "effort": (urdf["effort"] > 0) & (mine["effort"] > urdf["effort"] * (1 + slack)),
              "armature": mine["armature"] < urdf["armature"] * (1 - slack)}
    return [f"joint {robot.joint_names[j]!r}: {key} {float(mine[key][j]):.6g} is looser than "
            f"the URDF's {float(urdf[key][j]):.6g}"
            for key in LIMIT_FIELDS for j in np.flatnonzero(looser[key])]
