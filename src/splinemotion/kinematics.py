"""Forward kinematics of many postures at once, for the 1-dof joint trees Pinocchio builds.

Pinocchio places one posture per call; the collision checks place thousands at a time (every
1 kHz sample of a clip, every contact of an optimization), where the per-call cost of Python
and of one ``updateFramePlacement`` per frame dominates (Talos' 13 collision frames: ~38 us
per posture). Here each joint's placement is composed for all the postures at once with
numpy, joint by joint down the tree (the joint's fixed placement, then its rotation about or
translation along its axis), with Pinocchio's conventions: the same frame placements as
``pinocchio.updateFramePlacement`` and the same world-origin joint Jacobian as
``pinocchio.computeJointJacobians``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from splinemotion.dynamics import joint_axis


def _skew(axis: np.ndarray) -> np.ndarray:
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


class TreeKinematics:
    """World placements of the frames ``frame_ids`` of a fixed-base ``model`` whose joints
    all have one degree of freedom (revolute or prismatic, ``dynamics.joint_axis``), for
    postures q (N, nq)."""

    def __init__(self, model: pin.Model, frame_ids: Sequence[int]):
        self.nv = model.nv
        # the joints the frames hang from and their ancestors, parents before children
        needed: set[int] = set()
        for frame in frame_ids:
            joint = model.frames[frame].parentJoint
            while joint > 0 and joint not in needed:
                needed.add(joint)
                joint = model.parents[joint]
        self.joints = []  # (joint, parent, q index, revolute, R0, R0 K, R0 K^2, p0, axis)
        for joint in sorted(needed):
            kind, axis = joint_axis(model.joints[joint])
            placement = model.jointPlacements[joint]
            rotation, skew = placement.rotation.copy(), _skew(axis)
            self.joints.append((joint, int(model.parents[joint]), model.joints[joint].idx_q,
                                kind == "revolute", rotation, rotation @ skew,
                                rotation @ skew @ skew, placement.translation.copy(), axis))
        # the joints (columns) that move each frame: its parent joint and that one's ancestors
        self.moves = np.zeros((len(frame_ids), model.nv), bool)
        for k, frame in enumerate(frame_ids):
            self.moves[k, [model.joints[j].idx_v for j in model.supports[
                model.frames[frame].parentJoint][1:]]] = True
        self.frames = [(int(model.frames[f].parentJoint), model.frames[f].placement.rotation.copy(),
                        model.frames[f].placement.translation.copy()) for f in frame_ids]

    def placements(self, q: np.ndarray, jacobians: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Rotations (N, F, 3, 3) and positions (N, F, 3) of the frames, and with
        ``jacobians`` each joint's motion (N, 6, nv) at the world origin, linear then
        angular (Pinocchio's world Jacobian; zero columns for joints no frame hangs from)."""
        q = np.atleast_2d(np.asarray(q, float))
        count = len(q)
        # (3, 3, N) and (3, N): the postures last, so each product is a few long vector
        # operations (numpy's batched 3 x 3 matmul is several times slower)
        rotations = {0: np.broadcast_to(np.eye(3)[:, :, None], (3, 3, count))}
        positions = {0: np.zeros((3, count))}
        jacobian = np.zeros((6, self.nv, count)) if jacobians else None
        for joint, parent, index, revolute, r0, r0k, r0k2, p0, axis in self.joints:
            angle = q[:, index]
            above = rotations[parent]
            if revolute:
                local = (r0[:, :, None] + np.sin(angle) * r0k[:, :, None]
                         + (1.0 - np.cos(angle)) * r0k2[:, :, None])
                rotations[joint] = _product(above, local)
                positions[joint] = positions[parent] + _apply(above, p0[:, None])
            else:
                rotations[joint] = _product(above, r0[:, :, None])
                positions[joint] = positions[parent] + _apply(
                    above, p0[:, None] + (r0 @ axis)[:, None] * angle)
            if jacobian is not None:
                direction = _apply(rotations[joint], axis[:, None])  # the axis in the world
                if revolute:  # the world origin moves as p x w
                    jacobian[:3, index] = _cross(positions[joint], direction)
                    jacobian[3:, index] = direction
                else:
                    jacobian[:3, index] = direction
        rot = np.stack([_product(rotations[j], r[:, :, None]) for j, r, _ in self.frames])
        pos = np.stack([positions[j] + _apply(rotations[j], t[:, None])
                        for j, _, t in self.frames])
        return (rot.transpose(3, 0, 1, 2), pos.transpose(2, 0, 1),
                None if jacobian is None else jacobian.transpose(2, 0, 1))


    def origin_jacobians(self, positions: np.ndarray, motion: np.ndarray) -> np.ndarray:
        """The frames' origins' linear Jacobians (N, F, 3, nv) from ``placements``'
        positions (N, F, 3) and joint motion (N, 6, nv): v + w x p over the joints that move
        each frame (Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame Jacobian, linear rows)."""
        linear, angular = motion[:, None, :3], motion[:, None, 3:]
        jacobian = linear + np.cross(angular, positions[..., None], axisa=2, axisb=2, axisc=2)
        return jacobian * self.moves[None, :, None, :]


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for (3, 3, N) stacks (b may be (3, 3, 1))."""
    return (a[:, :, None] * b[None]).sum(axis=1)


def _apply(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """a @ v for a (3, 3, N) stack and (3, N) or (3, 1) vectors."""
    return (a * v[None]).sum(axis=1)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                     u[0] * v[1] - u[1] * v[0]])
