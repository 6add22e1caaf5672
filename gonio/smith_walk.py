"""The random walk on the Smith microsurface: the multiple-scattering microfacet BRDF of Heitz et al. (2016).

Heitz, Hanika, d'Eon and Dachsbacher (2016) treat the Smith microsurface as
a medium a ray walks through. A ray over the surface meets it at a random
height, drawn from the masking function (the probability that a ray at
height h travelling along w is not yet stopped is ``C1(h)^Lambda(w)``, an
upward ray escaping with that probability); there it reflects on a normal
drawn from the distribution of visible normals ``D_wi``, and walks on until
it escapes. The first bounce is the height-correlated Smith BRDF; the later
ones are the light a single-scattering model loses. The BRDF does not depend
on the heights' distribution (Heitz et al. 2016, §3); heights here are
uniform on [-1, 1], ``C1(h) = (1 + h) / 2``.

Both of the paper's estimators, unbiased and stochastic, so each value has
an error bar of its own:

- :meth:`SmithWalk.eval`: next-event estimation, ``f(wi, wo) cos(theta_o)``
  split by scattering order;
- :meth:`SmithWalk.scatter`: walks from ``wi`` to where they escape, the
  gonioreflectometer of the Smith microsurface; :func:`walk_table` bins them
  on gonio's cells.

Directions are ``(n, 3)`` unit arrays in the local frame; ``wi`` and ``wo``
point away from the surface, a walk's ``w`` where the ray travels. Facets
reflect everything (F = 1), or by a Fresnel term of the local cosine (one
per channel: the paths are the same in each, the weights not), or bound a
dielectric that walks enter and leave (§6 of the paper: reflect with
probability F, refract otherwise; inside, the microsurface is seen from
below, heights and directions negated).

References
----------
- Heitz, E., Hanika, J., d'Eon, E. and Dachsbacher, C. (2016).
  Multiple-scattering microfacet BSDFs with the Smith model. ACM TOG 35(4).
- Heitz, E. (2014). Understanding the masking-shadowing function in
  microfacet-based BRDFs. JCGT 3(2). (Lambda below the horizon,
  ``Lambda(-w) = -1 - Lambda(w)``; visible normals by stretching.)
- Heitz, E. (2018). Sampling the GGX distribution of visible normals. JCGT 7(4).
- Walter, B., Marschner, S. R., Li, H. and Torrance, K. E. (2007). Microfacet
  models for refraction through rough surfaces. EGSR. (The Jacobian of
  refraction, eq. 17.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from .errors import GonioError, positive
from .estimate import ORDERS  # the orders a result keeps apart: 1, 2 and 3 or more
from .fresnel import Dielectric, refract
from .microfacet import GGX, Beckmann
from .vec import unit

ESCAPED = np.inf  # the height of a ray that left the microsurface
STRAIGHT = 0.9999  # |w_z| beyond which a walk goes straight up or down (the paper's threshold)


def lambda_full(distribution, w: np.ndarray) -> np.ndarray:
    """Smith Lambda over the whole sphere: the distribution's above the horizon, ``-1 - Lambda(-w)`` below."""
    up = w[..., 2] > 0
    above = distribution.Lambda(np.where(up[..., None], w, -w))
    return np.where(up, above, -1.0 - above)


def C1(h: np.ndarray) -> np.ndarray:
    """The heights' distribution function: uniform on [-1, 1]."""
    return np.clip(0.5 * (h + 1.0), 0.0, 1.0)


