"""Fresnel at the facets, per channel: flat interfaces against the exact formulas, energy, and what is off."""

import json
from pathlib import Path

import numpy as np
import pytest

import gonio
from gonio.cli import main
from gonio.effects import Optics
from gonio.tally import Tally

from .conftest import rough, run
from .test_fresnel import conductor_real_form, fresnel_sin_tan

FLAT = {"generator": "flat", "resolution": 8}
ANGLES = [0.0, 30.0, 60.0, 85.0, 89.9]


def flat_table(effects, angles=ANGLES, rays=2000):
    return run(
        {
            "surface": FLAT,
            "incident": {"scheme": "directions", "directions": [[a, 20.0] for a in angles]},
            "receiver": {"resolution": 8},
            "simulation": {"rays_per_cell": rays},
            "effects": effects,
        }
    )


def test_flat_dielectric_reflects_the_fresnel_fraction(figure):
    table = flat_table({"fresnel": "dielectric", "ior": 1.5})
    albedo = table.albedo()[:, 0]
    theta = np.radians(ANGLES)
    expected = np.r_[((1.5 - 1) / (1.5 + 1)) ** 2, fresnel_sin_tan(theta[1:], 1.5)]
    assert albedo[0] == pytest.approx(0.04, rel=1e-12)  # 4.0% at normal incidence
    np.testing.assert_allclose(albedo, expected, rtol=1e-9)
    assert 0.97 < albedo[-1] < 1  # finite, and tending to 1 at grazing
    figure(
        "flat n = 1.5",
        f"albedo {albedo[0]:.6f} at normal incidence, {albedo[-1]:.4f} at {ANGLES[-1]} deg; "
        f"worst relative error to the exact formula {np.abs(albedo / expected - 1).max():.1e}",
    )
    np.testing.assert_allclose(table.energy["absorbed"][:, 0], 1 - expected, rtol=1e-9)
    np.testing.assert_allclose(table.energy_closure(), 0, atol=1e-12)


def read_material(name):
    path = Path(gonio.__file__).parent / "data" / f"{name}.csv"
    return np.loadtxt(path, delimiter=",", comments="#", skiprows=3)


def test_flat_aluminium_matches_the_conductor_formula_per_channel(figure):
    wavelengths = [450.0, 550.0, 650.0]
    table = flat_table({"fresnel": "conductor", "material": "Al", "channels": wavelengths})
    assert table.channels.tolist() == wavelengths
    data = read_material("Al")
    n, k = (np.interp(wavelengths, data[:, 0], data[:, col]) for col in (1, 2))
    theta = np.radians(ANGLES)[:, None]
    expected = conductor_real_form(np.maximum(theta, 1e-9), n[None, :], k[None, :])
    np.testing.assert_allclose(table.albedo(), expected, rtol=1e-9)
    figure(
        "flat Al, 450/550/650 nm",
        f"normal incidence {', '.join(f'{a:.4f}' for a in table.albedo()[0])}; "
        f"worst relative error to the conductor formula {np.abs(table.albedo() / expected - 1).max():.1e}",
    )
    assert np.all(table.albedo()[0] > 0.85)
    assert np.all(np.diff(table.albedo()[0]) < 0)  # aluminium reflects blue best
    np.testing.assert_allclose(table.energy_closure(), 0, atol=1e-12)


def test_gold_is_yellow_and_rgb_channels_are_named():
    table = flat_table({"fresnel": "conductor", "material": "Au"}, angles=[0.0])
    assert table.channels.tolist() == ["R", "G", "B"]
    r, g, b = table.albedo()[0]
    assert r > 0.95
    assert r > g > b
    assert b < 0.5


def test_schlick_uses_the_normal_incidence_reflectance_of_the_index():
    table = flat_table({"fresnel": "schlick", "ior": 1.5}, angles=[0.0, 60.0])
    assert table.albedo()[0, 0] == pytest.approx(0.04, rel=1e-12)
    assert table.albedo()[1, 0] == pytest.approx(0.04 + 0.96 * 0.5**5, rel=1e-12)


