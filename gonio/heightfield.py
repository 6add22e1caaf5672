"""Heightfields: a height array sampled over one period of the surface.

``height[iy, ix]`` is z at ``(x, y) = (ix * Lx / nx, iy * Ly / ny)``; x runs
along columns (axis 1), y along rows (axis 0). The surface is the periodic
tiling of that period, unless the heightfield is marked finite (a measured
patch whose edges do not meet), in which case it is the patch alone.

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
``from_image`` a grey-scale bump map read with scikit-image
``from_file``  ``.npy``, ``.npz``, ``.h5`` or plain text grids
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

import warnings
from dataclasses import dataclass
from fractions import Fraction
from io import BytesIO
from pathlib import Path

import numpy as np

from .errors import GonioError, GonioWarning, finite_number, non_negative, positive

BOUNDARIES = ("periodic", "mirror", "finite")
SEAM_LIMIT = 3.0  # a seam jump this many times the RMS step inside is a cliff
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".gif", ".webp")
TEXT_SUFFIXES = (".txt", ".csv", ".dat", ".asc", ".xyz")


class SeamWarning(GonioWarning):
    """A surface declared periodic has a cliff where its edges meet."""


def _pair(value, name: str) -> tuple[float, float]:
    """A scalar or a two-element sequence as a pair of positive floats."""
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.shape not in ((1,), (2,)) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise GonioError(f"{name} = {value!r}: must be a positive number or a pair [x, y] of them")
    return (float(values[0]), float(values[-1]))


def _shape(resolution, name: str = "resolution") -> tuple[int, int]:
    """``resolution`` (samples per side, or ``[nx, ny]``) as ``(ny, nx)``."""
    values = np.atleast_1d(np.asarray(resolution))
    if values.shape not in ((1,), (2,)) or values.dtype.kind not in "iu" or np.any(values < 2):
        raise GonioError(f"{name} = {resolution!r}: must be an integer >= 2 or a pair [nx, ny] of them")
    nx, ny = int(values[0]), int(values[-1])
    return ny, nx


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


def seam_jump(height: np.ndarray) -> tuple[float, float]:
    """RMS height jump across the x and y seams over the RMS step between neighbours inside.

    About 1 for a surface that is really periodic; a cliff at the edges (a
    non-periodic image tiled as it is) gives several times that.
    """
    jumps = []
    for axis in (1, 0):
        inside = np.sqrt(np.mean(np.diff(height, axis=axis) ** 2))
        edge = np.take(height, 0, axis=axis) - np.take(height, -1, axis=axis)
        seam = np.sqrt(np.mean(edge**2))
        jumps.append(float(seam / inside) if inside > 0 else (0.0 if seam == 0 else np.inf))
    return (jumps[0], jumps[1])


@dataclass(frozen=True, eq=False)
class Heightfield:
    """Heights over one period of a periodic surface (or over a finite patch).

    Parameters
    ----------
    height : (ny, nx) float
        z samples, at least 2 x 2; finite. A constant offset is irrelevant to scattering.
    size : (Lx, Ly) float
        Period lengths, in the same unit as ``height``; the sample spacing is
        ``(Lx / nx, Ly / ny)``.
    periodic : bool
        False for a finite patch: its mesh spans the samples only
        (``(nx - 1) x (ny - 1)`` cells) and rays that leave it sideways are lost.
    """

    height: np.ndarray
    size: tuple[float, float] = (1.0, 1.0)
    periodic: bool = True

    def __post_init__(self):
        height = np.array(self.height, dtype=float)
        if height.ndim != 2 or min(height.shape) < 2:
            raise GonioError(f"heightfield must be a 2-D array of at least 2 x 2 heights, got shape {height.shape}")
        bad = ~np.isfinite(height)
        if bad.any():
            iy, ix = np.argwhere(bad)[0]
            raise GonioError(
                f"heightfield has {bad.sum()} non-finite heights (first at row {iy}, column {ix}); "
                "all heights must be finite numbers"
            )
        height.setflags(write=False)
        object.__setattr__(self, "height", height)
        object.__setattr__(self, "size", _pair(self.size, "size"))
        object.__setattr__(self, "periodic", bool(self.periodic))

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.height.shape

    @property
    def spacing(self) -> tuple[float, float]:
        """Sample spacing ``(dx, dy)``."""
        ny, nx = self.shape
        return (self.size[0] / nx, self.size[1] / ny)

    def slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """Facet slopes along x and y (:func:`forward_slopes`)."""
        return forward_slopes(self.height, self.spacing, self.periodic)

    # -- generators ---------------------------------------------------------

    @classmethod
    def flat(cls, resolution=2, size=1.0) -> Heightfield:
        """A perfect plane z = 0: every facet is a mirror facing +z."""
        return cls(np.zeros(_shape(resolution)), _pair(size, "size"))

    @classmethod
    def gaussian(
        cls,
        resolution=512,
        correlation_length=1 / 64,
        alpha=None,
        rms_height=None,
        size=1.0,
        seed=0,
        rotation=0.0,
    ) -> Heightfield:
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
        shape = _shape(resolution)
        size = _pair(size, "size")
        lengths, rms_height = _gaussian_target(correlation_length, alpha, rms_height)
        if not np.isfinite(rotation):
            raise GonioError(f"rotation = {rotation!r}: must be a finite number of degrees")
        field = _gaussian_field(np.random.default_rng(seed), shape, size, lengths, rotation)
        return cls(rms_height * field, size)

    @classmethod
    def brushed(
        cls,
        resolution=512,
        correlation_length=1 / 64,
        along_length=1 / 4,
        alpha=0.2,
        noise_alpha=0.0,
        noise_correlation_length=None,
        size=1.0,
        seed=0,
        rotation=0.0,
    ) -> Heightfield:
        """Brushed metal: random grooves along x (or turned by ``rotation``), plus optional fine isotropic noise.

        The grooves are a Gaussian field (as :meth:`gaussian`) with the short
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
        shape = _shape(resolution)
        size = _pair(size, "size")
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
        sx, sy = forward_slopes(grooves, _spacing(shape, None, size))
        c, s = np.cos(np.radians(rotation)), np.sin(np.radians(rotation))
        height = grooves * (alpha / np.sqrt(2 * np.mean((c * sy - s * sx) ** 2)))
        if noise_alpha > 0:
            l_noise = across / 2 if noise_correlation_length is None else noise_correlation_length
            l_noise = positive(l_noise, "noise_correlation_length")
            height += (noise_alpha * l_noise / 2) * _gaussian_field(rng, shape, size, (l_noise, l_noise))
        return cls(height, size)

    @classmethod
    def v_grooves(cls, facet_angle, grooves=1, resolution=None, size=1.0, orientation="x") -> Heightfield:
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
        size = _pair(size, "size")
        if resolution is None:
            resolution = [2, per_groove * grooves] if orientation == "x" else [per_groove * grooves, 2]
        ny, nx = _shape(resolution)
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
        return cls(height, size)

    @classmethod
    def sinusoid(cls, amplitude, cycles=4, resolution=256, size=1.0) -> Heightfield:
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
        shape = _shape(resolution)
        size = _pair(size, "size")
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
        return cls(height, size)

    @classmethod
    def fbm(
        cls,
        resolution=512,
        hurst=0.8,
        alpha=None,
        rms_height=None,
        long_cutoff=None,
        short_cutoff=None,
        size=1.0,
        seed=0,
    ) -> Heightfield:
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
        shape = _shape(resolution)
        size = _pair(size, "size")
        if not (np.isscalar(hurst) and 0 < hurst <= 1):
            raise GonioError(f"hurst = {hurst!r}: the Hurst exponent must be a number in (0, 1]")
        if alpha is not None and rms_height is not None:
            raise GonioError("give either alpha or rms_height for an fbm surface, not both")
        spacing = max(_spacing(shape, None, size))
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
            return cls(non_negative(rms_height, "rms_height") * field, size)
        alpha = positive(0.3 if alpha is None else alpha, "alpha")
        sx, sy = forward_slopes(field, _spacing(shape, None, size))
        return cls(field * (alpha / np.sqrt(np.mean(sx**2) + np.mean(sy**2))), size)

    # -- measured surfaces --------------------------------------------------

    @classmethod
    def from_image(cls, path, height_scale=1.0, pixel_size=None, size=None, boundary="periodic") -> Heightfield:
        """A grey-scale bump map (PNG, TIFF, ...) read with scikit-image.

        Grey levels are scaled to [0, 1] (full white = 1 whatever the bit
        depth) and multiplied by ``height_scale``. Row 0 of the image is
        y = 0. Colour images are refused unless their channels are equal: a
        colour bump map is more likely a normal map than heights.

        Parameters
        ----------
        path : path
        height_scale : float
            Height of full white, in the unit of the pixel size.
        pixel_size : float or (dx, dy), optional
            Sample spacing. Or give ``size``, the extent of the image. Default:
            square pixels, the longer side of the image 1.
        boundary : {"periodic", "mirror", "finite"}
            See :func:`with_boundary`.
        """
        from skimage import io, util

        path = Path(path)
        if not path.is_file():
            raise GonioError(f"image {str(path)!r} does not exist")
        try:
            # From memory: the readers leave the file open when they fail on it.
            data = BytesIO(path.read_bytes())
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # raised by plugins tried in turn
                image = io.imread(data)
        except Exception as err:  # the readers raise many types; any means "not an image we can read"
            raise GonioError(f"image {str(path)!r} cannot be read as an image ({type(err).__name__}: {err})") from None
        if image.ndim == 3 and image.shape[-1] in (2, 4):  # drop an alpha channel
            image = image[..., :-1]
        if image.ndim == 3 and image.shape[-1] == 1:
            image = image[..., 0]
        if image.ndim == 3:
            if image.shape[-1] != 3 or not (
                np.array_equal(image[..., 0], image[..., 1]) and np.array_equal(image[..., 0], image[..., 2])
            ):
                raise GonioError(
                    f"image {str(path)!r} has colour (shape {image.shape}); a bump map must be grey-scale "
                    "(convert it, or give the heights as a .npy array)"
                )
            image = image[..., 0]
        if image.ndim != 2 or image.dtype.kind not in "uif" or image.dtype == bool:
            raise GonioError(f"image {str(path)!r} is not a single grey-scale picture (shape {image.shape})")
        height = util.img_as_float(image) * finite_number(height_scale, "height_scale")
        return with_boundary(height, _spacing(height.shape, pixel_size, size), boundary, str(path))

    @classmethod
    def from_file(
        cls, path, size=None, height_scale=1.0, pixel_size=None, dataset=None, boundary="periodic"
    ) -> Heightfield:
        """Heights from a file holding a 2-D array, times ``height_scale``.

        ``.npy``; ``.npz`` and ``.h5``/``.hdf5`` (the array named ``dataset``,
        or the only one there is); plain text grids (``.txt``, ``.csv``,
        ``.dat``, ``.asc``: rows of numbers separated by spaces or commas,
        ``#`` comments). ``size`` (extent) or ``pixel_size`` (spacing) set the
        lateral scale; default: the longer side 1. ``boundary`` as in
        :func:`with_boundary`.
        """
        path = Path(path)
        if not path.is_file():
            raise GonioError(f"surface file {str(path)!r} does not exist")
        height = _read_array(path, dataset)
        if height.dtype.kind not in "iuf" or height.dtype == bool:
            raise GonioError(f"surface file {str(path)!r} holds {height.dtype} data; heights must be numbers")
        if height.ndim != 2 or min(height.shape) < 2:
            raise GonioError(
                f"surface file {str(path)!r} holds an array of shape {height.shape}; "
                "heights must be a 2-D grid of at least 2 x 2 samples"
            )
        height = np.asarray(height, dtype=float) * finite_number(height_scale, "height_scale")
        return with_boundary(height, _spacing(height.shape, pixel_size, size), boundary, str(path))


