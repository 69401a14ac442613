"""The per-frame IK's weighted least squares as one CasADi function (``retarget._Ik``).

At one posture the IK needs its cost |r(q)|^2, the half gradient J' r and the Gauss-Newton
matrix J' J. Assembled from Pinocchio's frame placements and Jacobians in Python that is some
sixty small array operations (~200 us per call); written once on CasADi ``SX`` from the
model tree (``dynamics._joint_transforms``) and evaluated by CasADi's virtual machine it is
one call. The rows, all dimensionless (see ``retarget._Ik``):

- torso and head orientation: log3(target' R) (rad), weighted;
- the arm rows, linear in the arm frames' positions (``arm_map`` (rows, F)), against
  ``arm_goal`` (rows, 3);
- each elbow's flexion axis ``sign * R_joint @ axis`` against the performer's;
- diagonal pulls: previous frame, rest posture, past an angle limit, guide.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from splinemotion.dynamics import frame_placements

#: Below this 3 - trace(R) (~ the squared angle) log3 uses its series (no acos near 0).
SMALL_ANGLE = 1e-6


@dataclass(frozen=True)
class IkRows:
    """What the IK's rows are made of, for one robot and one set of weights."""

    orientation_frames: tuple[str, ...]  # torso (and head) frames
    orientation_weights: tuple[float, ...]
    arm_frames: tuple[str, ...]  # shoulder, elbow, wrist, hand of each arm
    arm_map: np.ndarray  # (rows, arm frames)
    elbow_frames: tuple[str, ...]  # each elbow joint's own frame
    elbow_axes: np.ndarray  # (elbows, 3): sign * axis, in the joint frame
    elbow_weight: float
    rest: float  # pull (per squared rad) towards q_rest
    q_rest: np.ndarray  # (J,)
    limits: float  # past a limit only
    lower: np.ndarray  # (J,) rad
    upper: np.ndarray


def _log3(rotation: ca.SX) -> ca.SX:
    """The rotation vector of ``rotation`` (3, 3): angle / (2 sin angle) times the skew
    part's vector, its series below SMALL_ANGLE (both branches finite: CasADi evaluates
    both)."""
    skew = ca.vertcat(rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0],
                      rotation[1, 0] - rotation[0, 1])
    defect = 3.0 - ca.trace(rotation)  # 2 (1 - cos angle) ~ angle^2
    cos = ca.fmax(ca.fmin(1.0 - 0.5 * ca.fmax(defect, SMALL_ANGLE), 1.0 - 1e-12), -1.0 + 1e-12)
    angle = ca.acos(cos)
    factor = ca.if_else(defect < SMALL_ANGLE, 0.5 + defect / 12.0,
                        angle / (2.0 * ca.sin(angle)))
    return factor * skew


def normal_equations(model: pin.Model, rows: IkRows) -> ca.Function:
    """``(q, orientation_targets (3, 3 O), arm_goal (rows, 3), elbow_targets (3, elbows),
    previous, guide, pull_weights (2,)) -> (r, J' r, J' J)``: the residual vector, its half
    gradient and the Gauss-Newton matrix; ``pull_weights`` are the previous frame's and the
    guide's (per squared rad)."""
    nq = model.nq
    q = ca.SX.sym("q", nq)
    frames = [*rows.orientation_frames, *rows.arm_frames, *rows.elbow_frames]
    positions, rotations = frame_placements(model, frames)(q)
    orientation_count, arm_count = len(rows.orientation_frames), len(rows.arm_frames)
    targets = ca.SX.sym("orientation_targets", 3, 3 * orientation_count)
    goal = ca.SX.sym("arm_goal", rows.arm_map.shape[0], 3)
    elbow_targets = ca.SX.sym("elbow_targets", 3, len(rows.elbow_frames))
    previous, guide = ca.SX.sym("previous", nq), ca.SX.sym("guide", nq)
    pulls = ca.SX.sym("pull_weights", 2)
    residual = []
    for k, weight in enumerate(rows.orientation_weights):
        rotation = rotations[:, 3 * k:3 * k + 3]
        residual.append(weight * _log3(targets[:, 3 * k:3 * k + 3].T @ rotation))
    world = positions[:, orientation_count:orientation_count + arm_count].T  # (F, 3)
    residual.append(ca.vec((ca.DM(rows.arm_map) @ world - goal).T))
    for k in range(len(rows.elbow_frames)):
        column = orientation_count + arm_count + k
        rotation = rotations[:, 3 * column:3 * column + 3]
        residual.append(rows.elbow_weight * (rotation @ ca.DM(rows.elbow_axes[k])
                                             - elbow_targets[:, k]))
    clipped = ca.fmin(ca.fmax(q, ca.DM(rows.lower)), ca.DM(rows.upper))
    residual += [ca.sqrt(pulls[0]) * (q - previous),
                 np.sqrt(rows.rest) * (q - ca.DM(rows.q_rest)),
                 np.sqrt(rows.limits) * (q - clipped), ca.sqrt(pulls[1]) * (q - guide)]
    r = ca.vertcat(*residual)
    jacobian = ca.jacobian(r, q)
    return ca.Function("ik_normal_equations",
                       [q, targets, goal, elbow_targets, previous, guide, pulls],
                       [r, jacobian.T @ r, jacobian.T @ jacobian],
                       ["q", "orientation_targets", "arm_goal", "elbow_targets", "previous",
                        "guide", "pull_weights"], ["r", "gradient", "hessian"])
