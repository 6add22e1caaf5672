"""Multiple scattering and Lambertian facets: white furnaces, bounce orders, honest error bars."""

import numpy as np
import pytest

import gonio
from gonio import compare, fitting
from gonio import models as m
from gonio.effects import cosine_about

from .conftest import run

ROUGH = {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8}


def test_cosine_directions_about_any_normal(rng):
    n = rng.normal(size=(50_000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = cosine_about(n, rng)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-12)
    c = np.sum(d * n, axis=1)
    assert c.min() >= 0
    # cos-weighted: E[cos] = 2/3 and E[cos^2] = 1/2 about the normal
    assert c.mean() == pytest.approx(2 / 3, abs=4e-3)
    assert np.mean(c**2) == pytest.approx(1 / 2, abs=4e-3)


def test_flat_lambertian_facets_are_lambert_within_the_error_bars():
    table = run(
        {
            "surface": {"generator": "flat", "resolution": 8},
            "incident": {"resolution": 4},
            "receiver": {"resolution": 12},
            "simulation": {"rays_per_cell": 20_000},
            "effects": {"facet": "lambertian", "albedo": 0.7},
        }
    )
    np.testing.assert_allclose(table.albedo(), 0.7, rtol=1e-12)
    np.testing.assert_allclose(table.energy["absorbed"], 0.3, rtol=1e-12)
    c = compare.compare(table, m.Lambert(0.7), min_rays=0, grid=16)
    dof = c.overall["dof"]
    assert abs(c.overall["chi2_per_dof"] - 1) < 4 * np.sqrt(2 / dof)


@pytest.mark.parametrize("facet", ["mirror", "lambertian"])
def test_white_furnace_multiple_scattering_loses_nothing(facet, figure):
    """F = 1 (or albedo 1): reflected + trapped + unresolved = 1, and trapped falls as bounces grow."""
    trapped = []
    for bounces in (1, 2, 4, 16):
        table = run(
            {
                "surface": ROUGH | {"alpha": 1.0},
                "incident": {"resolution": 2},
                "receiver": {"resolution": 6},
                "simulation": {"rays_per_cell": 4000, "max_bounces": bounces, "seed": 3},
                "effects": {"facet": facet},
            }
        )
        e = table.energy
        np.testing.assert_allclose(e["reflected"] + e["trapped"] + e["unresolved"], 1, atol=1e-12)
        np.testing.assert_allclose(e["by_bounce"].sum(axis=1), e["reflected"], rtol=1e-12)
        assert np.all(e["absorbed"] == 0)
        trapped.append(e["trapped"].max())
    figure(
        f"white furnace, {facet} facets, alpha 1",
        f"trapped at 1/2/4/16 bounces {', '.join(f'{t:.2e}' for t in trapped)}",
    )
    assert trapped == sorted(trapped, reverse=True)
    assert trapped[0] > 0.05
    assert trapped[-1] < 2e-3


def test_rough_lambertian_surface_retro_reflects_like_oren_nayar():
    """Facets diffuse, surface rough: more light back toward the source than Lambert gives (Oren & Nayar 1994)."""
    table = run(
        {
            "surface": ROUGH | {"alpha": 0.8},
            "incident": {"scheme": "directions", "directions": [[60.0, 0.0]]},
            "receiver": {"resolution": 12},
            "simulation": {"rays_per_cell": 60_000, "max_bounces": 8},
            "effects": {"facet": "lambertian", "albedo": 0.9},
        }
    )
    f = table.brdf[0, :, 0]
    back = table.outgoing.cell_of(np.array([np.sin(1.05), 0.0, np.cos(1.05)]))
    forward = table.outgoing.cell_of(np.array([-np.sin(1.05), 0.0, np.cos(1.05)]))
    assert f[back] > 1.2 * f[forward]
    fit = fitting.fit(table, "oren-nayar", grid=24)
    assert 0.2 < fit.params["sigma"] < 1.5
    assert fit.residual < fitting.fit(table, "lambert", grid=24).residual


def test_lambertian_keys_are_checked():
    with pytest.raises(gonio.GonioError, match="takes no Fresnel"):
        gonio.Scene.from_dict({"effects": {"facet": "lambertian", "fresnel": "dielectric", "ior": 1.5}})
    with pytest.raises(gonio.GonioError, match="applies to facet = 'lambertian'"):
        gonio.Scene.from_dict({"effects": {"albedo": 0.5}})
    with pytest.raises(gonio.GonioError, match="2 values for 3 channels"):
        gonio.Scene.from_dict({"effects": {"facet": "lambertian", "albedo": [0.5, 0.6], "channels": "rgb"}})
    with pytest.raises(gonio.GonioError, match=r"effects\.albedo = 1\.5"):
        gonio.Scene.from_dict({"effects": {"facet": "lambertian", "albedo": 1.5}})
