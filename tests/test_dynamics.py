"""Symbolic CasADi dynamics and kinematics against Pinocchio's numeric algorithms."""

import numpy as np
import pinocchio as pin
import pytest

from splinemotion.dynamics import frame_placements, inverse_dynamics
from splinemotion.robot import BUILT_IN_ROBOTS, _full_model, load_robot, load_spec


def _models():
    for name in BUILT_IN_ROBOTS:
        yield pytest.param(lambda n=name: load_robot(n).model, id=f"{name}-upper-body")
        # the full fixed-base trees: every joint type the bundled robots use
        # (romeo's fingers are RevoluteUnaligned)
        yield pytest.param(lambda n=name: _full_model(load_spec(n))[0], id=f"{name}-full")


MODELS = list(_models())


@pytest.mark.parametrize("make_model", MODELS)
def test_inverse_dynamics_matches_rnea(make_model):
    model = make_model().copy()
    rng = np.random.default_rng(7)
    model.armature = rng.uniform(0.0, 0.3, model.nv)
    data = model.createData()
    tau = inverse_dynamics(model)
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, model.nq)
        v, a = rng.normal(0, 2, model.nv), rng.normal(0, 5, model.nv)
        expected = pin.rnea(model, data, q, v, a)
        assert np.abs(np.array(tau(q, v, a)).ravel() - expected).max() <= 1e-9


def test_inverse_dynamics_pieces_are_gravity_mass_and_armature():
    model = load_robot("talos").model
    data = model.createData()
    tau = inverse_dynamics(model)
    q = np.random.default_rng(2).uniform(-1, 1, model.nv)
    zero = np.zeros(model.nv)
    assert np.allclose(np.array(tau(q, zero, zero)).ravel(),
                       pin.computeGeneralizedGravity(model, data, q), atol=1e-9)
    mass = pin.crba(model, data, q)
    mass = np.triu(mass) + np.triu(mass, 1).T
    e = np.eye(model.nv)[3]
    assert np.allclose(np.array(tau(q, zero, e)).ravel() - np.array(tau(q, zero, zero)).ravel(),
                       mass @ e, atol=1e-9)  # crba includes the armature on its diagonal
    assert mass[3, 3] > model.armature[3] > 0


@pytest.mark.parametrize("make_model", MODELS)
def test_frame_placements_match_forward_kinematics(make_model):
    model = make_model()
    data = model.createData()
    names = [f.name for f in model.frames][1:]
    fk = frame_placements(model, names)
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = rng.uniform(-1.5, 1.5, model.nq)
        pin.framesForwardKinematics(model, data, q)
        positions, rotations = (np.array(x) for x in fk(q))
        for k, name in enumerate(names):
            placement = data.oMf[model.getFrameId(name)]
            assert np.abs(positions[:, k] - placement.translation).max() <= 1e-9
            assert np.abs(rotations[:, 3 * k : 3 * k + 3] - placement.rotation).max() <= 1e-9


def pendulum(mass: float, length: float, inertia: float, armature: float) -> pin.Model:
    """One revolute joint about x, gravity along -z, a body hanging ``length`` below it with
    ``inertia`` (kg m^2) about its own centre and a rotor of ``armature`` (kg m^2)."""
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "swing")
    model.appendBodyToJoint(joint, pin.Inertia(mass, np.array([0.0, 0.0, -length]),
                                               np.diag([inertia, inertia, inertia])),
                            pin.SE3.Identity())
    model.armature[:] = armature
    return model


def test_armature_against_the_closed_form_pendulum():
    """tau = (I_c + m l^2 + I_a) qdd + m g l sin q, eq. (6) with the rotor inertia I_a: the
    project's CasADi dynamics and the verifier's torques (pinocchio.rnea) both give it."""
    from splinemotion.verify import torques

    m, length, inertia, rotor, g = 2.0, 0.3, 0.01, 0.05, 9.81
    model = pendulum(m, length, inertia, rotor)
    tau = inverse_dynamics(model)
    q = np.array([[0.0], [0.4], [-1.2], [2.5]])
    v = np.array([[0.0], [1.5], [-3.0], [0.7]])
    a = np.array([[1.0], [-2.0], [0.5], [4.0]])
    closed = (inertia + m * length**2 + rotor) * a[:, 0] + m * g * length * np.sin(q[:, 0])
    np.testing.assert_allclose(torques(model, q, v, a)[:, 0], closed, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([float(tau(qi, vi, ai)) for qi, vi, ai in zip(q, v, a)],
                               closed, rtol=1e-12, atol=1e-12)
    without = pendulum(m, length, inertia, 0.0)  # the rotor term is the armature's alone
    np.testing.assert_allclose(torques(model, q, v, a) - torques(without, q, v, a),
                               rotor * a, rtol=1e-12, atol=1e-12)
