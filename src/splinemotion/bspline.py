"""Uniform cubic B-splines (paper eq. 1), vectorized over joints and times.

A curve is ``K`` control points ``P`` (shape ``(K, J)``) on a uniform knot period ``T``.
Segment ``k = 0 .. K-4`` covers ``[start_time + k*T, start_time + (k+1)*T]`` and is shaped by the
control points ``k .. k+3``; at the local parameter ``u in [0, 1]`` it is eq. (1):

    q(u) = [1, u, u^2, u^3] @ BASIS @ P[k:k+4]

Knot ``k`` (the start of segment ``k``) is "centred" on control point ``k+1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from splinemotion.errors import UserError

#: Power-basis coefficients of eq. (1): row ``d`` multiplies ``u**d``, column ``i`` multiplies p_i.
BASIS = np.array(
    [
        [1.0, 4.0, 1.0, 0.0],
        [-3.0, 0.0, 3.0, 0.0],
        [3.0, -6.0, 3.0, 0.0],
        [-1.0, 3.0, -3.0, 1.0],
    ]
) / 6.0

#: Half-width basis coefficients of the hierarchical decomposition, eq. (17).
HALF_WIDTH = np.array([1.0, 4.0, 6.0, 4.0, 1.0]) / 8.0


@dataclass(frozen=True)
class Spline:
    """A uniform cubic B-spline over ``J`` joints."""

    control_points: np.ndarray  # (K, J)
    knot_period: float  # T, seconds
    start_time: float = 0.0

    def __post_init__(self) -> None:
        cp = np.asarray(self.control_points, dtype=float)
        if cp.ndim == 1:
            cp = cp[:, None]
        if cp.ndim != 2 or cp.shape[0] < 4:
            raise ValueError(f"control_points must be (K>=4, J), got shape {cp.shape}")
        if not self.knot_period > 0:
            raise ValueError(f"knot_period must be > 0, got {self.knot_period}")
        object.__setattr__(self, "control_points", cp)

    @property
    def n_segments(self) -> int:
        return self.control_points.shape[0] - 3

    @property
    def end_time(self) -> float:
        return self.start_time + self.n_segments * self.knot_period

    @property
    def knot_times(self) -> np.ndarray:
        """Times (n_segments + 1,) of the knots, s."""
        return self.start_time + self.knot_period * np.arange(self.n_segments + 1)

    def evaluate(self, times: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Angle (0), velocity (1), acceleration (2) or jerk (3) at ``times``, shape (N, J)."""
        return evaluate(self.control_points, self.knot_period, times, self.start_time, derivative)


#: ``[1, u, u^2, u^3] @ np.linalg.matrix_power(DIFFERENTIATE, d)`` is its d-th derivative in u.
DIFFERENTIATE = np.diag([1.0, 2.0, 3.0], 1)
_EXPONENTS = np.arange(4)
_DERIVATIVE_BASIS = np.stack([np.linalg.matrix_power(DIFFERENTIATE, d) @ BASIS
                              for d in range(4)])


def basis_weights(u: np.ndarray, derivative: int = 0, knot_period: float = 1.0) -> np.ndarray:
    """Weights (N, 4) of a segment's 4 control points at local parameters ``u`` (eq. 1 and
    its time derivatives)."""
    if not 0 <= derivative <= 3:
        raise ValueError(f"derivative must be 0..3, got {derivative}")
    powers = np.atleast_1d(np.asarray(u, float))[:, None] ** _EXPONENTS
    return powers @ _DERIVATIVE_BASIS[derivative] / knot_period**derivative


def state_weights(u: np.ndarray, knot_period: float = 1.0) -> np.ndarray:
    """``basis_weights`` of the angle, velocity and acceleration at once, shape (3, N, 4)."""
    powers = np.atleast_1d(np.asarray(u, float))[:, None] ** _EXPONENTS
    scale = knot_period ** -_EXPONENTS[:3, None, None]
    return powers @ _DERIVATIVE_BASIS[:3] * scale


