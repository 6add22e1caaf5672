"""Fresnel reflectance of a smooth interface, unpolarised light, and Snell's law (:func:`refract`).

Each Fresnel term is a small value type called with ``cos_theta``, the
cosine between the incoming direction and the facet normal, ``(...)`` ->
``(...)`` in [0, 1]. A negative cosine means light arriving from the inside
of a dielectric (the index is inverted). ``None`` in place of a Fresnel
term means F = 1 everywhere.

References
----------
- Born, M. and Wolf, E. (1999). Principles of Optics, 7th ed., §1.5
  (the Fresnel equations).
- Cook, R. L. and Torrance, K. E. (1982). A reflectance model for computer
  graphics. ACM TOG 1(1). (The form in ``g`` and ``c``, exact and stable at
  normal incidence.)
- Schlick, C. (1994). An inexpensive BRDF model for physically-based
  rendering. Computer Graphics Forum 13(3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import GonioError, non_negative, positive


def _cosine(cos_theta) -> np.ndarray:
    return np.clip(np.asarray(cos_theta, dtype=float), -1.0, 1.0)


@dataclass(frozen=True)
class Schlick:
    """Schlick's approximation ``F0 + (1 - F0) (1 - cos)^5``; ``F0`` is the reflectance at normal incidence."""

    f0: float

    def __post_init__(self):
        if non_negative(self.f0, "Schlick f0") > 1:
            raise GonioError(f"Schlick f0 = {self.f0!r}: must be a reflectance in [0, 1]")

    @classmethod
    def from_ior(cls, ior: float) -> Schlick:
        """``F0 = ((n - 1) / (n + 1))^2`` of a dielectric of index ``ior``."""
        return cls(((ior - 1) / (ior + 1)) ** 2)

    def __call__(self, cos_theta) -> np.ndarray:
        c = np.abs(_cosine(cos_theta))
        return self.f0 + (1 - self.f0) * (1 - c) ** 5


@dataclass(frozen=True)
class Dielectric:
    """Exact unpolarised reflectance of a dielectric of relative index ``ior`` (inside / outside).

    ``F = (g - c)^2 / (2 (g + c)^2) (1 + ((c (g + c) - 1) / (c (g - c) + 1))^2)``,
    ``g^2 = ior^2 - 1 + c^2`` (Cook & Torrance 1982): finite at c = 1 (where
    it is ``((n - 1) / (n + 1))^2``) and 1 at grazing. When ``g^2 < 0`` the
    light is totally internally reflected and F = 1.
    """

    ior: float

    def __post_init__(self):
        positive(self.ior, "Dielectric ior")

    def __call__(self, cos_theta) -> np.ndarray:
        c = _cosine(cos_theta)
        eta = np.where(c < 0, 1 / self.ior, self.ior)
        c = np.abs(c)
        g2 = eta * eta - 1 + c * c
        g = np.sqrt(np.maximum(g2, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (g - c) / (g + c)
            b = (c * (g + c) - 1) / (c * (g - c) + 1)
            f = 0.5 * a * a * (1 + b * b)
        # 0 / 0 only for ior = 1 at grazing, where there is no interface to reflect.
        return np.where(g2 < 0, 1.0, np.nan_to_num(f, nan=1.0 if self.ior != 1 else 0.0))


@dataclass(frozen=True)
class Conductor:
    """Exact unpolarised reflectance of a conductor of complex index ``n + i k``.

    In real arithmetic (Born & Wolf §13.2; Cook & Torrance 1982, appendix),
    with ``c = cos theta``, ``s^2 = 1 - c^2`` and ``eta cos(theta_t) = a + i b``:

        a^2 + b^2 = sqrt((n^2 - k^2 - s^2)^2 + 4 n^2 k^2),  a^2 = (a^2 + b^2 + n^2 - k^2 - s^2) / 2,
        R_s = (a^2 + b^2 - 2 a c + c^2) / (a^2 + b^2 + 2 a c + c^2),
        R_p = R_s ((a^2 + b^2) c^2 - 2 a c s^2 + s^4) / ((a^2 + b^2) c^2 + 2 a c s^2 + s^4),
        F = (R_s + R_p) / 2,

    the p factor written without tan theta so that it is finite at normal
    incidence and 1 at grazing. Real square roots and divisions only: half
    the time of the complex amplitudes, which counts when every ray carries
    tens of spectral channels. With k = 0 it is :class:`Dielectric`.
    """

    n: float
    k: float = 0.0

    def __post_init__(self):
        positive(self.n, "Conductor n")
        non_negative(self.k, "Conductor k")

    def __call__(self, cos_theta) -> np.ndarray:
        c = np.abs(_cosine(cos_theta))
        c2 = c * c
        s2 = 1 - c2
        n2, k2 = self.n * self.n, self.k * self.k
        t = n2 - k2 - s2
        ab2 = np.sqrt(t * t + 4 * n2 * k2)  # a^2 + b^2 = |eta cos(theta_t)|^2
        two_ac = 2 * np.sqrt(np.maximum(0.5 * (ab2 + t), 0.0)) * c
        with np.errstate(divide="ignore", invalid="ignore"):
            rs = (ab2 - two_ac + c2) / (ab2 + two_ac + c2)
            q, r = ab2 * c2 + s2 * s2, two_ac * s2
            f = 0.5 * rs * (1 + (q - r) / (q + r))
        # 0 / 0 only for n = 1, k = 0 at grazing: no interface, nothing reflected (as for Dielectric(1)).
        return np.nan_to_num(f, nan=0.0 if (self.n, self.k) == (1.0, 0.0) else 1.0)


def refract(d: np.ndarray, n: np.ndarray, ior: float, inside: np.ndarray) -> np.ndarray:
    """Snell's law: travel directions ``d`` through facets of upward normal ``n``. ``(k, 3) -> (k, 3)``

    From outside into a medium of index ``ior`` (or out of it where
    ``inside``): ``t = eta d + (eta c - sqrt(1 - eta^2 (1 - c^2))) m``, with
    ``m`` the normal facing the incoming ray, ``c = -d.m`` and ``eta`` the
    ratio of the indices (Born & Wolf §1.5). Only for rays that are not
    totally reflected (the root is clipped at 0 for the others).
    """
    eta = np.where(inside, ior, 1.0 / ior)
    c = -np.sum(d * n, -1)
    m = np.where((c < 0)[:, None], -n, n)
    c = np.abs(c)
    root = np.sqrt(np.maximum(1 - eta * eta * (1 - c * c), 0.0))
    t = eta[:, None] * d + (eta * c - root)[:, None] * m
    return t / np.sqrt(np.sum(t * t, -1))[:, None]
