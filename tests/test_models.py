"""Microfacet distributions satisfy the identities of Heitz (2014), by independent quadrature."""

import numpy as np
import pytest

from gonio.binning import ShirleyChiu
from gonio.models import GGX, Beckmann, Gaussian


def hemisphere_grid(n_theta=800, n_phi=400, theta_max=np.pi / 2):
    """Midpoint (theta, phi) grid: directions (n, 3) and solid-angle weights (n,)."""
    dt, dp = theta_max / n_theta, 2 * np.pi / n_phi
    t, p = np.meshgrid((np.arange(n_theta) + 0.5) * dt, (np.arange(n_phi) + 0.5) * dp, indexing="ij")
    w = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    return w, (np.sin(t) * dt * dp).ravel()


DISTRIBUTIONS = [
    Beckmann(0.3),
    Beckmann(0.2, 0.5, np.radians(30)),
    GGX(0.3),
    GGX(0.15, 0.4, np.radians(-50)),
    Gaussian(0.25),
    Gaussian(0.6),
]


@pytest.mark.parametrize("dist", DISTRIBUTIONS, ids=repr)
def test_projected_area_of_the_normals_is_one(dist):
    """int D(wm) cos(theta_m) dwm = 1."""
    wm, dw = hemisphere_grid()
    assert np.sum(dist.D(wm) * wm[:, 2] * dw) == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("dist", DISTRIBUTIONS, ids=repr)
@pytest.mark.parametrize("theta_o", [0.0, 30.0, 60.0, 80.0, 88.0])
def test_smith_lambda_closes_the_projected_area(dist, theta_o):
    """cos(theta_o) (1 + Lambda(wo)) = int <wo.wm> D(wm) dwm (Heitz 2014, eq. 17 with Smith's G1)."""
    wm, dw = hemisphere_grid()
    wo = np.array(
        [
            np.sin(np.radians(theta_o)) * np.cos(0.7),
            np.sin(np.radians(theta_o)) * np.sin(0.7),
            np.cos(np.radians(theta_o)),
        ]
    )
    projected = np.sum(np.maximum(wm @ wo, 0) * dist.D(wm) * dw)
    assert wo[2] * (1 + dist.Lambda(wo)) == pytest.approx(projected, rel=3e-3)
    assert dist.G1(wo) == pytest.approx(wo[2] / projected, rel=3e-3)


def test_values_at_the_pole_and_the_horizon_are_finite():
    w = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 1e-12], [0, 0, -1.0]])
    for dist in DISTRIBUTIONS:
        for values in (dist.D(w), dist.G1(w)):
            assert np.all(np.isfinite(values))
            assert np.all(values >= 0)
        assert dist.G1(w)[0] == 1
        assert dist.G1(w)[1] == 0
        assert dist.D(w)[3] == 0
    assert Beckmann(0.3).D(w[:1])[0] == pytest.approx(1 / (np.pi * 0.09))
    assert GGX(0.3).D(w[:1])[0] == pytest.approx(1 / (np.pi * 0.09))


def beckmann_reference(theta, phi, ax, ay, rotation):
    """Beckmann D from its angles (Walter et al. 2007, eq. 25 made anisotropic)."""
    c, s = np.cos(phi - rotation), np.sin(phi - rotation)
    return np.exp(-(np.tan(theta) ** 2) * (c**2 / ax**2 + s**2 / ay**2)) / (np.pi * ax * ay * np.cos(theta) ** 4)


def ggx_reference(theta, phi, ax, ay, rotation):
    c, s = np.cos(phi - rotation), np.sin(phi - rotation)
    return 1 / (np.pi * ax * ay * np.cos(theta) ** 4 * (1 + np.tan(theta) ** 2 * (c**2 / ax**2 + s**2 / ay**2)) ** 2)


@pytest.mark.parametrize(("cls", "reference"), [(Beckmann, beckmann_reference), (GGX, ggx_reference)])
def test_distribution_values_match_their_formulas(cls, reference, rng):
    theta, phi = rng.uniform(0, 1.4, 50), rng.uniform(0, 2 * np.pi, 50)
    wm = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    dist = cls(0.2, 0.45, 0.6)
    np.testing.assert_allclose(dist.D(wm), reference(theta, phi, 0.2, 0.45, 0.6), rtol=1e-12)
    np.testing.assert_allclose(dist.D(3.0 * wm), dist.D(wm), rtol=1e-12)  # directions need not be unit


def test_gaussian_is_the_cook_torrance_formula_and_beckmann_when_narrow():
    g = Gaussian(0.3, k=2.0)
    theta = np.radians([0.0, 10.0, 40.0])
    wm = np.stack([np.sin(theta), 0 * theta, np.cos(theta)], -1)
    np.testing.assert_allclose(g.D(wm), 2.0 * np.exp(-((theta / 0.3) ** 2)), rtol=1e-12)
    # exp(-(theta/m)^2) ~ exp(-tan^2 / m^2) / cos^4 for small angles: normalised, k -> 1 / (pi m^2)
    assert Gaussian(0.02).k == pytest.approx(1 / (np.pi * 0.02**2), rel=1e-3)
    w = np.array([np.sin(0.5), 0, np.cos(0.5)])
    assert Gaussian(0.05).G1(w) == pytest.approx(Beckmann(0.05).G1(w), abs=2e-3)


def test_g1_with_a_facet_normal_is_zero_for_back_facing_facets():
    dist = Beckmann(0.3)
    wo = np.array([np.sin(1.0), 0.0, np.cos(1.0)])
    facing, away = np.array([0.3, 0, 1.0]), np.array([-3.0, 0, 1.0])
    assert dist.G1(wo, facing) == pytest.approx(dist.G1(wo))
    assert dist.G1(wo, away) == 0


@pytest.mark.parametrize("dist", DISTRIBUTIONS[:4], ids=repr)
def test_sampled_normals_follow_d_cos(dist):
    """Normals from sample_wm land in cells in proportion to int_cell D cos, chi-square."""
    n = 200_000
    wm = dist.sample_wm(np.random.default_rng(7).random((n, 2)))
    np.testing.assert_allclose(np.linalg.norm(wm, axis=-1), 1.0)
    cells = ShirleyChiu(8)
    counts = np.bincount(cells.cell_of(wm), minlength=cells.n)
    nodes = cells.quadrature(16)
    expected = n * dist.D(nodes).mean(axis=1) * cells.projected_solid_angle
    use = expected > 20
    chi2 = np.sum((counts[use] - expected[use]) ** 2 / expected[use])
    dof = use.sum()
    assert chi2 < dof + 5 * np.sqrt(2 * dof), (chi2, dof)
