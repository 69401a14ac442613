"""The interactive 3D view: Pinocchio's MeshcatVisualizer in a browser, with the URDF's visual
meshes, plays the robot executing a result beside the same robot posed with the retargeted
motion it tracks (1.2 m to its left) and the performer's own skeleton, scaled to the robot's
arms (1.2 m to its right), when the file records it. Needs the ``view`` extra (``meshcat``)."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.errors import UserError
from splinemotion.result import Result, performer_bones
from splinemotion.robot import Robot
from splinemotion.verify import robot_of, sample_count

REFERENCE_OFFSET = np.array([0.0, 1.2, 0.0])  # m: where the reference robot stands
PERFORMER_OFFSET = np.array([0.0, -1.2, 0.0])  # m: where the performer stands
PERFORMER_COLOUR = 0xB03A2E


def visual_model(robot: Robot) -> pin.GeometryModel:
    """The URDF's visual meshes on the robot's reduced model (locked joints merged)."""
    return robot.geometry(pin.GeometryType.VISUAL)


def open_view(result: Result, open_browser: bool = True):
    """Both robots loaded in one meshcat viewer; returns (viewer, result visualizer,
    reference visualizer)."""
    try:
        from pinocchio.visualize import MeshcatVisualizer
    except ImportError as exc:  # pinocchio's module imports meshcat lazily
        raise UserError(f"the 3D view needs meshcat: pip install 'splinemotion[view]' ({exc})") \
            from None
    try:
        import meshcat
    except ImportError:
        raise UserError("the 3D view needs meshcat: pip install 'splinemotion[view]'") from None
    robot = robot_of(result)
    geometry = visual_model(robot)
    viewer = meshcat.Visualizer()
    if open_browser:
        viewer.open()
    visualizers = []
    for name in ("result", "reference"):
        viz = MeshcatVisualizer(robot.model, geometry, geometry)
        viz.initViewer(viewer=viewer)
        viz.loadViewerModel(rootNodeName=name)
        visualizers.append(viz)
    for name, offset in (("reference", REFERENCE_OFFSET), ("performer", PERFORMER_OFFSET)):
        placement = np.eye(4)
        placement[:3, 3] = offset
        viewer[name].set_transform(placement)
    return viewer, visualizers[0], visualizers[1]


def show_performer(viewer, points: np.ndarray, parents: np.ndarray) -> None:
    """The performer's bones at one frame's points (B, 3) as line segments."""
    import meshcat.geometry as g

    ends = performer_bones(points, parents).reshape(-1, 3).T.astype(np.float32)
    viewer["performer"].set_object(g.LineSegments(
        g.PointsGeometry(ends), g.LineBasicMaterial(color=PERFORMER_COLOUR, linewidth=4)))


def play(result: Result, fps: float = 30.0, loops: int = 1, open_browser: bool = True,
         realtime: bool = True) -> int:
    """Play the result (and its reference) ``loops`` times; returns the frames shown."""
    viewer, generated, reference = open_view(result, open_browser)
    spline = result.spline
    sample_count(spline, fps)  # (the size checked before anything is allocated)
    times = np.arange(spline.start_time, spline.end_time + 1e-9, 1.0 / fps)
    curve = spline.evaluate(times)
    target = bspline.resample(result.reference_time, result.reference_angles, times)
    performer = result.performer_at(times)
    shown = 0
    for _ in range(loops):
        began = time.monotonic()
        for n, t in enumerate(times):
            if realtime:
                time.sleep(max(0.0, began + (t - times[0]) - time.monotonic()))
            generated.display(curve[n])
            reference.display(target[n])
            if performer is not None:
                show_performer(viewer, performer[0][n], performer[1])
            shown += 1
    return shown
