"""Hemisphere partitions: exact measures, direction <-> cell, cosine-weighted stratified sampling."""

import numpy as np
import pytest
from scipy import integrate, stats

from gonio.binning import Directions, Klems, ShirleyChiu, Uniform, make_partition
from gonio.concentric import disk_to_square, square_to_disk
from gonio.errors import GonioError

from .conftest import concentric

PARTITIONS = [
    ShirleyChiu(1),
    ShirleyChiu(2),
    ShirleyChiu(5),
    ShirleyChiu(8),
    Uniform(9, 12),
    Uniform(1, 1),
    Uniform(4, 7),
    Klems("full"),
    Klems("half"),
    Klems("quarter"),
]


@pytest.mark.parametrize("p", PARTITIONS, ids=lambda p: f"{p.scheme}{p.resolution}")
def test_measures_cover_the_hemisphere(p):
    """Solid angles sum to 2 pi and projected solid angles to pi."""
    assert p.solid_angle.sum() == pytest.approx(2 * np.pi, rel=1e-12)
    assert p.projected_solid_angle.sum() == pytest.approx(np.pi, rel=1e-12)
    assert np.all(p.projected_solid_angle < p.solid_angle + 1e-15)


@pytest.mark.parametrize("N", [1, 3, 4, 8])
def test_shirley_chiu_projected_solid_angle_is_pi_over_n_squared(N):
    np.testing.assert_allclose(ShirleyChiu(N).projected_solid_angle, np.pi / N**2, rtol=1e-15)


def _wedge_solid_angle(u0, u1, v0, v1):
    """int over {u >= |v|} of the rectangle [u0,u1]x[v0,v1] of du dv / sqrt(1 - u^2), times pi/4.

    In the wedge where u is the larger coordinate the integrand depends on u only, so the
    integral is that of the chord length in v; u = sin t removes the rim singularity.
    """
    lo, hi = max(u0, 0.0), max(u1, 0.0)
    if hi <= lo:
        return 0.0

    def chord(t):
        u = np.sin(t)
        return max(0.0, min(v1, u) - max(v0, -u))

    t0, t1 = np.arcsin(lo), np.arcsin(hi)
    kinks = [np.arcsin(abs(v)) for v in (v0, v1) if lo + 1e-9 < abs(v) < hi - 1e-9]  # where the chord bends
    value, _ = integrate.quad(chord, t0, t1, points=kinks or None, limit=200, epsabs=1e-14, epsrel=1e-12)
    return np.pi / 4 * value


@pytest.mark.parametrize("N", [2, 3, 6, 9])
def test_shirley_chiu_solid_angle_matches_quadrature(N):
    """Closed-form cell solid angles agree with integrating 1/cos over the cell wedge by wedge."""
    p = ShirleyChiu(N)
    edges = np.linspace(-1, 1, N + 1)  # exact +-1 at the rim, where 1/cos is singular
    for cell in range(p.n):
        ib, ia = divmod(cell, N)
        a0, a1, b0, b1 = edges[ia], edges[ia + 1], edges[ib], edges[ib + 1]
        omega = (
            _wedge_solid_angle(a0, a1, b0, b1)  # right: a >= |b|
            + _wedge_solid_angle(-a1, -a0, b0, b1)  # left
            + _wedge_solid_angle(b0, b1, a0, a1)  # top: b >= |a|
            + _wedge_solid_angle(-b1, -b0, a0, a1)  # bottom
        )
        assert omega == pytest.approx(p.solid_angle[cell], rel=1e-9), cell


def test_uniform_measures_closed_form():
    p = Uniform(6, 8)
    for cell in [0, 9, 47]:
        t0, t1, p0, p1 = p.theta_lo[cell], p.theta_hi[cell], p.phi_lo[cell], p.phi_hi[cell]
        omega, _ = integrate.dblquad(lambda t, f: np.sin(t), p0, p1, t0, t1)
        proj, _ = integrate.dblquad(lambda t, f: np.sin(t) * np.cos(t), p0, p1, t0, t1)
        assert p.solid_angle[cell] == pytest.approx(omega, rel=1e-10)
        assert p.projected_solid_angle[cell] == pytest.approx(proj, rel=1e-10)


