"""Run configurations (``splinemotion run CONFIG.yaml``), schema-checked.

Every mistake names the file, the key and what is allowed. Relative paths are relative to
the config file's folder. The layout::

    robot: talos                      # talos | romeo | g1 | a robot spec YAML file
    motion:                           # exactly one of bvh / file
      bvh: bundled                    # a BVH path, or "bundled" for the embedded CMU clip
      start: 0.0                      # excerpt (s)
      duration: null
      keep_first_frame: false
      skeleton_map: null              # cmu | lafan1 | mixamo | biped | poser | a YAML file
                                      # (null: the built-in map that fits the joint names)
    retarget:                         # how the reference is made from a BVH clip
      mode: feasible                  # feasible (within the limits) | raw (the paper's Theta)
      hand_position: 10.0             # ... and the other FeasibleSettings fields
    joints: null                      # controlled joints (default: the upper body)
    limits:
      velocity_scale: 1.0             # <= 1 unless allow_looser
      torque_scale: 1.0
      acceleration: null              # rad/s^2 for every joint without one (null: none)
      overrides: {}                   # joint -> {lower, upper, velocity, effort, armature,
                                      #           acceleration}
      allow_looser: false             # true: limits looser than the URDF's are allowed
                                      # (recorded in the result, printed by every verify)
    collision: default                # "default", "none", or {points, capsules, pairs}
    approach: filter                  # filter | optimization | stream
    filter: {...}                     # FilterSettings fields
    optimization: {...}               # OptimizationSettings fields
    stream: {...}                     # StreamSettings fields (the real-time approach)
    hierarchy: {levels: 0, ...}       # HierarchySettings: refinement, coarse start
    output: out/run                   # folder for trajectory.npz, report.json, figures/
    plots: true
    animation: true                   # animation.mp4 (.gif without ffmpeg): performer, robot
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from splinemotion.collision import CollisionModel
from splinemotion.errors import UserError
from splinemotion.feasible import FeasibleSettings
from splinemotion.filtering import FilterSettings
from splinemotion.hierarchy import HierarchySettings
from splinemotion.optimization import OptimizationSettings
from splinemotion.realtime import StreamSettings
from splinemotion.retarget import MODES
from splinemotion.robot import load_spec
from splinemotion.skeleton import BUILT_IN, SkeletonMap
from splinemotion.validation import Range, at_least, check_ranges
from splinemotion.yaml_file import read_yaml

APPROACHES = ("filter", "optimization", "stream")


@dataclass
class MotionSource:
    bvh: str | None = None
    file: str | None = None
    start: float = 0.0
    duration: float | None = None
    keep_first_frame: bool = False
    skeleton_map: str | None = None  # a built-in map's name or a YAML file (None: picked)

    RANGES: ClassVar[dict[str, Range]] = {"start": at_least(0.0, 1e6, "s"),
                                          "duration": Range(0.0, 1e6, unit="s")}

    def check(self) -> None:
        check_ranges(self, self.RANGES, "motion")


@dataclass
class LimitSettings:
    velocity_scale: float = 1.0
    torque_scale: float = 1.0
    acceleration: float | None = None  # rad/s^2, for joints the spec and overrides leave
    overrides: dict = field(default_factory=dict)
    allow_looser: bool = False

    RANGES: ClassVar[dict[str, Range]] = {"velocity_scale": Range(0.0, 100.0),
                                          "torque_scale": Range(0.0, 100.0),
                                          "acceleration": Range(0.0, 1e6, unit="rad/s^2")}

    def check(self) -> None:
        check_ranges(self, self.RANGES, "limits")
        for key in ("velocity_scale", "torque_scale"):
            if getattr(self, key) > 1 and not self.allow_looser:
                raise UserError(f"limits.{key} {getattr(self, key):g} > 1 loosens the URDF's "
                                "limits; set limits.allow_looser: true to run with them")
        for joint, values in self.overrides.items():
            if not isinstance(values, dict):
                raise UserError(f"limits.overrides.{joint} must be a mapping of lower, upper, "
                                "velocity, effort, armature, acceleration")
            for key, value in values.items():
                if isinstance(value, bool) or not isinstance(value, (int, float)) \
                        or not math.isfinite(value):
                    raise UserError(f"limits.overrides.{joint}.{key} must be a finite "
                                    f"number, got {value!r}")


@dataclass
class RetargetSettings(FeasibleSettings):
    """``retarget:``: the mode and, for ``feasible``, the FeasibleSettings fields."""

    mode: str = "feasible"


@dataclass
class RunConfig:
    path: str
    robot: str
    motion: MotionSource
    output: str
    joints: list[str] | None = None
    retarget: RetargetSettings = field(default_factory=RetargetSettings)
    limits: LimitSettings = field(default_factory=LimitSettings)
    collision: str | CollisionModel = "default"
    approach: str = "filter"
    filter: FilterSettings = field(default_factory=FilterSettings)
    optimization: OptimizationSettings = field(default_factory=OptimizationSettings)
    hierarchy: HierarchySettings = field(default_factory=HierarchySettings)
    stream: StreamSettings = field(default_factory=StreamSettings)
    plots: bool = True  # figures/ beside the result (angle, velocity, torque, summary)
    animation: bool = True  # animation.mp4 (.gif without ffmpeg): performer beside robot


def _check_type(where: str, value, annotation):
    """``value`` converted to the dataclass field's type, or a UserError naming ``where``."""
    options = (typing.get_args(annotation)
               if typing.get_origin(annotation) in (typing.Union, types.UnionType)
               else (annotation,))
    if value is None and type(None) in options:
        return None
    for option in options:
        base = typing.get_origin(option) or option
        if base is bool and isinstance(value, bool):
            return value
        if base in (int, float) and isinstance(value, (int, float)) \
                and not isinstance(value, bool):
            if not math.isfinite(value):
                raise UserError(f"{where}: expected a finite number, got {value!r}")
            if base is int and float(value) != int(value):
                continue
            return base(value)
        if base is str and isinstance(value, str):
            return value
        if base is list and isinstance(value, list) and all(isinstance(v, str) for v in value):
            return value
        if base is dict and isinstance(value, dict):
            return value
    names = " or ".join("null" if o is type(None) else getattr(o, "__name__", str(o))
                        for o in options)
    raise UserError(f"{where}: expected {names}, got {value!r}")


