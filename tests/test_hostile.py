"""A corpus of hostile and odd inputs, as a new user (or a script gone wrong) would give them.

Every case runs the real command line (``splinemotion.cli.main``) in a folder that already
holds a previous run's output, and asserts: the exit code, one line on stderr naming the file
and the key (or option) at fault, no traceback, no new, leftover or partial file anywhere in
the folder, and the previous output byte for byte intact. The bad files are made from the
bundled clips and a real result (the classes of issue 18 and more).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from conftest import clip_path
from splinemotion import cli
from splinemotion.bvh import bundled_clip

GOOD_CONFIG = ("robot: talos\nmotion: {bvh: bundled, duration: 0.5}\nretarget: {mode: raw}\n"
               "collision: none\napproach: filter\nplots: false\nanimation: false\n")


@pytest.fixture(scope="module")
def earlier(tmp_path_factory) -> Path:
    """A folder with a previous session's outputs: motion.npz, trajectory.npz + report.json
    (a decomposition) and run/ (a whole run), all real."""
    folder = tmp_path_factory.mktemp("earlier")
    assert cli.main(["retarget", "--duration", "0.6", "--mode", "raw", "-o",
                     str(folder / "motion.npz")]) == 0
    assert cli.main(["decompose", str(folder / "motion.npz"), "-o",
                     str(folder / "trajectory.npz")]) == 0
    (folder / "run.yaml").write_text(GOOD_CONFIG + "output: run\n")
    assert cli.main(["run", str(folder / "run.yaml")]) in (0, 1)
    return folder


def snapshot(folder: Path) -> dict[str, str]:
    """Every entry below ``folder`` (hidden ones too) and a digest of each file's bytes."""
    out = {}
    for path in sorted(folder.rglob("*")):
        key = str(path.relative_to(folder))
        out[key] = (hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file()
                    and not path.is_symlink() else "dir" if path.is_dir() else "special")
    return out


@dataclass(frozen=True)
class Case:
    id: str
    argv: Callable[[Path], list[str]]  # the arguments, given the case's folder
    expect: tuple[str, ...]  # substrings of the one error line (file / key / option)
    code: int = 2


CASES: list[Case] = []


def case(id: str, argv: Callable[[Path], list[str]], *expect: str, code: int = 2) -> None:
    CASES.append(Case(id, argv, expect, code))


def clip_text() -> str:
    return bundled_clip().read_text()


def write(folder: Path, name: str, content: str | bytes) -> str:
    path = folder / "inputs" / name
    path.parent.mkdir(exist_ok=True)
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return str(path)


# --- numeric command-line options -------------------------------------------------------------

BAD_NUMBERS = {"nan": "nan", "inf": "inf", "neg_inf": "-inf", "negative": "-1",
               "huge": "1e300", "word": "abc", "empty": "", "zero": "0"}
OPTIONS = [  # (command and its other arguments, option, values that are out of range)
    (("retarget", "-o", "{d}/motion.npz"), "--start", ("nan", "inf", "negative", "huge", "word")),
    (("retarget", "-o", "{d}/motion.npz"), "--duration", tuple(BAD_NUMBERS)),
    (("decompose", "{d}/motion.npz", "-o", "{d}/trajectory.npz"), "--rate", tuple(BAD_NUMBERS)),
    (("decompose", "{d}/motion.npz", "-o", "{d}/trajectory.npz"), "--threshold",
     ("nan", "inf", "negative", "word")),
    (("decompose", "{d}/motion.npz", "-o", "{d}/trajectory.npz"), "--velocity-scale",
     ("nan", "inf", "negative", "huge", "word")),
    (("decompose", "{d}/motion.npz", "-o", "{d}/trajectory.npz"), "--torque-scale",
     ("nan", "inf", "negative", "huge")),
    (("stream", "--result", "{d}/trajectory.npz"), "--rate",
     ("nan", "inf", "negative", "huge", "zero")),
    (("stream", "--result", "{d}/trajectory.npz"), "--drive-rate",
     ("nan", "inf", "negative", "huge")),
    (("stream", "--result", "{d}/trajectory.npz"), "--duration", ("nan", "inf", "negative")),
    (("stream", "--result", "{d}/trajectory.npz"), "--torque-scale", ("nan", "negative")),
    (("animate", "{d}/trajectory.npz", "-o", "{d}/a.gif"), "--fps",
     ("nan", "inf", "negative", "huge", "word", "zero")),
    (("animate", "{d}/trajectory.npz", "-o", "{d}/a.gif"), "--max-seconds", ("nan", "negative")),
    (("verify", "{d}/trajectory.npz"), "--rate",
     ("nan", "inf", "negative", "huge", "word", "zero")),
    (("verify", "{d}/trajectory.npz"), "--angle-tolerance", ("nan", "inf", "negative", "huge")),
    (("verify", "{d}/trajectory.npz"), "--velocity-tolerance",
     ("nan", "inf", "negative", "huge")),
    (("verify", "{d}/trajectory.npz"), "--torque-tolerance", ("nan", "inf", "negative", "huge")),
    (("view", "{d}/trajectory.npz", "--no-browser"), "--loops",
     ("negative", "word", "huge", "zero")),
    (("view", "{d}/trajectory.npz", "--no-browser"), "--fps", ("nan", "zero", "huge")),
]
for command, name, values in OPTIONS:
    for value in values:
        case(f"option-{command[0]}{name}-{value}",
             lambda d, c=command, n=name, v=value: [a.format(d=d / "earlier") for a in c]
             + [f"{n}={BAD_NUMBERS[v]}"], f"argument {name}")
