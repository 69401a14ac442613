"""The result file every approach writes: ``trajectory.npz`` (+ ``report.json`` beside it).

``trajectory.npz`` is a plain NumPy archive (no pickles) holding:

========================= ========= ===========================================================
key                       shape     meaning
========================= ========= ===========================================================
robot                     ()        bundled robot name (``talos``, ``romeo``, ``g1``)
joint_names               (J,)      controlled joints, in the order of the columns below
locked_joint_names        (L,)      every other joint ...
locked_joint_values       (L,)      ... and the value it is locked at (rad or m)
knot_period               ()        T, seconds
start_time                ()        seconds
control_points            (K, J)    segment k = 0..K-4 covers [start + k T, start + (k+1) T]
                                    with control points k..k+3 as in eq. (1)
position_lower/upper      (J,)      enforced angle limits (rad), after overrides
velocity_limit            (J,)      enforced |velocity| limit (rad/s), after overrides/scaling
torque_limit              (J,)      enforced |torque| limit (N m), after overrides/scaling
acceleration_limit        (J,)      enforced |acceleration| limit (rad/s^2), inf for a joint
                                    without one; absent: no joint has one
armature                  (J,)      actuator inertia I of eq. (6) (kg m^2)
reference_time            (N,)      times of the retargeted reference samples (s)
reference_angles          (N, J)    the reference the approach tracked: the feasible
                                    retargeting (default) or the raw Theta(n)
reference_mode            ()        ``feasible`` or ``raw``: which of the two
reference_arm_directions  (N, 6, 3) the performer's arm-segment unit vectors in the base
                                    frame (``retarget.ARM_SEGMENTS`` order), when known
reference_hand_positions  (N, H, 3) Pos(n) in the base frame (m), when used
hand_frames               (H,)      robot frames those positions are for, when used
performer_points          (N, B, 3) every joint of the performer's BVH skeleton in the base
                                    frame (m), scaled to the robot's arms, its first
                                    shoulder midpoint on the robot's: for the 3D views
performer_parents         (B,)      parent of each of those joints (-1: the root)
collision_model           ()        JSON of the check points, capsules and pairs the run
                                    enforced (see ``collision.CollisionModel``), when used
limits_allow_looser       ()        True when the run was told to use limits looser than the
                                    URDF's (``limits.allow_looser``); absent: False
========================= ========= ===========================================================

Every number must be finite (but an acceleration limit's inf); :meth:`Result.load` refuses a
file that breaks the layout above.

Writes are atomic: a temporary file in the same folder, then a rename.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splinemotion.bspline import Spline
from splinemotion.collision import CollisionModel
from splinemotion.errors import UserError
from splinemotion.output import atomic_savez
from splinemotion.robot import Robot

MAX_NPZ_BYTES = 1 << 30  # what the arrays of one result or motion file may hold (1 GiB)


def _array_bytes(path: str | Path) -> int:
    """The bytes the arrays of an ``.npz`` would take, read from their headers (a small
    compressed file may expand to any size)."""
    total = 0
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            with archive.open(info) as member:
                version = np.lib.format.read_magic(member)
                read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                        else np.lib.format.read_array_header_2_0)
                shape, _, dtype = read(member)
                total += int(np.prod(shape, dtype=float) * dtype.itemsize)
    return total


def load_npz(path: str | Path, required: Iterable[str]) -> dict[str, np.ndarray]:
    """Arrays of an ``.npz`` file, with a clear error for a missing file or key; the
    arrays' size is checked from their headers before any is read."""
    try:
        size = _array_bytes(path)
        if size > MAX_NPZ_BYTES:
            raise UserError(f"{path}: its arrays would take {size / 2**30:.3g} GiB, more than "
                            f"the {MAX_NPZ_BYTES >> 30} GiB a result or motion file may hold")
        with np.load(path, allow_pickle=False) as archive:
            data = {key: archive[key] for key in archive.files}
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a folder, not an .npz file") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise UserError(f"{path}: not a NumPy .npz archive ({exc or type(exc).__name__})") \
            from None
    missing = [key for key in required if key not in data]
    if missing:
        raise UserError(f"{path}: missing field {missing[0]!r}")
    return data


