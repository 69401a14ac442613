"""A headless 3D view for reports and CI artefacts: the performer's own BVH skeleton (scaled
to the robot's arms, as the retargeting saw it) beside the robot executing the result, drawn
with its URDF's visual meshes (shaded, ``splinemotion.meshes``), the links of joints at a limit
in orange, and a caption with the time and the largest angle, velocity and torque (and
acceleration, where a joint has a limit) ratios.

Frames are drawn by matplotlib (Poly3DCollection) at ``WIDTH`` x ``HEIGHT`` pixels and written
as MP4 when an ffmpeg is found (on the PATH, or the ``imageio-ffmpeg`` package of the
``video`` extra), else as GIF; the format follows the output's suffix. The file is written
under a temporary name and renamed.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FFMpegWriter  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402
from PIL import Image  # noqa: E402

from splinemotion.errors import UserError  # noqa: E402
from splinemotion.meshes import BodyMesh, body_mesh  # noqa: E402
from splinemotion.output import atomic_file  # noqa: E402
from splinemotion.result import Result, performer_bones  # noqa: E402
from splinemotion.robot import Robot  # noqa: E402
from splinemotion.verify import robot_of, torques  # noqa: E402

WIDTH, HEIGHT, DPI = 1080, 540, 90  # pixels of a frame
FORMATS = ("mp4", "gif")
AT_LIMIT = 0.98  # a joint's ratio (below) from which its link is drawn in orange
ROBOT_COLOUR = np.array([0.62, 0.68, 0.78])
LIMIT_COLOUR = np.array([0.95, 0.45, 0.1])
PERFORMER_COLOUR = "#b03a2e"
LIGHT = np.array([0.5, 0.35, 0.8]) / np.linalg.norm([0.5, 0.35, 0.8])  # base frame
VIEW = dict(elev=12.0, azim=30.0)  # degrees: in front of the robot, from its left
_ELEV, _AZIM = np.radians(VIEW["elev"]), np.radians(VIEW["azim"])
#: Unit vector from the scene towards the (orthographic) camera of ``VIEW``.
EYE = np.array([np.cos(_ELEV) * np.cos(_AZIM), np.cos(_ELEV) * np.sin(_AZIM), np.sin(_ELEV)])


def ffmpeg() -> str | None:
    """An ffmpeg executable: the PATH's, else the one of ``imageio-ffmpeg``; None if none."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg.get_ffmpeg_exe()


def default_name() -> str:
    """``animation.mp4`` when ffmpeg is found, else ``animation.gif``."""
    return "animation.mp4" if ffmpeg() else "animation.gif"


def animation_format(path: Path) -> str:
    """``mp4`` or ``gif`` from the suffix of ``path``; a :class:`UserError` for another
    suffix, or for MP4 without an ffmpeg."""
    form = path.suffix.lower().lstrip(".")
    if form not in FORMATS:
        raise UserError(f"{path}: an animation is .mp4 or .gif, not "
                        f"{path.suffix or 'a name without a suffix'}")
    if form == "mp4" and ffmpeg() is None:
        raise UserError(f"{path}: MP4 needs ffmpeg (on the PATH, or pip install "
                        "'splinemotion[video]'); write a .gif instead")
    return form


@dataclass(frozen=True)
class LimitRatios:
    """Per sample (N,) and joint (J): how close the curve is to each limit, 1 = at it."""

    angle: np.ndarray  # (N, J) |q - middle| / half the range
    velocity: np.ndarray  # (N, J) |dq/dt| / velocity limit
    torque: np.ndarray  # (N, J) |tau| / torque limit (eq. 6, pinocchio.rnea)
    acceleration: np.ndarray | None = None  # (N, J) |qdd| / limit (0: none); None: no joint

    @classmethod
    def of(cls, result: Result, robot: Robot, times: np.ndarray) -> LimitRatios:
        q, v, a = (result.spline.evaluate(times, d) for d in range(3))
        middle = 0.5 * (result.position_upper + result.position_lower)
        half = np.maximum(0.5 * (result.position_upper - result.position_lower), 1e-12)
        limited = np.isfinite(result.acceleration_limits).any()
        return cls(np.abs(q - middle) / half, np.abs(v) / result.velocity_limit,
                   np.abs(torques(robot.model, q, v, a)) / result.torque_limit,
                   np.abs(a) / result.acceleration_limits if limited else None)

    def _kinds(self) -> list[tuple[str, np.ndarray]]:
        kinds = [("angle", self.angle), ("velocity", self.velocity), ("torque", self.torque)]
        return kinds + ([("acceleration", self.acceleration)]
                        if self.acceleration is not None else [])

    def caption(self, n: int, names: list[str]) -> str:
        parts = []
        for label, ratio in self._kinds():
            j = int(ratio[n].argmax())
            parts.append(f"{label} {ratio[n, j]:.2f} ({names[j]})")
        return "largest ratio to its limit: " + ",  ".join(parts)

    def at_limit(self, n: int) -> np.ndarray:
        """(J,) True where any ratio reaches ``AT_LIMIT``."""
        return np.maximum.reduce([ratio[n] for _, ratio in self._kinds()]) >= AT_LIMIT


def _shading(triangles: np.ndarray) -> np.ndarray:
    """Lambert factor (F,) of each triangle (F, 3, 3) under ``LIGHT``, the normal turned to
    the camera (mesh files do not all wind their triangles the same way)."""
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-15
    normal *= np.sign(normal @ EYE)[:, None]
    return 0.35 + 0.65 * np.clip(normal @ LIGHT, 0.0, 1.0)


