"""The surface as a sample of a random process: realisations, independent pieces, and warnings.

A generated rough surface (``gaussian``, ``brushed``, ``fbm``) is one
realisation of a random process, and the BRDF a user asks about is that of
the process, the material; one finite period also carries its own chance
deviations from it. gonio measures them from independent pieces of surface
(the batches of :mod:`gonio.estimate`):

- **realisations**: ``[surface] realisations = N`` independent surfaces of the
  same process. Realisation 0 is drawn from ``surface.seed`` itself,
  realisation k >= 1 from the k-th child of its seed sequence, so realisation
  k is the same surface whatever N. Each gets its share of every incident
  cell's rays, and the table is their mean.
- **blocks**: each period is cut into a grid of blocks about
  :data:`BLOCK_LENGTHS` correlation lengths (the 1/e length of the height
  autocorrelation, measured on the surface) on a side, at most
  :data:`MAX_BLOCKS` along an axis; an axis shorter than that is one block.
  A ray belongs to the block where it first meets the surface. On Gaussian
  surfaces (alpha 0.05 to 1, theta_i 0 to 85 deg) the batch-means error from
  blocks of 1 correlation length came out 3-10% smaller than from larger
  ones, and was the same, within 2%, for blocks of 2 to 16; 4 leaves a factor
  of 2 to that edge, for the longer shadows of other surfaces.

With fewer than :data:`MIN_PIECES` pieces in all, the spread of their sums
says too little (and errs low as often as high), so the surface error is not
estimated: the table holds nan there and says why. A measured surface
(``image``, ``file``) is one patch of an unknown process: its blocks tell how
much the patch varies within itself, and it has no other realisation. A
deterministic surface (``flat``, ``v_grooves``, ``sinusoid``) is the
material itself: its surface error is its Monte Carlo error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numba
import numpy as np

from .heightfield import Heightfield
from .synthesis import forward_slopes

RANDOM = ("gaussian", "brushed", "fbm")  # generators that draw a random surface from surface.seed
MEASURED = ("image", "file")
BLOCK_LENGTHS = 4.0  # block side, in correlation lengths
MAX_BLOCKS = 16  # blocks along an axis of one period
MIN_PIECES = 16  # pieces (realisations x blocks) below which the surface error is not estimated
BLOCK_BUDGET = 1 << 21  # pieces x bins x channels of one tally: 16 MB of sums per batch of rays
ALPHA_TOLERANCE = 0.10  # a mesh whose alpha strays further from the scene's is worth a warning
MIN_SAMPLES = 2.0  # correlation length, in samples, below which the mesh cannot follow the surface


def realisation_seed(seed: int, k: int):
    """The seed of realisation ``k`` of a surface whose scene seed is ``seed``: itself, then its children."""
    return seed if k == 0 else np.random.SeedSequence(seed, spawn_key=(k,))


def correlation_lengths(h: np.ndarray, spacing, periodic: bool) -> tuple[float, float]:
    """Lags along x and y at which the height autocorrelation falls to 1/e (linear interpolation); nan if never.

    ``h (ny, nx)`` heights about their mean; ``spacing (dx, dy)``. A finite
    patch is zero-padded and each lag divided by its number of overlapping pairs.
    """
    ny, nx = h.shape
    if periodic:
        acf = np.fft.irfft2(np.abs(np.fft.rfft2(h)) ** 2, s=h.shape)
    else:
        shape = (2 * ny, 2 * nx)
        acf = np.fft.irfft2(np.abs(np.fft.rfft2(h, s=shape)) ** 2, s=shape)
        acf /= np.fft.irfft2(np.abs(np.fft.rfft2(np.ones_like(h), s=shape)) ** 2, s=shape).clip(min=1)
    lengths = []
    for profile, step in ((acf[0, : nx // 2 + 1], spacing[0]), (acf[: ny // 2 + 1, 0], spacing[1])):
        rho = profile / profile[0] if profile[0] > 0 else np.ones_like(profile)
        below = np.flatnonzero(rho < np.exp(-1))
        if len(below) == 0:
            lengths.append(float("nan"))
            continue
        i = below[0]
        frac = (rho[i - 1] - np.exp(-1)) / (rho[i - 1] - rho[i])
        lengths.append(float((i - 1 + frac) * step))
    return (lengths[0], lengths[1])


@dataclass(frozen=True)
class Pieces:
    """How a scene's surface splits into independent pieces: realisations x a grid of blocks per period.

    ``kind``: "random", "measured" or "deterministic" (module docstring).
    ``blocks (kx, ky)``: blocks along x and y of one period;
    ``correlation_length (lx, ly)``: measured on realisation 0, in the
    surface's units (nan: longer than half the period).
    """

    kind: str
    realisations: int
    blocks: tuple[int, int]
    size: tuple[float, float]  # the period (Lx, Ly)
    correlation_length: tuple[float, float]

    @classmethod
    def of(cls, surface: Mapping, hf: Heightfield, bins: int) -> Pieces:
        """The pieces of a scene's ``[surface]``, whose realisation 0 is ``hf``; ``bins``: outgoing bins x channels."""
        generator = surface["generator"]
        kind = "random" if generator in RANDOM else "measured" if generator in MEASURED else "deterministic"
        lengths = correlation_lengths(hf.height - hf.height.mean(), hf.spacing, hf.periodic)
        if kind == "deterministic":
            blocks = (1, 1)
        else:
            blocks = tuple(_blocks_along(L, l) for L, l in zip(hf.size, lengths, strict=True))
            while blocks[0] * blocks[1] * bins > BLOCK_BUDGET and max(blocks) > 1:  # halve the longer side
                k = int(blocks[1] > blocks[0])
                blocks = tuple(max(1, b // 2) if a == k else b for a, b in enumerate(blocks))
        return cls(kind, int(surface.get("realisations", 1)), blocks, hf.size, lengths)

    @property
    def per_realisation(self) -> int:
        return self.blocks[0] * self.blocks[1]

    @property
    def count(self) -> int:
        """Independent pieces in all."""
        return self.realisations * self.per_realisation

    @property
    def estimable(self) -> bool:
        """Whether the surface error can be told: enough pieces, or a surface that is not random."""
        return self.kind == "deterministic" or self.count >= MIN_PIECES

    @property
    def estimator(self) -> str:
        """How :meth:`gonio.estimate.Moments.estimate` gets the surface error: "pieces", "exact" or "none"."""
        return "exact" if self.kind == "deterministic" else "pieces" if self.estimable else "none"

    def block_lengths(self) -> tuple[float, float]:
        """Block sides in correlation lengths (nan where the correlation length is not known)."""
        return tuple(L / k / l for L, k, l in zip(self.size, self.blocks, self.correlation_length, strict=True))

    def first_met(self, o: np.ndarray, hit: np.ndarray, point: np.ndarray, period) -> np.ndarray:
        """The piece each primary ray belongs to: that of its first hit ``point[k]`` for the rays ``hit[k]``,
        that of its origin ``o`` for the rest. ``o (n, >=2)``, ``point (len(hit), >=2)``; ``(n,)`` block indices."""
        kx, ky = self.blocks
        piece = np.zeros(len(o), np.int64)
        if kx * ky > 1:
            _blocks_of(piece, o, hit, point, kx / period[0], ky / period[1], kx, ky)
        return piece

    def needed(self) -> int:
        """Realisations that would make :data:`MIN_PIECES` pieces."""
        return math.ceil(MIN_PIECES / self.per_realisation)

    def describe(self) -> str:
        """One sentence: where the surface error comes from, or why there is none."""
        if self.kind == "deterministic":
            return "a deterministic surface: its surface error is its Monte Carlo error"
        bl = ", ".join("?" if not np.isfinite(v) else f"{v:.3g}" for v in self.block_lengths())
        kx, ky = self.blocks
        real = f"{self.realisations} realisations x " if self.realisations > 1 else ""
        pieces = f"{real}{kx} x {ky} blocks of ({bl}) correlation lengths = {self.count} pieces"
        if self.estimable:
            return f"surface error from the spread of {pieces}"
        if self.kind == "measured":
            return f"no surface error: {pieces} of one measured patch, fewer than the {MIN_PIECES} it needs"
        return (
            f"no surface error: {pieces}, fewer than the {MIN_PIECES} it needs "
            f"(surface.realisations = {self.needed()} would make enough)"
        )

    def to_dict(self) -> dict:
        return asdict(self) | {
            "pieces": self.count,
            "estimable": self.estimable,
            "block_lengths": list(self.block_lengths()),
            "min_pieces": MIN_PIECES,
            "note": self.describe(),
        }


def _blocks_along(L: float, l: float) -> int:
    """Blocks of about BLOCK_LENGTHS correlation lengths that one period of length ``L`` holds along an axis."""
    if not np.isfinite(l) or l <= 0:
        return 1
    return int(min(MAX_BLOCKS, max(1, math.floor(L / (BLOCK_LENGTHS * l) + 0.5))))


def requested_alpha(surface) -> float | None:
    """The Beckmann roughness a generated surface's keys ask for, as an RMS over x and y; None if none is asked.

    gaussian: ``alpha`` (or ``2 rms_height / l`` per axis); brushed:
    ``alpha^2 + noise_alpha^2`` across and ``(alpha l / along_length)^2 +
    noise_alpha^2`` along (:meth:`Heightfield.brushed`); fbm: ``alpha``.
    """
    generator = surface["generator"]
    if generator == "gaussian":
        lengths = np.broadcast_to(np.asarray(surface["correlation_length"], float), 2)
        if "rms_height" in surface:
            axes = 2 * surface["rms_height"] / lengths
        else:
            axes = np.broadcast_to(np.asarray(surface["alpha"], float), 2)
        return float(np.sqrt(np.mean(np.square(axes))))
    if generator == "brushed":
        a, noise = surface["alpha"], surface["noise_alpha"]
        along = a * surface["correlation_length"] / surface["along_length"]
        return float(np.sqrt((a * a + along * along) / 2 + noise * noise))
    if generator == "fbm" and "rms_height" not in surface:
        return float(surface.get("alpha", 0.3))
    return None


def mesh_alpha(hf: Heightfield) -> float:
    """The Beckmann roughness of the mesh's facets, RMS over x and y: ``sqrt(<s_x^2> + <s_y^2>)`` about the mean."""
    sx, sy = forward_slopes(hf.height, hf.spacing, hf.periodic)
    return float(np.sqrt(np.var(sx) + np.var(sy)))


def asked_lengths(surface) -> dict[str, tuple[float, float]]:
    """The correlation lengths a generated surface's keys ask for, per key, along (u, v); {} for other surfaces.

    gaussian: ``correlation_length`` (split by an anisotropic ``alpha`` as
    :meth:`Heightfield.gaussian` does); brushed: ``along_length`` and
    ``correlation_length`` (along and across the grooves), and the noise's.
    """
    generator = surface["generator"]
    if generator == "gaussian":
        lengths = np.broadcast_to(np.asarray(surface["correlation_length"], float), 2)
        if "alpha" in surface and np.ndim(surface["correlation_length"]) == 0:
            ax, ay = np.broadcast_to(np.asarray(surface["alpha"], float), 2)
            lengths = lengths * np.sqrt([ay / ax, ax / ay])
        return {"correlation_length": (float(lengths[0]), float(lengths[1]))}
    if generator == "brushed":
        out = {"correlation_length": (surface["along_length"], surface["correlation_length"])}
        if surface["noise_alpha"] > 0:
            noise_l = surface.get("noise_correlation_length", surface["correlation_length"] / 2)
            out["noise_correlation_length"] = (noise_l, noise_l)
        return out
    return {}


def surface_warnings(surface: Mapping, hf: Heightfield, pieces: Pieces) -> list[str]:
    """What is wrong with a scene's ``[surface]`` that cannot be what it asks, each naming its numbers; [] if sound.

    - a generated surface's correlation length under :data:`MIN_SAMPLES` samples;
    - the mesh's alpha more than :data:`ALPHA_TOLERANCE` from the one asked;
    - too few independent pieces for a surface error (:class:`Pieces`).
    ``hf``: realisation 0.
    """
    out = []
    asked = asked_lengths(surface)
    for key, lengths in asked.items():
        samples = min(lengths) / min(hf.spacing)
        if samples < MIN_SAMPLES:
            out.append(
                f"surface.{key} = {min(lengths):g} is {samples:.3g} samples of {min(hf.spacing):g}, under "
                f"{MIN_SAMPLES:g}: the mesh cannot follow such a surface (raise surface.resolution or the length)"
            )
    alpha = requested_alpha(surface)
    if alpha is not None and alpha > 0:
        got = mesh_alpha(hf)
        if abs(got / alpha - 1) > ALPHA_TOLERANCE:
            out.append(
                f"the mesh's alpha is {got:.4g} (RMS over x and y), {got / alpha - 1:+.0%} from the {alpha:.4g} "
                f"surface.alpha asks for (more than {ALPHA_TOLERANCE:.0%}): the table is not of that roughness"
            )
    if not pieces.estimable:
        measured = _per_period(pieces.size, pieces.correlation_length)
        if "correlation_length" in asked:
            held = f"surface.correlation_length leaves {_per_period(pieces.size, asked['correlation_length'])} "
            held += f"correlation lengths in the period (measured: {measured})"
        else:
            held = f"the period holds {measured} correlation lengths"
        out.append(f"{held}: {pieces.describe()}; /stderr_surface is nan")
    return out


def _per_period(size, lengths) -> str:
    """``Lx / lx x Ly / ly``, with "?" for a length longer than half the period (not measured)."""
    return " x ".join(f"{L / l:.3g}" if np.isfinite(l) else "?" for L, l in zip(size, lengths, strict=True))


@numba.njit(nogil=True, cache=True)
def _block(x, y, sx, sy, kx, ky):
    ix = min(max(int(x * sx), 0), kx - 1)
    iy = min(max(int(y * sy), 0), ky - 1)
    return iy * kx + ix


@numba.njit(nogil=True, cache=True)
def _blocks_of(piece, o, hit, point, sx, sy, kx, ky):
    """In place: ``piece[r]`` the block of origin r, then of its hit point for the rays that hit."""
    for r in range(len(o)):
        piece[r] = _block(o[r, 0], o[r, 1], sx, sy, kx, ky)
    for k in range(len(hit)):
        piece[hit[k]] = _block(point[k, 0], point[k, 1], sx, sy, kx, ky)
