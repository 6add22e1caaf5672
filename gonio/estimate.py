"""The estimator: sums of ray scores, and the two error bars they give.

A table entry is a mean over rays (DESIGN §3): each of the N launched rays
scores its weight w (the power fraction it carries, per channel) in the bin
it leaves through and 0 elsewhere, so ``f_j = (sum of scores / N) / P_j``.
The same sums give two standard errors of that mean:

- **Monte Carlo** (``/stderr``): over independent rays on *this* surface,
  ``sqrt(sum (w - mean)^2) / N`` within each realisation (the spread of
  the 16 scrambles for Sobol rays). The stratification of directions only
  lowers the true error, so it errs on the safe side.
- **Surface** (``/stderr_surface``): as an estimate of the *material*, the
  random process the surface is one sample of, Monte Carlo noise included.
  Rays are grouped by the piece of surface where they first meet it
  (:mod:`gonio.realisations`: spatial blocks of every realisation, a few
  correlation lengths on a side). Pieces that far apart are nearly
  independent samples of the process, and the table's estimate is a ratio
  of their sums, ``f = sum_b S_b / sum_b n_b`` (``S_b``: the scores of the
  ``n_b`` rays that met piece b), so its variance is that of a ratio
  estimator over B clusters of unequal size (Cochran 1977, ch. 6 and
  9A): ``B / (B - 1) sum_b (S_b - f n_b)^2 / N^2``. Every sum that needs
  is additive over rays, pieces and realisations (:class:`Moments`), which
  is what lets a run add realisations one after another and resume.

Pieces are also gathered into :data:`GROUPS` fixed groups, the same for every
incident cell, whose own estimates are stored: the surface error is shared
by neighbouring bins and by all incident cells (a patch whose slopes are
wider than average widens every lobe), and a fit needs that covariance.

References
----------
- Cochran, W. G. (1977). Sampling Techniques, 3rd ed. Wiley. (Ratio
  estimators; cluster sampling with clusters of unequal size.)
- Flyvbjerg, H. and Petersen, H. G. (1989). Error estimates on averages of
  correlated data. J. Chem. Phys. 91, 461. (Batch means: blocks larger than
  the correlation give independent batches.)
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

GROUPS = 16  # fixed groups of pieces whose estimates are stored, for covariances between bins
FATES = ("absorbed", "trapped", "unresolved")  # ends of a ray that no bin records
ORDERS = 3  # scattering orders a BRDF by order keeps apart: 1, 2, and 3 or more
BY_ORDER = tuple(f"brdf_{k}" for k in range(1, ORDERS + 1))  # their quantities in Moments
BTDF_BY_ORDER = tuple(f"btdf_{k}" for k in range(1, ORDERS + 1))  # the same of the transmitted rays


QUANTITIES = (
    "brdf",
    "btdf",
    "reflected",
    "transmitted",
    *FATES,
    "by_bounce",
    "transmitted_by_order",
    *BY_ORDER,
    *BTDF_BY_ORDER,
)
BINNED = ("brdf", "btdf", *BY_ORDER, *BTDF_BY_ORDER)  # the quantities over outgoing bins; the rest are energies


@dataclass
class Moments:
    """Additive sums over rays and pieces: everything the estimates and both error bars need.

    Built from a :class:`gonio.tally.Tally` of one unit (an incident cell on one
    realisation) by :meth:`of`; units add with ``+``. Per quantity (see
    :data:`QUANTITIES`; ``brdf`` and ``btdf`` are over outgoing bins, the
    energy terms over channels, ``by_bounce`` over bounce and channel):
    ``sums`` of the scores, ``squares`` ``sum_b S_b^2`` and ``cross``
    ``sum_b S_b n_b`` over pieces b; ``mc``: ``N^2`` times the Monte Carlo
    variance of the mean, for brdf and btdf. ``n2 = sum_b n_b^2``;
    ``pieces``: pieces that rays met. ``groups`` ``(GROUPS, n_out, C)`` and
    ``group_rays`` ``(GROUPS,)``: the brdf sums and rays of each group.
    """

    rays: int
    segments: int
    seconds: float
    pieces: int
    n2: float
    sums: dict
    squares: dict
    cross: dict
    mc: dict
    groups: np.ndarray
    group_rays: np.ndarray
    order_groups: dict = field(default_factory=dict)  # by order: the groups' sums (GROUPS, n_out, C) of each

    @classmethod
    def of(cls, tally, rays: int, segments: int, first_piece: int = 0, replicates: list | None = None) -> Moments:
        """The moments of one unit's ``tally`` (a :class:`gonio.tally.Tally`) of ``rays`` launched rays.

        ``first_piece``: the index of the tally's piece 0 among all pieces of
        the run (realisation r starts at r x blocks), for the groups.
        ``replicates``: for Sobol rays, the tallies of the independent
        scrambles whose spread is the Monte Carlo error (equal sizes).
        """
        n_b = tally.launched.astype(float)
        per_piece = {"brdf": tally.bins, "reflected": tally.bins.sum(axis=1), "by_bounce": tally.by_bounce}
        per_piece |= tally.fates
        if tally.below is not None:
            per_piece |= {"btdf": tally.below, "transmitted": tally.below.sum(axis=1)}
        binned = {"brdf": (tally.squares, lambda t: t.bins), "btdf": (tally.below_squares, lambda t: t.below)}
        if tally.orders is not None:
            per_piece |= dict(zip(BY_ORDER, tally.orders, strict=True))
            for k, q in enumerate(BY_ORDER):
                binned[q] = (tally.order_squares[k], lambda t, k=k: t.orders[k])
        if tally.below_orders is not None:
            per_piece |= dict(zip(BTDF_BY_ORDER, tally.below_orders, strict=True))
            per_piece["transmitted_by_order"] = tally.below_orders.sum(axis=2).transpose(1, 0, 2)  # (pieces, ORDERS, C)
            for k, q in enumerate(BTDF_BY_ORDER):
                binned[q] = (tally.below_order_squares[k], lambda t, k=k: t.below_orders[k])
        sums = {q: S.sum(axis=0) for q, S in per_piece.items()}
        squares = {q: np.einsum("b...,b...->...", S, S) for q, S in per_piece.items()}
        cross = {q: np.tensordot(n_b, S, axes=1) for q, S in per_piece.items()}
        mc = {}
        for q, (sq, scores) in binned.items():
            if sq is None:
                continue
            if replicates is None:  # rays independent: the within sum of squares, sum (w - mean)^2
                within = np.maximum(sq - sums[q] ** 2 / max(rays, 1), 0.0)
                mc[q] = within * rays / max(rays - 1, 1)
            else:  # the mean of R replicates of n rays: N^2 var(mean) = R var(replicate sums)
                sums_r = np.stack([scores(t).sum(axis=0) for t in replicates])
                mc[q] = len(replicates) * sums_r.var(axis=0, ddof=1)
        group = (first_piece + np.arange(len(n_b))) % GROUPS
        groups = np.zeros((GROUPS, *tally.bins.shape[1:]))
        np.add.at(groups, group, tally.bins)
        order_groups = {}
        if tally.orders is not None:
            for q, scores in zip(BY_ORDER, tally.orders, strict=True):
                order_groups[q] = np.zeros_like(groups)
                np.add.at(order_groups[q], group, scores)
        return cls(
            rays=int(rays),
            segments=int(segments),
            seconds=float(tally.seconds),
            pieces=int(np.count_nonzero(n_b)),
            n2=float(n_b @ n_b),
            sums=sums,
            squares=squares,
            cross=cross,
            mc=mc,
            groups=groups,
            group_rays=np.bincount(group, weights=n_b, minlength=GROUPS),
            order_groups=order_groups,
        )

    def __add__(self, other: Moments) -> Moments:
        def add(a: dict, b: dict) -> dict:
            return {k: a[k] + b[k] for k in a}

        return Moments(
            rays=self.rays + other.rays,
            segments=self.segments + other.segments,
            seconds=self.seconds + other.seconds,
            pieces=self.pieces + other.pieces,
            n2=self.n2 + other.n2,
            sums=add(self.sums, other.sums),
            squares=add(self.squares, other.squares),
            cross=add(self.cross, other.cross),
            mc=add(self.mc, other.mc),
            groups=self.groups + other.groups,
            group_rays=self.group_rays + other.group_rays,
            order_groups=add(self.order_groups, other.order_groups),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """Every number under a path name, in a fixed order."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, dict):
                out |= {f"{f.name}/{k}": np.asarray(v, float) for k, v in sorted(value.items())}
            else:
                out[f.name] = np.asarray(value, float)
        return out

    def vector(self) -> np.ndarray:
        """Every number in one float64 vector (the checkpoint of a run with realisations: one write a unit)."""
        return np.concatenate([a.ravel() for a in self.arrays().values()])

    def from_vector(self, vector: np.ndarray) -> Moments:
        """Moments shaped as these, holding ``vector`` (:meth:`vector`); counts come back exact as integers."""
        values: dict = {}
        at = 0
        for path, array in self.arrays().items():
            part = np.array(vector[at : at + array.size]).reshape(array.shape)
            at += array.size
            name, _, key = path.partition("/")
            if key:
                values.setdefault(name, {})[key] = part
            else:
                values[name] = part[()]
        for name in ("rays", "segments", "pieces"):
            values[name] = int(values[name])
        for name in ("seconds", "n2"):
            values[name] = float(values[name])
        return Moments(**values)

    def estimate(self, P: np.ndarray, surface: str = "pieces") -> Estimates:
        """The estimates of the table and their errors (module docstring); ``P (n_out,)`` projected solid angles.

        ``surface``: ``"pieces"`` for the batch-means surface error,
        ``"exact"`` for a surface that is not random (its surface error is
        its Monte Carlo error), ``"none"`` where too few pieces make it
        unknown (nan).
        """
        N = max(self.rays, 1)
        # A cell no direction above the horizon reaches (P = 0, on the rgl layout) holds 0: no ray lands there.
        inverse_P = np.divide(1.0, P, out=np.zeros(len(P)), where=P > 0)[:, None]

        def surface_sd(q: str) -> np.ndarray:
            B = self.pieces
            if B < 2:
                return np.full_like(self.sums[q], np.nan)
            R = self.sums[q] / N
            spread = self.squares[q] - 2 * R * self.cross[q] + R * R * self.n2
            return np.sqrt(B / (B - 1) * np.maximum(spread, 0.0)) / N

        def pair(q: str):
            value, mc = self.sums[q] / N * inverse_P, np.sqrt(self.mc[q]) / N * inverse_P
            if surface == "exact":
                return value, mc, mc.copy()
            if surface == "none":
                return value, mc, np.full_like(mc, np.nan)
            return value, mc, np.maximum(surface_sd(q) * inverse_P, mc)  # the material's error holds the rays' error

        brdf, stderr, stderr_surface = pair("brdf")
        btdf = pair("btdf") if "btdf" in self.sums else (None, None, None)
        by_order = {}
        if BY_ORDER[0] in self.sums:  # (ORDERS, n_out, C) each
            parts = [pair(q) for q in BY_ORDER]  # (value, mc, surface) of each order
            by_order = {
                name: np.stack([p[k] for p in parts]) for k, name in enumerate(("brdf", "stderr", "stderr_surface"))
            }
        if BTDF_BY_ORDER[0] in self.sums:
            parts = [pair(q) for q in BTDF_BY_ORDER]
            names = ("btdf", "btdf_stderr", "btdf_stderr_surface")
            by_order |= {name: np.stack([p[k] for p in parts]) for k, name in enumerate(names)}
        terms = [q for q in QUANTITIES if q in self.sums and q not in BINNED]
        energy = {q: self.sums[q] / N for q in terms}
        if surface == "pieces":
            energy_surface = {q: surface_sd(q) for q in terms}
        else:
            energy_surface = {q: np.full_like(energy[q], np.nan) for q in terms}
        with np.errstate(invalid="ignore", divide="ignore"):
            batches = self.groups / self.group_rays[:, None, None] * inverse_P[None]
            if by_order:  # (GROUPS, ORDERS, n_out, C)
                each = [self.order_groups[q] / self.group_rays[:, None, None] * inverse_P[None] for q in BY_ORDER]
                by_order["batches"] = np.nan_to_num(np.stack(each, 1), nan=0.0)
        return Estimates(
            brdf=brdf,
            stderr=stderr,
            stderr_surface=stderr_surface,
            btdf=btdf[0],
            btdf_stderr=btdf[1],
            btdf_stderr_surface=btdf[2],
            energy=energy,
            energy_stderr_surface=energy_surface,
            batches=np.nan_to_num(batches, nan=0.0),
            batch_rays=self.group_rays.copy(),
            by_order=by_order,
        )


