"""Numerical hard cases: each stays finite, closes its energy books, reports (little) unresolved energy, and ends.

Every case goes through :func:`shoot`, which checks the same things: finite
estimates and error bars, energy closure (reflected + absorbed + trapped +
unresolved = 1, DESIGN §3), the binned BRDF adding up to the reflected energy,
unresolved energy at most ``unresolved``, and an end within ``seconds`` (a
bound for hangs, not a speed test: every tracing loop is bounded).
"""

import dataclasses
import time

import numpy as np
import pytest
import trimesh

from gonio import Heightfield
from gonio.binning import Directions, ShirleyChiu, Uniform
from gonio.mesh import build_tile, facet_planes
from gonio.simulate import trace_cell
from gonio.tracer import MAX_WRAPS, Tracer
from gonio.vec import spherical

from .conftest import record


def shoot(surface, theta_deg, rays=20_000, bounces=1, receiver=None, unresolved=1e-3, seconds=60.0, phi_deg=0.0):
    """One collimated incident direction on ``surface`` (a Heightfield or a Tile); the checked CellResult."""
    start = time.perf_counter()
    tile = build_tile(surface) if isinstance(surface, Heightfield) else surface
    receiver = receiver or ShirleyChiu(16)
    incident = Directions(np.radians([theta_deg]), np.radians([phi_deg]))
    r = trace_cell(Tracer(tile), incident, receiver, 0, rays, bounces, np.random.default_rng(7))
    elapsed = time.perf_counter() - start
    for values in (r.brdf, r.stderr):
        assert np.isfinite(values).all()
        assert (values >= 0).all()
    books = r.energy
    closure = books["reflected"] + books["absorbed"] + books["trapped"] + books["unresolved"]
    np.testing.assert_allclose(closure, 1.0, rtol=0, atol=1e-12)
    P = receiver.projected_solid_angle[:, None]
    np.testing.assert_allclose((r.brdf * P).sum(axis=0), books["reflected"], rtol=1e-12, atol=1e-15)
    record(
        f"theta_i {theta_deg:g}, {bounces} bounce(s)",
        f"reflected {books['reflected'].max():.4f}, trapped {books['trapped'].max():.1e}, "
        f"unresolved {books['unresolved'].max():.1e}, |closure - 1| {np.abs(closure - 1).max():.1e}, "
        f"{r.segments / rays:.2f} segments per ray, {elapsed:.2f} s",
    )
    assert books["unresolved"].max() <= unresolved, books
    assert elapsed < seconds, f"took {elapsed:.1f} s"
    return r


def mirror_cell(receiver, theta_deg, phi_deg=0.0):
    """The outgoing cell holding the mirror direction of incidence (theta, phi)."""
    return int(receiver.cell_of(spherical(np.radians(theta_deg), np.radians(phi_deg) + np.pi)))


# 10 deg rings and 22.5 deg sectors: incidence at phi = 191.25 deg mirrors into the middle of a sector.
RINGS = Uniform(9, 16)
MID_SECTOR = 180.0 + 11.25


def in_cell(r, receiver, cell):
    """Fraction of the reflected energy leaving through ``cell``."""
    return float(r.brdf[cell, 0] * receiver.projected_solid_angle[cell] / r.energy["reflected"][0])


# -- grazing incidence and the horizon -----------------------------------------


@pytest.mark.parametrize("theta", [85.0, 89.0, 89.9])
def test_grazing_incidence_on_a_rough_surface(theta):
    hf = Heightfield.gaussian(resolution=128, correlation_length=1 / 16, alpha=0.3, seed=2)
    r = shoot(hf, theta, bounces=4)
    assert r.energy["reflected"][0] > 0.5  # mirror facets, 4 bounces: most light gets out


