"""Skeleton maps: the bundled CMU clip renamed (and rescaled) into each convention reads back
as the same performer, and a skeleton lacking a body point is refused, naming it."""

from pathlib import Path

import numpy as np
import pytest

from conftest import robot
from splinemotion import bvh, cli
from splinemotion.errors import UserError
from splinemotion.retarget import retarget
from splinemotion.skeleton import BUILT_IN, POINTS, SkeletonMap, built_in, pick

#: CMU names -> each convention's (the bones the maps use, and the others so nothing of
#: CMU's naming is left to match).
CMU = {"Hips": "Hips", "LHipJoint": "LHipJoint", "LeftUpLeg": "LeftUpLeg",
       "LeftLeg": "LeftLeg", "LeftFoot": "LeftFoot", "LeftToeBase": "LeftToeBase",
       "RHipJoint": "RHipJoint", "RightUpLeg": "RightUpLeg", "RightLeg": "RightLeg",
       "RightFoot": "RightFoot", "RightToeBase": "RightToeBase", "LowerBack": "LowerBack",
       "Spine": "Spine", "Spine1": "Spine1", "Neck": "Neck", "Neck1": "Neck1", "Head": "Head",
       "LeftShoulder": "LeftShoulder", "LeftArm": "LeftArm", "LeftForeArm": "LeftForeArm",
       "LeftHand": "LeftHand", "LeftFingerBase": "LeftFingerBase",
       "LeftHandIndex1": "LeftHandIndex1", "LThumb": "LThumb"}
for left, right in (("Left", "Right"), ("LHip", "RHip"), ("LThumb", "RThumb")):
    CMU.update({k.replace(left, right, 1): v.replace(left, right, 1) for k, v in list(CMU.items())
                if k.startswith(left)})
MIXAMO = {**CMU, "LowerBack": "Spine", "Spine": "Spine1", "Spine1": "Spine2",
          "Neck1": "Neck2", "LHipJoint": "LeftHipJoint", "RHipJoint": "RightHipJoint",
          "LeftFingerBase": "LeftHandPalm", "RightFingerBase": "RightHandPalm",
          "LeftHandIndex1": "LeftHandMiddle1", "RightHandIndex1": "RightHandMiddle1",
          "LThumb": "LeftHandThumb1", "RThumb": "RightHandThumb1"}


def sided(template: dict[str, str], letters: tuple[str, str]) -> dict[str, str]:
    """CMU's bones of both sides -> a convention's, from one ``template`` per bone (CMU's
    name without its side -> the convention's with ``{s}`` for the side's ``letters``)."""
    out = {}
    for side, letter in zip(("Left", "Right"), letters):
        for bone, name in template.items():
            cmu = f"{side[0]}{bone}" if bone in ("HipJoint", "Thumb") else f"{side}{bone}"
            out[cmu] = name.format(s=letter)
    return out


BIPED_PARTS = {"Hips": "Pelvis", "LowerBack": "Spine", "Spine": "Spine1", "Spine1": "Spine2",
               "Neck": "Neck", "Neck1": "Neck1", "Head": "Head",
               **sided({"HipJoint": "{s} HipJoint", "UpLeg": "{s} Thigh", "Leg": "{s} Calf",
                        "Foot": "{s} Foot", "ToeBase": "{s} Toe0", "Shoulder": "{s} Clavicle",
                        "Arm": "{s} UpperArm", "ForeArm": "{s} Forearm", "Hand": "{s} Hand",
                        "FingerBase": "{s} Palm", "HandIndex1": "{s} Finger2",
                        "Thumb": "{s} Finger0"}, ("L", "R"))}
POSER = {"Hips": "hip", "LowerBack": "abdomen", "Spine": "abdomen2", "Spine1": "chest",
         "Neck": "neck", "Neck1": "neck2", "Head": "head",
         **sided({"HipJoint": "{s}Buttock", "UpLeg": "{s}Thigh", "Leg": "{s}Shin",
                  "Foot": "{s}Foot", "ToeBase": "{s}Toe", "Shoulder": "{s}Collar",
                  "Arm": "{s}Shldr", "ForeArm": "{s}ForeArm", "Hand": "{s}Hand",
                  "FingerBase": "{s}Carpal1", "HandIndex1": "{s}Mid1", "Thumb": "{s}Thumb1"},
                 ("l", "r"))}
#: convention -> (map that must be picked, names, metres per unit of the written file)
CONVENTIONS = {
    "cmu": ("cmu", CMU, 0.056444),
    "mixamo": ("mixamo", MIXAMO, 0.01),
    "mixamo-namespaced": ("mixamo", {k: f"mixamorig:{v}" for k, v in MIXAMO.items()}, 0.01),
    "biped": ("biped", {k: f"Bip01 {v}" for k, v in BIPED_PARTS.items()}, 0.01),
    "biped-underscores": ("biped", {k: f"Bip001_{v.replace(' ', '_')}"
                                    for k, v in BIPED_PARTS.items()}, 0.01),
    "poser": ("poser", POSER, 0.0254),
}
CMU_METRES = 0.056444  # the CMU clip's unit


