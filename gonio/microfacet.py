"""Microfacet normal distributions and shadowing-masking, in the local frame (macro-normal +z).

A distribution is a small value type holding its roughness; its methods are
named after the mathematics: ``D(wm)``, ``Lambda(w)``, ``G1(w, wm)`` and,
where it has a closed form, ``sample_wm(u)``. Directions are ``(..., 3)``
arrays, unit or not (they are normalised), pointing away from the surface;
results are ``(...)``.

:class:`Beckmann` and :class:`GGX` are anisotropic: ``alpha_x`` and
``alpha_y`` are the roughnesses along the axes (u, v) turned by ``rotation``
(radians, counter-clockwise from x). For Beckmann, ``alpha^2 / 2`` is the
mean square slope along each axis; GGX has no finite slope variance.
:class:`Gaussian` is the isotropic ``k exp(-(theta_m / m)^2)`` of Cook and
Torrance; its Smith Lambda has no closed form and is tabulated from D.

Shadowing-masking functions ``G(wi, wo, wm)`` are in :data:`MASKING`:
``"smith"`` (uncorrelated, ``G1(wi) G1(wo)``), ``"height-correlated"``
(``1 / (1 + Lambda(wi) + Lambda(wo))``) and ``"v-groove"``
(Torrance-Sparrow).

References
----------
- Beckmann, P. and Spizzichino, A. (1963). The Scattering of
  Electromagnetic Waves from Rough Surfaces.
- Torrance, K. E. and Sparrow, E. M. (1967). Theory for off-specular
  reflection from roughened surfaces. JOSA 57(9). (V-groove masking.)
- Cook, R. L. and Torrance, K. E. (1982). A reflectance model for computer
  graphics. ACM TOG 1(1). (The Gaussian distribution.)
- Walter, B., Marschner, S., Li, H. and Torrance, K. (2007). Microfacet
  models for refraction through rough surfaces. EGSR. (GGX, the Smith G1
  of Beckmann and GGX.)
- Heitz, E. (2014). Understanding the masking-shadowing function in
  microfacet-based BRDFs. JCGT 3(2). (Lambda, anisotropy by projected
  roughness, height-correlated masking, sampling slopes;
  ``int D cos = 1`` and ``int G1 <w.wm> D dwm = cos theta``.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import erfc, roots_legendre

from .errors import GonioError, positive
from .vec import dot, unit

_TINY = 1e-60  # cosines below this count as the horizon


class _Distribution:
    """D from its components, and Smith masking from ``Lambda``, shared by all distributions."""

    def D(self, wm) -> np.ndarray:
        """The distribution of normals ``(..., 3) -> (...)``, 1/sr; 0 at and below the horizon."""
        wm = unit(wm)
        return self.D_xyz(wm[..., 0], wm[..., 1], wm[..., 2])

    def D_xyz(self, x, y, z) -> np.ndarray:
        """D of the unit normals ``(x, y, z)`` given as separate arrays (as a BRDF builds its half vectors)."""
        raise NotImplementedError

    def Lambda(self, w) -> np.ndarray:
        raise NotImplementedError

    def G1(self, w, wm=None) -> np.ndarray:
        """Smith masking ``chi+(w.wm) / (1 + Lambda(w))``; 0 at and below the horizon.

        Without ``wm`` it is the masking of the facets that face ``w``, the
        distant-observer ``G1(w)`` of Heitz (2014).
        """
        w = unit(w)
        lam = self.Lambda(w)
        seen = w[..., 2] > 0
        if wm is not None:
            seen = seen & (dot(w, wm) > 0)
        with np.errstate(invalid="ignore"):
            return np.where(seen, 1.0 / (1.0 + lam), 0.0)


@dataclass(frozen=True)
class _Anisotropic(_Distribution):
    alpha_x: float
    alpha_y: float | None = None  # None: isotropic, = alpha_x
    rotation: float = 0.0  # radians

    def __post_init__(self):
        if self.alpha_y is None:
            object.__setattr__(self, "alpha_y", self.alpha_x)
        for name in ("alpha_x", "alpha_y"):
            object.__setattr__(self, name, positive(getattr(self, name), f"{type(self).__name__} {name}"))
        if not np.isfinite(self.rotation):
            raise GonioError(f"{type(self).__name__} rotation = {self.rotation!r}: must be a finite angle in radians")
        object.__setattr__(self, "rotation", float(self.rotation))

    def _local(self, w) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Components of the unit direction along u, v and z."""
        w = unit(w)
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        x, y = w[..., 0], w[..., 1]
        return c * x + s * y, -s * x + c * y, w[..., 2]

    def stretched_sin2(self, x, y, z) -> np.ndarray:
        """``(u / ax)^2 + (v / ay)^2 = sin^2 theta (cos^2 phi / ax^2 + sin^2 phi / ay^2)`` of unit ``(x, y, z)``."""
        if self.alpha_x == self.alpha_y:
            return (1 - z * z) * (1 / self.alpha_x**2)  # x^2 + y^2 = 1 - z^2: no rotation to make
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        return ((c * x + s * y) * (1 / self.alpha_x)) ** 2 + ((c * y - s * x) * (1 / self.alpha_y)) ** 2

    def stretched_tan2(self, wm) -> tuple[np.ndarray, np.ndarray]:
        """``tan^2 theta (cos^2 phi / ax^2 + sin^2 phi / ay^2)`` of a normal (phi from u), and cos theta."""
        wm = unit(wm)
        z = wm[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.stretched_sin2(wm[..., 0], wm[..., 1], z) / (z * z), z

    def _a(self, w) -> tuple[np.ndarray, np.ndarray]:
        """``1 / (alpha_o tan theta)`` of a direction (alpha_o: projected roughness), and z."""
        u, v, z = self._local(w)
        with np.errstate(divide="ignore", invalid="ignore"):
            return z / np.sqrt((self.alpha_x * u) ** 2 + (self.alpha_y * v) ** 2), z

    def _radius(self, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def sample_wm(self, u) -> np.ndarray:
        """Normals with density ``D(wm) cos(theta_m)``, from uniform ``u`` in [0, 1)^2. ``(..., 2) -> (..., 3)``

        The slopes of such normals follow the distribution's slope density,
        a stretched radially symmetric law (Heitz 2014, §5): its radius
        comes from the inverse CDF, its azimuth is uniform.
        """
        u = np.asarray(u, dtype=float)
        r, phi = self._radius(u[..., 0]), 2 * np.pi * u[..., 1]
        su, sv = self.alpha_x * r * np.cos(phi), self.alpha_y * r * np.sin(phi)
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        return unit(np.stack([-(c * su - s * sv), -(s * su + c * sv), np.ones_like(su)], -1))


@dataclass(frozen=True)
class Beckmann(_Anisotropic):
    """Beckmann distribution: Gaussian slopes, ``alpha^2 / 2`` mean square slope per axis."""

    def D_xyz(self, x, y, z) -> np.ndarray:
        """``exp(-tan^2 theta (cos^2 phi / ax^2 + sin^2 phi / ay^2)) / (pi ax ay cos^4 theta)``, 1/sr."""
        z2 = z * z
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            d = np.exp(-self.stretched_sin2(x, y, z) / z2) / ((np.pi * self.alpha_x * self.alpha_y) * (z2 * z2))
        return np.where(z > _TINY, d, 0.0)  # nearer the horizon z^4 underflows and exp(-inf) / 0 is nan

    def Lambda(self, w) -> np.ndarray:
        """Smith Lambda: ``(exp(-a^2) / (a sqrt(pi)) - erfc(a)) / 2``, a = 1/(alpha_o tan theta)."""
        a, z = self._a(w)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            lam = 0.5 * (np.exp(-a * a) / (a * np.sqrt(np.pi)) - erfc(a))
        # a -> inf (toward the normal): Lambda -> 0; a = 0 (horizon): Lambda = inf.
        return np.where(np.isinf(a) & (z > 0), 0.0, np.where(a > 0, np.maximum(lam, 0.0), np.inf))

    def _radius(self, u):
        return np.sqrt(-np.log1p(-u))  # slope density exp(-r^2) / pi


@dataclass(frozen=True)
class GGX(_Anisotropic):
    """GGX (Trowbridge-Reitz) distribution: power-law tails, as Walter et al. 2007."""

    def D_xyz(self, x, y, z) -> np.ndarray:
        """``1 / (pi ax ay cos^4 theta (1 + tan^2 theta (cos^2 phi / ax^2 + sin^2 phi / ay^2))^2)``, 1/sr.

        Written ``1 / (pi ax ay (cos^2 theta + (u / ax)^2 + (v / ay)^2)^2)``: finite to the horizon.
        """
        q = z * z + self.stretched_sin2(x, y, z)
        with np.errstate(divide="ignore"):
            d = 1.0 / ((np.pi * self.alpha_x * self.alpha_y) * (q * q))
        return np.where(z > 0, d, 0.0)

    def Lambda(self, w) -> np.ndarray:
        """Smith Lambda: ``(sqrt(1 + 1 / a^2) - 1) / 2``."""
        a, _ = self._a(w)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a > 0, 0.5 * (np.sqrt(1.0 + 1.0 / (a * a)) - 1.0), np.inf)

    def _radius(self, u):
        return np.sqrt(u / (1 - u))  # slope density 1 / (pi (1 + r^2)^2)


_THETA_NODES = 1025  # tabulation of the Gaussian's G1 over theta_o in [0, pi/2]


@dataclass(frozen=True)
class Gaussian(_Distribution):
    """Cook-Torrance's Gaussian of the facet angle: ``D = k exp(-(theta_m / m)^2)``, isotropic.

    ``m`` (radians) sets the width; without ``k``, ``k`` normalises D so that
    ``int D cos(theta_m) dwm = 1``, which makes it a microfacet distribution
    (for small m it is then Beckmann with ``alpha = m``). Smith's Lambda is
    computed from the normalised D whatever ``k`` is, ``Lambda = int <wo.wm> D dwm / cos(theta_o) - 1``
    (Heitz 2014, eq. 13), tabulated on 1025 angles and interpolated.
    """

    m: float
    k: float | None = None
    _g1: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "m", positive(self.m, "Gaussian m"))
        top = min(np.pi / 2, 7 * self.m)  # exp(-49): the rest of the hemisphere adds nothing
        x, wt = roots_legendre(400)
        theta_m, wt = top * (x + 1) / 2, wt * top / 2
        shape = np.exp(-((theta_m / self.m) ** 2)) * np.sin(theta_m) * wt  # D / k sin(theta_m) dtheta_m
        normal = float(1 / (2 * np.pi * np.sum(shape * np.cos(theta_m))))
        object.__setattr__(self, "k", normal if self.k is None else positive(self.k, "Gaussian k"))
        # int over phi_m of <wo.wm>: closed form in a = cos_o cos_m, b = sin_o sin_m.
        theta_o = np.linspace(0, np.pi / 2, _THETA_NODES)[:, None]
        a, b = np.cos(theta_o) * np.cos(theta_m), np.sin(theta_o) * np.sin(theta_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            phi0 = np.arccos(np.clip(-a / b, -1, 1))
        ring = np.where(a >= b, 2 * np.pi * a, 2 * (a * phi0 + b * np.sin(phi0)))
        visible = normal * (ring * shape).sum(axis=1)  # int <wo.wm> D dwm, D normalised
        g1 = np.minimum(np.cos(theta_o[:, 0]) / visible, 1.0)
        g1[0] = 1.0  # at the pole the visible projected area is int D cos = 1 exactly
        object.__setattr__(self, "_g1", g1)

    def D_xyz(self, x, y, z) -> np.ndarray:
        """``k exp(-(theta_m / m)^2)``, 1/sr; 0 below the horizon."""
        with np.errstate(invalid="ignore"):
            theta = np.arccos(np.clip(z, -1, 1))
        return np.where(z > 0, self.k * np.exp(-((theta / self.m) ** 2)), 0.0)

    def Lambda(self, w) -> np.ndarray:
        """Smith Lambda ``1 / G1 - 1``, G1 interpolated from the table; inf at and below the horizon."""
        z = unit(w)[..., 2]
        with np.errstate(invalid="ignore"):
            theta = np.arccos(np.clip(z, -1, 1))
        g1 = np.interp(theta, np.linspace(0, np.pi / 2, _THETA_NODES), self._g1)
        with np.errstate(divide="ignore"):
            return np.where(z > 0, 1 / g1 - 1, np.inf)


# -- shadowing-masking G(wi, wo, wm) ------------------------------------------------------


def v_groove(wi, wo, wm) -> np.ndarray:
    """Torrance-Sparrow V-groove ``min(1, 2 (n.h)(n.wo) / (wo.h), 2 (n.h)(n.wi) / (wo.h))``.

    ``wm`` is the half vector h of ``wi`` and ``wo`` (so ``wi.h = wo.h``).
    Needs no distribution: every facet is one side of a symmetric V-groove.
    """
    wi, wo, h = unit(wi), unit(wo), unit(wm)
    nh, oh = h[..., 2], dot(wo, h)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.minimum(1.0, 2 * nh * np.minimum(wi[..., 2], wo[..., 2]) / oh)
    return np.where((oh > 0) & (nh > 0), np.maximum(np.nan_to_num(g, nan=0.0), 0.0), 0.0)


def smith(distribution, wi, wo, wm) -> np.ndarray:
    """Uncorrelated (separable) Smith ``G1(wi, wm) G1(wo, wm)``: heights of the two paths independent."""
    return distribution.G1(wi, wm) * distribution.G1(wo, wm)


def smith_height_correlated(distribution, wi, wo, wm) -> np.ndarray:
    """Height-correlated Smith ``chi+(wi.wm) chi+(wo.wm) / (1 + Lambda(wi) + Lambda(wo))`` (Heitz 2014, eq. 99)."""
    wi, wo, wm = unit(wi), unit(wo), unit(wm)
    seen = (dot(wi, wm) > 0) & (dot(wo, wm) > 0) & (wi[..., 2] > 0) & (wo[..., 2] > 0)
    with np.errstate(invalid="ignore"):
        return np.where(seen, 1.0 / (1.0 + distribution.Lambda(wi) + distribution.Lambda(wo)), 0.0)


MASKING = {
    "smith": smith,
    "height-correlated": smith_height_correlated,
    "v-groove": lambda distribution, wi, wo, wm: v_groove(wi, wo, wm),
}
