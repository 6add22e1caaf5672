"""Microfacet distributions satisfy the identities of Heitz (2014), by independent quadrature."""

import numpy as np
import pytest

from gonio.models import GGX, Beckmann


def hemisphere_grid(n_theta=800, n_phi=400, theta_max=np.pi / 2):
    """Midpoint (theta, phi) grid: directions (n, 3) and solid-angle weights (n,)."""
    dt, dp = theta_max / n_theta, 2 * np.pi / n_phi
    t, p = np.meshgrid((np.arange(n_theta) + 0.5) * dt, (np.arange(n_phi) + 0.5) * dp, indexing="ij")
    w = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    return w, (np.sin(t) * dt * dp).ravel()


DISTRIBUTIONS = [Beckmann(0.3), Beckmann(0.2, 0.5, np.radians(30)), GGX(0.3), GGX(0.15, 0.4, np.radians(-50))]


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
