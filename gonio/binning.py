"""Partitions of the hemisphere into cells.

Each partition gives cell bounds, a representative direction, the exact solid
angle and projected solid angle of each cell, vectorised direction -> cell,
and stratified sampling of directions inside a cell with density
proportional to cos(theta).

Directions are unit vectors pointing away from the surface, theta from +z,
phi from +x toward +y (DESIGN §2).

References
----------
- Shirley, P. and Chiu, K. (1997). A low distortion map between disk and
  square. Journal of Graphics Tools 2(3); the map is in :mod:`gonio.concentric`.
- Malley's method: a uniform point on the unit disk lifted to the hemisphere
  is a cosine-distributed direction (e.g. Pharr, Jakob & Humphreys,
  Physically Based Rendering, 4th ed., §A.5.3).
"""

from __future__ import annotations

import numba
import numpy as np

from .concentric import square_point, square_to_disk, square_to_hemisphere, wedge_angles
from .errors import GonioError
from .vec import angles, spherical


def _stratified_unit_square(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points in [0, 1)^2: a jittered k x k grid (k = floor(sqrt n)) plus uniform extras.

    Returns
    -------
    (n, 2) float. The strata come in random order, so the i-th point is
    uniform on its own and independent of anything paired with it by index.
    """
    k = int(np.sqrt(n))
    points = rng.random((n, 2))
    _into_strata(points, rng.permutation(k * k), k)
    return points


@numba.njit(nogil=True, cache=True)
def _into_strata(points, stratum, k):
    """In place: point ``s`` moves from [0, 1)^2 into cell ``stratum[s]`` of the k x k grid, row by row."""
    for s in range(len(stratum)):
        row, column = divmod(stratum[s], k)
        points[s, 0] = (points[s, 0] + row) / k
        points[s, 1] = (points[s, 1] + column) / k


def lift(disk_xy: np.ndarray) -> np.ndarray:
    """Malley lift of points on the unit disk to the upper hemisphere. ``(..., 2) -> (..., 3)``."""
    x, y = disk_xy[..., 0], disk_xy[..., 1]
    z = np.sqrt(np.maximum(0.0, 1.0 - x * x - y * y))
    return np.stack([x, y, z], axis=-1)


def _corner_integral(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``int_0^u int_0^v ds dt / sqrt(1 - max(s, t)^2)`` for 0 <= u, v <= 1.

    The square [0, m]^2 (m = min) contributes ``int_0^m 2 s ds / sqrt(1-s^2)``
    and the strip beyond it ``m (asin M - asin m)``.
    """
    m, big = np.minimum(u, v), np.maximum(u, v)
    return 2 * (1 - np.sqrt(1 - m**2)) + m * (np.arcsin(big) - np.arcsin(m))


class Partition:
    """A set of cells on the upper hemisphere (or of incident directions).

    Attributes (all ``(n,)`` float arrays, radians or steradians)
    -------------------------------------------------------------
    theta_lo, theta_hi, phi_lo, phi_hi
        Bounds of each cell in (theta, phi); for Shirley-Chiu cells, which are
        not (theta, phi) rectangles, the bounding ranges. ``phi_hi`` may exceed
        2 pi for a cell that straddles phi = 0.
    theta_center, phi_center
        A representative direction of each cell.
    solid_angle, projected_solid_angle
        ``int_cell dw`` and ``int_cell cos(theta) dw``, exact.
    """

    scheme: str
    resolution: list[int]

    @property
    def n(self) -> int:
        """Number of cells."""
        return len(self.solid_angle)

    @property
    def centers(self) -> np.ndarray:
        """``(n, 3)`` representative unit direction of each cell."""
        return spherical(self.theta_center, self.phi_center)

    def arrays(self) -> dict[str, np.ndarray]:
        """The cell arrays under their HDF5 names (DESIGN §7)."""
        names = (
            "theta_lo",
            "theta_hi",
            "phi_lo",
            "phi_hi",
            "theta_center",
            "phi_center",
            "solid_angle",
            "projected_solid_angle",
        )
        return {name: getattr(self, name) for name in names}

    def cell_of(self, w: np.ndarray) -> np.ndarray:
        """Cell index of each direction. ``(..., 3) -> (...) int``; directions need not be unit."""
        raise NotImplementedError

    def sample(self, cell: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """``(n, 3)`` unit directions in ``cell``, stratified, density proportional to cos(theta).

        Strata come in random order: the k-th direction alone is distributed
        as one cosine-weighted direction in the cell.
        """
        raise NotImplementedError

    def at(self, cell, uv: np.ndarray, wedge: str | None = None) -> np.ndarray:
        """Directions at coordinates ``uv`` in [0, 1)^2 of cells ``cell``. ``(m,) or int, (m, 2) -> (m, 3)``

        The map from uv to the cell carries uniform uv to directions of
        density proportional to cos(theta): equal uv areas are equal
        projected solid angles.
        """
        raise NotImplementedError(f"{self.scheme} cells have no extent to map into")

    def singular_edges(self, cells: np.ndarray) -> np.ndarray:
        """Where the map of :meth:`at` has a square-root singularity, per cell and coordinate. ``(m,) -> (m, 2) int``

        -1: none; 0 or 1: at that end of the coordinate; 2: at both. The lift
        to the hemisphere has ``z = sqrt(1 - r^2)`` at the horizon (and the
        equal-angle map ``sin(theta) = sqrt(u)`` at the pole), where a smooth
        function of direction is not smooth in (u, v): quadrature rules that
        know it change variables there (:mod:`gonio.projection`).
        """
        return np.full((len(np.atleast_1d(cells)), 2), -1)

    def folds(self, cells: np.ndarray) -> np.ndarray:
        """Where the map of :meth:`at` has a kink inside a cell: ``(m,) -> (m, 4)`` float, one row per cell.

        Columns: ``pieces`` (1: smooth; 2: cut by one diagonal of its
        coordinates, ``u = v`` or ``u + v = 1``; 4: by both), the corner
        ``(u, v)`` of the kink nearest the pole (the centre for 4), and
        ``far`` (1 where the cell's edges away from that corner lie on the
        horizon). The pieces are triangles on which the map is smooth, and
        quadrature rules that know it integrate them apart
        (:mod:`gonio.cellmap`).
        """
        rows = np.zeros((len(np.atleast_1d(cells)), 4))
        rows[:, 0] = 1
        return rows

    def quadrature(self, k: int = 8) -> np.ndarray:
        """``(n, k*k, 3)`` midpoint-rule nodes of every cell, in equal projected solid angle.

        The plain mean of ``g`` over a cell's nodes approximates the
        projected-solid-angle average ``(1 / P_j) int_j g cos(theta) dw`` of
        DESIGN §3, with an error of order ``1 / k^2`` for smooth ``g``.
        """
        u = (np.arange(k) + 0.5) / k
        uv = np.stack(np.meshgrid(u, u), -1).reshape(-1, 2)
        cells = np.repeat(np.arange(self.n), k * k)
        return self.at(cells, np.tile(uv, (self.n, 1))).reshape(self.n, k * k, 3)

    def theta_spread(self, k: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per cell, in radians: the cos-weighted mean theta, and the least and the greatest theta. ``-> 3 x (n,)``

        The mean is over :meth:`quadrature` nodes (equal projected solid
        angles), the extremes over a ``(k + 1) x (k + 1)`` grid of the cell's
        map, its edges included. A cell without extent is its centre.
        """
        kept = self.__dict__.setdefault("_theta_spread", {})  # a partition does not change: found once per k
        if k not in kept:
            try:
                nodes = self.quadrature(k)
            except NotImplementedError:
                kept[k] = (self.theta_center, self.theta_center, self.theta_center)
                return kept[k]
            u = np.minimum(np.linspace(0, 1, k + 1), 1 - 1e-12)
            uv = np.stack(np.meshgrid(u, u), -1).reshape(-1, 2)
            edge = self.at(np.repeat(np.arange(self.n), len(uv)), np.tile(uv, (self.n, 1))).reshape(self.n, -1, 3)
            theta = np.arccos(np.clip(edge[..., 2], -1, 1))
            mean = np.arccos(np.clip(nodes[..., 2], -1, 1)).mean(axis=1)
            kept[k] = (mean, theta.min(axis=1), theta.max(axis=1))
        return kept[k]

    def cells(self, i: int) -> Partition:
        """The outgoing cells of incident cell ``i``: the same for every incident cell, but on the rgl layout."""
        return self

    def same_as(self, other: Partition) -> bool:
        """True when both partitions have the same cells."""
        return (
            type(self) is type(other)
            and self.resolution == other.resolution
            and all(np.array_equal(a, b) for a, b in zip(self.arrays().values(), other.arrays().values(), strict=True))
        )


class ShirleyChiu(Partition):
    """An N x N grid on [-1, 1]^2 mapped to the disk by the concentric map and lifted.

    Every cell has projected solid angle exactly pi / N^2; no cell degenerates
    at the pole; direction -> cell is O(1). Cell ``k = ib * N + ia`` covers
    ``a`` in ``[-1 + 2 ia / N, -1 + 2 (ia + 1) / N]`` and likewise ``b``.
    """

    scheme = "shirley-chiu"

    def __init__(self, N: int):
        if not (isinstance(N, (int, np.integer)) and N >= 1):
            raise GonioError(f"shirley-chiu resolution = {N!r}: must be a positive integer N (N x N cells)")
        self.N = int(N)
        self.resolution = [self.N]
        edges = np.linspace(-1.0, 1.0, self.N + 1)
        ib, ia = np.divmod(np.arange(self.N**2), self.N)
        a0, a1, b0, b1 = edges[ia], edges[ia + 1], edges[ib], edges[ib + 1]

        # theta bounds: r = sin(theta) = max(|a|, |b|) over the cell.
        def nearest_to_zero(lo, hi):
            return np.where((lo < 0) & (hi > 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))

        r_lo = np.maximum(nearest_to_zero(a0, a1), nearest_to_zero(b0, b1))
        r_hi = np.maximum(np.maximum(np.abs(a0), np.abs(a1)), np.maximum(np.abs(b0), np.abs(b1)))
        self.theta_lo, self.theta_hi = np.arcsin(r_lo), np.arcsin(np.minimum(r_hi, 1.0))

        center_xy = square_to_disk(0.5 * (a0 + a1), 0.5 * (b0 + b1))
        self.theta_center, self.phi_center = angles(lift(center_xy))

        # phi bounds: phi is monotone in the angle of (a, b), so its extremes
        # over a cell that does not hold the origin sit at corners.
        corners = square_to_disk(np.stack([a0, a1, a0, a1], -1), np.stack([b0, b0, b1, b1], -1))
        corner_phi = np.arctan2(corners[..., 1], corners[..., 0])
        rel = np.mod(corner_phi - self.phi_center[:, None] + np.pi, 2 * np.pi) - np.pi
        at_origin = np.hypot(corners[..., 0], corners[..., 1]) == 0
        rel_lo = np.where(at_origin, np.inf, rel).min(-1)
        rel_hi = np.where(at_origin, -np.inf, rel).max(-1)
        holds_pole = r_lo == 0
        phi_lo = np.where(holds_pole & ~at_origin.any(-1), 0.0, self.phi_center + rel_lo)
        phi_hi = np.where(holds_pole & ~at_origin.any(-1), 2 * np.pi, self.phi_center + rel_hi)
        shift = 2 * np.pi * np.floor(phi_lo / (2 * np.pi))
        self.phi_lo, self.phi_hi = phi_lo - shift, phi_hi - shift

        # Solid angle: the map's Jacobian is pi/4 and d(omega) = dA_disk / cos(theta).
        def signed_corner(u, v):
            return np.sign(u) * np.sign(v) * _corner_integral(np.abs(u), np.abs(v))

        rect = signed_corner(a1, b1) - signed_corner(a0, b1) - signed_corner(a1, b0) + signed_corner(a0, b0)
        self.solid_angle = (np.pi / 4) * rect
        self.projected_solid_angle = np.full(self.N**2, np.pi / self.N**2)

        # Cells off the diagonals lie in one wedge of the concentric map.
        far_a = np.minimum(np.abs(a0), np.abs(a1)) * ((a0 >= 0) | (a1 <= 0))
        far_b = np.minimum(np.abs(b0), np.abs(b1)) * ((b0 >= 0) | (b1 <= 0))
        near_a = np.maximum(np.abs(a0), np.abs(a1))
        near_b = np.maximum(np.abs(b0), np.abs(b1))
        self._wedge = np.where(far_a >= near_b, "wide", np.where(far_b >= near_a, "tall", None))

    def cell_of(self, w):
        w = np.asarray(w, dtype=float)
        cells = np.empty(w.shape[:-1], np.int64)
        _shirley_chiu_cells(*wedge_angles(w.reshape(-1, 3), True), self.N, cells.reshape(-1))
        return cells if cells.ndim else cells[()]

    def at(self, cell, uv, wedge=None):
        ib, ia = np.divmod(cell, self.N)
        a = -1 + (ia + uv[:, 0]) * (2 / self.N)
        b = -1 + (ib + uv[:, 1]) * (2 / self.N)
        return square_to_hemisphere(a, b, wedge)

    def sample(self, cell, n, rng):
        return self.at(int(cell), _stratified_unit_square(n, rng), self._wedge[cell])

    def singular_edges(self, cells):
        """Cells on the square's border reach the horizon there (a = +-1 or b = +-1)."""
        ib, ia = np.divmod(np.atleast_1d(cells), self.N)
        return np.stack([_ends(ia, self.N), _ends(ib, self.N)], -1)

    def folds(self, cells):
        """The concentric map switches wedges on the square's diagonals ``|a| = |b|`` (Shirley and Chiu 1997).

        They cut the cells with ``ia = ib`` and ``ia + ib = N - 1`` corner to
        corner, and both cut the centre cell of an odd N at the pole.
        """
        ib, ia = np.divmod(np.atleast_1d(cells), self.N)
        main, anti = ia == ib, ia + ib == self.N - 1
        a0 = -1 + 2 * ia / self.N
        rows = np.zeros((len(ia), 4))
        rows[:, 0] = np.where(main & anti, 4, np.where(main | anti, 2, 1))
        positive = a0 >= 0  # the cell's a runs away from the pole
        rows[:, 1] = np.where(main & anti, 0.5, np.where(positive, 0.0, 1.0))
        rows[:, 2] = np.where(main & anti, 0.5, np.where(main, rows[:, 1], 1.0 - rows[:, 1]))
        rim = (ia == 0) | (ia == self.N - 1)
        rows[:, 3] = ((main | anti) & rim) | (self.N == 1)
        return rows


class Rings(Partition):
    """Cells in rings of theta, each ring cut into equal azimuths; cells counted ring by ring from the pole.

    ``theta_edges (rings + 1,)`` radians, ``n_phi (rings,)``; the first cell
    of each ring starts at ``phi = offset * d_phi`` (0, or -1/2: centred on
    phi = 0). Within a cell, ``sin^2(theta)`` and phi are linear in (u, v),
    which keeps equal areas of (u, v) equal in projected solid angle.
    """

    def _rings(self, theta_edges, n_phi, offset: float, theta_center):
        self.ring_edges = np.asarray(theta_edges, float)  # (rings + 1,) radians
        self.ring_cells = np.asarray(n_phi)  # (rings,) azimuths per ring
        self.phi_offset = offset  # the first cell of a ring starts at phi_offset * d_phi
        self.ring = np.repeat(np.arange(len(n_phi)), n_phi)  # (n,) ring of each cell
        self.ring_first = np.concatenate([[0], np.cumsum(n_phi)[:-1]])  # (rings,) first cell of each ring
        ip = np.arange(self.ring.size) - self.ring_first[self.ring]
        d_phi = 2 * np.pi / self.ring_cells[self.ring]
        self.theta_lo, self.theta_hi = self.ring_edges[self.ring], self.ring_edges[self.ring + 1]
        self.theta_center = np.asarray(theta_center, float)[self.ring]
        self.phi_lo = np.mod((ip + offset) * d_phi, 2 * np.pi)
        self.phi_hi = self.phi_lo + d_phi
        self.phi_center = np.mod((ip + offset + 0.5) * d_phi, 2 * np.pi)
        self.solid_angle = (np.cos(self.theta_lo) - np.cos(self.theta_hi)) * d_phi
        self.projected_solid_angle = 0.5 * (np.sin(self.theta_hi) ** 2 - np.sin(self.theta_lo) ** 2) * d_phi

    def rings(self) -> list[tuple[float, int, float, float]]:
        """Per ring from the pole: its representative theta, azimuths, and theta bounds (radians)."""
        return [
            (self.theta_center[f], int(n), self.theta_lo[f], self.theta_hi[f])
            for f, n in zip(self.ring_first, self.ring_cells, strict=True)
        ]

    def cell_of(self, w):
        theta, phi = angles(w)
        ring = np.clip(np.searchsorted(self.ring_edges, theta, side="right") - 1, 0, len(self.ring_cells) - 1)
        n = self.ring_cells[ring]
        ip = np.mod(np.floor(phi * (n / (2 * np.pi)) - self.phi_offset).astype(np.int64), n)
        return self.ring_first[ring] + ip

    def at(self, cell, uv, wedge=None):
        s2_lo, s2_hi = np.sin(self.theta_lo[cell]) ** 2, np.sin(self.theta_hi[cell]) ** 2
        sin_theta = np.sqrt(s2_lo + uv[:, 0] * (s2_hi - s2_lo))
        phi = self.phi_lo[cell] + uv[:, 1] * (self.phi_hi[cell] - self.phi_lo[cell])
        return lift(sin_theta[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1))

    def sample(self, cell, n, rng):
        return self.at(cell, _stratified_unit_square(n, rng))

    def singular_edges(self, cells):
        """The first ring holds the pole (u = 0), the last reaches the horizon (u = 1); phi is smooth."""
        ring = self.ring[np.atleast_1d(cells)]
        return np.stack([_ends(ring, len(self.ring_cells)), np.full(len(ring), -1)], -1)


class Uniform(Rings):
    """``n_theta x n_phi`` cells of equal angular size; cell ``k = it * n_phi + ip``."""

    scheme = "uniform"

    def __init__(self, n_theta: int, n_phi: int):
        for name, value in (("n_theta", n_theta), ("n_phi", n_phi)):
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise GonioError(f"uniform resolution {name} = {value!r}: must be a positive integer")
        self.n_theta, self.n_phi = int(n_theta), int(n_phi)
        self.resolution = [self.n_theta, self.n_phi]
        d_theta = (np.pi / 2) / self.n_theta
        self._rings(
            np.arange(self.n_theta + 1) * d_theta,
            np.full(self.n_theta, self.n_phi),
            0.0,
            d_theta * (np.arange(self.n_theta) + 0.5),
        )
        self.phi_hi = (np.arange(self.n) % self.n_phi + 1) * (2 * np.pi / self.n_phi)  # as written before rings

    def cell_of(self, w):
        theta, phi = angles(w)
        it = np.clip((theta * (2 * self.n_theta / np.pi)).astype(np.int64), 0, self.n_theta - 1)
        ip = np.clip((phi * (self.n_phi / (2 * np.pi))).astype(np.int64), 0, self.n_phi - 1)
        return it * self.n_phi + ip


KLEMS_BASES = {  # LBNL/Klems angle bases: lower theta edge (deg) and azimuths of each ring (Radiance, bsdf_m.c)
    "full": ((0, 5, 15, 25, 35, 45, 55, 65, 75, 90), (1, 8, 16, 20, 24, 24, 24, 16, 12)),
    "half": ((0, 6.5, 19.5, 32.5, 46.5, 61.5, 76.5, 90), (1, 8, 12, 16, 20, 12, 4)),
    "quarter": ((0, 9, 27, 46, 66, 90), (1, 8, 12, 12, 8)),
}


class Klems(Rings):
    """The LBNL/Klems angle bases of WINDOW and Radiance: 145 (full), 73 (half) or 41 (quarter) cells.

    A polar cap, then rings whose azimuths are centred on ``phi = k 360 / n``
    (the first straddles phi = 0). Each cell's representative direction is
    the one the bases list: theta at the middle of its ring (0 for the cap),
    phi at its centre. Cells are counted from the pole outward, each ring
    from phi = 0 counterclockwise, as the XML's matrices are.
    """

    scheme = "klems"

    def __init__(self, basis: str = "full"):
        if basis not in KLEMS_BASES:
            raise GonioError(f"klems resolution = {basis!r}: must be one of {', '.join(map(repr, KLEMS_BASES))}")
        self.basis = basis
        self.resolution = [basis]
        edges, n_phi = KLEMS_BASES[basis]
        edges = np.radians(edges)
        center = 0.5 * (edges[:-1] + edges[1:])
        center[0] = 0.0
        self._rings(edges, np.array(n_phi), -0.5, center)

    @property
    def name(self) -> str:
        """The basis' name in WINDOW's XML: ``LBNL/Klems Full``, ``Half`` or ``Quarter``."""
        return f"LBNL/Klems {self.basis.capitalize()}"


def _ends(index: np.ndarray, n: int) -> np.ndarray:
    """For cells ``index`` of ``n`` along a coordinate: -1 inside, 0 the first, 1 the last, 2 if both."""
    first, last = index == 0, index == n - 1
    return np.where(first & last, 2, np.where(first, 0, np.where(last, 1, -1)))


class Directions(Partition):
    """Explicit incident directions (collimated incidence); incident side only.

    Cells have zero extent: bounds equal the direction, solid angles are 0.
    ``cell_of`` answers the nearest direction.
    """

    scheme = "directions"

    def __init__(self, theta, phi):
        theta, phi = np.atleast_1d(np.asarray(theta, dtype=float)), np.atleast_1d(np.asarray(phi, dtype=float))
        if theta.shape != phi.shape or theta.ndim != 1 or len(theta) == 0:
            raise GonioError("incident directions must be a non-empty list of [theta_deg, phi_deg] pairs")
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(phi))) or np.any((theta < 0) | (theta >= np.pi / 2)):
            raise GonioError(f"incident directions theta = {np.degrees(theta).tolist()} deg: each must be in [0, 90)")
        self.resolution = [len(theta)]
        phi = np.mod(phi, 2 * np.pi)
        self.theta_lo, self.theta_hi, self.theta_center = theta.copy(), theta.copy(), theta.copy()
        self.phi_lo, self.phi_hi, self.phi_center = phi.copy(), phi.copy(), phi.copy()
        self.solid_angle, self.projected_solid_angle = np.zeros(len(theta)), np.zeros(len(theta))

    @classmethod
    def from_degrees(cls, pairs) -> Directions:
        pairs = np.asarray(pairs, dtype=float).reshape(-1, 2)
        return cls(np.radians(pairs[:, 0]), np.radians(pairs[:, 1]))

    def cell_of(self, w):
        w = np.asarray(w, dtype=float)
        return np.argmax(w @ self.centers.T, axis=-1)

    def sample(self, cell, n, rng):
        return np.repeat(self.centers[cell][None, :], n, axis=0)


@numba.njit(nogil=True, cache=True)
def _shirley_chiu_cells(signed_r, angle, wide, N, cells):
    """Cell ``ib N + ia`` of each point of the square (a, b), given by its wedge (:func:`wedge_angles`)."""
    for i in range(len(wide)):
        a, b = square_point(signed_r[i], angle[i], wide[i])
        # a, b are in [-1, 1] so only the upper edge needs clamping.
        cells[i] = min(int((b + 1) * (0.5 * N)), N - 1) * N + min(int((a + 1) * (0.5 * N)), N - 1)


SCHEMES = {"shirley-chiu": ShirleyChiu, "uniform": Uniform, "klems": Klems, "directions": Directions}


def make_partition(scheme: str, resolution=None, directions=None) -> Partition:
    """A partition from its scheme name and resolution (or directions in degrees)."""
    if scheme == "shirley-chiu":
        return ShirleyChiu(resolution)
    if scheme == "uniform":
        res = np.atleast_1d(resolution)
        if res.shape != (2,):
            raise GonioError(f"uniform resolution = {resolution!r}: must be [n_theta, n_phi]")
        return Uniform(*(int(v) if float(v).is_integer() else v for v in res))
    if scheme == "klems":
        return Klems("full" if resolution is None else resolution)
    if scheme == "directions":
        return Directions.from_degrees(directions)
    raise GonioError(f"partition scheme = {scheme!r}: must be one of {', '.join(map(repr, SCHEMES))}")
