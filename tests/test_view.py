"""The browser 3D view (meshcat, run headless: its server starts, no browser opens)."""

import numpy as np

from conftest import excerpt_motion, robot
from splinemotion.dynamics import frame_placements
from splinemotion.realtime import StreamSettings, stream_motion
from splinemotion.result import Result
from splinemotion.view import open_view, play, visual_model


def short_result():
    motion = excerpt_motion("talos")
    stream, _ = stream_motion(robot("talos"), motion.times, motion.angles,
                              StreamSettings(limiter="paper"))
    return Result.of_motion(robot("talos"), stream.spline, motion)  # (with the performer)


def test_visual_meshes_follow_the_forward_kinematics():
    rob = robot("talos")
    geometry = visual_model(rob)
    assert geometry.ngeoms > 20  # Talos' upper body and legs, as meshes
    _, generated, _ = open_view(short_result(), open_browser=False)
    q = excerpt_motion("talos").angles[30]
    generated.display(q)
    hand = rob.spec.arms[0].hand
    joint = rob.model.frames[rob.model.getFrameId(hand)].parentJoint
    on_hand = [k for k, g in enumerate(geometry.geometryObjects) if g.parentJoint == joint]
    assert on_hand
    placement = generated.visual_data.oMg[on_hand[0]]
    local = geometry.geometryObjects[on_hand[0]].placement
    # independent oracle: the CasADi forward kinematics of the hand frame
    positions, rotations = frame_placements(rob.model, [hand])(q)
    frame = rob.model.frames[rob.model.getFrameId(hand)].placement
    joint_rotation = np.array(rotations) @ frame.rotation.T
    joint_origin = np.array(positions).ravel() - joint_rotation @ frame.translation
    np.testing.assert_allclose(placement.translation,
                               joint_origin + joint_rotation @ local.translation, atol=1e-9)


def test_play_shows_every_frame():
    result = short_result()
    shown = play(result, fps=10.0, loops=1, open_browser=False, realtime=False)
    span = result.spline.end_time - result.spline.start_time
    assert shown == int(np.floor(span * 10.0 + 1e-9)) + 1
