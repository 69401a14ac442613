"""The physical limits of Section 2, written on the B-spline's control points.

Every limit has the same small interface:

- ``holds``: where the limit is guaranteed once enforced (for all t, or only at the points
  where it is checked);
- ``excess(control_points)``: how far past the limit the curve is at those points, per knot
  and joint (<= 0 when satisfied);
- ``filter_knot(control_points, k, fraction, free)``: the filter form of Section 3, altering
  the control points of knot ``k`` in place to remove ``fraction`` of the excess there
  (``fraction < 1`` is the iterative soft limit of Section 2.6, eqs. 9-10); only control
  points marked in ``free`` may change, and never beyond the angle limits;
- ``online(window, inside)``: the online form of Section 5.2 on the four control points
  ``window`` of the segment that the newest control point ``window[3]`` completes: only that
  point may change (the others are final); with ``inside`` False (the stream's first
  point) there is no segment yet and only its first knot (``u = 1`` of the window) counts;
- ``linearized(window, inside)``: the same limit as rows ``lower <= A @ x <= upper`` on the
  newest point ``x`` (``A`` None: bounds on ``x`` itself), linearized at ``window[3]``; the
  real-time joint limiter stacks every limit's rows into one QP. Torque and collision also
  take ``secant=True``: rows for a nearby point of the same window, where a limit may update
  its previous linearization instead of evaluating derivatives again.

Knot ``k`` is the start of segment ``k``; it is centred on control point ``k + 1``.

One module per limit (``angle``, ``velocity``, ``acceleration``, ``torque``, ``collision``);
``rows`` holds what their online forms share (and the offline linear rows of velocity and
acceleration that the optimization builds). ``Limit`` below declares the common part, which
the joint limiter (``splinemotion.limiter``) relies on: it stacks every soft limit's
``linearized`` rows into one QP and re-checks with ``online_excess`` where a limit has it.
The filter forms differ by nature: ``filter_knot`` for angle, velocity and torque (a knot's
control points), ``filter_sample`` for collision (an in-period sample); acceleration has
none (the paper's filters refuse a robot with one).

Adding a limit (say jerk): a module with a dataclass holding its bounds and the knot period,
``name`` and ``holds`` (say where it holds: for all t when it bounds control points whose
convex hull contains the quantity, else at the checked points only), ``excess`` (per knot or
sample, <= 0 when met), ``online`` and ``linearized`` on the 4-point window; then give it to
the approaches that should enforce it (``filtering``, ``realtime``, ``optimization``) and
to ``verify``, and test it against a dense re-check. The acceleration limit is the worked
example: ``limits/acceleration.py``, its rows in ``rows.linear_rows`` (optimization), its
bounds in ``limiter.Limiter`` (stream and sweep), its check in ``verify``, and
``tests/test_acceleration.py``.
"""

from typing import Protocol, runtime_checkable

import numpy as np

from splinemotion.limits.acceleration import AccelerationLimit
from splinemotion.limits.angle import AngleLimit
from splinemotion.limits.collision import MAX_COLLISION_STEP, CollisionLimit
from splinemotion.limits.rows import OnlineChecks, Rows, online_checks, online_states
from splinemotion.limits.torque import TorqueLimit
from splinemotion.limits.velocity import VelocityLimit


@runtime_checkable
class Limit(Protocol):
    """What every limit offers (module docstring); arrays are control points (K, J) or the
    window (4, J) of the segment the newest point completes, in rad."""

    name: str

    @property
    def holds(self) -> str:
        """Where the limit is guaranteed once enforced: "for all t" or the checked points."""
        ...

    def excess(self, control_points: np.ndarray) -> np.ndarray:
        """How far past the limit the curve is where it is checked (<= 0: met)."""
        ...

    def online(self, window: np.ndarray, inside: bool = True) -> None:
        """Alter the newest point ``window[3]`` (in place) until the limit holds there."""
        ...

    def linearized(self, window: np.ndarray, inside: bool = True) -> Rows:
        """The limit as rows ``lower <= A @ x <= upper`` on the newest point ``x``."""
        ...


__all__ = ["MAX_COLLISION_STEP", "AccelerationLimit", "AngleLimit", "CollisionLimit", "Limit",
           "OnlineChecks", "Rows", "TorqueLimit", "VelocityLimit", "online_checks", "online_states"]
