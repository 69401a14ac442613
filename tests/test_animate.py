"""The headless 3D view: skeleton points from forward kinematics, the GIF's frames."""

import numpy as np
from PIL import Image, ImageChops

from conftest import excerpt_motion, robot
from splinemotion.animate import animate, skeleton
from splinemotion.dynamics import frame_placements
from splinemotion.realtime import StreamSettings, stream_motion
from splinemotion.result import Result


def test_skeleton_ends_at_the_hands_of_the_symbolic_forward_kinematics():
    rob = robot("talos")
    q = excerpt_motion("talos").angles[40]
    points, segments = skeleton(rob, q)
    hands = [arm.hand for arm in rob.spec.arms]
    positions, _ = frame_placements(rob.model, hands)(q)
    np.testing.assert_allclose(points[-2:], np.array(positions).T, atol=1e-9)
    assert len(segments) == rob.model.njoints - 1 + 2
    assert all(a < len(points) and b < len(points) for a, b in segments)


def test_gif_has_one_frame_per_step_and_the_robot_moves(tmp_path):
    motion = excerpt_motion("talos")
    stream, _ = stream_motion(robot("talos"), motion.times, motion.angles,
                              StreamSettings(limiter="paper"))
    result = Result.from_robot(robot("talos"), stream.spline, motion.times, motion.angles)
    path = animate(result, tmp_path / "view.gif", fps=5.0)
    image = Image.open(path)
    span = result.spline.end_time - result.spline.start_time  # 40 x 0.0499998 s (CMU timing)
    assert image.n_frames == int(np.floor(span * 5.0 + 1e-9)) + 1 == 10
    first = image.convert("RGB")
    image.seek(9)
    last = image.convert("RGB")
    assert ImageChops.difference(first, last).getbbox() is not None
    assert not list(tmp_path.glob(".*"))  # no temporary file left
