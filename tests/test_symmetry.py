"""The isotropic reduction: rings of incidence, outgoing azimuth from each ray's own incidence."""

import numpy as np
import pytest

import gonio
from gonio import compare
from gonio import models as m
from gonio.vec import rotate_z, spherical

from .conftest import run

SURFACE = {"generator": "gaussian", "resolution": 128, "correlation_length": 1 / 16, "alpha": 0.4}
RECEIVER = {"scheme": "uniform", "resolution": [8, 16]}


def ring_average(table):
    """f averaged over all azimuths of incidence and of reflection: (n_theta_i, n_theta_o) with its variance."""
    n_ti = table.incident.resolution[0]
    n_to, n_po = table.outgoing.resolution
    f = table.brdf[..., 0].reshape(n_ti, -1, n_to, n_po)
    s2 = table.stderr[..., 0].reshape(n_ti, -1, n_to, n_po) ** 2
    k = f.shape[1] * n_po
    return f.mean(axis=(1, 3)), s2.sum(axis=(1, 3)) / k**2


def isotropic(rings: int, rays: int, surface=SURFACE, **effects):
    return run(
        {
            "surface": surface,
            "incident": {"scheme": "uniform", "resolution": [rings, 1]},
            "receiver": RECEIVER,
            "simulation": {"rays_per_cell": rays},
            "effects": {"symmetry": "isotropic"} | effects,
        }
    )


def test_isotropic_table_agrees_with_the_full_table_within_error_bars(figure):
    iso = isotropic(4, 40_000)
    full = run(
        {
            "surface": SURFACE,
            "incident": {"scheme": "uniform", "resolution": [4, 8]},
            "receiver": RECEIVER,
            "simulation": {"rays_per_cell": 40_000, "seed": 5},
        }
    )
    a, va = ring_average(iso)
    b, vb = ring_average(full)
    use = (va > 0) & (vb > 0) & (b > 0.05 * b.max())
    z = (a - b)[use] / np.sqrt(va + vb)[use]
    assert z.size > 15
    assert np.mean(z**2) < 2
    assert np.abs(z).max() < 4
    assert iso.stats["rays"].sum() * 8 == full.stats["rays"].sum()  # an eighth of the rays for the same bins
    cost = iso.stats["seconds"].sum() / full.stats["seconds"].sum()
    figure(
        "isotropic 3D vs full 4D",
        f"mean z^2 {np.mean(z**2):.2f}, max |z| {np.abs(z).max():.2f} over {z.size} bins; "
        f"1/8 of the rays, {cost:.3f} of the tracing time",
    )


def test_isotropic_table_answers_any_pair_of_directions(rng):
    table = isotropic(3, 5000)
    wi = spherical(rng.uniform(0, 1.4, 200), rng.uniform(0, 2 * np.pi, 200))
    wo = spherical(rng.uniform(0, 1.4, 200), rng.uniform(0, 2 * np.pi, 200))
    for angle in (0.3, 2.0, -4.0):
        np.testing.assert_array_equal(table.eval(rotate_z(wi, angle), rotate_z(wo, angle)), table.eval(wi, wo))
    # the stored frame: incidence at phi = 0, outgoing cell by phi_o - phi_i
    wi0 = spherical(0.5, 0.0)
    j = table.outgoing.cell_of(spherical(0.7, np.pi))
    i = table.incident.cell_of(wi0)
    assert table.eval(rotate_z(wi0, 1.0), rotate_z(spherical(0.7, np.pi), 1.0))[0] == table.brdf[i, j, 0]


def test_flat_lambertian_isotropic_table_is_lambert_within_error_bars():
    table = isotropic(4, 20_000, {"generator": "flat", "resolution": 8}, facet="lambertian", albedo=0.6)
    c = compare.compare(table, m.Lambert(0.6), min_rays=0, grid=16)
    assert abs(c.overall["chi2_per_dof"] - 1) < 4 * np.sqrt(2 / c.overall["dof"])


def test_isotropic_needs_rings_of_incidence():
    with pytest.raises(gonio.GonioError, match=r"resolution = \[n_theta, 1\]"):
        gonio.Scene.from_dict({"effects": {"symmetry": "isotropic"}})
