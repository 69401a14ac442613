"""The robot's own collision meshes (coal, through Pinocchio): which pairs are worth checking
and their distances over a curve's samples. The verifier measures with it, and the capsule
model (``collision.default_model``) is fitted to the same pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from splinemotion.robot import Robot


@dataclass
class PairCheck:
    first: str
    second: str
    min_distance: float  # distance between convex hulls: a lower bound on the mesh distance
    time: float
    contact_samples: int  # samples where the meshes themselves intersect


def arm_roots(robot: Robot) -> list[int]:
    """Per arm, the first joint on the path to its hand that the other arm does not share."""
    model = robot.model

    def path(frame: str) -> list[int]:
        joint, chain = model.frames[robot.frame_id(frame)].parentJoint, []
        while joint > 0:
            chain.append(joint)
            joint = model.parents[joint]
        return chain[::-1]

    left, right = (path(arm.hand) for arm in robot.spec.arms)
    return [next(j for j in mine if j not in other) for mine, other in ((left, right),
                                                                        (right, left))]


def subtree(model: pin.Model, root: int) -> set[int]:
    out = {root}
    for j in range(root + 1, model.njoints):
        if model.parents[j] in out:
            out.add(j)
    return out


def collision_model(robot: Robot) -> tuple[pin.GeometryModel, list[tuple[str, str]]]:
    """Reduced collision model with the pairs worth checking: each arm's geometry against
    everything not on that arm (body and other arm), minus the SRDF's disabled pairs, pairs
    on adjacent links, and pairs that touch in almost every posture (returned)."""
    def pairs_of_the_srdf(full: pin.Model, geometry: pin.GeometryModel) -> None:
        geometry.addAllCollisionPairs()
        if robot.spec.srdf is not None:
            pin.removeCollisionPairs(full, geometry, str(robot.spec.srdf),
                                     False)

    geom = robot.geometry(pin.GeometryType.COLLISION, pairs_of_the_srdf)
    model = robot.model
    arms = [subtree(model, r) for r in arm_roots(robot)]
    objects = geom.geometryObjects
    keep = []
    for k, pair in enumerate(geom.collisionPairs):
        a, b = objects[pair.first].parentJoint, objects[pair.second].parentJoint
        adjacent = a == b or model.parents[a] == b or model.parents[b] == a
        crosses_arm = any((a in arm) != (b in arm) for arm in arms)
        if crosses_arm and not adjacent:
            keep.append(k)
    pairs = [geom.collisionPairs[k] for k in keep]
    geom.removeAllCollisionPairs()
    for pair in pairs:
        geom.addCollisionPair(pair)
    touching = _always_touching(robot, geom)
    skipped = [(objects[geom.collisionPairs[k].first].name,
                objects[geom.collisionPairs[k].second].name) for k in touching]
    for k in reversed(touching):
        geom.removeCollisionPair(geom.collisionPairs[k])
    return geom, skipped


def _always_touching(robot: Robot, geom: pin.GeometryModel, samples: int = 100,
                     share: float = 0.95) -> list[int]:
    """Pairs whose meshes intersect in at least ``share`` of random postures within the limits
    (links that overlap by construction, the SRDF's "always" class)."""
    model, data, gdata = robot.model, robot.model.createData(), pin.GeometryData(geom)
    rng = np.random.default_rng(0)
    counts = np.zeros(len(geom.collisionPairs))
    for _ in range(samples):
        q = rng.uniform(robot.position_lower, robot.position_upper)
        pin.computeCollisions(model, data, geom, gdata, q, False)
        counts += [r.isCollision() for r in gdata.collisionResults]
    return [int(k) for k in np.flatnonzero(counts >= share * samples)]


def _convex_hulls(geom: pin.GeometryModel) -> pin.GeometryModel:
    """The same model with every mesh replaced by its convex hull (primitives kept). A mesh
    whose hull coal cannot build (a hull vertex with over 255 neighbours: "Too many
    neighbors", e.g. Centauro's) stays a mesh: its distances are then the exact ones between
    surfaces, and contacts with it are found by the exact mesh test all the same."""
    hulls = geom.copy()
    for obj in hulls.geometryObjects:
        if hasattr(obj.geometry, "buildConvexHull"):
            try:
                obj.geometry.buildConvexHull(True, "Qt")
            except RuntimeError:
                continue
            obj.geometry = obj.geometry.convex
    return hulls


def mesh_distances(robot: Robot, q: np.ndarray, times: np.ndarray
                   ) -> tuple[list[PairCheck], list[tuple[str, str]]]:
    """Per pair: least convex-hull distance over the samples (fast, conservative) and, where
    the hulls touch, the exact mesh-mesh intersection test."""
    geom, skipped = collision_model(robot)
    hulls = _convex_hulls(geom)
    model, data = robot.model, robot.model.createData()
    hull_data, mesh_data = pin.GeometryData(hulls), pin.GeometryData(geom)
    n_pairs = len(geom.collisionPairs)
    best = np.full(n_pairs, np.inf)
    best_time = np.zeros(n_pairs)
    contacts = np.zeros(n_pairs, dtype=int)
    first_contact = np.full(n_pairs, np.nan)
    for qi, ti in zip(q, times):
        pin.computeDistances(model, data, hulls, hull_data, qi)
        d = np.array([r.min_distance for r in hull_data.distanceResults])
        closer = d < best
        best[closer], best_time[closer] = d[closer], ti
        touching = np.flatnonzero(d <= 0.0)
        if touching.size:
            pin.updateGeometryPlacements(model, data, geom, mesh_data)
            for k in touching:
                if pin.computeCollision(geom, mesh_data, int(k)):
                    contacts[k] += 1
                    if np.isnan(first_contact[k]):
                        first_contact[k] = ti
    objects = geom.geometryObjects
    pairs = [PairCheck(objects[p.first].name, objects[p.second].name, float(best[k]),
                       float(first_contact[k] if contacts[k] else best_time[k]),
                       int(contacts[k]))
             for k, p in enumerate(geom.collisionPairs)]
    return pairs, skipped