# The LBNL/Klems bases as WINDOW's XML lists them: ring centres (deg), theta bounds, azimuths per ring.
KLEMS_PUBLISHED = {
    "full": (
        [0, 10, 20, 30, 40, 50, 60, 70, 82.5],
        [0, 5, 15, 25, 35, 45, 55, 65, 75, 90],
        [1, 8, 16, 20, 24, 24, 24, 16, 12],
    ),
    "half": ([0, 13, 26, 39.5, 54, 69, 83.25], [0, 6.5, 19.5, 32.5, 46.5, 61.5, 76.5, 90], [1, 8, 12, 16, 20, 12, 4]),
    "quarter": ([0, 18, 36.5, 56, 78], [0, 9, 27, 46, 66, 90], [1, 8, 12, 12, 8]),
}


@pytest.mark.parametrize("basis", ["full", "half", "quarter"])
def test_klems_bases_are_the_published_ones(basis):
    """Cell count, ring bounds, centres, and azimuths centred on k 360 / n with the first across phi = 0."""
    centres, bounds, n_phi = KLEMS_PUBLISHED[basis]
    k = Klems(basis)
    assert k.n == {"full": 145, "half": 73, "quarter": 41}[basis] == sum(n_phi)
    assert k.name == f"LBNL/Klems {basis.capitalize()}"
    ring = np.repeat(np.arange(len(n_phi)), n_phi)
    index = np.concatenate([np.arange(n) for n in n_phi])
    np.testing.assert_allclose(np.degrees(k.theta_center), np.array(centres)[ring], atol=1e-12)
    np.testing.assert_allclose(np.degrees(k.theta_lo), np.array(bounds)[ring], atol=1e-12)
    np.testing.assert_allclose(np.degrees(k.theta_hi), np.array(bounds)[ring + 1], atol=1e-12)
    width = 360.0 / np.array(n_phi)[ring]
    np.testing.assert_allclose(np.degrees(k.phi_center), np.where(ring == 0, 0.0, index * width), atol=1e-9)
    # a direction just either side of phi = 0 in the second ring is in its first cell
    near = np.radians(0.5 * (bounds[1] + bounds[2]))
    for phi in (1e-6, -1e-6, np.radians(width[1] / 2) - 1e-6, -np.radians(width[1] / 2) + 1e-6):
        assert k.cell_of(np.array([np.sin(near) * np.cos(phi), np.sin(near) * np.sin(phi), np.cos(near)])) == 1
    # solid angle and projected solid angle of each cell, from the bounds alone
    lo, hi = np.radians(np.array(bounds)[ring]), np.radians(np.array(bounds)[ring + 1])
    np.testing.assert_allclose(k.solid_angle, (np.cos(lo) - np.cos(hi)) * np.radians(width), rtol=1e-12)
    np.testing.assert_allclose(
        k.projected_solid_angle, (np.sin(hi) ** 2 - np.sin(lo) ** 2) / 2 * np.radians(width), rtol=1e-12
    )


def test_concentric_map_round_trip(rng):
    a, b = rng.uniform(-1, 1, (2, 100_000))
    xy = square_to_disk(a, b)
    a2, b2 = disk_to_square(xy[:, 0], xy[:, 1])
    np.testing.assert_allclose(a2, a, atol=1e-12)
    np.testing.assert_allclose(b2, b, atol=1e-12)
    x, y = concentric(a, b)
    np.testing.assert_allclose(xy[:, 0], x, atol=1e-14)
    np.testing.assert_allclose(xy[:, 1], y, atol=1e-14)
    np.testing.assert_array_equal(square_to_disk(0.0, 0.0), [0.0, 0.0])


@pytest.mark.parametrize("p", PARTITIONS, ids=lambda p: f"{p.scheme}{p.resolution}")
def test_samples_fall_in_their_cell_and_inside_its_bounds(p, rng):
    for cell in range(p.n):
        w = p.sample(cell, 400, rng)
        np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1, atol=1e-14)
        assert np.all(w[:, 2] >= 0)
        assert np.all(p.cell_of(w) == cell)
        theta = np.arccos(np.clip(w[:, 2], -1, 1))
        assert np.all(theta >= p.theta_lo[cell] - 1e-9)
        assert np.all(theta <= p.theta_hi[cell] + 1e-9)
        phi = np.mod(np.arctan2(w[:, 1], w[:, 0]) - p.phi_lo[cell], 2 * np.pi) + p.phi_lo[cell]
        assert np.all(phi <= p.phi_hi[cell] + 1e-9)
    assert np.all(p.cell_of(p.centers) == np.arange(p.n))