def _fill(cls, content, where: str):
    """A ``cls`` dataclass from a mapping; unknown keys and bad types name the key."""
    if content is None:
        content = {}
    if not isinstance(content, dict):
        raise UserError(f"{where}: expected a mapping of {', '.join(_fields(cls))}")
    _reject_unknown(content, _fields(cls), where)
    hints = typing.get_type_hints(cls)
    return cls(**{k: _check_type(f"{where}.{k}", v, hints[k]) for k, v in content.items()})


def _reject_unknown(content: dict, allowed: list[str], where: str) -> None:
    unknown = [k for k in content if k not in allowed]
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")


def _fields(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if f.name != "path"]


def load_config(path: str | Path) -> RunConfig:
    path = Path(path)
    content = read_yaml(path, "config")
    where = str(path)
    if not isinstance(content, dict):
        raise UserError(f"{where}: expected a mapping with robot, motion, approach, output")
    _reject_unknown(content, _fields(RunConfig), where)
    for key in ("robot", "motion", "output"):
        if key not in content:
            raise UserError(f"{where}: missing key {key!r}")
    robot = _check_type(f"{where}: robot", content["robot"], str)
    if robot.endswith((".yaml", ".yml")):
        robot = os.path.normpath(path.parent / robot)
    try:
        load_spec(robot)
    except UserError as exc:
        raise UserError(f"{where}: robot: {exc}") from None
    approach = _check_type(f"{where}: approach", content.get("approach", "filter"), str)
    if approach not in APPROACHES:
        raise UserError(f"{where}: approach {approach!r} unknown; allowed: "
                        f"{', '.join(APPROACHES)}")
    motion = _fill(MotionSource, content["motion"], f"{where}: motion")
    if (motion.bvh is None) == (motion.file is None):
        raise UserError(f"{where}: motion needs exactly one of 'bvh' (a BVH file or "
                        "'bundled') and 'file' (a motion.npz from 'retarget')")
    base = path.parent
    if motion.bvh not in (None, "bundled"):
        motion.bvh = os.path.normpath(base / motion.bvh)
    if motion.file is not None:
        motion.file = os.path.normpath(base / motion.file)
    if motion.skeleton_map is not None:
        if motion.file is not None:
            raise UserError(f"{where}: motion.skeleton_map reads a BVH clip; motion.file was "
                            "retargeted already")
        if motion.skeleton_map not in BUILT_IN:
            motion.skeleton_map = os.path.normpath(base / motion.skeleton_map)
        try:
            SkeletonMap.load(motion.skeleton_map)
        except UserError as exc:
            raise UserError(f"{where}: motion.skeleton_map: {exc}") from None
    collision = content.get("collision", "default")
    if isinstance(collision, dict):
        collision = CollisionModel.from_dict(collision, f"{where}: collision")
    elif collision not in ("default", "none"):
        raise UserError(f"{where}: collision must be 'default', 'none' or a mapping of "
                        "points, capsules and pairs")
    settings = _fill(FilterSettings, content.get("filter"), f"{where}: filter")
    retarget_settings = _fill(RetargetSettings, content.get("retarget"), f"{where}: retarget")
    if retarget_settings.mode not in MODES:
        raise UserError(f"{where}: retarget.mode must be one of {', '.join(MODES)}, got "
                        f"{retarget_settings.mode!r}")
    if motion.file is not None and "retarget" in content:
        raise UserError(f"{where}: retarget applies to a BVH motion; motion.file was "
                        "retargeted already (its mode is recorded in it)")
    for key in ("bvh", "file"):
        source = getattr(motion, key)
        if source not in (None, "bundled") and not Path(source).is_file():
            raise UserError(f"{where}: motion.{key}: {source}: no such file")
    optimization = _fill(OptimizationSettings, content.get("optimization"),
                         f"{where}: optimization")
    hierarchy = _fill(HierarchySettings, content.get("hierarchy"), f"{where}: hierarchy")
    stream = _fill(StreamSettings, content.get("stream"), f"{where}: stream")
    limits = _fill(LimitSettings, content.get("limits"), f"{where}: limits")
    for checked in (motion, limits, settings, retarget_settings, optimization, hierarchy,
                    stream):
        try:
            checked.check()
        except UserError as exc:
            raise UserError(f"{where}: {exc}") from None
    plots = _check_type(f"{where}: plots", content.get("plots", True), bool)
    animation = _check_type(f"{where}: animation", content.get("animation", True), bool)
    joints = content.get("joints")
    output = _check_type(f"{where}: output", content["output"], str)
    if not output.strip() or "\0" in output:
        raise UserError(f"{where}: output must name a folder, got {output!r}")
    return RunConfig(str(path), robot, motion, os.path.normpath(base / output),
                     None if joints is None else _check_type(f"{where}: joints", joints,
                                                             list[str]),
                     retarget_settings, limits, collision, approach, settings, optimization,
                     hierarchy, stream, plots, animation)