@pytest.mark.parametrize("receiver", [ShirleyChiu(16), Uniform(9, 16)], ids=["shirley-chiu", "uniform"])
def test_flat_mirror_at_89_9_deg_puts_everything_in_the_horizon_cell(receiver):
    r = shoot(Heightfield.flat(), 89.9, receiver=receiver, unresolved=0.0)
    j = mirror_cell(receiver, 89.9)
    assert receiver.theta_hi[j] == pytest.approx(np.pi / 2)  # a cell that reaches the horizon
    # All rays leave through j: f_j P_j = 1 exactly, and no other cell sees any.
    assert r.brdf[j, 0] * receiver.projected_solid_angle[j] == pytest.approx(1.0, abs=1e-12)
    assert np.count_nonzero(r.brdf[:, 0]) == 1


@pytest.mark.parametrize("receiver", [ShirleyChiu(8), Uniform(4, 8)], ids=["shirley-chiu", "uniform"])
def test_directions_on_and_below_the_horizon_bin_into_real_cells(receiver):
    phi = np.linspace(0, 2 * np.pi, 721)
    on = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)
    below = on - np.array([0.0, 0.0, 1e-17])
    for w in (on, below):
        cells = receiver.cell_of(w)
        assert ((cells >= 0) & (cells < receiver.n)).all()
        assert np.all(receiver.theta_hi[cells] == pytest.approx(np.pi / 2))


def test_rays_running_along_the_surface_end_within_the_wrap_bound():
    """Horizontal rays inside the slab: over a flat surface they wrap forever, so the bound must stop them."""
    tile = build_tile(Heightfield.flat(resolution=4))
    n = 200
    o = np.column_stack([np.linspace(0, 1, n), np.full(n, 0.5), np.zeros(n)])  # on the plane itself
    d = np.tile([1.0, 0.0, 0.0], (n, 1))
    start = time.perf_counter()
    tr = Tracer(tile).trace(o, d)
    assert time.perf_counter() - start < 30
    assert len(tr.lost) + len(tr.hit) + len(tr.escaped) == n  # accounted for, never dropped
    assert tr.segments <= n * MAX_WRAPS
    # Over a rough surface the same rays run into bumps.
    rough = build_tile(Heightfield.gaussian(resolution=64, correlation_length=1 / 8, alpha=0.5, seed=3))
    tr = Tracer(rough).trace(o, d)
    assert np.isfinite(tr.point).all()
    assert np.isfinite(tr.normal).all()
    assert len(tr.hit) + len(tr.lost) + len(tr.escaped) == n


# -- near mirror and very rough --------------------------------------------------


@pytest.mark.parametrize("theta", [35.0, 89.9])
def test_near_mirror_alpha_1e_4_reflects_into_the_mirror_cell(theta):
    hf = Heightfield.gaussian(resolution=128, correlation_length=1 / 16, alpha=1e-4, seed=4)
    r = shoot(hf, theta, receiver=RINGS, phi_deg=MID_SECTOR)
    # Slopes of 1e-4 tilt reflections by ~2e-4 rad, far inside the cell around the mirror direction.
    assert in_cell(r, RINGS, mirror_cell(RINGS, theta, MID_SECTOR)) == pytest.approx(1.0, abs=1e-3)
    assert r.energy["trapped"][0] < 1e-3


@pytest.mark.parametrize("bounces", [1, 40])
def test_very_rough_alpha_2(bounces):
    hf = Heightfield.gaussian(resolution=128, correlation_length=1 / 16, alpha=2.0, seed=5)
    r = shoot(hf, 40.0, bounces=bounces, unresolved=2e-3)
    if bounces == 1:
        assert r.energy["trapped"][0] > 0.3  # slopes of ~63 deg: much of the light meets the surface again
    else:
        assert r.energy["trapped"][0] < 0.01  # lossless mirrors: nearly all of it gets out in the end


def test_v_grooves_at_85_deg_release_every_ray_within_the_wedge_bound():
    """A mirror wedge of opening beta reflects a ray at most ceil(pi / beta) times (billiards in a wedge).

    Facets at 85 deg make beta = 10 deg: at most 18 reflections, then the ray escapes,
    so with 19 bounces allowed nothing is trapped and everything is reflected.
    """
    hf = Heightfield.v_grooves(85.0, grooves=4)
    for theta in (0.0, 30.0, 60.0):
        r = shoot(hf, theta, bounces=19, phi_deg=90.0)  # across the grooves
        assert r.energy["trapped"][0] == 0.0
        assert r.energy["reflected"][0] == pytest.approx(1.0 - r.energy["unresolved"][0], abs=1e-12)
        assert r.energy["by_bounce"][18:].sum() == 0.0  # no ray needed a 19th reflection