case("option-stream-fps-zero", lambda d: ["stream", "--drive-rate", "0"], "--drive-rate")
case("option-unknown", lambda d: ["verify", "x.npz", "--meshs"], "unrecognized arguments")
case("option-no-command", lambda d: [], "required: COMMAND")
case("option-mode", lambda d: ["retarget", "--mode", "nice"], "argument --mode")
case("option-duration-below-a-frame",
     lambda d: ["retarget", "--duration", "0.001", "-o", str(d / "earlier/motion.npz")],
     "cmu_05_01.bvh", "fewer than 2 frames")
case("option-start-after-the-end",
     lambda d: ["retarget", "--start", "1000", "-o", str(d / "earlier/motion.npz")],
     "cmu_05_01.bvh", "outside the clip")

# --- run configurations ---------------------------------------------------------------------

CONFIG_VALUES = {  # key path -> bad values (YAML) that must be refused naming that key
    "motion.start": (".nan", "-1", ".inf", "'x'"),
    "motion.duration": (".nan", "0", "-2", ".inf"),
    "limits.velocity_scale": (".nan", "0", ".inf", "1.5", "'fast'"),
    "limits.torque_scale": (".nan", "-1", "1e300", "2"),
    "limits.acceleration": (".nan", "-1", "0", ".inf", "'fast'"),
    "filter.rate": (".nan", "0", ".inf", "1e6"),
    "filter.threshold": (".nan", "-0.1"),
    "filter.fraction": (".nan", "2"),
    "filter.passes": ("-1", "1.5", "1e9"),
    "filter.tolerance": (".nan", "0"),
    "filter.dense_rate": (".nan", "0", "1e9"),
    "filter.samples_per_period": ("0", ".nan"),
    "filter.torque_points": ("0", "1000"),
    "filter.mode": ("'magic'", "3"),
    "optimization.rate": (".nan", "-5", "1e6"),
    "optimization.weight": (".nan", "-1", ".inf"),
    "optimization.torque_margin": (".nan", "1", "-0.1"),
    "optimization.collision_margin": (".nan", "-0.01"),
    "optimization.max_iter": ("0", "-3", "2.5"),
    "optimization.tolerance": (".nan", "0", ".inf"),
    "optimization.torque_tolerance": (".nan", "5"),
    "optimization.lazy_rounds": ("-1",),
    "optimization.solver": ("'cplex'",),
    "optimization.interior_contacts": ("'maybe'",),
    "stream.rate": (".nan", "0", ".inf"),
    "stream.drive_rate": (".nan", "-200"),
    "stream.torque_points": ("0", ".nan"),
    "stream.limiter": ("'none'",),
    "hierarchy.levels": ("-1", "100"),
    "hierarchy.coarse_levels": ("-1", "5", "two"),
    "hierarchy.fir_taps": ("8", "0"),
    "hierarchy.fir_cutoff": (".nan", "0"),
    "retarget.margin": (".nan", "-0.01", "5"),
    "retarget.trust_region": (".nan", "0", "100"),
    "retarget.gravity_ratio": (".nan", "0", "1.5"),
    "retarget.iterations": ("0",),
    "retarget.mode": ("'fancy'",),
    "plots": ("'yes'", "1"),
    "animation": ("'no'",),
}


def config_with(key: str, value: str) -> str:
    section, _, field = key.partition(".")
    lines = [line for line in GOOD_CONFIG.splitlines()
             if not line.startswith(f"{section}:")]
    if not field:
        return "\n".join(lines + [f"{section}: {value}", "output: earlier/run"]) + "\n"
    base = {"motion": "bvh: bundled, "}.get(section, "")
    if section == "retarget" and field != "mode":
        base = "mode: raw, "
    extra = {"optimization": "approach: optimization\n", "stream": "approach: stream\n",
             "hierarchy": "approach: optimization\n"}.get(section, "")
    lines = [line for line in lines if not (extra and line.startswith("approach:"))]
    return ("\n".join(lines) + f"\n{extra}{section}: {{{base}{field}: {value}}}\n"
            "output: earlier/run\n")