@pytest.mark.parametrize("p", [ShirleyChiu(4), Uniform(4, 6), Klems("full")], ids=["shirley-chiu", "uniform", "klems"])
def test_isotropic_directions_fill_cells_in_proportion_to_solid_angle(p, rng):
    """Chi-square of counts of uniform directions against the exact solid angles."""
    w = rng.standard_normal((400_000, 3))
    w[:, 2] = np.abs(w[:, 2])
    counts = np.bincount(p.cell_of(w), minlength=p.n)  # directions need not be unit
    expected = len(w) * p.solid_angle / (2 * np.pi)
    assert stats.chisquare(counts, expected).pvalue > 1e-3


@pytest.mark.parametrize(
    "p", [ShirleyChiu(3), Uniform(3, 4), Klems("quarter")], ids=["shirley-chiu", "uniform", "klems"]
)
def test_sampling_density_is_proportional_to_cosine(p, rng):
    """Within a cell, the mean of cos(theta) under p ~ cos is  int cos^2 / int cos  over the cell."""
    for cell in range(p.n):
        w = p.sample(cell, 40_000, rng)
        # Independent reference: rejection-free importance estimate with uniform directions in the cell.
        u = rng.standard_normal((600_000, 3))
        u[:, 2] = np.abs(u[:, 2])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        inside = u[p.cell_of(u) == cell, 2]
        expected = np.sum(inside**2) / np.sum(inside)
        spread = np.std(w[:, 2]) / np.sqrt(len(w)) + np.std(inside) / np.sqrt(len(inside))
        assert abs(w[:, 2].mean() - expected) < 5 * spread + 1e-12, cell


def test_stratified_sampling_beats_independent_sampling(rng):
    """Stratification: the spread of a cell's mean cos(theta) is far below the iid value."""
    p = ShirleyChiu(2)
    means = [p.sample(0, 2500, rng)[:, 2].mean() for _ in range(200)]
    iid = np.std(p.sample(0, 2500, rng)[:, 2]) / np.sqrt(2500)
    assert np.std(means) < 0.2 * iid


def test_directions_partition():
    p = Directions.from_degrees([[0, 0], [30, 90], [60, 200]])
    assert p.n == 3
    assert np.all(p.solid_angle == 0)
    w = p.centers + 0.01
    assert list(p.cell_of(w)) == [0, 1, 2]
    s = p.sample(1, 5, np.random.default_rng(0))
    np.testing.assert_allclose(s, np.repeat(p.centers[1:2], 5, axis=0))
    np.testing.assert_allclose(p.centers[1], [0, 0.5, np.sqrt(3) / 2], atol=1e-15)


@pytest.mark.parametrize(
    ("scheme", "resolution", "directions"),
    [
        ("shirley-chiu", 0, None),
        ("shirley-chiu", 2.5, None),
        ("uniform", [3], None),
        ("klein", 3, None),
        ("directions", None, [[95, 0]]),
        ("uniform", [0, 4], None),
        ("klems", "eighth", None),
        ("klems", 145, None),
    ],
)
def test_bad_partitions_are_refused(scheme, resolution, directions):
    with pytest.raises(GonioError):
        make_partition(scheme, resolution, directions)


def test_theta_spread_of_rings_is_their_edges_and_cos_weighted_mean():
    """On rings of equal theta steps: the extent is the ring's edges, the mean the projected-solid-angle mean,
    int theta sin cos dtheta / int sin cos dtheta = [sin 2t / 8 - t cos 2t / 4] / [sin^2 t / 2] over the ring."""
    part = Uniform(6, 4)
    mean, lo, hi = part.theta_spread(k=64)
    edges = np.linspace(0, np.pi / 2, 7)
    a, b = edges[:-1], edges[1:]

    def primitive(t):
        return np.sin(2 * t) / 8 - t * np.cos(2 * t) / 4

    expected = (primitive(b) - primitive(a)) / ((np.sin(b) ** 2 - np.sin(a) ** 2) / 2)
    ring = np.repeat(np.arange(6), 4)
    np.testing.assert_allclose(lo, a[ring], atol=1e-9)
    np.testing.assert_allclose(hi, b[ring], atol=1e-6)
    np.testing.assert_allclose(mean, expected[ring], atol=2e-4)
