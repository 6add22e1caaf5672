"""Embree through its C API (gonio.embree): the same answers as a brute-force intersection and as embreex."""

import gc
import weakref

import numpy as np
import pytest
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from gonio.embree import TriangleScene, first_hits, paired_quads
from gonio.heightfield import Heightfield
from gonio.mesh import build_tile
from gonio.vec import unit


def brute_force(vertices, faces, o, d):
    """First hit (facet, t) of each ray over every facet, Moller-Trumbore in float64; the smallest
    barycentric coordinate and edge margin too, to leave out rays that graze an edge."""
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    facet = np.full(len(o), -1)
    margin = np.full(len(o), np.inf)
    t_best = np.full(len(o), np.inf)
    for i in range(len(o)):
        p = np.cross(d[i], e2)
        det = np.einsum("ij,ij->i", e1, p)
        s = o[i] - v0
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.einsum("ij,ij->i", s, p) / det
            q = np.cross(s, e1)
            v = q @ d[i] / det
            t = np.einsum("ij,ij->i", q, e2) / det
        inside = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        near = np.abs(np.minimum(np.minimum(u, v), 1 - u - v))
        margin[i] = np.nanmin(np.where(np.abs(t) < 10, near, np.inf))  # how close the ray passes to an edge
        if inside.any():
            k = np.flatnonzero(inside)[np.argmin(t[inside])]
            facet[i], t_best[i] = k, t[k]
    return facet, t_best, margin


def random_rays(tile, n, rng):
    o = np.column_stack([rng.random((n, 2)) * tile.period, np.full(n, tile.z_top)])
    d = unit(np.column_stack([rng.normal(0, 0.5, (n, 2)), -np.ones(n)]))
    return o, d


@pytest.mark.parametrize("layout", ["quads", "triangles"])
def test_first_hits_match_a_brute_force_intersection(layout):
    """The grid goes to Embree as quads; the same faces in shuffled order do not pair up and go as triangles."""
    tile = build_tile(Heightfield.gaussian(resolution=8, correlation_length=0.3, alpha=0.6, seed=3))
    faces = tile.mesh.faces
    order = np.arange(len(faces)) if layout == "quads" else np.random.default_rng(0).permutation(len(faces))
    scene = TriangleScene(tile.mesh.vertices, faces[order])
    assert scene.half == (len(faces) // 2 if layout == "quads" else 0)
    rng = np.random.default_rng(1)
    o, d = random_rays(tile, 400, rng)
    prim = np.empty(len(o), np.int32)
    first_hits(scene.handle, scene.half, o, d, prim)
    facet, _, margin = brute_force(tile.mesh.vertices, faces, o, d)
    clear = margin > 1e-5  # rays that pass an edge within float32 reach may name either facet
    assert clear.sum() > 300
    assert (facet[clear] >= 0).sum() > 200
    np.testing.assert_array_equal(np.where(prim >= 0, order[prim], -1)[clear], facet[clear])


def test_paired_quads_are_the_cells_of_the_grid():
    """Each quad is one grid cell, its two faces sharing the quad's v1-v3 edge; anything else is not paired."""
    faces = build_tile(Heightfield.flat(resolution=4)).mesh.faces
    quads = paired_quads(faces)
    assert quads.shape == (16, 4)
    for q, (v0, v1, v2, v3) in enumerate(quads):
        assert tuple(faces[q]) == (v0, v1, v3)
        assert tuple(faces[q + 16]) == (v2, v3, v1)
        assert len({v0, v1, v2, v3}) == 4
    swapped = faces.copy()
    swapped[[0, 1]] = swapped[[1, 0]]
    assert paired_quads(swapped) is None  # face 16 is not the partner of face 0
    assert paired_quads(faces[:-1]) is None
    assert paired_quads(faces[:0]) is None


def test_first_hits_match_embreex_on_the_same_mesh():
    tile = build_tile(Heightfield.gaussian(resolution=64, correlation_length=0.1, alpha=0.4, seed=5))
    scene = TriangleScene(tile.mesh.vertices, tile.mesh.faces)
    reference = rtcore_scene.EmbreeScene(robust=True)
    TriangleMesh(reference, tile.mesh.vertices.astype(np.float32), tile.mesh.faces.astype(np.int32))
    o, d = random_rays(tile, 20_000, np.random.default_rng(2))
    prim = np.empty(len(o), np.int32)
    first_hits(scene.handle, scene.half, o, d, prim)
    expected = reference.run(o.astype(np.float32), d.astype(np.float32))
    assert np.mean(prim == expected) == 1.0


def test_a_scene_is_released_with_its_object():
    tile = build_tile(Heightfield.flat(resolution=4))
    scene = TriangleScene(tile.mesh.vertices, tile.mesh.faces)
    finalizer = scene._release
    ref = weakref.ref(scene)
    del scene
    gc.collect()
    assert ref() is None
    assert not finalizer.alive
