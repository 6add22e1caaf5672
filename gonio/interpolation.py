"""A table's values between cell centres: continuous, never negative, and keeping every cell's average.

``BRDFTable.eval(..., interpolation="linear")``. Each side of a table (the
incident and the outgoing cells) is a grid in coordinates in which
projected solid angle is uniform: the concentric square (a, b) of
Shirley-Chiu cells, and (sin^2 theta, phi) of rings (uniform and Klems
cells). Along one such coordinate the cumulative of the cell averages is
interpolated by a cubic (Hermite) and its derivative is the value: in a
cell of average ``f``, at ``t`` in [0, 1] across it,

    g(t) = 6 t (1 - t) f + (1 - t)(1 - 3 t) d_0 + t (3 t - 2) d_1,

``d_0``, ``d_1`` the slopes of the cumulative at the cell's edges: the
width-weighted mean of the averages on either side, but at most three
times the smaller (:func:`edge_slope`), and ``f`` itself at the horizon.
So ``g`` is continuous across edges (neighbouring cells share the slope),
averages to ``f`` over the cell (the last two terms average to 0), and is
never negative (the limit keeps the cumulative monotone, Fritsch and
Carlson 1980). Two coordinates are done in two stages, along the inner one
within each of the three rows about the direction, then along the outer
one across them; a table one side at a time. Every stage keeps averages,
so the mean of the result over a pair of cells is the table's value there.

Where neighbouring cells are within a factor 5 of each other the limit is
idle and the rule is linear in the values: the albedo at a direction is
then the same interpolation of the cells' albedos. Beside sharp lobes the
limit acts (without it a lobe one cell wide leaves a negative dip of a sixth
of its value beside it), and the albedo at a direction may stray from its
cells' by a percent or two (1.7% at the pole of the default table, whose
incident cells are wider than its lobe); over whole cells it is the table's.

Rings: the inner coordinate is phi (periodic), the outer sin^2 theta. At
the pole the slope is one number for the whole first ring, so that the
value there does not depend on phi: the ring's mean; but never more than
three times the value at hand, so that a ring of uniform wedges may be
discontinuous at the pole point itself where a wedge is much darker than
the ring. A Klems cap is one cell, and its value at the pole is its own.
Collimated incidence (``directions``) has no extent: the nearest direction.

References
----------
- Fritsch, F. N. and Carlson, R. E. (1980). Monotone piecewise cubic
  interpolation. SIAM Journal on Numerical Analysis 17(2).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .binning import Rings, ShirleyChiu
from .concentric import disk_to_square
from .vec import angles

CHUNK = 1 << 15  # directions interpolated at once (81 cell values each)


def edge_slope(f0, f1, h0, h1):
    """Slope of the cumulative at the edge between cells of averages ``f0, f1`` and widths ``h0, h1``.

    Their width-weighted mean (the slope of the chord through the cells'
    midpoints), limited to three times the smaller, where the cubic
    cumulative stays monotone (Fritsch and Carlson 1980).
    """
    return np.minimum((h1 * f0 + h0 * f1) / (h0 + h1), 3 * np.minimum(f0, f1))


def histopolant(f, d0, d1, t):
    """The value at ``t`` in [0, 1] across a cell of average ``f`` whose edges have slopes ``d0`` and ``d1``."""
    return 6 * t * (1 - t) * f + (1 - t) * (1 - 3 * t) * d0 + t * (3 * t - 2) * d1


def _stage(v, t, h, exists, first_slope=None):
    """Along one coordinate: ``v (..., 3)`` the averages of the cells before, at and after; ``t`` across the middle.

    A missing neighbour (``exists`` False) is the horizon, slope ``f``; or,
    before the first, ``first_slope`` (the pole of rings), at most ``3 f``.
    """
    f = v[..., 1]
    before = f if first_slope is None else np.minimum(first_slope, 3 * f)
    d0 = np.where(exists[..., 0], edge_slope(v[..., 0], f, h[..., 0], h[..., 1]), before)
    d1 = np.where(exists[..., 2], edge_slope(f, v[..., 2], h[..., 1], h[..., 2]), f)
    return histopolant(f, d0, d1, t)


class Stencil:
    """Where directions ``w (..., 3)`` fall in a partition's grid, and the 3 x 3 cells about each.

    ``cells (..., 3, 3)``: rows of the outer coordinate, cells of the inner
    one (-1 beyond the grid); ``t_inner (..., 3)`` per row and ``t_outer
    (...)``: the positions across the middle cells; ``h_inner (..., 3, 3)``,
    ``h_outer (..., 3)``: widths; ``rings``: the outer coordinate starts at
    the pole; ``first_ring`` the cells of the first ring.
    """

    def __init__(self, partition, w: np.ndarray):
        if isinstance(partition, ShirleyChiu):
            self._square(partition.N, *disk_to_square(w[..., 0], w[..., 1]))
        elif isinstance(partition, Rings):
            self._rings(partition, w)
        else:
            raise TypeError(f"no interpolation on {partition.scheme} cells")

    def _square(self, N: int, a: np.ndarray, b: np.ndarray):
        x, y = (a + 1) * (N / 2), (b + 1) * (N / 2)
        ia, ib = np.clip(np.floor(x), 0, N - 1).astype(int), np.clip(np.floor(y), 0, N - 1).astype(int)
        rows, cols = ib[..., None] + np.arange(-1, 2), ia[..., None] + np.arange(-1, 2)
        inside = ((rows >= 0) & (rows < N))[..., :, None] & ((cols >= 0) & (cols < N))[..., None, :]
        self.cells = np.where(inside, rows[..., :, None] * N + cols[..., None, :], -1)
        self.t_inner = np.repeat((x - ia)[..., None], 3, -1)
        self.t_outer = y - ib
        self.h_inner, self.h_outer = np.ones(self.cells.shape), np.ones(rows.shape)
        self.rings, self.first_ring = False, None

    def _rings(self, p: Rings, w: np.ndarray):
        theta, phi = angles(w)
        n_rings, s_edges = len(p.ring_cells), np.sin(p.ring_edges) ** 2
        ring = np.clip(np.searchsorted(p.ring_edges, theta, side="right") - 1, 0, n_rings - 1)
        width = s_edges[ring + 1] - s_edges[ring]
        self.t_outer = np.clip((np.sin(theta) ** 2 - s_edges[ring]) / width, 0.0, 1.0)
        rows = ring[..., None] + np.arange(-1, 2)
        valid = (rows >= 0) & (rows < n_rings)
        r = np.clip(rows, 0, n_rings - 1)
        n = p.ring_cells[r]
        x = phi[..., None] * (n / (2 * np.pi)) - p.phi_offset  # in cells of each row, from the start of its first
        k = np.floor(x).astype(int)
        self.t_inner = x - k
        around = np.mod(k[..., None] + np.arange(-1, 2), n[..., None])
        self.cells = np.where(valid[..., None], p.ring_first[r][..., None] + around, -1)
        self.h_inner = np.broadcast_to((2 * np.pi / n)[..., None], self.cells.shape)
        self.h_outer = np.where(valid, s_edges[r + 1] - s_edges[r], 1.0)
        self.rings, self.first_ring = True, np.arange(p.ring_cells[0])

    def value(self, values: np.ndarray, first_ring: np.ndarray | None = None) -> np.ndarray:
        """The value from ``values (C, ..., 3, 3)``, the averages at :attr:`cells`.

        ``first_ring (C, ..., n_0)``: for rings, the averages of the first ring's cells (the slope at the pole).
        """
        return _value(self, values, first_ring)

    def widened(self, extra: int) -> SimpleNamespace:
        """The stencil's fields with ``extra`` axes after the first, to meet values of more cells at once."""

        def widen(a, trailing):
            a = np.asarray(a)
            return a.reshape(a.shape[:1] + (1,) * extra + a.shape[1 : 1 + trailing])

        return SimpleNamespace(
            cells=widen(self.cells, 2),
            t_inner=widen(self.t_inner, 1),
            t_outer=widen(self.t_outer, 0),
            h_inner=widen(self.h_inner, 2),
            h_outer=widen(self.h_outer, 1),
            rings=self.rings,
        )


