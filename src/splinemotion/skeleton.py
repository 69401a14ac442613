"""Skeleton maps: which BVH joints stand for the body points the retargeting needs.

The retargeting (``splinemotion.retarget``) reads a performer through 13 points: the hips,
both hip joints and the chest (they give the hips frame and the torso's orientation), the
head, and per arm the shoulder, elbow and wrist joints and a point beyond the wrist (the
hand's direction). A map names, for each point, BVH joint names tried in order (glob
patterns, ``fnmatch``: ``Bip*[ _]L[ _]Thigh``), optionally behind name ``prefixes`` (a
namespace such as ``mixamorig:``), and the skeleton's length unit and up axis (both only
describe the skeleton: the retargeting uses directions in a frame built from the rest pose,
so the angles do not depend on them).

Built-in maps (``data/skeletons/*.yaml``): CMU, LAFAN1, Mixamo (with and without its
namespace), 3ds Max Biped and Poser/DAZ. ``pick`` chooses among them from the joint names;
any other convention is a YAML file of the same layout (``motion.skeleton_map: FILE``)::

    name: my_studio
    units: cm                 # m, cm, mm, inch, or metres per unit (a number)
    up: y                     # x, y or z
    prefixes: ["", "rig:"]    # optional
    joints:
      hips: Root
      chest: [Chest, Spine]   # the first present wins
      ...                     # every point of POINTS
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from splinemotion import bvh
from splinemotion.errors import UserError
from splinemotion.yaml_file import read_yaml

#: The body points, in the order maps list them.
POINTS = ("hips", "left_hip", "right_hip", "chest", "head",
          "left_shoulder", "left_elbow", "left_wrist", "left_hand",
          "right_shoulder", "right_elbow", "right_wrist", "right_hand")
#: Metres per unit of the named length units.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
UP_AXES = ("x", "y", "z")
#: Built-in maps in the order ``pick`` prefers them when several fit equally well.
BUILT_IN = ("mixamo", "lafan1", "cmu", "biped", "poser")


@dataclass(frozen=True)
class SkeletonMap:
    name: str
    joints: dict[str, tuple[str, ...]]  # point -> BVH joint name patterns, tried in order
    prefixes: tuple[str, ...] = ("",)  # patterns put before each joint pattern
    metres_per_unit: float = 0.01
    up: str = "y"

    @classmethod
    def from_dict(cls, content: object, where: str) -> SkeletonMap:
        """From the YAML layout of the module docstring; errors name ``where`` and the key."""
        if not isinstance(content, dict):
            raise UserError(f"{where}: expected a mapping with name, units, up, joints")
        unknown = set(content) - {"name", "units", "up", "prefixes", "joints"}
        if unknown:
            raise UserError(f"{where}: unknown key {sorted(unknown)[0]!r}; allowed: name, "
                            "units, up, prefixes, joints")
        joints = content.get("joints")
        if not isinstance(joints, dict):
            raise UserError(f"{where}: joints must map each of {', '.join(POINTS)} to a BVH "
                            "joint name or a list of them")
        for point in POINTS:
            if point not in joints:
                raise UserError(f"{where}: joints.{point} is missing (needed: "
                                f"{', '.join(POINTS)})")
        extra = set(joints) - set(POINTS)
        if extra:
            raise UserError(f"{where}: joints.{sorted(extra)[0]} is not a body point; allowed: "
                            f"{', '.join(POINTS)}")
        return cls(str(content.get("name", Path(where).stem)),
                   {point: _names(joints[point], f"{where}: joints.{point}")
                    for point in POINTS},
                   _names(content.get("prefixes", [""]), f"{where}: prefixes", empty=True),
                   _units(content.get("units", "cm"), where), _up(content.get("up", "y"),
                                                                     where))

    @classmethod
    def load(cls, source: str | Path) -> SkeletonMap:
        """A built-in map by name, or a YAML file."""
        if str(source) in BUILT_IN:
            return built_in(str(source))
        return cls.from_dict(read_yaml(Path(source), "skeleton map"), str(source))

    def find(self, motion: bvh.Motion) -> tuple[dict[str, int], list[str], int]:
        """(the joint index of each point found, the points not found, how many points
        matched their first pattern). A pattern matching several joints is an error."""
        found, missing, first = {}, [], 0
        for point in POINTS:
            for rank, pattern in enumerate(self.joints[point]):
                hits = sorted({n for prefix in self.prefixes
                               for n in fnmatch.filter(motion.joint_names, prefix + pattern)})
                if len(hits) > 1:
                    raise UserError(f"{motion.path}: skeleton map {self.name!r}: the "
                                    f"{_spoken(point)} pattern {pattern!r} matches several "
                                    f"joints ({', '.join(hits[:4])})")
                if hits:
                    found[point] = motion.joint_names.index(hits[0])
                    first += rank == 0
                    break
            else:
                missing.append(point)
        return found, missing, first

    def resolve(self, motion: bvh.Motion) -> dict[str, int]:
        """The joint index of every point; a :class:`UserError` names the points missing
        (with the joint found in their place, when the arm's chain shows it) or an arm whose
        joints do not chain (shoulder the elbow's parent, elbow the wrist's, the hand below
        the wrist)."""
        found, missing, _ = self.find(motion)
        if missing:
            raise UserError(self.missing_message(motion, found, missing))
        _check_chains(motion, found, self)
        return found

    def missing_message(self, motion: bvh.Motion, found: dict[str, int],
                        missing: list[str]) -> str:
        """The points ``missing`` and what they looked for; for an arm, the joints above
        its lowest point found (what the skeleton calls that arm's bones)."""
        parts = [f"the {_spoken(p)} (looked for {', '.join(self.joints[p])})" for p in missing]
        for side in ("left", "right"):
            arm = [f"{side}_{p}" for p in ("hand", "wrist", "elbow", "shoulder")]
            lowest = next((p for p in arm if p in found), None)
            if lowest is None or not set(arm) & set(missing):
                continue
            chain: list[str] = []
            joint = int(motion.parents[found[lowest]])
            while joint >= 0 and len(chain) < 4:
                chain.append(repr(motion.joint_names[joint]))
                joint = int(motion.parents[joint])
            parts.append(f"above the {_spoken(lowest)} {motion.joint_names[found[lowest]]!r} "
                         f"come {', '.join(chain)}: name them in a skeleton map "
                         "(motion.skeleton_map)")
        return f"{motion.path}: skeleton map {self.name!r} finds no joint for " + "; ".join(
            parts)


def pick(motion: bvh.Motion) -> SkeletonMap:
    """The built-in map that fits ``motion``: every point found and the arms chained; among
    those, the one whose first choices match most points (then ``BUILT_IN`` order). None
    fits: a :class:`UserError` from the nearest map (fewest points missing, a broken chain
    counting as none missing)."""
    fits, failures = [], []
    for order, name in enumerate(BUILT_IN):
        skeleton = built_in(name)
        try:  # (a pattern matching several joints rules this map out, not the others)
            found, missing, first = skeleton.find(motion)
        except UserError as exc:
            failures.append(((len(POINTS), 0, order), str(exc)))
            continue
        if missing:
            failures.append(((len(missing), -first, order),
                             skeleton.missing_message(motion, found, missing)))
            continue
        try:
            _check_chains(motion, found, skeleton)
        except UserError as exc:
            failures.append(((0, -first, order), str(exc)))
            continue
        fits.append(((-first, order), skeleton))
    if fits:
        return min(fits, key=lambda fit: fit[0])[1]
    message = min(failures, key=lambda failure: failure[0])[1]
    raise UserError(f"{message} (no built-in skeleton map fits: {', '.join(BUILT_IN)}; the "
                    "nearest shown)")


@cache
def built_in(name: str) -> SkeletonMap:
    """A map shipped in ``data/skeletons``."""
    if name not in BUILT_IN:
        raise UserError(f"skeleton map {name!r} unknown; built in: {', '.join(BUILT_IN)} (or "
                        "a YAML file)")
    path = resources.files("splinemotion") / "data" / "skeletons" / f"{name}.yaml"
    return SkeletonMap.from_dict(read_yaml(Path(str(path)), "skeleton map"), name)


def _check_chains(motion: bvh.Motion, found: dict[str, int], skeleton: SkeletonMap) -> None:
    name = motion.joint_names
    for side in ("left", "right"):
        chain = [found[f"{side}_{p}"] for p in ("shoulder", "elbow", "wrist")]
        for (upper, point), lower in zip(((chain[0], "shoulder"), (chain[1], "elbow")),
                                         chain[1:]):
            parent = int(motion.parents[lower])
            if parent != upper:
                raise UserError(
                    f"{motion.path}: skeleton map {skeleton.name!r}: the {side} {point} "
                    f"matched joint {name[upper]!r}, but {name[lower]!r}'s parent is "
                    f"{name[parent] if parent >= 0 else None!r}: the skeleton names its "
                    f"{side} arm's bones differently (looked for "
                    f"{', '.join(skeleton.joints[f'{side}_{point}'])}); name them in a "
                    "skeleton map (motion.skeleton_map)")
        hand = found[f"{side}_hand"]
        while hand >= 0 and hand != chain[2]:
            hand = int(motion.parents[hand])
        if hand != chain[2]:
            raise UserError(f"{motion.path}: skeleton map {skeleton.name!r}: the {side} hand "
                            f"joint {name[found[f'{side}_hand']]!r} is not below the wrist "
                            f"{name[chain[2]]!r}")


def _spoken(point: str) -> str:
    return point.replace("_", " ")


def _names(value: object, where: str, empty: bool = False) -> tuple[str, ...]:
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, list) or not names or not all(
            isinstance(n, str) and (n or empty) for n in names):
        raise UserError(f"{where} must be a joint name or a non-empty list of names")
    return tuple(names)


def _units(value: object, where: str) -> float:
    if isinstance(value, str) and value in UNITS:
        return UNITS[value]
    if isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(
            value) and 1e-6 <= value <= 100:
        return float(value)
    raise UserError(f"{where}: units must be one of {', '.join(UNITS)} or metres per unit "
                    f"(a number in [1e-6, 100]), got {value!r}")


def _up(value: object, where: str) -> str:
    if value not in UP_AXES:
        raise UserError(f"{where}: up must be one of {', '.join(UP_AXES)}, got {value!r}")
    return str(value)
