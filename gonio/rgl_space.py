"""The spaces of the RGL material format: its coordinates, the distribution of normals it follows, its sample square.

The format (Dupuy and Jakob 2018; Mitsuba 3's and pbrt-v4's ``measured``)
names directions and half vectors by ``u = sqrt(theta / 90 deg)`` and
``v = (phi + 180 deg) / 360 deg``, and keeps on a grid of (u, v) a
distribution of normals D, its projected area sigma and, per incident
node, the density of a warp (:mod:`gonio.warp`) that carries the unit
square of *samples* onto half vectors. gonio's D is the Beckmann
distribution of the surface's slope covariance (:class:`LobeDistribution`);
the receiver's cells are the squares about the nodes of an ``N x N`` grid
of samples (:class:`SampleGrid`). The layout built on them is
:mod:`gonio.lobe`; the point value read from them, :mod:`gonio.pointvalue`.

References
----------
- Dupuy, J. and Jakob, W. (2018). An adaptive parameterization for efficient
  material acquisition and rendering. ACM Transactions on Graphics 37(6).
- Heitz, E. (2014). Understanding the masking-shadowing function in
  microfacet-based BRDFs. JCGT 3(2). (``int D <w.m> dm = cos(theta) (1 + Lambda(w))``.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial.legendre import leggauss

from .microfacet import Beckmann
from .vec import dot, spherical

GRID = 64  # nodes per side of the grids of D, its projected area and the warp's density
UNIFORM = 0.05  # share of a uniform distribution of normals in the warp's density: every direction gets samples
FLOOR = 1e-3  # ... and in the D the point values are reconstructed with (V = f cos 4 sigma / D stays bounded)
ALPHA_FLOOR = 0.01  # the roughest lobe the grids follow: narrower ones are followed as this
QUADRATURE = 5  # Gauss-Legendre nodes on each piece of a cell (gonio.lobe.RGLReceiver.cell_rule)


def theta2u(theta):
    """RGL's coordinate of an elevation: ``sqrt(theta / (pi / 2))``."""
    return np.sqrt(np.asarray(theta) * (2 / np.pi))


def u2theta(u):
    return np.square(u) * (np.pi / 2)


def phi2u(phi):
    """RGL's coordinate of an azimuth: ``(phi + pi) / (2 pi)``."""
    return (np.asarray(phi) + np.pi) / (2 * np.pi)


def u2phi(u):
    return (2 * np.asarray(u) - 1) * np.pi


def elevation(d: np.ndarray) -> np.ndarray:
    """theta of unit directions ``(..., 3)``, as Mitsuba computes it: ``2 asin(|d - z| / 2)`` (stable near the pole)."""
    return 2 * np.arcsin(np.minimum(0.5 * np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (d[..., 2] - 1) ** 2), 1.0))


