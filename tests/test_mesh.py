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
    """Half the cells split along one diagonal, half along the other, alternating."""
    tile = build_tile(Heightfield.flat(resolution=4))
    faces = tile.mesh.faces[:16]  # first triangle of each cell
    corners = {(0, 1, 5), (0, 1, 6)}  # v00-v10-v11 (even) or v00-v10-v01 (odd) of cell 0 / 1
    assert tuple(faces[0]) == (0, 1, 6)
    assert tuple(faces[1] - 1) in corners
    even = faces[:, 2] - faces[:, 0] == 6
    assert even.sum() == 8
    assert np.array_equal(even.reshape(4, 4), (np.add.outer(np.arange(4), np.arange(4)) % 2 == 0))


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
