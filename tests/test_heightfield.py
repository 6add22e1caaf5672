"""Heightfield generators produce the statistics they promise."""

import numpy as np
import pytest

from gonio import GonioError, Heightfield


def slopes(hf):
    """Forward-difference slopes along x and y of a periodic heightfield."""
    dx, dy = hf.spacing
    return (np.roll(hf.height, -1, axis=1) - hf.height) / dx, (np.roll(hf.height, -1, axis=0) - hf.height) / dy


def test_gaussian_rms_height_and_beckmann_alpha():
    """rms_height = alpha l / 2 exactly; alpha = sqrt(2) x RMS slope within realisation noise."""
    hf = Heightfield.gaussian(resolution=512, correlation_length=1 / 64, alpha=0.4, seed=3)
    assert hf.height.shape == (512, 512)
    assert np.sqrt(np.mean(hf.height**2)) == pytest.approx(0.4 / 64 / 2, rel=1e-12)
    assert hf.height.mean() == pytest.approx(0, abs=1e-15)
    sx, sy = slopes(hf)
    # Continuous slopes have variance 2 s^2 / l^2; a forward difference over one sample
    # sees 2 s^2 (1 - exp(-dx^2/l^2)) / dx^2, i.e. alpha x 0.996 for l = 8 samples.
    discrete = np.sqrt(64 * (1 - np.exp(-1 / 64)))
    for s in (sx, sy):
        assert np.sqrt(2) * s.std() == pytest.approx(0.4 * discrete, rel=0.05)


def test_gaussian_autocorrelation_is_gaussian():
    """The periodic autocorrelation at lag l is exp(-1) of the variance (averaged over seeds)."""
    acf = []
    for seed in range(4):
        h = Heightfield.gaussian(resolution=256, correlation_length=16 / 256, rms_height=1.0, seed=seed).height
        spectrum = np.abs(np.fft.fft2(h)) ** 2
        acf.append(np.fft.ifft2(spectrum).real / h.size)
    acf = np.mean(acf, axis=0)
    for lag in (8, 16, 24):
        assert acf[0, lag] / acf[0, 0] == pytest.approx(np.exp(-((lag / 16) ** 2)), abs=0.05)
        assert acf[lag, 0] / acf[0, 0] == pytest.approx(np.exp(-((lag / 16) ** 2)), abs=0.05)


def test_gaussian_anisotropic_alpha_pair():
    hf = Heightfield.gaussian(resolution=512, correlation_length=1 / 32, alpha=[0.1, 0.4], seed=1)
    sx, sy = slopes(hf)
    ax, ay = np.sqrt(2) * sx.std(), np.sqrt(2) * sy.std()
    assert ax == pytest.approx(0.1, rel=0.08)
    assert ay == pytest.approx(0.4, rel=0.08)


def test_gaussian_is_periodic_without_seam():
    """The jump across the period boundary is no larger than jumps inside."""
    hf = Heightfield.gaussian(resolution=256, correlation_length=8 / 256, alpha=0.3, seed=2)
    h = hf.height
    seam = np.abs(h[:, 0] - h[:, -1])
    inside = np.abs(np.diff(h, axis=1))
    assert seam.mean() < 1.2 * inside.mean()


def test_gaussian_same_seed_same_surface():
    a = Heightfield.gaussian(resolution=64, correlation_length=0.1, seed=7).height
    b = Heightfield.gaussian(resolution=64, correlation_length=0.1, seed=7).height
    c = Heightfield.gaussian(resolution=64, correlation_length=0.1, seed=8).height
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("beta", [0.0, 20.0, 45.0, 80.0])
def test_v_grooves_profile(beta):
    hf = Heightfield.v_grooves(beta, grooves=4, resolution=[3, 16], size=2.0)
    sx, sy = slopes(hf)
    assert np.all(sx == 0)
    np.testing.assert_allclose(np.abs(sy), np.tan(np.radians(beta)), atol=1e-12)
    depth = (2.0 / 4) / 2 * np.tan(np.radians(beta))
    assert hf.height.max() - hf.height.min() == pytest.approx(depth, abs=1e-12)
    across_y = Heightfield.v_grooves(beta, grooves=4, resolution=[16, 3], size=2.0, orientation="y")
    np.testing.assert_array_equal(across_y.height, hf.height.T)


def test_from_file_round_trip(tmp_path):
    h = np.random.default_rng(0).normal(size=(5, 7))
    np.save(tmp_path / "h.npy", h)
    hf = Heightfield.from_file(tmp_path / "h.npy", size=[2.0, 3.0], height_scale=0.5)
    np.testing.assert_array_equal(hf.height, 0.5 * h)
    assert hf.size == (2.0, 3.0)
    assert hf.spacing == (2.0 / 7, 3.0 / 5)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Heightfield(np.array([[0.0, np.nan], [1.0, 2.0]])), "non-finite"),
        (lambda: Heightfield(np.zeros(4)), "2-D"),
        (lambda: Heightfield(np.zeros((2, 2)), size=-1.0), "size"),
        (lambda: Heightfield.gaussian(resolution=0), "resolution"),
        (lambda: Heightfield.gaussian(resolution=8, alpha=0.3, rms_height=0.1), "not both"),
        (lambda: Heightfield.gaussian(resolution=8, correlation_length=[0.1, 0.1], alpha=[0.1, 0.2]), "alpha_x"),
        (lambda: Heightfield.gaussian(resolution=8, correlation_length=[0.1, 0.4], alpha=0.3), "alpha_x"),
        (lambda: Heightfield.v_grooves(90.0), "facet_angle"),
        (lambda: Heightfield.v_grooves(30.0, grooves=3, resolution=[2, 8]), "multiple"),
        (lambda: Heightfield.from_file("/nonexistent/h.npy"), "does not exist"),
    ],
)
def test_bad_heightfields_are_refused(make, message):
    with pytest.raises(GonioError, match=message):
        make()


def test_file_with_nan_is_refused(tmp_path):
    np.save(tmp_path / "bad.npy", np.array([[0.0, 1.0], [np.nan, 0.0]]))
    with pytest.raises(GonioError, match="non-finite"):
        Heightfield.from_file(tmp_path / "bad.npy")