def _frame_box(mesh: BodyMesh, robot: Robot, q: np.ndarray, performer: np.ndarray | None
               ) -> tuple[np.ndarray, float]:
    """Centre (3,) and half-width of one cube holding the robot at ``q`` (K, J) and the
    performer's points (N, B, 3)."""
    corners = [mesh.posed(robot, qk).reshape(-1, 3) for qk in q]
    if performer is not None:
        corners.append(performer.reshape(-1, 3))
    everything = np.concatenate(corners)
    low, high = everything.min(axis=0), everything.max(axis=0)
    return 0.5 * (low + high), 0.5 * float((high - low).max()) + 0.02


def _panel(figure, column: int, title: str, centre: np.ndarray, reach: float):
    ax = figure.add_subplot(1, 2, column, projection="3d")
    ax.set_title(title, fontsize=11)
    for set_limits, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        set_limits(c - reach, c + reach)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)  # (the whole cube stays in view)
    ax.view_init(**VIEW)
    ax.set_proj_type("ortho")
    ax.set_axis_off()
    return ax


def animate(result: Result, path: str | Path, fps: float = 15.0, max_seconds: float | None = 20.0
            ) -> Path:
    """Write the animation of ``result`` (at most ``max_seconds`` of motion) to ``path``
    (``.mp4`` or ``.gif``) and return the path."""
    path = Path(path)
    encoder = ffmpeg() if animation_format(path) == "mp4" else None
    robot = robot_of(result)
    spline = result.spline
    end = spline.end_time if max_seconds is None else min(spline.end_time,
                                                          spline.start_time + max_seconds)
    times = np.arange(spline.start_time, end + 1e-9, 1.0 / fps)
    generated = spline.evaluate(times)
    ratios = LimitRatios.of(result, robot, times)
    mesh = body_mesh(robot)
    column_of_joint = np.array([-1] + [joint.idx_v for joint in robot.model.joints[1:]])
    face_columns = column_of_joint[mesh.face_joints]
    performer = result.performer_at(times)
    centre, reach = _frame_box(mesh, robot, generated[:: max(1, len(times) // 8)],
                               None if performer is None else performer[0])

    figure = plt.figure(figsize=(WIDTH / DPI, HEIGHT / DPI), dpi=DPI)
    figure.subplots_adjust(0.0, 0.07, 1.0, 0.93, 0.0, 0.0)
    left = _panel(figure, 1, "performer (scaled to the robot's arms)", centre, reach)
    right = _panel(figure, 2, f"{Path(result.robot).stem} executing the result", centre, reach)
    bones = Line3DCollection(np.zeros((0, 2, 3)), colors=PERFORMER_COLOUR, linewidths=3.0)
    left.add_collection3d(bones, autolim=False)
    if performer is None:
        left.text2D(0.5, 0.5, "no performer skeleton in this file\n(written before it was "
                    "recorded:\nre-run the retargeting)", ha="center", transform=left.transAxes)
    body = Poly3DCollection(np.zeros((0, 3, 3)), edgecolors="none", linewidths=0.0,
                            antialiased=False)  # (no light seams between triangles)
    right.add_collection3d(body, autolim=False)
    time_label = figure.text(0.01, 0.96, "", fontsize=11, family="monospace")
    caption = figure.text(0.5, 0.02, "", ha="center", fontsize=10)

    def draw(n: int):
        triangles = mesh.posed(robot, generated[n])
        at_limit = np.append(ratios.at_limit(n), False)[face_columns]
        colour = np.where(at_limit[:, None], LIMIT_COLOUR, ROBOT_COLOUR)
        body.set_verts(triangles)
        body.set_facecolor(np.clip(colour * _shading(triangles)[:, None], 0.0, 1.0))
        if performer is not None:
            bones.set_segments(performer_bones(performer[0][n], performer[1]))
        time_label.set_text(f"t = {times[n]:6.2f} s")
        caption.set_text(ratios.caption(n, result.joint_names))

    try:
        with atomic_file(path) as tmp:
            if encoder is None:
                _write_gif(figure, draw, len(times), fps, tmp)
            else:
                _write_mp4(figure, draw, len(times), fps, tmp, encoder)
    finally:
        plt.close(figure)
    return path


def _write_mp4(figure, draw, frames: int, fps: float, path: Path, encoder: str) -> None:
    """H.264 through ffmpeg's pipe, one rendering per frame."""
    with matplotlib.rc_context({"animation.ffmpeg_path": encoder}):
        writer = FFMpegWriter(fps=fps,  # type: ignore[arg-type]  # (ffmpeg takes any rate)
                              codec="h264", extra_args=["-pix_fmt", "yuv420p"])
        with writer.saving(figure, str(path), DPI):
            for n in range(frames):
                draw(n)
                writer.grab_frame()


def _write_gif(figure, draw, frames: int, fps: float, path: Path) -> None:
    """Each frame rendered once and reduced to a 256-colour palette at once (a byte per
    pixel kept, not four), then written by Pillow, looping."""
    images = []
    for n in range(frames):
        draw(n)
        figure.canvas.draw()
        rgb = Image.fromarray(np.asarray(figure.canvas.buffer_rgba())[..., :3])
        images.append(rgb.quantize(256, method=Image.Quantize.FASTOCTREE))
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=round(1000.0 / fps), loop=0)