def write_bvh(motion: bvh.Motion, path: Path) -> Path:
    """``motion`` as a BVH file (end sites are the joints named ``<parent>_end``)."""
    lines, children = ["HIERARCHY"], {i: [] for i in range(len(motion.joint_names))}
    for i, parent in enumerate(motion.parents):
        if parent >= 0:
            children[int(parent)].append(i)

    def emit(i: int, depth: int) -> None:
        pad, name = "\t" * depth, motion.joint_names[i]
        end = not motion.channels[i] and not children[i] and name.endswith("_end")
        lines.append(pad + ("End Site" if end else ("ROOT " if depth == 0 else "JOINT ") + name))
        lines.append(pad + "{")
        lines.append(pad + "\tOFFSET " + " ".join(f"{v:.17g}" for v in motion.offsets[i]))
        if not end:
            lines.append(pad + f"\tCHANNELS {len(motion.channels[i])} " + " ".join(
                c[0].upper() + c[1:] for c in motion.channels[i]))
        for child in children[i]:
            emit(child, depth + 1)
        lines.append(pad + "}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {motion.frame_time:.10g}"]
    lines += [" ".join(f"{v:.17g}" for v in row) for row in motion.values]
    path.write_text("\n".join(lines) + "\n")
    return path


def converted(motion: bvh.Motion, names: dict[str, str], scale: float) -> bvh.Motion:
    """``motion`` with its joints renamed and its lengths (offsets, position channels)
    multiplied by ``scale``."""
    rename = [names.get(n, names[n[:-4]] + "_end" if n.endswith("_end") else n)
              for n in motion.joint_names]
    values = motion.values.copy()
    column = 0
    for channels in motion.channels:
        for channel in channels:
            if channel.endswith("position"):
                values[:, column] *= scale
            column += 1
    return bvh.Motion(motion.path, rename, motion.parents, motion.offsets * scale,
                      motion.channels, motion.frame_time, values)


def without_fingers(motion: bvh.Motion) -> bvh.Motion:
    """The clip as LAFAN1 has it: no finger joints, the hand an end site of the wrist at
    the index finger's rest position (the CMU finger channels are zeroed first, so the two
    hands coincide in every frame)."""
    drop = {n for n in motion.joint_names
            if any(n.startswith(f) for f in ("LeftFingerBase", "LeftHandIndex1", "LThumb",
                                             "RightFingerBase", "RightHandIndex1", "RThumb"))}
    keep = [i for i, n in enumerate(motion.joint_names) if n not in drop]
    columns = np.cumsum([0] + [len(c) for c in motion.channels])
    values = np.hstack([motion.values[:, columns[i]:columns[i + 1]] for i in keep])
    index = {old: new for new, old in enumerate(keep)}
    names = [motion.joint_names[i] for i in keep]
    parents = [index.get(int(motion.parents[i]), -1) for i in keep]
    offsets = [motion.offsets[i] for i in keep]
    channels = [motion.channels[i] for i in keep]
    for side in ("Left", "Right"):
        hand = names.index(f"{side}Hand")
        names.append(f"{side}Hand_end")
        parents.append(hand)
        offsets.append(motion.offsets[motion.joint_names.index(f"{side}HandIndex1")])
        channels.append([])
    return bvh.Motion(motion.path, names, np.array(parents), np.array(offsets), channels,
                      motion.frame_time, values)


def zero_fingers(motion: bvh.Motion) -> bvh.Motion:
    values = motion.values.copy()
    columns = np.cumsum([0] + [len(c) for c in motion.channels])
    for i, name in enumerate(motion.joint_names):
        if any(name.startswith(f) for f in ("LeftFingerBase", "LeftHandIndex1",
                                            "RightFingerBase", "RightHandIndex1")):
            values[:, columns[i]:columns[i + 1]] = 0.0
    return bvh.Motion(motion.path, motion.joint_names, motion.parents, motion.offsets,
                      motion.channels, motion.frame_time, values)


@pytest.fixture(scope="module")
def clip():
    return bvh.load_clip(None, 0.0, 1.0)


@pytest.fixture(scope="module")
def original(clip):
    return retarget(clip, robot("talos"), mode="raw")


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_renamed_skeleton_retargets_like_the_cmu_original(convention, clip, original,
                                                          tmp_path):
    name, names, metres = CONVENTIONS[convention]
    path = write_bvh(converted(clip, names, CMU_METRES / metres), tmp_path / "clip.bvh")
    motion = bvh.parse(path)
    assert pick(motion).name == name
    result = retarget(motion, robot("talos"), mode="raw")
    assert result.stats["skeleton_map"] == name
    np.testing.assert_allclose(result.angles, original.angles, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.hand_positions, original.hand_positions, atol=1e-9)
    for side, length in result.stats["performer_arm_length_m"].items():
        assert length == pytest.approx(original.stats["performer_arm_length_m"][side],
                                       rel=1e-12)


