"""Per-hit optics of a facet: where a ray goes, and the power it keeps, per channel.

Facets are perfect mirrors (``facet = "mirror"``, the default): reflected
rays follow the law of reflection. With ``fresnel = "none"`` every ray keeps
its power, F = 1, and the simulation carries no weights at all. Otherwise
each ray carries one weight per channel, multiplied at every hit by the
Fresnel reflectance of the facet at the local angle of incidence
(:mod:`gonio.fresnel`); the geometry is traced once for all channels.

Lambertian facets (``facet = "lambertian"``) scatter each ray into a
cosine-distributed direction about the facet normal and keep ``albedo`` of
its power: the microfacet regime of Oren and Nayar (1994). Directions come
from Malley's method in the orthonormal basis of Duff et al. (2017,
"Building an orthonormal basis, revisited", JCGT 6(1)).

Channels: one achromatic channel ``"1"`` unless the scene names wavelengths
in nm, or ``"rgb"``: channels R, G, B at the CIE 1931 RGB primaries 700,
546.1 and 435.8 nm (CIE 1932), where a material's index is evaluated.

Materials (``material = "Al" | "Ag" | "Au" | "Cu"``) are tabulated complex
indices in ``gonio/data``, interpolated linearly in wavelength:
Johnson & Christy (1972) for the noble metals, Rakić (1995) for aluminium,
as published in the refractiveindex.info database (public domain).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numba
import numpy as np

from .errors import GonioError
from .fresnel import Conductor, Dielectric, Schlick, refract
from .vec import dot

RGB = {"R": 700.0, "G": 546.1, "B": 435.8}
MATERIALS = ("Ag", "Al", "Au", "Cu")


def reflect(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Mirror reflection of travel directions ``d`` about unit normals ``n``. ``(k, 3), (k, 3) -> (k, 3)``"""
    out = np.empty((len(d), 3))
    _reflect(np.asarray(d, dtype=float), np.asarray(n, dtype=float), out)
    return out


@numba.njit(nogil=True, cache=True)
def _reflect(d, n, out):
    for i in range(len(d)):
        c = 2 * (d[i, 0] * n[i, 0] + d[i, 1] * n[i, 1] + d[i, 2] * n[i, 2])
        for k in range(3):
            out[i, k] = d[i, k] - c * n[i, k]


@cache
def _material_table(name: str) -> np.ndarray:
    text = resources.files("gonio").joinpath("data", f"{name}.csv").read_text(encoding="utf-8")
    return np.loadtxt(text.splitlines(), delimiter=",", comments="#", skiprows=3)


def material_index(name: str, wavelength_nm) -> tuple[np.ndarray, np.ndarray]:
    """Complex index ``(n, k)`` of a shipped material at wavelengths in nm (linear interpolation)."""
    if name not in MATERIALS:
        raise GonioError(f"material {name!r}: must be one of {', '.join(MATERIALS)}")
    table = _material_table(name)
    wl = np.atleast_1d(np.asarray(wavelength_nm, dtype=float))
    lo, hi = table[0, 0], table[-1, 0]
    if np.any((wl < lo) | (wl > hi)):
        raise GonioError(f"material {name!r} is tabulated from {lo:g} to {hi:g} nm; channels ask for {wl.tolist()}")
    return np.interp(wl, table[:, 0], table[:, 1]), np.interp(wl, table[:, 0], table[:, 2])


def channel_labels(channels) -> np.ndarray:
    """The ``/channels`` of a table: ``["1"]``, ``["R", "G", "B"]`` or the wavelengths in nm."""
    if channels is None:
        return np.array(["1"])
    if channels == "rgb":
        return np.array(list(RGB))
    return np.asarray(channels, dtype=float)


def channel_wavelengths(channels) -> np.ndarray | None:
    """Wavelengths in nm of the channels, or None for the achromatic channel."""
    if channels is None:
        return None
    return np.array(list(RGB.values())) if channels == "rgb" else np.asarray(channels, dtype=float)


