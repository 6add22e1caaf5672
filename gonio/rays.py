"""Primary rays: where an incident cell's rays start and where they go, and the random streams they come from.

Rays start on a plane above the highest point of the surface with origins
uniform over the period and directions sampled in the incident cell with
density proportional to cos(theta_i) (stratified), each carrying equal power
(DESIGN §3). Origins are listed in spatial order so that consecutive rays are
neighbours, which keeps Embree's traversal coherent (about twice as fast).
Every batch of rays draws from its own stream, keyed by its position in the
run (:func:`substream`), so that a table does not depend on how its batches
were spread over threads, processes or machines.
"""

from __future__ import annotations

import numba
import numpy as np

from .binning import Directions, Partition
from .mesh import Tile
from .schema import FINITE_MARGIN

ORIGIN_GRID = 64  # origins come bucket by bucket on a 64 x 64 grid: coherent rays, ~2x Embree speed


def _bucket_corners(g: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left corners, in bucket units, of a g x g grid visited row by row, serpentine."""
    iy, ix = np.divmod(np.arange(g * g), g)
    ix = np.where(iy % 2 == 1, g - 1 - ix, ix)
    return ix.astype(float), iy.astype(float)


_BUCKETS = _bucket_corners(ORIGIN_GRID)


def uniform_origins(period: tuple[float, float], n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` independent uniform points over the period, listed in spatial order.

    Bucket counts on a ``ORIGIN_GRID`` x ``ORIGIN_GRID`` grid are drawn (those of
    n uniform bucket choices: multinomial) and each point is uniform in its bucket: as a set
    these are exactly ``n`` iid uniform points, but neighbours in the list are
    neighbours on the surface, which keeps Embree's traversal coherent.

    Returns
    -------
    (n, 2) float
    """
    g = ORIGIN_GRID
    counts = np.bincount(rng.integers(0, g * g, n), minlength=g * g)  # multinomial bucket counts
    xy = rng.random((n, 2))
    _into_buckets(xy, counts, *_BUCKETS, period[0] / g, period[1] / g)
    return xy


@numba.njit(nogil=True, cache=True)
def _into_buckets(xy, counts, corner_x, corner_y, size_x, size_y):
    """In place: the points, ``counts[b]`` by ``counts[b]``, move from [0, 1)^2 into bucket ``b``."""
    i = 0
    for b in range(len(counts)):
        for _ in range(counts[b]):
            xy[i, 0] = (xy[i, 0] + corner_x[b]) * size_x
            xy[i, 1] = (xy[i, 1] + corner_y[b]) * size_y
            i += 1


def primary_rays(
    tile: Tile, incident: Partition, cell: int, n: int, rng: np.random.Generator, margin: float = FINITE_MARGIN
):
    """Rays launched for an incident cell: origins on the top plane, travelling along ``-wi``.

    Origins and directions are independent: the directions come in random
    stratum order, the origins in spatial order (:func:`uniform_origins`).
    On a finite patch the rays are aimed at points uniform over the patch
    without a ``margin`` (fraction of each side) at mid height, so that the
    beam's footprint stays inside the patch; each starts on the top plane
    above its aim point.

    Returns
    -------
    origins : (n, 3) float, on the plane z = ``tile.z_top``; uniform over the period if periodic
    directions : (n, 3) float, unit, pointing down
    """
    directions = incident.sample(cell, n, rng)
    return _place(tile, uniform_origins((1.0, 1.0), n, rng), directions, margin), -directions


def sobol_dimensions(incident: Partition) -> int:
    """Coordinates of a quasi-random ray: origin (2), and the direction in its cell (2; none if collimated).

    Collimated incidence from every azimuth (the isotropic rgl nodes) takes one for the azimuth.
    """
    if isinstance(incident, Directions):
        return 3 if getattr(incident, "isotropic", False) else 2
    return 4


def sobol_rays(tile: Tile, incident: Partition, cell: int, points: np.ndarray, margin: float = FINITE_MARGIN):
    """Rays from quasi-random ``points`` in [0, 1)^d (origin, then direction), as :func:`primary_rays`.

    ``d``: :func:`sobol_dimensions`. Rays are put in spatial order of their origins, for coherent traversal.
    """
    g = ORIGIN_GRID
    ix, iy = (points[:, 0] * g).astype(np.int64), (points[:, 1] * g).astype(np.int64)
    points = points[np.argsort(iy * g + np.where(iy % 2 == 1, g - 1 - ix, ix), kind="stable")]
    if isinstance(incident, Directions) and points.shape[1] == 3:  # one elevation, every azimuth
        theta, phi = incident.theta_center[cell], 2 * np.pi * points[:, 2]
        directions = np.stack(
            [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.full(len(phi), np.cos(theta))], -1
        )
    elif isinstance(incident, Directions):
        directions = np.repeat(incident.centers[cell][None, :], len(points), axis=0)
    else:
        directions = incident.at(np.full(len(points), cell), points[:, 2:4])
    return _place(tile, points[:, :2], directions, margin), -directions


def _place(tile: Tile, xy: np.ndarray, wi: np.ndarray, margin: float) -> np.ndarray:
    """Origins on the top plane from fractions ``xy`` of the period (aim points on a finite patch). ``-> (n, 3)``"""
    period = np.array(tile.period)
    origins = np.empty((len(xy), 3))
    if tile.periodic:
        _on_top_plane(xy, *period, tile.z_top, origins)
        return origins
    origins[:, 2] = tile.z_top
    origins[:, :2] = (margin + (1 - 2 * margin) * xy) * period
    # Mesh heights are centred on z = 0: step back from the aim point to the top plane.
    origins[:, :2] += wi[:, :2] * (tile.z_top / wi[:, 2])[:, None]
    return origins


@numba.njit(nogil=True, cache=True)
def _on_top_plane(xy, px, py, z_top, origins):
    """``origins = (x px, y py, z_top)`` for fractions ``xy`` (n, 2) of the period."""
    for i in range(len(xy)):
        origins[i, 0], origins[i, 1], origins[i, 2] = xy[i, 0] * px, xy[i, 1] * py, z_top


def child(seed: np.random.SeedSequence, k: int) -> np.random.SeedSequence:
    """Stream ``k`` under ``seed``: a realisation's under its cell's, a batch's under its realisation's.

    Keyed by position, not drawn in turn: a batch gets the same rays whichever
    thread, process or machine traces it, and in whatever order.
    """
    return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, k))


def substream(seed: np.random.SeedSequence, k: int) -> np.random.Generator:
    """The generator of batch (or replicate) ``k`` of a stream ``seed`` (:func:`child`)."""
    return np.random.default_rng(child(seed, k))


def stream_of(rng: np.random.Generator | np.random.SeedSequence) -> np.random.SeedSequence:
    """A cell's stream: given as such, or drawn from a generator."""
    if isinstance(rng, np.random.SeedSequence):
        return rng
    return np.random.SeedSequence(rng.integers(0, 2**63, 4).tolist())