for key, values in CONFIG_VALUES.items():
    for n, value in enumerate(values):
        case(f"config-{key}-{n}",
             lambda d, k=key, v=value: ["run", write_config(d, config_with(k, v))],
             "run.yaml", key)


def write_config(folder: Path, text: str | bytes, name: str = "run.yaml") -> str:
    path = folder / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return str(path)


CONFIG_FILES = {  # id -> (content, substrings)
    "not-utf8": (GOOD_CONFIG.encode() + b"# caf\xe9\noutput: earlier/run\n", ("not UTF-8",)),
    "utf16": ((GOOD_CONFIG + "output: earlier/run\n").encode("utf-16"), ("not UTF-8",)),
    "nul": (GOOD_CONFIG + "output: earlier/run\x00\n", ("NUL",)),
    "duplicate-top": (GOOD_CONFIG + "robot: g1\noutput: earlier/run\n", ("duplicate key 'robot'",)),
    "duplicate-nested": ("robot: talos\nmotion: {bvh: bundled, bvh: x.bvh}\noutput: o\n",
                         ("duplicate key 'bvh'",)),
    "empty": ("", ("expected a mapping",)),
    "list": ("- robot: talos\n", ("expected a mapping",)),
    "scalar": ("talos\n", ("expected a mapping",)),
    "bad-yaml": ("robot: [talos\n", ("not valid YAML",)),
    "tabs": ("robot: talos\n\tmotion: x\n", ("not valid YAML",)),
    "deep": ("robot: " + "[" * 5000 + "]" * 5000 + "\n", ("run.yaml",)),
    "unknown-top": (GOOD_CONFIG + "outptu: x\noutput: earlier/run\n", ("unknown key 'outptu'",)),
    "unknown-filter": (GOOD_CONFIG + "filter: {rat: 3}\noutput: earlier/run\n",
                       ("unknown key 'rat'",)),
    "missing-output": (GOOD_CONFIG, ("missing key 'output'",)),
    "missing-motion": ("robot: talos\noutput: o\n", ("missing key 'motion'",)),
    "robot-unknown": (GOOD_CONFIG.replace("talos", "atlas") + "output: earlier/run\n",
                      ("unknown robot 'atlas'",)),
    "robot-number": (GOOD_CONFIG.replace("talos", "3") + "output: earlier/run\n", ("robot",)),
    "approach-unknown": (GOOD_CONFIG.replace("approach: filter", "approach: magic")
                         + "output: earlier/run\n", ("approach 'magic' unknown",)),
    "motion-both": (GOOD_CONFIG.replace("{bvh: bundled,", "{bvh: bundled, file: m.npz,")
                    + "output: earlier/run\n", ("exactly one of 'bvh'",)),
    "motion-list": (GOOD_CONFIG.replace("{bvh: bundled, duration: 0.5}", "[1, 2]")
                    + "output: earlier/run\n", ("motion: expected a mapping",)),
    "output-empty": (GOOD_CONFIG + "output: ''\n", ("output must name a folder",)),
    "output-number": (GOOD_CONFIG + "output: 3\n", ("output: expected str",)),
    "joints-unknown": (GOOD_CONFIG + "joints: [elbow]\noutput: earlier/run\n",
                       ("unknown joint 'elbow'",)),
    "joints-not-list": (GOOD_CONFIG + "joints: 3\noutput: earlier/run\n", ("joints",)),
    "override-nan": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: {effort: .nan}}}\n"
                     "output: earlier/run\n", ("limits.overrides.head_1_joint.effort",)),
    "override-inf": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: {velocity: .inf}}}\n"
                     "output: earlier/run\n", ("limits.overrides.head_1_joint.velocity",)),
    "override-text": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: {upper: high}}}\n"
                      "output: earlier/run\n", ("limits.overrides.head_1_joint.upper",)),
    "override-not-mapping": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: 3}}\n"
                             "output: earlier/run\n", ("limits.overrides.head_1_joint",)),
    "override-unknown-joint": (GOOD_CONFIG + "limits: {overrides: {elbow: {upper: 1}}}\n"
                               "output: earlier/run\n", ("limit overrides", "'elbow'")),
    "override-unknown-field": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: {top: 1}}}\n"
                               "output: earlier/run\n", ("limit field", "'top'")),
    "override-looser-effort": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: {effort: "
                               "1000}}}\noutput: earlier/run\n",
                               ("limits", "effort", "looser than the URDF", "allow_looser")),
    "override-looser-range": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: {upper: 3}}}\n"
                              "output: earlier/run\n", ("limits", "upper", "looser")),
    "override-crossed": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: {lower: 0.5, "
                         "upper: 0.1}}}\noutput: earlier/run\n", ("head_1_joint", "above upper")),
    "override-acceleration-zero": (GOOD_CONFIG + "limits: {overrides: {head_1_joint: "
                                   "{acceleration: 0}}}\noutput: earlier/run\n",
                                   ("head_1_joint", "acceleration limit", "> 0")),
    "acceleration-paper-filter": (GOOD_CONFIG.replace("approach: filter", "approach: filter\n"
                                                      "filter: {mode: paper}")
                                  + "limits: {acceleration: 5}\noutput: earlier/run\n",
                                  ("filter.mode paper", "acceleration", "sweep")),
    "allow-looser-text": (GOOD_CONFIG + "limits: {allow_looser: maybe}\noutput: earlier/run\n",
                          ("limits.allow_looser",)),
    "collision-word": (GOOD_CONFIG.replace("collision: none", "collision: some")
                       + "output: earlier/run\n", ("collision must be",)),
    "collision-no-pairs": (GOOD_CONFIG.replace("collision: none", "collision: {points: [], "
                                               "capsules: []}") + "output: earlier/run\n",
                           ("collision", "points, capsules, pairs")),
    "collision-nan-radius": (GOOD_CONFIG.replace("collision: none", "collision: {points: [{name: "
                             "p, frame: arm_left_7_link, radius: .nan}], capsules: [], pairs: []}")
                             + "output: earlier/run\n", ("collision", "radius")),
    "collision-negative-radius": (GOOD_CONFIG.replace("collision: none", "collision: {points: "
                                  "[{name: p, frame: arm_left_7_link, radius: -1}], capsules: [],"
                                  " pairs: []}") + "output: earlier/run\n",
                                  ("collision", "radius")),
    "collision-bad-offset": (GOOD_CONFIG.replace("collision: none", "collision: {points: [{name: "
                             "p, frame: arm_left_7_link, radius: 0.1, offset: [0, .inf, 0]}], "
                             "capsules: [], pairs: []}") + "output: earlier/run\n",
                             ("collision", "offset")),
    "collision-bad-pair": (GOOD_CONFIG.replace("collision: none", "collision: {points: [], "
                           "capsules: [], pairs: [[a, [b]]]}") + "output: earlier/run\n",
                           ("collision.pairs",)),
    "collision-unknown-frame": (GOOD_CONFIG.replace("collision: none", "collision: {points: "
                                "[{name: p, frame: wing, radius: 0.1}], capsules: [], pairs: []}")
                                + "output: earlier/run\n", ("collision model", "'wing'")),
    "bvh-missing": (GOOD_CONFIG.replace("bvh: bundled", "bvh: nowhere.bvh")
                    + "output: earlier/run\n", ("motion.bvh", "nowhere.bvh", "no such file")),
    "file-missing": (GOOD_CONFIG.replace("{bvh: bundled, duration: 0.5}", "{file: none.npz}")
                     .replace("retarget: {mode: raw}\n", "") + "output: earlier/run\n",
                     ("motion.file", "none.npz", "no such file")),
    "file-with-retarget": (GOOD_CONFIG.replace("{bvh: bundled, duration: 0.5}",
                                               "{file: m.npz}") + "output: earlier/run\n",
                           ("retarget applies to a BVH motion",)),
}
for key, (content, expect) in CONFIG_FILES.items():
    case(f"config-file-{key}", lambda d, c=content: ["run", write_config(d, c)], "run.yaml",
         *expect)
