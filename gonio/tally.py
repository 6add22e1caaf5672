"""The tally of one set of rays: the sums of their scores, from which the estimator works.

Per piece of surface (the piece a ray's primary first met) and outgoing
bin: the sum of the weights that left through it, and per bin the sum of
their squares (a primary ray's copies added first); per bounce, per fate,
and, when a scene asks, by scattering order on both sides. A
:class:`Tally` is filled by :func:`gonio.simulate` and turned into
additive :class:`gonio.estimate.Moments` (and from them both error bars)
by :meth:`Tally.moments`. The inner loops are numba: each ray adds to a
handful of cells of arrays too large to build index arrays for.
"""

from __future__ import annotations

import numba
import numpy as np

from .estimate import FATES, ORDERS, Moments


class Tally:
    """Sums of the scores of one set of rays: per piece of surface and bin, per bounce, per fate.

    ``w`` is ``None`` for rays that keep all their power: then every sum is
    a count. Arrays over pieces have ``pieces`` rows; ``piece`` arguments
    give the piece of each ray (the piece its primary ray first met).
    """

    def __init__(
        self,
        n_out: int,
        max_bounces: int,
        channels: int,
        pieces: int = 1,
        transmission: bool = False,
        by_order: bool = False,
    ):
        self.n_out = n_out
        self.launched = np.zeros(pieces, np.int64)  # n_b: primary rays whose first contact is in piece b
        self.bins = np.zeros((pieces, n_out, channels))  # S_b per outgoing bin
        self.squares = np.zeros((n_out, channels))  # sum of w^2 per bin (a primary ray's copies added first)
        self.below = np.zeros((pieces, n_out, channels)) if transmission else None  # transmitted, lower cells
        self.below_squares = np.zeros((n_out, channels)) if transmission else None
        self.by_bounce = np.zeros((pieces, max_bounces, channels))
        # the bins again by scattering order (1, 2, >= 3): sums per piece, and squares, when asked for
        self.orders = np.zeros((ORDERS, pieces, n_out, channels)) if by_order else None
        self.order_squares = np.zeros((ORDERS, n_out, channels)) if by_order else None
        below_orders = by_order and transmission
        self.below_orders = np.zeros((ORDERS, pieces, n_out, channels)) if below_orders else None
        self.below_order_squares = np.zeros((ORDERS, n_out, channels)) if below_orders else None
        self.fates = {fate: np.zeros((pieces, channels)) for fate in FATES}
        self._pending = {}  # (sums, squares) name -> [(primary, piece, bin, weights)] of split rays, until settle
        self.seconds = 0.0  # wall time spent tracing these rays (summed over batches run in parallel)

    def moments(self, rays: int = 0, segments: int = 0, first_piece: int = 0) -> Moments:
        """:meth:`Moments.of` this tally (zeros of the right shapes for a new tally)."""
        return Moments.of(self, rays, segments, first_piece)

    def merge(self, other: Tally) -> None:
        self.seconds += other.seconds
        self.launched += other.launched
        for name in (
            "bins",
            "squares",
            "below",
            "below_squares",
            "by_bounce",
            "orders",
            "order_squares",
            "below_orders",
            "below_order_squares",
        ):
            if getattr(self, name) is not None:
                getattr(self, name)[...] += getattr(other, name)
        for fate in FATES:
            self.fates[fate] += other.fates[fate]

    def launch(self, piece: np.ndarray) -> None:
        """Primary rays, by the piece of surface each belongs to."""
        self.launched += np.bincount(piece, minlength=len(self.launched))

    def add(self, fate: str, rays: np.ndarray, w: np.ndarray | None, piece: np.ndarray) -> None:
        """Rays ``rays`` (indices into ``piece`` and ``w``) that end as ``fate`` (one of :data:`FATES`)."""
        if len(rays):
            _add_rows(self.fates[fate], rays, piece, w)

    def absorb(self, lost: np.ndarray, piece: np.ndarray) -> None:
        """Power ``lost (k, C)`` that rays of pieces ``piece (k,)`` left in the facets they hit."""
        _add_rows(self.fates["absorbed"], np.arange(len(piece)), piece, lost)

    def escape(self, bounce: int, cells, rays, w, piece, primary=None) -> None:
        """Rays ``rays`` leaving upward into outgoing ``cells``; ``primary``: the launched ray each is a copy of."""
        if primary is not None:
            p = piece.take(rays)
            we = None if w is None else w.take(rays, axis=0)
            _add_rows(self.by_bounce[:, bounce - 1], np.arange(len(rays)), p, we)
            self._defer("bins", primary.take(rays), p, cells, we)
            if self.orders is not None:
                self._defer(("orders", min(bounce, ORDERS) - 1), primary.take(rays), p, cells, we)
            return
        if w is None:
            _escape_counts(self.bins, self.squares, self.by_bounce, bounce - 1, rays, piece, cells)
        else:
            _escape_weights(self.bins, self.squares, self.by_bounce, bounce - 1, rays, piece, cells, w)
        if self.orders is not None and len(rays):
            k = min(bounce, ORDERS) - 1
            _score(
                self.orders[k],
                self.order_squares[k],
                piece.take(rays),
                cells,
                None if w is None else w.take(rays, axis=0),
            )

    def sink(self, bounce: int, cells, rays, w, piece, primary) -> None:
        """Rays that left through the bottom of the substrate after ``bounce`` hits, binned on the lower hemisphere."""
        p, we = piece.take(rays), w.take(rays, axis=0)
        self._defer("below", primary.take(rays), p, cells, we)
        if self.below_orders is not None:
            self._defer(("below_orders", min(bounce, ORDERS) - 1), primary.take(rays), p, cells, we)

    def _defer(self, name, primary, piece, cells, w) -> None:
        self._pending.setdefault(name, []).append((primary, piece, cells, w))

    def _sums(self, name) -> tuple[np.ndarray, np.ndarray]:
        """The sums and squares a pending name adds to: "bins", "below", or (an order's array, order - 1)."""
        if isinstance(name, tuple):
            array, k = name
            return getattr(self, array)[k], getattr(
                self, "order_squares" if array == "orders" else "below_order_squares"
            )[k]
        return getattr(self, name), getattr(self, "squares" if name == "bins" else "below_squares")

    def settle(self) -> None:
        """Add the pending copies: per (primary ray, bin) first, so that a primary's score is squared whole."""
        for name, records in self._pending.items():
            if not records:
                continue
            primary, piece, cells, we = (np.concatenate(parts) for parts in zip(*records, strict=True))
            pairs, first, inverse = np.unique(primary * self.n_out + cells, return_index=True, return_inverse=True)
            scores = np.stack([np.bincount(inverse, weights=we[:, c]) for c in range(we.shape[1])], -1)
            _score(*self._sums(name), piece[first], pairs % self.n_out, scores)
            records.clear()


