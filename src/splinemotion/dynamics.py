"""Symbolic dynamics and kinematics of a fixed-base :class:`pinocchio.Model` in CasADi.

Pinocchio's own CasADi bindings are not in the PyPI wheel, so the recursive Newton-Euler
algorithm is written here on CasADi ``SX`` from the model tree (joint placements, joint axes,
link inertias, armature). Spatial vectors follow Pinocchio: motion ``(linear, angular)``, force
``(force, torque)``, each expressed in the joint's own frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from splinemotion.errors import UserError

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def joint_axis(joint: pin.JointModel) -> tuple[str, np.ndarray]:
    """("revolute" | "prismatic", unit axis in the joint frame) for a 1-dof joint."""
    short = joint.shortname()
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return "revolute", np.array(_AXES[short[-1]])
    if short in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "prismatic", np.array(_AXES[short[-1]])
    if short == "JointModelRevoluteUnaligned":
        return "revolute", np.array(joint.extract().axis).ravel()
    if short == "JointModelPrismaticUnaligned":
        return "prismatic", np.array(joint.extract().axis).ravel()
    raise UserError(f"joint type {short} is not supported by the symbolic dynamics "
                    "(revolute and prismatic 1-dof joints are)")


def _rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues' formula: rotation by ``angle`` about the unit ``axis``."""
    k = ca.DM(axis)
    kx = ca.skew(k)
    return ca.DM.eye(3) + ca.sin(angle) * kx + (1.0 - ca.cos(angle)) * (kx @ kx)


#: A CasADi matrix, symbolic or numeric (SX and DM mix in the same products).
Matrix = Any


def _joint_transforms(model: pin.Model, q: ca.SX) -> list[tuple[Matrix, Matrix, Matrix]]:
    """(R, p, S) per joint: placement of joint i in its parent joint frame and motion subspace
    (index 0, the universe, holds identities)."""
    out: list[tuple[Matrix, Matrix, Matrix]] = [(ca.DM.eye(3), ca.DM.zeros(3), ca.DM.zeros(6))]
    for i in range(1, model.njoints):
        joint = model.joints[i]
        kind, axis = joint_axis(joint)
        placement = model.jointPlacements[i]
        r0, p0 = ca.DM(placement.rotation), ca.DM(placement.translation)
        qi = q[joint.idx_q]
        rotation: Matrix
        translation: Matrix
        if kind == "revolute":
            rotation, translation = r0 @ _rotation(axis, qi), p0
            subspace = ca.vertcat(ca.DM.zeros(3), ca.DM(axis))
        else:
            rotation, translation = r0, p0 + r0 @ ca.DM(axis) * qi
            subspace = ca.vertcat(ca.DM(axis), ca.DM.zeros(3))
        out.append((rotation, translation, subspace))
    return out


def _motion_to_child(rotation, translation, motion):
    """Express a parent-frame motion vector in the child frame (Ad of the inverse placement)."""
    v, w = motion[:3], motion[3:]
    return ca.vertcat(rotation.T @ (v - ca.cross(translation, w)), rotation.T @ w)


def _force_to_parent(rotation, translation, force):
    """Express a child-frame force in the parent frame (dual adjoint of the placement)."""
    f, n = rotation @ force[:3], rotation @ force[3:]
    return ca.vertcat(f, n + ca.cross(translation, f))


def _cross_motion(v, m):
    return ca.vertcat(ca.cross(v[3:], m[:3]) + ca.cross(v[:3], m[3:]), ca.cross(v[3:], m[3:]))


def _cross_force(v, f):
    return ca.vertcat(ca.cross(v[3:], f[:3]), ca.cross(v[3:], f[3:]) + ca.cross(v[:3], f[:3]))


def _inertia_times(inertia: pin.Inertia, motion):
    """Spatial inertia (mass, lever c, rotational inertia at the CoM) times a motion vector."""
    c = ca.DM(inertia.lever)
    linear = inertia.mass * (motion[:3] - ca.cross(c, motion[3:]))
    return ca.vertcat(linear, ca.DM(inertia.inertia) @ motion[3:] + ca.cross(c, linear))


def _check_fixed_base(model: pin.Model) -> None:
    if model.nq != model.nv:
        raise UserError("symbolic dynamics needs a fixed-base model with 1-dof joints "
                        f"(nq == nv), got nq={model.nq}, nv={model.nv}")


def inverse_dynamics(model: pin.Model) -> ca.Function:
    """``tau(q, qd, qdd)``: eq. (6) = RNEA (M qdd + C(q, qd) + G) + armature * qdd."""
    _check_fixed_base(model)
    q, v, a = (ca.SX.sym(n, model.nv) for n in ("q", "qd", "qdd"))
    transforms = _joint_transforms(model, q)
    gravity = np.array(model.gravity.linear)
    velocity = [ca.SX.zeros(6)]
    acceleration = [ca.vertcat(ca.DM(-gravity), ca.DM.zeros(3))]
    force: list[Matrix] = [ca.SX.zeros(6)]  # (the universe's: unused)
    for i in range(1, model.njoints):
        rotation, translation, subspace = transforms[i]
        parent, idx = model.parents[i], model.joints[i].idx_v
        vj = subspace * v[idx]
        vi = _motion_to_child(rotation, translation, velocity[parent]) + vj
        ai = (_motion_to_child(rotation, translation, acceleration[parent])
              + subspace * a[idx] + _cross_motion(vi, vj))
        inertia = model.inertias[i]
        velocity.append(vi)
        acceleration.append(ai)
        force.append(_inertia_times(inertia, ai) + _cross_force(vi, _inertia_times(inertia, vi)))
    tau: list[Matrix] = [ca.SX(0)] * model.nv
    for i in range(model.njoints - 1, 0, -1):
        rotation, translation, subspace = transforms[i]
        idx = model.joints[i].idx_v
        tau[idx] = ca.dot(subspace, force[i]) + model.armature[idx] * a[idx]
        parent = model.parents[i]
        if parent > 0:
            force[parent] = force[parent] + _force_to_parent(rotation, translation, force[i])
    return ca.Function("inverse_dynamics", [q, v, a], [ca.vertcat(*tau)],
                       ["q", "qd", "qdd"], ["tau"])


def frame_placements(model: pin.Model, frames: Sequence[str]) -> ca.Function:
    """Forward kinematics ``q -> (positions (3, F), rotations (3, 3F))`` of named frames in the
    world (base) frame, rotations side by side in the order of ``frames``."""
    _check_fixed_base(model)
    for name in frames:
        if not model.existFrame(name):
            raise UserError(f"model has no frame {name!r}")
    q = ca.SX.sym("q", model.nq)
    transforms = _joint_transforms(model, q)
    world = [(ca.DM.eye(3), ca.DM.zeros(3))]
    for i in range(1, model.njoints):
        rotation, translation, _ = transforms[i]
        parent_r, parent_p = world[model.parents[i]]
        world.append((parent_r @ rotation, parent_p + parent_r @ translation))
    positions, rotations = [], []
    for name in frames:
        frame = model.frames[model.getFrameId(name)]
        joint_r, joint_p = world[frame.parentJoint]
        positions.append(joint_p + joint_r @ ca.DM(frame.placement.translation))
        rotations.append(joint_r @ ca.DM(frame.placement.rotation))
    return ca.Function("frame_placements", [q], [ca.horzcat(*positions), ca.horzcat(*rotations)],
                       ["q"], ["positions", "rotations"])