case("config-missing", lambda d: ["run", str(d / "nothing.yaml")], "nothing.yaml",
     "cannot read")
case("config-folder", lambda d: ["run", str(d / "earlier")], "earlier", "cannot read")

# --- BVH clips --------------------------------------------------------------------------------


def bvh_edit(edit: Callable[[str], str | bytes]) -> Callable[[Path], list[str]]:
    def argv(d: Path) -> list[str]:
        return ["retarget", write(d, "clip.bvh", edit(clip_text())), "-o",
                str(d / "earlier/motion.npz")]
    return argv


def header_value(text: str, key: str, value: str) -> str:
    lines = text.splitlines()
    n = next(i for i, line in enumerate(lines) if line.strip().lower().startswith(key.lower()))
    lines[n] = f"{key}: {value}"
    return "\n".join(lines) + "\n"


def frame_value(text: str, row: int, column: int, value: str) -> str:
    lines = text.splitlines()
    first = lines.index("MOTION") + 3
    fields = lines[first + row].split()
    fields[column] = value
    lines[first + row] = " ".join(fields)
    return "\n".join(lines) + "\n"


def nested(depth: int) -> str:
    body = "".join(f"JOINT j{k}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n"
                   for k in range(depth))
    return ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n"
            + body + "}\n" * (depth + 1) + "MOTION\nFrames: 2\nFrame Time: 0.01\n"
            + ("0 " * 3 * (depth + 1) + "\n") * 2)


