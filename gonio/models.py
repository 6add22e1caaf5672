"""Analytic BRDFs, in the local frame of the macro-surface (normal +z).

Every model is a small value type with ``eval(wi, wo)``: ``(..., 3)``
directions (broadcast together, unit or not) pointing away from the
surface, ``wi`` toward the light and ``wo`` toward the viewer, to f_r in
1/sr without the cosine factor, ``(...)``. f_r is 0 when either direction
is at or below the horizon. Each model says whether it is ``reciprocal``
(``f(wi, wo) = f(wo, wi)``) and ``energy_conserving`` (directional albedo
``int f cos(theta_o) dwo <= 1`` for every ``wi`` over its documented
parameter range); the tests hold them to it, and prove the ``False`` ones.

The microfacet distributions, masking functions and Fresnel terms they use
live in :mod:`gonio.microfacet` and :mod:`gonio.fresnel` and are available
here too.

References
----------
- Lambert, J. H. (1760). Photometria.
- Phong, B. T. (1975). Illumination for computer generated pictures. CACM 18(6).
- Blinn, J. F. (1977). Models of light reflection for computer synthesized
  pictures. SIGGRAPH.
- Cook, R. L. and Torrance, K. E. (1982). A reflectance model for computer
  graphics. ACM TOG 1(1).
- Ward, G. J. (1992). Measuring and modeling anisotropic reflection. SIGGRAPH.
- Oren, M. and Nayar, S. K. (1994). Generalization of Lambert's reflectance
  model. SIGGRAPH. (The qualitative model, their eq. 30.)
- Walter, B., Marschner, S., Li, H. and Torrance, K. (2007). Microfacet
  models for refraction through rough surfaces. EGSR.
- Akenine-Moller, T., Haines, E. and Hoffman, N. (2008). Real-Time
  Rendering, 3rd ed., §7.6. (The ``(n + 8) / (8 pi)`` normalisation.)
- Kulla, C. and Conty, A. (2017). Revisiting physically based shading at
  Imageworks. SIGGRAPH course. (Energy compensation of multiple scattering.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache
from typing import ClassVar

import numpy as np

from .errors import GonioError, non_negative
from .fresnel import Conductor, Dielectric, Schlick
from .microfacet import GGX, MASKING, Beckmann, Gaussian, smith, smith_height_correlated, v_groove
from .vec import dot, unit

__all__ = [
    "BRDF",
    "GGX",
    "MASKING",
    "Beckmann",
    "BlinnPhong",
    "Conductor",
    "CookTorrance",
    "Dielectric",
    "Gaussian",
    "KullaConty",
    "Lambert",
    "MicrofacetBRDF",
    "ModifiedBlinnPhong",
    "OrenNayar",
    "Phong",
    "Schlick",
    "Ward",
    "reflection_masking",
    "smith",
    "smith_height_correlated",
    "v_groove",
]


def _geometry(wi, wo) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit ``wi``, ``wo``, their cosines with the normal, and where both are above the horizon."""
    wi, wo = np.broadcast_arrays(unit(wi), unit(wo))
    ci, co = wi[..., 2], wo[..., 2]
    return wi, wo, ci, co, (ci > 0) & (co > 0)


def _check(owner, **values) -> None:
    """Every value a non-negative number, or a GonioError naming the model and the parameter."""
    for name, value in values.items():
        non_negative(value, f"{type(owner).__name__} {name}")


class BRDF:
    """Base of the analytic models: ``eval(wi, wo) -> f_r``.

    ``lobe_width``: the angular scale (radians) of the model's narrowest
    feature, about the mirror direction; None for a model without a lobe.
    Quadratures use it so that no lobe falls between their nodes unseen
    (:mod:`gonio.projection`).
    """

    reciprocal: ClassVar[bool]
    energy_conserving: ClassVar[bool]
    lobe_width: ClassVar[float | None] = None

    def eval(self, wi, wo) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, wi, wo) -> np.ndarray:
        return self.eval(wi, wo)


@dataclass(frozen=True)
class Lambert(BRDF):
    """Ideal diffuse ``albedo / pi``. Reciprocal; conserves energy for albedo <= 1 (albedo is exactly ``albedo``)."""

    albedo: float = 1.0
    reciprocal: ClassVar[bool] = True
    energy_conserving: ClassVar[bool] = True

    def __post_init__(self):
        _check(self, albedo=self.albedo)

    def eval(self, wi, wo):
        *_, above = _geometry(wi, wo)
        return np.where(above, self.albedo / np.pi, 0.0)


