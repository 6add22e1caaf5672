"""Surfaces by synthesis: the height arrays of the generated surfaces, over one period.

Each generator returns ``(height, size)``: heights ``(ny, nx)`` with
``height[iy, ix]`` the z at ``(ix Lx / nx, iy Ly / ny)``, and the period
``(Lx, Ly)``; :class:`gonio.heightfield.Heightfield` wraps them (its
``gaussian``, ``brushed``, ... constructors take the same parameters).

Generators and what they produce (alpha is the Beckmann roughness: sqrt(2) x
RMS slope along an axis):

=============  ==============================================================
``flat``       a plane
``gaussian``   Gaussian heights, Gaussian autocorrelation (lx, ly), rotatable
``brushed``    grooves along x: long correlation along x, short across, plus
               optional fine isotropic noise
``v_grooves``  symmetric or asymmetric V profile
``sinusoid``   a x sin(2 pi m x / Lx) + a_y sin(2 pi m_y y / Ly)
``fbm``        fractal (fractional Brownian) surface, power-law spectrum
               between two cut-offs
=============  ==============================================================

References
----------
- Garcia, N. and Stoll, E. (1984). Monte Carlo calculation for
  electromagnetic-wave scattering from random rough surfaces. Phys. Rev.
  Lett. 52, 1798. (Gaussian surfaces by filtering white noise.)
- Beckmann, P. and Spizzichino, A. (1963). The Scattering of
  Electromagnetic Waves from Rough Surfaces. (alpha = sqrt(2) x RMS slope.)
- Voss, R. F. (1988). Fractals in nature: from characterization to
  simulation. In The Science of Fractal Images, Springer. (fBm by spectral
  synthesis: power spectrum proportional to k^-(2H + 2) in two dimensions.)
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from .errors import GonioError, finite_number, grid_shape, non_negative, positive, positive_pair

Height = tuple[np.ndarray, tuple[float, float]]  # (ny, nx) heights and the period (Lx, Ly)


def _step(shape: tuple[int, int], size: tuple[float, float]) -> tuple[float, float]:
    """Sample spacing ``(dx, dy)`` of a grid of ``shape (ny, nx)`` over the period ``size``."""
    return (size[0] / shape[1], size[1] / shape[0])


def _wavenumbers(shape: tuple[int, int], size: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Angular wavenumbers ``kx (1, nx)`` and ``ky (ny, 1)`` of the FFT grid."""
    ny, nx = shape
    kx = 2 * np.pi * np.fft.fftfreq(nx, d=size[0] / nx)
    ky = 2 * np.pi * np.fft.fftfreq(ny, d=size[1] / ny)
    return kx[None, :], ky[:, None]


def _filtered_noise(rng: np.random.Generator, shape, size, amplitude: np.ndarray) -> np.ndarray:
    """White noise filtered by ``amplitude(k)``, zero mean, unit RMS (zero if the filter is)."""
    height = np.fft.ifft2(np.fft.fft2(rng.standard_normal(shape)) * amplitude).real
    height -= height.mean()
    rms = np.sqrt(np.mean(height**2))
    return height / rms if rms > 0 else height


def _gaussian_field(rng, shape, size, lengths, rotation_deg: float = 0.0) -> np.ndarray:
    """Unit-RMS periodic field with autocorrelation ``exp(-(u/lu)^2 - (v/lv)^2)``.

    (u, v) are the axes (x, y) turned by ``rotation_deg`` counter-clockwise.
    """
    kx, ky = _wavenumbers(shape, size)
    c, s = np.cos(np.radians(rotation_deg)), np.sin(np.radians(rotation_deg))
    ku, kv = c * kx + s * ky, -s * kx + c * ky
    # |G|^2 = exp(-(k.l)^2 / 4) is the spectrum of exp(-r^2/l^2); G is its square root.
    return _filtered_noise(rng, shape, size, np.exp(-((ku * lengths[0]) ** 2 + (kv * lengths[1]) ** 2) / 8))


