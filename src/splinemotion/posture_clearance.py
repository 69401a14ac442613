"""Capsule clearances at one posture at a time: the per-frame IK's evaluation.

:class:`~splinemotion.collision.Evaluator` is built for many postures at once (the verifier's
1 kHz samples, a trajectory's knots); at one posture its per-call overhead dominates (a few
hundred microseconds for numbers a few microseconds of arithmetic give). Here the same
clearances (eq. 2: distance minus the critical distance) and their gradients are computed
for one posture from Pinocchio data already placed there, for the pairs asked for only, in a
fixed handful of array operations. A broad phase keeps those pairs few: every pair measured
at a reference posture, each pair's clearance since lowered by the most the joints' changes
can take from it (``Evaluator.pair_lever``, m per rad: a bound for revolute chains; with a
prismatic joint every pair is measured every time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from splinemotion.collision import Evaluator


@dataclass
class Frames:
    """The collision model placed at one posture: ``world`` (F * 3 * E,) holds every element
    (check point or capsule end) as placed by every frame, flattened (only each element's
    own frame is read), m; and the joint Jacobians at the world origin (6, J; linear then
    angular) when placed with them."""

    world: np.ndarray
    jacobian: np.ndarray | None = None


#: u x v = u[ROLL] * v[TURN] - u[TURN] * v[ROLL] along a coordinate axis of length 3
ROLL, TURN = [1, 2, 0], [2, 0, 1]


class PostureClearance:
    """Clearances and gradients of ``evaluator``'s pairs at one posture. Arrays are
    coordinate-major, (3, M): numpy reduces and gathers along short rows slowly."""

    def __init__(self, evaluator: Evaluator):
        ev = self.evaluator = evaluator
        self.data = ev.robot.model.createData()
        self._homogeneous = np.empty((len(ev.frame_ids), 4, 4))
        group_frame, group_offset, self.group_radius, point_group = _point_groups(ev)
        # every element (points, capsule ends a, ends b, then the point groups' centres) in
        # homogeneous coordinates, (4, E): one product places them in every frame
        frame = np.concatenate([ev.point_frame, ev.a_frame, ev.b_frame, group_frame])
        offset = np.concatenate([ev.point_offset, ev.a_offset, ev.b_offset, group_offset])
        self._offset = np.vstack([offset.T, np.ones(len(frame))])
        # where each pair's point, capsule end a and end b (3 elements x 3 coordinates) sit
        # in the flattened (F, 3, E) product: element e's coordinate c as placed by its frame
        count, points, capsules = len(frame), len(ev.point_frame), len(ev.a_frame)
        coordinate = np.arange(3)[None, :, None]

        def index(first: np.ndarray, capsule: np.ndarray) -> np.ndarray:
            element = np.stack([first, points + capsule, points + capsules + capsule])
            return (frame[element][:, None] * 3 + coordinate) * count + element[:, None]

        self._index = index(ev.pair_point, ev.pair_capsule)
        # the (point group, capsule) combinations of the pairs: a lower bound on each of
        # their pairs' clearances, from the group's bounding sphere
        combos, self.pair_combo = np.unique(
            np.stack([point_group[ev.pair_point], ev.pair_capsule], axis=1), axis=0,
            return_inverse=True)
        self.pair_combo = self.pair_combo.ravel()
        self._combo_index = index(points + 2 * capsules + combos[:, 0], combos[:, 1])
        self._combo_critical = (self.group_radius[combos[:, 0]]
                                + np.array([c.radius for c in ev.model.capsules])[combos[:, 1]])
        self.moves = np.stack([ev.moves[ev.point_frame[ev.pair_point]],
                               ev.moves[ev.a_frame[ev.pair_capsule]],
                               ev.moves[ev.b_frame[ev.pair_capsule]]])  # (3, pairs, J)

    def frames(self, data: pin.Data | None = None, q: np.ndarray | None = None,
               jacobians: bool = False) -> Frames:
        """The model placed from ``data`` already at a posture (its frame placements
        updated; with ``jacobians`` its joint Jacobians computed), or placed here at posture
        ``q`` (J,) rad."""
        model = self.evaluator.robot.model
        if data is None:
            data = self.data
            if jacobians:
                pin.computeJointJacobians(model, data, q)
            else:
                pin.forwardKinematics(model, data, q)
            pin.updateFramePlacements(model, data)
        for k, frame in enumerate(self.evaluator.frame_ids):
            self._homogeneous[k] = data.oMf[frame].homogeneous
        world = (self._homogeneous[:, :3].reshape(-1, 4) @ self._offset).ravel()
        return Frames(world, data.J.copy() if jacobians else None)

    def clearances(self, frames: Frames, pairs: np.ndarray) -> np.ndarray:
        """Clearances (M,) m of ``pairs`` (indices into the evaluator's pairs)."""
        gap, _ = _segment_gap(frames.world.take(self._index[:, :, pairs]))
        return np.sqrt((gap * gap).sum(axis=0)) - self.evaluator.critical[pairs]

    def lower_bounds(self, frames: Frames) -> np.ndarray:
        """A lower bound (pairs,) m on every pair's clearance: its point group's bounding
        sphere against its capsule (the group's centre to the segment, minus the group's
        and the capsule's radius)."""
        gap, _ = _segment_gap(frames.world.take(self._combo_index))
        return (np.sqrt((gap * gap).sum(axis=0)) - self._combo_critical)[self.pair_combo]

    def gradients(self, frames: Frames, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clearances (M,) m and their gradients (M, J) m/rad (``frames`` placed with
        Jacobians). Along the unit normal n between the witness points (s held: its
        derivative does not change the distance) a point x that joint j moves goes
        n . v_j + (x x n) . w_j per unit of q_j, (v_j, w_j) the joint's twist at the world
        origin; the segment's point moves as (1 - s) a + s b."""
        if frames.jacobian is None:
            raise ValueError("gradients need frames placed with jacobians=True")
        x = frames.world.take(self._index[:, :, pairs])
        gap, s = _segment_gap(x)
        distance = np.sqrt((gap * gap).sum(axis=0))
        n = gap / np.maximum(distance, 1e-12)
        # x x n for the three moving points (point, a, b), then per joint: (3, M, J)
        turn = x[:, ROLL] * n[TURN] - x[:, TURN] * n[ROLL]
        spin = turn.transpose(0, 2, 1) @ frames.jacobian[3:]
        spin += n.T @ frames.jacobian[:3]  # n . v_j, the same for every point
        share = np.empty((3, len(s), 1))
        share[0], share[1, :, 0], share[2, :, 0] = 1.0, s - 1.0, -s
        spin *= self.moves[:, pairs]
        spin *= share
        return distance - self.evaluator.critical[pairs], spin.sum(axis=0)


def _segment_gap(x: np.ndarray):
    """``x`` (3, 3, M): points p and segment ends a, b, coordinate-major. Returns the vector
    from each segment's closest point to p (3, M) and that point's parameter s (M,)
    (``collision.segment_clearance``'s arithmetic, laid out for one posture)."""
    p, a, b = x
    ab = b - a
    s = np.minimum(np.maximum(((p - a) * ab).sum(axis=0)
                              / np.maximum((ab * ab).sum(axis=0), 1e-18), 0.0), 1.0)
    return p - a - s * ab, s


def _point_groups(evaluator: Evaluator, size: int = 12):
    """The check points of each frame split (along the longest extent, at the median) into
    groups of at most ``size``: each group's frame (G,), centre offset in it (G, 3) and
    radius (G,) m (its farthest point's distance from the centre plus that point's radius),
    and each point's group (P,)."""
    ev = evaluator
    radius = np.array([p.radius for p in ev.model.points])
    frames: list[int] = []
    centres: list[np.ndarray] = []
    radii: list[float] = []
    group = np.zeros(len(ev.point_frame), int)

    def split(members: np.ndarray) -> None:
        offsets = ev.point_offset[members]
        if len(members) > size:
            axis = int(np.argmax(np.ptp(offsets, axis=0)))
            order = members[np.argsort(offsets[:, axis], kind="stable")]
            split(order[: len(order) // 2])
            split(order[len(order) // 2:])
            return
        centre = 0.5 * (offsets.min(axis=0) + offsets.max(axis=0))
        group[members] = len(frames)
        frames.append(ev.point_frame[members[0]])
        centres.append(centre)
        radii.append(float((np.linalg.norm(offsets - centre, axis=1) + radius[members]).max()))

    for frame in np.unique(ev.point_frame):
        split(np.flatnonzero(ev.point_frame == frame))
    return (np.array(frames, int), np.array(centres).reshape(-1, 3), np.array(radii), group)


class BroadPhase:
    """Which pairs could be nearer than ``activation`` at a posture, or anywhere within
    ``reach`` (J,) rad of it (module docstring); the reference posture is re-measured once
    the joints' changes could have taken more than ``refresh`` m from some pair."""

    def __init__(self, clearance: PostureClearance, activation: float, refresh: float = 0.1):
        self.clearance, self.activation, self.refresh = clearance, activation, refresh
        self.reference: np.ndarray | None = None
        self.measured = np.zeros(0)

    def candidates(self, q: np.ndarray, reach: np.ndarray | None = None,
                   frames: Frames | None = None) -> np.ndarray:
        """Indices of the pairs that could be near (``frames``: ``q``'s, when placed)."""
        ev = self.clearance.evaluator
        ahead = 0.0 if reach is None else ev.pair_lever @ reach
        if self.reference is not None and not ev.any_prismatic:
            drop = ev.pair_lever @ np.abs(q - self.reference)
            if drop.max(initial=0.0) <= self.refresh:
                return np.flatnonzero(self.measured - drop - ahead < self.activation)
        frames = frames or self.clearance.frames(q=q)
        self.reference = q.copy()
        # exact where it matters until the next refresh, the group bound elsewhere (a lower
        # bound serves as well: the candidates only grow)
        self.measured = self.clearance.lower_bounds(frames)
        near = np.flatnonzero(self.measured - ahead < self.activation + self.refresh)
        self.measured[near] = self.clearance.clearances(frames, near)
        return np.flatnonzero(self.measured - ahead < self.activation)
