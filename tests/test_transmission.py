"""Dielectric transmission: the Fresnel split and Snell's law on a flat interface, energy on rough ones."""

import numpy as np
import pytest

import gonio
from gonio.effects import refract

from .conftest import rough, run
from .test_fresnel import fresnel_sin_tan

ANGLES = [0.0, 30.0, 60.0, 85.0]
DIELECTRIC = {"fresnel": "dielectric", "ior": 1.5, "transmission": True}


def test_flat_interface_splits_by_fresnel_and_bends_by_snell(figure):
    table = run(
        {
            "surface": {"generator": "flat", "resolution": 8},
            "incident": {"scheme": "directions", "directions": [[a, 20.0] for a in ANGLES]},
            "receiver": {"resolution": 24},
            "simulation": {"rays_per_cell": 1000},
            "effects": DIELECTRIC,
        }
    )
    theta = np.radians(ANGLES)
    F = np.r_[0.04, fresnel_sin_tan(theta[1:], 1.5)]
    np.testing.assert_allclose(table.energy["reflected"][:, 0], F, rtol=1e-12)
    np.testing.assert_allclose(table.energy["transmitted"][:, 0], 1 - F, rtol=1e-12)
    np.testing.assert_allclose(table.energy_closure(), 0, atol=1e-12)
    P = table.outgoing.projected_solid_angle
    for i, t in enumerate(theta):
        t_t = np.arcsin(np.sin(t) / 1.5)  # Snell's law
        phi = np.radians(20.0) + np.pi  # the refracted ray keeps travelling forward
        mirrored = np.array([np.sin(t_t) * np.cos(phi), np.sin(t_t) * np.sin(phi), np.cos(t_t)])
        j = table.outgoing.cell_of(mirrored)
        assert table.btdf[i, j, 0] * P[j] == pytest.approx(1 - F[i], rel=1e-12)  # all of it in Snell's cell
    split = np.abs(table.energy["reflected"][:, 0] / F - 1).max()
    figure(
        "flat n = 1.5, transmission",
        f"Fresnel split worst relative error {split:.1e}, all transmitted power in Snell's cell at "
        f"{len(ANGLES)} angles, |closure| {np.abs(table.energy_closure()).max():.1e}",
    )


def test_refraction_vector_form_obeys_snell_both_ways(rng):
    n = np.tile([0.0, 0.0, 1.0], (200, 1))
    theta, phi = rng.uniform(0, 1.5, 200), rng.uniform(0, 2 * np.pi, 200)
    d = -np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    t = refract(d, n, 1.5, np.zeros(200, bool))
    np.testing.assert_allclose(np.hypot(t[:, 0], t[:, 1]), np.sin(theta) / 1.5, rtol=1e-12)
    assert np.all(t[:, 2] < 0)
    back = refract(-t, -n, 1.5, np.ones(200, bool))  # the reversed path leaves along the incident direction
    np.testing.assert_allclose(back, -d, atol=1e-12)


def test_rough_dielectric_reflects_and_transmits_everything(figure):
    table = rough(DIELECTRIC, rays=4000, bounces=8)
    e = table.energy
    np.testing.assert_allclose(e["reflected"] + e["transmitted"] + e["trapped"] + e["unresolved"], 1, atol=1e-12)
    assert e["unresolved"].max() < 1e-3
    assert e["trapped"].max() < 1e-3
    figure(
        "rough n = 1.5, 8 bounces",
        f"reflected {e['reflected'].min():.4f}..{e['reflected'].max():.4f} + transmitted "
        f"{e['transmitted'].min():.4f}..{e['transmitted'].max():.4f}; trapped <= {e['trapped'].max():.1e}, "
        f"unresolved <= {e['unresolved'].max():.1e}",
    )
    P = table.outgoing.projected_solid_angle
    np.testing.assert_allclose(np.einsum("ijc,j->ic", table.btdf, P), e["transmitted"], rtol=1e-12)
    assert np.all(e["transmitted"] > 0.85)


def test_btdf_round_trips_and_transmission_keys_are_checked(tmp_path):
    raw = {
        "surface": {"generator": "flat", "resolution": 8},
        "incident": {"resolution": 2},
        "receiver": {"resolution": 4},
        "simulation": {"rays_per_cell": 200},
        "effects": DIELECTRIC,
    }
    table = run(raw, output=tmp_path / "t.h5")
    back = gonio.BRDFTable.load(tmp_path / "t.h5")
    np.testing.assert_array_equal(back.btdf, table.btdf)
    np.testing.assert_array_equal(back.energy["transmitted"], table.energy["transmitted"])
    with pytest.raises(gonio.GonioError, match="transmission = true needs fresnel = 'dielectric'"):
        gonio.Scene.from_dict({"effects": {"transmission": True}})
    with pytest.raises(gonio.GonioError, match="one real ior for every channel"):
        gonio.Scene.from_dict({"effects": DIELECTRIC | {"ior": [1.5, 1.6], "channels": [450.0, 650.0]}})


def test_error_bars_of_split_rays_count_each_launched_ray_once():
    """Copies of one ray that meet in a bin add before squaring: with one outgoing bin per side,
    the BTDF's error is that of a mean of per-ray scores, checked against 40 independent runs."""
    raw = {
        "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.8},
        "incident": {"scheme": "directions", "directions": [[75.0, 90.0]]},
        "receiver": {"resolution": 1},
        "simulation": {"rays_per_cell": 2000, "max_bounces": 8},
        "effects": DIELECTRIC,
    }
    values, errors = [], []
    for seed in range(40):
        t = run(raw | {"simulation": raw["simulation"] | {"seed": seed}})
        values.append(t.btdf[0, 0, 0])
        errors.append(t.btdf_stderr[0, 0, 0])
    assert np.mean(errors) > 0
    assert 0.7 < np.std(values, ddof=1) / np.mean(errors) < 1.4