def forward_slopes(height: np.ndarray, spacing, periodic: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Slopes along x and y by forward differences: the slopes of the mesh's facets.

    Every facet of the triangle mesh has one edge along x and one along y
    (see :mod:`gonio.mesh`), so these are exactly its slopes.

    Returns
    -------
    sx : (ny, nx) or (ny, nx-1) float, sy : (ny, nx) or (ny-1, nx) float
    """
    if periodic:
        sx = (np.roll(height, -1, axis=1) - height) / spacing[0]
        sy = (np.roll(height, -1, axis=0) - height) / spacing[1]
        return sx, sy
    return np.diff(height, axis=1) / spacing[0], np.diff(height, axis=0) / spacing[1]


def gaussian(
    resolution=512,
    correlation_length=1 / 64,
    alpha=None,
    rms_height=None,
    size=1.0,
    seed=0,
    rotation=0.0,
) -> Height:
    """A periodic Gaussian random surface with Gaussian autocorrelation.

    White noise is filtered in Fourier space so that the autocorrelation
    is ``C(u, v) = rms_height**2 exp(-(u/lx)**2 - (v/ly)**2)`` (Garcia &
    Stoll 1984), with (u, v) the x and y axes turned by ``rotation``; the
    realisation is then shifted to zero mean and scaled to exactly
    ``rms_height``. Its slopes along u are Gaussian with RMS
    ``sqrt(2) rms_height / lx``, so the Beckmann roughness along u
    (alpha = sqrt(2) x RMS slope) is ``2 rms_height / lx``, and likewise
    along v: an anisotropic Beckmann surface whose axes are turned by
    ``rotation``. The realised RMS slope scatters around that by the
    realisation noise, a few per cent at 512 x 512 with l = 8 samples.

    Parameters
    ----------
    resolution : int or (nx, ny)
        Samples per side. Keep each correlation length at >= 8 samples
        for the slopes of the triangle mesh to follow the continuous
        surface (a forward difference over l/8 sees 0.4 % less slope).
    correlation_length : float or (lx, ly)
        1/e lengths of the autocorrelation along u and v, in the unit of ``size``.
    alpha : float or (alpha_x, alpha_y), optional
        Target Beckmann roughness along u and v; sets ``rms_height = alpha * l / 2``.
        A pair with a scalar ``l`` sets the anisotropy through the
        correlation lengths: they become ``l * sqrt(alpha_y / alpha_x)``
        and ``l * sqrt(alpha_x / alpha_y)``. With a pair ``(lx, ly)`` they
        must satisfy ``alpha_x * lx == alpha_y * ly`` (one rms height
        serves both axes; use ``rms_height`` for free lengths). Default
        0.4 when neither ``alpha`` nor ``rms_height`` is given.
    rms_height : float, optional
        Standard deviation of the heights, instead of ``alpha``.
    size : float or (Lx, Ly)
        Period lengths.
    seed : int
        Seed of the white noise.
    rotation : float
        Angle of the u axis from x, degrees counter-clockwise.
    """
    shape = grid_shape(resolution)
    size = positive_pair(size, "size")
    lengths, rms_height = _gaussian_target(correlation_length, alpha, rms_height)
    if not np.isfinite(rotation):
        raise GonioError(f"rotation = {rotation!r}: must be a finite number of degrees")
    field = _gaussian_field(np.random.default_rng(seed), shape, size, lengths, rotation)
    return rms_height * field, size


def brushed(
    resolution=512,
    correlation_length=1 / 64,
    along_length=1 / 4,
    alpha=0.2,
    noise_alpha=0.0,
    noise_correlation_length=None,
    size=1.0,
    seed=0,
    rotation=0.0,
) -> Height:
    """Brushed metal: random grooves along x (or turned by ``rotation``), plus optional fine isotropic noise.

    The grooves are a Gaussian field (as :func:`gaussian`) with the short
    correlation length ``correlation_length`` across them (along y) and
    the long ``along_length`` along them (x): each column is a random 1-D
    profile that changes slowly along the brushing direction. They are
    scaled so that their facet slopes across have Beckmann roughness
    exactly ``alpha`` (RMS height about ``alpha * l / 2``); along, the
    roughness is about ``alpha * l / along_length``. The noise is an independent isotropic Gaussian field of
    roughness ``noise_alpha``; roughnesses add in quadrature:
    ``alpha_y^2 = alpha^2 + noise_alpha^2``,
    ``alpha_x^2 = (alpha l / along_length)^2 + noise_alpha^2``.

    Parameters
    ----------
    resolution : int or (nx, ny)
    correlation_length : float
        Across the grooves (y), >= 8 samples for the mesh to follow it.
    along_length : float
        Along the grooves (x), longer than ``correlation_length``.
    alpha : float
        Beckmann roughness across the grooves.
    noise_alpha : float
        Roughness of the fine noise; 0 for none.
    noise_correlation_length : float, optional
        Of the noise; default ``correlation_length / 2``.
    size : float or (Lx, Ly)
    seed : int
    rotation : float
        Brushing direction, degrees counter-clockwise from x. On a square
        periodic grid the grooves stay periodic at any angle (the field is
        filtered in Fourier space); "across" then means perpendicular to it.
    """
    shape = grid_shape(resolution)
    size = positive_pair(size, "size")
    finite_number(rotation, "rotation")
    across, along = positive(correlation_length, "correlation_length"), positive(along_length, "along_length")
    if along < across:
        raise GonioError(
            f"along_length = {along_length!r}: the correlation along the grooves must be at least "
            f"the correlation_length across them ({correlation_length!r})"
        )
    positive(alpha, "alpha")
    non_negative(noise_alpha, "noise_alpha")
    rng = np.random.default_rng(seed)
    grooves = _gaussian_field(rng, shape, size, (along, across), rotation)
    # Few grooves fit along x, so the realised slopes scatter widely about
    # 2 rms / l: scale the grooves to exactly alpha across instead.
    sx, sy = forward_slopes(grooves, _step(shape, size))
    c, s = np.cos(np.radians(rotation)), np.sin(np.radians(rotation))
    height = grooves * (alpha / np.sqrt(2 * np.mean((c * sy - s * sx) ** 2)))
    if noise_alpha > 0:
        l_noise = across / 2 if noise_correlation_length is None else noise_correlation_length
        l_noise = positive(l_noise, "noise_correlation_length")
        height += (noise_alpha * l_noise / 2) * _gaussian_field(rng, shape, size, (l_noise, l_noise))
    return height, size


def v_grooves(facet_angle, grooves=1, resolution=None, size=1.0, orientation="x") -> Height:
    """V-grooves: facets tilted by ``facet_angle`` from the plane.

    Parameters
    ----------
    facet_angle : float or (beta_1, beta_2)
        Facet tilts in degrees, each in [0, 90). For grooves along x a
        symmetric groove has facet normals ``(0, +-sin beta, cos beta)``;
        an asymmetric one rises at beta_1 from its valley toward +y and
        falls back at beta_2, so its ridge sits at
        ``tan(beta_2) / (tan(beta_1) + tan(beta_2))`` of the pitch.
    grooves : int
        Grooves per period.
    resolution : int or (nx, ny), optional
        Samples per side. Across the grooves it must be a multiple of the
        samples per groove needed to put every valley and ridge on a
        sample (2 for a symmetric groove), so that the mesh is the exact V
        profile. Default: that minimum across, 2 along. If no resolution up
        to 1024 per groove places the ridge on a sample, the default is
        1024 per groove and the ridge is cut by one short facet.
    orientation : {"x", "y"}
        Direction the grooves run along: "x" means z varies with y only.
    """
    if orientation not in ("x", "y"):
        raise GonioError(f"orientation = {orientation!r}: must be 'x' or 'y' (the direction the grooves run along)")
    betas = np.atleast_1d(np.asarray(facet_angle, dtype=float))
    if betas.shape not in ((1,), (2,)) or not np.all((betas >= 0) & (betas < 90)):
        raise GonioError(f"facet_angle = {facet_angle!r}: must be degrees in [0, 90), or a pair of them")
    if not (isinstance(grooves, (int, np.integer)) and grooves >= 1):
        raise GonioError(f"grooves = {grooves!r}: must be a positive integer")
    tan_1, tan_2 = np.tan(np.radians(betas[0])), np.tan(np.radians(betas[-1]))
    # Where the ridge sits, as a fraction of the pitch, and the samples per groove that hit it.
    ridge = 0.5 if tan_1 == tan_2 else tan_2 / (tan_1 + tan_2)
    per_groove = Fraction(ridge).limit_denominator(1024).denominator if tan_1 + tan_2 > 0 else 1
    per_groove = max(per_groove, 2)
    size = positive_pair(size, "size")
    if resolution is None:
        resolution = [2, per_groove * grooves] if orientation == "x" else [per_groove * grooves, 2]
    ny, nx = grid_shape(resolution)
    n_across, length = (ny, size[1]) if orientation == "x" else (nx, size[0])
    if n_across % grooves or (betas[0] == betas[-1] and n_across % (2 * grooves)):
        need = 2 * grooves if betas[0] == betas[-1] else grooves
        raise GonioError(
            f"resolution across the grooves = {n_across}: must be a multiple of {need} so that "
            "ridges and valleys fall on samples"
        )
    s = np.mod(np.arange(n_across) / (n_across / grooves), 1.0)  # position in the groove, 0 = valley
    profile = (length / grooves) * np.minimum(tan_1 * s, tan_2 * (1 - s))
    height = np.broadcast_to(profile[:, None] if orientation == "x" else profile[None, :], (ny, nx))
    return height, size


def sinusoid(amplitude, cycles=4, resolution=256, size=1.0) -> Height:
    """``z = a_x sin(2 pi m_x x / Lx) + a_y sin(2 pi m_y y / Ly)``.

    Slopes along x are ``a_x k_x cos(...)`` with ``k_x = 2 pi m_x / Lx``:
    at most ``a_x k_x``, RMS ``a_x k_x / sqrt(2)``. A zero amplitude or
    zero cycles on one axis gives a 1-D corrugation.

    Parameters
    ----------
    amplitude : float or (a_x, a_y)
        Non-negative, in the unit of ``size``.
    cycles : int or (m_x, m_y)
        Whole periods of the sine per period of the surface (so it tiles), >= 0.
    resolution : int or (nx, ny)
        Keep >= 16 samples per cycle for the mesh to follow the curve.
    """
    shape = grid_shape(resolution)
    size = positive_pair(size, "size")
    a = np.asarray(amplitude, dtype=float)
    a = np.full(2, a) if a.ndim == 0 else a
    if a.shape != (2,) or not np.all(np.isfinite(a) & (a >= 0)):
        raise GonioError(f"amplitude = {amplitude!r}: must be a non-negative number or a pair of them")
    m = np.atleast_1d(np.asarray(cycles))
    if m.shape not in ((1,), (2,)) or m.dtype.kind not in "iu" or np.any(m < 0):
        raise GonioError(f"cycles = {cycles!r}: must be a non-negative integer or a pair of them")
    mx, my = int(m[0]), int(m[-1])
    ny, nx = shape
    x = np.arange(nx) / nx
    y = np.arange(ny) / ny
    height = a[0] * np.sin(2 * np.pi * mx * x)[None, :] + a[1] * np.sin(2 * np.pi * my * y)[:, None]
    return height, size


def fbm(
    resolution=512,
    hurst=0.8,
    alpha=None,
    rms_height=None,
    long_cutoff=None,
    short_cutoff=None,
    size=1.0,
    seed=0,
) -> Height:
    """A periodic fractal (fractional Brownian) surface by spectral synthesis (Voss 1988).

    The power spectrum is ``|k|^-(2 H + 2)`` for wavelengths between
    ``short_cutoff`` and ``long_cutoff`` and zero outside; heights are
    Gaussian, and the height-height correlation grows as ``r^(2H)``
    between the cut-offs. Slopes are dominated by the short cut-off.

    Parameters
    ----------
    resolution : int or (nx, ny)
    hurst : float
        Hurst exponent H in (0, 1]; fractal dimension 3 - H.
    alpha : float, optional
        Target Beckmann roughness: the realisation is scaled so that its
        facet slopes have exactly ``alpha^2 / 2`` mean square per axis
        (averaged over x and y). Default 0.3 when ``rms_height`` is not given.
    rms_height : float, optional
        Instead of ``alpha``: the exact RMS height.
    long_cutoff, short_cutoff : float, optional
        Longest and shortest wavelength, in the unit of ``size``. Default:
        the longer period and 8 samples.
    """
    shape = grid_shape(resolution)
    size = positive_pair(size, "size")
    if not (np.isscalar(hurst) and 0 < hurst <= 1):
        raise GonioError(f"hurst = {hurst!r}: the Hurst exponent must be a number in (0, 1]")
    if alpha is not None and rms_height is not None:
        raise GonioError("give either alpha or rms_height for an fbm surface, not both")
    spacing = max(_step(shape, size))
    long_cutoff = positive(max(size) if long_cutoff is None else long_cutoff, "long_cutoff")
    short_cutoff = positive(8 * spacing if short_cutoff is None else short_cutoff, "short_cutoff")
    if not 2 * spacing <= short_cutoff < long_cutoff:
        raise GonioError(
            f"fbm cut-offs: need 2 samples ({2 * spacing:g}) <= short_cutoff ({short_cutoff:g}) "
            f"< long_cutoff ({long_cutoff:g})"
        )
    kx, ky = _wavenumbers(shape, size)
    k = np.hypot(kx, ky)
    band = (k >= 2 * np.pi / long_cutoff) & (k <= 2 * np.pi / short_cutoff)
    if not band.any():
        raise GonioError(f"fbm cut-offs {long_cutoff:g} and {short_cutoff:g} hold no wave of this grid")
    with np.errstate(divide="ignore"):
        gain = np.where(band, k ** -(hurst + 1.0), 0.0)  # amplitude: square root of the power spectrum
    field = _filtered_noise(np.random.default_rng(seed), shape, size, gain)
    if rms_height is not None:
        return non_negative(rms_height, "rms_height") * field, size
    alpha = positive(0.3 if alpha is None else alpha, "alpha")
    sx, sy = forward_slopes(field, _step(shape, size))
    return field * (alpha / np.sqrt(np.mean(sx**2) + np.mean(sy**2))), size


def _gaussian_target(correlation_length, alpha, rms_height) -> tuple[tuple[float, float], float]:
    """Correlation lengths ``(lx, ly)`` and RMS height of a Gaussian surface from its targets."""
    lx, ly = positive_pair(correlation_length, "correlation_length")
    if alpha is not None and rms_height is not None:
        raise GonioError("give either alpha or rms_height for a gaussian surface, not both")
    if rms_height is not None:
        return (lx, ly), non_negative(rms_height, "rms_height")
    alpha_x, alpha_y = positive_pair(0.4 if alpha is None else alpha, "alpha")
    if np.ndim(correlation_length) == 0:
        if alpha_x != alpha_y:
            lx, ly = lx * np.sqrt(alpha_y / alpha_x), lx * np.sqrt(alpha_x / alpha_y)
    elif not np.isclose(alpha_x * lx, alpha_y * ly, rtol=1e-9):
        raise GonioError(
            f"alpha = {alpha!r} with correlation_length = {correlation_length!r}: one rms "
            "height serves both axes, so alpha_x * lx must equal alpha_y * ly; give a scalar "
            "correlation_length to let it follow from alpha, or give rms_height"
        )
    return (lx, ly), alpha_x * lx / 2
