"""Periodic wrap tracing against known geometry."""

import numpy as np
import pytest

from gonio import Heightfield
from gonio.mesh import build_tile
from gonio.tracer import Tracer
from gonio.vec import spherical


@pytest.fixture(scope="module")
def flat():
    return Tracer(build_tile(Heightfield.flat(resolution=4)))


def test_vertical_rays_hit_the_plane_where_they_start(flat, rng):
    n = 1000
    o = np.column_stack([rng.random(n), rng.random(n), np.full(n, flat.tile.z_top)])
    d = np.tile([0.0, 0.0, -1.0], (n, 1))
    tr = flat.trace(o, d)
    assert len(tr.hit) == n
    assert len(tr.escaped) == 0
    assert len(tr.lost) == 0
    np.testing.assert_allclose(tr.point[:, :2], o[tr.hit, :2], atol=1e-12)
    np.testing.assert_allclose(tr.point[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.normal, np.tile([0, 0, 1.0], (n, 1)))
    assert tr.segments == n


@pytest.mark.parametrize("theta_deg", [45.0, 89.0, 89.9])
def test_grazing_rays_wrap_to_the_right_place(flat, rng, theta_deg):
    """A ray at theta_i lands at x0 + z0 tan(theta_i), wrapped into the period."""
    n = 2000
    z0 = 0.05  # above the slab: at 89.9 deg the ray crosses ~30 periods before it lands
    phi = rng.uniform(0, 2 * np.pi, n)
    d = -spherical(np.full(n, np.radians(theta_deg)), phi)
    o = np.column_stack([rng.random(n), rng.random(n), np.full(n, z0)])
    tr = flat.trace(o, d)
    assert len(tr.hit) == n
    travel = z0 * np.tan(np.radians(theta_deg))
    # one query per tile crossed, about 1 + travel (|cos phi| + |sin phi|) per ray
    crossings = travel * (np.abs(np.cos(phi)) + np.abs(np.sin(phi)))
    assert tr.segments == pytest.approx(n + crossings.sum(), rel=0.02)
    expected = np.mod(o[tr.hit, :2] - travel * np.column_stack([np.cos(phi), np.sin(phi)])[tr.hit], 1.0)
    gap = np.abs(tr.point[:, :2] - expected)
    assert np.minimum(gap, 1 - gap).max() < 1e-9


def test_upward_rays_escape_and_rays_under_the_surface_are_lost(flat, rng):
    n = 500
    o = np.column_stack([rng.random(n), rng.random(n), np.full(n, flat.tile.epsilon)])
    d = spherical(np.full(n, 1.2), rng.uniform(0, 2 * np.pi, n))
    tr = flat.trace(o, d)
    assert len(tr.escaped) == n
    below = o.copy()
    below[:, 2] = -flat.tile.epsilon
    tr = flat.trace(below, -d)  # heading further down: falls out of the bottom
    assert len(tr.lost) == n
    tr = flat.trace(below, d)  # heading up from below: hits the back face
    assert len(tr.lost) == n
    assert len(tr.hit) == 0


def test_the_facet_just_left_is_rejected(rng):
    """A ray leaving a facet from exactly on it never reports that facet again."""
    tracer = Tracer(build_tile(Heightfield.gaussian(resolution=32, correlation_length=0.2, alpha=0.5)))
    n = 4000
    o = np.column_stack([rng.random(n), rng.random(n), np.full(n, tracer.tile.z_top)])
    first = tracer.trace(o, np.tile([0.0, 0.0, -1.0], (n, 1)))
    # Leave each facet along its normal, starting exactly on it (no offset).
    tr = tracer.trace(first.point, first.normal, exclude=first.prim)
    again = np.isin(np.arange(len(first.hit)), tr.hit)
    assert not np.any(tr.prim == first.prim[tr.hit])
    assert len(tr.escaped) + again.sum() + len(tr.lost) == len(first.hit)
    assert len(tr.lost) <= 0.001 * n


def test_v_groove_second_bounce_geometry():
    """A vertical ray on a 40 deg groove facet reflects to the opposite facet (2 beta + beta > 90)."""
    beta = np.radians(40)
    tracer = Tracer(build_tile(Heightfield.v_grooves(40.0, grooves=1, resolution=[2, 2])))
    o = np.array([[0.5, 0.1, tracer.tile.z_top]])  # over the facet rising from the valley at y = 0
    first = tracer.trace(o, np.array([[0.0, 0.0, -1.0]]))
    np.testing.assert_allclose(first.normal[0], [0, -np.sin(beta), np.cos(beta)], atol=1e-7)
    r = np.array([0.0, 0.0, -1.0]) - 2 * np.dot([0, 0, -1.0], first.normal[0]) * first.normal[0]
    second = tracer.trace(first.point + tracer.tile.epsilon * first.normal, r[None], exclude=first.prim)
    assert len(second.hit) == 1
    np.testing.assert_allclose(second.normal[0], [0, np.sin(beta), np.cos(beta)], atol=1e-7)


def test_rays_keep_their_own_directions_when_some_wrap_and_some_retry(flat):
    """A pass where one ray is retried after a self-hit and another wraps: each keeps its direction."""
    tile = flat.tile
    # Ray 0 sits on facet 0 pointing down into it (a forced self-hit); ray 1 leaves the tile sideways.
    v = tile.mesh.vertices[tile.mesh.faces[0]].mean(axis=0)
    o = np.array([v, [1 - 1e-6, 0.5, 0.5 * tile.z_top]])  # ray 1 lands ~5e-6 past the edge
    d = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, -0.8]])
    together = flat.trace(o, d, exclude=np.array([0, -1]))
    alone = flat.trace(o[1:], d[1:])
    assert 1 in together.hit
    k = list(together.hit).index(1)
    np.testing.assert_allclose(together.point[k], alone.point[0], atol=1e-12)


