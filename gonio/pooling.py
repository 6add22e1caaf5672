"""The symmetries of the material: each f_ij estimated from every image of the pair (i, j).

One patch of surface has no symmetry, but the random process it is drawn
from may: an isotropic Gaussian or fBm process is unchanged by turns about z
and by mirror images, an anisotropic one (or brushed grooves) by the mirrors
of its axes and by the half turn (a stationary Gaussian field and its point
reflection have the same covariance), V-grooves and sinusoids by the mirrors
that carry their profiles onto translates of themselves; and every passive
surface obeys Helmholtz reciprocity, f(wi, wo) = f(wo, wi). A symmetry g of
the material gives f(g wi, g wo) = f(wi, wo), so where g carries cells onto
cells (the 8 maps of the Shirley-Chiu square; turns by whole cells and mirrors
of the uniform and Klems rings; collimated directions onto directions;
(i, j) -> (j, i) when both sides have the same cells), the table entry of
every image (g i, g j) estimates the same f_ij, and their ray-weighted mean
estimates it better:

    f_ij = sum_g S[g i, g j] / sum_g n[g i]

(S: the scores, n: the rays of an incident cell; with a half table of pairs
on a mirror, an image may repeat and then counts as often as it appears.)
Only the surface's own [surface] keys decide what is pooled: a height file or
an image has no known process and is never pooled (reciprocity included, so
that what is traced on one file stays that file's); neither is the rgl layout
(its lobes are already folded where the format allows).

The errors. The Monte Carlo error of the mean of the images is that of a sum
of independent incident cells (an image that repeats counts with its
multiplicity squared; the small negative covariance between two bins of one
incident cell is left out, which errs on the safe side). The images of one
patch are *not* independent pieces of surface: a patch whose slopes are wider
than average widens every image of the lobe alike. So the surface error of the
pooled estimate is taken from the :data:`gonio.estimate.GROUPS` fixed groups
of independent pieces, the same for every incident cell: each group's pooled
estimate is formed as the table's is, and their spread (the ratio estimator
over the groups, Cochran 1977, 6.9) is the error, whatever the correlation
between images. The energy terms, pooled over the images of the incident cell,
keep the mean of the images' surface errors, the bound for images that are
fully correlated.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .binning import Partition

# The 8 maps of the square on (x, y), z unchanged: name -> 2 x 2 matrix.
D4 = {
    "identity": ((1, 0), (0, 1)),
    "turn_90": ((0, -1), (1, 0)),
    "turn_180": ((-1, 0), (0, -1)),
    "turn_270": ((0, 1), (-1, 0)),
    "mirror_x": ((-1, 0), (0, 1)),  # x -> -x
    "mirror_y": ((1, 0), (0, -1)),  # y -> -y
    "mirror_diagonal": ((0, 1), (1, 0)),  # x <-> y
    "mirror_antidiagonal": ((0, -1), (-1, 0)),  # x -> -y, y -> -x
}
_AXIS_MIRRORS = {0: ("mirror_y",), 90: ("mirror_x",), 45: ("mirror_diagonal",), 135: ("mirror_antidiagonal",)}
RECIPROCITY = "reciprocity"
POOLED_SCHEMES = ("shirley-chiu", "uniform", "klems")  # cells with extent (incident directions apart)


def process_symmetries(surface: Mapping) -> tuple[str, ...]:
    """The maps of :data:`D4` that the scene's surface process is unchanged by, ``identity`` first.

    ``surface``: a resolved [surface] table. Measured surfaces (``image``,
    ``file``) have none but the identity.
    """
    g = surface["generator"]
    if g == "flat":
        return tuple(D4)
    if g in ("gaussian", "fbm", "brushed"):
        isotropic = g == "fbm" or (
            g == "gaussian" and _equal(surface.get("alpha")) and _equal(surface.get("correlation_length"))
        )
        if isotropic:
            return tuple(D4)
        # the mirrors of the axes (at the rotation and 90 degrees on) where they are maps of the square
        rotation = float(surface.get("rotation", 0.0)) % 180.0
        mirrors = []
        for axis in (rotation, (rotation + 90.0) % 180.0):
            mirrors += _AXIS_MIRRORS.get(round(axis) % 180, ()) if abs(axis - round(axis)) < 1e-9 else ()
        return ("identity", "turn_180", *sorted(set(mirrors)))
    if g == "v_grooves":
        along_x = surface.get("orientation", "x") == "x"
        beta = surface.get("facet_angle", 45.0)
        symmetric = not isinstance(beta, list | tuple) or beta[0] == beta[1]
        along, across = ("mirror_x", "mirror_y") if along_x else ("mirror_y", "mirror_x")
        return ("identity", along, across, "turn_180") if symmetric else ("identity", along)
    if g == "sinusoid":
        a, m = _pair(surface.get("amplitude", 0.01)), _pair(surface.get("cycles", 4))
        size = _pair(surface.get("size", 1.0))
        same = a[0] == a[1] and m[0] / size[0] == m[1] / size[1]
        return tuple(D4) if same else ("identity", "turn_180", "mirror_x", "mirror_y")
    return ("identity",)


def images_of(surface: Mapping, effects: Mapping, incident: Partition, outgoing: Partition, periodic: bool):
    """The :class:`Images` a scene's table is pooled over (None for none): ``[effects] pool = "auto"``, the default.

    Reciprocity needs a periodic surface (a finite patch loses light through
    its sides unequally) and no transmission.
    """
    if effects.get("pool", "auto") == "none":
        return None
    relative = effects.get("symmetry") == "isotropic"  # incidence at phi = 0: only the mirror that keeps it
    keep = ("identity", "mirror_y") if relative else None
    return Images.of(surface, incident, outgoing, periodic and not effects.get("transmission", False), keep)


def _pair(value) -> tuple:
    return tuple(value) if isinstance(value, list | tuple) else (value, value)


def _equal(value) -> bool:
    return value is None or not isinstance(value, list | tuple) or value[0] == value[1]


def cell_map(partition: Partition, matrix, k: int = 3) -> np.ndarray | None:
    """The permutation a map of :data:`D4` makes of a partition's cells, or None where it does not map cells onto cells.

    Checked, not assumed: ``k x k`` interior points of every cell
    (:meth:`gonio.binning.Partition.at`) must all land in one cell, and the
    map of cells must be one to one; incident directions must map onto
    incident directions (directions at phi = 0 onto themselves by y -> -y).
    ``(n,) int``.
    """
    m = np.asarray(matrix, float)
    if partition.scheme == "directions":  # collimated incidence: each direction onto one of the others
        w = partition.centers
        image = np.concatenate([w[:, :2] @ m.T, w[:, 2:]], axis=1)
        perm = partition.cell_of(image)
        if not np.allclose(w[perm], image, atol=1e-9) or len(np.unique(perm)) != partition.n:
            return None
        return perm.astype(np.int64)
    if partition.scheme not in POOLED_SCHEMES:
        return None
    t = (np.arange(k) + 0.5) / k * 0.8 + 0.1  # away from the edges
    uv = np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)
    cells = np.repeat(np.arange(partition.n), len(uv))
    w = partition.at(cells, np.tile(uv, (partition.n, 1)))
    image = w.copy()
    image[:, :2] = w[:, :2] @ m.T
    to = partition.cell_of(image).reshape(partition.n, len(uv))
    if np.any(to != to[:, :1]):
        return None
    perm = to[:, 0].astype(np.int64)
    return perm if len(np.unique(perm)) == partition.n else None


@dataclass(frozen=True)
class Images:
    """The images of every cell pair under a table's symmetries.

    ``names``: the symmetries used (maps of :data:`D4`, and ``reciprocity``
    combined with each); ``incident (E, n_in)``, ``outgoing (E, n_out)``: the
    cells each of the ``E`` group elements sends cell i (j) to; ``swap (E,)``:
    whether element e also exchanges the two sides (reciprocity), so that the
    image of (i, j) is (outgoing[e, j], incident[e, i]).
    """

    names: tuple[str, ...]
    incident: np.ndarray
    outgoing: np.ndarray
    swap: np.ndarray

    @property
    def size(self) -> int:
        return len(self.swap)

    @classmethod
    def of(cls, surface: Mapping, incident: Partition, outgoing: Partition, reciprocal: bool, keep=None):
        """The images a scene allows (None when there is nothing but the identity); see the module docstring.

        ``reciprocal``: whether the effects keep f(wi, wo) = f(wo, wi) on
        these cells (no transmission, a periodic surface). ``keep``: the maps
        allowed at most (a table of outgoing azimuths phi_o - phi_i, whose
        incidence is at phi = 0, keeps only the mirror y -> -y).
        """
        if surface["generator"] in ("image", "file"):
            return None
        names, maps_in, maps_out = [], [], []
        for name in process_symmetries(surface):
            if keep is not None and name not in keep:
                continue
            p_in, p_out = cell_map(incident, D4[name]), cell_map(outgoing, D4[name])
            if p_in is not None and p_out is not None:
                names.append(name)
                maps_in.append(p_in)
                maps_out.append(p_out)
        swap = [False] * len(names)
        if reciprocal and incident.same_as(outgoing) and maps_in:
            swap += [True] * len(names)
            maps_in, maps_out = maps_in * 2, maps_out * 2
            names.append(RECIPROCITY)
        if len(swap) <= 1:
            return None
        return cls(tuple(names), np.array(maps_in), np.array(maps_out), np.array(swap))

    def spatial(self) -> Images | None:
        """These images without reciprocity (those that keep each side on its own side); None if only the identity."""
        keep = ~self.swap
        if keep.sum() <= 1:
            return None
        names = tuple(n for n in self.names if n != RECIPROCITY)
        return Images(names, self.incident[keep], self.outgoing[keep], self.swap[keep])

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The image pairs: incident cell ``a (E, n_in, n_out)`` and outgoing cell ``b`` of each element's image."""
        n_in, n_out = self.incident.shape[1], self.outgoing.shape[1]
        a = np.empty((self.size, n_in, n_out), np.int64)
        b = np.empty_like(a)
        for e in range(self.size):
            pi, po = self.incident[e][:, None], self.outgoing[e][None, :]
            a[e], b[e] = (po, pi) if self.swap[e] else (pi, po)  # broadcast to (n_in, n_out)
        return a, b

    def image(self, values: np.ndarray, e: int, axis: int = 0) -> np.ndarray:
        """``values`` at element e's image of every pair: ``out[..., i, j, ...] = values[..., a, b, ...]``.

        ``axis``: where the incident axis is (the outgoing one follows it).
        Two takes along one axis each, not a gather of every pair.
        """
        pi, po = self.incident[e], self.outgoing[e]
        if self.swap[e]:
            return values.take(po, axis=axis).take(pi, axis=axis + 1).swapaxes(axis, axis + 1)
        return values.take(pi, axis=axis).take(po, axis=axis + 1)

    def rays(self, n: np.ndarray, e: int) -> np.ndarray:
        """``n (..., n_in)`` of the incident cell of element e's image of every pair: ``(..., n_in, n_out)``."""
        n_in, n_out = self.incident.shape[1], self.outgoing.shape[1]
        if self.swap[e]:
            return np.broadcast_to(n.take(self.outgoing[e], axis=-1)[..., None, :], (*n.shape[:-1], n_in, n_out))
        return np.broadcast_to(n.take(self.incident[e], axis=-1)[..., :, None], (*n.shape[:-1], n_in, n_out))

    def count(self, done: np.ndarray, pairs=None) -> np.ndarray:
        """Distinct images of each pair among the done incident cells. ``(n_in,) bool -> (n_in, n_out) int``

        ``pairs``: :meth:`pairs`, if already at hand.
        """
        a, b = self.pairs() if pairs is None else pairs
        flat = np.where(done[a], a * b.shape[2] + b, -1)
        flat.sort(axis=0)
        distinct = (flat >= 0) & np.concatenate([np.ones((1, *flat.shape[1:]), bool), flat[1:] != flat[:-1]])
        return distinct.sum(axis=0)