def G1(distribution, w: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The probability that a ray at height ``h`` along ``w`` escapes: ``C1(h)^Lambda(w)`` upward, 0 downward."""
    z = w[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        g = C1(h) ** lambda_full(distribution, w)
    return np.where(z >= STRAIGHT, 1.0, np.where(z > 0, g, 0.0))


def sample_height(distribution, w: np.ndarray, h: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Where a ray at ``h`` along ``w`` next meets the microsurface (:data:`ESCAPED` if it leaves), from ``u``.

    A ray not stopped up to height h' has probability ``(C1(h') / C1(h))^Lambda(w)``
    (Heitz et al. 2016, eq. 18), inverted at ``1 - u``.
    """
    z = w[..., 2]
    lam = lambda_full(distribution, w)
    c = C1(h)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        met = 2.0 * np.clip(c / (1.0 - u) ** (1.0 / lam), 0.0, 1.0) - 1.0
        escapes = (z >= STRAIGHT) | ((z > 0) & (u > 1.0 - c**lam))
    met = np.where(z <= -STRAIGHT, 2.0 * (u * c) - 1.0, np.where(np.abs(z) < 1e-4, h, met))
    return np.where(escapes, ESCAPED, met)


def sample_visible(distribution, wi: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Normals with density ``D_wi(wm) = <wi.wm> D(wm) / ((1 + Lambda(wi)) cos theta_i)``, ``wi`` up or down.

    By stretching (Heitz 2014, §5): ``wi`` to the configuration of roughness
    1, the visible slopes sampled there, turned to ``wi``'s azimuth and
    stretched back. Beckmann's slope along the plane of incidence is drawn
    from its exact distribution, across it from the Gaussian; GGX's visible
    normals by Heitz (2018).
    """
    c, s = np.cos(distribution.rotation), np.sin(distribution.rotation)
    au, av = distribution.alpha_x, distribution.alpha_y
    x, y, z = wi[..., 0], wi[..., 1], wi[..., 2]
    iu, iv = c * x + s * y, -s * x + c * y  # along the distribution's axes
    stretched = unit(np.stack([au * iu, av * iv, z], -1))
    if isinstance(distribution, GGX):
        n = _ggx_visible(stretched, rng.random((len(wi), 2)))
        su, sv, nz = au * n[..., 0], av * n[..., 1], np.maximum(n[..., 2], 1e-12)
        m = unit(np.stack([su, sv, nz], -1))
        mu, mv, mz = m[..., 0], m[..., 1], m[..., 2]
    elif isinstance(distribution, Beckmann):
        sx, sy = _beckmann_visible_slopes(stretched, rng)
        mu, mv, mz = unit(np.stack([-au * sx, -av * sy, np.ones_like(sx)], -1)).T
    else:
        raise GonioError(f"the Smith random walk takes Beckmann or GGX, not {type(distribution).__name__}")
    return np.stack([c * mu - s * mv, s * mu + c * mv, mz], -1)


def _ggx_visible(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Visible normals of GGX of roughness 1 for the unit view ``v``: the hemisphere seen from v (Heitz 2018)."""
    lensq = v[..., 0] ** 2 + v[..., 1] ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(lensq > 0, 1.0 / np.sqrt(lensq), 0.0)
    t1 = np.stack([np.where(lensq > 0, -v[..., 1] * inv, 1.0), v[..., 0] * inv, np.zeros_like(inv)], -1)
    t2 = np.cross(v, t1)
    r, phi = np.sqrt(u[..., 0]), 2 * np.pi * u[..., 1]
    p1, p2 = r * np.cos(phi), r * np.sin(phi)
    blend = 0.5 * (1.0 + v[..., 2])
    p2 = (1.0 - blend) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0)) + blend * p2
    p3 = np.sqrt(np.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    return p1[..., None] * t1 + p2[..., None] * t2 + p3[..., None] * v


def _beckmann_visible_slopes(v: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Visible slopes of Beckmann of roughness 1 seen from the unit ``v``, in the frame of v's azimuth turned back.

    Along the plane of incidence the density is ``(cos t - x sin t)^+ exp(-x^2)``
    (t: v's polar angle, x < cot t), whose distribution function is
    ``cos t (1 + erf x) / 2 + sin t exp(-x^2) / (2 sqrt(pi))``: inverted by
    bisection, or, far below the horizon (cot t < -1, where it underflows),
    drawn as ``x = cot t - g`` with g from ``g exp(-2 |cot t| g)`` accepted
    with probability ``exp(-g^2)``. Across it the slope is Gaussian,
    ``exp(-y^2) / sqrt(pi)``.
    """
    sin_t = np.sqrt(np.maximum(1.0 - v[..., 2] ** 2, 0.0))
    cos_t = v[..., 2]
    with np.errstate(divide="ignore"):
        a = np.where(sin_t > 0, cos_t / sin_t, np.inf)  # cot t: the steepest visible slope
    x = np.empty_like(a)
    far = a < -1.0
    near = ~far
    if near.any():
        cn, sn, an, un = cos_t[near], sin_t[near], a[near], rng.random(int(near.sum()))

        def F(t):
            return cn * 0.5 * (1.0 + erf(t)) + sn * np.exp(-t * t) / (2 * np.sqrt(np.pi))

        target = un * F(np.minimum(an, 30.0))
        lo, hi = np.full_like(an, -30.0), np.minimum(an, 30.0)
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            below = F(mid) < target
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        x[near] = 0.5 * (lo + hi)
    if far.any():
        k = 2.0 * np.abs(a[far])
        g = np.empty_like(k)
        todo = np.ones(k.shape, bool)
        while todo.any():
            trial = rng.gamma(2.0, 1.0 / k[todo])
            keep = rng.random(trial.shape) < np.exp(-trial * trial)
            idx = np.flatnonzero(todo)[keep]
            g[idx] = trial[keep]
            todo[idx] = False
        x[far] = a[far] - g
    y = rng.standard_normal(x.shape) / np.sqrt(2.0)
    phi = np.arctan2(v[..., 1], v[..., 0])
    cp, sp = np.cos(phi), np.sin(phi)
    return cp * x - sp * y, sp * x + cp * y


def D_visible(distribution, wi: np.ndarray, wm: np.ndarray) -> np.ndarray:
    """``<wi.wm> D(wm) / ((1 + Lambda(wi)) cos theta_i)``: the density of the normals a ray from ``wi`` meets."""
    area = (1.0 + lambda_full(distribution, wi)) * wi[..., 2]
    cos = np.maximum(np.sum(wi * wm, -1), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(area > 0, cos * distribution.D(wm) / area, 0.0)


def phase(distribution, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The microsurface's phase function of mirror facets: ``D_wi(wh) / (4 wi.wh)``, wh the half vector (1/sr)."""
    wh = unit(wi + wo)
    cos = np.sum(wi * wh, -1)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = D_visible(distribution, wi, wh) / (4.0 * cos)
    return np.where((wh[..., 2] > 0) & (cos > 0), p, 0.0)


def transmission_phase(distribution, wi: np.ndarray, wo: np.ndarray, eta: float | np.ndarray) -> np.ndarray:
    """The phase function of refraction, per unit of F-free weight: ``D_wi(wh) |wo.wh| eta^2 / (wi.wh + eta wo.wh)^2``.

    ``wi`` above, ``wo`` below; ``eta``: the index below over the index above;
    ``wh = -(wi + eta wo)``, turned up, the one normal that refracts wi into
    wo, and the fraction the Jacobian of refraction (Walter et al. 2007, eq.
    17). Times ``1 - F(wi.wh)`` it is the share of a walk that a bounce sends
    into ``wo`` (1/sr). Returns it ``(n,)`` and ``wh`` ``(n, 3)``.
    """
    wh = -(wi + np.asarray(eta)[..., None] * wo)
    wh = unit(wh * np.where(wh[..., 2] < 0, -1.0, 1.0)[..., None])
    ci, co = np.sum(wi * wh, -1), np.sum(wo * wh, -1)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = D_visible(distribution, wi, wh) * np.abs(co) * eta * eta / (ci + eta * co) ** 2
    return np.where((ci > 0) & (co < 0), np.nan_to_num(p), 0.0), wh


@dataclass(frozen=True)
class SmithWalk:
    """The multiple-scattering BSDF of a Smith microsurface of smooth facets, by random walks.

    ``distribution``: :class:`gonio.microfacet.Beckmann` or :class:`GGX`
    (anisotropic and turned as they allow). ``fresnel``: the facets'
    reflectance at the local cosine (:class:`gonio.fresnel.Conductor`, ...),
    a tuple of them (one per channel: a walk's weights are per channel, its
    path the same in each), or None for F = 1; each bounce keeps that share
    of a walk's weight. ``transmission``: the facets bound a dielectric
    (``fresnel`` a :class:`gonio.fresnel.Dielectric`) that walks enter and
    leave: at each bounce a walk reflects with probability F and refracts
    otherwise (Heitz et al. 2016, §6), so weights stay 1; inside, it walks
    on the microsurface seen from below (heights and directions negated),
    and escapes downward into the dielectric. ``max_order``: a walk still on
    the surface after this many bounces stops there (counted, never hidden).

    Values are per channel: :meth:`eval` ``(n, ORDERS, C)``, weights ``(n, C)``.
    """

    distribution: Beckmann | GGX
    fresnel: object = None
    transmission: bool = False
    max_order: int = 256
    walks: int = 200_000  # per incident cell, for cell_averages
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.distribution, (Beckmann, GGX)):
            raise GonioError(f"the Smith random walk takes Beckmann or GGX, not {type(self.distribution).__name__}")
        positive(self.max_order, "max_order")
        if self.transmission and not isinstance(self.fresnel, Dielectric):
            raise GonioError(f"transmission needs fresnel = Dielectric(ior), one index; got {self.fresnel!r}")

    @property
    def terms(self) -> tuple:
        """The Fresnel term of each channel (empty for F = 1)."""
        if self.fresnel is None:
            return ()
        return tuple(self.fresnel) if isinstance(self.fresnel, (tuple, list)) else (self.fresnel,)

    @property
    def channels(self) -> int:
        return max(len(self.terms), 1)

    def _F(self, cos: np.ndarray) -> np.ndarray:
        """The facets' reflectance per channel at signed cosines (negative: from inside). ``(k,) -> (k, C)``"""
        if not self.terms:
            return np.ones((len(cos), 1))
        return np.stack([f(cos) for f in self.terms], -1)

    def eval(self, wi: np.ndarray, wo: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One walk per row: its estimate of ``f(wi, wo) |cos(theta_o)|`` by order, ``(n, 3) x2 -> (n, ORDERS, C)``.

        Next-event estimation (Heitz et al. 2016, §5): at every bounce the
        phase function toward ``wo`` times the chance of escaping to it from
        that height. Columns: order 1, 2 and >= 3; their sum is the total.
        With transmission ``wo`` below the surface is a direction in the
        dielectric, and the value is the BTDF's (Walter et al. 2007, with its
        eta^2): ``f |cos(theta_o)|`` over the lower hemisphere integrates to
        the transmitted fraction. The mean over walks is unbiased; its error
        is their spread.
        """
        d = self.distribution
        wi, wo = unit(np.asarray(wi, float)), unit(np.asarray(wo, float))
        out = np.zeros((len(wi), ORDERS, self.channels))
        w, h, weight = -wi, np.ones(len(wi)), np.ones((len(wi), self.channels))
        side, rows = np.ones(len(wi)), np.arange(len(wi))  # side: +1 above the microsurface, -1 inside
        for order in range(1, self.max_order + 1):
            h = side * sample_height(d, side[:, None] * w, side * h, rng.random(len(rows)))
            on = np.abs(h) != ESCAPED
            if not on.any():
                break
            rows, w, h, weight, side = rows[on], w[on], h[on], weight[on], side[on]
            wi_f, wo_f, h_f = -side[:, None] * w, side[:, None] * wo[rows], side * h  # the walk's own side up
            wh = unit(wi_f + wo_f)
            seen = (phase(d, wi_f, wo_f) * G1(d, wo_f, h_f))[:, None] * weight
            if self.terms:  # the facet that sends the ray to wo: its normal is the half vector
                seen = seen * self._F(side * np.sum(wi_f * wh, -1))
            if self.transmission:  # or through the facet into the other side
                eta = np.where(side > 0, self.fresnel.ior, 1.0 / self.fresnel.ior)
                p, wt = transmission_phase(d, wi_f, wo_f, eta)
                through = p * G1(d, -wo_f, -h_f) * (1.0 - self._F(side * np.sum(wi_f * wt, -1))[:, 0])
                seen = seen + through[:, None]
            np.add.at(out, (rows, min(order, ORDERS) - 1), np.nan_to_num(seen))
            w, weight, side = self._bounce(w, weight, side, rng)
        return out

    def _bounce(self, w: np.ndarray, weight: np.ndarray, side: np.ndarray, rng) -> tuple:
        """Walks along ``w`` scattered at visible normals: new directions, weights and sides."""
        w_f = side[:, None] * w  # on the walk's own side, the microsurface below it
        wm = sample_visible(self.distribution, -w_f, rng)
        if not self.terms:
            return side[:, None] * _reflect(w_f, wm), weight, side
        F = self._F(side * np.sum(-w_f * wm, -1))
        if not self.transmission:
            return side[:, None] * _reflect(w_f, wm), weight * F, side
        through = rng.random(len(w)) >= F[:, 0]
        out = _reflect(w_f, wm)
        if through.any():
            out[through] = refract(w_f[through], wm[through], self.fresnel.ior, side[through] < 0)
        return side[:, None] * out, weight, np.where(through, -side, side)

    def cell_averages(
        self, incident, outgoing, order: int | None = None, channel: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cell averages of order ``order`` (1, 2, 3 for >= 3; None: all) and their errors, ``(n_in, n_out)`` each.

        :func:`walk_table` with :attr:`walks` walks per incident cell from
        :attr:`seed`: how :func:`gonio.compare.compare` sets a table against
        the walk. ``channel``: the walk's channel of that index (a walk of
        one channel, F = 1 or one Fresnel term, is the same in every channel).
        """
        if not 0 <= channel < self.channels and self.channels > 1:
            raise GonioError(f"channel {channel}: the walk has channels 0 to {self.channels - 1}")
        k = ORDERS if order is None else order - 1
        t = walk_table(self, incident, outgoing, self.walks, np.random.default_rng(self.seed))
        c = 0 if self.channels == 1 else channel
        return t["brdf"][..., k, c], t["stderr"][..., k, c]

    def scatter(self, wi: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Walk a ray in from each ``wi`` to its escape: directions ``(n, 3)``, orders ``(n,)``, weights ``(n, C)``.

        A direction below the surface (transmission only) is one into the
        dielectric. Order 0 means still on the surface after
        :attr:`max_order` bounces (its direction is nan); a weight is the
        product of the facets' reflectances along the walk (1 with F = 1 and
        with transmission).
        """
        d = self.distribution
        wi = unit(np.asarray(wi, float))
        escaped = np.full(wi.shape, np.nan)
        orders, weights = np.zeros(len(wi), np.int64), np.zeros((len(wi), self.channels))
        w, h, rows = -wi, np.ones(len(wi)), np.arange(len(wi))
        weight, side = np.ones((len(wi), self.channels)), np.ones(len(wi))
        for order in range(1, self.max_order + 2):
            h = side * sample_height(d, side[:, None] * w, side * h, rng.random(len(rows)))
            out = np.abs(h) == ESCAPED
            escaped[rows[out]], orders[rows[out]], weights[rows[out]] = w[out], order - 1, weight[out]
            keep = ~out
            rows, w, h, weight, side = rows[keep], w[keep], h[keep], weight[keep], side[keep]
            if len(rows) == 0 or order > self.max_order:
                break
            w, weight, side = self._bounce(w, weight, side, rng)
        return escaped, orders, weights


def _reflect(w: np.ndarray, wm: np.ndarray) -> np.ndarray:
    """``w`` mirrored at facets of normal ``wm``: ``w - 2 (w.wm) wm``."""
    return unit(w - 2.0 * np.sum(w * wm, -1)[:, None] * wm)


def walk_table(walk: SmithWalk, incident, outgoing, walks: int, rng: np.random.Generator) -> dict:
    """The Smith microsurface measured on gonio's cells: cell averages by order, with Monte Carlo errors.

    For incident cell i, ``walks`` directions drawn in the cell as gonio's
    rays are (:meth:`gonio.binning.Partition.sample`) walk to their escape;
    ``f_ij = (weight escaped into j) / (walks P_j)``, as gonio's tables. Returns
    ``brdf`` and ``stderr`` ``(n_in, n_out, ORDERS + 1, C)`` (orders 1, 2,
    >= 3, all), ``energy`` ``(n_in, ORDERS + 1, C)`` and ``energy_stderr``,
    and ``trapped (n_in,)``, the share still on the surface after max_order.
    With transmission also ``btdf``, ``btdf_stderr`` on the cells mirrored
    below the surface (as a table's ``/btdf``), ``transmitted`` and
    ``transmitted_stderr``.
    """
    P = outgoing.projected_solid_angle
    n_in, n_out, C = incident.n, outgoing.n, walk.channels
    sides = ("brdf", "btdf") if walk.transmission else ("brdf",)
    sums = {s: np.zeros((n_in, n_out, ORDERS + 1, C)) for s in sides}
    squares = {s: np.zeros((n_in, n_out, ORDERS + 1, C)) for s in sides}
    energy = {s: np.zeros((n_in, ORDERS + 1, C)) for s in sides}
    energy_squares = {s: np.zeros((n_in, ORDERS + 1, C)) for s in sides}
    trapped = np.zeros(n_in)
    for i in range(n_in):
        wo, order, weight = walk.scatter(incident.sample(i, walks, rng), rng)
        for s, leaving in zip(sides, (wo[:, 2] > 0, wo[:, 2] < 0), strict=False):
            out = (order > 0) & leaving
            cells = outgoing.cell_of(wo[out] * np.array([1.0, 1.0, 1.0 if s == "brdf" else -1.0]))
            k, w = np.minimum(order[out], ORDERS) - 1, weight[out]
            for kk in (k, np.full_like(k, ORDERS)):  # each order, then all of them
                np.add.at(sums[s][i], (cells, kk), w)
                np.add.at(squares[s][i], (cells, kk), w * w)
                np.add.at(energy[s][i], kk, w)
                np.add.at(energy_squares[s][i], kk, w * w)
        trapped[i] = np.mean(order == 0)
    result = {"trapped": trapped}
    for s, e in zip(sides, ("energy", "transmitted"), strict=False):
        with np.errstate(divide="ignore", invalid="ignore"):  # the mean over walks and its error, each walk one score
            mean = sums[s] / walks
            spread = np.sqrt(np.maximum(squares[s] / walks - mean**2, 0.0) / walks)
            e_mean = energy[s] / walks
            e_spread = np.sqrt(np.maximum(energy_squares[s] / walks - e_mean**2, 0.0) / walks)
        result |= {
            s: mean / P[None, :, None, None],
            f"{s}_stderr" if s == "btdf" else "stderr": spread / P[None, :, None, None],
            e: e_mean,
            f"{e}_stderr": e_spread,
        }
    return result
