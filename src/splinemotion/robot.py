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
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from splinemotion.errors import UserError
from splinemotion.validation import Range, check_number
from splinemotion.yaml_file import read_yaml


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
    """A robot for this toolkit: its files, the joints that drive its upper body, the frames
    the retargeting reads and limits tighter than the URDF's (a robot spec YAML, see
    ``load_spec``; the bundled robots are specs in ``data/robots``)."""

    name: str
    urdf: Path
    srdf: Path | None  # reference posture, rotor parameters, collision pairs to skip
    package_dirs: tuple[str, ...]  # where the URDF's package:// meshes are found
    upper_body: tuple[str, ...]  # default controlled joints: torso, arms, head
    torso_frame: str
    head_frame: str | None
    arms: tuple[ArmSpec, ArmSpec]
    #: limits tighter than the URDF's (same layout as ``load_robot``'s ``overrides``, which
    #: still win): where the URDF range lets a collision mesh into a neighbour's
    limit_defaults: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    source: str = ""  # a bundled robot's name, or the spec file's absolute path
    reference_posture: str = "half_sitting"  # the SRDF posture of the locked joints
    base_axes: tuple[str, str] = ("x", "z")  # the base frame's forward and up axes

    @property
    def base_rotation(self) -> np.ndarray:
        """(3, 3): columns the base's forward, left and up directions in base coordinates
        (the performer's hips frame, x forward, y left, z up, maps onto them)."""
        forward, up = (_axis(name) for name in self.base_axes)
        return np.column_stack([forward, np.cross(up, forward), up])


def _axis(name: str) -> np.ndarray:
    vector = np.zeros(3)
    vector["xyz".index(name[-1])] = -1.0 if name.startswith("-") else 1.0
    return vector


SPEC_KEYS = ("name", "files", "urdf", "srdf", "package_dirs", "reference_posture",
             "upper_body", "torso_frame", "head_frame", "arms", "limits", "base_axes")
AXES = ("x", "y", "z", "-x", "-y", "-z", "+x", "+y", "+z")
ARM_KEYS = ("shoulder", "elbow", "wrist", "hand", "elbow_joint")


def spec_from_dict(content: object, where: str, folder: Path, source: str) -> RobotSpec:
    """A :class:`RobotSpec` from a spec YAML's content; errors name ``where`` and the key.
    Relative paths start at ``folder`` (the spec's), or at example-robot-data's robots
    folder with ``files: example-robot-data``."""
    if not isinstance(content, dict):
        raise UserError(f"{where}: expected a mapping with name, urdf, upper_body, torso_frame, "
                        "arms")
    unknown = sorted(set(content) - set(SPEC_KEYS))
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(SPEC_KEYS)}")
    for key in ("name", "urdf", "upper_body", "torso_frame", "arms"):
        if key not in content:
            raise UserError(f"{where}: missing key {key!r}")

    def text(key: str, optional: bool = False) -> str | None:
        value = content.get(key)
        if value is None and optional:
            return None
        if not isinstance(value, str) or not value.strip():
            raise UserError(f"{where}: {key} must be a name, got {value!r}")
        return value

    files = content.get("files")
    if files not in (None, "example-robot-data"):
        raise UserError(f"{where}: files must be example-robot-data or left out (paths "
                        f"relative to the spec), got {files!r}")
    root = robots_directory() if files else folder

    def path(key: str) -> Path | None:
        value = text(key, optional=key == "srdf")
        if value is None:
            return None
        resolved = (root / value).resolve()
        if not resolved.is_file():
            raise UserError(f"{where}: {key}: {resolved}: no such file")
        return resolved

    upper_body = content["upper_body"]
    if not isinstance(upper_body, list) or not upper_body or not all(
            isinstance(j, str) for j in upper_body):
        raise UserError(f"{where}: upper_body must be a list of joint names")
    arms = content["arms"]
    if not isinstance(arms, dict) or sorted(arms) != ["left", "right"]:
        raise UserError(f"{where}: arms must map left and right to their frames")
    arm_specs = []
    for side in ("left", "right"):
        arm = arms[side]
        if not isinstance(arm, dict) or sorted(arm) != sorted(ARM_KEYS) or not all(
                isinstance(v, str) for v in arm.values()):
            raise UserError(f"{where}: arms.{side} must give {', '.join(ARM_KEYS)} (frame "
                            "and joint names)")
        arm_specs.append(ArmSpec(side, *(arm[k] for k in ARM_KEYS)))
    limits = content.get("limits") or {}
    if not isinstance(limits, dict) or not all(isinstance(v, dict) for v in limits.values()):
        raise UserError(f"{where}: limits must map joints to {{{', '.join(LIMIT_FIELDS)}}}")
    package_dirs = content.get("package_dirs") or []
    if not isinstance(package_dirs, list) or not all(isinstance(d, str) for d in package_dirs):
        raise UserError(f"{where}: package_dirs must be a list of folders")
    axes = content.get("base_axes", {"forward": "x", "up": "z"})
    if not (isinstance(axes, dict) and sorted(axes) == ["forward", "up"]
            and all(a in AXES for a in axes.values())
            and axes["forward"][-1] != axes["up"][-1]):
        raise UserError(f"{where}: base_axes must give forward and up, two different axes of "
                        f"{', '.join(AXES[:6])}, got {axes!r}")
    urdf = path("urdf")
    assert urdf is not None
    searched = [str((folder / d).resolve()) for d in package_dirs]
    searched.append(str(robots_directory().parent.parent) if files else str(urdf.parent))
    return RobotSpec(str(text("name")), urdf, path("srdf"), tuple(searched),
                     tuple(upper_body), str(text("torso_frame")), text("head_frame", True),
                     (arm_specs[0], arm_specs[1]), limits, source,
                     str(content.get("reference_posture", "half_sitting")),
                     (axes["forward"], axes["up"]))


