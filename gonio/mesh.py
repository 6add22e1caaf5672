"""Heightfield -> one tile of the periodic triangle mesh.

The tile covers one period. Its border row and column repeat the first, so
the tile closes exactly against its translated copies: no seam and no skirt.
A finite heightfield (a patch that is not tiled) spans its samples only.
Each grid cell holds two triangles; the diagonal alternates in a
checkerboard so that no diagonal direction is preferred. The two halves of a
cell are listed as Embree splits a quad, so that the grid goes to Embree as
a quad mesh (gonio.embree). Coordinates are normalised (longer period = 1,
heights centred on zero) so that float32, which Embree uses, keeps its
precision whatever the user's units and offsets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from .heightfield import Heightfield

if TYPE_CHECKING:
    import trimesh

_embree_dtype = np.float32  # Embree stores vertices in float32


@dataclass(frozen=True, eq=False)
class Tile:
    """One period of the surface, in normalised coordinates.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        ``(nx+1)(ny+1)`` vertices and ``2 nx ny`` faces (a finite patch:
        ``nx ny`` and ``2 (nx-1)(ny-1)``), counter-clockwise seen from +z.
        Vertex coordinates are exactly float32 values.
    period : (px, py) float
        Period lengths in normalised units; the longer one is 1.
    z_top, z_bottom : float
        Planes strictly above and below every vertex.
    scale : float
        Physical length of one normalised unit.
    periodic : bool
        Whether the surface is the tiling of this tile (else the tile alone).
    planes : (F, 4) float64
        ``(n, c)`` per face: unit normal n (n_z > 0) and the plane ``n . x = c``,
        packed so that a hit costs one lookup.
    """

    mesh: trimesh.Trimesh
    period: tuple[float, float]
    z_top: float
    z_bottom: float
    scale: float
    planes: np.ndarray
    periodic: bool = True

    @property
    def epsilon(self) -> float:
        """Offset along the facet normal for secondary ray origins.

        2^-20 of the tile's extent: about 16 float32 ulps of the largest
        coordinate, and far below the size of any facet.
        """
        return 2.0**-20 * max(1.0, self.z_top - self.z_bottom)


def grid_faces(nx: int, ny: int) -> np.ndarray:
    """Faces of an ``(ny+1) x (nx+1)`` vertex grid, checkerboard diagonals.

    Face c and face c + nx ny are the two halves of cell c (row-major), listed
    as ``(v0, v1, v3)`` and ``(v2, v3, v1)`` of the quad ``v0 v1 v2 v3``
    split along v1-v3, as Embree splits a quad (gonio.embree.paired_quads).

    Returns
    -------
    (2 nx ny, 3) int
        Vertex indices (row-major ``iy * (nx+1) + ix``), counter-clockwise seen from +z.
    """
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    v00 = iy * (nx + 1) + ix
    v10, v01, v11 = v00 + 1, v00 + (nx + 1), v00 + (nx + 2)
    even = ((ix + iy) % 2 == 0)[..., None]
    # Even cells split along v00-v11 (the quad v10 v11 v01 v00), odd cells along v10-v01 (v00 v10 v11 v01).
    quad = np.where(even, np.stack([v10, v11, v01, v00], -1), np.stack([v00, v10, v11, v01], -1))
    quad = quad.reshape(-1, 4)
    return np.concatenate([quad[:, [0, 1, 3]], quad[:, [2, 3, 1]]])


def facet_planes(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F, 4)`` unit normal and offset ``(n, c)`` of each face's plane ``n . x = c``.

    A zero-area face (coincident or collinear vertices; a heightfield grid
    has none, an imported mesh may) has no normal of its own: it gets +z and
    the plane through its first vertex, so that nothing downstream sees nan.
    Embree never reports a hit on such a face.
    """
    planes = np.empty((len(faces), 4))
    _facet_planes(np.ascontiguousarray(vertices, dtype=float), np.ascontiguousarray(faces, dtype=np.int64), planes)
    return planes


@numba.njit(nogil=True, cache=True)
def _facet_planes(vertices, faces, planes):
    """Per face: n = e1 x e2 / |e1 x e2| (e1 = v1 - v0, e2 = v2 - v0), c = n . v0."""
    for f in range(len(faces)):
        v0, v1, v2 = vertices[faces[f, 0]], vertices[faces[f, 1]], vertices[faces[f, 2]]
        e1x, e1y, e1z = v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]
        e2x, e2y, e2z = v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]
        nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        if length == 0:
            nx, ny, nz = 0.0, 0.0, 1.0
        else:
            nx, ny, nz = nx / length, ny / length, nz / length
        planes[f, 0], planes[f, 1], planes[f, 2] = nx, ny, nz
        planes[f, 3] = nx * v0[0] + ny * v0[1] + nz * v0[2]


def build_tile(hf: Heightfield) -> Tile:
    """The periodic mesh tile of a heightfield (see the module docstring)."""
    scale = max(hf.size)
    dx, dy = hf.spacing[0] / scale, hf.spacing[1] / scale
    z = (hf.height - 0.5 * (hf.height.max() + hf.height.min())) / scale
    if hf.periodic:
        z = np.pad(z, ((0, 1), (0, 1)), mode="wrap")
    ny, nx = z.shape[0] - 1, z.shape[1] - 1  # cells
    y, x = np.meshgrid(np.arange(ny + 1) * dy, np.arange(nx + 1) * dx, indexing="ij")
    vertices = np.stack([x, y, z], -1).reshape(-1, 3).astype(_embree_dtype).astype(float)
    faces = grid_faces(nx, ny)
    planes = facet_planes(vertices, faces)
    import trimesh  # here: it takes ~0.75 s to import, and only a tile needs it (not info, lookup or compare)

    mesh = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    z_lo, z_hi = vertices[:, 2].min(), vertices[:, 2].max()
    margin = 2.0**-16 * max(1.0, z_hi - z_lo)
    return Tile(
        mesh=mesh,
        period=(float(vertices[nx, 0]), float(vertices[-1, 1])),
        z_top=float(z_hi + margin),
        z_bottom=float(z_lo - margin),
        scale=float(scale),
        planes=planes,
        periodic=hf.periodic,
    )