def direction(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The direction of RGL coordinates (u, v). ``(...), (...) -> (..., 3)``"""
    return spherical(u2theta(u), u2phi(v))


def gauss(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = leggauss(k)
    return 0.5 * (x + 1), 0.5 * w


def half_vectors(wi: np.ndarray, wo: np.ndarray, relative: bool) -> np.ndarray:
    """RGL's (u, v) of the half vectors of ``wi, wo (m, 3)``, v from wi's azimuth if ``relative``. ``(m, 2)``"""
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    phi = np.arctan2(h[:, 1], h[:, 0])
    if relative:
        phi = phi - np.arctan2(wi[:, 1], wi[:, 0])
    v = phi2u(phi)
    return np.stack([theta2u(elevation(h)), v - np.floor(v)], -1)


def incidence_coordinates(wi: np.ndarray) -> np.ndarray:
    """RGL's (u, v) of incident directions ``(m, 3)``, on the grid of sigma (absolute azimuth, as Mitsuba reads it)."""
    v = phi2u(np.arctan2(wi[:, 1], wi[:, 0]))
    return np.stack([theta2u(elevation(wi)), v - np.floor(v)], -1)


@dataclass(frozen=True)
class LobeDistribution:
    """The distribution of normals a receiver follows: ``(1 - UNIFORM) D_Beckmann + UNIFORM / pi``.

    ``beckmann``: the moment-matched Beckmann distribution of the surface's
    facet slopes (:func:`gonio.surface.surface_stats`), rough at least
    :data:`ALPHA_FLOOR`; isotropic (the RMS of both axes) for an isotropic
    table, whose outgoing azimuths are relative to the incidence.
    """

    beckmann: Beckmann

    @classmethod
    def of_surface(cls, heightfield, isotropic: bool) -> LobeDistribution:
        from .surface import surface_stats  # the mesh's statistics, needed once when a layout is made

        stats = surface_stats(heightfield)
        ax, ay = (max(a, ALPHA_FLOOR) for a in stats.alpha_principal)
        if isotropic:
            mean = float(np.sqrt((ax * ax + ay * ay) / 2))
            return cls(Beckmann(mean, mean))
        return cls(Beckmann(ax, ay, np.radians(stats.rotation_deg)))

    def D(self, m: np.ndarray) -> np.ndarray:
        """The D of the reconstruction (the file's ``ndf``): ``(1 - FLOOR) D_Beckmann + FLOOR / pi``."""
        return (1 - FLOOR) * self.beckmann.D(m) + FLOOR / np.pi * (m[..., 2] > 0)

    def sigma(self, w: np.ndarray) -> np.ndarray:
        """The projected area ``int D(m) <w.m> dm`` of the normals seen from ``w``: Smith's ``cos(1 + Lambda)``."""
        cos = np.maximum(w[..., 2], 0.0)
        with np.errstate(invalid="ignore", over="ignore"):
            beckmann = np.where(cos > 1e-12, cos * (1 + self.beckmann.Lambda(w)), 0.0)
        if np.any(cos <= 1e-12):  # the horizon: the limit of cos (1 + Lambda), the mean |slope| across it
            grazing = np.stack([w[..., 0], w[..., 1], np.full(cos.shape, 1e-9)], -1)
            beckmann = np.where(cos > 1e-12, beckmann, 1e-9 * (1 + self.beckmann.Lambda(grazing)))
        return (1 - FLOOR) * beckmann + FLOOR * (1 + cos) / 2

    def grids(self) -> tuple[np.ndarray, np.ndarray]:
        """``ndf`` on the half-vector grid and ``sigma`` on the incidence grid, ``(GRID, GRID)`` float32 each.

        Rows are v (azimuth), columns u (elevation), as the RGL format lays them out.
        """
        u = np.linspace(0.0, 1.0, GRID)
        U, V = np.meshgrid(u, u)
        w = direction(U, V)
        return self.D(w).astype(np.float32), self.sigma(w).astype(np.float32)

    def vndf(self, wi: np.ndarray) -> np.ndarray:
        """The warp's density for incidence ``wi``, on the half-vector grid: ``D(m) <wi.m> G1(wo)``. ``(GRID, GRID)``

        With the Jacobian ``2 pi^2 u sin(theta_m)`` of (u, v), since the warp is a
        density in them. The uniform part is neither masked nor cut at the
        horizon: every direction keeps a share, and the density does not
        vanish where the horizon crosses the grid (the warp would there
        stretch a sliver of samples over a band of directions).
        """
        u = np.linspace(0.0, 1.0, GRID)
        U, V = np.meshgrid(u, u)
        m = direction(U, V)
        cos_h = dot(m, wi)
        wo = 2 * cos_h[..., None] * m - wi
        up = (wo[..., 2] > 0) & (cos_h > 0)
        seen = (1 - UNIFORM) * self.beckmann.D(m) * np.where(up, self.beckmann.G1(np.where(up[..., None], wo, m)), 0.0)
        density = (seen + UNIFORM / np.pi) * np.maximum(cos_h, 0.0)
        return (density * 2 * np.pi**2 * U * np.sin(u2theta(U))).astype(np.float32)


@dataclass(frozen=True)
class SampleGrid:
    """The ``N x N`` nodes of the sample square and the cells about them; ``fold``: only rows with v >= 1/2.

    Cell ``k`` is the node in row ``first_row + k // N`` (v), column ``k % N`` (u). Folded, a cell off the
    middle row also holds its mirror image ``v -> 1 - v`` (:attr:`twinned`).
    """

    N: int
    fold: bool

    @property
    def first_row(self) -> int:
        return self.N // 2 if self.fold else 0

    @property
    def n(self) -> int:
        return (self.N - self.first_row) * self.N

    def rows(self) -> np.ndarray:
        return self.first_row + np.arange(self.n) // self.N

    def columns(self) -> np.ndarray:
        return np.arange(self.n) % self.N

    def twinned(self) -> np.ndarray:
        """``(n,) bool``: cells that hold their mirror image too (folded, off the middle row)."""
        return self.fold & (2 * self.rows() != self.N - 1)

    def nodes(self) -> np.ndarray:
        """The sample of each cell's node, ``(n, 2)`` (x, y)."""
        return np.stack([self.columns(), self.rows()], -1) / (self.N - 1)

    def cell_of(self, s: np.ndarray) -> np.ndarray:
        """The cell that holds each sample ``s (m, 2)``: its nearest node (the mirror's when folded). ``(m,) int``"""
        a = np.clip(np.rint(s[:, 0] * (self.N - 1)), 0, self.N - 1).astype(np.int64)
        b = np.clip(np.rint(s[:, 1] * (self.N - 1)), 0, self.N - 1).astype(np.int64)
        if self.fold:
            b = np.maximum(b, self.N - 1 - b)
        return (b - self.first_row) * self.N + a

    def pool(self, values: np.ndarray, turning: np.ndarray | None = None) -> np.ndarray:
        """Per-cell ``values (n_in, n, ...)`` summed over the cells whose nodes are one direction, per cell.

        The first column (the pole of the half vectors) is one group; unfolded, so are the first and
        last rows of each other column (v = 0 and v = 1, one azimuth). ``turning (n_in,) bool``: incident
        nodes whose data cannot depend on the azimuth (normal incidence on an isotropic table, whose
        azimuths from the incidence mean nothing there): each column one group.
        """
        out = np.array(values, float)
        pole = self.columns() == 0
        out[:, pole] = out[:, pole].sum(axis=1, keepdims=True)
        if turning is not None and turning.any():
            columns = self.columns()
            sums = np.stack([out[turning][:, columns == c].sum(axis=1) for c in range(self.N)], 1)
            out[turning] = sums[:, columns]
        if not self.fold:
            rows, N = self.rows(), self.N
            first, last = (rows == 0) & ~pole, (rows == N - 1) & ~pole
            both = out[:, first] + out[:, last]
            out[:, first], out[:, last] = both, both
        return out

    def unfold(self, values: np.ndarray) -> np.ndarray:
        """Per-cell ``values (..., n)`` on the whole grid, mirrored where folded. ``-> (..., N, N)`` (rows v)"""
        N, first = self.N, self.first_row
        grid = np.zeros((*values.shape[:-1], N, N))
        grid[..., first:, :] = values.reshape(*values.shape[:-1], N - first, N)
        if self.fold:
            grid[..., :first, :] = grid[..., N - 1 : N - 1 - first : -1, :]
        return grid

    def quadrature(self, k: int = QUADRATURE, split: int = 1, cells=None) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Legendre points in the cells' squares and their areas. ``(m, q, 2), (m, q)``, ``q = (split k)^2``

        Each square is cut into ``split x split`` parts of ``k x k`` nodes; ``cells``: those cells only (all by
        default). A folded cell off the middle row is its half above v = 1/2 (its mirror is the other half).
        """
        N = self.N
        h = 1.0 / (N - 1)
        cells = np.arange(self.n) if cells is None else np.asarray(cells)
        a, b = self.columns()[cells], self.rows()[cells]
        lo = np.stack([np.maximum((a - 0.5) * h, 0.0), np.maximum((b - 0.5) * h, 0.0)], -1)
        hi = np.stack([np.minimum((a + 0.5) * h, 1.0), np.minimum((b + 0.5) * h, 1.0)], -1)
        if self.fold:
            lo[:, 1] = np.where(2 * b == N - 1, lo[:, 1], np.maximum(lo[:, 1], 0.5))
        x, w = gauss(k)
        x = ((np.arange(split)[:, None] + x[None]) / split).ravel()
        w = np.tile(w / split, split)
        X, Y = np.meshgrid(x, x)
        s = lo[:, None, :] + (hi - lo)[:, None, :] * np.stack([X.ravel(), Y.ravel()], -1)[None]
        return s, np.prod(hi - lo, axis=-1)[:, None] * np.outer(w, w).ravel()[None]