def with_boundary(height: np.ndarray, spacing, boundary: str, source: str = "surface") -> Heightfield:
    """A measured height grid as a heightfield, by the boundary the user declares.

    - ``"periodic"``: tiled as it is. Warns (:class:`SeamWarning`) when the
      edges do not meet: a seam jump above ``SEAM_LIMIT`` (see :func:`seam_jump`).
    - ``"mirror"``: made periodic by reflection, ``h0 .. h(n-1) h(n-2) .. h1``
      along each axis (``2n - 2`` samples, no repeated sample, so no flat
      facet at the fold): seamless, slope statistics kept, anisotropy kept.
    - ``"finite"``: kept as a finite patch (``periodic = False``).
    """
    if boundary not in BOUNDARIES:
        raise GonioError(f"boundary = {boundary!r}: must be one of {', '.join(map(repr, BOUNDARIES))}")
    height = np.asarray(height, dtype=float)
    if boundary == "mirror":
        height = np.concatenate([height, height[-2:0:-1]], axis=0)
        height = np.concatenate([height, height[:, -2:0:-1]], axis=1)
    ny, nx = height.shape
    hf = Heightfield(height, (spacing[0] * nx, spacing[1] * ny), periodic=boundary != "finite")
    if boundary == "periodic":
        jump = seam_jump(hf.height)
        if max(jump) > SEAM_LIMIT:
            warnings.warn(
                f"{source} is declared periodic but its edges do not meet: the jump across the seam is "
                f"{jump[0]:.1f} x (x) and {jump[1]:.1f} x (y) the RMS step inside; "
                "use boundary = 'mirror' or 'finite'",
                SeamWarning,
                stacklevel=3,
            )
    return hf