def test_rough_conductor_closes_its_energy_books_per_channel():
    table = rough({"fresnel": "conductor", "material": "Cu"}, rays=5000, bounces=4)
    np.testing.assert_allclose(table.energy_closure(), 0, atol=1e-12)
    np.testing.assert_allclose(table.energy["by_bounce"].sum(axis=1), table.energy["reflected"], rtol=1e-12)
    np.testing.assert_allclose(table.albedo(), table.energy["reflected"], rtol=1e-9)
    assert np.all(table.energy["absorbed"][:, 2] > table.energy["absorbed"][:, 0])  # copper absorbs blue


def test_without_fresnel_no_weights_are_carried(monkeypatch):
    """fresnel = "none": no Fresnel evaluation and no per-ray weights, however many channels."""

    def refuse(self, cos_theta):
        raise AssertionError("Fresnel evaluated with fresnel = none")

    seen = []
    escape = Tally.escape

    def spy(self, bounce, cells, rays, w, piece, primary=None):
        seen.append(w)
        return escape(self, bounce, cells, rays, w, piece, primary)

    monkeypatch.setattr(Optics, "reflectance", refuse)
    monkeypatch.setattr(Tally, "escape", spy)
    table = flat_table({"channels": [500.0, 600.0]}, angles=[10.0, 50.0])
    assert seen
    assert all(w is None for w in seen)
    np.testing.assert_allclose(table.albedo(), 1.0, rtol=1e-12)
    assert table.brdf.shape[-1] == 2
    assert np.array_equal(table.brdf[..., 0], table.brdf[..., 1])


def test_weighted_and_unweighted_paths_agree_when_every_facet_reflects_everything():
    """A dielectric of index 1 reflects nothing; F = 1 through the weighted path is a conductor with k -> inf."""
    surface = {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.5}
    common = {
        "surface": surface,
        "incident": {"resolution": 2},
        "receiver": {"resolution": 6},
        "simulation": {"rays_per_cell": 4000, "max_bounces": 3},
    }
    plain = run(common)
    mirror = run(common | {"effects": {"fresnel": "conductor", "ior": [1.0, 1e9]}})
    np.testing.assert_allclose(mirror.brdf, plain.brdf, rtol=1e-6)
    np.testing.assert_allclose(mirror.stderr, plain.stderr, rtol=1e-5)
    np.testing.assert_allclose(mirror.energy["trapped"], plain.energy["trapped"], rtol=1e-6)
    assert np.all(np.abs(mirror.energy["absorbed"]) < 1e-6)


def test_spectral_tables_round_trip_through_hdf5(tmp_path):
    table = flat_table({"fresnel": "conductor", "material": "Au"}, angles=[0.0])
    table.save(tmp_path / "au.h5")
    back = gonio.BRDFTable.load(tmp_path / "au.h5")
    assert back.channels.tolist() == ["R", "G", "B"]
    np.testing.assert_array_equal(back.brdf, table.brdf)
    wl = flat_table({"fresnel": "dielectric", "ior": [1.5, 1.6], "channels": [400.0, 700.0]}, angles=[0.0])
    wl.save(tmp_path / "wl.h5")
    assert gonio.BRDFTable.load(tmp_path / "wl.h5").channels.tolist() == [400.0, 700.0]
    np.testing.assert_allclose(wl.albedo()[0], [0.04, (0.6 / 2.6) ** 2], rtol=1e-12)


def test_compare_picks_a_channel_by_name(in_tmp, capsys):
    flat_table({"fresnel": "dielectric", "ior": [1.5, 2.0], "channels": [450.0, 650.0]}, angles=[0.0]).save("t.h5")
    for channel in ("1", "650", "650.0"):
        assert main(["compare", "t.h5", "--model", "lambert", "--albedo", "0.1", "--channel", channel, "--json"]) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["incident"][0]["albedo_table"] == pytest.approx((1 / 3) ** 2, rel=1e-12)
    assert main(["compare", "t.h5", "--model", "lambert", "--channel", "550"]) == 2
    assert "has channels 450.0, 650.0" in capsys.readouterr().err
