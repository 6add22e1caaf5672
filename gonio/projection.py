"""Models projected onto a table's cells: the cell averages a table's entries estimate, to a stated accuracy.

A table entry is the projected-solid-angle average of f_r over an incident
and an outgoing cell (DESIGN §3). Every partition maps the unit square onto
a cell so that equal areas carry equal projected solid angle
(:meth:`gonio.binning.Partition.at`), so the average over a pair of cells
is a plain integral over the product of two unit squares, and the midpoint
rule on k x k nodes per side (:func:`project`) converges as ``1 / k^2`` for
a smooth lobe. By default each side gets the k that spaces its nodes as a
48 x 48 Shirley-Chiu grid would (:func:`nodes_per_side`).

A sharp lobe (alpha 0.01-0.05) is narrower than those nodes, most of all
toward grazing angles, and there the fixed grid is wrong by tens of per
cent. :func:`project_converged` refines it where needed: the pairs of cells
whose estimate from k nodes differs from that of k / 2 (the Richardson
estimate of the error of the midpoint rule, a third of the difference) by
more than the tolerance are cut into boxes, each a sub-square of the
incident cell times one of the outgoing cell, with 4 x 4 Gauss nodes on
each side; a box whose estimate disagrees with the 3 x 3 rule's on a side
is split there, until every box meets the tolerance per unit of its area.
A model that says how narrow its lobe is (:attr:`lobe_width` of
:mod:`gonio.models`) also has every box near the mirror direction split
until it is no wider than three times the lobe, so that no lobe can fall between
nodes unseen. The integrand is made smooth on every box first: coordinates
are stretched where the lift to the hemisphere has a square root (the
horizon, and the pole of equal-angle cells), and cells that the concentric
map folds along a diagonal are integrated as their two (or four) triangles
(:mod:`gonio.cellmap`); on a kink, Gauss rules converge as
slowly as the midpoint rule and their error estimates mean nothing. The
refinement runs breadth first, all boxes of all pairs together, in numpy.

Cost: a 64 x 1024 Shirley-Chiu table against Beckmann alpha 0.3 converges
in about 2 s, alpha 0.1 in 6 s, alpha 0.05 in 9 s (2 cores). Lobes
much narrower than the incident cells (alpha 0.01 on 64 cells, and the
grazing corners of 16 cells) reach :data:`MAX_EVALUATIONS` first and state
their error: the forward-grazing lobe narrows in azimuth as the elevation
of both directions, and there the boxes must follow it.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .binning import Directions, Partition
from .cellmap import smooth_coordinates
from .threads import resolve_threads
from .vec import rotate_z

GRID = 48  # node spacing of the projection: as a Shirley-Chiu grid of this size
RTOL = 1e-3  # relative accuracy of each cell average
FLOOR = 1e-5  # ... or this much of the incident cell's albedo, in a pair's energy share f_ij P_j
NOISE = 0.1  # ... or this share of a compared table's standard error of the pair
MAX_LEVELS = 12  # halvings of a box's side, at most
MAX_EVALUATIONS = 4e8  # model evaluations one projection may spend refining (about 15 s on 2 cores); beyond, it says so
NEAR = 2  # boxes this many lobe widths (beyond their radii) from the mirror direction are near it ...
WIDEST = 3  # ... and are split until their radius is at most this many lobe widths
CHUNK = 1 << 19  # pairs of directions evaluated at once
LOBE_NODES = (
    3  # Gauss-Legendre nodes on each piece of an rgl cell (gonio.lobe.RGLReceiver.cell_rule), twice as many to check
)


def nodes_per_side(partition: Partition, grid: int) -> int:
    """k that spaces k x k nodes per cell as a ``grid`` x ``grid`` Shirley-Chiu partition would."""
    return max(1, math.ceil(grid / math.sqrt(partition.n)))


def nodes(partition: Partition, k: int) -> np.ndarray:
    """``(n, q, 3)`` quadrature directions of every cell: k x k, or the direction itself for ``directions``."""
    if isinstance(partition, Directions):
        return partition.centers[:, None, :]
    return partition.quadrature(k)


def project(
    model,
    incident: Partition,
    outgoing: Partition,
    k_in: int | None = None,
    k_out: int | None = None,
    threads: int = 0,
    grid: int = GRID,
    relative: bool = False,
):
    """Projected-solid-angle average of ``model(wi, wo)`` over every pair of cells, k x k nodes. ``-> (n_in, n_out)``

    ``model`` is a :class:`gonio.models.BRDF` or any ``f(wi, wo)`` on
    broadcast ``(..., 3)`` arrays. ``k_in``, ``k_out``: nodes per side of
    each cell, by default from ``grid`` (:func:`nodes_per_side`). Incident
    cells are spread over ``threads`` threads (0: all cores); numpy
    releases the GIL in its loops. ``relative``: the outgoing cells are in
    azimuth from each incident direction (a ``symmetry = "isotropic"`` table).
    """
    f = _function(model)
    if outgoing.scheme == "rgl":  # cells of each incident node's own: Gauss-Legendre in their sample squares
        return _project_lobes(f, outgoing, LOBE_NODES if k_out is None else k_out, threads)
    k_in = nodes_per_side(incident, grid) if k_in is None else k_in
    k_out = nodes_per_side(outgoing, grid) if k_out is None else k_out
    wi, wo = nodes(incident, k_in), nodes(outgoing, k_out)
    flat_wo = wo.reshape(1, -1, 3)

    def row(i: int) -> np.ndarray:
        w = wi[i][:, None, :]
        out = rotate_z(flat_wo, np.arctan2(w[..., 1], w[..., 0])) if relative else flat_wo
        values = f(w, out)  # (q_in, n_out * q_out)
        return values.mean(axis=0).reshape(outgoing.n, -1).mean(axis=1)

    with ThreadPoolExecutor(resolve_threads(threads)) as pool:
        return np.stack(list(pool.map(row, range(incident.n))))


def _function(model):
    return model.eval if hasattr(model, "eval") else model


@dataclass
class Projection:
    """Cell averages of a model and their estimated quadrature error, both ``(n_in, n_out)``.

    ``error`` is the sum of the Richardson estimates of the boxes of each
    pair (0 for a collimated side's single node); ``converged``: every pair
    within its tolerance (``RTOL`` of its value, or ``FLOOR`` of its incident
    cell's albedo over ``P_j``, or ``NOISE`` of a compared table's error);
    ``evaluations``: model evaluations spent.
    """

    values: np.ndarray
    error: np.ndarray
    converged: bool
    evaluations: int
    refined: int  # pairs that needed more than the grid
    rule: Rule | None = None  # the boxes of the refined pairs that kept them, to evaluate other models on (fits)
    grid: tuple[int, int] = (1, 1)  # (k_in, k_out) of the grid of the other pairs

    def albedo_error(self, outgoing: Partition) -> np.ndarray:
        """Estimated quadrature error of each incident cell's albedo, relative to it. ``(n_in,)``"""
        P = np.broadcast_to(outgoing.projected_solid_angle, self.values.shape)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sum(self.error * P, axis=1) / np.abs(np.sum(self.values * P, axis=1))


def project_converged(
    model,
    incident: Partition,
    outgoing: Partition,
    threads: int = 0,
    relative: bool = False,
    rtol: float = RTOL,
    floor: float = FLOOR,
    errors: np.ndarray | None = None,
) -> Projection:
    """The cell averages of ``model`` over every pair of cells, each to ``rtol`` (module docstring).

    ``errors (n_in, n_out)``: the standard errors of a table the projection
    is compared with; a pair is then also converged once its quadrature
    error is below :data:`NOISE` of that error, where it cannot change the
    comparison.

    The fixed grid of :data:`GRID` (k rounded up to even) comes first, its
    error estimated from the grids of half as many nodes on either side (a
    third of the difference: the midpoint rule errs as 1/k^2). The pairs
    beyond tolerance, and those near the mirror direction whose nodes are
    wider than half the model's ``lobe_width``, are refined: each starts as
    one box (four on each side of a folded cell), whose estimate is the
    product Gauss-Legendre rule of 4 x 4 nodes on each side and whose error
    on each side its difference from the 3 x 3 rule there (:func:`_error`);
    a box is split on the sides whose error exceeds half
    the pair's tolerance per unit of its area. Where the grid is too
    coarse for the lobe, a first refinement, with boxes split only until
    the lobe is resolved, takes the grid's place. A pair keeps whichever
    estimate has the smaller error (the refinement stops at
    :data:`MAX_EVALUATIONS`).
    """
    f = _function(model)
    if outgoing.scheme == "rgl":
        return _converged_lobes(f, outgoing, threads, rtol, floor, errors)
    collimated = isinstance(incident, Directions)
    k_in = 1 if collimated else _even(nodes_per_side(incident, GRID))
    k_out = _even(nodes_per_side(outgoing, GRID))
    grid = project(f, incident, outgoing, k_in, k_out, threads, relative=relative)
    error = np.abs(grid - project(f, incident, outgoing, k_in, k_out // 2, threads, relative=relative)) / 3
    if not collimated:
        error += np.abs(grid - project(f, incident, outgoing, k_in // 2, k_out, threads, relative=relative)) / 3
    spent = int(incident.n * outgoing.n * k_in**2 * k_out**2 * (1.25 if collimated else 1.5))
    tol = _tolerance(grid, outgoing, rtol, floor)
    if errors is not None:
        tol = np.maximum(tol, NOISE * np.nan_to_num(errors))
    width = getattr(model, "lobe_width", None)
    refinement = _Refinement(f, incident, outgoing, relative, width, threads)
    values, rule = grid.copy(), None
    coarse = refinement.too_coarse(k_in, k_out)  # where the grid may miss the lobe, its values and errors mean nothing
    if coarse.any():  # there a first look, boxes split until the lobe is resolved, takes their place
        seen = np.argwhere(coarse)
        at = tuple(seen.T)
        values[at], error[at], more, rule = refinement.run(seen, np.full(len(seen), np.inf))
        spent += more
        tol = _tolerance(values, outgoing, rtol, floor)
        if errors is not None:
            tol = np.maximum(tol, NOISE * np.nan_to_num(errors))
    again = np.argwhere(error > tol)
    if len(again):
        at = tuple(again.T)
        v, e, more, finer = refinement.run(again, tol[at])
        spent += more
        better = e < error[at]
        chosen = tuple(again[better].T)
        values[chosen], error[chosen] = v[better], e[better]
        rule = _merged(rule, finer.only(better), coarse, again[better], outgoing.n)
    final = _tolerance(values, outgoing, rtol, floor)
    converged = bool(np.all(error <= np.maximum(tol, final) * (1 + 1e-9)))
    return Projection(values, error, converged, spent, len(again), rule, (k_in, k_out))


def _project_lobes(f, receiver, k: int, threads: int = 0) -> np.ndarray:
    """Cell averages on the rgl layout, ``k x k`` Gauss-Legendre nodes per cell, incident nodes on threads."""
    with ThreadPoolExecutor(resolve_threads(threads)) as pool:
        return np.stack(list(pool.map(lambda i: receiver.project(f, i, k), range(receiver.incident.n))))


def _converged_lobes(f, receiver, threads, rtol, floor, errors) -> Projection:
    """:func:`project_converged` on the rgl layout: the cells follow the lobe and their rule follows the kinks of
    the integrand (:meth:`gonio.lobe.RGLReceiver.cell_rule`), so that rules of :data:`LOBE_NODES` and twice as many
    nodes suffice; the error of the finer is taken as the difference of the two (an upper bound for a rule this
    fast to converge)."""
    coarse = _project_lobes(f, receiver, LOBE_NODES, threads)
    values = _project_lobes(f, receiver, 2 * LOBE_NODES, threads)
    error = np.abs(values - coarse)
    tol = _tolerance(values, receiver, rtol, floor)
    if errors is not None:
        tol = np.maximum(tol, NOISE * np.nan_to_num(errors))
    spent = receiver.incident.n * receiver.n * 5 * LOBE_NODES**2
    return Projection(values, error, bool(np.all(error <= tol * (1 + 1e-9))), spent, 0, None, (1, 2 * LOBE_NODES))


def _merged(first: Rule | None, better: Rule, coarse: np.ndarray, replaced: np.ndarray, n_out: int) -> Rule:
    """The boxes of the pairs the first look resolved, but for those ``replaced`` by ``better``, and ``better``'s."""
    if first is None:
        return better
    gone = np.zeros(coarse.size, bool)
    gone[replaced[:, 0] * n_out + replaced[:, 1]] = True
    kept = first.only(~gone[first.pairs[:, 0] * n_out + first.pairs[:, 1]])
    pairs = np.concatenate([kept.pairs, better.pairs])
    pair = np.concatenate([kept.pair, better.pair + len(kept.pairs)])
    arrays = zip(
        (kept.box_in, kept.size_in, kept.box_out, kept.size_out),
        (better.box_in, better.size_in, better.box_out, better.size_out),
        strict=True,
    )
    return Rule(pairs, pair, *(np.concatenate([a, b]) for a, b in arrays))


def reproject(projection: Projection, model, incident: Partition, outgoing: Partition, threads=0, relative=False):
    """Another ``model``'s cell averages on the quadrature ``projection`` ended with: its grid, and its boxes.

    No error estimate and no refinement: for fits, whose models stay near
    the one the quadrature was adapted to. ``-> (n_in, n_out)``
    """
    values = project(model, incident, outgoing, *projection.grid, threads, relative=relative)
    if outgoing.scheme == "rgl":
        return values
    rule = projection.rule
    if rule is not None and len(rule.pair):
        refinement = _Refinement(_function(model), incident, outgoing, relative, None, threads)
        q = refinement.fine(rule.pairs[rule.pair], rule.box_in, rule.size_in, rule.box_out, rule.size_out)
        refined = np.zeros((incident.n, outgoing.n))
        np.add.at(refined, (rule.pairs[rule.pair, 0], rule.pairs[rule.pair, 1]), rule.size_in**2 * rule.size_out**2 * q)
        used = tuple(np.unique(rule.pairs[rule.pair], axis=0).T)
        values[used] = refined[used]
    return values


@dataclass
class Rule:
    """An adapted quadrature: boxes of pairs of cells (an incident and an outgoing sub-square), 4 x 4 nodes a side.

    ``pairs (p, 2)`` the (incident, outgoing) cells; per box: ``pair`` (its
    row of ``pairs``), corners ``box_in``, ``box_out`` ``(b, 2)`` and sides
    ``size_in``, ``size_out`` ``(b,)`` in cell coordinates.
    """

    pairs: np.ndarray
    pair: np.ndarray
    box_in: np.ndarray
    size_in: np.ndarray
    box_out: np.ndarray
    size_out: np.ndarray

    def only(self, kept: np.ndarray) -> Rule:
        """The rule with the boxes of the pairs marked in ``kept (p,)`` alone (pairs keep their rows)."""
        keep = kept[self.pair]
        return Rule(self.pairs, *(a[keep] for a in (self.pair, self.box_in, self.size_in, self.box_out, self.size_out)))


def _even(k: int) -> int:
    return k + (k % 2)


def _tolerance(values: np.ndarray, outgoing: Partition, rtol: float, floor: float) -> np.ndarray:
    """Per pair: ``rtol`` of its value, or ``floor`` of its incident cell's albedo spread over ``P_j``."""
    P = np.broadcast_to(outgoing.projected_solid_angle, values.shape)  # (n_in, n_out) on the rgl layout
    albedo = np.sum(np.abs(values) * P, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.maximum(rtol * np.abs(values), floor * albedo[:, None] / P)


def _mirror(w: np.ndarray) -> np.ndarray:
    return w * np.array([-1.0, -1.0, 1.0])


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors, broadcast. ``(..., 3), (..., 3) -> (...)``"""
    return 2 * np.arcsin(np.clip(0.5 * np.linalg.norm(a - b, axis=-1), 0.0, 1.0))


def _square_rule(rule) -> tuple[np.ndarray, np.ndarray]:
    """A 1-D rule on [0, 1] as its tensor product on the unit square: nodes ``(q, 2)`` and weights ``(q,)``."""
    x, w = rule
    u, v = np.meshgrid(x, x, indexing="ij")
    return np.stack([u.ravel(), v.ravel()], -1), np.outer(w, w).ravel()


def _gauss(n: int):
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1) / 2, w / 2


FINE, COARSE = _square_rule(_gauss(4)), _square_rule(_gauss(3))  # a box's estimate, and the rule that checks it
_CORNERS = np.array([[0.5, 0.5], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])  # a box's centre, then corners
CENTRE = (np.array([[0.5, 0.5]]), np.array([1.0]))


class _Refinement:
    """Boxes of the pairs of cells being projected, split breadth first (:func:`project_converged`)."""

    def __init__(self, f, incident, outgoing, relative, width, threads):
        self.f, self.incident, self.outgoing = f, incident, outgoing
        self.relative, self.width, self.threads = relative, width, resolve_threads(threads)
        self.collimated = isinstance(incident, Directions)

    def run(self, pairs: np.ndarray, tol: np.ndarray):
        """Project ``pairs (p, 2)`` of (incident, outgoing) cells to ``tol (p,)``: values, errors, evaluations."""
        p = len(pairs)
        pair = np.arange(p)
        box_in, box_out = np.zeros((p, 2)), np.zeros((p, 2))
        size_in, size_out = np.ones(p), np.ones(p)
        values, errors = np.zeros(p), np.zeros(p)
        spent, kept = 0, []
        folded_in = np.zeros(p, bool) if self.collimated else self.incident.folds(pairs[:, 0])[:, 0] > 1
        folded_out = self.outgoing.folds(pairs[:, 1])[:, 0] > 1
        if folded_in.any() or folded_out.any():  # no box of a folded cell straddles its kink
            pair, box_in, size_in, box_out, size_out = _split(
                pair, box_in, size_in, box_out, size_out, folded_in, folded_out
            )
        for level in range(MAX_LEVELS + 1):
            q, e_in, e_out, cost = self._estimate(pairs[pair], box_in, size_in, box_out, size_out)
            spent += cost
            area = size_in**2 * size_out**2  # share of the pair's domain
            force_in, force_out = self._too_wide(pairs[pair], box_in, size_in, box_out, size_out)
            allowed = tol[pair]
            split_in = (force_in | (e_in > allowed / 2)) & (not self.collimated)
            split_out = force_out | (e_out > allowed / 2)
            done = ~(split_in | split_out)
            children = np.sum(np.where(split_in, 4, 1) * np.where(split_out, 4, 1) * ~done)
            if level == MAX_LEVELS or spent + children * cost / max(len(q), 1) > MAX_EVALUATIONS:
                done[:] = True  # the next level would pass the budget: these boxes stand, with their errors
            np.add.at(values, pair[done], area[done] * q[done])
            np.add.at(errors, pair[done], area[done] * (e_in[done] + e_out[done]))
            kept.append(tuple(a[done] for a in (pair, box_in, size_in, box_out, size_out)))
            keep = ~done
            if not keep.any():
                break
            pair, box_in, size_in, box_out, size_out = (a[keep] for a in (pair, box_in, size_in, box_out, size_out))
            pair, box_in, size_in, box_out, size_out = _split(
                pair, box_in, size_in, box_out, size_out, split_in[keep], split_out[keep]
            )
        rule = Rule(pairs, *(np.concatenate(parts) for parts in zip(*kept, strict=True)))
        return values, errors, spent, rule

    def fine(self, pairs, box_in, size_in, box_out, size_out) -> np.ndarray:
        """Per box: the 4 x 4 Gauss estimate. ``(b,)``"""
        fine_in = CENTRE if self.collimated else FINE
        wi, ji = self._directions(pairs[:, 0], self.incident, box_in, size_in, fine_in[0])
        wo, jo = self._directions(pairs[:, 1], self.outgoing, box_out, size_out, FINE[0])
        return self._mean(wi, ji * fine_in[1], wo, jo * FINE[1])

    def _directions(self, cells, partition, corner, size, nodes):
        """Directions at ``nodes`` (box units) of boxes of ``cells``, and the Jacobian there. ``-> (b, q, 3), (b, q)``

        Coordinates that reach a square-root singularity of the cell's map
        (:meth:`Partition.singular_edges`) are stretched toward it, ``u = s^2``
        at 0, ``1 - (1 - s)^2`` at 1 and ``3 s^2 - 2 s^3`` at both, which makes
        the integrand smooth in s again.
        """
        if self.collimated and partition is self.incident:
            return np.repeat(partition.centers[cells][:, None, :], len(nodes), axis=1), np.ones(
                (len(cells), len(nodes))
            )
        uv = np.empty((len(cells), len(nodes), 2))
        jacobian = np.empty((len(cells), len(nodes)))
        smooth_coordinates(corner, size, nodes, partition.singular_edges(cells), partition.folds(cells), uv, jacobian)
        flat = partition.at(np.repeat(cells, len(nodes)), uv.reshape(-1, 2))
        return flat.reshape(len(cells), len(nodes), 3), jacobian

    def _estimate(self, pairs, box_in, size_in, box_out, size_out):
        """Per box: the 4 x 4 Gauss estimate, and the error of each side (:func:`_error`). ``-> 3 x (b,), cost``"""
        fine_in = CENTRE if self.collimated else FINE
        wi, ji = self._directions(pairs[:, 0], self.incident, box_in, size_in, fine_in[0])
        wo, jo = self._directions(pairs[:, 1], self.outgoing, box_out, size_out, FINE[0])
        w2, j2 = self._directions(pairs[:, 1], self.outgoing, box_out, size_out, COARSE[0])
        fine = self._mean(wi, ji * fine_in[1], wo, jo * FINE[1])
        error_out = _error(fine, self._mean(wi, ji * fine_in[1], w2, j2 * COARSE[1]))
        cost = len(pairs) * len(fine_in[1]) * (len(FINE[1]) + len(COARSE[1]))
        if self.collimated:
            return fine, np.zeros_like(fine), error_out, cost
        w2, j2 = self._directions(pairs[:, 0], self.incident, box_in, size_in, COARSE[0])
        error_in = _error(fine, self._mean(w2, j2 * COARSE[1], wo, jo * FINE[1]))
        return fine, error_in, error_out, cost + len(pairs) * len(COARSE[1]) * len(FINE[1])

    def _mean(self, wi: np.ndarray, w_in: np.ndarray, wo: np.ndarray, w_out: np.ndarray) -> np.ndarray:
        """Weighted mean of f over every node pair of each box: ``(b, a, 3), (b, a), (b, c, 3), (b, c) -> (b,)``."""
        b, a, c = len(wi), wi.shape[1], wo.shape[1]
        per = max(1, CHUNK // (a * c))

        def chunk(start: int) -> np.ndarray:
            end = start + per
            i = wi[start:end][:, :, None, :]
            o = wo[start:end][:, None, :, :]
            if self.relative:
                o = rotate_z(o, np.arctan2(i[..., 1], i[..., 0]))
            return np.einsum("bac,ba,bc->b", self.f(i, o), w_in[start:end], w_out[start:end])

        with ThreadPoolExecutor(self.threads) as pool:
            return np.concatenate(list(pool.map(chunk, range(0, b, per)))) if b else np.zeros(0)

    def _too_wide(self, pairs, box_in, size_in, box_out, size_out) -> tuple[np.ndarray, np.ndarray]:
        """Boxes near the mirror direction (:data:`NEAR`) wider than :data:`WIDEST` lobe widths (incident, outgoing)."""
        if self.width is None:
            none = np.zeros(len(pairs), bool)
            return none, none
        ci, ri = self._extent(pairs[:, 0], self.incident, box_in, size_in)
        co, ro = self._extent(pairs[:, 1], self.outgoing, box_out, size_out)
        if self.relative:
            ci = rotate_z(ci, -np.arctan2(ci[:, 1], ci[:, 0]))
        near = _angle(_mirror(ci), co) <= ri + ro + NEAR * self.width
        return near & (ri > WIDEST * self.width), near & (ro > WIDEST * self.width)

    def too_coarse(self, k_in: int, k_out: int) -> np.ndarray:
        """Pairs a lobe of the model's width about the mirror direction may reach, on a grid too coarse for it."""
        n_in, n_out = self.incident.n, self.outgoing.n
        if self.width is None:
            return np.zeros((n_in, n_out), bool)
        whole = np.zeros((max(n_in, n_out), 2)), np.ones(max(n_in, n_out))
        ci, ri = self._extent(np.arange(n_in), self.incident, whole[0][:n_in], whole[1][:n_in])
        co, ro = self._extent(np.arange(n_out), self.outgoing, whole[0][:n_out], whole[1][:n_out])
        if self.relative:
            ci = rotate_z(ci, -np.arctan2(ci[:, 1], ci[:, 0]))
        near = _angle(_mirror(ci)[:, None, :], co[None, :, :]) <= ri[:, None] + ro[None, :] + NEAR * self.width
        return near & ((ri[:, None] / k_in > self.width / 2) | (ro[None, :] / k_out > self.width / 2))

    def _extent(self, cells, partition, corner, size) -> tuple[np.ndarray, np.ndarray]:
        """Centre direction ``(b, 3)`` and angular radius ``(b,)`` of boxes, in the coordinates the rule uses."""
        w, _ = self._directions(cells, partition, corner, size, _CORNERS)
        return w[:, 0], _angle(w[:, :1], w[:, 1:]).max(axis=1)


def _error(fine: np.ndarray, coarse: np.ndarray) -> np.ndarray:
    """The error of a box's estimate on one side: its difference from the lower-order rule's.

    That is the error of the 3-node Gauss rule (degree 5), an upper bound
    for the 4-node one (degree 7) wherever the integrand is smooth on the
    box, which is what :func:`gonio.cellmap.smooth_coordinates` and the
    lobe-width splits of :meth:`_Refinement._too_wide` see to. A check
    against the box's midpoint as well (a lobe between the nodes) errs as
    the midpoint rule does, 1/k^2, and kept boxes splitting long after
    their estimates had converged (at 1e-6, for an error stated at 5e-3).
    """
    return np.abs(fine - coarse)


def _split(pair, box_in, size_in, box_out, size_out, split_in, split_out):
    """Each box into 4 along the sides marked to split (16 when both are)."""
    quarters = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float)
    parts = []
    for k_in in range(4):
        for k_out in range(4):
            use = (split_in | (k_in == 0)) & (split_out | (k_out == 0))
            half_in = np.where(split_in, size_in / 2, size_in)
            half_out = np.where(split_out, size_out / 2, size_out)
            corner_in = box_in + np.where(split_in[:, None], quarters[k_in] * half_in[:, None], 0.0)
            corner_out = box_out + np.where(split_out[:, None], quarters[k_out] * half_out[:, None], 0.0)
            parts.append((pair[use], corner_in[use], half_in[use], corner_out[use], half_out[use]))
    return tuple(np.concatenate(arrays) for arrays in zip(*parts, strict=True))
