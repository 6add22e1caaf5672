"""Linear lookup between cells: each pair of cells keeps its average, values join across edges, none negative."""

import numpy as np
import pytest

from gonio import BRDFTable
from gonio.binning import Directions, Klems, ShirleyChiu, Uniform

PAIRS = [
    (ShirleyChiu(3), Klems("quarter")),
    (Uniform(3, 4), ShirleyChiu(4)),
    (Klems("quarter"), Uniform(4, 6)),
]
IDS = ["sc3-klems", "uniform-sc4", "klems-uniform"]


def random_table(incident, outgoing, rng, zeros=0.3, channels=1):
    """A table of positive values with a share of zero bins (no energy), as sharp as tables get."""
    f = rng.lognormal(0.0, 1.5, (incident.n, outgoing.n, channels)) * (rng.random((incident.n, outgoing.n, 1)) > zeros)
    empty = BRDFTable.empty(incident, outgoing, [str(c) for c in range(1, channels + 1)], 1, "")
    empty.brdf[...] = f
    empty.stats["done"][:] = True
    return empty


def gauss_nodes(k: int = 3):
    """A k x k Gauss-Legendre rule on the unit square of a cell's coordinates (uniform in projected solid angle)."""
    x, w = np.polynomial.legendre.leggauss(k)
    x, w = (x + 1) / 2, w / 2
    u, v = np.meshgrid(x, x, indexing="ij")
    return np.stack([u.ravel(), v.ravel()], -1), np.outer(w, w).ravel()


@pytest.mark.parametrize(("incident", "outgoing"), PAIRS, ids=IDS)
def test_the_mean_over_every_pair_of_cells_is_the_tables_value(incident, outgoing, rng):
    """Per side the value is quadratic across a cell in each coordinate once the other is integrated, so a
    3 x 3 Gauss rule in the cell's own coordinates gives its mean exactly."""
    table = random_table(incident, outgoing, rng, channels=2)
    uv, weights = gauss_nodes(3)
    q = len(weights)
    wi = incident.at(np.repeat(np.arange(incident.n), q), np.tile(uv, (incident.n, 1))).reshape(incident.n, q, 3)
    wo = outgoing.at(np.repeat(np.arange(outgoing.n), q), np.tile(uv, (outgoing.n, 1))).reshape(outgoing.n, q, 3)
    for i in range(incident.n):
        a = np.repeat(wi[i], outgoing.n * q, axis=0)
        b = np.tile(wo.reshape(-1, 3), (q, 1))
        f = table.eval(a, b, "linear").reshape(q, outgoing.n, q, 2)
        mean = np.einsum("a,ajbc,b->jc", weights, f, weights)
        np.testing.assert_allclose(mean, table.brdf[i], rtol=1e-9, atol=1e-12)


def across_edges(partition, rng, m=3000, e=1e-8):
    """Pairs of directions either side of a cell edge, ``e`` of the cell's coordinates from it: ``(k, 3)`` twice."""
    cells = rng.integers(0, partition.n, m)
    v = rng.random(m)
    inside, outside = [], []
    for coordinate in (0, 1):
        near = np.stack([v, v], -1)
        near[:, coordinate] = 1 - e
        nearer = near.copy()
        nearer[:, coordinate] = 1 - 2 * e
        a, b = partition.at(cells, near), partition.at(cells, nearer)
        beyond = a + 2 * (a - b)  # as far past the edge as a is inside
        beyond /= np.linalg.norm(beyond, axis=1, keepdims=True)
        crossed = (partition.cell_of(beyond) != cells) & (beyond[:, 2] > 0)
        inside.append(a[crossed])
        outside.append(beyond[crossed])
    return np.concatenate(inside), np.concatenate(outside)


@pytest.mark.parametrize(("incident", "outgoing"), PAIRS, ids=IDS)
def test_values_join_across_cell_edges_and_are_never_negative(incident, outgoing, rng):
    """Either side of cell edges, on each side of the table: nearest jumps there, linear does not."""
    table = random_table(incident, outgoing, rng)
    scale = table.brdf.max()
    for side, partition, other in (("in", incident, outgoing), ("out", outgoing, incident)):
        a, b = across_edges(partition, rng)
        w = other.at(rng.integers(0, other.n, len(a)), rng.random((len(a), 2)))
        pairs = ((a, w), (b, w)) if side == "in" else ((w, a), (w, b))
        linear = [table.eval(*p, "linear")[:, 0] for p in pairs]
        nearest = [table.eval(*p)[:, 0] for p in pairs]
        assert len(a) > 1000
        assert np.max(np.abs(nearest[0] - nearest[1])) > 0.1 * scale, side  # the edges are there
        assert np.max(np.abs(linear[0] - linear[1])) < 1e-5 * scale, side
        assert min(linear[0].min(), linear[1].min()) >= -1e-12 * scale


def test_a_constant_table_is_constant_and_collimated_incidence_is_the_nearest_direction(rng):
    outgoing = Klems("half")
    flat = random_table(ShirleyChiu(2), outgoing, rng, zeros=0.0)
    flat.brdf[...] = 0.25
    w = outgoing.at(rng.integers(0, outgoing.n, 500), rng.random((500, 2)))
    np.testing.assert_allclose(flat.eval(w, w[::-1], "linear"), 0.25, rtol=1e-12)
    collimated = random_table(Directions.from_degrees([[10, 0], [60, 90]]), outgoing, rng)
    near = np.array(
        [
            np.sin(np.radians(58)) * np.cos(np.radians(88)),
            np.sin(np.radians(58)) * np.sin(np.radians(88)),
            np.cos(np.radians(58)),
        ]
    )
    wi = np.repeat(near[None], 500, axis=0)
    expected = BRDFTable.eval(collimated, np.repeat(collimated.incident.centers[1:], 500, axis=0), w, "linear")
    np.testing.assert_allclose(collimated.eval(wi, w, "linear"), expected)
