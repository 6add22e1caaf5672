"""The RGL layout: collimated incidence at the RGL format's nodes, outgoing cells that follow each node's lobe.

A table on this layout is what the RGL material format (Dupuy and Jakob
2018; Mitsuba 3's and pbrt-v4's ``measured``) holds, so that it is written
with no resampling and read back as a renderer reads it.

- **Incident** (:class:`RGLIncident`, ``[incident] scheme = "rgl"``):
  collimated light at the format's incident nodes, ``n_theta`` elevations
  uniform from 0 to 89.5 deg and ``n_phi`` azimuths over [-180, 180] deg
  (the last the first again). The pole and the azimuth 180 deg are each
  traced once. With ``symmetry = "isotropic"`` one azimuth: each ray comes
  from an azimuth of its own, uniform, and leaves binned by its azimuth from
  it, as for rings of incidence.
- **Receiver** (:class:`RGLReceiver`, ``[receiver] scheme = "rgl"``): per
  incident node, an ``N x N`` grid of *samples* in the unit square, which a
  warp carries onto half vectors (u = sqrt(theta_m / 90 deg), v = (phi_m +
  180 deg) / 360 deg) and so onto outgoing directions. The warp is the
  file's ``vndf``: Mitsuba's continuous 2-D warp (:mod:`gonio.warp`) of a
  density that follows the lobe, the visible normals of the surface's own
  distribution (the Beckmann distribution of its slope covariance, 5% of
  it uniform so that every direction is reached) masked by Smith's G1 on
  the way out, ``D(m) <wi.m> G1(wo)``: the samples are spaced so that each
  gets a similar share of single-scattered light. Each sample grid node
  owns the square about it (half and quarter squares on the border): its
  *cell*. A table entry is then, as on every layout, the projected-solid-
  angle average of f_r over the cell (DESIGN §3), with the cell's projected
  solid angle ``P_j = int cos(theta_o) |d wo / d s| ds`` integrated by
  Gauss-Legendre rules in the sample square. With ``symmetry =
  "isotropic"`` the lobe is mirror symmetric about the plane of incidence,
  and the cells of the two halves are folded onto one (``v <-> 1 - v``):
  each holds the rays of both, ``N x (N + 1) / 2`` cells for odd N.

**The point value** (:meth:`RGLReceiver.reconstruct`, what
``BRDFTable.eval`` gives on this layout) is the format's own: f cos(theta_o)
at a direction is ``V(s) D(m) / (4 sigma(wi))``, with ``s`` the sample of
its half vector (the warp inverted), ``V`` bilinear between the sample
nodes, and ``D``, ``sigma`` the layout's distribution and its projected area
bilinear on their grids; between incident nodes every table is interpolated
linearly in the nodes' (phi_i, theta_i), as Mitsuba does. Each node holds
``V = f_j cos(theta_o) 4 sigma(wi) / D(m)`` of its cell's average: D carries
the fast variation of the lobe exactly, and V, which for a microfacet
material is its smooth masking and Fresnel factor, is what is interpolated.

References
----------
- Dupuy, J. and Jakob, W. (2018). An adaptive parameterization for efficient
  material acquisition and rendering. ACM Transactions on Graphics 37(6).
- Heitz, E. (2014). Understanding the masking-shadowing function in
  microfacet-based BRDFs. JCGT 3(2). (``int D <w.m> dm = cos(theta) (1 + Lambda(w))``.)
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.polynomial.legendre import leggauss

from .binning import Directions, Partition
from .errors import GonioError
from .microfacet import Beckmann
from .vec import dot

THETA_NODES = 25  # incident elevations, uniform in theta from 0 to THETA_MAX
THETA_MAX = np.radians(89.5)
PHI_NODES = 17  # incident azimuths over [-pi, pi], both ends included
RESOLUTION = 33  # sample nodes per side of a receiver grid
GRID = 64  # nodes per side of the grids of D, its projected area and the warp's density
UNIFORM = 0.05  # share of a uniform distribution of normals in the warp's density: every direction gets samples
FLOOR = 1e-3  # ... and in the D the point values are reconstructed with (V = f cos 4 sigma / D stays bounded)
ALPHA_FLOOR = 0.01  # the roughest lobe the grids follow: narrower ones are followed as this
QUADRATURE = 5  # Gauss-Legendre nodes on each piece of a cell (cell_rule), for its solid angles and averages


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


def _direction(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    theta, phi = u2theta(u), u2phi(v)
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], -1)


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
        w = _direction(U, V)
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
        m = _direction(U, V)
        cos_h = dot(m, wi)
        wo = 2 * cos_h[..., None] * m - wi
        up = (wo[..., 2] > 0) & (cos_h > 0)
        seen = (1 - UNIFORM) * self.beckmann.D(m) * np.where(up, self.beckmann.G1(np.where(up[..., None], wo, m)), 0.0)
        density = (seen + UNIFORM / np.pi) * np.maximum(cos_h, 0.0)
        return (density * 2 * np.pi**2 * U * np.sin(u2theta(U))).astype(np.float32)


class RGLIncident(Directions):
    """Collimated incidence at the RGL format's nodes (module docstring); cells: the distinct directions.

    Cell 0 is the pole; then, elevation by elevation, one cell per azimuth
    node but the last (180 deg, which is -180 deg). ``n_phi = 1``: one
    azimuth, 0, for an isotropic table.
    """

    scheme = "rgl"

    def __init__(self, n_theta: int = THETA_NODES, n_phi: int = PHI_NODES):
        for name, value, low in (("n_theta", n_theta, 2), ("n_phi", n_phi, 1)):
            if not (isinstance(value, (int, np.integer)) and value >= low):
                raise GonioError(f"rgl incident resolution {name} = {value!r}: must be an integer >= {low}")
        if n_phi == 2:
            raise GonioError("rgl incident resolution n_phi = 2: 1 (isotropic) or >= 3 azimuths over [-180, 180] deg")
        self.theta_nodes = np.linspace(0.0, THETA_MAX, int(n_theta))
        self.phi_nodes = np.zeros(1) if n_phi == 1 else np.linspace(-np.pi, np.pi, int(n_phi))
        distinct = self.phi_nodes if n_phi == 1 else self.phi_nodes[:-1]
        theta = np.concatenate([[0.0], np.repeat(self.theta_nodes[1:], len(distinct))])
        phi = np.concatenate([[0.0], np.tile(distinct, int(n_theta) - 1)])
        super().__init__(theta, phi)
        self.resolution = [int(n_theta), int(n_phi)]

    @property
    def isotropic(self) -> bool:
        return len(self.phi_nodes) == 1

    def file_cells(self) -> np.ndarray:
        """The cell of each (azimuth, elevation) node of the file, ``(n_phi, n_theta) int``."""
        n_theta, n_phi = len(self.theta_nodes), len(self.phi_nodes)
        distinct = 1 if n_phi == 1 else n_phi - 1
        a, b = np.meshgrid(np.arange(n_phi) % distinct, np.arange(n_theta), indexing="ij")
        return np.where(b == 0, 0, 1 + (b - 1) * distinct + a)

    def sample(self, cell, n, rng):
        if not self.isotropic:
            return super().sample(cell, n, rng)
        phi = rng.random(n) * (2 * np.pi)  # the isotropic reduction: each ray from an azimuth of its own
        theta = self.theta_center[cell]
        return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.full(n, np.cos(theta))], -1)


def _gauss(k: int) -> tuple[np.ndarray, np.ndarray]:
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
        x, w = _gauss(k)
        x = ((np.arange(split)[:, None] + x[None]) / split).ravel()
        w = np.tile(w / split, split)
        X, Y = np.meshgrid(x, x)
        s = lo[:, None, :] + (hi - lo)[:, None, :] * np.stack([X.ravel(), Y.ravel()], -1)[None]
        return s, np.prod(hi - lo, axis=-1)[:, None] * np.outer(w, w).ravel()[None]


def _warped(warp, i: int, wi: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples ``s (m, 2)`` of slice ``i`` of ``warp`` for incidence ``wi``: (u, v), wo, ``|d wo / d s|``.

    The warp takes s to (u, v), and so to a half vector m; ``wo = 2 (wi.m) m - wi``, with
    ``d wo = 4 (wi.m) d m`` and ``d m = 2 pi^2 u sin(theta_m) du dv``. Half vectors that face away from
    wi reach no direction: their Jacobian is 0.
    """
    uv, pdf = warp.sample(s, i)
    m = _direction(uv[:, 0], uv[:, 1])
    cos_h = m @ wi
    wo = 2 * cos_h[:, None] * m - wi
    with np.errstate(divide="ignore", invalid="ignore"):
        jacobian = np.where(
            (cos_h > 0) & (pdf > 0), 4 * cos_h * 2 * np.pi**2 * uv[:, 0] * np.sin(u2theta(uv[:, 0])) / pdf, 0.0
        )
    return uv, wo, jacobian