BVH_CASES = {  # id -> (edit of the bundled clip's text, substrings)
    "frame-time-inf": (lambda t: header_value(t, "Frame Time", "inf"), ("Frame Time",)),
    "frame-time-nan": (lambda t: header_value(t, "Frame Time", "nan"), ("Frame Time",)),
    "frame-time-zero": (lambda t: header_value(t, "Frame Time", "0"), ("Frame Time",)),
    "frame-time-negative": (lambda t: header_value(t, "Frame Time", "-0.01"), ("Frame Time",)),
    "frame-time-huge": (lambda t: header_value(t, "Frame Time", "1e300"), ("Frame Time",)),
    "frame-time-word": (lambda t: header_value(t, "Frame Time", "fast"), ("Frame Time",)),
    "frames-more": (lambda t: header_value(t, "Frames", "100000"), ("truncated",)),
    "frames-fewer": (lambda t: header_value(t, "Frames", "10"), ("header says 10 frames",)),
    "frames-one": (lambda t: header_value(t, "Frames", "1"), ("need at least 2",)),
    "frames-word": (lambda t: header_value(t, "Frames", "many"), ("Frames",)),
    "value-nan": (lambda t: frame_value(t, 5, 7, "nan"), ("frame 5 has nan",)),
    "value-inf": (lambda t: frame_value(t, 8, 20, "inf"), ("frame 8 has inf",)),
    "value-word": (lambda t: frame_value(t, 3, 4, "x"), ("frame 3 has a non-number",)),
    "value-missing": (lambda t: frame_value(t, 4, 4, ""), ("frame 4 has 95 values",)),
    "no-motion": (lambda t: t.split("MOTION")[0], ("no MOTION section",)),
    "empty": (lambda t: "", ("no MOTION section",)),
    "binary": (lambda t: bytes(range(256)) * 10, ("clip.bvh",)),
    "nul": (lambda t: t.replace("HIERARCHY", "HIER\x00ARCHY", 1), ("NUL",)),
    "deep": (lambda t: nested(1500), ("deeper than",)),
    "channels-many": (lambda t: t.replace("CHANNELS 6", "CHANNELS 99", 1),
                      ("channel count",)),
    "channel-unknown": (lambda t: t.replace("Xposition", "Wposition", 1), ("unknown channel",)),
    "duplicate-joint": (lambda t: t.replace("JOINT LeftUpLeg", "JOINT Hips", 1),
                        ("appears twice",)),
    "offset-nan": (lambda t: t.replace("OFFSET", "OFFSET nan", 1), ("OFFSET",)),
    "upper-arm-renamed": (lambda t: t.replace("LeftArm", "LeftUpArm"),
                          ("left shoulder", "LeftUpArm")),
    "forearm-missing": (lambda t: t.replace("RightForeArm", "RightLowArm"),
                        ("right elbow (looked for RightForeArm)", "RightLowArm")),
    "hand-missing": (lambda t: t.replace("LeftHand", "LeftPaw"),
                     ("left wrist (looked for LeftHand)", "LeftPaw")),
    "no-root": (lambda t: t.replace("ROOT", "RooT Hips JOINT", 1), ("clip.bvh",)),
    "unclosed": (lambda t: t.replace("}", "", 3), ("clip.bvh",)),
    "utf16": (lambda t: t.encode("utf-16"), ("clip.bvh",)),
}
for key, (edit, expect) in BVH_CASES.items():
    case(f"bvh-{key}", bvh_edit(edit), "clip.bvh", *expect)
case("bvh-missing", lambda d: ["retarget", str(d / "none.bvh")], "none.bvh", "cannot read")
case("bvh-folder", lambda d: ["retarget", str(d / "earlier")], "earlier", "cannot read")
case("stream-bvh-renamed-arm",
     lambda d: ["stream", write(d, "c.bvh", clip_text().replace("LeftArm", "LeftUpArm")),
                "--result", str(d / "earlier/trajectory.npz")], "c.bvh", "LeftUpArm")

# --- result and motion files ------------------------------------------------------------------


def npz_edit(source: str, command: Callable[[str, Path], list[str]],
             edit: Callable[[dict], dict | bytes]) -> Callable[[Path], list[str]]:
    """A copy of the earlier ``source`` (.npz) changed by ``edit``, given to ``command``."""
    def argv(d: Path) -> list[str]:
        with np.load(d / "earlier" / source) as archive:
            arrays = {k: archive[k] for k in archive.files}
        changed = edit(arrays)
        path = d / "inputs" / "bad.npz"
        path.parent.mkdir(exist_ok=True)
        if isinstance(changed, bytes):
            path.write_bytes(changed)
        else:
            np.savez(path, **changed)
        return command(str(path), d)
    return argv


def changed(key: str, value) -> Callable[[dict], dict]:
    return lambda arrays: {**arrays, key: value(arrays[key]) if callable(value) else value}


def dropped(key: str) -> Callable[[dict], dict]:
    return lambda arrays: {k: v for k, v in arrays.items() if k != key}