def pool(table, images: Images, estimator: str = "pieces") -> None:
    """In place: the table's estimates pooled over ``images`` (module docstring); the originals kept in ``unpooled``.

    Only done incident cells contribute, and only done cells are pooled.
    ``estimator``: how the table's surface error was told
    (:attr:`gonio.realisations.Pieces.estimator`): "pieces" (then from the
    groups), "exact" (a deterministic surface: the Monte Carlo error) or
    "none" (unknown).
    """
    done = table.stats["done"].astype(bool)
    n = np.where(done, table.stats["rays"].astype(float), 0.0)  # rays of each incident cell
    a, b = images.pairs()
    E = range(images.size)
    total = sum(images.rays(n, e) for e in E)
    inverse = (1.0 / np.where(total > 0, total, 1.0))[..., None]
    kept = {"brdf": table.brdf, "stderr": table.stderr, "stderr_surface": table.stderr_surface}
    if table.btdf is not None:
        kept |= {"btdf": table.btdf, "btdf_stderr": table.btdf_stderr, "btdf_stderr_surface": table.btdf_stderr_surface}
    kept |= {f"by_order_{name}": values for name, values in table.by_order.items()}
    table.unpooled = {k: v.copy() for k, v in kept.items() if v is not None}

    def mean(values):  # (n_in, n_out, C): the ray-weighted mean of the images
        return sum(images.rays(n, e)[..., None] * images.image(values, e) for e in E) * inverse

    order = np.argsort(a * b.shape[2] + b, axis=0)  # the images of each pair, equal ones next to each other
    a_sorted, b_sorted = np.take_along_axis(a, order, 0), np.take_along_axis(b, order, 0)

    def mc(values):  # its Monte Carlo error: an image that repeats is one estimate counted m times
        s2, run = np.zeros_like(values), np.zeros_like(values)
        for e in range(images.size):
            x = n[a_sorted[e]][..., None] * values[a_sorted[e], b_sorted[e]]
            if e > 0:  # a new image closes the run of the one before: (m n sigma)^2
                new = ((a_sorted[e] != a_sorted[e - 1]) | (b_sorted[e] != b_sorted[e - 1]))[..., None]
                s2 += np.where(new, run * run, 0.0)
                run = np.where(new, 0.0, run)
            run += x
        return np.sqrt(s2 + run * run) * inverse

    def grouped(batches):  # each group's pooled sums: S (G, n_in, n_out, C) of f times rays, N (G, n_in, n_out)
        rays = np.where(done[None], table.batch_rays, 0.0)  # (G, n_in)
        S = sum(images.rays(rays, e)[..., None] * images.image(batches, e, axis=1) for e in E)
        return S, sum(images.rays(rays, e) for e in E)

    brdf, stderr = mean(table.brdf), mc(table.stderr)
    grouped_sums = grouped(table.batches) if table.batches is not None and table.batch_rays is not None else None
    stderr_surface = None
    if table.stderr_surface is not None:
        stderr_surface = _surface(*(grouped_sums or (None, None)), stderr, estimator)
    keep = done[:, None, None]
    if table.by_order:  # each order as the total, its surface error from its own groups (before rays pool)
        pooled = {name: np.empty_like(values) for name, values in table.by_order.items()}
        batches = np.empty_like(table.by_order_batches)
        for k in range(table.by_order["brdf"].shape[1]):
            value, error = (table.by_order[name][:, k] for name in ("brdf", "stderr"))
            pooled["brdf"][:, k], pooled["stderr"][:, k] = mean(value), mc(error)
            S, N = grouped(table.by_order_batches[:, :, k])
            pooled["stderr_surface"][:, k] = _surface(S, N, pooled["stderr"][:, k], estimator)
            batches[:, :, k] = S / np.where(N > 0, N, 1.0)[..., None]
            if "btdf" in table.by_order:  # as the total btdf: no groups of the transmitted side
                value, error = (table.by_order[name][:, k] for name in ("btdf", "btdf_stderr"))
                pooled["btdf"][:, k], pooled["btdf_stderr"][:, k] = mean(value), mc(error)
                bound = np.maximum(mean(table.by_order["btdf_stderr_surface"][:, k]), pooled["btdf_stderr"][:, k])
                pooled["btdf_stderr_surface"][:, k] = bound
        for name, values in pooled.items():
            table.by_order[name] = np.where(keep[:, None], values, table.by_order[name])
        table.by_order_batches = np.where(keep[None, :, None], batches, table.by_order_batches).astype(np.float32)
    table.brdf, table.stderr = np.where(keep, brdf, table.brdf), np.where(keep, stderr, table.stderr)
    if stderr_surface is not None:
        table.stderr_surface = np.where(keep, stderr_surface, table.stderr_surface)
    if grouped_sums is not None:
        S, N = grouped_sums
        pooled = S / np.where(N > 0, N, 1.0)[..., None]
        table.batches = np.where(keep[None], pooled, table.batches).astype(table.batches.dtype)
        table.batch_rays = _pool_rows(table.batch_rays.T, images, done).T
    if table.btdf is not None:
        btdf, btdf_stderr = mean(table.btdf), mc(table.btdf_stderr)
        table.btdf, table.btdf_stderr = np.where(keep, btdf, table.btdf), np.where(keep, btdf_stderr, table.btdf_stderr)
        if table.btdf_stderr_surface is not None:  # no groups of the transmitted side: fully correlated images
            bound = np.maximum(mean(table.btdf_stderr_surface), btdf_stderr)
            table.btdf_stderr_surface = np.where(keep, bound, table.btdf_stderr_surface)
    for term in table.energy:
        table.energy[term] = _pool_rows(table.energy[term], images, done)
        if term in table.energy_stderr_surface:
            table.energy_stderr_surface[term] = _pool_rows(table.energy_stderr_surface[term], images, done)
    spatial = images.incident[~images.swap]
    distinct = np.array([len(set(spatial[done[spatial[:, i]], i])) for i in range(len(done))])
    table.pooling = {"symmetries": list(images.names), "elements": images.size, "incident_images": distinct.tolist()}
    table.images = images.count(done, (a, b))


