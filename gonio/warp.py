"""The continuous 2-D warp of the RGL material format, both ways, with its interpolation between slices.

A density given by its values on a ``H x W`` grid of the unit square
(bilinear between them) defines a warp of the square onto itself: the
inverse of its marginal cumulative over rows (y), then of the conditional
over columns (x) at that y, both of the bilinear interpolant exactly. Uniform
points go to points of that density; its inverse takes a point back to the
sample it came from. This is Mitsuba 3's ``Marginal2D`` with
``Continuous = true`` (``include/mitsuba/core/distr_2d.h``), which its
``measured`` BSDF and pbrt-v4's read RGL files with (Dupuy and Jakob 2018):
the ``vndf`` field of a file is such a density, one slice per incident
node, and ``spectra`` and ``ndf`` are read by the same bilinear rule
(:func:`bilinear`). Where a point lies between the nodes of the slices'
parameters (the incident direction), every table it reads (density,
cumulatives, values) is interpolated linearly between the slices about it
(:func:`parameter_weights`), as Mitsuba does; so that a file read here and
by Mitsuba gives the same numbers, these functions follow Mitsuba's
arithmetic step by step (in double precision where it uses single).

Shapes: a warp of ``S`` slices holds ``density (S, H, W)``, each slice
normalised to integrate to 1; ``conditional (S, H, W - 1)``, the cumulative
along each row; ``marginal (S, H - 1)``, the cumulative over rows. Points
come with ``slices (m, K)`` and ``weights (m, K)``: the slices each point
reads and their weights (``K = 1`` for a point on a node).

References
----------
- Dupuy, J. and Jakob, W. (2018). An adaptive parameterization for efficient
  material acquisition and rendering. ACM Transactions on Graphics 37(6).
- Jakob, W. et al. (2022). Mitsuba 3 renderer, ``distr_2d.h`` and ``measured.cpp``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

EPSILON = 2.0**-24  # Mitsuba's dr::Epsilon<float>: samples are kept this far inside (0, 1)


@dataclass(frozen=True)
class Warp:
    """A warp of ``S`` slices (module docstring): ``density (S, H, W)``, ``conditional``, ``marginal``."""

    density: np.ndarray
    conditional: np.ndarray
    marginal: np.ndarray

    @classmethod
    def of(cls, data: np.ndarray) -> Warp:
        """The warp of densities ``data (S, H, W)`` (any positive scale; Mitsuba's construction, normalised)."""
        data = np.asarray(data, np.float64).reshape((-1, *np.shape(data)[-2:]))
        H, W = data.shape[1:]
        if H < 2 or W < 2:
            raise ValueError(f"a warp needs at least 2 x 2 values, got {H} x {W}")
        conditional = np.cumsum(0.5 / (W - 1) * (data[:, :, :-1] + data[:, :, 1:]), axis=2)
        rows = conditional[:, :, -1]
        marginal = np.cumsum(0.5 / (H - 1) * (rows[:, :-1] + rows[:, 1:]), axis=1)
        norm = 1.0 / marginal[:, -1]
        return cls(data * norm[:, None, None], conditional * norm[:, None, None], marginal * norm[:, None])

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of each slice's grid."""
        return self.density.shape[1:]

    def invert(self, u: np.ndarray, slices=0, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """The samples that warp to points ``u (m, 2)`` (x, y), and the density there. ``-> (m, 2), (m,)``

        ``slices``, ``weights``: one slice for all points (an int), or ``(m, K)`` per point (module docstring).
        """
        u = np.ascontiguousarray(np.reshape(u, (-1, 2)), np.float64)
        out, pdf = np.empty_like(u), np.empty(len(u))
        _invert(self.density, self.conditional, self.marginal, u, *_per_point(slices, weights, len(u)), out, pdf)
        return out, pdf

    def sample(self, s: np.ndarray, slices=0, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``s (m, 2)`` warped to points of the density, and the density there. ``-> (m, 2), (m,)``"""
        s = np.ascontiguousarray(np.reshape(s, (-1, 2)), np.float64)
        out, pdf = np.empty_like(s), np.empty(len(s))
        _sample(self.density, self.conditional, self.marginal, s, *_per_point(slices, weights, len(s)), out, pdf)
        return out, pdf


def _per_point(slices, weights, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``slices`` and ``weights`` as ``(m, K)`` arrays: one slice (an int) for every point, or per point."""
    if np.ndim(slices) == 0:
        return np.full((m, 1), int(slices), np.int64), np.ones((m, 1))
    slices, weights = np.asarray(slices, np.int64), np.asarray(weights, np.float64)
    return np.ascontiguousarray(np.broadcast_to(slices, (m, slices.shape[-1]))), np.ascontiguousarray(
        np.broadcast_to(weights, (m, weights.shape[-1]))
    )


def bilinear(values: np.ndarray, s: np.ndarray, slices=0, weights=None, square: bool = False) -> np.ndarray:
    """``values (S, H, W)`` at points ``s (m, 2)`` (x, y): bilinear in each slice, then weighted over slices.

    Mitsuba's ``Marginal2D::eval`` (unnormalised data): the points are
    clamped to the unit square first. ``square``: every weight squared, the
    variance of the result from independent ``values`` that are variances. ``-> (m,)``
    """
    s = np.ascontiguousarray(np.reshape(s, (-1, 2)), np.float64)
    out = np.empty(len(s))
    values = np.ascontiguousarray(np.reshape(values, (-1, *np.shape(values)[-2:])), np.float64)
    slices, weights = _per_point(slices, weights, len(s))
    _bilinear(values, s, slices, weights * weights if square else weights, square, out)
    return out


def parameter_weights(nodes: list[np.ndarray], params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The slices about each point of parameters ``params (m, D)`` and their weights, as Mitsuba finds them.

    ``nodes``: per parameter, its node values (increasing); slices are
    numbered with the first parameter outermost (C order of ``N0 x N1 x ...``).
    Along each parameter the interval is found as ``math::find_interval``
    does (clamped to the first and last) and its weight clipped to [0, 1]; a
    parameter with one node takes it whole. ``-> (m, 2^D) int, (m, 2^D) float``
    """
    params = np.atleast_2d(np.asarray(params, np.float64))
    m = len(params)
    slices, weights = np.zeros((m, 1), np.int64), np.ones((m, 1))
    for d, values in enumerate(nodes):
        values = np.asarray(values, np.float64)
        stride = int(np.prod([len(v) for v in nodes[d + 1 :]], dtype=np.int64))
        if len(values) == 1:
            continue  # one node: weight 1 on it, no offset (its stride is 0 in Mitsuba)
        p = params[:, d]
        i = np.clip(np.searchsorted(values, p, side="left"), 1, len(values) - 1) - 1
        t = np.clip((p - values[i]) / (values[i + 1] - values[i]), 0.0, 1.0)
        slices = np.concatenate([slices + (i * stride)[:, None], slices + ((i + 1) * stride)[:, None]], axis=1)
        weights = np.concatenate([weights * (1 - t)[:, None], weights * t[:, None]], axis=1)
    return slices, weights


@numba.njit(nogil=True, cache=True, inline="always")
def _at(table, slices, weights, r, i, j):
    """``table[slice, i, j]`` weighted over the point's slices (Mitsuba's ``lookup``)."""
    total = 0.0
    for k in range(slices.shape[1]):
        total += weights[r, k] * table[slices[r, k], i, j]
    return total


@numba.njit(nogil=True, cache=True, inline="always")
def _patch(x, y, H, W):
    """The bilinear patch of a point of the unit square (clamped to it) on an ``H x W`` grid, and where in it."""
    x, y = min(max(x, 0.0), 1.0) * (W - 1), min(max(y, 0.0), 1.0) * (H - 1)
    px, py = min(int(x), W - 2), min(int(y), H - 2)
    return px, py, x - px, y - py


@numba.njit(nogil=True, cache=True, inline="always")
def _corners(table, slices, weights, r, i, j):
    """The four values about patch (i, j), weighted over the point's slices: v00, v10 (j + 1), v01 (i + 1), v11."""
    return (
        _at(table, slices, weights, r, i, j),
        _at(table, slices, weights, r, i, j + 1),
        _at(table, slices, weights, r, i + 1, j),
        _at(table, slices, weights, r, i + 1, j + 1),
    )


@numba.njit(nogil=True, cache=True, inline="always")
def _at1(table, slices, weights, r, i):
    total = 0.0
    for k in range(slices.shape[1]):
        total += weights[r, k] * table[slices[r, k], i]
    return total


@numba.njit(nogil=True, cache=True, inline="always")
def _segment(sample, inv_width, v0, v1):
    """Mitsuba's ``sample_segment``: where the integral of lerp(v0, v1) over [0, t] / width reaches ``sample``."""
    non_const = abs(v0 - v1) > 1e-4 * (v0 + v1)
    divisor = (v0 - v1) if non_const else (v0 + v1)
    sample *= 2.0 * inv_width
    if non_const:
        sample = v0 - math.sqrt(max(v0 * v0 + sample * (v1 - v0), 0.0))
    if divisor != 0.0:
        sample /= divisor
    return sample


@numba.njit(nogil=True, cache=True)
def invert_one(density, conditional, marginal, ux, uy):
    """The sample of the point (ux, uy) in slice 0 of a warp (:meth:`Warp.invert` of one point, no weights)."""
    H, W = density.shape[1], density.shape[2]
    px, py, fx, fy = _patch(ux, uy, H, W)
    c0 = density[0, py, px] + (density[0, py + 1, px] - density[0, py, px]) * fy
    c1 = density[0, py, px + 1] + (density[0, py + 1, px + 1] - density[0, py, px + 1]) * fy
    sx = fx * (c0 + (c1 - c0) * 0.5 * fx) / (W - 1)
    if px > 0:
        a, b = conditional[0, py, px - 1], conditional[0, py + 1, px - 1]
        sx += a + (b - a) * fy
    r0, r1 = conditional[0, py, W - 2], conditional[0, py + 1, W - 2]
    sx /= r0 + (r1 - r0) * fy
    sy = fy * (r0 + (r1 - r0) * 0.5 * fy) / (H - 1)
    if py > 0:
        sy += marginal[0, py - 1]
    return sx, sy


@numba.njit(nogil=True, cache=True)
def _invert(density, conditional, marginal, u, slices, weights, out, pdf):
    H, W = density.shape[1], density.shape[2]
    for r in range(len(u)):
        px, py, fx, fy = _patch(u[r, 0], u[r, 1], H, W)
        v00, v10, v01, v11 = _corners(density, slices, weights, r, py, px)
        c0, c1 = v00 + (v01 - v00) * fy, v10 + (v11 - v10) * fy
        pdf[r] = c0 + (c1 - c0) * fx
        sx = fx * (c0 + (c1 - c0) * 0.5 * fx) / (W - 1)  # invert_segment
        if px > 0:
            a = _at(conditional, slices, weights, r, py, px - 1)
            b = _at(conditional, slices, weights, r, py + 1, px - 1)
            sx += a + (b - a) * fy
        r0 = _at(conditional, slices, weights, r, py, W - 2)
        r1 = _at(conditional, slices, weights, r, py + 1, W - 2)
        sx /= r0 + (r1 - r0) * fy
        sy = fy * (r0 + (r1 - r0) * 0.5 * fy) / (H - 1)
        if py > 0:
            sy += _at1(marginal, slices, weights, r, py - 1)
        out[r, 0], out[r, 1] = sx, sy


@numba.njit(nogil=True, cache=True)
def _sample(density, conditional, marginal, s, slices, weights, out, pdf):
    H, W = density.shape[1], density.shape[2]
    for r in range(len(s)):
        sx = min(max(s[r, 0], EPSILON), 1.0 - EPSILON)
        sy = min(max(s[r, 1], EPSILON), 1.0 - EPSILON)
        row = H - 2  # the first row whose cumulative reaches sy (binary search)
        lo, hi = 0, H - 2
        while lo < hi:
            mid = (lo + hi) // 2
            if _at1(marginal, slices, weights, r, mid) < sy:
                lo = mid + 1
            else:
                hi = mid
        row = lo
        if row > 0:
            sy -= _at1(marginal, slices, weights, r, row - 1)
        r0 = _at(conditional, slices, weights, r, row, W - 2)
        r1 = _at(conditional, slices, weights, r, row + 1, W - 2)
        ty = _segment(sy, H - 1.0, r0, r1)
        sx *= r0 + (r1 - r0) * ty
        lo, hi = 0, W - 1  # the first column whose cumulative at ty reaches sx
        while lo < hi:
            mid = (lo + hi) // 2
            a = _at(conditional, slices, weights, r, row, mid)
            b = _at(conditional, slices, weights, r, row + 1, mid)
            if a + (b - a) * ty < sx:
                lo = mid + 1
            else:
                hi = mid
        col = min(lo, W - 2)
        if col > 0:
            a = _at(conditional, slices, weights, r, row, col - 1)
            b = _at(conditional, slices, weights, r, row + 1, col - 1)
            sx -= a + (b - a) * ty
        v00, v10, v01, v11 = _corners(density, slices, weights, r, row, col)
        c0, c1 = v00 + (v01 - v00) * ty, v10 + (v11 - v10) * ty
        tx = _segment(sx, W - 1.0, c0, c1)
        out[r, 0], out[r, 1] = (col + tx) / (W - 1), (row + ty) / (H - 1)
        pdf[r] = c0 + (c1 - c0) * tx


@numba.njit(nogil=True, cache=True)
def _bilinear(values, s, slices, weights, square, out):
    H, W = values.shape[1], values.shape[2]
    for r in range(len(s)):
        px, py, fx, fy = _patch(s[r, 0], s[r, 1], H, W)
        v00, v10, v01, v11 = _corners(values, slices, weights, r, py, px)
        if square:
            gx, gy = 1 - fx, 1 - fy
            out[r] = v00 * (gx * gy) ** 2 + v10 * (fx * gy) ** 2 + v01 * (gx * fy) ** 2 + v11 * (fx * fy) ** 2
        else:
            out[r] = (v00 + (v10 - v00) * fx) * (1 - fy) + (v01 + (v11 - v01) * fx) * fy
