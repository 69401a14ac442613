"""BVH parsing and forward kinematics, against scipy's rotations."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from splinemotion import bvh
from splinemotion.bvh import bundled_clip
from splinemotion.errors import UserError
from splinemotion.retarget import human_features

CHAIN = """HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {root}
  JOINT Spine
  {{
    OFFSET 0.1 2.0 -0.1
    CHANNELS 3 {spine}
    JOINT Arm
    {{
      OFFSET 3.0 0.5 0.2
      CHANNELS 3 {arm}
      End Site
      {{
        OFFSET 5.0 0 0
      }}
    }}
  }}
}}
MOTION
Frames: {n}
Frame Time: 0.01
{frames}
"""

ORDERS = {"root": "Zrotation Yrotation Xrotation", "spine": "Xrotation Yrotation Zrotation",
          "arm": "Yrotation Zrotation Xrotation"}


def chain_text(values, newline="\n"):
    frames = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in values)
    return CHAIN.format(n=len(values), frames=frames, **ORDERS).replace("\n", newline)


@pytest.fixture
def values():
    rng = np.random.default_rng(4)
    out = rng.uniform(-170, 170, size=(6, 12))
    out[:, :3] = rng.normal(size=(6, 3))
    return out


def test_forward_kinematics_matches_scipy(values):
    motion = bvh.parse("chain.bvh", chain_text(values))
    assert motion.joint_names == ["Hips", "Spine", "Arm", "Arm_end"]
    positions, rotations = bvh.forward_kinematics(motion)
    for n, row in enumerate(values):
        def rot(order, angles):  # intrinsic rotations in channel order (upper-case = intrinsic)
            return Rotation.from_euler(order.upper(), angles, degrees=True).as_matrix()
        r_root = rot("zyx", row[3:6])
        r_spine = r_root @ rot("xyz", row[6:9])
        r_arm = r_spine @ rot("yzx", row[9:12])
        p_spine = row[:3] + r_root @ [0.1, 2.0, -0.1]
        p_arm = p_spine + r_spine @ [3.0, 0.5, 0.2]
        p_end = p_arm + r_arm @ [5.0, 0, 0]
        assert np.allclose(rotations[n, 2], r_arm, atol=1e-12)
        assert np.allclose(positions[n, :], [row[:3], p_spine, p_arm, p_end], atol=1e-12)


@pytest.mark.parametrize("newline", ["\r\n", "\r"])
def test_line_endings_do_not_matter(values, newline):
    lf = bvh.parse("a.bvh", chain_text(values))
    other = bvh.parse("b.bvh", chain_text(values, newline))
    assert np.array_equal(lf.values, other.values)
    assert np.array_equal(lf.offsets, other.offsets)


def test_bundled_cmu_clip_mixed_line_endings():
    motion = bvh.parse(bundled_clip())
    assert b"\r\n" in bundled_clip().read_bytes()
    assert motion.n_frames == 599 and motion.values.shape == (599, 96)
    assert motion.frame_time == pytest.approx(1 / 120, rel=1e-3)
    trimmed = bvh.drop_reference_pose(motion)
    assert trimmed.n_frames == 598  # CMU's leading T-pose line is dropped
    assert np.array_equal(trimmed.values, motion.values[1:])
    assert bvh.drop_reference_pose(trimmed).n_frames == 598  # and only that one


def test_length_unit_does_not_change_the_retargeting_features():
    motion = bvh.drop_reference_pose(bvh.parse(bundled_clip()))
    scaled = bvh.Motion(motion.path, motion.joint_names, motion.parents, 2.54 * motion.offsets,
                        motion.channels, motion.frame_time, motion.values.copy())
    position = np.array([c.endswith("position") for ch in motion.channels for c in ch])
    scaled.values[:, position] *= 2.54
    a, b = human_features(motion), human_features(scaled)
    for key in a.directions:
        assert np.allclose(a.directions[key], b.directions[key], atol=1e-12)
    assert np.allclose(a.torso, b.torso, atol=1e-12)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("Yrotation Zrotation Xrotation", "Yrotation Zrotation Wrotation"),
     r"chain.bvh:13: unknown channel 'Wrotation'"),
    (lambda t: t.replace("OFFSET 3.0 0.5 0.2", "OFFSET 3.0 abc 0.2"),
     r"chain.bvh:12: expected a number for OFFSET y, found 'abc'"),
    (lambda t: t.rsplit("\n", 3)[0] + "\n", r"truncated: header says 6 frames, file has 4"),
    (lambda t: t.replace("MOTION", "MOTON"), r"not a BVH file \(no MOTION section\)"),
    (lambda t: t.replace("Frames: 6", "Frames: six"), r"chain.bvh:22: bad 'Frames' value"),
])
def test_malformed_files_name_file_and_line(values, edit, message):
    with pytest.raises(UserError, match=message):
        bvh.parse("chain.bvh", edit(chain_text(values)))


def test_nan_and_short_frames_are_reported(values):
    text = chain_text(values).splitlines()
    bad = text[:23] + ["nan " + text[23].split(" ", 1)[1]] + text[24:]
    with pytest.raises(UserError, match=r"chain.bvh:24: frame 0 has nan in channel 0 \(Hips\)"):
        bvh.parse("chain.bvh", "\n".join(bad))
    short = text[:24] + [" ".join(text[24].split()[:-1])] + text[25:]
    with pytest.raises(UserError, match=r"chain.bvh:25: frame 1 has 11 values, the skeleton "
                                        r"has 12 channels"):
        bvh.parse("chain.bvh", "\n".join(short))


def test_missing_file():
    with pytest.raises(UserError, match="nope.bvh: cannot read BVH file"):
        bvh.parse("nope.bvh")


SMALL_CLIP = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition "
              "Zposition Zrotation Yrotation Xrotation\n  JOINT Spine\n  {\n    OFFSET 0 1 0\n"
              "    CHANNELS 3 Zrotation Yrotation Xrotation\n    End Site\n    {\n      OFFSET 0 "
              "1 0\n    }\n  }\n}\nMOTION\nFrames: 3\nFrame Time: 0.0083333\n"
              "0 1 0 0 0 0 10 20 30\n0 1 0 1 2 3 11 21 31\n0 1 0 2 4 6 12 22 32\n")
HOSTILE_TOKENS = ["nan", "inf", "-inf", "1e400", "-0", "", "{", "}", "JOINT", "End", "Site",
                  "CHANNELS", "OFFSET", "MOTION", "Frames:", "Frame", "Time:", "99", "-1",
                  "0.0", "\x00", "\ufeff", "é", "\r", "\n"]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 8),
                          st.sampled_from(HOSTILE_TOKENS) | st.text(max_size=6)),
                max_size=4))
def test_the_parser_returns_a_finite_clip_or_a_user_error(edits):
    """Property: any edit of a valid clip (tokens replaced, cut, NaN, inf, braces, NUL...)
    parses to a clip whose numbers are finite and whose shapes agree, or raises UserError;
    never another exception."""
    text = SMALL_CLIP
    for position, removed, token in edits:
        position %= len(text) + 1
        text = text[:position] + token + text[position + removed:]
    try:
        clip = bvh.parse("edited.bvh", text)
    except UserError as exc:
        assert str(exc).startswith("edited.bvh")
        return
    assert clip.n_frames >= 2 and np.isfinite(clip.frame_time) and clip.frame_time > 0
    assert np.all(np.isfinite(clip.values)) and np.all(np.isfinite(clip.offsets))
    assert clip.values.shape[1] == sum(len(c) for c in clip.channels)
    assert len(clip.parents) == len(clip.joint_names) == len(clip.offsets)