def locate(times: np.ndarray, start_time: float, knot_period: float, n_segments: int):
    """Segment index (N,) and local parameter ``u`` in [0, 1] (N,) of each of the (N,)
    ``times`` (s, clipped to the domain)."""
    s = (np.clip(np.asarray(times, float), start_time, start_time + n_segments * knot_period)
         - start_time) / knot_period
    k = np.minimum(np.floor(s).astype(int), n_segments - 1)
    return k, s - k


def evaluate(control_points: np.ndarray, knot_period: float, times: np.ndarray,
             start_time: float = 0.0, derivative: int = 0) -> np.ndarray:
    """Eq. (1) and its time derivatives at ``times`` (clipped to the domain), shape (N, J)."""
    cp = np.asarray(control_points, float)
    k, u = locate(np.atleast_1d(times), start_time, knot_period, cp.shape[0] - 3)
    weights = basis_weights(u, derivative, knot_period)  # (N, 4)
    gathered = cp[k[:, None] + np.arange(4)]  # (N, 4, J)
    return np.einsum("ni,nij->nj", weights, gathered)


def collocation_matrix(times: np.ndarray, start_time: float, knot_period: float,
                       n_control_points: int, derivative: int = 0) -> scipy.sparse.csr_matrix:
    """Sparse ``B`` with ``B @ control_points == evaluate(control_points, ..., times)``."""
    k, u = locate(np.atleast_1d(times), start_time, knot_period, n_control_points - 3)
    weights = basis_weights(u, derivative, knot_period)
    rows = np.repeat(np.arange(len(k)), 4)
    cols = (k[:, None] + np.arange(4)).ravel()
    return scipy.sparse.csr_matrix((weights.ravel(), (rows, cols)),
                                   shape=(len(k), n_control_points))


# --- closed forms at knots and mid-periods (Section 2.4) -------------------------------------

def knot_angles(control_points: np.ndarray) -> np.ndarray:
    """q at every knot: (p0 + 4 p1 + p2) / 6, shape (K-2, J)."""
    p = np.asarray(control_points, float)
    return (p[:-2] + 4.0 * p[1:-1] + p[2:]) / 6.0


def knot_velocities(control_points: np.ndarray, knot_period: float) -> np.ndarray:
    """Eq. (3): qd at every knot, (p2 - p0) / (2T), shape (K-2, J)."""
    p = np.asarray(control_points, float)
    return (p[2:] - p[:-2]) / (2.0 * knot_period)


def knot_accelerations(control_points: np.ndarray, knot_period: float) -> np.ndarray:
    """qdd at every knot: (p2 - 2 p1 + p0) / T^2, shape (K-2, J)."""
    p = np.asarray(control_points, float)
    return (p[2:] - 2.0 * p[1:-1] + p[:-2]) / knot_period**2


def mid_velocities(control_points: np.ndarray, knot_period: float) -> np.ndarray:
    """Eq. (4): qd at the middle of every segment, (p3 + 5 p2 - 5 p1 - p0) / (8T), (K-3, J)."""
    p = np.asarray(control_points, float)
    return (p[3:] + 5.0 * p[2:-1] - 5.0 * p[1:-2] - p[:-3]) / (8.0 * knot_period)


