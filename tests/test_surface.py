"""Measured surface statistics follow from the geometry: slopes, D, G1."""

import numpy as np
import pytest

from gonio import Heightfield
from gonio.binning import ShirleyChiu
from gonio.mesh import build_tile
from gonio.models import Beckmann
from gonio.surface import analyse, measure_masking, measure_ndf, surface_stats


def alphas_over_seeds(principal=False, seeds=range(8), **gaussian):
    """Measured (alpha_x, alpha_y) (or principal alphas and rotation) of 512 x 512 realisations."""
    out = []
    for seed in seeds:
        st = surface_stats(Heightfield.gaussian(resolution=512, seed=seed, **gaussian))
        out.append((*st.alpha_principal, st.rotation_deg) if principal else st.alpha)
    return np.array(out)


@pytest.mark.parametrize(
    ("gaussian", "target"),
    [
        ({"correlation_length": 8 / 512, "alpha": 0.3}, (0.3, 0.3)),
        ({"correlation_length": 16 / 512, "alpha": [0.1, 0.4]}, (0.1, 0.4)),  # lengths 32 and 8 samples
        ({"correlation_length": [16 / 512, 8 / 512], "rms_height": 0.2 * 8 / 512 / 2}, (0.1, 0.2)),
    ],
)
def test_gaussian_rms_slope_matches_target_alpha(gaussian, target):
    """Over 8 seeds the mean alpha is within 3% per axis, each seed within 10%."""
    measured = alphas_over_seeds(**gaussian)
    np.testing.assert_allclose(measured.mean(axis=0), target, rtol=0.03)
    np.testing.assert_allclose(measured, np.broadcast_to(target, measured.shape), rtol=0.10)


def test_rotated_anisotropic_gaussian_recovers_axes_and_angle():
    """Rotation 30 deg of alpha (0.1, 0.4): along the grid axes alpha^2 = a_u^2 cos^2 + a_v^2 sin^2 (and
    sin/cos swapped) within 3% over 8 seeds, 10% each; the principal axes come back at 30 deg.

    The small principal alpha reads ~4% high: with l_v = 8 samples the facet gradients' cross
    covariance is off at order (dx / l)^2, and a_v^2 / a_u^2 = 16 amplifies that along u.
    """
    au, av, rot = 0.1, 0.4, np.radians(30)
    target = (np.hypot(au * np.cos(rot), av * np.sin(rot)), np.hypot(au * np.sin(rot), av * np.cos(rot)))
    gaussian = {"correlation_length": 16 / 512, "alpha": [au, av], "rotation": 30.0}
    measured = alphas_over_seeds(**gaussian)
    np.testing.assert_allclose(measured.mean(axis=0), target, rtol=0.03)
    np.testing.assert_allclose(measured, np.broadcast_to(target, measured.shape), rtol=0.10)
    principal = alphas_over_seeds(principal=True, **gaussian)
    np.testing.assert_allclose(principal[:, :2].mean(axis=0), (au, av), rtol=0.06)
    np.testing.assert_allclose(principal[:, 2], 30.0, atol=2.0)


def test_stats_of_a_sinusoid_are_exact():
    """a sin(k x): forward-difference slopes have RMS (2a/dx) sin(k dx/2) / sqrt(2) over whole cycles
    (to the float32 rounding of the mesh's vertices)."""
    a, m, n = 0.01, 4, 256
    st = surface_stats(Heightfield.sinusoid(amplitude=[a, 0.0], cycles=m, resolution=n))
    k, dx = 2 * np.pi * m, 1 / n
    assert st.rms_slope[0] == pytest.approx(2 * a / dx * np.sin(k * dx / 2) / np.sqrt(2), rel=1e-6)
    assert st.rms_slope[1] == 0
    assert st.rms_height == pytest.approx(a / np.sqrt(2), rel=1e-9)
    # Autocorrelation of a sine is cos(k r): 1/e at r = arccos(1/e) / k.
    assert st.correlation_length[0] == pytest.approx(np.arccos(np.exp(-1)) / k, rel=0.01)
    assert st.facet_area / st.projected_area > 1


