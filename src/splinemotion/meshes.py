"""The robot's visual geometry as one triangle soup for the headless renderer (``animate``).

Every visual mesh of the URDF (as Pinocchio loaded it through coal, scale included) and its
primitives (box, sphere, cylinder, capsule, cone; tessellated) are expressed in the frame of
the joint that carries them, then simplified by vertex clustering -- vertices snapped to a grid
of cubes of side ``cell`` merge, triangles that collapse vanish -- with the cell grown by 15 %
until the robot fits the triangle budget that matplotlib draws at a few frames per second.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from splinemotion.errors import UserError
from splinemotion.robot import Robot

TRIANGLE_BUDGET = 9_000
FIRST_CELL = 0.004  # m: the finest grid tried (below every robot's visible detail)
ROUND_SEGMENTS = 16  # around a cylinder, cone, sphere or capsule


@dataclass(frozen=True)
class BodyMesh:
    """Triangles of the visual geometry; each vertex rides on one joint of the (reduced)
    model (0: the fixed base)."""

    vertices: np.ndarray  # (V, 3) m, in their joint's frame
    vertex_joints: np.ndarray  # (V,) joint index in robot.model
    faces: np.ndarray  # (F, 3) vertex indices, counter-clockwise seen from outside
    cell: float  # m, the clustering grid: a vertex moved less than cell * sqrt(3)

    @property
    def face_joints(self) -> np.ndarray:
        """(F,) the joint each triangle moves with."""
        return self.vertex_joints[self.faces[:, 0]]

    def posed(self, robot: Robot, q: np.ndarray) -> np.ndarray:
        """The triangles (F, 3, 3) in the base frame (m) at joint positions ``q`` (J,)."""
        pin.forwardKinematics(robot.model, robot.data, q)
        placements = robot.data.oMi
        rotations = np.array([placements[i].rotation for i in range(robot.model.njoints)])
        origins = np.array([placements[i].translation for i in range(robot.model.njoints)])
        world = (np.einsum("vij,vj->vi", rotations[self.vertex_joints], self.vertices)
                 + origins[self.vertex_joints])
        return world[self.faces]


def _revolved(profile: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of the surface swept by a (radius, z) polyline (P, 2) about z,
    its ends closed where the radius is 0."""
    angles = np.linspace(0.0, 2.0 * np.pi, ROUND_SEGMENTS, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    rows, s = len(profile), ROUND_SEGMENTS
    vertices = np.concatenate([np.column_stack([r * ring, np.full(s, z)]) for r, z in profile])
    a = np.arange(rows - 1)[:, None] * s + np.arange(s)[None]
    b = np.arange(rows - 1)[:, None] * s + (np.arange(s)[None] + 1) % s
    quads = np.stack([a, b, b + s, a + s], axis=-1).reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    caps = [np.column_stack([np.full(s - 2, first), first + np.arange(1, s - 1),
                             first + np.arange(2, s)]) for first in (0, (rows - 1) * s)]
    return vertices, np.concatenate([faces, caps[0][:, ::-1], caps[1]])


def _arc(radius: float, z: float, down: bool) -> np.ndarray:
    """(radius, z) points of a quarter circle from the axis to the equator at height z."""
    t = np.linspace(0.0, 0.5 * np.pi, ROUND_SEGMENTS // 4 + 1)
    points = np.column_stack([radius * np.sin(t), z + (-1 if down else 1) * radius * np.cos(t)])
    return points if down else points[::-1]


def primitive_triangles(shape: coal.CollisionGeometry) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices (V, 3) and triangles (F, 3) of a coal mesh or primitive in its own frame;
    None for a shape with no surface to draw (a plane, a height field)."""
    if isinstance(shape, coal.BVHModelBase):
        vertices = np.asarray(shape.vertices(), float)
        triangles = np.array([[t[0], t[1], t[2]] for t in map(shape.tri_indices,
                                                              range(shape.num_tris))], int)
        return vertices, triangles.reshape(-1, 3)
    if isinstance(shape, coal.Box):
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        sides = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6],
                          [0, 2, 6, 4], [1, 5, 7, 3]])
        return corners * shape.halfSide, np.concatenate([sides[:, [0, 1, 2]],
                                                         sides[:, [0, 2, 3]]])
    if isinstance(shape, coal.Sphere):
        r = shape.radius
        return _revolved(np.concatenate([_arc(r, 0.0, True), _arc(r, 0.0, False)[1:]]))
    if isinstance(shape, coal.Capsule):
        r, h = shape.radius, shape.halfLength
        return _revolved(np.concatenate([_arc(r, -h, True), _arc(r, h, False)]))
    if isinstance(shape, coal.Cylinder):
        r, h = shape.radius, shape.halfLength
        return _revolved(np.array([[0.0, -h], [r, -h], [r, h], [0.0, h]]))
    if isinstance(shape, coal.Cone):
        r, h = shape.radius, shape.halfLength
        return _revolved(np.array([[0.0, -h], [r, -h], [0.0, h]]))
    return None


def cluster(vertices: np.ndarray, joints: np.ndarray, faces: np.ndarray, cell: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex clustering: the vertices (V, 3) of one joint (``joints`` (V,)) inside one cube
    of side ``cell`` become their mean; triangles (F, 3) left with two equal corners, or
    repeating another, are dropped. Returns the vertices, their joints and the triangles."""
    cubes = np.floor(vertices / cell).astype(np.int64)
    cubes -= cubes.min(axis=0)
    key = joints.astype(np.int64)
    for column in cubes.T:
        key = key * (int(column.max()) + 1) + column
    _, first, label = np.unique(key, return_index=True, return_inverse=True)
    count = np.bincount(label)
    merged = np.zeros((len(count), 3))
    np.add.at(merged, label, vertices)
    merged /= count[:, None]
    faces = label[faces]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
                  & (faces[:, 0] != faces[:, 2])]
    ordered = np.sort(faces, axis=1).astype(np.int64)
    _, kept = np.unique((ordered[:, 0] * len(count) + ordered[:, 1]) * len(count)
                        + ordered[:, 2], return_index=True)
    return merged, joints[first], faces[np.sort(kept)]


def body_mesh(robot: Robot, budget: int = TRIANGLE_BUDGET) -> BodyMesh:
    """The robot's visual geometry, simplified to at most ``budget`` triangles."""
    geometry = robot.geometry(pin.GeometryType.VISUAL)
    loaded: dict[tuple, tuple[np.ndarray, np.ndarray] | None] = {}
    vertices, joints, faces, count = [], [], [], 0
    for item in geometry.geometryObjects:
        shared = isinstance(item.geometry, coal.BVHModelBase)  # (a file: arms share them)
        key = (item.meshPath, tuple(item.meshScale)) if shared else (id(item),)
        if key not in loaded:
            loaded[key] = primitive_triangles(item.geometry)
        surface = loaded[key]
        if surface is None:
            continue
        local, triangles = surface
        placement = item.placement
        vertices.append(local @ placement.rotation.T + placement.translation)
        joints.append(np.full(len(local), item.parentJoint))
        faces.append(triangles + count)
        count += len(local)
    if not faces:
        raise UserError(f"{robot.spec.source}: its URDF has no visual geometry to draw")
    every = (np.concatenate(vertices), np.concatenate(joints), np.concatenate(faces))
    cell = FIRST_CELL
    while len((mesh := cluster(*every, cell))[2]) > budget:
        cell *= 1.15
    return BodyMesh(*mesh, cell)
