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
  solid angle ``P_j = int cos(theta_o) dwo`` integrated over half vectors
  (:meth:`RGLReceiver.cell_rule`). With ``symmetry =
  "isotropic"`` the lobe is mirror symmetric about the plane of incidence,
  and the cells of the two halves are folded onto one (``v <-> 1 - v``):
  each holds the rays of both, ``N x (N + 1) / 2`` cells for odd N.

The point value read from such a table, what ``BRDFTable.eval`` gives on
this layout, is the format's own (:mod:`gonio.pointvalue`); the format's
coordinates, distribution and sample square are :mod:`gonio.rgl_space`
(with the references).
"""

from __future__ import annotations

import itertools
import math
from functools import cached_property

import numba
import numpy as np

from .binning import Directions, Partition
from .errors import GonioError
from .microfacet import Beckmann
from .rgl_space import (
    QUADRATURE,
    LobeDistribution,
    SampleGrid,
    direction,
    gauss,
    incidence_coordinates,
    theta2u,
    u2phi,
    u2theta,
)
from .vec import spherical
from .warp import Warp, bilinear, invert_one

THETA_NODES = 25  # incident elevations, uniform in theta from 0 to THETA_MAX
THETA_MAX = np.radians(89.5)
PHI_NODES = 17  # incident azimuths over [-pi, pi], both ends included
RESOLUTION = 33  # sample nodes per side of a receiver grid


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
        return spherical(np.full(n, self.theta_center[cell]), phi)


@numba.njit(nogil=True, cache=True)
def _cells_of(wo, wi, fold, density, conditional, marginal, N, out):
    """:meth:`LobeCells.cell_of`: :func:`half_vectors`, the warp inverted (:func:`gonio.warp.invert_one`) and
    :meth:`SampleGrid.cell_of`, per direction."""
    phi_i = math.atan2(wi[1], wi[0])
    first = N // 2 if fold else 0
    for r in range(len(wo)):
        hx, hy, hz = wi[0] + wo[r, 0], wi[1] + wo[r, 1], wi[2] + wo[r, 2]
        norm = math.sqrt(hx * hx + hy * hy + hz * hz)
        if norm > 0:
            hx, hy, hz = hx / norm, hy / norm, hz / norm
        theta = 2 * math.asin(min(0.5 * math.sqrt(hx * hx + hy * hy + (hz - 1) ** 2), 1.0))
        phi = math.atan2(hy, hx)
        if fold:
            phi -= phi_i
        v = (phi + math.pi) / (2 * math.pi)
        v -= math.floor(v)
        sx, sy = invert_one(density, conditional, marginal, math.sqrt(theta * (2 / math.pi)), v)
        a = min(max(round(sx * (N - 1)), 0), N - 1)  # round half to even, as np.rint
        b = min(max(round(sy * (N - 1)), 0), N - 1)
        if fold:
            b = max(b, N - 1 - b)
        out[r] = (b - first) * N + a


@numba.njit(nogil=True, cache=True)
def _rule_sums(cells, u, v, weight, wi, ndf, sums):
    """Per cell: ``int cos(theta_o) dwo``, ``int dwo``, ``int D(m) dwo`` above the horizon (RGLReceiver._rule)."""
    G = ndf.shape[0]
    for r in range(len(cells)):
        theta, phi = u[r] * u[r] * (math.pi / 2), (2 * v[r] - 1) * math.pi
        s_t = math.sin(theta)
        mx, my, mz = s_t * math.cos(phi), s_t * math.sin(phi), math.cos(theta)
        cos_h = mx * wi[0] + my * wi[1] + mz * wi[2]
        if cos_h <= 0:
            continue
        wo_z = 2 * cos_h * mz - wi[2]
        if wo_z <= 0:
            continue
        dwo = weight[r] * 4 * cos_h * 2 * math.pi * math.pi * u[r] * s_t
        x, y = min(max(u[r], 0.0), 1.0) * (G - 1), min(max(v[r], 0.0), 1.0) * (G - 1)  # D, bilinear on its grid
        px, py = min(int(x), G - 2), min(int(y), G - 2)
        fx, fy = x - px, y - py
        D = (ndf[py, px] * (1 - fx) + ndf[py, px + 1] * fx) * (1 - fy) + (
            ndf[py + 1, px] * (1 - fx) + ndf[py + 1, px + 1] * fx
        ) * fy
        c = cells[r]
        sums[0, c] += dwo * wo_z
        sums[1, c] += dwo
        sums[2, c] += dwo * D


def _reflected(wi: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The outgoing directions of half vectors (u, v) for incidence ``wi``, and ``|d wo / du dv|``. ``(m, 3), (m,)``

    ``wo = 2 (wi.m) m - wi``, with ``d wo = 4 (wi.m) d m`` and ``d m = 2 pi^2 u sin(theta_m) du dv``. Half
    vectors that face away from wi reach no direction: their Jacobian is 0.
    """
    m = direction(u, v)
    cos_h = m @ wi
    wo = 2 * cos_h[:, None] * m - wi
    return wo, np.where(cos_h > 0, 4 * cos_h * 2 * np.pi**2 * u * np.sin(u2theta(u)), 0.0)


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
        lobe puts there, by which :func:`gonio.pointvalue.node_values` divides the table's.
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
        if not self.fold:
            return self.incident.centers
        return spherical(self.incident.theta_center, 0.0)

    # -- the grids, computed once -------------------------------------------------------

    @cached_property
    def ndf(self) -> np.ndarray:
        return self._grids[0]

    @cached_property
    def sigma(self) -> np.ndarray:
        return self._grids[1]

    @cached_property
    def _grids(self) -> tuple[np.ndarray, np.ndarray]:
        return self.distribution.grids()

    @cached_property
    def node_sigma(self) -> np.ndarray:
        """``(n_in,)``: sigma at each incident node, as the readers find it (bilinear on its grid)."""
        return bilinear(self.sigma, incidence_coordinates(self.incident.centers))

    @cached_property
    def vndf(self) -> np.ndarray:
        return np.stack([self.distribution.vndf(w) for w in self.node_directions])

    @cached_property
    def warp(self):
        return Warp.of(self.vndf)

    @cached_property
    def _geometry(self) -> dict[str, np.ndarray]:
        """Solid angles, reference energies and node directions of every node's cells, node by node on threads."""
        from concurrent.futures import ThreadPoolExecutor

        from .threads import resolve_threads

        sigma = self.node_sigma
        twice = np.where(self.grid.twinned(), 2.0, 1.0)
        nodes = self.grid.nodes()

        ndf = np.ascontiguousarray(self.ndf, np.float64)

        def node(i: int) -> tuple:
            sums = np.zeros((3, self.n))
            _rule_sums(*self._rule(i), self.node_directions[i], ndf, sums)  # compiled: both threads at work
            _, at_node, _ = self.warped(i, nodes)
            return (
                twice * sums[0],
                twice * sums[1],
                twice * sums[2] / (4 * sigma[i]),
                np.arccos(np.clip(at_node[:, 2], -1, 1)),
                np.mod(np.arctan2(at_node[:, 1], at_node[:, 0]), 2 * np.pi),
            )

        with ThreadPoolExecutor(resolve_threads(0)) as pool:
            rows = list(pool.map(node, range(self.incident.n)))
        return {name: np.stack([r[k] for r in rows]) for k, name in enumerate(self.GEOMETRY)}

    def _rule(self, i: int, k: int = QUADRATURE) -> tuple[np.ndarray, ...]:
        """A quadrature of node ``i``'s cells over half vectors: ``cells (M,), u (M,), v (M,), weight (M,)``, ``sum
        weight |d wo / du dv| h`` over a cell's points being ``int h dwo`` over it (:meth:`cell_rule`).

        In
        the sample square the integrand carries the warp's Jacobian, which has kinks wherever the
        bilinear density does; over (u, v) it is smooth, ``|d wo / du dv| = 4 (wi.m) 2 pi^2 u sin(theta_m)``.
        The warp's marginal takes a row of the sample square to a band of v, and its conditional a
        cell's sides to the bounds of u at each v: Gauss-Legendre with ``k`` nodes on each piece of v
        between the density's grid rows, and on each piece of u between the bounds and the kinks of the
        integrand (the horizon of wo, and wi.m = 0).
        """
        grid, N, h = self.grid, self.N, 1.0 / (self.N - 1)
        G = self.vndf.shape[1]
        x, w = gauss(k)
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
        return cells.ravel(), np.ascontiguousarray(U.ravel()), np.ascontiguousarray(Vv.ravel()), weight.ravel()

    def cell_rule(self, i: int, k: int = QUADRATURE) -> tuple[np.ndarray, ...]:
        """:meth:`_rule` with the outgoing directions: ``cells (M,), uv (M, 2), wo (M, 3), weight (M,)``, ``sum
        weight h`` over a cell's points being ``int h dwo`` over it (its kept half, folded)."""
        cells, U, V, weight = self._rule(i, k)
        wo, dwo = _reflected(self.node_directions[i], U, V)
        return cells, np.stack([U, V], -1), wo, weight * dwo

    projected_solid_angle = property(lambda self: self._geometry["projected_solid_angle"])
    solid_angle = property(lambda self: self._geometry["solid_angle"])
    reference = property(lambda self: self._geometry["reference"])
    theta_center = property(lambda self: self._geometry["theta_center"])
    phi_center = property(lambda self: self._geometry["phi_center"])

    # -- cells --------------------------------------------------------------------------

    def cells(self, i: int) -> LobeCells:
        """The cells of incident node ``i``: a partition of the outgoing directions of that incidence."""
        return LobeCells(self, int(i))

    def cell_of(self, w):
        raise GonioError("rgl cells belong to an incident node: use cells(i).cell_of(wo)")

    def warped(self, i: int, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples ``s (m, 2)`` of node ``i`` carried by its warp: their (u, v), wo, and ``|d wo / d s|``."""
        uv, pdf = self.warp.sample(s, i)
        wo, dwo = _reflected(self.node_directions[i], uv[:, 0], uv[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            return uv, wo, np.where(pdf > 0, dwo / pdf, 0.0)

    def directions(self, i: int, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outgoing directions of samples ``s (m, 2)`` of node ``i`` and ``|d wo / d s|`` there (:meth:`warped`)."""
        _, wo, J = self.warped(i, s)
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
        w = receiver.warp
        self.warp = Warp(w.density[i : i + 1], w.conditional[i : i + 1], w.marginal[i : i + 1])
        self.grid, self.i, self.resolution = receiver.grid, i, receiver.resolution
        self.wi = receiver.node_directions[i]
        for name in ("projected_solid_angle", "solid_angle", "theta_center", "phi_center"):
            setattr(self, name, getattr(receiver, name)[i])
        self.theta_lo = self.theta_hi = self.theta_center
        self.phi_lo = self.phi_hi = self.phi_center

    def cell_of(self, w):
        """The cell of each direction ``(..., 3) -> (...) int``: its half vector with :attr:`wi`, through the warp
        back to the sample square, and the nearest node there (:meth:`SampleGrid.cell_of`), in one compiled loop."""
        w = np.asarray(w, float)
        flat = np.ascontiguousarray(w.reshape(-1, 3))
        out = np.empty(len(flat), np.int64)
        g = self.grid
        _cells_of(flat, self.wi, g.fold, self.warp.density, self.warp.conditional, self.warp.marginal, g.N, out)
        return out.reshape(w.shape[:-1])

    def same_as(self, other) -> bool:
        return (
            isinstance(other, LobeCells)
            and self.grid == other.grid
            and np.array_equal(self.wi, other.wi)
            and np.array_equal(self.warp.density, other.warp.density)
        )