def test_brushed_alpha_ratio_follows_the_brushing():
    """alpha_x / alpha_y = sqrt((a l / L)^2 + a_n^2) / sqrt(a^2 + a_n^2) for grooves along x plus noise."""
    a, l, L, a_n = 0.25, 16 / 1024, 0.25, 0.05
    st = surface_stats(
        Heightfield.brushed(
            resolution=1024,
            correlation_length=l,
            along_length=L,
            alpha=a,
            noise_alpha=a_n,
            noise_correlation_length=l / 2,
        )
    )
    expected = np.sqrt((a * l / L) ** 2 + a_n**2) / np.sqrt(a**2 + a_n**2)
    assert st.alpha[0] / st.alpha[1] == pytest.approx(expected, rel=0.05)
    assert st.alpha[1] == pytest.approx(np.hypot(a, a_n), rel=0.03)
    assert st.correlation_length[0] > 8 * st.correlation_length[1]


@pytest.mark.parametrize("rotation", [30.0, 60.0])
def test_turned_brushing_keeps_its_roughness_and_turns_its_axes(rotation):
    """Grooves turned by rotation: exactly alpha across them, principal axes at the brushing angle."""
    hf = Heightfield.brushed(resolution=512, correlation_length=1 / 64, alpha=0.3, noise_alpha=0.1, rotation=rotation)
    st = surface_stats(hf)
    along, across = sorted(st.alpha_principal)
    assert across == pytest.approx(np.hypot(0.3, 0.1), rel=0.03)
    assert along == pytest.approx(np.hypot(0.3 * 4 / 64, 0.1), rel=0.1)
    smooth_axis = st.rotation_deg if st.alpha_principal[0] < st.alpha_principal[1] else st.rotation_deg + 90
    assert (smooth_axis - rotation + 90) % 180 - 90 == pytest.approx(0, abs=1.0)


def test_fbm_targets_and_spectral_exponent():
    """alpha is exact; the radial power spectrum falls as k^-(2H+2) between the cut-offs."""
    for H in (0.5, 0.9):
        hf = Heightfield.fbm(resolution=512, hurst=H, alpha=0.3, short_cutoff=4 / 512, seed=1)
        sx, sy = hf.slopes()
        assert np.sqrt(np.mean(sx**2) + np.mean(sy**2)) == pytest.approx(0.3, rel=1e-9)
        power = np.abs(np.fft.fft2(hf.height)) ** 2
        k = np.hypot(*np.meshgrid(np.fft.fftfreq(512), np.fft.fftfreq(512)))
        band = (k > 4 / 512) & (k < 0.2)
        slope = np.polyfit(np.log(k[band]), np.log(power[band]), 1)[0]
        assert slope == pytest.approx(-(2 * H + 2), abs=0.1)
    assert np.std(Heightfield.fbm(resolution=64, rms_height=0.02).height) == pytest.approx(0.02, rel=1e-9)


def test_ndf_normalises_and_matches_beckmann_for_a_gaussian_surface():
    """int D cos = 1 to rounding; against moment-matched Beckmann: relative L2 < 6%, < 3% of the area misplaced."""
    hf = Heightfield.gaussian(resolution=512, correlation_length=8 / 512, alpha=0.3, seed=0)
    st = surface_stats(hf)
    ndf = measure_ndf(hf, ShirleyChiu(32))
    assert ndf.normalisation() == pytest.approx(1.0, abs=1e-12)
    err = ndf.compare(st.beckmann)
    assert err["relative_l2"] < 0.06
    assert err["total_variation"] < 0.03
    # A much rougher Beckmann is far worse: the comparison can fail.
    assert ndf.compare(Beckmann(0.6))["relative_l2"] > 0.5


