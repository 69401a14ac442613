"""Robot loading from example-robot-data: joints, locking, limits, armature."""

import numpy as np
import pinocchio as pin
import pytest

from splinemotion.errors import UserError
from splinemotion.robot import (
    BUILT_IN_ROBOTS,
    load_robot,
    load_spec,
    looser_than_urdf,
    robots_directory,
)


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_default_upper_body(name):
    robot = load_robot(name)
    spec = load_spec(name)
    assert sorted(robot.joint_names) == sorted(spec.upper_body)
    assert robot.model.nv == robot.n_joints == len(spec.upper_body)
    # reduced model dofs are in joint_names order
    assert [robot.model.names[i] for i in range(1, robot.model.njoints)] == robot.joint_names
    assert len(robot.locked_joint_names) + robot.n_joints == robot.full_model.nv
    for frame in (spec.torso_frame, spec.head_frame, *(f for a in spec.arms
                                                       for f in (a.shoulder, a.elbow, a.wrist,
                                                                 a.hand))):
        if frame is not None:
            robot.frame_id(frame)


def test_talos_limits_come_from_the_urdf():
    robot = load_robot("talos")
    j = robot.joint_names.index("arm_left_4_joint")
    assert robot.position_lower[j] == pytest.approx(-2.356, abs=1e-3)
    assert robot.position_upper[j] == pytest.approx(0.0)
    assert robot.velocity_limit[j] == pytest.approx(4.58)
    assert robot.torque_limit[j] == pytest.approx(17.86)
    # rotor inertia 1e-5 kg m^2 with gear ratio 100 in talos.srdf
    assert robot.armature[j] == pytest.approx(0.1)


def test_talos_shoulder_limits_keep_its_meshes_apart():
    """At the ends of the URDF's arm_*_1_joint range the shoulder mesh (arm_*_2_link)
    intersects torso_2_link's (coal, exact mesh test); at the default limits, over
    arm_*_2_joint's whole range, the convex hulls stay >= 1.5 mm apart."""
    from splinemotion.mesh_check import _convex_hulls, collision_model

    robot = load_robot("talos")
    geom, _ = collision_model(robot)
    hulls = _convex_hulls(geom)
    data, mesh_data, hull_data = (robot.model.createData(), pin.GeometryData(geom),
                                  pin.GeometryData(hulls))
    objects = geom.geometryObjects
    names = [{objects[p.first].name, objects[p.second].name} for p in geom.collisionPairs]
    urdf = robot.full_model
    for side in ("left", "right"):
        pair = names.index({"torso_2_link_0", f"arm_{side}_2_link_0"})
        first, second = (robot.joint_names.index(f"arm_{side}_{k}_joint") for k in (1, 2))
        full = urdf.joints[urdf.getJointId(f"arm_{side}_1_joint")].idx_q
        for ours, theirs in ((robot.position_lower[first], urdf.lowerPositionLimit[full]),
                             (robot.position_upper[first], urdf.upperPositionLimit[full])):
            angles = np.linspace(robot.position_lower[second], robot.position_upper[second],
                                 15)
            q = np.zeros((len(angles), robot.n_joints))
            q[:, second] = angles
            q[:, first] = theirs
            touching = False
            for qn in q:
                pin.updateGeometryPlacements(robot.model, data, geom, mesh_data, qn)
                touching |= pin.computeCollision(geom, mesh_data, pair)
            assert touching, (side, theirs)
            q[:, first] = ours
            for qn in q:
                pin.computeDistances(robot.model, data, hulls, hull_data, qn)
                assert hull_data.distanceResults[pair].min_distance >= 1.5e-3, (side, ours)


def test_locked_joints_hold_the_half_sitting_posture():
    robot = load_robot("talos")
    model = robot.full_model
    pin.loadReferenceConfigurations(model, str(robots_directory() / load_spec("talos").srdf))
    half = model.referenceConfigurations["half_sitting"]
    knee = robot.locked_joint_names.index("leg_left_4_joint")
    assert robot.locked_joint_values[knee] == pytest.approx(half[model.joints[
        model.getJointId("leg_left_4_joint")].idx_q])
    # the reduced model's kinematics equal the full model's at the reference posture
    q = np.random.default_rng(0).uniform(-0.5, 0.5, robot.n_joints)
    full_q = robot.full_configuration(q)
    data_full = model.createData()
    pin.framesForwardKinematics(model, data_full, full_q)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    fid = "gripper_left_base_link"
    assert np.allclose(robot.data.oMf[robot.model.getFrameId(fid)].translation,
                       data_full.oMf[model.getFrameId(fid)].translation, atol=1e-12)


def test_overrides_and_scales():
    base = load_robot("talos")
    robot = load_robot("talos", overrides={"head_1_joint": {"velocity": 0.5, "armature": 0.2}},
                       velocity_scale=0.8, torque_scale=0.5)
    j = robot.joint_names.index("head_1_joint")
    assert robot.velocity_limit[j] == pytest.approx(0.4)
    assert robot.armature[j] == pytest.approx(0.2)
    assert np.allclose(robot.torque_limit, 0.5 * base.torque_limit)


@pytest.mark.parametrize("kwargs, field", [
    (dict(velocity_scale=1.2), "velocity"),
    (dict(torque_scale=1.0001), "effort"),
    (dict(overrides={"head_1_joint": {"upper": 3.0}}), "upper"),
    (dict(overrides={"head_1_joint": {"lower": -3.0}}), "lower"),
    (dict(overrides={"arm_left_4_joint": {"effort": 1e4}}), "effort"),
    (dict(overrides={"head_1_joint": {"armature": 0.0}}), "armature"),
])
def test_limits_looser_than_the_urdf_are_refused_unless_allowed(kwargs, field):
    with pytest.raises(UserError, match=f"{field} .* is looser than the URDF's"):
        load_robot("talos", **kwargs)
    robot = load_robot("talos", allow_looser=True, **kwargs)
    assert robot.allow_looser
    assert any(f" {field} " in line for line in looser_than_urdf(robot))