def check_numeric(path: str | Path, data: dict[str, np.ndarray], keys: Iterable[str]) -> None:
    """Each of ``keys`` present in ``data`` holds numbers (not text, objects or booleans)."""
    for key in keys:
        if key in data and data[key].dtype.kind not in "fiu":
            raise UserError(f"{path}: {key} holds {data[key].dtype} values, not numbers")


def check_names(path: str | Path, data: dict[str, np.ndarray], keys: Iterable[str]) -> None:
    """Each of ``keys`` present in ``data`` is a list of names (may be empty)."""
    for key in keys:
        value = data.get(key)
        if value is not None and (value.ndim != 1 or (value.dtype.kind != "U"
                                                       and value.size)):
            raise UserError(f"{path}: {key} must be a list of names, got {value.dtype} "
                            f"{value.shape}")


def check_performer(path: str | Path, points: np.ndarray | None, parents: np.ndarray | None,
                    frames: int) -> None:
    """``points`` (frames, B, 3), finite, and ``parents`` (B,) come together and form a
    tree: each parent is -1 or another joint's index."""
    if points is None and parents is None:
        return
    if points is None or parents is None:
        raise UserError(f"{path}: performer_points and performer_parents come together")
    if parents.ndim != 1 or parents.dtype.kind not in "iu":
        raise UserError(f"{path}: performer_parents must be a list of joint indices")
    if points.shape != (frames, len(parents), 3):
        raise UserError(f"{path}: performer_points has shape {points.shape}, expected "
                        f"({frames}, {len(parents)}, 3)")
    own = np.arange(len(parents))
    if np.any((parents < -1) | (parents >= len(parents)) | (parents == own)):
        raise UserError(f"{path}: performer_parents must hold -1 or the index of another "
                        "joint")
    if not np.all(np.isfinite(points)):
        raise UserError(f"{path}: performer_points holds a non-finite value")


