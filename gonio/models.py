"""Analytic microfacet distributions, in the local frame of the macro-surface (normal +z).

A distribution is a small value type holding its roughness; its methods are
named after the mathematics: ``D(wm)``, ``Lambda(w)``, ``G1(w)``. Directions
are ``(..., 3)`` arrays, unit or not (they are normalised), pointing away
from the surface; results are ``(...)``.

Both distributions are anisotropic: ``alpha_x`` and ``alpha_y`` are the
roughnesses along the axes (u, v) turned by ``rotation`` (radians,
counter-clockwise from x). For Beckmann, ``alpha^2 / 2`` is the mean square
slope along each axis; GGX has no finite slope variance.

References
----------
- Beckmann, P. and Spizzichino, A. (1963). The Scattering of
  Electromagnetic Waves from Rough Surfaces.
- Walter, B., Marschner, S., Li, H. and Torrance, K. (2007). Microfacet
  models for refraction through rough surfaces. EGSR. (GGX, the Smith G1
  of Beckmann and GGX.)
- Heitz, E. (2014). Understanding the masking-shadowing function in
  microfacet-based BRDFs. JCGT 3(2). (Lambda, anisotropy by projected
  roughness; ``int D cos = 1`` and ``int G1 <w.wm> D dwm = cos theta``.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erfc

from .errors import GonioError


def _unit(w) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    norm = np.sqrt(np.sum(w * w, axis=-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        return w / norm


@dataclass(frozen=True)
class _Microfacet:
    alpha_x: float
    alpha_y: float | None = None  # None: isotropic, = alpha_x
    rotation: float = 0.0  # radians

    def __post_init__(self):
        if self.alpha_y is None:
            object.__setattr__(self, "alpha_y", self.alpha_x)
        for name in ("alpha_x", "alpha_y"):
            value = getattr(self, name)
            if not (np.isscalar(value) and np.isfinite(value) and value > 0):
                raise GonioError(f"{type(self).__name__} {name} = {value!r}: must be a positive number")
            object.__setattr__(self, name, float(value))
        object.__setattr__(self, "rotation", float(self.rotation))

    def _local(self, w) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Components of the unit direction along u, v and z."""
        w = _unit(w)
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        x, y = w[..., 0], w[..., 1]
        return c * x + s * y, -s * x + c * y, w[..., 2]

    def _stretched_tan2(self, w) -> tuple[np.ndarray, np.ndarray]:
        """``(u^2 / ax^2 + v^2 / ay^2) / z^2`` of a normal, and z."""
        u, v, z = self._local(w)
        with np.errstate(divide="ignore", invalid="ignore"):
            return ((u / self.alpha_x) ** 2 + (v / self.alpha_y) ** 2) / (z * z), z

    def _a(self, w) -> tuple[np.ndarray, np.ndarray]:
        """``1 / (alpha_o tan theta)`` of a direction (alpha_o: projected roughness), and z."""
        u, v, z = self._local(w)
        with np.errstate(divide="ignore", invalid="ignore"):
            return z / np.sqrt((self.alpha_x * u) ** 2 + (self.alpha_y * v) ** 2), z

    def G1(self, w) -> np.ndarray:
        """Smith masking ``1 / (1 + Lambda(w))``; 0 at and below the horizon."""
        lam = self.Lambda(w)
        z = _unit(w)[..., 2]
        with np.errstate(invalid="ignore"):
            return np.where(z > 0, 1.0 / (1.0 + lam), 0.0)


@dataclass(frozen=True)
class Beckmann(_Microfacet):
    """Beckmann distribution: Gaussian slopes, ``alpha^2 / 2`` mean square slope per axis."""

    def D(self, wm) -> np.ndarray:
        """``exp(-tan^2 theta (cos^2 phi / ax^2 + sin^2 phi / ay^2)) / (pi ax ay cos^4 theta)``, 1/sr."""
        t2, z = self._stretched_tan2(wm)
        with np.errstate(invalid="ignore", over="ignore"):
            d = np.exp(-t2) / (np.pi * self.alpha_x * self.alpha_y * z**4)
        return np.where(z > 0, np.nan_to_num(d, nan=0.0, posinf=0.0), 0.0)

    def Lambda(self, w) -> np.ndarray:
        """Smith Lambda: ``(exp(-a^2) / (a sqrt(pi)) - erfc(a)) / 2``, a = 1/(alpha_o tan theta)."""
        a, z = self._a(w)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            lam = 0.5 * (np.exp(-a * a) / (a * np.sqrt(np.pi)) - erfc(a))
        # a -> inf (toward the normal): Lambda -> 0; a = 0 (horizon): Lambda = inf.
        return np.where(np.isinf(a) & (z > 0), 0.0, np.where(a > 0, np.maximum(lam, 0.0), np.inf))


@dataclass(frozen=True)
class GGX(_Microfacet):
    """GGX (Trowbridge-Reitz) distribution: power-law tails, as Walter et al. 2007."""

    def D(self, wm) -> np.ndarray:
        """``1 / (pi ax ay cos^4 theta (1 + tan^2 theta (cos^2 phi / ax^2 + sin^2 phi / ay^2))^2)``, 1/sr."""
        t2, z = self._stretched_tan2(wm)
        with np.errstate(invalid="ignore", divide="ignore"):
            d = 1.0 / (np.pi * self.alpha_x * self.alpha_y * z**4 * (1.0 + t2) ** 2)
        return np.where(z > 0, np.nan_to_num(d, nan=0.0, posinf=0.0), 0.0)

    def Lambda(self, w) -> np.ndarray:
        """Smith Lambda: ``(sqrt(1 + 1 / a^2) - 1) / 2``."""
        a, _ = self._a(w)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a > 0, 0.5 * (np.sqrt(1.0 + 1.0 / (a * a)) - 1.0), np.inf)