def _half(wi, wo) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Components of the unit half vector h of unit ``wi``, ``wo`` (separate arrays, broadcast), and ``wi.h``.

    ``wi.h = wo.h = |wi + wo| / 2``. Components come apart so that every
    operation on the broadcast ``(n_wi, n_wo)`` arrays is on contiguous memory.
    """
    hx, hy, hz = (wi[..., k] + wo[..., k] for k in range(3))
    length = np.sqrt(hx * hx + hy * hy + hz * hz)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1 / length
    return hx * inv, hy * inv, hz * inv, 0.5 * length


@dataclass(frozen=True)
class _CosineLobe(BRDF):
    """``ks c^n / (N.wi) + kd`` for the lobe cosine c of a subclass (kd in 1/sr)."""

    ks: float
    kd: float = 0.0
    n: float = 1.0
    reciprocal: ClassVar[bool] = False
    energy_conserving: ClassVar[bool] = False

    @property
    def lobe_width(self) -> float:
        """``c^n ~ exp(-n angle^2 / 2)``: the lobe's angular standard deviation, 1 / sqrt(n)."""
        return 1 / np.sqrt(max(self.n, 1e-12))

    def __post_init__(self):
        _check(self, ks=self.ks, kd=self.kd, n=self.n)

    def _cosine(self, wi, wo, ci, co) -> np.ndarray:
        raise NotImplementedError

    def eval(self, wi, wo):
        wi, wo, ci, co, above = _geometry(wi, wo)
        c = np.maximum(self._cosine(wi, wo, ci, co), 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = self.ks * c**self.n / ci + self.kd
        return np.where(above, f, 0.0)


@dataclass(frozen=True)
class Phong(_CosineLobe):
    """Phong's ``ks (R.wo)^n / (N.wi) + kd``, R the mirror direction of wi (kd in 1/sr).

    The ``1 / (N.wi)`` makes the reflected radiance ``ks (R.wo)^n`` of the
    original shading model; it also makes the BRDF non-reciprocal and its
    albedo grow without bound toward grazing incidence.
    """

    def _cosine(self, wi, wo, ci, co):
        return 2 * ci * co - dot(wi, wo)  # R.wo, R = 2 (N.wi) N - wi


@dataclass(frozen=True)
class BlinnPhong(_CosineLobe):
    """Blinn-Phong ``ks (N.H)^n / (N.wi) + kd``, H the half vector (kd in 1/sr).

    Non-reciprocal and not energy conserving, for the same ``1 / (N.wi)`` as :class:`Phong`.
    """

    def _cosine(self, wi, wo, ci, co):
        return _half(wi, wo)[2]


@dataclass(frozen=True)
class ModifiedBlinnPhong(BlinnPhong):
    """Modified Blinn-Phong ``ks (N.H)^n + kd``: reciprocal, as it drops the ``1 / (N.wi)``.

    With ``normalised=True``, ``ks`` and ``kd`` are reflectances and the
    model is ``ks (n + 8) / (8 pi) (N.H)^n + kd / pi`` (Akenine-Moller et al.
    2008): the specular lobe then reflects about ``ks`` near normal incidence
    whatever ``n``. Neither form conserves energy: the unnormalised lobe
    reflects as much as ``ks`` makes it, and the normalisation is an
    approximation that reflects a few per cent more than ``ks`` near normal
    incidence (7% at n = 10; the tests show it) and much less at grazing.
    """

    normalised: bool = False
    reciprocal: ClassVar[bool] = True

    def eval(self, wi, wo):
        wi, wo, ci, co, above = _geometry(wi, wo)
        nh = np.maximum(self._cosine(wi, wo, ci, co), 0.0)
        ks, kd = (self.ks * (self.n + 8) / (8 * np.pi), self.kd / np.pi) if self.normalised else (self.ks, self.kd)
        return np.where(above, ks * nh**self.n + kd, 0.0)


def _roughness(distribution) -> float | None:
    """The narrower roughness of a distribution (``alpha_x, alpha_y``, or Gaussian ``m``), as a lobe width."""
    axes = [getattr(distribution, name) for name in ("alpha_x", "alpha_y", "m") if hasattr(distribution, name)]
    return min(axes) if axes else None


def _masking(name: str):
    if name not in MASKING:
        raise GonioError(f"masking = {name!r}: must be one of {', '.join(MASKING)}")
    return MASKING[name]


def reflection_masking(masking: str, distribution, wi, wo, hz, cos_h) -> np.ndarray:
    """``G(wi, wo, h)`` of :data:`MASKING` for reflection, h the half vector of unit ``wi``, ``wo``.

    There ``wi.h = wo.h = cos_h > 0``, so the ``chi+`` factors are 1 and
    Smith's terms need ``wi`` and ``wo`` alone: Lambda is computed once per
    direction, not once per pair. ``hz``: the cosine of h with the normal.
    """
    if masking == "smith":
        return distribution.G1(wi) * distribution.G1(wo)
    if masking == "height-correlated":
        up = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        with np.errstate(invalid="ignore"):
            return np.where(up, 1.0 / (1.0 + distribution.Lambda(wi) + distribution.Lambda(wo)), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):  # v-groove
        g = np.minimum(1.0, 2 * hz * np.minimum(wi[..., 2], wo[..., 2]) / cos_h)
    return np.where((cos_h > 0) & (hz > 0) & (g > 0), g, 0.0)


def _microfacet_specular(distribution, fresnel, masking, wi, wo) -> tuple[np.ndarray, np.ndarray]:
    """``F(wi.h) D(h) G(wi, wo, h)``, 0 unless both directions are above the horizon, and ``cos_i cos_o``.

    ``wi`` and ``wo`` are not broadcast before they meet in h, so terms of
    one direction alone (Smith's Lambda) are computed once per direction.
    """
    wi, wo = unit(wi), unit(wo)
    ci, co = wi[..., 2], wo[..., 2]
    hx, hy, hz, cos_h = _half(wi, wo)
    dgf = distribution.D_xyz(hx, hy, hz) * reflection_masking(masking, distribution, wi, wo, hz, cos_h)
    if fresnel is not None:
        dgf = dgf * fresnel(cos_h)
    return np.where((ci > 0) & (co > 0), dgf, 0.0), ci * co


@dataclass(frozen=True)
class MicrofacetBRDF(BRDF):
    """Single-scattering microfacet reflection ``F(wi.h) D(h) G(wi, wo, h) / (4 cos_i cos_o)`` (Walter et al. 2007).

    ``fresnel=None`` is F = 1; ``masking`` is a name in :data:`MASKING`,
    by default the uncorrelated Smith ``G1(wi) G1(wo)``. Reciprocal. With
    Smith masking (either form) and F <= 1 it conserves energy: since
    ``G <= G1(wi)`` and ``int G1(wi, wm) <wi.wm> D dwm = cos(theta_i)``, the
    albedo is at most 1, and what it lacks is the light that single
    scattering leaves trapped between facets. V-groove masking belongs to
    no distribution but its own, and with others it reflects more than it
    receives near grazing incidence (Beckmann 0.1: 1.09 at 89 deg).
    """

    distribution: object
    fresnel: object = None
    masking: str = "smith"
    reciprocal: ClassVar[bool] = True

    @property
    def energy_conserving(self) -> bool:
        return self.masking != "v-groove"

    @property
    def lobe_width(self) -> float:
        return _roughness(self.distribution)

    def __post_init__(self):
        _masking(self.masking)

    def eval(self, wi, wo):
        dgf, cc = _microfacet_specular(self.distribution, self.fresnel, self.masking, wi, wo)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(dgf > 0, dgf / (4 * cc), 0.0)


ALBEDO_NODES = 64  # cos(theta) nodes of a directional albedo table (Gauss-Legendre on [0, 1])


@dataclass(frozen=True)
class KullaConty(BRDF):
    """A single-scattering microfacet BRDF with the energy it loses put back (Kulla and Conty 2017).

    ``f = f_ss + (1 - E(mu_i)) (1 - E(mu_o)) / (pi (1 - E_avg)) x f_add``, with
    ``E(mu)`` the directional albedo of ``f_ss`` with F = 1
    (:class:`MicrofacetBRDF`, isotropic) and ``E_avg = 2 int E(mu) mu dmu``:
    the added lobe reflects ``1 - E(mu_i)`` of the light, exactly what single
    scattering traps, so with F = 1 (``f_add = 1``) the albedo is 1 at every
    incidence. With Fresnel facets (a conductor) the lobe is scaled by their
    series of bounces, ``f_add = F_avg^2 E_avg / (1 - F_avg (1 - E_avg))``,
    ``F_avg = 2 int F(mu) mu dmu`` (Kulla and Conty 2017, "Fresnel"). It is
    diffuse-shaped: a cheap stand-in for the light that bounces more than
    once, not a model of where it goes. ``E`` is tabulated by quadrature on
    :data:`ALBEDO_NODES` cosines and interpolated. Reciprocal; conserves
    energy.
    """

    base: MicrofacetBRDF
    reciprocal: ClassVar[bool] = True
    energy_conserving: ClassVar[bool] = True

    def __post_init__(self):
        d = self.base.distribution
        if not isinstance(self.base, MicrofacetBRDF):
            raise GonioError("KullaConty compensates a MicrofacetBRDF")
        if getattr(d, "alpha_x", None) != getattr(d, "alpha_y", None):
            raise GonioError("KullaConty's albedo table is of cos(theta) alone: give an isotropic distribution")

    @property
    def lobe_width(self) -> float:
        return self.base.lobe_width

    @property
    def _white(self) -> MicrofacetBRDF:
        return replace(self.base, fresnel=None)

    def albedo(self, mu) -> np.ndarray:
        """``E(mu)``, the single-scattering directional albedo with F = 1 at ``cos(theta) = mu``."""
        nodes, values, _ = _albedo_table(self._white)
        return np.interp(mu, nodes, values)

    def multiple(self, wi, wo) -> np.ndarray:
        """The added lobe alone: what the model says bounces more than once."""
        wi, wo, ci, co, up = _geometry(wi, wo)
        _, _, average = _albedo_table(self._white)
        lobe = (1 - self.albedo(ci)) * (1 - self.albedo(co)) / (np.pi * (1 - average))
        if self.base.fresnel is not None:
            F = _fresnel_average(self.base.fresnel)
            lobe = lobe * F * F * average / (1 - F * (1 - average))
        return np.where(up, lobe, 0.0)

    def eval(self, wi, wo):
        return self.base.eval(wi, wo) + self.multiple(wi, wo)


@cache
def _fresnel_average(fresnel) -> float:
    """``F_avg = 2 int_0^1 F(mu) mu dmu`` by 64-point Gauss-Legendre (once per Fresnel term)."""
    x, w = np.polynomial.legendre.leggauss(64)
    mu = 0.5 * (x + 1)
    return float(np.sum(fresnel(mu) * mu * w))  # the (0, 1) rule's weights are w / 2


@cache
def _albedo_table(base: MicrofacetBRDF) -> tuple[np.ndarray, np.ndarray, float]:
    """Cosines ``mu (ALBEDO_NODES + 2,)`` from 0 to 1, ``E(mu)`` there, and ``E_avg = 2 int E mu dmu``.

    Each ``E(mu)`` by a product rule over the outgoing hemisphere:
    Gauss-Legendre in ``cos(theta_o)`` (the lobe's own cosine weight) and the
    midpoint rule in phi, fine enough for roughness down to 0.05.
    """
    from scipy.special import roots_legendre

    x, w = roots_legendre(ALBEDO_NODES)
    mu = 0.5 * (x + 1)  # in (0, 1)
    xo, wo_weights = roots_legendre(256)
    mu_o, weight_o = 0.5 * (xo + 1), 0.5 * wo_weights
    phi = (np.arange(512) + 0.5) * (2 * np.pi / 512)
    sin_o = np.sqrt(1 - mu_o**2)
    wo = np.stack(np.broadcast_arrays(sin_o[:, None] * np.cos(phi), sin_o[:, None] * np.sin(phi), mu_o[:, None]), -1)
    E = np.empty_like(mu)
    for k, m in enumerate(mu):
        wi = np.array([np.sqrt(1 - m * m), 0.0, m])
        f = base.eval(wi, wo)  # (256, 512)
        E[k] = np.sum(f * (mu_o * weight_o)[:, None]) * (2 * np.pi / 512)
    average = float(np.sum(E * mu * w))  # 2 int_0^1 E mu dmu with the (0, 1) rule's weights w / 2
    nodes = np.concatenate([[0.0], mu, [1.0]])
    return nodes, np.concatenate([[E[0]], E, [E[-1]]]), average


@dataclass(frozen=True)
class CookTorrance(BRDF):
    """Cook-Torrance ``s F / pi D G / ((N.wi)(N.wo)) + (1 - s) rho_d / pi``, as the lecture notes write it.

    By default the V-groove masking of Torrance and Sparrow, as in the
    paper, and F = 1. The specular and diffuse terms mix with ``s + d = 1``.
    With a normalised D (``int D cos = 1``, as every distribution here is
    unless given a ``k``) the specular term is ``4 / pi`` times
    :class:`MicrofacetBRDF`'s: the paper's ``pi`` stands where the
    microfacet derivation has 4 (Walter et al. 2007, §3), and the model
    reflects up to 27% more than it receives near normal incidence.
    Reciprocal; not energy conserving.
    """

    distribution: object
    fresnel: object = None
    masking: str = "v-groove"
    s: float = 1.0
    rho_d: float = 0.0
    reciprocal: ClassVar[bool] = True
    energy_conserving: ClassVar[bool] = False

    @property
    def lobe_width(self) -> float:
        return _roughness(self.distribution)

    def __post_init__(self):
        _masking(self.masking)
        _check(self, rho_d=self.rho_d, s=self.s)
        if self.s > 1:
            raise GonioError(f"CookTorrance s = {self.s!r}: must be in [0, 1] (s + d = 1)")

    def eval(self, wi, wo):
        dgf, cc = _microfacet_specular(self.distribution, self.fresnel, self.masking, wi, wo)
        *_, above = _geometry(wi, wo)
        with np.errstate(divide="ignore", invalid="ignore"):
            specular = np.where(dgf > 0, dgf / (np.pi * cc), 0.0)
        return self.s * specular + np.where(above, (1 - self.s) * self.rho_d / np.pi, 0.0)


@dataclass(frozen=True)
class Ward(BRDF):
    """Ward's anisotropic Gaussian ``rho_d / pi + rho_s exp(-tan^2 theta_h (cos^2 phi_h / ax^2 + sin^2 phi_h / ay^2))
    / (4 pi ax ay sqrt(cos_i cos_o))`` (Ward 1992, eq. 5).

    ``rotation`` (radians) turns the x axis of the lobe. Reciprocal. Its
    normalisation is exact only in the small-roughness limit; toward grazing
    incidence the ``1 / sqrt(cos_i cos_o)`` makes the albedo grow without
    bound (alpha 0.5, rho_s = 1: 1.5 at 89.9 deg), so not energy conserving.
    """

    alpha_x: float
    alpha_y: float | None = None
    rho_s: float = 1.0
    rho_d: float = 0.0
    rotation: float = 0.0
    reciprocal: ClassVar[bool] = True
    energy_conserving: ClassVar[bool] = False

    @property
    def lobe_width(self) -> float:
        return min(self.alpha_x, self.alpha_y)

    def __post_init__(self):
        lobe = Beckmann(self.alpha_x, self.alpha_y, self.rotation)  # checks the roughness
        object.__setattr__(self, "alpha_y", lobe.alpha_y)
        _check(self, rho_s=self.rho_s, rho_d=self.rho_d)

    def eval(self, wi, wo):
        wi, wo, ci, co, above = _geometry(wi, wo)
        hx, hy, hz, _ = _half(wi, wo)
        lobe = Beckmann(self.alpha_x, self.alpha_y, self.rotation)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t2 = lobe.stretched_sin2(hx, hy, hz) / (hz * hz)
            spec = np.exp(-t2) / (4 * np.pi * self.alpha_x * self.alpha_y * np.sqrt(ci * co))
        return np.where(above, self.rho_s * np.nan_to_num(spec, nan=0.0) + self.rho_d / np.pi, 0.0)


@dataclass(frozen=True)
class OrenNayar(BRDF):
    """Oren-Nayar rough diffuse ``albedo / pi (A + B max(0, cos(phi_i - phi_o)) sin(a) tan(b))`` (qualitative model).

    ``a = max(theta_i, theta_o)``, ``b = min``; ``A = 1 - 0.5 s^2 / (s^2 + 0.33)``,
    ``B = 0.45 s^2 / (s^2 + 0.09)``, ``s = sigma``, the standard deviation of
    the facet angle in radians. sigma = 0 is Lambert. Reciprocal. Not
    energy conserving, narrowly: the qualitative fit to the full model lets
    the albedo pass ``albedo`` toward grazing incidence for small sigma (by
    1.4% at sigma = 0.2, 89 deg; the tests show it), and stay below it for
    sigma >= 0.5.
    """

    sigma: float
    albedo: float = 1.0
    reciprocal: ClassVar[bool] = True
    energy_conserving: ClassVar[bool] = False

    def __post_init__(self):
        _check(self, sigma=self.sigma, albedo=self.albedo)

    def eval(self, wi, wo):
        wi, wo, ci, co, above = _geometry(wi, wo)
        s2 = self.sigma**2
        A, B = 1 - 0.5 * s2 / (s2 + 0.33), 0.45 * s2 / (s2 + 0.09)
        si, so = np.sqrt(np.maximum(1 - ci * ci, 0)), np.sqrt(np.maximum(1 - co * co, 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_dphi = np.nan_to_num((wi[..., 0] * wo[..., 0] + wi[..., 1] * wo[..., 1]) / (si * so), nan=0.0)
            sin_a = np.where(ci < co, si, so)  # the larger angle has the smaller cosine
            tan_b = np.where(ci < co, so / co, si / ci)
            f = self.albedo / np.pi * (A + B * np.maximum(cos_dphi, 0) * sin_a * np.nan_to_num(tan_b))
        return np.where(above, f, 0.0)