def peak_velocities(control_points: np.ndarray, knot_period: float) -> np.ndarray:
    """Exact signed velocity of largest magnitude on every segment, shape (K-3, J).

    The velocity on a segment is a parabola in ``u``; its vertex (eq. 5) counts when it lies in
    ``[0, 1]``. A (near) zero denominator means the acceleration is constant on the segment and
    the velocity is linear, so only the two ends count.
    """
    p = np.asarray(control_points, float)
    a, b, c, d = p[:-3], p[1:-2], p[2:-1], p[3:]
    v_begin = (c - a) / (2.0 * knot_period)
    v_end = (d - b) / (2.0 * knot_period)
    curvature = -a + 3.0 * b - 3.0 * c + d  # minus the denominator of eq. (5)
    linear = a - 2.0 * b + c
    scale = np.maximum(np.abs(p).max(initial=0.0), 1.0)
    proper = np.abs(curvature) > 1e-12 * scale
    safe = np.where(proper, curvature, 1.0)
    u_star = -linear / safe
    v_vertex = ((c - a) - linear**2 / safe) / (2.0 * knot_period)
    inside = proper & (u_star > 0.0) & (u_star < 1.0)
    ends = np.where(np.abs(v_end) > np.abs(v_begin), v_end, v_begin)  # ties: the first
    vertex = np.where(inside, v_vertex, 0.0)
    return np.where(np.abs(vertex) > np.abs(ends), vertex, ends)


def derivative_control_points(control_points: np.ndarray, knot_period: float) -> np.ndarray:
    """Control points (p[k+1] - p[k]) / T of the velocity, a quadratic B-spline, (K-1, J).

    By the convex-hull property, bounding these bounds the velocity for all t.
    """
    return np.diff(np.asarray(control_points, float), axis=0) / knot_period


# --- decomposition from raw data (Section 3.1) -----------------------------------------------

