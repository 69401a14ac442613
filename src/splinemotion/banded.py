"""Terms on 4 consecutive control points, and the banded systems they make.

A uniform cubic B-spline's value, velocity and acceleration at any time depend on the 4
control points of its segment (eq. 1), so every sample of the tracking error, every torque
point and every contact is a *window*: rows whose Jacobian touches control points
``first .. first + 3`` only. With the ``K x J`` control points stored time-major (control
point ``k``'s joints at ``k J .. k J + J - 1``), a sum of windows' ``A' diag(w) A`` is a
symmetric band matrix of half-bandwidth ``4 J - 1``, factored by LAPACK's banded Cholesky
(``scipy.linalg.cholesky_banded``) in O(K J^3) instead of a general sparse factorization.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

WIDTH = 4  # control points a window touches


@dataclass
class Windows:
    """Rows ``value`` (n, r), each window's on control points ``first[i] .. first[i] + 3``,
    with Jacobian ``jacobian`` (n, r, 4, J) with respect to those 4 control points; or, for
    rows that each move one joint (r = J, row j on joint j), its coefficients ``per_joint``
    (n, 4, J); or, for rows of the posture at one time q = sum_c w_c p[first + c] (contacts,
    hands), ``posture``: its B-spline weights w (n, 4) and the rows' Jacobian with respect
    to q (n, r, J). All None when only the values were asked for. ``linear``: the rows are
    linear in the control points."""

    first: np.ndarray
    value: np.ndarray
    jacobian: np.ndarray | None = None
    per_joint: np.ndarray | None = None
    linear: bool = False
    posture: tuple[np.ndarray, np.ndarray] | None = None

    def dense_jacobian(self) -> np.ndarray:
        """The Jacobian (n, r, 4, J); a ValueError for windows with values only."""
        if self.posture is not None:
            w, G = self.posture
            return w[:, None, :, None] * G[:, :, None, :]
        if self.jacobian is None:
            raise ValueError("these windows carry values only, no Jacobian")
        return self.jacobian

    def apply(self, step: np.ndarray) -> np.ndarray:
        """The rows' first-order change (n, r) for a step of the control points (K, J)."""
        gathered = step[_gather(self.first)]
        if self.per_joint is not None:
            return np.einsum("ncj,ncj->nj", self.per_joint, gathered)
        if self.posture is not None:  # the posture's step, then the rows'
            w, G = self.posture
            return np.einsum("nrj,nj->nr", G, np.einsum("nc,ncj->nj", w, gathered))
        return np.einsum("nrcj,ncj->nr", self.dense_jacobian(), gathered)

    def transpose_apply(self, weights: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """``A' weights`` for row weights (n, r), as control points (K, J)."""
        if self.per_joint is not None:
            spread = self.per_joint * weights[:, None, :]
        elif self.posture is not None:
            w, G = self.posture
            spread = w[:, :, None] * np.einsum("nrj,nr->nj", G, weights)[:, None, :]
        else:
            spread = np.einsum("nrcj,nr->ncj", self.dense_jacobian(), weights)
        J = shape[1]
        index = (_gather(self.first)[:, :, None] * J + np.arange(J)).ravel()
        return np.bincount(index, spread.ravel(), minlength=shape[0] * J).reshape(shape)


def _run_order(first: np.ndarray) -> np.ndarray | slice:
    """The order that sorts ``first`` (``slice(None)`` when already sorted: views, no
    copies)."""
    first = np.asarray(first)
    if (first[1:] >= first[:-1]).all():
        return slice(None)
    return np.argsort(first, kind="stable")


def _layer_order(first: np.ndarray) -> tuple[np.ndarray | slice, np.ndarray]:
    """The windows ordered in layers (the first window of each start, then the second of
    each start that has two, ...), each layer sorted by start: within a layer no two
    windows share a start, so its blocks add with plain ``+=`` (numpy's ``reduceat`` over
    the windows, which this replaces, cost more than the block products themselves).
    Returns the order and the layers' bounds into it."""
    first = np.asarray(first)
    order = _run_order(first)
    sorted_first = first[order]
    change = np.r_[True, sorted_first[1:] != sorted_first[:-1]]
    starts = np.flatnonzero(change)
    slot = np.arange(len(first)) - starts[np.cumsum(change) - 1]
    if len(starts) == len(first):
        return order, np.array([0, len(first)])
    by_slot = np.argsort(slot, kind="stable")  # stable: each layer stays sorted by start
    layered = by_slot if isinstance(order, slice) else order[by_slot]
    return layered, np.searchsorted(slot[by_slot], np.arange(int(slot.max()) + 2))


def _gather(first: np.ndarray) -> np.ndarray:
    return np.asarray(first)[:, None] + np.arange(WIDTH)


class BandMatrix:
    """A symmetric (K J x K J) matrix of half-bandwidth ``4 J - 1`` over K x J control
    points, held as its lower blocks: ``blocks[k, d]`` (J x J) is the block of control
    point k + d's rows and control point k's columns, d = 0..3. Until a term couples two
    joints it holds only the blocks' diagonals (K, 4, J) (the ``diagonals`` argument; angle,
    velocity and acceleration rows and objective 12 never couple them: an iteration of the
    kinematic-only problem then copies and factors K 4 J numbers, not K 4 J^2); reading
    ``blocks`` holds them all from then on."""

    def __init__(self, shape: tuple[int, int], blocks: np.ndarray | None = None,
                 diagonals: np.ndarray | None = None):
        self.shape = shape
        K, J = shape
        #: whether all the blocks are held (a term may couple two joints)
        self.coupled = blocks is not None
        # the blocks (K, 4, J, J) if coupled, else their diagonals (K, 4, J)
        self._held: np.ndarray = blocks if blocks is not None else (
            np.zeros((K, WIDTH, J)) if diagonals is None else diagonals)

    @property
    def blocks(self) -> np.ndarray:
        """The lower blocks (K, 4, J, J), all held from the first read on."""
        if not self.coupled:
            self._held, self.coupled = self._full(), True
        return self._held

    def _full(self) -> np.ndarray:
        if self.coupled:
            return self._held
        K, J = self.shape
        index = np.arange(J)
        full = np.zeros((K, WIDTH, J, J))
        full[:, :, index, index] = self._held
        return full

    def copy(self) -> BandMatrix:
        if self.coupled:
            return BandMatrix(self.shape, self._held.copy())
        return BandMatrix(self.shape, diagonals=self._held.copy())

    def finite(self) -> bool:
        return bool(np.isfinite(self._held).all())

    def diagonal_scale(self) -> float:
        """The largest magnitude in the diagonal blocks (0 if empty)."""
        return float(np.abs(self._held[:, 0]).max(initial=0.0))

    def add_gram(self, windows: Windows, weights: np.ndarray) -> None:
        """Add ``A' diag(weights) A`` of the windows' rows (weights (n, r), >= 0), block
        by block, never a dense (K J x K J) matrix: rows that each move one joint on the
        blocks' diagonals; rows of one posture with fewer than two windows per start as
        (J x J) products per window; other rows stacked per start."""
        if not len(windows.first):
            return
        if windows.per_joint is not None:
            self._add_per_joint(windows.first, windows.per_joint, weights)
        elif windows.posture is not None and 2 * np.unique(windows.first).size > len(
                windows.first):
            self._add_posture(windows.first, *windows.posture, weights)
        else:
            self._add_stacked(windows, weights)

    def _add_per_joint(self, first: np.ndarray, per_joint: np.ndarray,
                       weights: np.ndarray) -> None:
        order, layers = _layer_order(first)
        per_joint = per_joint[order]
        weighted = per_joint * weights[order][:, None, :]
        K, J = self.shape
        diagonals = np.zeros((K, WIDTH, J)) if self.coupled else self._held
        _add_blocks(diagonals, first[order], layers,
                    lambda d, b: weighted[:, b + d] * per_joint[:, b])
        if self.coupled:
            index = np.arange(J)
            self._held[:, :, index, index] += diagonals

    def _add_posture(self, first: np.ndarray, basis: np.ndarray, jacobian: np.ndarray,
                     weights: np.ndarray) -> None:
        """Block (c, b) = w_c w_b G' diag(weights) G: one (J x J) product per window (the
        hand term's samples, 1.5 per start at 10 s: stacked, each start's (4 J x 4 J)
        product cost more)."""
        order, layers = _layer_order(first)
        w, right = basis[order], jacobian[order]  # (n, 4), (n, r, J)
        gram = np.matmul((right * weights[order][:, :, None]).transpose(0, 2, 1), right)
        _add_blocks(self.blocks, first[order], layers,
                    lambda d, b: (w[:, b + d] * w[:, b])[:, None, None] * gram)

    def _add_stacked(self, windows: Windows, weights: np.ndarray) -> None:
        """The rows of the windows on one start stacked, sqrt(weights) times their Jacobian
        (S r, 4 J), S the median number of windows per start (more: further stacks): one
        (4 J x S r) @ (S r x 4 J) product per stack. 10 s of motion, Talos: 606 torque points
        13.7 -> 6.6 ms (10 (J x r) @ (r x J) products per window before), 558 contacts on 92
        starts 3.2 -> 2.2 ms (the posture's products)."""
        blocks, J = self.blocks, self.shape[1]
        n, r = weights.shape
        order = _run_order(windows.first)
        first = windows.first[order]
        scaled = (np.sqrt(weights)[:, :, None, None] * windows.dense_jacobian()).reshape(
            n, r, WIDTH * J)[order]
        change = np.r_[True, first[1:] != first[:-1]]
        run = np.cumsum(change) - 1
        starts = np.flatnonzero(change)
        rank = np.arange(n) - starts[run]  # the window's place among those on its start
        depth = max(int(np.median(np.diff(np.r_[starts, n]))), 1)
        for stack in range(int(rank.max()) // depth + 1):
            chosen = np.flatnonzero(rank // depth == stack)
            # each start's first window among the chosen (their runs are sorted)
            opens = np.r_[True, np.diff(run[chosen]) > 0]
            group = np.cumsum(opens) - 1
            padded = np.zeros((int(group[-1]) + 1, depth, r, WIDTH * J))
            padded[group, rank[chosen] % depth] = scaled[chosen]
            rows = padded.reshape(len(padded), depth * r, WIDTH * J)
            gram = np.matmul(rows.transpose(0, 2, 1), rows)  # (stacks, 4 J, 4 J)
            at = first[chosen][opens]  # each stack's start
            consecutive = at[-1] - at[0] == len(at) - 1
            for d in range(WIDTH):
                for b in range(WIDTH - d):
                    target = slice(at[0] + b, at[-1] + b + 1) if consecutive else at + b
                    blocks[target, d] += gram[:, (b + d) * J:(b + d + 1) * J,
                                              b * J:(b + 1) * J]

    def add_diagonal(self, values: np.ndarray) -> None:
        K, J = self.shape
        if not self.coupled:
            self._held[:, 0] += np.reshape(values, (K, J))
            return
        index = np.arange(J)
        self._held[:, 0, index, index] += np.reshape(values, (K, J))

    @property
    def band(self) -> np.ndarray:
        """LAPACK's lower band storage (4J, K J): ``band[i - j, j] = A[i, j]``."""
        K, J = self.shape
        source, target = _band_entries(K, J)
        band = np.zeros((WIDTH * J, K * J))
        band.ravel()[target] = self._full().ravel()[source]
        return band

    def dense(self) -> np.ndarray:
        """The full matrix (for tests and small problems)."""
        band = self.band
        size = band.shape[1]
        out = np.zeros((size, size))
        for offset, values in enumerate(band):
            index = np.arange(size - offset)
            out[index + offset, index] = values[: size - offset]
        return out + np.tril(out, -1).T

    def factor(self) -> Factor:
        """The banded Cholesky factor; ``numpy.linalg.LinAlgError`` if A is not positive
        definite. When no term couples two joints (``coupled`` False) the joints are
        factored apart, joint-major with half-bandwidth 3 (K J 16 flops instead of
        K J (4 J)^2)."""
        K, J = self.shape
        if J == 1 or self.coupled:
            return Factor(self.shape, scipy.linalg.cholesky_banded(
                self.band, lower=True, check_finite=False), joint_major=False)
        band = np.zeros((WIDTH, J, K))  # band[d, j, k] = A[(j, k + d), (j, k)]
        for d in range(WIDTH):
            band[d, :, : K - d] = self._held[: K - d, d].T
        return Factor(self.shape, scipy.linalg.cholesky_banded(
            band.reshape(WIDTH, J * K), lower=True, check_finite=False), joint_major=True)


def _add_blocks(target: np.ndarray, first: np.ndarray, layers: np.ndarray, block) -> None:
    """Add ``block(d, b)`` (n, ...) of every window to ``target[first + b, d]`` (``target``
    (K, 4, ...): the lower blocks, or their diagonals); ``first`` in layers
    (``_layer_order``, bounds ``layers``): no two windows of a layer share a start."""
    cuts = []
    for low, high in zip(layers[:-1], layers[1:]):
        at = first[low:high]
        # consecutive starts (the common case): slices instead of index arrays
        run = at[-1] - at[0] == len(at) - 1
        cuts.append((low, high, at, run))
    for d in range(WIDTH):
        for b in range(WIDTH - d):
            values = block(d, b)
            for low, high, at, run in cuts:
                rows = slice(at[0] + b, at[-1] + b + 1) if run else at + b
                target[rows, d] += values[low:high]


@dataclass
class Factor:
    shape: tuple[int, int]
    lower: np.ndarray
    joint_major: bool  # the factor of the joints apart (``BandMatrix.factor``)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A^-1 rhs for control points rhs (K, J)."""
        rhs = np.asarray(rhs, float)
        if not self.joint_major:
            return scipy.linalg.cho_solve_banded((self.lower, True), rhs.ravel(),
                                                 check_finite=False).reshape(self.shape)
        K, J = self.shape
        return scipy.linalg.cho_solve_banded((self.lower, True), rhs.T.ravel(),
                                             check_finite=False).reshape(J, K).T


@functools.cache
def _band_entries(K: int, J: int) -> tuple[np.ndarray, np.ndarray]:
    """Where each lower-block entry (k, d, r, c) that lies in the band goes in the flattened
    band storage: (indices into ``blocks``, indices into ``band``)."""
    k, d, r, c = np.meshgrid(np.arange(K), np.arange(WIDTH), np.arange(J), np.arange(J),
                             indexing="ij")
    keep = (k + d < K) & ((d > 0) | (r >= c))
    source = np.flatnonzero(keep)
    target = (d * J + r - c) * (K * J) + k * J + c
    return source, target.ravel()[source]