@numba.njit(nogil=True, cache=True)
def _score_weights(bins, squares, piece, cell, w):
    for r in range(len(cell)):
        for c in range(w.shape[1]):
            bins[piece[r], cell[r], c] += w[r, c]
            squares[cell[r], c] += w[r, c] * w[r, c]


@numba.njit(nogil=True, cache=True)
def _score_counts(bins, squares, piece, cell):
    for r in range(len(cell)):
        for c in range(bins.shape[2]):
            bins[piece[r], cell[r], c] += 1.0
            squares[cell[r], c] += 1.0


def _score(bins, squares, piece, cell, w) -> None:
    """In place: ``bins[piece, cell] += w`` and ``squares[cell] += w^2`` per ray (``w`` None: counts)."""
    if w is None:
        _score_counts(bins, squares, piece, cell)
    else:
        _score_weights(bins, squares, piece, cell, np.ascontiguousarray(w))


@numba.njit(nogil=True, cache=True)
def _escape_counts(bins, squares, by_bounce, b, rays, piece, cell):
    for r in range(len(rays)):
        p, j = piece[rays[r]], cell[r]
        for c in range(bins.shape[2]):
            bins[p, j, c] += 1.0
            squares[j, c] += 1.0
            by_bounce[p, b, c] += 1.0


@numba.njit(nogil=True, cache=True)
def _escape_weights(bins, squares, by_bounce, b, rays, piece, cell, w):
    for r in range(len(rays)):
        k = rays[r]
        p, j = piece[k], cell[r]
        for c in range(w.shape[1]):
            bins[p, j, c] += w[k, c]
            squares[j, c] += w[k, c] * w[k, c]
            by_bounce[p, b, c] += w[k, c]


@numba.njit(nogil=True, cache=True)
def _rows_weights(target, rays, piece, w):
    for r in range(len(rays)):
        k = rays[r]
        for c in range(w.shape[1]):
            target[piece[k], c] += w[k, c]


@numba.njit(nogil=True, cache=True)
def _rows_counts(target, rays, piece):
    for r in range(len(rays)):
        p = piece[rays[r]]
        for c in range(target.shape[1]):
            target[p, c] += 1.0


def _add_rows(target: np.ndarray, rays: np.ndarray, piece: np.ndarray, w: np.ndarray | None) -> None:
    """In place: ``target[piece[k]] += w[k]`` for each k in ``rays`` (``w`` None: 1).

    ``target (pieces, C)``, possibly a strided view; ``piece (n,)``, ``w (n, C)``.
    """
    if w is None:
        _rows_counts(target, rays, piece)
    else:
        _rows_weights(target, rays, piece, np.ascontiguousarray(w))