@dataclass
class Estimates:
    """One incident cell's table entries: ``(n_out, C)`` arrays, energy terms ``(C,)`` (``by_bounce`` ``(M, C)``).

    ``batches`` ``(GROUPS, n_out, C)``: the estimate of f from each group of
    pieces alone, and ``batch_rays`` ``(GROUPS,)`` the rays that met them.
    ``by_order``: when asked for, ``brdf``, ``stderr`` and ``stderr_surface``
    of the rays that left after 1, 2 and >= 3 bounces, ``(ORDERS, n_out, C)``
    each (they add up to the total), and their ``batches``
    ``(GROUPS, ORDERS, n_out, C)``.
    """

    brdf: np.ndarray
    stderr: np.ndarray
    stderr_surface: np.ndarray
    energy: dict
    energy_stderr_surface: dict
    batches: np.ndarray
    batch_rays: np.ndarray
    btdf: np.ndarray | None = None
    btdf_stderr: np.ndarray | None = None
    btdf_stderr_surface: np.ndarray | None = None
    by_order: dict = field(default_factory=dict)


def lobe_bins(brdf: np.ndarray, P: np.ndarray, mass: float = 0.9) -> np.ndarray:
    """The bins that hold ``mass`` of each cell's reflected energy, taken in order of decreasing ``f_ij P_j``.

    ``(n_in, n_out, C) -> (n_in, n_out, C) bool``; ``P (n_out,)`` or ``(n_in, n_out)``.
    """
    P = np.asarray(P)
    energy = brdf * (P if P.ndim == 2 else P[None])[:, :, None]
    order = np.argsort(-energy, axis=1)
    e = np.take_along_axis(energy, order, axis=1)
    total = e.sum(axis=1, keepdims=True)
    before = np.cumsum(e, axis=1) - e  # energy in the bins ranked above
    inside = np.zeros_like(brdf, bool)
    np.put_along_axis(inside, order, (before < mass * total) & (e > 0), axis=1)
    return inside


def relative_error(brdf: np.ndarray, stderr: np.ndarray, P: np.ndarray, mass: float = 0.9) -> np.ndarray:
    """Largest relative stderr among the bins that hold ``mass`` of each cell's reflected energy (:func:`lobe_bins`).

    ``(n_in, n_out, C) -> (n_in, C)``; ``P (n_out,)``, or ``(n_in, n_out)``
    where each incident cell has cells of its own (the rgl layout); nan
    where nothing was reflected.
    """
    rel = np.divide(stderr, brdf, out=np.full_like(brdf, np.nan), where=brdf > 0)
    out = np.where(lobe_bins(brdf, P, mass), rel, -np.inf).max(axis=1)
    return np.where(np.isfinite(out), out, np.nan)
