"""Hemisphere partitions: exact measures, direction <-> cell, cosine-weighted stratified sampling."""

import numpy as np
import pytest
from scipy import integrate, stats

from gonio.binning import Directions, ShirleyChiu, Uniform, disk_to_square, make_partition, square_to_disk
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


@pytest.mark.parametrize("p", [ShirleyChiu(4), Uniform(4, 6)], ids=["shirley-chiu", "uniform"])
def test_isotropic_directions_fill_cells_in_proportion_to_solid_angle(p, rng):
    """Chi-square of counts of uniform directions against the exact solid angles."""
    w = rng.standard_normal((400_000, 3))
    w[:, 2] = np.abs(w[:, 2])
    counts = np.bincount(p.cell_of(w), minlength=p.n)  # directions need not be unit
    expected = len(w) * p.solid_angle / (2 * np.pi)
    assert stats.chisquare(counts, expected).pvalue > 1e-3


@pytest.mark.parametrize("p", [ShirleyChiu(3), Uniform(3, 4)], ids=["shirley-chiu", "uniform"])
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
    ],
)
def test_bad_partitions_are_refused(scheme, resolution, directions):
    with pytest.raises(GonioError):
        make_partition(scheme, resolution, directions)