def test_a_vertical_ray_starting_just_outside_the_tile_is_folded_back(flat):
    o = np.array([[-1e-6, 0.3, flat.tile.z_top], [1.0 + 1e-6, 0.7, flat.tile.z_top]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    tr = flat.trace(o, d)
    assert sorted(tr.hit) == [0, 1]
    assert np.all(np.isfinite(tr.point))
    assert tr.segments <= 4


def test_rays_traced_in_packets_end_as_each_ray_traced_alone(rng):
    """Lanes of one packet share nothing: 300 rays together (hits, wraps, escapes, self-hits,
    losses) end exactly as each one traced on its own."""
    tracer = Tracer(build_tile(Heightfield.gaussian(resolution=16, correlation_length=0.25, alpha=0.8, seed=4)))
    n = 300
    o = np.column_stack([rng.random(n), rng.random(n), np.full(n, tracer.tile.z_top)])
    first = tracer.trace(o, -spherical(np.full(n, np.radians(80.0)), rng.uniform(0, 2 * np.pi, n)))
    # Leave each facet from exactly on it, along directions from grazing to steep: self-hits and wraps.
    d = spherical(rng.uniform(0, np.radians(89.0), len(first.hit)), rng.uniform(0, 2 * np.pi, len(first.hit)))
    d = np.where((d @ np.array([0, 0, 1.0]) < 0)[:, None], -d, d)
    together = tracer.trace(first.point, d, exclude=first.prim)
    fates = {"hit": together.hit, "escaped": together.escaped, "lost": together.lost}
    assert together.self_hits > 0
    assert all(len(rays) > 0 for rays in fates.values())
    assert together.segments > len(d)  # some rays were queried more than once
    segments = 0
    for i in range(len(d)):
        alone = tracer.trace(first.point[i : i + 1], d[i : i + 1], exclude=first.prim[i : i + 1])
        segments += alone.segments
        for name, rays in fates.items():
            assert (i in rays) == (len(getattr(alone, name)) == 1), (i, name)
        if i in together.hit:
            k = list(together.hit).index(i)
            assert together.prim[k] == alone.prim[0]
            np.testing.assert_array_equal(together.point[k], alone.point[0])
    assert segments == together.segments