def _surface(S, N, mc: np.ndarray, estimator: str) -> np.ndarray:
    """The pooled surface error: from the groups' pooled sums ``S, N``, at least the Monte Carlo one ``mc``.

    A deterministic surface ("exact") has its Monte Carlo error; with no
    groups, or pieces too few ("none"), it is unknown (nan).
    """
    if estimator == "exact":
        return mc
    if estimator == "pieces" and S is not None:
        return np.maximum(_ratio_error(S, N), mc)
    return np.full_like(mc, np.nan)


def _ratio_error(S: np.ndarray, N: np.ndarray) -> np.ndarray:
    """The standard error of ``sum_g S_g / sum_g N_g`` over independent groups g (Cochran 1977, 6.9).

    ``S (G, ..., C)``, ``N (G, ...)``; nan where fewer than 2 groups hold rays.
    """
    G = np.count_nonzero(N > 0, axis=0)[..., None]
    total = N.sum(axis=0)[..., None]
    safe = np.where(total > 0, total, 1.0)
    R = S.sum(axis=0) / safe
    spread = ((S - R[None] * N[..., None]) ** 2).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(G >= 2, np.sqrt(G / (G - 1) * spread) / safe, np.nan)


def _pool_rows(values: np.ndarray, images: Images, done: np.ndarray) -> np.ndarray:
    """Per-incident-cell rows ``(n_in, ...)`` averaged over the images of the incident cell (the maps of the square)."""
    spatial = images.incident[~images.swap]
    keep = done[spatial]  # (E', n_in)
    weights = keep.astype(float)
    shape = (len(spatial), values.shape[0]) + (1,) * (values.ndim - 1)
    summed = (weights.reshape(shape) * values[spatial]).sum(axis=0)
    count = weights.sum(axis=0).reshape((-1,) + (1,) * (values.ndim - 1))
    pooled = summed / np.where(count > 0, count, 1.0)
    return np.where(done.reshape((-1,) + (1,) * (values.ndim - 1)), pooled, values)