def test_lafan1_skeleton_without_fingers(clip, tmp_path):
    """LAFAN1's hands are end sites of the wrists: against the CMU clip whose finger joints
    are held at rest, the same angles."""
    reference = retarget(zero_fingers(clip), robot("talos"), mode="raw")
    lafan = converted(without_fingers(zero_fingers(clip)), {**MIXAMO, "LeftHandIndex1":
                                                            "LeftHandIndex1",
                                                            "RightHandIndex1":
                                                            "RightHandIndex1"}, 5.6444)
    motion = bvh.parse(write_bvh(lafan, tmp_path / "lafan.bvh"))
    assert "LeftHand_end" in motion.joint_names and pick(motion).name == "lafan1"
    result = retarget(motion, robot("talos"), mode="raw")
    np.testing.assert_allclose(result.angles, reference.angles, rtol=0, atol=1e-9)


def test_feasible_reference_reads_a_renamed_skeleton(tmp_path):
    """The default (feasible) reference through a namespaced Mixamo file: the same as the
    CMU original's. Its features agree to rounding (the raw angles above: 1e-9 rad); each
    frame's QP lands within DAQP's tolerance (1e-6 on its rows) of the other file's, and one
    QP per frame carries that on (measured: 1.2e-5 rad at most over the 0.3 s)."""
    clip = bvh.load_clip(None, 0.0, 0.3)
    names = CONVENTIONS["mixamo-namespaced"][1]
    motion = bvh.parse(write_bvh(converted(clip, names, 5.6444), tmp_path / "m.bvh"))
    a, b = (retarget(m, robot("g1")) for m in (clip, motion))
    np.testing.assert_allclose(b.angles, a.angles, rtol=0, atol=1e-4)


def test_explicit_map_and_file(clip, tmp_path):
    """``skeleton=`` overrides the pick; a map file of the documented layout works and its
    errors name the file and key."""
    names = {**CMU, "LeftArm": "L_upper", "LeftForeArm": "L_lower", "LeftHand": "L_wrist"}
    motion = bvh.parse(write_bvh(converted(clip, names, 1.0), tmp_path / "c.bvh"))
    with pytest.raises(UserError, match=r"left shoulder \(looked for LeftArm\).*above the "
                                        r"left hand 'LeftHandIndex1' come 'LeftFingerBase', "
                                        r"'L_wrist', 'L_lower', 'L_upper'"):
        pick(motion)
    joints = {p: list(built_in("cmu").joints[p]) for p in POINTS}
    joints.update(left_shoulder="L_upper", left_elbow="L_lower", left_wrist="L_wrist")
    import yaml

    path = tmp_path / "studio.yaml"
    path.write_text(yaml.safe_dump({"name": "studio", "units": 0.056444, "up": "y",
                                    "joints": joints}))
    studio = SkeletonMap.load(path)
    result = retarget(motion, robot("talos"), mode="raw", skeleton=studio)
    reference = retarget(clip, robot("talos"), mode="raw")
    np.testing.assert_allclose(result.angles, reference.angles, rtol=0, atol=1e-9)
    assert result.stats["skeleton_map"] == "studio"
    del joints["head"]
    path.write_text(yaml.safe_dump({"joints": joints}))
    with pytest.raises(UserError, match=r"studio.yaml: joints.head is missing"):
        SkeletonMap.load(path)
    path.write_text(yaml.safe_dump({"joints": {**joints, "head": "Head"}, "units": "furlong"}))
    with pytest.raises(UserError, match=r"studio.yaml: units must be one of m, cm"):
        SkeletonMap.load(path)
    with pytest.raises(UserError, match="skeleton map 'nope' unknown; built in: "
                                        + ", ".join(BUILT_IN)):
        built_in("nope")


def test_ambiguous_pattern_is_an_error(clip, tmp_path):
    names = {k: f"mixamorig:{v}" for k, v in MIXAMO.items()}
    names["LowerBack"] = "mixamorig2:Spine2"  # two namespaced Spine2 joints
    motion = bvh.parse(write_bvh(converted(clip, names, 1.0), tmp_path / "a.bvh"))
    with pytest.raises(UserError, match="chest pattern 'Spine2' matches several joints"):
        built_in("mixamo").find(motion)


def test_cli_refuses_a_skeleton_lacking_a_segment(clip, tmp_path, capsys):
    """No forearm: exit 2, one line naming the missing segment, nothing written."""
    names = {**MIXAMO, "LeftForeArm": "LeftMiddleArm"}
    path = write_bvh(converted(clip, names, 1.0), tmp_path / "noelbow.bvh")
    out = tmp_path / "motion.npz"
    assert cli.main(["retarget", str(path), "--mode", "raw", "-o", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1
    assert "left elbow (looked for LeftForeArm)" in error and "no built-in skeleton map" in error
    assert not out.exists()
    assert cli.main(["retarget", str(path), "--skeleton-map", "nope.yaml", "-o", str(out)]) == 2
    assert "nope.yaml: cannot read skeleton map" in capsys.readouterr().err