def resample(times: np.ndarray, values: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of ``values`` (N, J) at ``new_times``, all joints at once."""
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    i = np.clip(np.searchsorted(times, new_times, side="right") - 1, 0, len(times) - 2)
    w = ((new_times - times[i]) / (times[i + 1] - times[i]))[:, None]
    return (1.0 - w) * values[i] + w * values[i + 1]


def _grid(times: np.ndarray, rate: float) -> tuple[int, float]:
    """Number of knot periods and the period that fits the span of ``times`` at ~``rate``."""
    times = np.asarray(times, float)
    if times.ndim != 1 or len(times) < 2 or np.any(np.diff(times) <= 0):
        raise UserError("sample times must be at least two strictly increasing values")
    if not rate > 0:
        raise UserError(f"control-point rate must be > 0 per second, got {rate}")
    span = times[-1] - times[0]
    n_periods = max(1, int(round(span * rate)))
    return n_periods, span / n_periods


def decompose_conventional(times: np.ndarray, angles: np.ndarray, rate: float) -> Spline:
    """Downsampled samples used directly as control points (Fig. 3a): ``times`` (N,) s,
    ``angles`` (N, J) rad, ``rate`` control points per second.

    Control point ``i`` is centred on the sample at ``t0 + i*T``, so the curve only spans
    ``[t0 + T, t_end - T]`` and misses the end points.
    """
    n_periods, period = _grid(times, rate)
    if n_periods < 3:
        raise UserError(f"rate {rate}/s gives {n_periods + 1} samples: the conventional "
                        "decomposition needs at least 4")
    samples = resample(times, angles, times[0] + period * np.arange(n_periods + 1))
    return Spline(samples, period, times[0] + period)


def decompose_redundant(times: np.ndarray, angles: np.ndarray, rate: float) -> Spline:
    """The paper's decomposition with a redundant control point at each end (Fig. 2, Fig. 3b).

    The downsampled samples s_0..s_M are the control points, centred on their own times, plus
    one redundant point per end chosen as 2 s_0 - s_1 (and 2 s_M - s_{M-1}), so the curve spans
    exactly ``[t0, t_end]``, starts at s_0 and ends at s_M (with zero acceleration there).
    """
    n_periods, period = _grid(times, rate)
    samples = resample(times, angles, times[0] + period * np.arange(n_periods + 1))
    first = 2.0 * samples[0] - samples[1]
    last = 2.0 * samples[-1] - samples[-2]
    return Spline(np.vstack([first, samples, last]), period, float(times[0]))


def fit_least_squares(times: np.ndarray, angles: np.ndarray, rate: float) -> Spline:
    """Control points minimizing the squared error at every sample over ``[t0, t_end]``
    (``times`` (N,) s, ``angles`` (N, J) rad, ``rate`` control points per second)."""
    n_periods, period = _grid(times, rate)
    angles = np.asarray(angles, float).reshape(len(times), -1)
    basis = collocation_matrix(times, times[0], period, n_periods + 3)
    normal = (basis.T @ basis).tocsc()
    if np.any(normal.diagonal() < 1e-12):
        sample_rate = 1.0 / np.median(np.diff(times))
        raise UserError(f"rate {rate}/s is too high for samples at {sample_rate:.4g}/s: some "
                        "control points touch no sample")
    control_points = scipy.sparse.linalg.spsolve(normal, basis.T @ angles)
    return Spline(np.asarray(control_points).reshape(n_periods + 3, -1), period, float(times[0]))


DECOMPOSITIONS = {
    "redundant": decompose_redundant,
    "conventional": decompose_conventional,
    "least_squares": fit_least_squares,
}


def tracking_error(spline: Spline, times: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Eq. (11): e(n) = |q(n, p) - theta(n)| at every sample, shape (N, J)."""
    return np.abs(spline.evaluate(times) - np.asarray(angles, float).reshape(len(times), -1))


def rms_error(spline: Spline, times: np.ndarray, angles: np.ndarray) -> float:
    """Root mean square of eq. (11)'s error over every sample and joint, rad."""
    return float(np.sqrt((tracking_error(spline, times, angles) ** 2).mean()))


def choose_rate(times: np.ndarray, angles: np.ndarray, threshold: float,
                method: str = "redundant", start: float = 2.0, step: float = 1.0,
                maximum: float | None = None, per_joint: bool = False,
                joint_names: list[str] | None = None) -> float | np.ndarray:
    """Raise the control-point rate (per second) until the error detector (eq. 11) on
    ``times`` (N,) s and ``angles`` (N, J) rad finds no sample above ``threshold`` (rad):
    the lowest such rate for all joints, or (``per_joint``) one rate per joint.

    ``maximum`` defaults to half the sample rate. Raises :class:`UserError` when no rate works.
    """
    decompose = DECOMPOSITIONS[method]
    angles = np.asarray(angles, float).reshape(len(times), -1)
    if maximum is None:
        maximum = 0.5 / np.median(np.diff(times))
    rates = np.full(angles.shape[1], np.nan)
    rate = start
    while rate <= maximum + 1e-9:
        worst = tracking_error(decompose(times, angles, rate), times, angles).max(axis=0)
        rates[np.isnan(rates) & (worst <= threshold)] = rate
        if not np.isnan(rates).any():
            return rates if per_joint else float(rates.max())
        rate += step
    bad = np.flatnonzero(np.isnan(rates))
    names = [joint_names[j] if joint_names else str(j) for j in bad]
    raise UserError(f"no control-point rate up to {maximum:.4g}/s keeps the {method} "
                    f"decomposition within {threshold} rad for joint(s) {', '.join(names)}")


# --- hierarchical decomposition (Section 4.2) ------------------------------------------------

def subdivide(spline: Spline) -> Spline:
    """Eqs. (17)-(18): halve the knot period; the ``2K - 3`` new control points describe the
    very same curve on the same domain.

    hp_i = sum_j h_{i-2j} p_j is the convolution of the zero-upsampled control points with h;
    the new point ``m`` is ``hp_{m+3}`` (the others belong to periods outside the domain).
    """
    p = spline.control_points
    upsampled = np.zeros((2 * p.shape[0] - 1, p.shape[1]))
    upsampled[::2] = p
    hp = np.apply_along_axis(np.convolve, 0, upsampled, HALF_WIDTH)
    return Spline(hp[3 : 2 * p.shape[0]], spline.knot_period / 2.0, spline.start_time)