class RGLReceiver(Partition):
    """Per incident node of an :class:`RGLIncident`, the cells of an ``N x N`` sample grid warped onto its lobe.

    Attributes (``n_in`` incident nodes, ``n`` cells per node); computed when first needed, or read
    ---------------------------------------------------------------------------------------------
    distribution : LobeDistribution
    ndf, sigma : (GRID, GRID) float32
        D on the half-vector grid and its projected area on the incidence grid (rows v, columns u).
    vndf : (n_in, GRID, GRID) float32
        The warp's density of each node (the file's ``vndf``).
    projected_solid_angle, solid_angle : (n_in, n) float
        ``int cos(theta_o) dwo`` and ``int dwo`` of each cell above the horizon (folded: both halves).
    reference : (n_in, n) float
        ``int D(m) / (4 sigma(wi)) dwo`` over each cell above the horizon: the energy the layout's own
        lobe puts there, by which :meth:`node_values` divides the table's.
    theta_center, phi_center : (n_in, n) float
        The direction of each cell's node (theta beyond 90 deg where it lies below the horizon).
    """

    scheme = "rgl"
    GEOMETRY = ("projected_solid_angle", "solid_angle", "reference", "theta_center", "phi_center")

    def __init__(self, incident: RGLIncident, distribution: LobeDistribution, N: int = RESOLUTION, arrays=None):
        if not isinstance(incident, RGLIncident):
            raise GonioError("[receiver] scheme = 'rgl' needs [incident] scheme = 'rgl' (its nodes are the lobes')")
        if not (isinstance(N, (int, np.integer)) and not isinstance(N, bool) and N >= 3):
            raise GonioError(f"rgl receiver resolution = {N!r}: must be an integer N >= 3 (N x N sample nodes)")
        self.incident, self.distribution = incident, distribution
        self.grid = SampleGrid(int(N), incident.isotropic)
        self.N, self.fold = self.grid.N, self.grid.fold
        self.resolution = [self.N]
        if arrays is not None:
            for name in ("ndf", "sigma", "vndf"):
                self.__dict__[name] = np.asarray(arrays[name], np.float32)
            self.__dict__["_geometry"] = {name: np.asarray(arrays[name], float) for name in self.GEOMETRY}

    @property
    def n(self) -> int:
        return self.grid.n

    @property
    def node_directions(self) -> np.ndarray:
        """``(n_in, 3)``: each incident node's direction in the receiver's frame (azimuth 0 when isotropic)."""
        theta = self.incident.theta_center
        if not self.fold:
            return self.incident.centers
        return np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], -1)

    # -- the grids, computed once -------------------------------------------------------

    @cached_property
    def ndf(self) -> np.ndarray:
        return self.distribution.grids()[0]

    @cached_property
    def sigma(self) -> np.ndarray:
        return self.distribution.grids()[1]

    @cached_property
    def vndf(self) -> np.ndarray:
        return np.stack([self.distribution.vndf(w) for w in self.node_directions])

    @cached_property
    def warp(self):
        from .warp import Warp

        return Warp.of(self.vndf)

    @cached_property
    def _geometry(self) -> dict[str, np.ndarray]:
        """Solid angles, reference energies and node directions of every node's cells, node by node on threads."""
        from concurrent.futures import ThreadPoolExecutor

        from .plan import resolve_threads
        from .warp import bilinear

        sigma = bilinear(self.sigma, incidence_coordinates(self.incident.centers))
        twice = np.where(self.grid.twinned(), 2.0, 1.0)
        nodes = self.grid.nodes()

        def node(i: int) -> tuple:
            cells, uv, wo, weight = self.cell_rule(i)
            up = wo[:, 2] > 0

            def per_cell(values):
                return twice * np.bincount(cells, weights=weight * values, minlength=self.n)

            _, at_node, _ = _warped(self.warp, i, self.node_directions[i], nodes)
            return (
                per_cell(np.maximum(wo[:, 2], 0.0)),
                per_cell(up),
                per_cell(bilinear(self.ndf, uv) * up) / (4 * sigma[i]),
                np.arccos(np.clip(at_node[:, 2], -1, 1)),
                np.mod(np.arctan2(at_node[:, 1], at_node[:, 0]), 2 * np.pi),
            )

        with ThreadPoolExecutor(resolve_threads(0)) as pool:
            rows = list(pool.map(node, range(self.incident.n)))
        return {name: np.stack([r[k] for r in rows]) for k, name in enumerate(self.GEOMETRY)}

    def cell_rule(self, i: int, k: int = QUADRATURE) -> tuple[np.ndarray, ...]:
        """A quadrature of node ``i``'s cells over half vectors: ``cells (M,), uv (M, 2), wo (M, 3), weight (M,)``.

        ``sum weight h`` over a cell's points is ``int h dwo`` over the cell (its kept half, folded). In
        the sample square the integrand carries the warp's Jacobian, which has kinks wherever the
        bilinear density does; over (u, v) it is smooth, ``|d wo / du dv| = 4 (wi.m) 2 pi^2 u sin(theta_m)``.
        The warp's marginal takes a row of the sample square to a band of v, and its conditional a
        cell's sides to the bounds of u at each v: Gauss-Legendre with ``k`` nodes on each piece of v
        between the density's grid rows, and on each piece of u between the bounds and the kinks of the
        integrand (the horizon of wo, and wi.m = 0).
        """
        grid, N, h = self.grid, self.N, 1.0 / (self.N - 1)
        G = self.vndf.shape[1]
        x, w = _gauss(k)
        rows = np.arange(grid.first_row, N)
        y_lo, y_hi = np.maximum((rows - 0.5) * h, 0.0), np.minimum((rows + 0.5) * h, 1.0)
        if self.fold:
            y_lo = np.where(2 * rows == N - 1, y_lo, np.maximum(y_lo, 0.5))
        edges = np.concatenate([y_lo, y_hi])
        v_edges = self.warp.sample(np.stack([np.full(len(edges), 0.5), edges], -1), i)[0][:, 1]
        v_edges[edges <= 0], v_edges[edges >= 1] = 0.0, 1.0
        v_lo, v_hi = v_edges[: len(rows)], v_edges[len(rows) :]
        v, wv, row = [], [], []
        for r, (a, b) in enumerate(zip(v_lo, v_hi, strict=True)):
            cuts = np.concatenate([[a], np.arange(np.floor(a * (G - 1)) + 1, np.ceil(b * (G - 1))) / (G - 1), [b]])
            for c0, c1 in itertools.pairwise(cuts):
                v.append(c0 + (c1 - c0) * x)
                wv.append((c1 - c0) * w)
                row.append(np.full(k, r))
        v, wv, row = np.concatenate(v), np.concatenate(wv), np.concatenate(row)
        s_y = self.warp.invert(np.stack([np.full(len(v), 0.5), v], -1), i)[0][:, 1]  # s_y depends on v alone
        columns = np.arange(N)
        sides = np.concatenate([np.maximum((columns - 0.5) * h, 0.0), [1.0]])  # left sides, and the last right
        at = np.stack([np.repeat(sides[None], len(v), 0).ravel(), np.repeat(s_y, len(sides))], -1)
        u_side = self.warp.sample(at, i)[0][:, 0].reshape(len(v), len(sides))
        u_side[:, 0] = 0.0  # the pole: s_x = 0 is u = 0 at every v
        u_lo, u_hi = u_side[:, :-1], u_side[:, 1:]  # (V, N): each cell's u at each v node
        # Where the integrand has a kink along u at this v: wo on the horizon, and wi.m = 0. With
        # A = sin(theta_i) cos(phi_m - phi_i), B = cos(theta_i): wi.m = A sin(t) + B cos(t), and
        # wo_z = 2 (wi.m) cos(t) - B = A sin(2 t) + B cos(2 t), 0 at 2 t = atan2(A, B) + pi / 2.
        wi = self.node_directions[i]
        A = np.hypot(wi[0], wi[1]) * np.cos(u2phi(v) - np.arctan2(wi[1], wi[0]))
        B = wi[2]
        kinks = np.stack([(np.arctan2(A, B) + np.pi / 2) / 2, np.arctan2(B, -A)], -1)
        kinks = theta2u(np.clip(kinks, 0.0, np.pi / 2))  # (V, 2) in u
        bounds = np.sort(
            np.concatenate(
                [u_lo[..., None], np.clip(kinks[:, None, :], u_lo[..., None], u_hi[..., None]), u_hi[..., None]], -1
            ),
            -1,
        )
        lo, hi = bounds[..., :-1], bounds[..., 1:]  # (V, N, 3) pieces between the kinks
        U = lo[..., None] + (hi - lo)[..., None] * x  # (V, N, 3, k)
        weight = wv[:, None, None, None] * (hi - lo)[..., None] * w
        Vv = np.broadcast_to(v[:, None, None, None], U.shape)
        cells = np.broadcast_to((row[:, None] * N + columns[None, :])[..., None, None], U.shape)
        m = _direction(U.ravel(), Vv.ravel())
        cos_h = m @ wi
        wo = 2 * cos_h[:, None] * m - wi
        dwo = np.where(cos_h > 0, 4 * cos_h * 2 * np.pi**2 * U.ravel() * np.sin(u2theta(U.ravel())), 0.0)
        return cells.ravel(), np.stack([U.ravel(), Vv.ravel()], -1), wo, weight.ravel() * dwo

    projected_solid_angle = property(lambda self: self._geometry["projected_solid_angle"])
    solid_angle = property(lambda self: self._geometry["solid_angle"])
    reference = property(lambda self: self._geometry["reference"])
    theta_center = property(lambda self: self._geometry["theta_center"])
    phi_center = property(lambda self: self._geometry["phi_center"])

    @cached_property
    def node_half_vectors(self) -> np.ndarray:
        """(u, v) of every cell's node, per incident node. ``(n_in, n, 2)``"""
        return np.stack([self.warp.sample(self.grid.nodes(), i)[0] for i in range(self.incident.n)])

    # -- cells --------------------------------------------------------------------------

    def cells(self, i: int) -> LobeCells:
        """The cells of incident node ``i``: a partition of the outgoing directions of that incidence."""
        return LobeCells(self, int(i))

    def cell_of(self, w):
        raise GonioError("rgl cells belong to an incident node: use cells(i).cell_of(wo)")

    def directions(self, i: int, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outgoing directions of samples ``s (m, 2)`` of node ``i`` and ``|d wo / d s|`` there (:func:`_warped`)."""
        _, wo, J = _warped(self.warp, i, self.node_directions[i], s)
        return wo, J

    def project(self, f, i: int, k: int = QUADRATURE) -> np.ndarray:
        """The projected-solid-angle average of ``f(wi, wo)`` over each cell of node ``i``. ``-> (n, ...)``

        ``f`` takes broadcast ``(..., 3)`` directions in the receiver's frame and returns ``(...)`` or
        ``(..., C)``. A folded cell is averaged over its kept half: its average for a model symmetric
        about the plane of incidence (the isotropic ones). :meth:`cell_rule` with ``k`` nodes a piece.
        """
        cells, _, wo, weight = self.cell_rule(i, k)
        weight = weight * np.maximum(wo[:, 2], 0.0)
        up = np.where(wo[:, 2:] > 0, wo, [0.0, 0.0, 1.0])
        values = np.nan_to_num(np.asarray(f(np.broadcast_to(self.node_directions[i], wo.shape), up), float))
        flat = values.reshape(len(cells), -1)
        total = np.stack([np.bincount(cells, weights=weight * c, minlength=self.n) for c in flat.T], -1)
        norm = np.bincount(cells, weights=weight, minlength=self.n)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(norm > 0, total / norm, 0.0)  # a cell wholly below the horizon holds 0
        return out.reshape(self.n, *values.shape[1:])

    # -- the point value ----------------------------------------------------------------

    def node_values(self, values: np.ndarray, variance: bool = False) -> np.ndarray:
        """What the file holds at each sample node, ``V = f cos(theta_o) 4 sigma(wi) / D(m)``. ``(n_in, C, N, N)``

        ``values (n_in, n, C)``: the table's cell averages f_j. V is taken constant over each cell:
        then the cell's energy ``f_j P_j`` is V times the energy :attr:`reference` that the layout's own
        lobe ``D / (4 sigma)`` puts there, and ``V_j = f_j P_j / reference_j``. Only V, the slowly
        varying part of the lobe (its masking and Fresnel factors, for a microfacet material), is
        averaged over the cell, so the curvature of D within a cell biases nothing. Nodes that are one
        direction share one value, from their cells' energies together: the first column of the
        sample square, which is the pole of the half vectors (m = z at every v), and, unfolded, the
        first and last rows (v = 0 and 1, both the azimuth 180 deg). At normal incidence on an
        isotropic table every column is one value: azimuths from the incidence mean nothing there
        (readers may take the incidence's azimuth to be anything; Mitsuba 3.9's depends on memory it
        leaves unset). ``variance``: the values are variances of f_j, and the result is that of V
        (cells independent).
        """
        P = self.projected_solid_angle[..., None]
        turning = self.fold & (self.incident.theta_center == 0)
        energy = self.grid.pool(values * P**2 if variance else values * P, turning)
        reference = self.grid.pool(self.reference, turning)[..., None]
        with np.errstate(invalid="ignore", divide="ignore"):
            V = np.where(reference > 0, energy / (reference**2 if variance else reference), 0.0)
        return self.grid.unfold(np.moveaxis(np.nan_to_num(V), -1, 1))

    def reconstruct(self, values: np.ndarray, wi: np.ndarray, wo: np.ndarray, nodes=None) -> np.ndarray:
        """f_r(wi, wo) from the cells' ``values (n_in, n, C)`` as the RGL format's readers find it. ``(m, C)``

        ``wi, wo (m, 3)``: unit directions in the table's frame; 0 unless both are above the horizon.
        Between incident nodes each table is interpolated in (phi_i, theta_i) as Mitsuba does; given
        ``nodes (m,)``, each pair reads its own node alone.
        """
        return self.combine(self.node_values(values), wi, wo, nodes)

    def reconstruct_error(self, errors: np.ndarray, wi: np.ndarray, wo: np.ndarray, nodes=None) -> np.ndarray:
        """The standard error of :meth:`reconstruct` from the cells' errors ``(n_in, n, C)``, as independent."""
        return np.sqrt(self.combine(self.node_values(errors**2, variance=True), wi, wo, nodes, square=True))

    def combine(self, V: np.ndarray, wi: np.ndarray, wo: np.ndarray, nodes=None, square: bool = False) -> np.ndarray:
        """f_r from node values ``V (n_in, C, N, N)`` (:meth:`node_values`); ``square``: of variances. ``(m, C)``"""
        from .warp import bilinear

        weights, cells, s, scale, up, wo = self.reading(wi, wo, nodes)
        out = np.stack([bilinear(V[:, c], s, cells, weights, square) for c in range(V.shape[1])], -1)
        factor = scale / np.where(up, wo[:, 2], 1.0)
        return np.where(up[:, None], out * (factor**2 if square else factor)[:, None], 0.0)

    def reading(self, wi, wo, nodes=None):
        """Where the readers find each pair: incident slices and weights, samples, ``D / (4 sigma)``, both up.

        ``-> weights (m, K), cells (m, K), s (m, 2), scale (m,), up (m,) bool, wo (m, 3)``
        """
        from .warp import bilinear, parameter_weights

        wi, wo = np.asarray(wi, float).reshape(-1, 3), np.asarray(wo, float).reshape(-1, 3)
        inc = self.incident
        if nodes is None:
            params = np.stack([np.arctan2(wi[:, 1], wi[:, 0]), elevation(wi)], -1)
            slices, weights = parameter_weights([inc.phi_nodes, inc.theta_nodes], params)
            cells = inc.file_cells().ravel()[slices]
        else:
            cells, weights = np.asarray(nodes, np.int64).reshape(-1, 1), np.ones((len(wi), 1))
        uv = half_vectors(wi, wo, self.fold)
        s, _ = self.warp.invert(uv, cells, weights)
        scale = bilinear(self.ndf, uv) / (4 * bilinear(self.sigma, incidence_coordinates(wi)))
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        return weights, cells, s, scale, up, wo

    # -- storage --------------------------------------------------------------------

    def arrays(self) -> dict[str, np.ndarray]:
        b = self.distribution.beckmann
        return {
            **{name: getattr(self, name) for name in self.GEOMETRY},
            "vndf": self.vndf,
            "ndf": self.ndf,
            "sigma": self.sigma,
            "beckmann": np.array([b.alpha_x, b.alpha_y, b.rotation]),
        }

    @classmethod
    def from_arrays(cls, incident: RGLIncident, N: int, arrays) -> RGLReceiver:
        """The receiver as stored (:meth:`arrays`), without computing it again."""
        ax, ay, rotation = (float(v) for v in np.asarray(arrays["beckmann"]))
        return cls(incident, LobeDistribution(Beckmann(ax, ay, rotation)), N, arrays)

    def same_as(self, other) -> bool:
        return (
            isinstance(other, RGLReceiver)
            and self.resolution == other.resolution
            and self.incident.same_as(other.incident)
            and np.array_equal(self.vndf, other.vndf)
        )


class LobeCells(Partition):
    """The outgoing cells of one incident node of an :class:`RGLReceiver`: a partition of directions.

    Self-contained (its node's warp alone), so that a unit of work carries no more than it needs.
    ``wi``: the node's direction in the receiver's frame (azimuth 0 when isotropic, outgoing
    directions then relative to it).
    """

    scheme = "rgl"

    def __init__(self, receiver: RGLReceiver, i: int):
        from .warp import Warp

        w = receiver.warp
        self.warp = Warp(w.density[i : i + 1], w.conditional[i : i + 1], w.marginal[i : i + 1])
        self.grid, self.i, self.resolution = receiver.grid, i, receiver.resolution
        self.wi = receiver.node_directions[i]
        for name in ("projected_solid_angle", "solid_angle", "theta_center", "phi_center"):
            setattr(self, name, getattr(receiver, name)[i])
        self.theta_lo = self.theta_hi = self.theta_center
        self.phi_lo = self.phi_hi = self.phi_center

    def cell_of(self, w):
        w = np.asarray(w, float)
        flat = w.reshape(-1, 3)
        s, _ = self.warp.invert(half_vectors(np.broadcast_to(self.wi, flat.shape), flat, self.grid.fold))
        return self.grid.cell_of(s).reshape(w.shape[:-1])

    def same_as(self, other) -> bool:
        return (
            isinstance(other, LobeCells)
            and self.grid == other.grid
            and np.array_equal(self.wi, other.wi)
            and np.array_equal(self.warp.density, other.warp.density)
        )