def with_nan(index=(0, 0), value=np.nan):
    def edit(array):
        out = np.array(array, dtype=float)
        out[index if out.ndim == len(index) else index[:out.ndim]] = value
        return out
    return edit


def verify_command(path: str, d: Path) -> list[str]:
    return ["verify", path]


def decompose_command(path: str, d: Path) -> list[str]:
    return ["decompose", path, "-o", str(d / "earlier/trajectory.npz")]


RESULT_CASES = {  # id -> (edit, substrings)
    "control-points-nan": (changed("control_points", with_nan()), ("control_points",
                                                                   "non-finite")),
    "control-points-inf": (changed("control_points", with_nan((3, 2), np.inf)),
                           ("control_points",)),
    "control-points-1d": (changed("control_points", lambda a: a[:, 0]), ("control_points",)),
    "control-points-3": (changed("control_points", lambda a: a[:3]), ("control_points",)),
    "control-points-columns": (changed("control_points", lambda a: a[:, :-1]),
                               ("control_points",)),
    "control-points-text": (changed("control_points", lambda a: a.astype(str)),
                            ("control_points",)),
    "control-points-object": (lambda a: {**a, "control_points": np.array([None, 1], object)},
                              ("bad.npz",)),
    "knot-period-nan": (changed("knot_period", np.nan), ("knot_period",)),
    "knot-period-zero": (changed("knot_period", 0.0), ("knot_period",)),
    "knot-period-negative": (changed("knot_period", -0.05), ("knot_period",)),
    "knot-period-huge": (changed("knot_period", 1e6), ("samples", "lower the rate")),
    "knot-period-vector": (changed("knot_period", np.ones(3)), ("knot_period",)),
    "start-time-inf": (changed("start_time", np.inf), ("start_time",)),
    "velocity-limit-nan": (changed("velocity_limit", with_nan((2,))), ("velocity_limit",)),
    "velocity-limit-zero": (changed("velocity_limit", lambda a: a * 0), ("velocity_limit",)),
    "velocity-limit-short": (changed("velocity_limit", lambda a: a[:-1]), ("velocity_limit",)),
    "torque-limit-nan": (changed("torque_limit", with_nan((0,))), ("torque_limit",)),
    "torque-limit-inf": (changed("torque_limit", with_nan((1,), np.inf)), ("torque_limit",)),
    "position-lower-nan": (changed("position_lower", with_nan((4,))), ("position_lower",)),
    "position-crossed": (lambda a: {**a, "position_lower": a["position_upper"] + 1},
                         ("position_lower is above",)),
    "armature-nan": (changed("armature", with_nan((5,))), ("armature",)),
    "armature-2d": (changed("armature", lambda a: a[None]), ("armature",)),
    "locked-values-nan": (changed("locked_joint_values", with_nan((0,))),
                          ("locked_joint_values",)),
    "locked-values-short": (changed("locked_joint_values", lambda a: a[:-1]),
                            ("locked_joint_values",)),
    "reference-time-nan": (changed("reference_time", with_nan((3,))), ("reference_time",)),
    "reference-time-backwards": (changed("reference_time", lambda a: a[::-1]),
                                 ("reference_time",)),
    "reference-angles-short": (changed("reference_angles", lambda a: a[:-2]),
                               ("reference_angles",)),
    "reference-angles-inf": (changed("reference_angles", with_nan((1, 1), -np.inf)),
                             ("reference_angles",)),
    "robot-unknown": (changed("robot", np.array("atlas")), ("unknown robot 'atlas'",)),
    "robot-list": (changed("robot", np.array(["talos", "g1"])), ("robot",)),
    "joint-unknown": (changed("joint_names", lambda a: np.array(["elbow", *a[1:]])),
                      ("unknown joint 'elbow'",)),
    "joint-names-numbers": (changed("joint_names", lambda a: np.arange(len(a))),
                            ("joint_names",)),
    "mode-unknown": (changed("reference_mode", np.array("cooked")), ("reference_mode",)),
    "allow-looser-text": (changed("limits_allow_looser", np.array("yes")),
                          ("limits_allow_looser",)),
    "collision-json": (changed("collision_model", np.array("{not json")), ("collision_model",)),
    "collision-model-bad": (changed("collision_model", np.array('{"points": 3}')),
                            ("collision_model",)),
    "hands-without-frames": (dropped("hand_frames"), ("hand_frames",)),
    "hands-shape": (changed("reference_hand_positions", lambda a: a[:, :, :2]),
                    ("reference_hand_positions",)),
    "missing-control-points": (dropped("control_points"), ("missing field 'control_points'",)),
    "missing-armature": (dropped("armature"), ("missing field 'armature'",)),
    "empty-file": (lambda a: b"", ("bad.npz", "not a NumPy .npz")),
    "text-file": (lambda a: b"robot: talos\n", ("bad.npz", "not a NumPy .npz")),
    "truncated-zip": (lambda a: zipped(a)[:300], ("bad.npz", "not a NumPy .npz")),
    "zip-without-arrays": (lambda a: zipped({"note.txt": "hello"}, raw=True), ("bad.npz",)),
    "array-header-huge": (lambda a: zipped({"control_points.npy": huge_header()}, raw=True),
                          ("bad.npz", "GiB")),
}