def _value(stencil, values, first_ring):
    exists = stencil.cells >= 0
    inner = _stage(values, stencil.t_inner, stencil.h_inner, exists)
    pole = first_ring.mean(axis=-1) if stencil.rings else None
    return _stage(inner, stencil.t_outer, stencil.h_outer, exists[..., 1], pole)


def linear(brdf: np.ndarray, incident, outgoing, wi: np.ndarray, wo: np.ndarray, both: bool = True) -> np.ndarray:
    """``brdf (n_in, n_out, C)`` interpolated at directions ``wi, wo (m, 3)`` (above the horizon). ``-> (m, C)``

    ``both=False``: over the outgoing side only, the incident cell's row as it
    is (so that the albedo at every incident direction is its cell's).
    """
    out = np.empty((len(wi), brdf.shape[-1]))
    for start in range(0, len(wi), CHUNK):
        at = slice(start, start + CHUNK)
        out[at] = _linear(brdf, incident, outgoing, wi[at], wo[at], both)
    return out


def _linear(brdf, incident, outgoing, wi, wo, both):
    table = np.moveaxis(brdf, -1, 0)  # (C, n_in, n_out)
    so = Stencil(outgoing, wo)

    def over_outgoing(rows: np.ndarray) -> np.ndarray:
        """Interpolated over the outgoing side for incident cells ``rows (m, ...)``. ``-> (C, m, ...)``"""
        extra = rows.ndim - 1
        co = np.maximum(so.cells, 0).reshape(so.cells.shape[:1] + (1,) * extra + (3, 3))
        values = table[:, np.maximum(rows, 0)[..., None, None], co]
        first = table[:, :, so.first_ring][:, np.maximum(rows, 0)] if so.rings else None  # the first ring alone
        return _value(so.widened(extra), values, first)

    if not (both and isinstance(incident, (ShirleyChiu, Rings))):  # collimated: the nearest direction
        return over_outgoing(incident.cell_of(wi)).T
    si = Stencil(incident, wi)
    first = over_outgoing(np.broadcast_to(si.first_ring, (len(wi), len(si.first_ring)))) if si.rings else None
    return si.value(over_outgoing(si.cells.reshape(len(wi), 3, 3)), first).T
