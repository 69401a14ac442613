"""BVH motion-capture files: parsing (LF/CRLF/CR, any channel order) and forward kinematics.

A BVH rotation with channels ``Zrotation Yrotation Xrotation`` is ``Rz @ Ry @ Rx`` (the
listed order, applied to the child's local vectors); angles are in degrees by the format's
definition. Lengths keep the file's unit: the retargeting uses only directions and ratios.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from splinemotion.errors import UserError

_CHANNELS = ("xposition", "yposition", "zposition", "xrotation", "yrotation", "zrotation")
MAX_DEPTH = 64  # nesting of joints (a human skeleton: ~10)
MAX_JOINTS = 1000
MAX_FRAME_TIME = 10.0  # s
MAX_BYTES = 1 << 30  # 1 GiB of text


@dataclass(frozen=True)
class Motion:
    """A parsed BVH clip. Joints include the end sites (named ``<parent>_end``)."""

    path: str
    joint_names: list[str]
    parents: np.ndarray  # (B,), -1 for the root
    offsets: np.ndarray  # (B, 3), rest offset from the parent joint
    channels: list[list[str]]  # per joint, lower-case channel names in file order
    frame_time: float
    values: np.ndarray  # (N, C) channel values per frame

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]

    @property
    def times(self) -> np.ndarray:
        return self.frame_time * np.arange(self.n_frames)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UserError(f"{self.path}: no joint {name!r} in the skeleton") from None


class _Tokens:
    """Whitespace tokens of the HIERARCHY section with their line numbers."""

    def __init__(self, path: str, lines: list[str]):
        self.path = path
        self.items = [(tok, n + 1) for n, line in enumerate(lines) for tok in line.split()]
        self.pos = 0

    def error(self, message: str, line: int | None = None) -> UserError:
        if line is None:
            line = self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1
        return UserError(f"{self.path}:{line}: {message}")

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(f"file ends while expecting {what}")
        self.pos += 1
        return self.items[self.pos - 1]

    def name(self, line: int) -> str:
        """The words left on ``line`` up to a '{': a joint name, which may hold spaces (3ds
        Max Biped's "Bip01 L UpperArm"), joined by single spaces."""
        words = []
        while (self.pos < len(self.items) and self.items[self.pos][1] == line
               and self.items[self.pos][0] != "{"):
            words.append(self.items[self.pos][0])
            self.pos += 1
        if not words:
            raise self.error("expected a joint name", line)
        return " ".join(words)

    def expect(self, word: str) -> int:
        tok, line = self.next(repr(word))
        if tok.lower() != word.lower():
            raise self.error(f"expected {word!r}, found {tok!r}", line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(f"expected a number for {what}, found {tok!r}", line) from None
        if not np.isfinite(value):
            raise self.error(f"{what} is {tok}", line)
        return value


def parse(path: str | Path, text: str | None = None) -> Motion:
    """Read a BVH file (or its ``text``); malformed input raises :class:`UserError`
    naming the file and line."""
    path = str(path)
    if text is None:
        try:
            if Path(path).stat().st_size > MAX_BYTES:
                raise UserError(f"{path}: larger than {MAX_BYTES >> 20} MiB; not a clip this "
                                "tool reads (split it)")
            text = Path(path).read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            raise UserError(f"{path}: cannot read BVH file ({exc.strerror})") from None
    if "\0" in text:
        raise UserError(f"{path}: holds NUL bytes; not a BVH text file")
    lines = text.splitlines()
    motion_line = next((n for n, line in enumerate(lines) if line.strip().upper() == "MOTION"),
                       None)
    if motion_line is None:
        raise UserError(f"{path}: not a BVH file (no MOTION section)")
    tokens = _Tokens(path, lines[:motion_line])
    tokens.expect("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []

    def joint(parent: int, is_end: bool, depth: int, line: int) -> None:
        index = len(names)
        if depth > MAX_DEPTH or index >= MAX_JOINTS:
            raise tokens.error(f"skeleton deeper than {MAX_DEPTH} joints or larger than "
                               f"{MAX_JOINTS}; not a human skeleton")
        if is_end:
            names.append(f"{names[parent]}_end")
        else:
            name = tokens.name(line)
            if name in names:
                raise tokens.error(f"joint name {name!r} appears twice")
            names.append(name)
        parents.append(parent)
        offsets.append([])
        channels.append([])
        tokens.expect("{")
        tokens.expect("OFFSET")
        offsets[index] = [tokens.number("OFFSET x"), tokens.number("OFFSET y"),
                          tokens.number("OFFSET z")]
        if not is_end:
            tokens.expect("CHANNELS")
            count_tok, line = tokens.next("a channel count")
            if not count_tok.isdigit() or int(count_tok) > len(_CHANNELS):
                raise tokens.error(f"expected a channel count 0..{len(_CHANNELS)}, found "
                                   f"{count_tok!r}", line)
            for _ in range(int(count_tok)):
                tok, line = tokens.next("a channel name")
                if tok.lower() not in _CHANNELS:
                    raise tokens.error(f"unknown channel {tok!r}; allowed: Xposition, "
                                       "Yposition, Zposition, Xrotation, Yrotation, Zrotation",
                                       line)
                channels[index].append(tok.lower())
        while True:
            tok, line = tokens.next("'JOINT', 'End Site' or '}'")
            if tok == "}":
                return
            if is_end:
                raise tokens.error(f"an End Site cannot have children, found {tok!r}", line)
            if tok.upper() == "JOINT":
                joint(index, False, depth + 1, line)
            elif tok.lower() == "end":
                tokens.expect("Site")
                joint(index, True, depth + 1, line)
            else:
                raise tokens.error(f"expected 'JOINT', 'End Site' or '}}', found {tok!r}", line)

    joint(-1, False, 0, tokens.expect("ROOT"))
    if tokens.pos != len(tokens.items):
        raise tokens.error(f"unexpected {tokens.items[tokens.pos][0]!r} after the skeleton")

    header = [(n, lines[n].strip()) for n in range(motion_line + 1, min(motion_line + 3,
                                                                          len(lines)))]
    n_frames = frame_time = None
    for n, line in header:
        key, _, value = line.partition(":")
        try:
            if key.strip().lower() == "frames":
                n_frames = int(value)
            elif key.strip().lower() == "frame time":
                frame_time = float(value)
        except ValueError:
            raise UserError(f"{path}:{n + 1}: bad {key.strip()!r} value {value.strip()!r}") \
                from None
    if n_frames is None or frame_time is None:
        raise UserError(f"{path}:{motion_line + 2}: expected 'Frames: N' and 'Frame Time: dt'")
    if n_frames < 2:
        raise UserError(f"{path}:{motion_line + 2}: Frames is {n_frames}; need at least 2")
    if not (np.isfinite(frame_time) and 0 < frame_time <= MAX_FRAME_TIME):
        raise UserError(f"{path}:{motion_line + 3}: Frame Time must be a number of seconds in "
                        f"(0, {MAX_FRAME_TIME:g}], got {frame_time}")
    n_channels = sum(len(c) for c in channels)
    if n_channels == 0:
        raise UserError(f"{path}: the skeleton has no channels; no motion to read")
    first = motion_line + 3
    rows = [line for line in lines[first:] if line.strip()]
    if len(rows) != n_frames:
        raise UserError(f"{path}: {'truncated: ' if len(rows) < n_frames else ''}header says "
                        f"{n_frames} frames, file has {len(rows)}")
    try:
        values = np.array([np.array(r.split(), dtype=float) for r in rows[:n_frames]])
    except ValueError:
        values = None
    if values is None or values.ndim != 2 or values.shape[1] != n_channels:
        for n, row in enumerate(rows[:n_frames]):
            fields = row.split()
            if len(fields) != n_channels:
                raise UserError(f"{path}:{first + n + 1}: frame {n} has {len(fields)} values, "
                                f"the skeleton has {n_channels} channels")
            try:
                np.array(fields, dtype=float)
            except ValueError:
                raise UserError(f"{path}:{first + n + 1}: frame {n} has a non-number") from None
        raise UserError(f"{path}: the frames do not read as {n_channels} numbers each")
    bad = ~np.isfinite(values)
    if bad.any():
        n, c = np.argwhere(bad)[0]
        owner = np.repeat(np.arange(len(names)), [len(ch) for ch in channels])[c]
        raise UserError(f"{path}:{first + n + 1}: frame {n} has {values[n, c]} in channel "
                        f"{c} ({names[owner]})")
    return Motion(path, names, np.array(parents), np.array(offsets, float), channels,
                  frame_time, values)


def drop_reference_pose(motion: Motion) -> Motion:
    """Drop a leading reference pose: CMU's BVH conversions start with a reference-pose line
    whose rotations are whole degrees before the captured frames (a first line of whole-degree
    rotations followed by a line that is not)."""
    rotation = np.array([c.endswith("rotation") for ch in motion.channels for c in ch])
    angles = motion.values[:, rotation]
    whole = np.all(angles == np.round(angles), axis=1)
    if motion.n_frames > 2 and whole[0] and not whole[1]:
        return Motion(motion.path, motion.joint_names, motion.parents, motion.offsets,
                      motion.channels, motion.frame_time, motion.values[1:])
    return motion


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((len(a), 3, 3))
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    out[:, i, i] = 1.0
    out[:, j, j] = c
    out[:, k, k] = c
    out[:, k, j] = s
    out[:, j, k] = -s
    return out


def forward_kinematics(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions (N, B, 3) and rotations (N, B, 3, 3) of every frame."""
    n = motion.n_frames
    count = len(motion.joint_names)
    positions = np.zeros((n, count, 3))
    rotations = np.zeros((n, count, 3, 3))
    column = 0
    for b in range(count):
        local_r = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        local_p = np.broadcast_to(motion.offsets[b], (n, 3)).copy()
        for name in motion.channels[b]:
            value = motion.values[:, column]
            column += 1
            if name.endswith("position"):
                local_p[:, "xyz".index(name[0])] += value
            else:
                local_r = local_r @ _axis_rotation(name[0], value)
        parent = motion.parents[b]
        if parent < 0:
            positions[:, b], rotations[:, b] = local_p, local_r
        else:
            rotations[:, b] = rotations[:, parent] @ local_r
            positions[:, b] = positions[:, parent] + np.einsum("nij,nj->ni",
                                                               rotations[:, parent], local_p)
    return positions, rotations


def rest_positions(motion: Motion) -> np.ndarray:
    """Joint positions (B, 3) with every rotation at zero (the skeleton's rest pose)."""
    positions = np.zeros((len(motion.joint_names), 3))
    for b, parent in enumerate(motion.parents):
        positions[b] = motion.offsets[b] + (positions[parent] if parent >= 0 else 0.0)
    return positions


# --- clips ------------------------------------------------------------------------------------

DEFAULT_CLIP = "cmu_05_01.bvh"


def bundled_clip() -> Path:
    """The embedded default clip (CMU 05_01, see ``data/ATTRIBUTION.md``)."""
    return Path(str(resources.files("splinemotion") / "data" / DEFAULT_CLIP))


def excerpt(motion: Motion, start: float, duration: float | None) -> Motion:
    """Frames of ``motion`` from ``start`` seconds, ``duration`` seconds long (None: to the end)."""
    length = (motion.n_frames - 1) * motion.frame_time
    if not (np.isfinite(start) and 0 <= start < length) or (
            duration is not None and not (np.isfinite(duration) and duration > 0)):
        raise UserError(f"{motion.path}: excerpt start={start} s, duration={duration} s is "
                        f"outside the clip ({length:.2f} s)")
    first = int(round(start / motion.frame_time))
    last = motion.n_frames if duration is None else first + int(round(
        min(duration, length) / motion.frame_time)) + 1
    if min(last, motion.n_frames) - first < 2:
        raise UserError(f"{motion.path}: excerpt start={start} s, duration={duration} s holds "
                        f"fewer than 2 frames (a frame lasts {motion.frame_time:g} s)")
    values = motion.values[first:min(last, motion.n_frames)]
    return Motion(motion.path, motion.joint_names, motion.parents, motion.offsets,
                      motion.channels, motion.frame_time, values)


def load_clip(path: str | None, start: float = 0.0, duration: float | None = None,
              keep_first_frame: bool = False) -> Motion:
    motion = parse(bundled_clip() if path is None else path)
    if not keep_first_frame:
        motion = drop_reference_pose(motion)
    return excerpt(motion, start, duration)