def _read_array(path: Path, dataset) -> np.ndarray:
    suffix = path.suffix.lower()
    what = f"surface file {str(path)!r}"
    try:
        if suffix == ".npy":
            return np.load(path, allow_pickle=False)
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                return np.asarray(npz[_pick(list(npz.files), dataset, what)])
        if suffix in (".h5", ".hdf5"):
            import h5py

            with h5py.File(path, "r") as f:
                names = []
                f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
                return np.asarray(f[_pick(names, dataset, what)])
        if suffix in TEXT_SUFFIXES:
            text = path.read_text(encoding="utf-8")
            delimiter = "," if "," in text else None
            return np.loadtxt(path, delimiter=delimiter, ndmin=2)
    except GonioError:
        raise
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as err:
        raise GonioError(f"{what} cannot be read ({type(err).__name__}: {err})") from None
    raise GonioError(
        f"{what}: unknown format {suffix!r}; allowed: .npy, .npz, .h5, .hdf5, {', '.join(TEXT_SUFFIXES)} "
        f"(images {', '.join(IMAGE_SUFFIXES)} use generator = 'image')"
    )


def _pick(names: list[str], dataset, what: str) -> str:
    """The array to read from a container: the named one, or the only one."""
    if dataset is None:
        if len(names) != 1:
            raise GonioError(f"{what} holds {len(names)} arrays ({', '.join(names) or 'none'}); name one with dataset")
        return names[0]
    if dataset not in names:
        raise GonioError(f"{what} has no array named {dataset!r}; it holds: {', '.join(names) or 'none'}")
    return dataset


def _spacing(shape, pixel_size, size) -> tuple[float, float]:
    """Sample spacing ``(dx, dy)`` of a measured grid from either its pixel size or its extent."""
    ny, nx = shape
    if pixel_size is not None and size is not None:
        raise GonioError("give either pixel_size or size for a measured surface, not both")
    if pixel_size is not None:
        return _pair(pixel_size, "pixel_size")
    if size is not None:
        Lx, Ly = _pair(size, "size")
        return (Lx / nx, Ly / ny)
    return (1.0 / max(nx, ny), 1.0 / max(nx, ny))


def _gaussian_target(correlation_length, alpha, rms_height) -> tuple[tuple[float, float], float]:
    """Correlation lengths ``(lx, ly)`` and RMS height of a Gaussian surface from its targets."""
    lx, ly = _pair(correlation_length, "correlation_length")
    if alpha is not None and rms_height is not None:
        raise GonioError("give either alpha or rms_height for a gaussian surface, not both")
    if rms_height is not None:
        return (lx, ly), non_negative(rms_height, "rms_height")
    alpha_x, alpha_y = _pair(0.4 if alpha is None else alpha, "alpha")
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
