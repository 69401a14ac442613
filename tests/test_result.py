"""The trajectory.npz contract: round trip, no pickles, atomic writes, clear errors."""

import numpy as np
import pytest

from conftest import robot
from splinemotion import result as result_module
from splinemotion.bspline import Spline
from splinemotion.errors import UserError
from splinemotion.result import REQUIRED, Result


def make_result(name="talos", hands=True):
    r = robot(name)
    rng = np.random.default_rng(0)
    spline = Spline(rng.normal(0, 0.1, (12, r.n_joints)), 0.05, 0.25)
    t = np.linspace(0.25, spline.end_time, 40)
    return Result.from_robot(r, spline, t, spline.evaluate(t),
                             ["a", "b"] if hands else None,
                             rng.normal(size=(40, 2, 3)) if hands else None)


def test_round_trip_without_pickles(tmp_path):
    original = make_result()
    original.save(tmp_path / "trajectory.npz")
    with np.load(tmp_path / "trajectory.npz", allow_pickle=False) as archive:
        assert set(REQUIRED) <= set(archive.files)
        assert archive["control_points"].shape == (12, 18)
        assert archive["joint_names"].dtype.kind == "U"
    back = Result.load(tmp_path / "trajectory.npz")
    assert back.robot == "talos" and back.joint_names == original.joint_names
    assert np.array_equal(back.spline.control_points, original.spline.control_points)
    assert back.spline.knot_period == 0.05 and back.spline.start_time == 0.25
    assert np.array_equal(back.torque_limit, original.torque_limit)
    assert np.array_equal(back.reference_hand_positions, original.reference_hand_positions)
    assert back.locked_joint_names == original.locked_joint_names


def test_without_hand_positions(tmp_path):
    make_result(hands=False).save(tmp_path / "t.npz")
    assert Result.load(tmp_path / "t.npz").reference_hand_positions is None


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    def broken(handle, **arrays):
        handle.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(result_module.np, "savez", broken)
    with pytest.raises(RuntimeError):
        make_result().save(tmp_path / "trajectory.npz")
    assert list(tmp_path.iterdir()) == []


def test_overwrite_is_atomic(tmp_path):
    path = tmp_path / "trajectory.npz"
    make_result().save(path)
    make_result("g1").save(path)
    assert Result.load(path).robot == "g1"
    assert [p.name for p in tmp_path.iterdir()] == ["trajectory.npz"]


def test_bad_files_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        Result.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("not numpy")
    with pytest.raises(UserError, match="not a NumPy .npz archive"):
        Result.load(tmp_path / "junk.npz")
    good = make_result()
    np.savez(tmp_path / "partial.npz", robot="talos")
    with pytest.raises(UserError, match="missing field 'joint_names'"):
        Result.load(tmp_path / "partial.npz")
    good.torque_limit = good.torque_limit[:3]
    good.save(tmp_path / "shape.npz")
    with pytest.raises(UserError, match=r"torque_limit has shape \(3,\), expected \(18,\)"):
        Result.load(tmp_path / "shape.npz")


def test_the_performer_skeleton_round_trips_and_must_form_a_tree(tmp_path):
    original = make_result()
    rng = np.random.default_rng(1)
    original.performer_points = rng.normal(size=(40, 4, 3))
    original.performer_parents = np.array([-1, 0, 1, 1])
    original.save(tmp_path / "t.npz")
    back = Result.load(tmp_path / "t.npz")
    assert np.array_equal(back.performer_points, original.performer_points)
    assert np.array_equal(back.performer_parents, original.performer_parents)
    arrays = dict(np.load(tmp_path / "t.npz"))
    for change, message in (
            (dict(performer_parents=np.array([-1, 0, 2, 1])), "index of another joint"),
            (dict(performer_parents=np.array([-1, 0, 1, 4])), "index of another joint"),
            (dict(performer_parents=np.array([-1.0, 0, 1, 1])), "list of joint indices"),
            (dict(performer_points=np.zeros((39, 4, 3))), r"expected \(40, 4, 3\)"),
            (dict(performer_points=np.full((40, 4, 3), np.nan)), "non-finite"),
            (dict(performer_parents=None), "come together")):
        broken = {k: v for k, v in (arrays | change).items() if v is not None}
        np.savez(tmp_path / "bad.npz", **broken)
        with pytest.raises(UserError, match=message):
            Result.load(tmp_path / "bad.npz")