def test_masking_agrees_with_smith_beckmann_and_the_area_identity():
    """Traced G1 = cos(theta_o) / int <wo.wm> D (the heightfield identity) within its standard error,
    and within 3% of Smith-Beckmann for the fitted alphas up to theta_o = 70 deg."""
    hf = Heightfield.gaussian(resolution=512, correlation_length=8 / 512, alpha=0.3, seed=0)
    report = analyse(hf, rays=20_000, threads=2)
    m = report.masking
    assert m.G1.shape == (18, 8)
    assert np.all(m.unresolved == 0)
    assert report.closure()["max_abs_z"] < 4.5
    errors = report.masking_errors()["Beckmann"]
    assert errors["max_relative_error_to_70deg"] < 0.03
    print(
        f"\n  G1 vs Smith-Beckmann: max |error| {errors['max_relative_error_to_70deg']:.2%} to 70 deg, "
        f"{errors['max_relative_error_to_85deg']:.2%} to 85 deg"
    )
    # The test can fail: Smith-GGX with the best-fitting GGX is off by more than 3% already below 70 deg.
    assert report.masking_errors()["GGX"]["max_relative_error_to_70deg"] > 0.03


def test_masking_does_not_depend_on_the_thread_count():
    hf = Heightfield.gaussian(resolution=64, correlation_length=8 / 64, alpha=0.5, seed=1)
    one = measure_masking(hf, theta_deg=[60, 80], phi_deg=[0, 90], rays=2000, threads=1)
    two = measure_masking(hf, theta_deg=[60, 80], phi_deg=[0, 90], rays=2000, threads=2)
    np.testing.assert_array_equal(one.G1, two.G1)


@pytest.mark.parametrize("beta", [30.0, 45.0, 60.0])
def test_v_grooves_ndf_is_two_deltas_and_g1_is_torrance_sparrow(beta):
    """D: two cells at theta_m = beta, phi_m = +-90 deg, half the projected area each.
    G1 across the grooves: min(1, 2 cos(beta) cos(theta) / cos(theta - beta)) for the facet facing
    the viewer, 1 for the other while it faces the viewer (Torrance & Sparrow 1967)."""
    hf = Heightfield.v_grooves(beta, grooves=8)
    part = ShirleyChiu(15)  # no cell edge at sin(beta) for these angles
    ndf = measure_ndf(hf, part)
    b = np.radians(beta)
    normals = np.array([[0, np.sin(b), np.cos(b)], [0, -np.sin(b), np.cos(b)]])
    cells = np.flatnonzero(ndf.D)
    assert sorted(cells) == sorted(part.cell_of(normals))
    np.testing.assert_allclose(ndf.D[cells] * part.projected_solid_angle[cells], 0.5, rtol=1e-12)

    theta = np.arange(0, 90, 5.0)
    m = measure_masking(hf, theta_deg=theta, phi_deg=[90, 270], rays=20_000)
    t = np.radians(theta)[:, None]
    ts = np.where(t + b <= np.pi / 2, 1.0, np.minimum(1.0, 2 * np.cos(b) * np.cos(t) / np.cos(t - b)))
    np.testing.assert_allclose(m.G1_area, np.broadcast_to(ts, m.G1.shape), rtol=1e-6)  # float32 vertices
    z = (m.G1 - ts) / np.maximum(m.stderr, 1e-12)
    assert np.abs(z).max() < 4.5
    assert np.all(m.G1[ts[:, 0] == 1] == 1)  # fully visible: not one ray is blocked


def test_asymmetric_v_grooves_have_the_exact_facets():
    """30/60 deg grooves: facet slopes tan 30 and -tan 60; the 30 deg facet covers 3/4 of the width."""
    hf = Heightfield.v_grooves([30.0, 60.0], grooves=4)
    tile = build_tile(hf)
    slopes = -tile.planes[:, 1] / tile.planes[:, 2]
    np.testing.assert_allclose(np.unique(np.round(slopes, 9)), [-np.tan(np.radians(60)), np.tan(np.radians(30))])
    share = np.mean(slopes > 0)  # every facet projects onto the same area
    assert share == pytest.approx(0.75, abs=1e-12)
    ndf = measure_ndf(tile, ShirleyChiu(16))
    assert np.count_nonzero(ndf.D) == 2
    assert ndf.normalisation() == pytest.approx(1.0, abs=1e-12)


def test_flat_surface_statistics():
    st = surface_stats(Heightfield.flat(resolution=8))
    assert st.rms_height == 0
    assert st.alpha == (0.0, 0.0)
    assert st.facet_area == pytest.approx(st.projected_area)
    report = analyse(Heightfield.flat(resolution=8), rays=100)
    assert report.models == {}
    assert np.all(report.masking.G1 == 1)
