"""Heightfields: a height array sampled over one period of the surface.

``height[iy, ix]`` is z at ``(x, y) = (ix * Lx / nx, iy * Ly / ny)``; x runs
along columns (axis 1), y along rows (axis 0). The surface is the periodic
tiling of that period.

References
----------
- Garcia, N. and Stoll, E. (1984). Monte Carlo calculation for
  electromagnetic-wave scattering from random rough surfaces. Phys. Rev.
  Lett. 52, 1798. (Gaussian surfaces by filtering white noise.)
- Beckmann, P. and Spizzichino, A. (1963). The Scattering of
  Electromagnetic Waves from Rough Surfaces. (alpha = sqrt(2) x RMS slope.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import GonioError


def _pair(value, name: str) -> tuple[float, float]:
    """A scalar or a two-element sequence as a pair of positive floats."""
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.shape not in ((1,), (2,)) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise GonioError(f"{name} = {value!r}: must be a positive number or a pair [x, y] of them")
    return (float(values[0]), float(values[-1]))


def _shape(resolution, name: str = "resolution") -> tuple[int, int]:
    """``resolution`` (samples per side, or ``[nx, ny]``) as ``(ny, nx)``."""
    values = np.atleast_1d(np.asarray(resolution))
    if values.shape not in ((1,), (2,)) or values.dtype.kind not in "iu" or np.any(values < 1):
        raise GonioError(f"{name} = {resolution!r}: must be a positive integer or a pair [nx, ny] of them")
    nx, ny = int(values[0]), int(values[-1])
    return ny, nx


@dataclass(frozen=True, eq=False)
class Heightfield:
    """Heights over one period of a periodic surface.

    Parameters
    ----------
    height : (ny, nx) float
        z samples; finite. Any constant offset is irrelevant to scattering.
    size : (Lx, Ly) float
        Period lengths, in the same unit as ``height``.
    """

    height: np.ndarray
    size: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self):
        height = np.array(self.height, dtype=float)
        if height.ndim != 2 or min(height.shape) < 1:
            raise GonioError(f"heightfield must be a 2-D array of heights, got shape {height.shape}")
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

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.height.shape

    @property
    def spacing(self) -> tuple[float, float]:
        """Sample spacing ``(dx, dy)``."""
        ny, nx = self.shape
        return (self.size[0] / nx, self.size[1] / ny)

    # -- generators ---------------------------------------------------------

    @classmethod
    def flat(cls, resolution=1, size=1.0) -> Heightfield:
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
    ) -> Heightfield:
        """A periodic Gaussian random surface with Gaussian autocorrelation.

        White noise is filtered in Fourier space so that the autocorrelation
        is ``C(dx, dy) = rms_height**2 exp(-(dx/lx)**2 - (dy/ly)**2)``
        (Garcia & Stoll 1984); the realisation is then shifted to zero mean
        and scaled to exactly ``rms_height``. Its slopes along x are Gaussian
        with RMS ``sqrt(2) rms_height / lx``, so the Beckmann roughness of
        the surface (alpha = sqrt(2) x RMS slope per axis) is
        ``alpha_x = 2 rms_height / lx`` and likewise along y.

        Parameters
        ----------
        resolution : int or (nx, ny)
            Samples per side. Keep ``correlation_length`` at >= 8 samples for
            the slopes of the triangle mesh to follow the continuous surface.
        correlation_length : float or (lx, ly)
            1/e length of the autocorrelation, in the unit of ``size``.
        alpha : float or (alpha_x, alpha_y), optional
            Target Beckmann roughness; sets ``rms_height = alpha * l / 2``. A
            pair sets the anisotropy through the correlation lengths: with a
            scalar ``l`` they become ``l * sqrt(alpha_y / alpha_x)`` and
            ``l * sqrt(alpha_x / alpha_y)``. With a pair ``(lx, ly)`` they must
            satisfy ``alpha_x * lx == alpha_y * ly`` (a scalar alpha then needs
            ``lx == ly``; use ``rms_height`` for anisotropic lengths). Default 0.4 when neither
            ``alpha`` nor ``rms_height`` is given.
        rms_height : float, optional
            Standard deviation of the heights, instead of ``alpha``.
        size : float or (Lx, Ly)
            Period lengths.
        seed : int
            Seed of the white noise.
        """
        ny, nx = _shape(resolution)
        Lx, Ly = _pair(size, "size")
        lx, ly = _pair(correlation_length, "correlation_length")
        if alpha is not None and rms_height is not None:
            raise GonioError("give either alpha or rms_height for a gaussian surface, not both")
        if rms_height is None:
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
            rms_height = alpha_x * lx / 2
        elif not (np.isscalar(rms_height) and np.isfinite(rms_height) and rms_height >= 0):
            raise GonioError(f"rms_height = {rms_height!r}: must be a non-negative number")
        noise = np.random.default_rng(seed).standard_normal((ny, nx))
        kx = 2 * np.pi * np.fft.fftfreq(nx, d=Lx / nx)
        ky = 2 * np.pi * np.fft.fftfreq(ny, d=Ly / ny)
        # Amplitude filter: |G|^2 = exp(-k.l^2 / 4) is the spectrum of exp(-r^2/l^2).
        gain = np.exp(-((kx[None, :] * lx) ** 2 + (ky[:, None] * ly) ** 2) / 8)
        height = np.fft.ifft2(np.fft.fft2(noise) * gain).real
        height -= height.mean()
        rms = np.sqrt(np.mean(height**2))
        if rms > 0:
            height *= rms_height / rms
        return cls(height, (Lx, Ly))

    @classmethod
    def v_grooves(cls, facet_angle, grooves=1, resolution=None, size=1.0, orientation="x") -> Heightfield:
        """Symmetric V-grooves: facets tilted by ``facet_angle`` from the plane.

        Parameters
        ----------
        facet_angle : float
            Facet tilt beta in degrees, 0 <= beta < 90. The facet normals are
            ``(0, +-sin beta, cos beta)`` for grooves along x.
        grooves : int
            Grooves per period.
        resolution : int or (nx, ny), optional
            Samples per side. Across the grooves it must be a multiple of
            ``2 * grooves`` so that every ridge and valley is a sample and the
            mesh is the exact V profile. Default: 2 x grooves across, 1 along.
        orientation : {"x", "y"}
            Direction the grooves run along: "x" means z varies with y only.
        """
        if orientation not in ("x", "y"):
            raise GonioError(f"orientation = {orientation!r}: must be 'x' or 'y' (the direction the grooves run along)")
        if not (np.isscalar(facet_angle) and 0 <= facet_angle < 90):
            raise GonioError(f"facet_angle = {facet_angle!r}: must be a number of degrees in [0, 90)")
        if not (isinstance(grooves, (int, np.integer)) and grooves >= 1):
            raise GonioError(f"grooves = {grooves!r}: must be a positive integer")
        Lx, Ly = _pair(size, "size")
        if resolution is None:
            resolution = [1, 2 * grooves] if orientation == "x" else [2 * grooves, 1]
        ny, nx = _shape(resolution)
        n_across, length = (ny, Ly) if orientation == "x" else (nx, Lx)
        if n_across % (2 * grooves):
            raise GonioError(
                f"resolution across the grooves = {n_across}: must be a multiple of 2 x grooves = "
                f"{2 * grooves} so that ridges and valleys fall on samples"
            )
        pitch = length / grooves
        s = np.arange(n_across) * (length / n_across)
        # Distance to the nearest valley (valleys at multiples of the pitch).
        to_valley = np.abs(s - pitch * np.round(s / pitch))
        profile = np.tan(np.radians(facet_angle)) * to_valley
        height = np.broadcast_to(profile[:, None] if orientation == "x" else profile[None, :], (ny, nx))
        return cls(height, (Lx, Ly))

    @classmethod
    def from_file(cls, path, size=1.0, height_scale=1.0) -> Heightfield:
        """Heights from a ``.npy`` file holding a 2-D array, times ``height_scale``."""
        path = Path(path)
        if path.suffix.lower() != ".npy":
            raise GonioError(f"surface file {str(path)!r}: only .npy files are read so far")
        try:
            height = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise GonioError(f"surface file {str(path)!r} does not exist") from None
        except (OSError, ValueError) as err:
            raise GonioError(f"surface file {str(path)!r} is not a readable .npy array ({err})") from None
        if height.dtype.kind not in "iuf":
            raise GonioError(f"surface file {str(path)!r} holds {height.dtype} data; heights must be numbers")
        return cls(np.asarray(height, dtype=float) * float(height_scale), _pair(size, "size"))