def huge_header() -> bytes:
    """An .npy member whose header claims a 80 GB array (a zip bomb's effect, in 128 bytes)."""
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (100_000, 100_000)})
    return buffer.getvalue()


def zipped(arrays: dict, raw: bool = False) -> bytes:
    import io

    buffer = io.BytesIO()
    if raw:
        with zipfile.ZipFile(buffer, "w") as archive:
            for name, content in arrays.items():
                archive.writestr(name, content)
    else:
        np.savez(buffer, **arrays)
    return buffer.getvalue()


for key, (edit, expect) in RESULT_CASES.items():
    case(f"result-{key}", npz_edit("trajectory.npz", verify_command, edit), *expect)
for key in ("control-points-nan", "knot-period-nan", "torque-limit-nan", "empty-file",
            "truncated-zip", "robot-unknown"):
    edit, expect = RESULT_CASES[key]
    case(f"plot-{key}", npz_edit("trajectory.npz", lambda p, d: ["plot", p, "-o",
                                                                str(d / "earlier/figs")], edit),
         *expect)
    case(f"animate-{key}", npz_edit("trajectory.npz", lambda p, d: [
        "animate", p, "-o", str(d / "earlier/a.gif")], edit), *expect)

MOTION_CASES = {
    "angles-nan": (changed("angles", with_nan()), ("angles",)),
    "angles-inf": (changed("angles", with_nan((2, 3), np.inf)), ("angles",)),
    "angles-shape": (changed("angles", lambda a: a[:, :-1]), ("angles",)),
    "angles-1d": (changed("angles", lambda a: a[:, 0]), ("angles",)),
    "time-nan": (changed("time", with_nan((1,))), ("time",)),
    "time-backwards": (changed("time", lambda a: a[::-1]), ("time",)),
    "time-one": (lambda a: {**a, **{k: a[k][:1] for k in ("time", "angles", "hand_positions",
                                                          "arm_directions")}}, ("time",)),
    "hands-nan": (changed("hand_positions", with_nan((0, 0, 0))), ("hand_positions",)),
    "hands-shape": (changed("hand_positions", lambda a: a[1:]), ("hand_positions",)),
    "robot-unknown": (changed("robot", np.array("atlas")), ("atlas",)),
    "mode-unknown": (changed("mode", np.array("cooked")), ("mode",)),
    "missing-angles": (dropped("angles"), ("missing field 'angles'",)),
    "empty-file": (lambda a: b"", ("not a NumPy .npz",)),
}
for key, (edit, expect) in MOTION_CASES.items():
    case(f"motion-{key}", npz_edit("motion.npz", decompose_command, edit), "bad.npz", *expect)
for key in ("angles-nan", "time-backwards", "hands-shape"):
    edit, expect = MOTION_CASES[key]
    case(f"stream-motion-{key}", npz_edit("motion.npz", lambda p, d: [
        "stream", p, "--result", str(d / "earlier/trajectory.npz")], edit), "bad.npz", *expect)

# --- output paths ------------------------------------------------------------------------------

