"""Self-collision model of Section 2.3: check points on the body against capsules along the arms.

A *check point* is a point fixed in a robot frame with a radius (the body's half-thickness
there); a *capsule* is the segment between two points fixed in robot frames, with a radius
(the arm's). A pair is clear when

    clearance = |point - closest point of the segment| - capsule radius - point radius >= 0,

the critical distance of eq. (2) being ``capsule radius + point radius``. Check points also
sit on each arm against the other arm's capsules, for dancers who cross their arms: a chain
of spheres along each forearm and hand, close enough that between two of them at most
``CHAIN_WAIST`` of the capsule is uncovered.

The default model of a bundled robot is built from its URDF collision meshes: every body
mesh that is not on an arm is covered by a few bounding spheres (sliced along its longest
axis), and each arm segment by the capsule around it; pairs that overlap in almost every
posture (links that touch by construction) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache

import numpy as np
import pinocchio as pin

from splinemotion.bspline import basis_weights
from splinemotion.errors import UserError
from splinemotion.kinematics import TreeKinematics
from splinemotion.robot import Robot

#: Fraction of the upper arm, from the shoulder, left out of its capsule at least; it starts
#: where the upper-arm body's own meshes begin when that is further down (the shoulder
#: links before it sit against the torso by construction).
SHOULDER_SKIP = 0.25
#: Depth (m) of the capsule left uncovered between neighbouring spheres of an arm's chain of
#: check points (the points one arm holds against the other arm's capsules).
CHAIN_WAIST = 0.001
#: Postures per block in ``Evaluator.clearances``.
CHUNK = 64
#: From this many postures ``Evaluator.placements`` places them all at once
#: (``kinematics.TreeKinematics``; Pinocchio's per-posture calls are faster for fewer).
BATCH = 64
#: Postures placed at once at most by ``clearances`` and ``close_pairs`` (Talos' 592 check
#: points: 14 kB per posture; a minute at 1 kHz would otherwise place 0.85 GB at once).
PLACED = 1024
#: Halvings of a B-spline segment's sample intervals in ``Evaluator.segment_floor`` (the
#: finest interval: 1/128 of a knot period)
SEGMENT_SPLITS = 6


@dataclass(frozen=True)
class CheckPoint:
    name: str
    frame: str
    offset: tuple[float, float, float]  # in the frame
    radius: float  # m


@dataclass(frozen=True)
class Capsule:
    name: str
    side: str  # arm: "left" or "right"
    frame_a: str
    offset_a: tuple[float, float, float]
    frame_b: str
    offset_b: tuple[float, float, float]
    radius: float  # m


@dataclass(frozen=True)
class CollisionModel:
    points: tuple[CheckPoint, ...]
    capsules: tuple[Capsule, ...]
    pairs: tuple[tuple[int, int], ...]  # (point index, capsule index)

    def to_dict(self) -> dict:
        return {"points": [dict(name=p.name, frame=p.frame, offset=list(p.offset),
                                radius=p.radius) for p in self.points],
                "capsules": [dict(name=c.name, side=c.side, frame_a=c.frame_a,
                                  offset_a=list(c.offset_a), frame_b=c.frame_b,
                                  offset_b=list(c.offset_b), radius=c.radius)
                             for c in self.capsules],
                "pairs": [[self.points[i].name, self.capsules[j].name] for i, j in self.pairs]}

    def subset(self, pairs: np.ndarray) -> CollisionModel:
        """The model of ``pairs`` (indices) alone: their points and capsules, the pairs in
        that order."""
        chosen = [self.pairs[int(k)] for k in pairs]
        points = sorted({i for i, _ in chosen})
        capsules = sorted({j for _, j in chosen})
        return CollisionModel(tuple(self.points[i] for i in points),
                              tuple(self.capsules[j] for j in capsules),
                              tuple((points.index(i), capsules.index(j)) for i, j in chosen))

    @classmethod
    def from_dict(cls, content: dict, where: str = "collision") -> CollisionModel:
        """From the ``to_dict`` layout (as found in a YAML config); errors name the field.
        Radii are in [0, 1] m, offsets finite and within 10 m."""
        if not isinstance(content, dict) or any(
                not isinstance(content.get(key), list) for key in ("points", "capsules", "pairs")):
            raise UserError(f"{where}: expected a mapping with lists points, capsules, pairs")
        try:
            points = tuple(CheckPoint(str(p["name"]), str(p["frame"]),
                                      _vector(p.get("offset", (0, 0, 0))), _radius(p["radius"]))
                           for p in content["points"])
            capsules = tuple(Capsule(str(c["name"]), str(c["side"]), str(c["frame_a"]),
                                     _vector(c.get("offset_a", (0, 0, 0))), str(c["frame_b"]),
                                     _vector(c.get("offset_b", (0, 0, 0))),
                                     _radius(c["radius"])) for c in content["capsules"])
        except KeyError as exc:
            raise UserError(f"{where}: every point needs name, frame, radius and every "
                            f"capsule name, side, frame_a, frame_b, radius (missing {exc})") \
                from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise UserError(f"{where}: {exc}") from None
        point_index = {p.name: i for i, p in enumerate(points)}
        capsule_index = {c.name: j for j, c in enumerate(capsules)}
        pairs = []
        for pair in content["pairs"]:
            if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                    or not all(isinstance(name, str) for name in pair)
                    or pair[0] not in point_index or pair[1] not in capsule_index):
                raise UserError(f"{where}.pairs: {pair!r} must be [point name, capsule name] "
                                "of the points and capsules listed")
            pairs.append((point_index[pair[0]], capsule_index[pair[1]]))
        return cls(points, capsules, tuple(pairs))

    def check_frames(self, robot: Robot) -> None:
        items: tuple[CheckPoint | Capsule, ...] = (*self.points, *self.capsules)
        for item in items:
            for frame in ((item.frame,) if isinstance(item, CheckPoint)
                          else (item.frame_a, item.frame_b)):
                if not robot.model.existFrame(frame):
                    raise UserError(f"collision model: {item.name!r} uses frame {frame!r}, "
                                    f"which robot {robot.spec.name!r} does not have")


def _vector(value) -> tuple[float, float, float]:
    out = tuple(float(v) for v in value)
    if len(out) != 3 or not all(np.isfinite(out)) or max(map(abs, out)) > 10.0:
        raise ValueError(f"offset {value!r} must have 3 finite numbers within 10 m")
    return out  # type: ignore[return-value]


def _radius(value) -> float:
    radius = float(value)
    if not 0.0 <= radius <= 1.0:
        raise ValueError(f"radius {value!r} must be a number in [0, 1] m")
    return radius


def _offset(vector: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector (m) as the plain tuple a model stores."""
    x, y, z = (float(v) for v in vector)
    return x, y, z


