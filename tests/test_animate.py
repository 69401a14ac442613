"""The headless 3D view: the performer's skeleton beside the robot's shaded meshes, joints at a
limit in orange, as GIF and MP4 frames read back."""

import subprocess
import sys

import imageio_ffmpeg
import numpy as np
import pinocchio as pin
import pytest
from PIL import Image

from conftest import excerpt_motion, robot
from splinemotion.animate import HEIGHT, WIDTH, LimitRatios, animate
from splinemotion.bspline import Spline
from splinemotion.errors import UserError
from splinemotion.realtime import StreamSettings, stream_motion
from splinemotion.result import Result


def streamed(name="talos"):
    motion = excerpt_motion(name)
    rob = robot(name)
    stream, _ = stream_motion(rob, motion.times, motion.angles, StreamSettings(limiter="paper"))
    return Result.of_motion(rob, stream.spline, motion)


def frames_of(path):
    image = Image.open(path)
    out = []
    for k in range(image.n_frames):
        image.seek(k)
        out.append(np.asarray(image.convert("RGB")).astype(int))
    return out


def performer_pixels(rgb):  # #b03a2e; not the orange (0.95, 0.45, 0.1) x shade
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (r > 140) & (g < 100) & (b < 100) & (b > 0.55 * g)


def orange_pixels(rgb):
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (r > 120) & (r > 1.6 * g) & (g > 1.5 * b + 10)


def robot_pixels(rgb):  # (0.62, 0.68, 0.78) x shade: bluer than red, not white
    return (rgb[..., 2] > rgb[..., 0] + 10) & (rgb[..., 2] < 250)


def test_gif_shows_the_performer_beside_the_moving_robot(tmp_path):
    result = streamed()
    path = animate(result, tmp_path / "view.gif", fps=5.0)
    frames = frames_of(path)
    span = result.spline.end_time - result.spline.start_time  # 40 x 0.0499998 s (CMU timing)
    assert len(frames) == int(np.floor(span * 5.0 + 1e-9)) + 1 == 10
    assert frames[0].shape == (HEIGHT, WIDTH, 3) and WIDTH >= 960
    half = WIDTH // 2
    for rgb in frames:
        assert performer_pixels(rgb[:, :half]).sum() > 500  # the skeleton's bones, left
        assert performer_pixels(rgb[:, half:]).sum() == 0
        assert robot_pixels(rgb[:, half:]).sum() > 5000  # the shaded meshes, right
        assert robot_pixels(rgb[:, :half]).sum() == 0
    moved = np.abs(frames[0] - frames[-1]).sum(axis=2) > 30
    assert moved[:, :half].sum() > 200 and moved[:, half:].sum() > 200  # both move
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_a_joint_at_its_limit_is_drawn_in_orange_and_named(tmp_path):
    base = streamed()
    rob = robot("talos")
    middle = 0.5 * (base.position_lower + base.position_upper)
    still = np.tile(middle, (8, 1))
    j = base.joint_names.index("arm_left_4_joint")
    held = still.copy()
    held[:, j] = base.position_upper[j]
    for points, expect_orange in ((still, False), (held, True)):
        result = Result.from_robot(rob, Spline(points, 0.1, 0.0), base.reference_time,
                                   base.reference_angles)
        ratios = LimitRatios.of(result, rob, np.array([0.05]))
        # closed forms: the curve rests at ``points``; torque = gravity (pinocchio)
        gravity = pin.computeGeneralizedGravity(rob.model, rob.data, points[0])
        np.testing.assert_allclose(ratios.torque[0], np.abs(gravity) / result.torque_limit,
                                   atol=1e-9)
        np.testing.assert_allclose(ratios.velocity[0], 0.0, atol=1e-12)
        assert ratios.angle[0, j] == pytest.approx(1.0 if expect_orange else 0.0, abs=1e-9)
        expected = np.abs(gravity) / result.torque_limit >= 0.98
        expected[j] |= expect_orange
        np.testing.assert_array_equal(ratios.at_limit(0), expected)
        assert expected.any() == expect_orange
        caption = ratios.caption(0, result.joint_names)
        assert ("angle 1.00 (arm_left_4_joint)" in caption) == expect_orange
        frames = frames_of(animate(result, tmp_path / "limit.gif", fps=5.0, max_seconds=0.1))
        orange = orange_pixels(frames[0][:, WIDTH // 2:]).sum()
        assert (orange > 300) if expect_orange else (orange == 0), orange


def test_an_acceleration_limit_counts_in_the_ratios_and_the_caption():
    """A curve of constant acceleration c on one joint (control points c (k T)^2 / 2, which a
    cubic B-spline reproduces exactly) against a limit of c / 0.99 there, none elsewhere."""
    base = streamed()
    rob = robot("talos")
    j, c, T = base.joint_names.index("arm_left_4_joint"), 2.0, 0.1
    points = np.tile(0.5 * (base.position_lower + base.position_upper), (8, 1))
    points[:, j] += 0.5 * c * (T * np.arange(8)) ** 2 - 0.5
    result = Result.from_robot(rob, Spline(points, T, 0.0), base.reference_time,
                               base.reference_angles)
    assert LimitRatios.of(result, rob, np.array([0.2])).acceleration is None
    result.acceleration_limit = np.full(len(result.joint_names), np.inf)
    result.acceleration_limit[j] = c / 0.99
    ratios = LimitRatios.of(result, rob, np.array([0.1, 0.25, 0.4]))
    assert ratios.acceleration is not None
    np.testing.assert_allclose(ratios.acceleration[:, j], 0.99, atol=1e-9)
    np.testing.assert_allclose(np.delete(ratios.acceleration, j, axis=1), 0.0)
    assert ratios.at_limit(1)[j]
    assert "acceleration 0.99 (arm_left_4_joint)" in ratios.caption(1, result.joint_names)


def test_mp4_frames_read_back_with_ffmpeg(tmp_path):
    result = streamed("g1")
    path = animate(result, tmp_path / "view.mp4", fps=5.0)
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    first = np.frombuffer(next(reader), np.uint8).reshape(HEIGHT, WIDTH, 3).astype(int)
    reader.close()
    assert tuple(meta["size"]) == (WIDTH, HEIGHT) and frames == 10
    assert performer_pixels(first[:, :WIDTH // 2]).sum() > 300
    assert robot_pixels(first[:, WIDTH // 2:]).sum() > 3000


def test_a_file_without_the_performer_still_animates_the_robot(tmp_path):
    result = streamed()
    result.performer_points = result.performer_parents = None
    frames = frames_of(animate(result, tmp_path / "old.gif", fps=5.0, max_seconds=0.2))
    assert performer_pixels(frames[0]).sum() == 0
    assert robot_pixels(frames[0][:, WIDTH // 2:]).sum() > 5000


def test_only_mp4_and_gif_are_written(tmp_path):
    with pytest.raises(UserError, match=r"view\.avi: an animation is \.mp4 or \.gif"):
        animate(streamed(), tmp_path / "view.avi")
    assert not list(tmp_path.iterdir())



def test_the_cli_refuses_another_suffix_in_one_line_before_writing(tmp_path):
    result = streamed()
    result.save(tmp_path / "trajectory.npz")
    out = subprocess.run([sys.executable, "-m", "splinemotion.cli", "animate",
                          str(tmp_path / "trajectory.npz"), "-o", str(tmp_path / "view.avi")],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        f"splinemotion: error: {tmp_path / 'view.avi'}: an animation is .mp4 or .gif, not .avi"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trajectory.npz"]