def performer_bones(points: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """The bones (B', 2, 3) from each joint's parent to it, at one frame's points (B, 3)."""
    child = np.flatnonzero(parents >= 0)
    return np.stack([points[parents[child]], points[child]], axis=1)


REQUIRED = ("robot", "joint_names", "locked_joint_names", "locked_joint_values", "knot_period",
            "start_time", "control_points", "position_lower", "position_upper",
            "velocity_limit", "torque_limit", "armature", "reference_time", "reference_angles")


@dataclass
class Result:
    """The content of ``trajectory.npz``."""

    robot: str
    joint_names: list[str]
    locked_joint_names: list[str]
    locked_joint_values: np.ndarray
    spline: Spline
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_limit: np.ndarray
    torque_limit: np.ndarray
    armature: np.ndarray
    reference_time: np.ndarray
    reference_angles: np.ndarray
    reference_hand_positions: np.ndarray | None = None
    hand_frames: list[str] | None = None
    collision_model: CollisionModel | None = None
    reference_mode: str = "raw"
    reference_arm_directions: np.ndarray | None = None
    allow_looser: bool = False
    performer_points: np.ndarray | None = None
    performer_parents: np.ndarray | None = None
    acceleration_limit: np.ndarray | None = None  # (J,) rad/s^2, inf: none; None: no joint

    @property
    def acceleration_limits(self) -> np.ndarray:
        """(J,) the enforced acceleration limits, inf for a joint without one."""
        if self.acceleration_limit is None:
            return np.full(len(self.joint_names), np.inf)
        return np.asarray(self.acceleration_limit, float)

    @classmethod
    def from_robot(cls, robot: Robot, spline: Spline, reference_time: np.ndarray,
                   reference_angles: np.ndarray, hand_frames: list[str] | None = None,
                   reference_hand_positions: np.ndarray | None = None,
                   collision_model: CollisionModel | None = None,
                   reference_mode: str = "raw",
                   reference_arm_directions: np.ndarray | None = None,
                   performer_points: np.ndarray | None = None,
                   performer_parents: np.ndarray | None = None) -> Result:
        return cls(robot.spec.source, list(robot.joint_names), list(robot.locked_joint_names),
                   robot.locked_joint_values, spline, robot.position_lower,
                   robot.position_upper, robot.velocity_limit, robot.torque_limit,
                   robot.armature, reference_time, reference_angles,
                   reference_hand_positions, hand_frames, collision_model, reference_mode,
                   reference_arm_directions, robot.allow_looser, performer_points,
                   performer_parents, robot.acceleration_limit
                   if np.isfinite(robot.acceleration_limit).any() else None)

    @classmethod
    def of_motion(cls, robot: Robot, spline: Spline, motion,
                  collision_model: CollisionModel | None = None) -> Result:
        """The result of ``spline`` tracking a ``retarget.RetargetedMotion``."""
        return cls.from_robot(robot, spline, motion.times, motion.angles, motion.hand_frames,
                              motion.hand_positions, collision_model, motion.mode,
                              motion.arm_directions, motion.performer_points,
                              motion.performer_parents)

    def performer_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The performer's points (N, B, 3) at the first reference frame at or after each
        of ``times`` (N,), and the joints' parents (B,); None when the file has none."""
        if self.performer_points is None or self.performer_parents is None:
            return None
        frames = np.searchsorted(self.reference_time, times).clip(
            0, len(self.reference_time) - 1)
        return self.performer_points[frames], self.performer_parents

    def save(self, path: str | Path) -> None:
        arrays = dict(robot=self.robot, joint_names=np.array(self.joint_names),
                      locked_joint_names=np.array(self.locked_joint_names, dtype=str),
                      locked_joint_values=np.asarray(self.locked_joint_values, float),
                      knot_period=self.spline.knot_period, start_time=self.spline.start_time,
                      control_points=self.spline.control_points,
                      position_lower=self.position_lower, position_upper=self.position_upper,
                      velocity_limit=self.velocity_limit, torque_limit=self.torque_limit,
                      armature=self.armature, reference_time=self.reference_time,
                      reference_angles=self.reference_angles,
                      reference_mode=self.reference_mode,
                      limits_allow_looser=self.allow_looser)
        if self.reference_arm_directions is not None:
            arrays["reference_arm_directions"] = self.reference_arm_directions
        if self.reference_hand_positions is not None:
            arrays["reference_hand_positions"] = self.reference_hand_positions
            arrays["hand_frames"] = np.array(self.hand_frames)
        if self.collision_model is not None:
            arrays["collision_model"] = json.dumps(self.collision_model.to_dict())
        if self.performer_points is not None:
            arrays["performer_points"] = self.performer_points
            arrays["performer_parents"] = self.performer_parents
        if self.acceleration_limit is not None:
            arrays["acceleration_limit"] = self.acceleration_limit
        atomic_savez(path, **arrays)

    def problems(self) -> list[str]:
        """Breaches of the file layout above: wrong shapes, non-finite numbers, a knot period
        <= 0, reference times not increasing (empty when the content is well formed)."""
        joints, out = len(self.joint_names), []
        cp = np.asarray(self.spline.control_points)
        if cp.ndim != 2 or cp.shape[1] != joints or cp.shape[0] < 4:
            out.append(f"control_points has shape {cp.shape}, expected (K>=4, {joints})")
        shapes: dict[str, tuple[int, ...]] = {
            "position_lower": (joints,), "position_upper": (joints,),
            "velocity_limit": (joints,), "torque_limit": (joints,), "armature": (joints,),
            "locked_joint_values": (len(self.locked_joint_names),)}
        n = np.shape(self.reference_time)[0] if np.ndim(self.reference_time) == 1 else -1
        shapes |= {"reference_time": (max(n, 0),), "reference_angles": (max(n, 0), joints)}
        if self.reference_arm_directions is not None:
            shapes["reference_arm_directions"] = (max(n, 0), 6, 3)
        if self.reference_hand_positions is not None:
            shapes["reference_hand_positions"] = (max(n, 0), len(self.hand_frames or ()), 3)
        if self.performer_points is not None:
            bones = 0 if self.performer_parents is None else len(self.performer_parents)
            shapes["performer_points"] = (max(n, 0), bones, 3)
        arrays = {"control_points": cp, "knot_period": np.asarray(self.spline.knot_period),
                  "start_time": np.asarray(self.spline.start_time)}
        for key, shape in shapes.items():
            value = getattr(self, key)
            if np.shape(value) != shape:
                out.append(f"{key} has shape {np.shape(value)}, expected {shape}")
            arrays[key] = value
        for key, value in arrays.items():
            value = np.asarray(value)
            if not np.issubdtype(value.dtype, np.number):
                out.append(f"{key} holds {value.dtype} values, not numbers")
            elif not np.all(np.isfinite(value)):
                out.append(f"{key} holds a non-finite value ({value[~np.isfinite(value)][0]})")
        if not out:
            if not self.spline.knot_period > 0:
                out.append(f"knot_period must be > 0 s, got {self.spline.knot_period}")
            if n < 1 or np.any(np.diff(self.reference_time) <= 0):
                out.append("reference_time must hold at least one time, increasing")
            if np.any(self.position_lower > self.position_upper):
                out.append("position_lower is above position_upper")
            if np.any(self.velocity_limit <= 0) or np.any(self.torque_limit <= 0):
                out.append("velocity_limit and torque_limit must be > 0")
        return out + self._acceleration_problems(joints)

    def _acceleration_problems(self, joints: int) -> list[str]:
        """The acceleration limits' breaches: (J,) numbers > 0, inf allowed (no limit)."""
        if self.acceleration_limit is None:
            return []
        value = np.asarray(self.acceleration_limit)
        if value.shape != (joints,):
            return [f"acceleration_limit has shape {value.shape}, expected ({joints},)"]
        if not np.issubdtype(value.dtype, np.number):
            return [f"acceleration_limit holds {value.dtype} values, not numbers"]
        bad = value[~(value > 0)]  # NaN, -inf and <= 0 (inf is fine: no limit)
        return [f"acceleration_limit must be > 0 (inf: the joint has none), got {bad[0]}"] \
            if bad.size else []

    @classmethod
    def load(cls, path: str | Path) -> Result:
        """Read ``trajectory.npz``; a file that breaks the layout above raises
        :class:`UserError` naming the file and the field."""
        d = load_npz(path, REQUIRED)
        text = {}
        for key in ("robot", "reference_mode", "collision_model"):
            if key in d and (d[key].ndim != 0 or d[key].dtype.kind != "U"):
                raise UserError(f"{path}: {key} must be a text, got {d[key].dtype} "
                                f"{d[key].shape}")
            text[key] = str(d[key]) if key in d else None
        check_names(path, d, ("joint_names", "locked_joint_names", "hand_frames"))
        check_numeric(path, d, ("control_points", "knot_period", "start_time", "position_lower",
                                "position_upper", "velocity_limit", "torque_limit", "armature",
                                "locked_joint_values", "reference_time", "reference_angles",
                                "reference_hand_positions", "reference_arm_directions",
                                "performer_points", "performer_parents",
                                "acceleration_limit"))
        check_performer(path, d.get("performer_points"), d.get("performer_parents"),
                        len(d["reference_time"]))
        for key in ("knot_period", "start_time", "limits_allow_looser"):
            if key in d and d[key].ndim != 0:
                raise UserError(f"{path}: {key} must be a single value, got shape "
                                f"{d[key].shape}")
        if "limits_allow_looser" in d and d["limits_allow_looser"].dtype.kind != "b":
            raise UserError(f"{path}: limits_allow_looser must be true or false")
        mode = text["reference_mode"] or "raw"
        if mode not in ("feasible", "raw"):
            raise UserError(f"{path}: reference_mode {mode!r} unknown; allowed: feasible, raw")
        hands = d.get("reference_hand_positions")
        if hands is not None and "hand_frames" not in d:
            raise UserError(f"{path}: reference_hand_positions without hand_frames")
        collision = None
        if text["collision_model"] is not None:
            try:
                content = json.loads(text["collision_model"])
            except json.JSONDecodeError:
                raise UserError(f"{path}: collision_model is not valid JSON") from None
            collision = CollisionModel.from_dict(content, f"{path}: collision_model")
        try:
            result = cls(str(d["robot"]), [str(n) for n in d["joint_names"]],
                         [str(n) for n in d["locked_joint_names"]],
                         d["locked_joint_values"],
                         Spline(d["control_points"], float(d["knot_period"]),
                                float(d["start_time"])),
                         d["position_lower"], d["position_upper"], d["velocity_limit"],
                         d["torque_limit"], d["armature"], d["reference_time"],
                         d["reference_angles"], hands,
                         None if hands is None else [str(n) for n in d["hand_frames"]],
                         collision, mode, d.get("reference_arm_directions"),
                         bool(d.get("limits_allow_looser", False)),
                         d.get("performer_points"), d.get("performer_parents"),
                         d.get("acceleration_limit"))
        except (TypeError, ValueError) as exc:
            raise UserError(f"{path}: malformed field ({exc})") from None
        problems = result.problems()
        if problems:
            raise UserError(f"{path}: {problems[0]}")
        return result
