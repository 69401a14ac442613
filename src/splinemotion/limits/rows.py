"""Linear rows on the newest control point, and the online checks' parameters and
states, shared by the limits' online and linearized forms (Section 5.2)."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from splinemotion import bspline


@dataclass
class Rows:
    """Linear rows ``lower <= A @ x <= upper`` on the newest control point (``A`` None: bounds
    on ``x``), each tagged with the joint or pair it limits (``labels``)."""

    A: np.ndarray | None
    lower: np.ndarray
    upper: np.ndarray
    labels: Sequence[str]


class OnlineChecks(NamedTuple):
    fixed: np.ndarray  # (3, N, 3): weights of window[:3] in angle, velocity, acceleration
    newest: np.ndarray  # (3, N): weight of the newest point
    segment: np.ndarray  # (N,): which segment (0: completed, 1-2: continuation) each is on


@functools.cache
def online_checks(inside: bool, count: int, look_ahead: bool, knot_period: float = 1.0
                  ) -> OnlineChecks:
    """Where the online forms check a limit, as eq. (1) coefficients: the posture (d = 0),
    velocity (1) and acceleration (2) at check ``n`` are ``fixed[d, n] @ window[:3] +
    newest[d, n] * x``, with x the newest point. The checks are ``count`` parameters in
    (0, 1] of the segment x completes (u = 0 was checked with the previous point; only u = 1,
    its first knot, when the stream has no segment yet) and, with ``look_ahead``, the
    stopping continuation that repeats x: the next two segments at the same parameters, the
    last one ending at rest at x. Keeping the continuation within the limits keeps the next
    point feasible: it may repeat this one, whose own continuation was checked here."""
    u = np.arange(1, count + 1) / count if inside else np.array([1.0])
    # each check: window rows (0..2, or 3 for x) of its segment's 4 control points, and u
    checks = [((0, 1, 2, 3), u)]
    if look_ahead:  # the next check is the same as this one once x is repeated
        every = np.arange(1, count + 1) / count
        checks += [((1, 2, 3, 3), every), ((2, 3, 3, 3), every)]
    fixed, newest = [], []
    segment = np.concatenate([np.full(len(params), i) for i, (_, params) in enumerate(checks)])
    for d in range(3):
        rows_d, x_d = [], []
        for rows, params in checks:
            weights = bspline.basis_weights(params, d, knot_period)
            spread = np.zeros((len(params), 4))
            for slot, row in enumerate(rows):
                spread[:, row] += weights[:, slot]
            rows_d.append(spread[:, :3])
            x_d.append(spread[:, 3])
        fixed.append(np.vstack(rows_d))
        newest.append(np.concatenate(x_d))
    return OnlineChecks(np.array(fixed), np.array(newest), segment)


@functools.cache
def derived_checks(count: int, stride: int) -> dict[int, int]:
    """Checks where the torque limit evaluates RNEA derivatives (every ``stride``-th and the
    last), each mapped to its slot: the checks of slot g are g x stride .. (g+1) x stride - 1."""
    slots = -(-count // stride)
    return {min((g + 1) * stride, count) - 1: g for g in range(slots)}


def continuation_windows(window: np.ndarray, continuation: np.ndarray) -> np.ndarray:
    """(M, 4, J) the segments after the one ``window`` (4, J) completes when the curve goes
    on through the (M, J) ``continuation`` points (the stopping continuation that repeats
    the newest point twice is ``continuation = [x, x]``: windows (1, 2, 3, 3), (2, 3, 3, 3))."""
    sequence = np.vstack([window[1:], continuation])
    return np.lib.stride_tricks.sliding_window_view(sequence, 4, axis=0)[:len(continuation)
                                                                         ].transpose(0, 2, 1)


def online_states(window: np.ndarray, x: np.ndarray, checks) -> np.ndarray:
    """(3, N, J) posture, velocity, acceleration at the ``checks`` of ``online_checks``."""
    return checks.fixed @ window[:3] + checks.newest[:, :, None] * x


def linear_rows(velocity_mode: str, velocity_limit: np.ndarray,
                acceleration_limit: np.ndarray, knot_period: float
                ) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The offline limits that are linear in the control points, as (kind, stencil, limit
    (J,)): ``sum_c stencil[c] p[f + c]`` within +-limit for every f. Velocity (rad/s): the
    derivative control points (``guaranteed``: for all t) or eqs. (3)-(4) (``knots``);
    acceleration (rad/s^2), where a joint has a limit: the second-derivative control points
    (for all t; inf: the joint has none)."""
    T = knot_period
    stencils = ({"velocity": [-1.0, 1.0]} if velocity_mode == "guaranteed" else
                {"knot": [-0.5, 0.0, 0.5], "mid": [-0.125, -0.625, 0.625, 0.125]})
    rows = [(kind, np.array(w) / T, velocity_limit) for kind, w in stencils.items()]
    if np.isfinite(acceleration_limit).any():
        rows.append(("acceleration", np.array([1.0, -2.0, 1.0]) / T**2, acceleration_limit))
    return rows
