"""The renderer's triangle soup: primitives against closed forms, clustering, and the posed
mesh against Pinocchio's own geometry placements of the raw mesh files."""

import coal
import numpy as np
import pinocchio as pin
import pytest

from conftest import excerpt_motion, robot
from splinemotion.meshes import ROUND_SEGMENTS, body_mesh, cluster, primitive_triangles


def volume_and_area(vertices, faces):
    """Signed volume (divergence theorem: > 0 when every triangle winds outwards) and area."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    return volume, area


def test_primitives_are_closed_outward_surfaces_of_the_right_size():
    box = primitive_triangles(coal.Box(0.2, 0.4, 0.6))
    np.testing.assert_allclose(volume_and_area(*box), [0.2 * 0.4 * 0.6,
                                                       2 * (0.08 + 0.24 + 0.12)], rtol=1e-12)
    r, length, n = 0.05, 0.3, ROUND_SEGMENTS
    polygon = 0.5 * n * r**2 * np.sin(2 * np.pi / n)  # the 16-gon's area
    volume, area = volume_and_area(*primitive_triangles(coal.Cylinder(r, length)))
    side = n * 2 * r * np.sin(np.pi / n) * length
    np.testing.assert_allclose([volume, area], [polygon * length, 2 * polygon + side],
                               rtol=1e-12)
    volume, _ = volume_and_area(*primitive_triangles(coal.Cone(r, length)))
    np.testing.assert_allclose(volume, polygon * length / 3, rtol=1e-12)
    for shape, exact in ((coal.Sphere(r), 4 / 3 * np.pi * r**3),
                         (coal.Capsule(r, length), np.pi * r**2 * (length + 4 / 3 * r))):
        volume, _ = volume_and_area(*primitive_triangles(shape))
        assert 0.9 * exact < volume < exact  # inscribed polyhedron, outward


def test_a_fine_cluster_keeps_the_mesh_and_a_coarse_one_merges_it():
    vertices, faces = primitive_triangles(coal.Box(0.2, 0.4, 0.6))
    joints = np.zeros(len(vertices), int)
    same, same_joints, same_faces = cluster(vertices, joints, faces, 1e-6)
    assert len(same) == 8 and len(same_faces) == 12
    np.testing.assert_allclose(volume_and_area(same, same_faces), volume_and_area(vertices, faces))
    merged, _, gone = cluster(vertices + 1.0, joints, faces, 10.0)  # all in one cube
    assert len(merged) == 1 and len(gone) == 0
    np.testing.assert_allclose(merged[0], [1, 1, 1], atol=1e-15)
    # vertices of different joints never merge, even inside one cube
    apart, apart_joints, _ = cluster(vertices + 1.0, np.arange(8), faces, 10.0)
    assert len(apart) == 8 and sorted(apart_joints) == list(range(8))


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_posed_mesh_covers_the_urdf_meshes_where_pinocchio_places_them(name):
    """Per arm joint, the box of its posed triangles lies inside the box of the raw mesh
    files' vertices placed by ``pin.updateGeometryPlacements`` (clusters are means) and
    within the clustering's reach of it."""
    rob = robot(name)
    mesh = body_mesh(rob)
    assert 1000 < len(mesh.faces) <= 9000
    q = excerpt_motion(name).angles[25]
    posed = mesh.posed(rob, q)
    geometry = rob.geometry(pin.GeometryType.VISUAL)
    data = geometry.createData()
    pin.forwardKinematics(rob.model, rob.data, q)
    pin.updateGeometryPlacements(rob.model, rob.data, geometry, data)
    hands = {rob.model.frames[rob.model.getFrameId(a.hand)].parentJoint for a in rob.spec.arms}
    for joint in hands | {rob.model.getJointId(a.elbow_joint) for a in rob.spec.arms}:
        raw = [np.asarray(g.geometry.vertices()) @ data.oMg[k].rotation.T
               + data.oMg[k].translation
               for k, g in enumerate(geometry.geometryObjects)
               if g.parentJoint == joint and isinstance(g.geometry, coal.BVHModelBase)]
        raw = np.concatenate(raw)
        drawn = posed[mesh.face_joints == joint].reshape(-1, 3)
        assert len(drawn)
        reach = mesh.cell * np.sqrt(3)
        assert np.all(drawn.min(axis=0) >= raw.min(axis=0) - 1e-9)
        assert np.all(drawn.max(axis=0) <= raw.max(axis=0) + 1e-9)
        assert np.all(drawn.min(axis=0) <= raw.min(axis=0) + reach)
        assert np.all(drawn.max(axis=0) >= raw.max(axis=0) - reach)