def load_spec(source: str | Path) -> RobotSpec:
    """A bundled robot by name (``BUILT_IN_ROBOTS``) or a robot spec YAML file::

        name: my_arm_robot
        urdf: urdf/robot.urdf          # relative to this file
        srdf: srdf/robot.srdf          # optional: half_sitting posture, rotors, pairs to skip
        package_dirs: [..]             # optional: where package:// meshes resolve
        reference_posture: half_sitting
        upper_body: [torso_joint, l_shoulder_pitch, ...]
        torso_frame: torso_link
        head_frame: head_link          # or null
        arms:
          left: {shoulder: l_upper_arm, elbow: l_forearm, wrist: l_wrist, hand: l_hand,
                 elbow_joint: l_elbow}
          right: {...}
        limits: {l_shoulder_pitch: {lower: -1.5, armature: 0.01}}
        base_axes: {forward: -x, up: z}   # default x, z
    """
    if str(source) in BUILT_IN_ROBOTS:
        return _bundled(str(source))
    path = Path(source)
    if path.suffix not in (".yaml", ".yml"):
        raise UserError(f"unknown robot {str(source)!r}; allowed: "
                        f"{', '.join(BUILT_IN_ROBOTS)} or a robot spec .yaml file")
    return _spec_file(str(path.resolve()))


@cache
def _spec_file(path: str) -> RobotSpec:
    spec = spec_from_dict(read_yaml(path, "robot spec"), path, Path(path).parent, path)
    if spec.name in BUILT_IN_ROBOTS:
        raise UserError(f"{path}: name {spec.name!r} is a bundled robot's; give yours another")
    return spec


def mirror_upper_triangle(matrices: np.ndarray) -> np.ndarray:
    """Pinocchio's ``crba`` and RNEA derivatives fill only the upper triangle of the mass
    matrix: copy it below the diagonal, in place, for a stack (..., J, J); returns it."""
    lower = _lower_indices(matrices.shape[-1])
    matrices[..., lower[0], lower[1]] = matrices[..., lower[1], lower[0]]
    return matrices


@cache
def _lower_indices(size: int) -> tuple[np.ndarray, np.ndarray]:
    return np.tril_indices(size, -1)


LIMIT_FIELDS = ("lower", "upper", "velocity", "effort", "armature", "acceleration")