def segment_clearance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from ``points`` to segments [a, b], all (..., 3), broadcast together."""
    ab = b - a
    s = np.clip(np.einsum("...i,...i->...", points - a, ab)
                / np.maximum(np.einsum("...i,...i->...", ab, ab), 1e-18), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[..., None] * ab), axis=-1)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise u x v of (M, 3) arrays (np.cross is several times slower on small rows)."""
    return np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1], u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                     u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=1)


@dataclass
class Bodies:
    """The collision model placed at N postures: world positions of the check points and of
    the capsules' ends, and (when asked) the joint Jacobians at the world origin."""

    points: np.ndarray  # (N, points, 3)
    a: np.ndarray  # (N, capsules, 3)
    b: np.ndarray  # (N, capsules, 3)
    jacobian: np.ndarray | None = None  # (N, 6, J): linear then angular rows (Pinocchio's J)

    def part(self, postures: slice) -> Bodies:
        return Bodies(self.points[postures], self.a[postures], self.b[postures],
                      None if self.jacobian is None else self.jacobian[postures])


class Evaluator:
    """Numeric clearances of a collision model for one robot (Pinocchio kinematics)."""

    def __init__(self, robot: Robot, model: CollisionModel):
        model.check_frames(robot)
        self.robot, self.model = robot, model
        self.data = robot.model.createData()
        frames = sorted({p.frame for p in model.points}
                        | {f for c in model.capsules for f in (c.frame_a, c.frame_b)})
        self.frame_ids = [robot.model.getFrameId(f) for f in frames]
        self.tree = TreeKinematics(robot.model, self.frame_ids)
        column = {f: k for k, f in enumerate(frames)}
        self.point_frame = np.array([column[p.frame] for p in model.points], dtype=int)
        self.point_offset = np.array([p.offset for p in model.points]).reshape(-1, 3)
        # the points sorted by frame: each frame's points are placed by one product
        order = np.argsort(self.point_frame, kind="stable")
        self._sorted_offset, self._unsort = self.point_offset[order], np.argsort(order)
        by_frame = self.point_frame[order]
        cuts = [0, *(np.flatnonzero(np.diff(by_frame)) + 1), len(by_frame)]
        self._point_groups = [(by_frame[s], s, e) for s, e in zip(cuts, cuts[1:])]
        self.a_frame = np.array([column[c.frame_a] for c in model.capsules], dtype=int)
        self.b_frame = np.array([column[c.frame_b] for c in model.capsules], dtype=int)
        self.a_offset = np.array([c.offset_a for c in model.capsules]).reshape(-1, 3)
        self.b_offset = np.array([c.offset_b for c in model.capsules]).reshape(-1, 3)
        pairs = np.array(model.pairs, dtype=int).reshape(-1, 2)
        self.pair_point, self.pair_capsule = pairs[:, 0], pairs[:, 1]
        self.critical = (np.array([p.radius for p in model.points])[self.pair_point]
                         + np.array([c.radius for c in model.capsules])[self.pair_capsule])
        self.pair_names = np.array([f"{model.points[i].name} / {model.capsules[j].name}"
                                    for i, j in model.pairs], dtype=object)
        # the joints (columns) that move each frame (``TreeKinematics.moves``); and a bound
        # on each frame origin's distance to each such joint's origin (the link lengths
        # along the chain: a revolute joint moves a point at most that far per radian; with
        # a prismatic joint the lengths change, see ``close_pairs``)
        self.moves = self.tree.moves
        lever = np.zeros((len(frames), robot.model.nv))
        for k, frame in enumerate(self.frame_ids):
            joint = robot.model.frames[frame].parentJoint
            reach = np.linalg.norm(robot.model.frames[frame].placement.translation)
            while joint > 0:
                idx = robot.model.joints[joint].idx_v
                lever[k, idx] = reach
                reach += np.linalg.norm(robot.model.jointPlacements[joint].translation)
                joint = robot.model.parents[joint]
        self.any_prismatic = any(_prismatic(j) for j in robot.model.joints[1:])

        def element(frame, offset):  # (elements, J): lever of points fixed in the frames
            return self.moves[frame] * (lever[frame] + np.linalg.norm(offset, axis=1)[:, None])

        capsule_lever = np.maximum(element(self.a_frame, self.a_offset),
                                   element(self.b_frame, self.b_offset))
        # (pairs, J): m/s of clearance change per rad/s of each joint, at most
        self.pair_lever = (element(self.point_frame, self.point_offset)[self.pair_point]
                           + capsule_lever[self.pair_capsule])

    def pair_movers(self, pairs: np.ndarray) -> np.ndarray:
        """Which joints (columns) move each of ``pairs``, shape (P, J) boolean."""
        point, capsule = self.pair_point[pairs], self.pair_capsule[pairs]
        return (self.moves[self.point_frame[point]] | self.moves[self.a_frame[capsule]]
                | self.moves[self.b_frame[capsule]])

    def placements(self, q: np.ndarray, jacobians: bool = False):
        """Rotations (N, F, 3, 3) and positions (N, F, 3) of the frames the model uses, and
        with ``jacobians`` the joint Jacobians at the world origin (N, 6, J)."""
        q = np.atleast_2d(q)
        if len(q) >= BATCH:
            return self.tree.placements(q, jacobians)
        homogeneous = np.empty((len(q), len(self.frame_ids), 4, 4))
        jacobian = np.empty((len(q), 6, self.robot.model.nv)) if jacobians else None
        model, data = self.robot.model, self.data
        for n, qn in enumerate(q):
            if jacobian is not None:
                jacobian[n] = pin.computeJointJacobians(model, data, qn)  # FK too
            else:
                pin.forwardKinematics(model, data, qn)
            for k, f in enumerate(self.frame_ids):  # only the frames used
                homogeneous[n, k] = pin.updateFramePlacement(model, data, f).homogeneous
        return homogeneous[..., :3, :3], homogeneous[..., :3, 3], jacobian

    def bodies(self, q: np.ndarray, jacobians: bool = False,
               points: np.ndarray | None = None) -> Bodies:
        """The check points and capsule ends in the world at postures ``q`` (N, J);
        ``points``: only those check points (indices) placed, the others' rows unset."""
        rot, pos, jacobian = self.placements(q, jacobians)
        placed = np.empty((len(pos), len(self.point_frame), 3))
        if points is None:
            for k, first, last in self._point_groups:  # the points of one frame at once
                placed[:, first:last] = (self._sorted_offset[first:last]
                                         @ rot[:, k].transpose(0, 2, 1) + pos[:, k, None])
            placed = placed[:, self._unsort]
        else:
            placed[:, points] = _attached(rot, pos, self.point_frame[points],
                                          self.point_offset[points])
        return Bodies(placed, _attached(rot, pos, self.a_frame, self.a_offset),
                      _attached(rot, pos, self.b_frame, self.b_offset), jacobian)

    def clearances(self, q: np.ndarray, pairs: np.ndarray | None = None) -> np.ndarray:
        """Clearance (distance minus the critical distance) of the ``pairs`` (default all),
        shape (N, pairs). Postures go CHUNK at a time: the temporaries then stay in cache
        (5,000 postures x 2,027 pairs: 1.8 -> 0.5 s)."""
        q = np.atleast_2d(q)
        out = []
        for start in range(0, len(q), PLACED):
            bodies = self.bodies(q[start : start + PLACED])
            out += [self.pair_clearances(bodies.part(slice(n, n + CHUNK)), pairs)
                    for n in range(0, len(bodies.points), CHUNK)]
        return np.concatenate(out)

    def segment_floor(self, segments: np.ndarray, knot_period: float, pairs: np.ndarray,
                      splits: int = SEGMENT_SPLITS) -> tuple[float, bool]:
        """The least clearance (m) of ``pairs`` over whole segments of a uniform cubic
        B-spline, for all t in them, as (floor, certified).

        ``segments`` (S, 4, J) holds each segment's control points (rad), ``knot_period`` s.
        On a segment each joint's speed is at most its largest control-point difference over
        T (the velocity's control points, eq. 1 differentiated, bound it: convex hull), so a
        pair's clearance changes at most at the rate r = ``pair_lever`` @ those speeds and
        between samples u_a < u_b with clearances c_a, c_b it stays >= (c_a + c_b - r T
        (u_b - u_a)) / 2. Intervals where that bound is negative are halved, ``splits`` times
        at most. Returns (least sampled clearance, True) once every interval's bound is >= 0;
        (a negative sampled clearance, True) as soon as one is found; else (the least bound
        left, < 0, False). With a prismatic joint the lever bound does not hold: the
        segments are sampled as finely as the halvings reach (2^(splits + 1) intervals) and
        the result is not certified."""
        segments = np.asarray(segments, float)
        if self.any_prismatic:
            u = np.linspace(0.0, 1.0, 2 ** (splits + 1) + 1)
            at = np.repeat(np.arange(len(segments)), len(u))
            return float(self._segment_clearances(segments, at, np.tile(u, len(segments)),
                                                  pairs).min()), False
        speed = np.abs(np.diff(segments, axis=1)).max(axis=1) / knot_period  # (S, J) rad/s
        drift = speed @ self.pair_lever[pairs].T * knot_period  # (S, P): m per unit of u
        grid = np.array([0.0, 0.5, 1.0])
        count = len(segments)
        values = self._segment_clearances(segments, np.repeat(np.arange(count), 3),
                                          np.tile(grid, count), pairs).reshape(count, 3, -1)
        least = float(values.min())
        segment = np.repeat(np.arange(count), 2)
        begin, width = np.tile(grid[:2], count), np.full(2 * count, 0.5)
        low, high = values[:, :2].reshape(-1, len(pairs)), values[:, 1:].reshape(-1, len(pairs))
        for level in range(splits + 1):  # the last pass only measures
            if least < 0.0:
                return least, True
            bound = 0.5 * (low + high - drift[segment] * width[:, None])  # (intervals, P)
            open_ = bound.min(axis=1) < 0.0
            if not open_.any():
                return least, True
            if level == splits:
                break
            # a pair certified on an interval stays so on its halves: only the others go on
            keep = (bound[open_] < 0.0).any(axis=0)
            pairs, drift = pairs[keep], drift[:, keep]
            segment, begin, width = segment[open_], begin[open_], 0.5 * width[open_]
            low, high = low[open_][:, keep], high[open_][:, keep]
            middle = self._segment_clearances(segments, segment, begin + width, pairs)
            least = min(least, float(middle.min()))
            segment, width = np.repeat(segment, 2), np.repeat(width, 2)
            begin = np.stack([begin, begin + width[::2]], axis=1).ravel()
            low = np.stack([low, middle], axis=1).reshape(-1, len(pairs))
            high = np.stack([middle, high], axis=1).reshape(-1, len(pairs))
        return float(bound.min()), False

    def _segment_clearances(self, segments: np.ndarray, segment: np.ndarray, u: np.ndarray,
                            pairs: np.ndarray) -> np.ndarray:
        """Clearances (N, P) of ``pairs`` at parameters ``u`` (N,) of segments ``segment``."""
        q = np.einsum("nk,nkj->nj", basis_weights(u), segments[segment])
        return self.clearances(q, pairs)

    def close_pairs(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, sample_period: float,
                    below: float, stride: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every (sample, pair) of a motion sampled every ``sample_period`` s (postures,
        velocities and accelerations (N, J)) whose clearance is below ``below``: the same
        entries as ``clearances(q) < below``, found with fewer evaluations. Every
        ``stride``-th sample is measured for all pairs; between two of them a pair's
        clearance falls at most at the rate ``pair_lever @ |qd|`` (its point and the nearest
        point of its capsule each move at most |qd_j| times their lever to joint j), so only
        the pairs that rate could bring below ``below`` are measured at the samples in
        between (10 s of CMU motion at 1 kHz, Talos, idle machine: a stride of 5 / 10 / 20 /
        40 took 394 / 222 / 98 / 82 ms on the sweep filter's clear curve, 401 / 203 / 168 /
        234 ms on the clipped reference's, 150,797 entries). Returns the samples, pairs and
        clearances of those entries."""
        q, qd, qdd = (np.atleast_2d(x) for x in (q, qd, qdd))
        n = len(q)
        if self.any_prismatic or n <= stride:
            stride = 1  # every sample measured: the lever bound holds for revolute chains
        coarse = np.unique(np.append(np.arange(0, n, stride), n - 1))
        clear = self.clearances(q[coarse])
        rows, cols = np.nonzero(clear < below)
        found = [(coarse[rows], cols, clear[rows, cols])]
        # per interval between coarse samples: the joint speeds' bound (the samples' largest,
        # plus what the acceleration adds within half a sample) and the clearance's floor
        speed = np.abs(qd) + 0.5 * sample_period * np.abs(qdd)
        top = np.maximum.reduceat(speed, coarse[:-1], axis=0)
        top = np.maximum(top, speed[coarse[1:]])
        span = np.diff(coarse) * sample_period
        rate = 1.1 * top @ self.pair_lever.T  # (intervals, pairs), 10 % to spare
        floor = np.minimum(0.5 * (clear[:-1] + clear[1:] - rate * span[:, None]),
                           np.minimum(clear[:-1], clear[1:]))
        candidate = floor < below
        intervals = np.flatnonzero(candidate.any(axis=1) & (span > sample_period * 1.5))
        # the samples inside those intervals placed about PLACED at a time (the check points
        # of the pairs that could come near there only), measured a block of intervals at a
        # time for the pairs that could come near within the block
        step = max(CHUNK // stride, 1)
        group = max(PLACED // stride // step, 1) * step
        for chosen in (intervals[i : i + group] for i in range(0, len(intervals), group)):
            inside = [np.arange(coarse[i] + 1, coarse[i + 1]) for i in chosen]
            bodies = self.bodies(q[np.concatenate(inside)], points=np.unique(
                self.pair_point[candidate[chosen].any(axis=0)]))
            ends = np.cumsum([0, *(len(i) for i in inside)])
            for first in range(0, len(chosen), step):
                block = slice(first, first + step)
                pairs = np.flatnonzero(candidate[chosen[block]].any(axis=0))
                at = slice(ends[first], ends[min(first + step, len(chosen))])
                values = self.pair_clearances(bodies.part(at), pairs)
                rows, cols = np.nonzero(values < below)
                found.append((np.concatenate(inside[block])[rows], pairs[cols],
                              values[rows, cols]))
        samples, pairs, values = (np.concatenate(parts) for parts in zip(*found))
        order = np.lexsort((pairs, samples))
        return samples[order], pairs[order], values[order]

    def pair_clearances(self, bodies: Bodies, pairs: np.ndarray | None = None) -> np.ndarray:
        """``clearances`` of placed ``bodies``, shape (N, pairs)."""
        chosen = slice(None) if pairs is None else pairs
        point, capsule = self.pair_point[chosen], self.pair_capsule[chosen]
        # one coordinate at a time, (3, N, ...): elementwise products instead of einsum
        a, ab = bodies.a.transpose(2, 0, 1), (bodies.b - bodies.a).transpose(2, 0, 1)
        scale = 1.0 / np.maximum(ab[0] ** 2 + ab[1] ** 2 + ab[2] ** 2, 1e-18)  # (N, capsules)
        gap = bodies.points.transpose(2, 0, 1)[:, :, point] - a[:, :, capsule]
        ab = ab[:, :, capsule]
        s = np.clip((gap[0] * ab[0] + gap[1] * ab[1] + gap[2] * ab[2]) * scale[:, capsule],
                    0.0, 1.0)
        gap -= s * ab
        return np.sqrt(gap[0] ** 2 + gap[1] ** 2 + gap[2] ** 2) - self.critical[pairs]

    def clearance_gradients(self, q: np.ndarray, pairs: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
        """Clearances (P,) of ``pairs`` at one posture ``q`` and their gradients (P, J)."""
        bodies = self.bodies(np.atleast_2d(q), jacobians=True)
        return self.pair_gradients(bodies, np.zeros(len(pairs), int), pairs)

    def pair_gradients(self, bodies: Bodies, postures: np.ndarray, pairs: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Clearances (M,) and gradients (M, J) of pair ``pairs[m]`` at posture
        ``postures[m]`` of ``bodies`` (placed with their Jacobians). Along the unit normal n
        between the witness points (the closest point's segment parameter s held: its
        derivative does not change the distance), a point x that joint j moves goes
        n . (v_j + w_j x x) = n . v_j + (x x n) . w_j per unit of q_j, with (v_j, w_j) the
        joint's twist at the world origin; the segment's point moves as (1 - s) a + s b."""
        point, capsule = self.pair_point[pairs], self.pair_capsule[pairs]
        p, a, b, s, gap, distance = self._witness(bodies, postures, pairs)
        normal = gap / np.maximum(distance, 1e-12)[:, None]
        if bodies.jacobian is None:
            raise ValueError("pair_gradients needs bodies placed with jacobians=True")
        linear, angular = bodies.jacobian[postures, :3], bodies.jacobian[postures, 3:]
        along = np.einsum("mi,mij->mj", normal, linear)  # n . v_j, the same for every point
        gradient = np.zeros_like(along)
        for x, frame, share in ((p, self.point_frame[point], 1.0),
                                (a, self.a_frame[capsule], s - 1.0),
                                (b, self.b_frame[capsule], -s)):
            turn = np.einsum("mi,mij->mj", _cross(x, normal), angular)
            gradient += np.reshape(share, (-1, 1)) * self.moves[frame] * (along + turn)
        return distance - self.critical[pairs], gradient

    def entry_clearances(self, bodies: Bodies, postures: np.ndarray, pairs: np.ndarray
                         ) -> np.ndarray:
        """Clearances (M,) of pair ``pairs[m]`` at posture ``postures[m]`` of ``bodies``."""
        return self._witness(bodies, postures, pairs)[5] - self.critical[pairs]

    def _witness(self, bodies: Bodies, postures: np.ndarray, pairs: np.ndarray):
        """Per entry m: the check point p, the capsule's ends a, b, the closest point's
        segment parameter s, the gap p - (a + s (b - a)) and its length."""
        point, capsule = self.pair_point[pairs], self.pair_capsule[pairs]
        p = bodies.points[postures, point]
        a, b = bodies.a[postures, capsule], bodies.b[postures, capsule]
        ab = b - a
        s = np.clip(np.einsum("mi,mi->m", p - a, ab)
                    / np.maximum(np.einsum("mi,mi->m", ab, ab), 1e-18), 0.0, 1.0)
        gap = p - (a + s[:, None] * ab)
        return p, a, b, s, gap, np.sqrt(np.einsum("mi,mi->m", gap, gap))

    def pair_name(self, k: int) -> str:
        return self.pair_names[k]


def _attached(rot: np.ndarray, pos: np.ndarray, frame: np.ndarray, offset: np.ndarray
              ) -> np.ndarray:
    """World positions (N, M, 3) of points at ``offset`` (M, 3) in frames ``frame`` (M,)
    placed at rotations ``rot`` (N, F, 3, 3) and positions ``pos`` (N, F, 3)."""
    return pos[:, frame] + np.einsum("nkij,kj->nki", rot[:, frame], offset)


def _prismatic(joint: pin.JointModel) -> bool:
    return joint.shortname().startswith("JointModelP")


# --- default models from the URDF collision meshes -------------------------------------------

def _bounding_spheres(vertices: np.ndarray, max_radius: float = 0.04, depth: int = 6):
    """Spheres (centre, radius) covering ``vertices`` (V, 3): the vertex set is halved along
    its longest box axis until each part's bounding sphere is at most ``max_radius``."""
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    radius = float(np.linalg.norm(vertices - centre, axis=1).max())
    if radius <= max_radius or depth == 0 or len(vertices) < 8:
        return [(centre, radius)]
    axis = int(np.argmax(vertices.max(axis=0) - vertices.min(axis=0)))
    cut = np.median(vertices[:, axis])
    low, high = vertices[vertices[:, axis] <= cut], vertices[vertices[:, axis] > cut]
    if len(low) == 0 or len(high) == 0:
        return [(centre, radius)]
    return (_bounding_spheres(low, max_radius, depth - 1)
            + _bounding_spheres(high, max_radius, depth - 1))


def joint_frame(model: pin.Model, joint: int) -> str:
    """A frame attached to ``joint`` with the joint's placement (the joint's own frame)."""
    for f, frame in enumerate(model.frames):
        if frame.parentJoint == joint and frame.type in (pin.FrameType.JOINT,
                                                         pin.FrameType.FIXED_JOINT) \
                and frame.placement.isIdentity() or (joint == 0 and f == 0):
            return frame.name
    raise UserError(f"no frame for joint {model.names[joint]}")


@cache
def default_model(robot_name: str) -> CollisionModel:
    """Check points and capsules fitted to a robot's collision meshes (see module); the
    robot a bundled name or a spec file (``robot.load_spec``).

    A (point, capsule) pair is kept when the mesh check of the verifier checks at least one
    pair of their meshes (so the SRDF's disabled pairs and adjacent links stay out) and
    the two do not overlap in almost every posture.
    """
    from splinemotion.mesh_check import arm_roots, collision_model, subtree
    from splinemotion.robot import load_robot

    robot = load_robot(robot_name)
    geom, _ = collision_model(robot)
    objects = geom.geometryObjects
    checked = {frozenset((objects[p.first].name, objects[p.second].name))
               for p in geom.collisionPairs}
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(robot.n_joints))
    arm_joints = [subtree(model, root) for root in arm_roots(robot)]

    # with the meshes each one stands for and its arm (None: on the body)
    points: list[tuple[CheckPoint, set[str], str | None]] = []
    arm_meshes: dict[str, list[tuple[str, np.ndarray, int]]] = {a.side: [] for a in robot.spec.arms}
    for obj in objects:
        if not hasattr(obj.geometry, "vertices"):
            continue
        in_joint = (np.array(obj.geometry.vertices()) @ obj.placement.rotation.T
                    + obj.placement.translation)
        side = next((arm.side for arm, joints in zip(robot.spec.arms, arm_joints)
                     if obj.parentJoint in joints), None)
        if side is None:
            frame = joint_frame(model, obj.parentJoint)
            for k, (centre, radius) in enumerate(_bounding_spheres(in_joint)):
                points.append((CheckPoint(f"{obj.name}_{k}", frame, tuple(centre), radius),
                               {obj.name}, None))
        else:
            pose = data.oMi[obj.parentJoint]
            arm_meshes[side].append((obj.name, in_joint @ pose.rotation.T + pose.translation,
                                     obj.parentJoint))

    capsules: list[tuple[Capsule, set[str]]] = []
    for arm in robot.spec.arms:
        made, arm_points = _arm_capsules(robot, data, arm, arm_meshes[arm.side])
        capsules += made
        points += arm_points
    pairs = []
    for i, (_, point_meshes, on_arm) in enumerate(points):
        for j, (capsule, capsule_meshes) in enumerate(capsules):
            if on_arm == capsule.side:
                continue
            if any(frozenset((a, b)) in checked for a in point_meshes for b in capsule_meshes):
                pairs.append((i, j))
    candidate = CollisionModel(tuple(p for p, _, _ in points), tuple(c for c, _ in capsules),
                               tuple(pairs))
    dropped = _structural_or_remote(robot, candidate)
    return replace(candidate, pairs=tuple(p for k, p in enumerate(pairs) if k not in dropped))


def _arm_capsules(robot: Robot, data: pin.Data, arm,
                  meshes: list[tuple[str, np.ndarray, int]]):
    """Upper-arm, forearm and hand capsules of one arm, and check points along that arm's
    forearm and hand (against the other arm's capsules), each with the meshes it covers.
    ``meshes``: (name, vertices (V, 3) in the world at the zero posture, joint) per mesh."""
    model = robot.model
    ends = [data.oMf[robot.frame_id(f)] for f in (arm.shoulder, arm.elbow, arm.wrist,
                                                  arm.hand)]
    p = [e.translation for e in ends]
    vertices = np.vstack([v for _, v, _ in meshes])
    direction = (p[3] - p[2]) / np.linalg.norm(p[3] - p[2])
    tip = p[2] + direction * max(((vertices - p[2]) @ direction).max(),
                                 np.linalg.norm(p[3] - p[2]))
    # the upper arm's capsule lies in the upper-arm body (the elbow joint's parent), from
    # where that body's meshes begin along the arm (at least SHOULDER_SKIP of it): the
    # shoulder links before it overlap the torso by construction (G1's upper-arm body
    # begins 0.37 of the way down, Talos' 0.58: from a quarter, a hanging arm's capsule
    # overlapped G1's torso spheres by 5 cm where the meshes were clear)
    upper = model.parents[model.getJointId(arm.elbow_joint)]
    axis = p[1] - p[0]
    own = [(v - p[0]) @ axis / (axis @ axis) for _, v, joint in meshes if joint == upper]
    skip = float(np.clip(min((t.min() for t in own), default=SHOULDER_SKIP),
                         SHOULDER_SKIP, 1.0 - SHOULDER_SKIP))
    segments = [(p[0] + skip * axis, p[1]), (p[1], p[2]), (p[2], tip)]
    anchors = [((joint_frame(model, upper), data.oMi[upper]),) * 2,
               ((arm.elbow, ends[1]), (arm.wrist, ends[2])),
               ((arm.wrist, ends[2]), (arm.hand, ends[3]))]
    owner = [int(np.argmin([np.median(segment_clearance(v, a, b)) for a, b in segments]))
             for _, v, _ in meshes]
    capsules = []
    for k, name in enumerate(("upper_arm", "forearm", "hand")):
        mine = [v for (_, v, _), o in zip(meshes, owner) if o == k]
        a, b = segments[k]
        radius = 0.03
        if mine:
            around = np.vstack(mine)
            inside = (around - a) @ (b - a) > 0.0  # the shoulder housing is not the arm's
            # the upper arm's meshes include the shoulder housing: its 95th percentile;
            # forearm and hand capsules hold every vertex (a gripper's motors stick out)
            reach = segment_clearance(around[inside], a, b)
            radius = float(np.percentile(reach, 95) if k == 0 else reach.max())
        (frame_a, pose_a), (frame_b, pose_b) = anchors[k]
        capsules.append((Capsule(f"{arm.side}_{name}", arm.side, frame_a,
                                 _offset(pose_a.rotation.T @ (a - pose_a.translation)), frame_b,
                                 _offset(pose_b.rotation.T @ (b - pose_b.translation)), radius),
                         {n for (n, _, _), o in zip(meshes, owner) if o == k}))
    points = []
    for k, name in ((1, "forearm"), (2, "hand")):
        capsule, covered = capsules[k]
        chain = _sphere_chain(*segments[k], capsule.radius)
        for n, (frame, offset) in enumerate(_rigid_on(robot, capsule, anchors[k], chain)):
            points.append((CheckPoint(f"{arm.side}_{name}_{n}", frame, offset, capsule.radius),
                           covered, arm.side))
    return capsules, points


def _rigid_on(robot: Robot, capsule: Capsule, anchors, chain: np.ndarray, samples: int = 64):
    """Each of the ``chain`` points (at rest, world) fixed in the capsule end's frame where it
    stays nearest the capsule's axis in random postures: on Talos' forearm (the wrist on the
    forearm's roll axis) and hand every point rides one body; across a bending joint (G1's
    wrist) each point rides the end it is nearer to."""
    candidates = [(frame, _offset(pose.rotation.T @ (x - pose.translation)))
                  for x in chain for frame, pose in anchors]
    trial = CollisionModel(tuple(CheckPoint(str(k), f, o, 0.0)
                                 for k, (f, o) in enumerate(candidates)), (capsule,), ())
    rng = np.random.default_rng(0)
    bodies = Evaluator(robot, trial).bodies(
        rng.uniform(robot.position_lower, robot.position_upper, (samples, robot.n_joints)))
    off_axis = segment_clearance(bodies.points, bodies.a, bodies.b).max(axis=0)
    choice = off_axis.reshape(len(chain), len(anchors)).argmin(axis=1)
    return [candidates[len(anchors) * n + c] for n, c in enumerate(choice)]


def _sphere_chain(a: np.ndarray, b: np.ndarray, radius: float,
                  waist: float = CHAIN_WAIST) -> np.ndarray:
    """Centres of spheres of ``radius`` evenly along [a, b] whose union leaves the capsule
    uncovered by at most ``waist`` between two neighbours (spacing 2 sqrt(2 r w - w^2))."""
    spacing = 2.0 * np.sqrt(2.0 * radius * waist - waist**2)
    count = int(np.ceil(np.linalg.norm(b - a) / spacing)) + 1
    return a + np.linspace(0.0, 1.0, count)[:, None] * (b - a)


def _structural_or_remote(robot: Robot, model: CollisionModel, samples: int = 1500,
                          share: float = 0.9, remote: float = 0.15) -> set[int]:
    """Pairs left out of a default model: those in collision in at least ``share`` of random
    postures within the limits (overlapping by construction), and those never closer than
    ``remote`` m in any of them (out of the arm's reach: a generous margin, since the
    sampled minimum slightly overestimates the true one)."""
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.position_lower, robot.position_upper, (samples, robot.n_joints))
    clear = Evaluator(robot, model).clearances(q)
    overlapping = (clear < 0).mean(axis=0) >= share
    return set(np.flatnonzero(overlapping | (clear.min(axis=0) > remote)).tolist())
