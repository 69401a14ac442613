"""The small dense QP both the real-time joint limiter and the feasible retargeting solve.

    min 1/2 x' H x + f' x   s.t.  box.lower <= x <= box.upper            (hard)
                                  rows.lower <= rows.A @ x <= rows.upper  (soft, per limit)

DAQP (a dual active-set method) solves it; each soft limit gives only when the rows leave no
room, at a cost of its weight times the squared excess (DAQP's soft constraints: one QP either
way).
"""

from __future__ import annotations

import functools

import daqp
import numpy as np

from splinemotion.errors import SolverError
from splinemotion.limits import Rows

#: A soft row counts as relaxed past this excess (DAQP's quadratic penalty lets a row give
#: ~1e-6 even when the rows leave room).
RELAXED = 1e-4
SOFT, ACTIVE, LOWER = 8, 1, 2  # DAQP's constraint sense bits
#: Active-set iterations before DAQP gives up (a QpError): the limiter's and the feasible
#: IK's QPs take tens; thousands of rows that cannot all hold (a capsule model the body
#: always violates) would otherwise take DAQP's default 10,000, minutes per QP
ITERATION_LIMIT = 1000


class QpError(SolverError):
    """DAQP found no solution (its exit flag says why: -1 infeasible, -2 cycling, ...)."""


@functools.cache
def _identity(size: int) -> np.ndarray:
    return np.eye(size)


def solve(hessian: np.ndarray, linear: np.ndarray, box: Rows,
          soft: list[tuple[str, Rows, float]], warm: dict[str, np.ndarray] | None = None):
    """The QP above (``hessian`` (J, J) positive definite, ``linear`` (J,)). ``warm``: the
    active set of a similar QP (per limit and row: +1 upper, -1 lower, 0 inactive) to start
    from. Returns x (J,), the active set, and, when a row had to give, which limit gave
    most, where and by how much (else None)."""
    J = len(linear)
    if len(soft) == 1:
        A = soft[0][1].A
    else:
        matrices = [rows.A for _, rows, _ in soft if rows.A is not None]
        if len(matrices) < len(soft):
            raise ValueError("soft rows stacked into one QP each need their matrix A")
        A = np.vstack(matrices)
    lower = np.concatenate([box.lower] + [rows.lower for _, rows, _ in soft])
    upper = np.concatenate([box.upper] + [rows.upper for _, rows, _ in soft])
    sense = np.full(len(lower), SOFT, np.int32)
    sense[:J] = 0
    if warm:
        start = np.concatenate([warm["box"]] + [
            warm[name] if len(warm.get(name, ())) == len(rows.lower)
            else np.zeros(len(rows.lower), np.int8) for name, rows, _ in soft])
        sense[start != 0] |= ACTIVE
        sense[start < 0] |= LOWER
    problem = (hessian, linear, A, np.minimum(upper, 1e30), np.maximum(lower, -1e30), sense)
    weights = {weight for _, _, weight in soft}
    if len(weights) <= 1:  # one weight: DAQP's setting (1 / rho_soft weighs a soft row)
        x, _, flag, info = daqp.solve(*problem, iter_limit=ITERATION_LIMIT,
                                      rho_soft=1.0 / (weights.pop() if weights
                                                                 else 1.0))
    else:  # per-row weights need a workspace
        model = daqp.Model()
        if model.setup(*problem)[0] < 0:
            raise QpError("DAQP could not set up the QP")
        rho = np.concatenate([np.ones(J)] + [np.full(len(rows.lower), 1.0 / weight)
                                             for _, rows, weight in soft])
        model.soft_weights(rho_l=rho, rho_u=rho)
        x, _, flag, info = model.solve()
    if flag <= 0:
        raise QpError(f"DAQP failed on the QP (exit flag {flag})")
    x = np.minimum(np.maximum(x, box.lower), box.upper)  # hard, past DAQP's 1e-6 tolerance
    side = np.sign(info["lam"]).astype(np.int8)
    values = A @ x if A is not None and len(A) else np.zeros(0)
    excess = np.maximum(values - upper[J:], lower[J:] - values)
    worst = int(np.argmax(excess)) if len(excess) else 0
    active, relaxed, first = {"box": side[:J]}, None, 0
    for name, rows, _ in soft:
        last = first + len(rows.lower)
        active[name] = side[J + first:J + last]
        if first <= worst < last and excess[worst] > RELAXED:
            relaxed = {"limit": name, "where": rows.labels[worst - first],
                       "relaxed_by": float(excess[worst])}
        first = last
    return x, active, relaxed


def nearest_point(target: np.ndarray, box: Rows, soft: list[tuple[str, Rows, float]],
                  warm: dict[str, np.ndarray] | None = None):
    """min |x - target|^2 (``target`` (J,)) within the box and the soft rows (see ``solve``);
    returns x (J,), the active set and the relaxed row (or None), as ``solve``."""
    return solve(_identity(len(target)), -target, box, soft, warm)