@cache
def robots_directory() -> Path:
    """The installed ``cmeel.prefix/share/example-robot-data/robots`` folder."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            return candidate
    raise UserError("example-robot-data is not installed: pip install example-robot-data")


BUILT_IN_ROBOTS = ("g1", "romeo", "talos")


def robot_spec_path(name: str) -> Path:
    """The spec file of a bundled robot (``data/robots/<name>.yaml``): a template for yours."""
    return Path(str(resources.files("splinemotion") / "data" / "robots" / f"{name}.yaml"))


@cache
def _bundled(name: str) -> RobotSpec:
    path = robot_spec_path(name)
    return spec_from_dict(read_yaml(path, "robot spec"), str(path), path.parent, name)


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
    acceleration_limit: np.ndarray  # rad/s^2, inf where the joint has none (URDFs give none)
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
        geometry = pin.buildGeomFromUrdf(self.full_model, str(self.spec.urdf), kind,
                                         package_dirs=list(self.spec.package_dirs))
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
    model = pin.buildModelFromUrdf(str(spec.urdf))
    rest = pin.neutral(model)
    if spec.srdf is not None:
        srdf = str(spec.srdf)
        if "<rotor_params>" in Path(srdf).read_text():
            pin.loadRotorParameters(model, srdf, False)
            model.armature = model.rotorInertia * model.rotorGearRatio**2
        pin.loadReferenceConfigurations(model, srdf, False)
        if spec.reference_posture in model.referenceConfigurations:
            rest = np.array(model.referenceConfigurations[spec.reference_posture])
    return model, rest


def load_robot(name: str, joints: Sequence[str] | None = None,
               overrides: Mapping[str, Mapping[str, float]] | None = None,
               velocity_scale: float = 1.0, torque_scale: float = 1.0,
               locked_values: Mapping[str, float] | None = None,
               allow_looser: bool = False, acceleration: float | None = None) -> Robot:
    """Load a robot (a bundled name or a spec file, ``load_spec``), controlling ``joints``
    (default: its upper body).

    ``overrides`` maps a joint to any of ``lower``, ``upper``, ``velocity``, ``effort`` (URDF
    units), ``armature`` (kg m^2) and ``acceleration`` (rad/s^2; ``acceleration`` gives one
    to every joint the spec and overrides leave without); the scale factors then multiply the
    velocity and torque limits (e.g. ``torque_scale=0.5`` as in the paper's Fig. 6).
    ``locked_values`` replaces the rest posture of locked joints (e.g. the values a result
    file recorded). Limits looser than the URDF's (a scale > 1, a widening override, a
    smaller armature) raise :class:`UserError` unless ``allow_looser`` (then recorded in
    ``Robot.allow_looser``).
    """
    spec = load_spec(name)
    name = spec.name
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
    lower, upper, velocity, effort, armature, accel = (urdf[key].copy() for key in LIMIT_FIELDS)
    if acceleration is not None:
        check_number("limits.acceleration", acceleration, Range(0.0, 1e6, unit="rad/s^2"))
        accel[:] = acceleration
    defaults = {j: v for j, v in spec.limit_defaults.items() if j in joints}
    for joint, values in (overrides or {}).items():
        _check_names("joint in limit overrides", [joint], joints, name)
        _check_names(f"limit field for joint {joint!r}", list(values), LIMIT_FIELDS, name)
    fields = {"lower": lower, "upper": upper, "velocity": velocity, "effort": effort,
              "armature": armature, "acceleration": accel}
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
    if np.any(accel <= 0):
        j = int(np.argmax(accel <= 0))
        raise UserError(f"joint {joints[j]!r}: acceleration limit {accel[j]} rad/s^2 "
                        "must be > 0")
    if np.any(velocity <= 0) or np.any(effort <= 0):
        j = int(np.argmax((velocity <= 0) | (effort <= 0)))
        raise UserError(f"joint {joints[j]!r} of {name!r} has no velocity/effort limit in its "
                        "URDF; give one in the limit overrides")
    model.armature[idx] = armature
    locked_posture = np.array([rest[full.joints[i].idx_q] for i in locked_ids])
    robot = Robot(spec, model, full, joints, locked, locked_posture, lower, upper,
                  velocity * velocity_scale, effort * torque_scale, accel, allow_looser,
                  urdf)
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
            "armature": np.array(model.armature)[idx],
            "acceleration": np.full(len(idx), np.inf)}  # URDFs have no acceleration limit


def looser_than_urdf(robot: Robot) -> list[str]:
    """One line per limit of ``robot`` looser than its URDF's: a wider angle range, a higher
    velocity or effort limit (where the URDF gives one), a smaller armature (it lowers the
    torque eq. (6) predicts). Empty when every limit is the URDF's or tighter."""
    urdf = robot.urdf
    mine = {"lower": robot.position_lower, "upper": robot.position_upper,
            "velocity": robot.velocity_limit, "effort": robot.torque_limit,
            "armature": robot.armature, "acceleration": robot.acceleration_limit}
    slack = 1e-9
    looser = {"lower": mine["lower"] < urdf["lower"] - slack,
              "upper": mine["upper"] > urdf["upper"] + slack,
              "velocity": (urdf["velocity"] > 0) & (mine["velocity"] > urdf["velocity"]
                                                    * (1 + slack)),
              "effort": (urdf["effort"] > 0) & (mine["effort"] > urdf["effort"] * (1 + slack)),
              "armature": mine["armature"] < urdf["armature"] * (1 - slack),
              "acceleration": np.zeros(robot.n_joints, bool)}  # the URDF has none
    return [f"joint {robot.joint_names[j]!r}: {key} {float(mine[key][j]):.6g} is looser than "
            f"the URDF's {float(urdf[key][j]):.6g}"
            for key in LIMIT_FIELDS for j in np.flatnonzero(looser[key])]