# -- sizes and precision ---------------------------------------------------------


def test_2_x_2_heightfields():
    r = shoot(Heightfield.flat(resolution=2), 35.0, receiver=RINGS, unresolved=0.0, phi_deg=MID_SECTOR)
    assert in_cell(r, RINGS, mirror_cell(RINGS, 35.0, MID_SECTOR)) == pytest.approx(1.0, abs=1e-12)
    shoot(Heightfield(np.array([[0.0, 0.3], [0.1, -0.2]])), 40.0, bounces=8)


@pytest.mark.slow
def test_4096_x_4096_heightfield():
    """33.5 million facets (about 8 GB at peak): builds, traces and closes its books."""
    hf = Heightfield.gaussian(resolution=4096, correlation_length=8 / 4096, alpha=0.4, seed=6)
    r = shoot(hf, 45.0, rays=20_000, seconds=600)
    assert 0.8 < r.energy["reflected"][0] < 1.0


def test_heights_offset_by_1e4_periods_keep_float32_precision():
    """Embree works in float32, whose spacing at 1e4 is 1e-3: without centring, a near-mirror would blur."""
    base = Heightfield.gaussian(resolution=128, correlation_length=1 / 16, alpha=1e-4, seed=8)
    j = mirror_cell(RINGS, 35.0, MID_SECTOR)
    for offset in (0.0, 1e4, -1e4):
        r = shoot(Heightfield(base.height + offset, base.size), 35.0, receiver=RINGS, phi_deg=MID_SECTOR)
        assert in_cell(r, RINGS, j) == pytest.approx(1.0, abs=1e-3)
        assert r.energy["trapped"][0] < 1e-3


@pytest.mark.parametrize("wall", [0.05, 1.0, 100.0], ids=["81deg", "89.6deg", "89.996deg"])
def test_steps_with_near_vertical_walls(wall):
    """Terraces: four flat steps of height ``wall`` (a sample apart: walls of slope wall * 128) and the cliff back."""
    x = np.arange(128)
    height = np.broadcast_to(wall * np.floor(x / 32), (128, 128))
    hf = Heightfield(height)
    for theta, bounces in ((0.0, 1), (45.0, 1), (60.0, 16)):
        r = shoot(hf, theta, bounces=bounces, phi_deg=180.0)
        if theta == 0.0:
            # The treads are flat mirrors: only the walls' sliver of projected area sends light elsewhere.
            assert r.energy["reflected"][0] > 0.9


def test_degenerate_zero_area_facets_are_harmless():
    """A heightfield grid has none, but a tile with collapsed and collinear faces must trace the same."""
    hf = Heightfield.gaussian(resolution=32, correlation_length=1 / 8, alpha=0.4, seed=9)
    tile = build_tile(hf)
    v, f = tile.mesh.vertices, tile.mesh.faces
    assert np.all(np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) > 0)
    collapsed = np.column_stack([f[:50, 0], f[:50, 0], f[:50, 1]])  # two corners coincide: a segment
    point = np.repeat(f[50:60, 2:], 3, axis=1)  # all three coincide
    faces = np.concatenate([f, collapsed, point])
    planes = facet_planes(v, faces)
    assert np.isfinite(planes).all()
    bad = dataclasses.replace(tile, mesh=trimesh.Trimesh(v, faces, process=False, validate=False), planes=planes)
    receiver = ShirleyChiu(8)
    clean, dirty = shoot(tile, 35.0, bounces=4, receiver=receiver), shoot(bad, 35.0, bounces=4, receiver=receiver)
    np.testing.assert_array_equal(dirty.brdf, clean.brdf)  # Embree never hits a zero-area face
