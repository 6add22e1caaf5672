"""Heightfield -> periodic triangle tile."""

import numpy as np
import pytest

from gonio import Heightfield
from gonio.mesh import build_tile


def test_tile_topology_and_normalisation():
    hf = Heightfield.gaussian(resolution=[16, 8], size=[2.0, 1.0], correlation_length=0.25, alpha=0.3)
    tile = build_tile(hf)
    assert len(tile.mesh.faces) == 2 * 16 * 8
    assert len(tile.mesh.vertices) == 17 * 9
    assert tile.period == (1.0, 0.5)
    assert tile.scale == 2.0
    assert np.all(tile.planes[:, 2] > 0)
    np.testing.assert_allclose(np.linalg.norm(tile.planes[:, :3], axis=1), 1, rtol=1e-12)
    # Projected area of the facets covers the period exactly once.
    areas = tile.mesh.area_faces * tile.planes[:, 2]
    assert areas.sum() == pytest.approx(0.5, rel=1e-6)
    assert tile.z_bottom < tile.mesh.vertices[:, 2].min() <= tile.mesh.vertices[:, 2].max() < tile.z_top


def test_tile_closes_against_its_translates():
    """The border row and column repeat the first: no seam, no skirt."""
    hf = Heightfield.gaussian(resolution=8, correlation_length=0.2, alpha=0.5, seed=4)
    v = build_tile(hf).mesh.vertices.reshape(9, 9, 3)
    np.testing.assert_array_equal(v[:, -1, 2], v[:, 0, 2])
    np.testing.assert_array_equal(v[-1, :, 2], v[0, :, 2])
    np.testing.assert_allclose(v[:, -1, 0] - v[:, 0, 0], 1.0)


def test_checkerboard_diagonals():
    """Faces c and c + 16 halve cell c along a diagonal that alternates in a checkerboard; all face up."""
    tile = build_tile(Heightfield.flat(resolution=4))
    v, f = tile.mesh.vertices, tile.mesh.faces
    for iy in range(4):
        for ix in range(4):
            c, v00 = 4 * iy + ix, 5 * iy + ix
            corners = {v00, v00 + 1, v00 + 5, v00 + 6}
            assert set(f[c]) | set(f[c + 16]) == corners
            diagonal = set(f[c]) & set(f[c + 16])
            assert diagonal == ({v00, v00 + 6} if (ix + iy) % 2 == 0 else {v00 + 1, v00 + 5})
    e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    np.testing.assert_allclose(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0], 2 * tile.period[0] ** 2 / 16 / 2)


def test_height_offset_does_not_change_the_tile():
    """Heights are centred before float32: a 1e4 offset leaves the mesh unchanged."""
    hf = Heightfield.gaussian(resolution=32, correlation_length=0.1, alpha=0.4, seed=1)
    shifted = Heightfield(hf.height + 1e4, hf.size)
    a, b = build_tile(hf), build_tile(shifted)
    np.testing.assert_allclose(a.mesh.vertices, b.mesh.vertices, atol=2e-7)


def test_planes_hold_every_vertex_of_their_face():
    tile = build_tile(Heightfield.gaussian(resolution=32, correlation_length=0.1, alpha=0.8, seed=2))
    v = tile.mesh.vertices[tile.mesh.faces]  # (F, 3, 3)
    n, c = tile.planes[:, :3], tile.planes[:, 3]
    distance = np.einsum("fj,fkj->fk", n, v) - c[:, None]
    assert np.abs(distance).max() < 1e-12