def test_urdf_limits_read_the_urdf_itself():
    robot = load_robot("talos")  # arm_left_1's default stops 2 mm short of the URDF's
    urdf = robot.urdf  # the URDF's own, beside the limits the run enforces
    j = robot.joint_names.index("arm_left_1_joint")
    model = pin.buildModelFromUrdf(str(robots_directory() / robot.spec.urdf))
    k = model.joints[model.getJointId("arm_left_1_joint")].idx_q
    assert urdf["lower"][j] == model.lowerPositionLimit[k] < robot.position_lower[j]
    assert urdf["effort"][j] == model.effortLimit[k] == robot.torque_limit[j]
    assert looser_than_urdf(robot) == []


def test_custom_joint_subset_any_order():
    robot = load_robot("g1", joints=["left_elbow_joint", "waist_yaw_joint"])
    assert robot.joint_names == ["waist_yaw_joint", "left_elbow_joint"]


@pytest.mark.parametrize("kwargs, message", [
    (dict(name="atlas"), "unknown robot 'atlas'; allowed: g1, romeo, talos or a robot spec"),
    (dict(name="talos", joints=["arm_left_9_joint"]), "unknown joint 'arm_left_9_joint'"),
    (dict(name="talos", overrides={"nope": {"velocity": 1}}), "unknown joint in limit overrides"),
    (dict(name="talos", overrides={"head_1_joint": {"speed": 1}}), "unknown limit field"),
    (dict(name="talos", torque_scale=0), "torque_scale must be a finite number > 0"),
    (dict(name="talos", overrides={"head_1_joint": {"lower": 2}}), "lower limit 2.0 is above"),
])
def test_bad_input_names_what_is_allowed(kwargs, message):
    name = kwargs.pop("name")
    with pytest.raises(UserError, match=message.replace("(", r"\(")):
        load_robot(name, **kwargs)


def spec_file(folder, name="my_talos", **changes):
    """Talos' bundled spec as the user's own file: its URDF and SRDF copied beside it (the
    meshes found through package_dirs), the name changed."""
    import shutil

    import yaml

    from splinemotion.robot import robot_spec_path

    content = yaml.safe_load(robot_spec_path("talos").read_text())
    content.pop("files")
    for key, target in (("urdf", "urdf/talos.urdf"), ("srdf", "srdf/talos.srdf")):
        (folder / target).parent.mkdir(exist_ok=True)
        shutil.copy(robots_directory() / content[key], folder / target)
        content[key] = target
    content.update(name=name, package_dirs=[str(robots_directory().parent.parent)], **changes)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(content))
    return path


def test_a_spec_file_is_the_same_robot_as_the_bundled_spec(tmp_path):
    """One code path: Talos from a spec file of the user's has the bundled one's model,
    limits (its limit defaults too), posture and meshes."""
    mine, bundled = load_robot(str(spec_file(tmp_path))), load_robot("talos")
    assert mine.spec.name == "my_talos" and mine.spec.source == str(tmp_path / "my_talos.yaml")
    assert mine.joint_names == bundled.joint_names
    for key in ("position_lower", "position_upper", "velocity_limit", "torque_limit",
                "armature", "locked_joint_values"):
        np.testing.assert_array_equal(getattr(mine, key), getattr(bundled, key))
    q = np.random.default_rng(1).uniform(mine.position_lower, mine.position_upper)
    np.testing.assert_allclose(pin.rnea(mine.model, mine.data, q, q, q),
                               pin.rnea(bundled.model, bundled.data, q, q, q), atol=1e-12)
    assert len(mine.geometry(pin.GeometryType.COLLISION).geometryObjects) == len(
        bundled.geometry(pin.GeometryType.COLLISION).geometryObjects)


@pytest.mark.parametrize("changes, message", [
    (dict(urdf="nowhere.urdf"), r"my_talos.yaml: urdf: .*nowhere.urdf: no such file"),
    (dict(arms={"left": {}}), "my_talos.yaml: arms must map left and right"),
    (dict(upper_body="torso_1_joint"), "upper_body must be a list of joint names"),
    (dict(colour="red"), "unknown key 'colour'; allowed: name, files, urdf"),
    (dict(name="talos"), "name 'talos' is a bundled robot's"),
    (dict(upper_body=["torso_1_joint", "no_joint"]), "unknown joint 'no_joint' for robot"),
    (dict(torso_frame="no_frame"), "robot 'my_talos' has no frame 'no_frame'"),
])
def test_spec_errors_name_the_key(tmp_path, changes, message):
    from splinemotion.bvh import load_clip
    from splinemotion.retarget import retarget

    name = changes.pop("name", "my_talos")
    path = spec_file(tmp_path, "my_talos", **changes)
    if name != "my_talos":
        path.write_text(path.read_text().replace("name: my_talos", f"name: {name}"))
    with pytest.raises(UserError, match=message):
        retarget(load_clip(None, 0.0, 0.1), load_robot(str(path)), mode="raw")


def test_base_axes_are_checked(tmp_path):
    path = spec_file(tmp_path, base_axes={"forward": "x", "up": "x"})
    with pytest.raises(UserError, match="base_axes must give forward and up, two different"):
        load_robot(str(path))
    assert load_robot(str(spec_file(tmp_path, "other", base_axes={"forward": "-x", "up": "z"}))
                      ).spec.base_axes == ("-x", "z")
