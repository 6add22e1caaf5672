"""Heightfields: a height array sampled over one period of the surface.

``height[iy, ix]`` is z at ``(x, y) = (ix * Lx / nx, iy * Ly / ny)``; x runs
along columns (axis 1), y along rows (axis 0). The surface is the periodic
tiling of that period, unless the heightfield is marked finite (a measured
patch whose edges do not meet), in which case it is the patch alone.

The constructors: ``flat``, and the generated surfaces ``gaussian``,
``brushed``, ``v_grooves``, ``sinusoid`` and ``fbm`` (:mod:`gonio.synthesis`,
where their parameters and references are); the measured ones
``from_image`` and ``from_file`` (:mod:`gonio.readers`), made periodic or
kept finite by the boundary the user declares (:func:`with_boundary`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from . import readers, synthesis
from .errors import GonioError, GonioWarning, grid_shape, positive_pair
from .synthesis import forward_slopes

BOUNDARIES = ("periodic", "mirror", "finite")
SEAM_LIMIT = 3.0  # a seam jump this many times the RMS step inside is a cliff


class SeamWarning(GonioWarning):
    """A surface declared periodic has a cliff where its edges meet."""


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
        object.__setattr__(self, "size", positive_pair(self.size, "size"))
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
        """Facet slopes along x and y (:func:`gonio.synthesis.forward_slopes`)."""
        return forward_slopes(self.height, self.spacing, self.periodic)

    # -- constructors -------------------------------------------------------

    @classmethod
    def flat(cls, resolution=2, size=1.0) -> Heightfield:
        """A perfect plane z = 0: every facet is a mirror facing +z."""
        return cls(np.zeros(grid_shape(resolution)), positive_pair(size, "size"))

    @classmethod
    def gaussian(cls, *args, **params) -> Heightfield:
        """A periodic Gaussian random surface with Gaussian autocorrelation: :func:`gonio.synthesis.gaussian`."""
        return cls(*synthesis.gaussian(*args, **params))

    @classmethod
    def brushed(cls, *args, **params) -> Heightfield:
        """Brushed metal, random grooves along x plus optional fine noise: :func:`gonio.synthesis.brushed`."""
        return cls(*synthesis.brushed(*args, **params))

    @classmethod
    def v_grooves(cls, *args, **params) -> Heightfield:
        """V-grooves, facets tilted by ``facet_angle`` from the plane: :func:`gonio.synthesis.v_grooves`."""
        return cls(*synthesis.v_grooves(*args, **params))

    @classmethod
    def sinusoid(cls, *args, **params) -> Heightfield:
        """``z = a_x sin(2 pi m_x x / Lx) + a_y sin(2 pi m_y y / Ly)``: :func:`gonio.synthesis.sinusoid`."""
        return cls(*synthesis.sinusoid(*args, **params))

    @classmethod
    def fbm(cls, *args, **params) -> Heightfield:
        """A periodic fractal (fractional Brownian) surface: :func:`gonio.synthesis.fbm`."""
        return cls(*synthesis.fbm(*args, **params))

    @classmethod
    def from_image(cls, path, height_scale=1.0, pixel_size=None, size=None, boundary="periodic") -> Heightfield:
        """A grey-scale bump map (:func:`gonio.readers.read_image`).

        ``height_scale``: the height of full white, in the unit of the pixel
        size. ``pixel_size`` (spacing) or ``size`` (extent) set the lateral
        scale; default: square pixels, the longer side 1. ``boundary``:
        "periodic", "mirror" or "finite" (:func:`with_boundary`).
        """
        height = readers.read_image(path, height_scale)
        return with_boundary(height, readers.spacing(height.shape, pixel_size, size), boundary, str(path))

    @classmethod
    def from_file(
        cls, path, size=None, height_scale=1.0, pixel_size=None, dataset=None, boundary="periodic"
    ) -> Heightfield:
        """Heights from a file holding a 2-D array (:func:`gonio.readers.read_file`), times ``height_scale``.

        ``dataset``: the array's name in an ``.npz`` or HDF5 file; lateral
        scale and ``boundary`` as in :meth:`from_image`.
        """
        height = readers.read_file(path, height_scale, dataset)
        return with_boundary(height, readers.spacing(height.shape, pixel_size, size), boundary, str(path))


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
