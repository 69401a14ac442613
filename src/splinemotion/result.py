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
armature                  (J,)      actuator inertia I of eq. (6) (kg m^2)
reference_time            (N,)      times of the retargeted reference samples (s)
reference_angles          (N, J)    the reference the approach tracked: the feasible
                                    retargeting (default) or the raw Theta(n)
reference_mode            ()        ``feasible`` or ``raw``: which of the two
reference_arm_directions  (N, 6, 3) the performer's arm-segment unit vectors in the base
                                    frame (``retarget.ARM_SEGMENTS`` order), when known
reference_hand_positions  (N, H, 3) Pos(n) in the base frame (m), when used
hand_frames               (H,)      robot frames those positions are for, when used
collision_model           ()        JSON of the check points, capsules and pairs the run
                                    enforced (see ``collision.CollisionModel``), when used
========================= ========= ===========================================================

Writes are atomic: a temporary file in the same folder, then a rename.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splinemotion.bspline import Spline
from splinemotion.collision import CollisionModel
from splinemotion.errors import UserError
from splinemotion.robot import Robot


def _atomic_write(path: str | Path, write, mode: str = "wb") -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_savez(path: str | Path, **arrays) -> None:
    """``numpy.savez`` to ``path`` through a temporary file and a rename."""
    _atomic_write(path, lambda handle: np.savez(handle, **arrays))


def atomic_write_text(path: str | Path, write) -> None:
    """``write(handle)`` into a text file at ``path`` through a temporary file and a rename."""
    _atomic_write(path, write, "w")


def atomic_write_json(path: str | Path, content: dict) -> None:
    text = json.dumps(content, indent=2, sort_keys=False).encode() + b"\n"
    _atomic_write(path, lambda handle: handle.write(text))


def load_npz(path: str | Path, required: Iterable[str]) -> dict[str, np.ndarray]:
    """Arrays of an ``.npz`` file, with a clear error for a missing file or key."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            data = {key: archive[key] for key in archive.files}
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: not a NumPy .npz archive ({exc})") from None
    missing = [key for key in required if key not in data]
    if missing:
        raise UserError(f"{path}: missing field {missing[0]!r}")
    return data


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

    @classmethod
    def from_robot(cls, robot: Robot, spline: Spline, reference_time: np.ndarray,
                   reference_angles: np.ndarray, hand_frames: list[str] | None = None,
                   reference_hand_positions: np.ndarray | None = None,
                   collision_model: CollisionModel | None = None,
                   reference_mode: str = "raw",
                   reference_arm_directions: np.ndarray | None = None) -> Result:
        return cls(robot.spec.name, list(robot.joint_names), list(robot.locked_joint_names),
                   robot.locked_joint_values, spline, robot.position_lower,
                   robot.position_upper, robot.velocity_limit, robot.torque_limit,
                   robot.armature, reference_time, reference_angles,
                   reference_hand_positions, hand_frames, collision_model, reference_mode,
                   reference_arm_directions)

    @classmethod
    def of_motion(cls, robot: Robot, spline: Spline, motion,
                  collision_model: CollisionModel | None = None) -> Result:
        """The result of ``spline`` tracking a ``retarget.RetargetedMotion``."""
        return cls.from_robot(robot, spline, motion.times, motion.angles, motion.hand_frames,
                              motion.hand_positions, collision_model, motion.mode,
                              motion.arm_directions)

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
                      reference_mode=self.reference_mode)
        if self.reference_arm_directions is not None:
            arrays["reference_arm_directions"] = self.reference_arm_directions
        if self.reference_hand_positions is not None:
            arrays["reference_hand_positions"] = self.reference_hand_positions
            arrays["hand_frames"] = np.array(self.hand_frames)
        if self.collision_model is not None:
            arrays["collision_model"] = json.dumps(self.collision_model.to_dict())
        atomic_savez(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Result:
        d = load_npz(path, REQUIRED)
        joints = [str(n) for n in d["joint_names"]]
        cp = d["control_points"]
        if cp.ndim != 2 or cp.shape[1] != len(joints) or cp.shape[0] < 4:
            raise UserError(f"{path}: control_points has shape {cp.shape}, expected (K>=4, "
                            f"{len(joints)})")
        for key in ("position_lower", "position_upper", "velocity_limit", "torque_limit",
                    "armature"):
            if d[key].shape != (len(joints),):
                raise UserError(f"{path}: {key} has shape {d[key].shape}, expected "
                                f"({len(joints)},)")
        if not float(d["knot_period"]) > 0:
            raise UserError(f"{path}: knot_period must be > 0")
        hands = d.get("reference_hand_positions")
        mode = str(d.get("reference_mode", "raw"))
        if mode not in ("feasible", "raw"):
            raise UserError(f"{path}: reference_mode {mode!r} unknown; allowed: feasible, raw")
        directions = d.get("reference_arm_directions")
        n = len(d["reference_time"])
        if directions is not None and directions.shape != (n, 6, 3):
            raise UserError(f"{path}: reference_arm_directions has shape {directions.shape}, "
                            f"expected ({n}, 6, 3)")
        collision = None
        if "collision_model" in d:
            try:
                content = json.loads(str(d["collision_model"]))
            except json.JSONDecodeError:
                raise UserError(f"{path}: collision_model is not valid JSON") from None
            collision = CollisionModel.from_dict(content, f"{path}: collision_model")
        return cls(str(d["robot"]), joints, [str(n) for n in d["locked_joint_names"]],
                   d["locked_joint_values"],
                   Spline(cp, float(d["knot_period"]), float(d["start_time"])),
                   d["position_lower"], d["position_upper"], d["velocity_limit"],
                   d["torque_limit"], d["armature"], d["reference_time"],
                   d["reference_angles"], hands,
                   None if hands is None else [str(n) for n in d["hand_frames"]], collision,
                   mode, directions)