def cosine_about(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Directions with density ``cos / pi`` about unit normals ``n``. ``(k, 3) -> (k, 3)``"""
    u1, u2 = rng.random(len(n)), rng.random(len(n))
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    x, y, z = r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u1)
    nx, ny, nz = n[:, 0], n[:, 1], n[:, 2]
    sign = np.copysign(1.0, nz)
    a = -1 / (sign + nz)
    b = nx * ny * a
    t = np.stack([1 + sign * nx * nx * a, sign * b, -sign * nx], -1)
    s = np.stack([b, sign + ny * ny * a, -ny], -1)
    return x[:, None] * t + y[:, None] * s + z[:, None] * n


@dataclass(frozen=True)
class Optics:
    """What a facet does to a ray: mirror or Lambertian scattering, and the power kept per channel."""

    channels: np.ndarray  # (C,) labels, as stored in the table
    fresnel: tuple | None = None  # (C,) Fresnel terms of mirror facets; None: F = 1
    facet: str = "mirror"
    albedo: np.ndarray | None = None  # (C,) of Lambertian facets
    transmission: bool = False  # refraction into a dielectric substrate of index ior
    ior: float | None = None

    def split(self, d: np.ndarray, n: np.ndarray, w: np.ndarray, inside: np.ndarray):
        """Rays at a dielectric interface: a reflected copy of weight ``w F`` and a refracted one of ``w (1 - F)``.

        ``d`` travel directions, ``n`` upward facet normals, ``inside`` which
        rays arrive from the substrate. Copies of zero weight (total
        internal reflection) are dropped. Returns the new directions,
        weights and inside flags, and the index of the hit each came from.
        """
        F = self.reflectance(-dot(d, n))  # one index for every channel: F is the same in each
        up, down = np.flatnonzero(F[:, 0] > 0), np.flatnonzero(F[:, 0] < 1)
        keep = np.concatenate([up, down])
        directions = np.concatenate(
            [
                reflect(d.take(up, axis=0), n.take(up, axis=0)),
                refract(d.take(down, axis=0), n.take(down, axis=0), self.ior, inside.take(down)),
            ]
        )
        weights = np.concatenate([(w * F).take(up, axis=0), (w * (1 - F)).take(down, axis=0)])
        return directions, weights, np.concatenate([inside.take(up), ~inside.take(down)]), keep

    @property
    def weighted(self) -> bool:
        """Whether rays lose power at hits, and so carry weights."""
        return self.fresnel is not None or (self.albedo is not None and bool(np.any(self.albedo != 1)))

    def scatter(self, d: np.ndarray, n: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """New directions of rays travelling along ``d`` that hit facets of normal ``n``, and the power kept.

        ``(k, 3), (k, 3) -> (k, 3), (k, C) or None`` (None: all of it).
        """
        if self.facet == "lambertian":
            kept = None if not self.weighted else np.broadcast_to(self.albedo, (len(d), len(self.albedo)))
            return cosine_about(n, rng), kept
        kept = None if self.fresnel is None else self.reflectance(-dot(d, n))
        return reflect(d, n), kept

    @classmethod
    def from_effects(cls, effects: Mapping) -> Optics:
        """The optics of a validated ``[effects]`` table (see :mod:`gonio.scene`)."""
        channels = effects.get("channels")
        labels = channel_labels(channels)
        kind = effects["fresnel"]
        if effects.get("facet", "mirror") == "lambertian":
            albedo = np.broadcast_to(np.asarray(effects.get("albedo", 1.0), dtype=float), (len(labels),))
            return cls(labels, facet="lambertian", albedo=albedo.copy())
        if kind == "none":
            return cls(labels)
        n, k = _indices(effects, len(labels), channel_wavelengths(channels))
        if kind == "dielectric":
            terms = tuple(Dielectric(float(x)) for x in n)
            if effects.get("transmission"):
                return cls(labels, terms, transmission=True, ior=float(n[0]))
        elif kind == "conductor":
            terms = tuple(Conductor(float(a), float(b)) for a, b in zip(n, k, strict=True))
        else:  # schlick: F0 of the same index at normal incidence
            terms = tuple(Schlick(float(Conductor(float(a), float(b))(1.0))) for a, b in zip(n, k, strict=True))
        return cls(labels, terms)

    def reflectance(self, cos_theta: np.ndarray) -> np.ndarray:
        """Fresnel reflectance per channel at the cosines of incidence on the facets. ``(k,) -> (k, C)``"""
        return np.stack([f(cos_theta) for f in self.fresnel], axis=-1)


def _indices(effects: Mapping, n_channels: int, wavelengths) -> tuple[np.ndarray, np.ndarray]:
    """``(n, k)`` per channel from ``material`` or ``ior`` (number, [n, k], or a list per channel)."""
    if effects.get("material") is not None:
        return material_index(effects["material"], wavelengths)
    ior = effects["ior"]
    if effects["fresnel"] == "conductor":
        pairs = np.asarray(ior, dtype=float).reshape(-1, 2)
    else:
        pairs = np.stack([np.asarray(ior, dtype=float).reshape(-1), np.zeros(np.size(ior))], -1)
    if len(pairs) == 1:
        pairs = np.repeat(pairs, n_channels, axis=0)
    return pairs[:, 0], pairs[:, 1]
