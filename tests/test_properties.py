"""Property-based tests (hypothesis): partitions and table lookup for any resolution, cell and direction."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gonio.binning import ShirleyChiu, Uniform
from gonio.table import BRDFTable

# derandomize: the same examples on every run, so CI never turns red on a fresh draw (run with
# --hypothesis-seed=random to explore).
FAST = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])

partitions = st.one_of(
    st.builds(ShirleyChiu, st.integers(1, 48)),
    st.builds(Uniform, st.integers(1, 24), st.integers(1, 48)),
)
# uv strictly inside a cell: on an edge a direction belongs to either neighbour.
inner = st.floats(1e-6, 1 - 1e-6)


def hemisphere(u, v):
    """A direction on the closed upper hemisphere from two numbers in [0, 1]: z = u, azimuth 2 pi v."""
    s = np.sqrt(1 - u * u)
    return np.array([s * np.cos(2 * np.pi * v), s * np.sin(2 * np.pi * v), u])


unit = st.floats(0.0, 1.0)


@FAST
@given(partitions)
def test_solid_angles_sum_to_2_pi_and_projected_to_pi(part):
    assert part.solid_angle.sum() == pytest.approx(2 * np.pi, rel=1e-12)
    assert part.projected_solid_angle.sum() == pytest.approx(np.pi, rel=1e-12)
    assert (part.solid_angle > 0).all()
    assert (part.projected_solid_angle > 0).all()


@FAST
@given(partitions, st.data())
def test_cell_to_direction_to_cell_round_trip(part, data):
    cells = np.array(data.draw(st.lists(st.integers(0, part.n - 1), min_size=1, max_size=20)))
    uv = np.array([[data.draw(inner), data.draw(inner)] for _ in cells])
    w = part.at(cells, uv)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, rtol=1e-12)
    assert (w[:, 2] >= 0).all()
    np.testing.assert_array_equal(part.cell_of(w), cells)


@FAST
@given(partitions, st.lists(st.tuples(unit, unit), min_size=1, max_size=30))
def test_direction_to_cell_to_direction_stays_in_the_cell(part, uvs):
    """Any direction on the hemisphere (the pole and the horizon included) falls in a cell whose bounds hold it."""
    w = np.array([hemisphere(u, v) for u, v in uvs])
    cells = part.cell_of(w)
    assert ((cells >= 0) & (cells < part.n)).all()
    theta = np.arccos(np.clip(w[:, 2], -1, 1))
    assert (theta >= part.theta_lo[cells] - 1e-9).all()
    assert (theta <= part.theta_hi[cells] + 1e-9).all()
    # The cell's own centre maps back to it.
    np.testing.assert_array_equal(part.cell_of(part.centers[cells]), cells)


@FAST
@given(partitions, st.integers(0, 10_000), st.integers(1, 300))
def test_sampled_directions_lie_in_their_cell(part, seed, n):
    cell = seed % part.n
    w = part.sample(cell, n, np.random.default_rng(seed))
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, rtol=1e-12)
    assert (part.cell_of(w) == cell).all()


def random_table(incident, outgoing, seed):
    table = BRDFTable.empty(incident, outgoing, ["r", "g"], 1, scene="")
    table.brdf[:] = np.random.default_rng(seed).random(table.brdf.shape)
    table.stats["done"][:] = True
    return table


TABLE = random_table(ShirleyChiu(4), Uniform(5, 12), 1)


@FAST
@given(st.lists(st.tuples(unit, unit, unit, unit), min_size=1, max_size=40))
def test_eval_is_the_entry_of_the_cells_holding_the_directions(pairs):
    wi = np.array([hemisphere(a, b) for a, b, _, _ in pairs])
    wo = np.array([hemisphere(c, d) for _, _, c, d in pairs])
    f = TABLE.eval(wi, wo)
    assert f.shape == (len(pairs), 2)
    np.testing.assert_array_equal(f, TABLE.brdf[TABLE.incident.cell_of(wi), TABLE.outgoing.cell_of(wo)])
    # Length does not matter, only direction.
    np.testing.assert_array_equal(TABLE.eval(3 * wi, 0.5 * wo), f)


@FAST
@given(
    arrays(np.float64, (8, 3), elements=st.floats(-1e6, 1e6)), arrays(np.float64, (8, 3), elements=st.floats(-1e6, 1e6))
)
def test_eval_of_any_vectors_is_an_entry_zero_or_nan(wi, wo):
    """Below the horizon 0, zero vectors nan, anything else a table entry: never an error, never a made-up value."""
    f = TABLE.eval(wi, wo)
    zero = ~np.any(wi != 0, axis=1) | ~np.any(wo != 0, axis=1)
    below = (wi[:, 2] < 0) | (wo[:, 2] < 0)
    assert np.isnan(f[zero]).all()
    assert (f[~zero & below] == 0).all()
    ok = ~zero & ~below
    entries = TABLE.brdf[TABLE.incident.cell_of(wi[ok]), TABLE.outgoing.cell_of(wo[ok])]
    np.testing.assert_array_equal(f[ok], entries)