OUTPUTS = {  # id -> (argv given the folder, substrings)
    "retarget-to-folder": (lambda d: ["retarget", "-o", str(d / "earlier")],
                           ("earlier", "folder")),
    "retarget-to-device": (lambda d: ["retarget", "-o", "/dev/null"], ("/dev/null", "device")),
    "retarget-under-a-file": (lambda d: ["retarget", "-o", str(d / "earlier/motion.npz/x.npz")],
                              ("motion.npz", "is a file")),
    "retarget-long-name": (lambda d: ["retarget", "-o", str(d / ("m" * 250 + ".npz"))],
                           ("too long",)),
    "retarget-to-fifo": (lambda d: ["retarget", "-o", fifo(d)], ("pipe", "FIFO")),
    "retarget-to-symlink": (lambda d: ["retarget", "-o", symlink(d)], ("link.npz",
                                                                       "symbolic link")),
    "retarget-to-proc": (lambda d: ["retarget", "--duration", "0.1", "-o", "/proc/m.npz"],
                         ("/proc",)),
    "decompose-report-to-folder": (lambda d: [
        "decompose", str(d / "earlier/motion.npz"), "-o", str(folder_named(d, "report.json")
                                                              .with_name("t.npz"))],
        ("report.json", "folder")),
    "stream-commands-to-folder": (lambda d: [
        "stream", "--commands", str(d / "earlier"), "--result", str(d / "earlier/t.npz")],
        ("earlier", "folder")),
    "stream-result-to-device": (lambda d: ["stream", "--result", "/dev/zero"], ("/dev/zero",)),
    "animate-to-folder": (lambda d: ["animate", str(d / "earlier/trajectory.npz"), "-o",
                                     str(d / "earlier/run")], ("run", "folder")),
    "plot-to-a-file": (lambda d: ["plot", str(d / "earlier/trajectory.npz"), "-o",
                                  str(d / "earlier/report.json")], ("report.json",
                                                                    "not a folder")),
    "run-into-a-file": (lambda d: ["run", write_config(d, GOOD_CONFIG
                                                       + "output: earlier/report.json\n")],
                        ("report.json", "not a folder")),
    "run-into-foreign-folder": (lambda d: ["run", write_config(d, GOOD_CONFIG
                                                               + "output: earlier\n")],
                                ("earlier", "which a run does not write")),
    "run-into-device": (lambda d: ["run", write_config(d, GOOD_CONFIG + "output: /dev/null\n")],
                        ("/dev/null",)),
    "run-into-locked": (lambda d: ["run", locked(d, write_config(
        d, GOOD_CONFIG + "output: earlier/run\n"))], ("in use by another splinemotion run",)),
    "run-same-output-twice": (lambda d: ["decompose", str(d / "earlier/motion.npz"), "-o",
                                         str(d / "earlier/report.json")],
                              ("named twice",)),
}


def fifo(d: Path) -> str:
    path = d / "inputs" / "pipe"
    path.parent.mkdir(exist_ok=True)
    os.mkfifo(path)
    return str(path)


def symlink(d: Path) -> str:
    path = d / "inputs" / "link.npz"
    path.parent.mkdir(exist_ok=True)
    path.symlink_to(d / "earlier" / "motion.npz")
    return str(path)


def folder_named(d: Path, name: str) -> Path:
    path = d / "inputs" / name
    path.mkdir(parents=True)
    return path


HELD: list = []


def locked(d: Path, config: str) -> str:
    """Another run holding ``earlier/run`` (a real transaction in this process)."""
    from splinemotion.output import Transaction

    transaction = Transaction().__enter__()
    transaction.folder(d / "earlier" / "run")
    HELD.append(transaction)
    return config


for key, (argv, expect) in OUTPUTS.items():
    case(f"output-{key}", argv, *expect)

# --- verifier verdicts on files that are well formed but must not pass -----------------------


def looser(arrays: dict) -> dict:
    return {**arrays, "velocity_limit": arrays["velocity_limit"] * 10,
            "torque_limit": arrays["torque_limit"] * 10,
            "position_lower": arrays["position_lower"] - 1,
            "position_upper": arrays["position_upper"] + 1}


case("verify-looser-limits", npz_edit("trajectory.npz", verify_command, looser),
     "looser than the URDF", code=1)
case("verify-looser-armature", npz_edit("trajectory.npz", verify_command,
                                        changed("armature", lambda a: a * 0)),
     "armature", "looser than the URDF", code=1)


@pytest.mark.parametrize("hostile", CASES, ids=[c.id for c in CASES])
def test_hostile_input_is_refused_cleanly(hostile, earlier, tmp_path, capsys, monkeypatch):
    shutil.copytree(earlier, tmp_path / "earlier", symlinks=True)
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path / "earlier")
    try:
        argv = hostile.argv(tmp_path)
        made = snapshot(tmp_path)  # what the case itself put there (its bad inputs)
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # argparse's own exit
            code = int(exc.code or 0)
        written = snapshot(tmp_path)
    finally:
        for transaction in HELD:  # (the other run of "run-into-locked" ends)
            transaction.__exit__(RuntimeError, None, None)
        HELD.clear()
    out, err = capsys.readouterr()
    assert code == hostile.code, (out, err)
    assert "Traceback" not in err and "Traceback" not in out
    if hostile.code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("splinemotion: error: "), err
        text = lines[0]
    else:
        text = out + err
    for part in hostile.expect:
        assert part in text, text
    assert written == made, "files written, changed or left behind"
    assert snapshot(tmp_path / "earlier") == before


def test_the_corpus_is_large_and_every_class_is_in_it():
    prefixes = {c.id.split("-")[0] for c in CASES}
    assert len(CASES) >= 200
    assert prefixes >= {"option", "config", "bvh", "result", "motion", "output", "verify"}


def test_a_clip_the_corpus_is_made_from_is_there():
    assert clip_path("cmu_05_01").read_bytes() == bundled_clip().read_bytes()


def test_a_report_holds_strict_json(earlier):
    def refuse(constant):
        raise AssertionError(f"a report holds {constant}")

    for name in ("report.json", "run/report.json"):
        json.loads((earlier / name).read_text(), parse_constant=refuse)
