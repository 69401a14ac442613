"""The capsule collision model: geometry, evaluation against Pinocchio FK, mesh-fitted defaults."""

import numpy as np
import pinocchio as pin
import pytest

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.collision import (
    CHAIN_WAIST,
    Capsule,
    CheckPoint,
    CollisionModel,
    Evaluator,
    default_model,
    segment_clearance,
)
from splinemotion.errors import UserError
from splinemotion.filtering import FilterSettings, filter_motion
from splinemotion.mesh_check import arm_roots, collision_model, subtree
from splinemotion.robot import BUILT_IN_ROBOTS


def test_segment_distance_matches_brute_force():
    rng = np.random.default_rng(0)
    p, a, b = rng.normal(size=(3, 200, 3))
    s = np.linspace(0, 1, 20001)
    brute = np.linalg.norm(p[:, None] - (a[:, None] + s[None, :, None] * (b - a)[:, None]),
                           axis=2).min(axis=1)
    assert np.allclose(segment_clearance(p, a, b), brute, atol=1e-6)


def test_evaluator_matches_forward_kinematics():
    r = robot("talos")
    model = CollisionModel(
        (CheckPoint("head", "head_2_link", (0.02, 0.0, 0.1), 0.1),),
        (Capsule("fore", "left", "arm_left_4_link", (0, 0, 0), "arm_left_7_link",
                 (0, 0, 0.01), 0.05),), ((0, 0),))
    q = np.random.default_rng(1).uniform(r.position_lower, r.position_upper, (5, r.n_joints))
    clear = Evaluator(r, model).clearances(q)
    for n, qn in enumerate(q):
        pin.framesForwardKinematics(r.model, r.data, qn)
        head = r.data.oMf[r.frame_id("head_2_link")].act(np.array([0.02, 0.0, 0.1]))
        a = r.data.oMf[r.frame_id("arm_left_4_link")].translation
        b = r.data.oMf[r.frame_id("arm_left_7_link")].act(np.array([0, 0, 0.01]))
        s = np.clip((head - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        expected = np.linalg.norm(head - (a + s * (b - a))) - 0.15
        assert clear[n, 0] == pytest.approx(expected, abs=1e-12)


def test_default_model_clearances_match_forward_kinematics():
    """Every point / capsule pair of the default Talos model (all pairs, and a subset asked
    for by index) against the distances computed from Pinocchio's frame placements."""
    r = robot("talos")
    model = default_model("talos")
    evaluator = Evaluator(r, model)
    q = np.random.default_rng(2).uniform(r.position_lower, r.position_upper, (3, r.n_joints))
    clear = evaluator.clearances(q)
    subset = np.arange(5, len(model.pairs), 41)
    np.testing.assert_allclose(evaluator.clearances(q, subset), clear[:, subset], atol=1e-15)
    for n, qn in enumerate(q):
        pin.framesForwardKinematics(r.model, r.data, qn)

        def world(frame, offset):
            return r.data.oMf[r.frame_id(frame)].act(np.array(offset))

        for k in subset:
            point, capsule = model.points[model.pairs[k][0]], model.capsules[model.pairs[k][1]]
            p = world(point.frame, point.offset)
            a, b = world(capsule.frame_a, capsule.offset_a), world(capsule.frame_b,
                                                                   capsule.offset_b)
            s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            expected = np.linalg.norm(p - (a + s * (b - a))) - point.radius - capsule.radius
            assert clear[n, k] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_close_pairs_find_every_sample_below(name):
    """The pruned search returns exactly the (sample, pair) entries the full 1 kHz
    evaluation finds below each threshold, on the unclipped B-spline of a real clip (faster
    than any limit allows), and the lever bound it prunes with holds between the samples."""
    r = robot(name)
    evaluator = Evaluator(r, default_model(name))
    motion = excerpt_motion(name, 2.0)
    spline = bspline.decompose_redundant(motion.times, motion.angles, 20.0)
    at = np.linspace(spline.start_time, spline.end_time, 2001)
    q, qd, qdd = (spline.evaluate(at, d) for d in range(3))
    clear = evaluator.clearances(q)
    rate = np.abs(np.diff(clear, axis=0)) / np.diff(at)[:, None]
    bound = np.maximum(np.abs(qd[1:]), np.abs(qd[:-1])) @ evaluator.pair_lever.T
    assert (rate <= bound + 1e-9).all()
    for below, stride in ((0.0, 10), (0.02, 50), (0.1, 50)):
        samples, pairs, values = evaluator.close_pairs(q, qd, qdd, at[1] - at[0], below,
                                                       stride)
        rows, cols = np.nonzero(clear < below)
        coarse = clear[::stride] < below  # entries below between two measured samples above
        before = rows // stride
        after = np.minimum(before + 1, len(coarse) - 1)
        dips = ~coarse[before, cols] & ~coarse[after, cols]
        assert len(rows) < clear.size and (below == 0.0 or dips.any())
        np.testing.assert_array_equal(samples, rows)
        np.testing.assert_array_equal(pairs, cols)
        np.testing.assert_allclose(values, clear[rows, cols], atol=1e-15)


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_default_capsules_cover_the_arm_meshes(name):
    """At rest, most mesh vertices of each arm (all but the shoulder housing) lie inside one
    of that arm's capsules."""
    r = robot(name)
    model = default_model(name)
    assert len(model.capsules) == 6 and len(model.pairs) > 50
    geom, _ = collision_model(r)
    data = r.model.createData()
    q = np.zeros(r.n_joints)
    pin.framesForwardKinematics(r.model, data, q)
    evaluator = Evaluator(r, model)
    bodies = evaluator.bodies(q[None])
    ends = list(zip(bodies.a[0], bodies.b[0]))
    for root, side in zip(arm_roots(r), ("left", "right")):
        joints = subtree(r.model, root)
        vertices = np.vstack([
            np.array(o.geometry.vertices()) @ (data.oMi[o.parentJoint] * o.placement).rotation.T
            + (data.oMi[o.parentJoint] * o.placement).translation
            for o in geom.geometryObjects
            if o.parentJoint in joints and hasattr(o.geometry, "vertices")])
        inside = np.zeros(len(vertices), dtype=bool)
        for (a, b), capsule in zip(ends, model.capsules):
            if capsule.side == side:
                inside |= segment_clearance(vertices, a, b) <= capsule.radius + 1e-9
        assert inside.mean() > 0.75, (side, inside.mean())
    # arm-vs-arm: points of one arm are checked against the other arm's capsules only
    # (G1's hip points are named left_/right_ too: they are body points, checked against
    # both arms)
    for i, j in model.pairs:
        point, capsule = model.points[i], model.capsules[j]
        assert not point.name.startswith((f"{capsule.side}_forearm_", f"{capsule.side}_hand_"))
    if name == "g1":
        assert any(model.points[i].name.startswith("left_hip")
                   and model.capsules[j].side == "left" for i, j in model.pairs)


def test_the_upper_arm_capsule_does_not_hold_a_clear_arm_out():
    """G1's upper arm raised sideways (shoulder roll) until the verifier's meshes (coal) of
    torso and upper arm are 7 cm apart: the capsule model clears it too. (With the capsule
    started a quarter down the arm, inside the shoulder links, it overlapped the torso's
    spheres there by 0.4 cm and by 5 cm with the arm hanging: the feasible reference then held
    G1's arms 60 degrees from the performer's.)"""
    r = robot("g1")
    model = default_model("g1")
    geom, _ = collision_model(r)
    data, geometry_data = r.model.createData(), pin.GeometryData(geom)
    objects = geom.geometryObjects
    pair = next(k for k, p in enumerate(geom.collisionPairs)
                if {objects[p.first].name, objects[p.second].name}
                == {"torso_link_0", "left_shoulder_yaw_link_0"})
    upper = [k for k, (i, j) in enumerate(model.pairs)
             if model.capsules[j].name == "left_upper_arm"
             and not model.points[i].name.startswith(("left_", "right_"))]
    roll = r.joint_names.index("left_shoulder_roll_joint")
    evaluator = Evaluator(r, model)
    for angle in np.arange(0.0, r.position_upper[roll], 0.05):
        q = np.zeros(r.n_joints)
        q[roll] = angle
        pin.updateGeometryPlacements(r.model, data, geom, geometry_data, q)
        if pin.computeDistance(geom, geometry_data, pair).min_distance >= 0.07:
            break
    else:
        pytest.fail("the meshes never came 7 cm apart")
    assert angle < 1.0
    assert evaluator.clearances(q[None])[0, upper].min() >= 0.0


def test_arm_chains_stand_for_their_capsules():
    """Against the other arm's capsules, the chain of check points along a Talos forearm or
    hand (each one rigid body) is at most CHAIN_WAIST less conservative than the capsule
    itself: in random postures where the two capsules are 0-5 cm apart, the chain's least
    clearance <= the capsule-capsule clearance (brute force along the segment) +
    CHAIN_WAIST. Its two end points alone (the previous model) miss by 3 cm here."""
    r = robot("talos")
    model = default_model("talos")
    evaluator = Evaluator(r, model)
    q = np.random.default_rng(3).uniform(r.position_lower, r.position_upper, (400, r.n_joints))
    bodies = evaluator.bodies(q)
    clear = evaluator.clearances(q)
    capsule_index = {c.name: j for j, c in enumerate(model.capsules)}
    worst = -np.inf
    for side, other in (("left", "right"), ("right", "left")):
        for part in ("forearm", "hand"):
            mine = capsule_index[f"{side}_{part}"]
            for target in ("upper_arm", "forearm", "hand"):
                theirs = capsule_index[f"{other}_{target}"]
                pairs = [k for k, (i, j) in enumerate(model.pairs) if j == theirs
                         and model.points[i].name.startswith(f"{side}_{part}_")]
                if not pairs:
                    continue
                chain = clear[:, pairs].min(axis=1)
                s = np.linspace(0, 1, 10001)[:, None, None]
                a, b = bodies.a[:, mine], bodies.b[:, mine]
                gap = segment_clearance(a + s * (b - a), bodies.a[:, theirs],
                                        bodies.b[:, theirs]).min(axis=0)
                exact = gap - model.capsules[mine].radius - model.capsules[theirs].radius
                near = (exact >= 0) & (exact < 0.05)
                worst = max(worst, float((chain - exact)[near].max(initial=-np.inf)))
    assert worst <= CHAIN_WAIST + 1e-4, worst


def _sweep_past(radius: float, offset: float):
    """A check point fixed beside Talos (in ``base_link``, which no controlled joint moves)
    at ``offset`` m from where the left forearm's axis passes at u = 1/4 of a segment in
    which arm_left_1 turns 2.4 rad at constant speed; the point's ``radius`` m. Returns the
    evaluator of that one pair, the segment's control points (1, 4, J) and its clearance at
    4097 parameters (the oracle)."""
    r = robot("talos")
    forearm = next(c for c in default_model("talos").capsules if c.name == "left_forearm")
    q0 = np.zeros(r.n_joints)  # the arm raised sideways, the elbow bent
    q0[[r.joint_names.index(f"arm_left_{k}_joint") for k in (2, 4)]] = 0.5, -1.0
    joint = r.joint_names.index("arm_left_1_joint")
    step = np.zeros(r.n_joints)
    step[joint] = 2.4
    points = q0 + np.arange(-1.25, 2.0)[:, None] * step  # q(u) = q0 + (u - 1/4) step
    probe = Evaluator(r, CollisionModel((CheckPoint("probe", "base_link", (0, 0, 0), 0.0),),
                                        (forearm,), ((0, 0),)))
    bodies = probe.bodies(q0[None])
    axis = bodies.b[0, 0] - bodies.a[0, 0]
    sideways = np.cross(axis, np.cross(axis, [0.0, 0.0, 1.0]))
    where = 0.5 * (bodies.a[0, 0] + bodies.b[0, 0]) + offset * sideways / np.linalg.norm(
        sideways)
    base = r.data.oMf[r.model.getFrameId("base_link")]
    pin.forwardKinematics(r.model, r.data, q0)
    pin.updateFramePlacements(r.model, r.data)
    local = tuple(base.actInv(where))
    evaluator = Evaluator(r, CollisionModel((CheckPoint("probe", "base_link", local, radius),),
                                            (forearm,), ((0, 0),)))
    dense = evaluator.clearances(bspline.basis_weights(np.linspace(0, 1, 4097)) @ points)
    return evaluator, points[None], dense[:, 0]


def test_segment_floor_finds_a_dip_between_samples():
    """The forearm sweeps through the point at u = 1/4 and is clear at u = 0, 1/2 and 1 (the
    stream's old checks): the floor is negative, an actual clearance of the curve."""
    evaluator, segment, dense = _sweep_past(0.01, 0.0)
    coarse = evaluator.clearances(bspline.basis_weights(np.array([0.0, 0.5, 1.0]))
                                  @ segment[0])
    assert coarse.min() > 0.0 and dense.min() < -0.05
    floor, certified = evaluator.segment_floor(segment, 0.05, np.array([0]))
    assert certified and dense.min() <= floor < 0.0
    assert np.abs(dense - floor).min() < 1e-12  # measured on the curve


@pytest.mark.parametrize("margin", [0.002, 0.01, 0.1])
def test_segment_floor_certifies_a_near_miss(margin):
    """The same sweep (48 rad/s) passing ``margin`` m outside the point, the closest approach
    between the samples at 0 and 1/2: certified clear for all t once the halvings reach the
    resolution the margin needs (the floor then the least clearance sampled, on the curve);
    before that an uncertified negative bound below the curve's least clearance."""
    _, _, reach = _sweep_past(0.0, 0.15)
    evaluator, segment, dense = _sweep_past(reach.min() - margin, 0.15)
    np.testing.assert_allclose(dense.min(), margin, atol=1e-12)
    for splits in (1, 3, 6, 8):
        floor, certified = evaluator.segment_floor(segment, 0.05, np.array([0]), splits)
        if certified:
            assert dense.min() - 1e-12 <= floor < margin + 1e-3
            assert np.abs(dense - floor).min() < 1e-12
        else:
            assert floor < 0.0 and floor <= dense.min()
        assert certified == (splits >= {0.002: 8, 0.01: 6, 0.1: 3}[margin])


def test_segment_floor_is_a_bound_on_real_curves():
    """Every segment of the filtered curve of a real clip blended towards its raw IK curve
    (near contact): certified and >= 0 only where the dense (513 per segment) check is clear,
    uncertified floors below its least clearance, negative floors on the curve."""
    name = "g1"
    r, model = robot(name), default_model(name)
    evaluator = Evaluator(r, model)
    motion = excerpt_motion(name, 2.0)
    raw = bspline.decompose_redundant(motion.times, motion.angles, 20.0)
    # the reference itself swept: near contact (a preview keeps its margin from the capsules)
    filtered, _ = filter_motion(motion.times, motion.angles, r, model,
                                FilterSettings(preview=False))
    outcomes = set()
    for blend in np.linspace(0.0, 0.04, 5):
        p = filtered.control_points + blend * (raw.control_points - filtered.control_points)
        for k in range(len(p) - 3):
            floor, certified = evaluator.segment_floor(p[None, k : k + 4], raw.knot_period,
                                                       np.arange(len(evaluator.critical)))
            dense = evaluator.clearances(bspline.basis_weights(np.linspace(0, 1, 513))
                                         @ p[k : k + 4]).min()
            if certified and floor >= 0:
                assert dense >= 0
            elif certified:
                assert dense <= floor
            else:
                assert floor <= dense
            outcomes.add((certified, bool(floor >= 0)))
    assert (True, True) in outcomes and len(outcomes) >= 2


def test_round_trip_and_errors():
    model = default_model("g1")
    back = CollisionModel.from_dict(model.to_dict())
    assert back == model
    content = model.to_dict()
    content["pairs"].append(["nope", "left_hand"])
    with pytest.raises(UserError, match=r"collision.pairs: \['nope', 'left_hand'\] must be"):
        CollisionModel.from_dict(content)
    bad = {"points": [{"name": "x", "frame": "f"}], "capsules": [], "pairs": []}
    with pytest.raises(UserError, match="missing 'radius'"):
        CollisionModel.from_dict(bad)
    model = CollisionModel((CheckPoint("x", "no_such_frame", (0, 0, 0), 0.1),), (), ())
    with pytest.raises(UserError, match="'x' uses frame 'no_such_frame'"):
        model.check_frames(robot("g1"))


def test_entry_clearances_are_the_pair_clearances_at_those_entries():
    """Clearances of chosen (posture, pair) entries equal the full (postures x pairs)
    matrix's at those entries, on postures of a real clip."""
    r, model = robot("g1"), default_model("g1")
    evaluator = Evaluator(r, model)
    q = excerpt_motion("g1", 1.0).angles[::10]
    bodies = evaluator.bodies(q)
    full = evaluator.pair_clearances(bodies)
    rng = np.random.default_rng(3)
    postures = rng.integers(0, len(q), 500)
    pairs = rng.integers(0, full.shape[1], 500)
    assert np.allclose(evaluator.entry_clearances(bodies, postures, pairs),
                       full[postures, pairs], rtol=0, atol=1e-12)
