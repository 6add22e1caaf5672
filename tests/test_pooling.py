"""Pooling over the material's symmetries: which maps carry cells onto cells, and what a pooled table holds."""

import h5py
import numpy as np
import pytest

import gonio
from gonio import pooling
from gonio.binning import make_partition
from gonio.plan import make_plan
from gonio.vec import spherical

from .conftest import run

GAUSSIAN = {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.4}


def table_of(surface=GAUSSIAN, incident=3, receiver=8, rays=4000, **effects):
    return run(
        {
            "surface": surface,
            "incident": {"resolution": incident},
            "receiver": {"resolution": receiver},
            "simulation": {"rays_per_cell": rays},
            "effects": effects,
        }
    )


@pytest.mark.parametrize(
    ("scheme", "resolution"), [("shirley-chiu", 4), ("shirley-chiu", 5), ("uniform", [3, 8]), ("klems", "full")]
)
def test_the_maps_of_the_square_move_cell_centres_as_they_move_directions(scheme, resolution):
    cells = make_partition(scheme, resolution)
    for name, matrix in pooling.D4.items():
        perm = pooling.cell_map(cells, matrix)
        assert perm is not None, name
        assert sorted(perm) == list(range(cells.n))
        w = cells.at(np.arange(cells.n), np.full((cells.n, 2), 0.37))  # a point inside every cell
        moved = np.concatenate([w[:, :2] @ np.asarray(matrix, float).T, w[:, 2:]], 1)
        np.testing.assert_array_equal(cells.cell_of(moved), perm)
        np.testing.assert_allclose(cells.projected_solid_angle[perm], cells.projected_solid_angle, rtol=1e-12)


def test_a_map_that_splits_cells_is_refused():
    assert pooling.cell_map(make_partition("uniform", [3, 6]), pooling.D4["turn_90"]) is None  # 6 azimuths: 60 deg
    assert pooling.cell_map(make_partition("uniform", [3, 6]), pooling.D4["turn_180"]) is not None
    assert pooling.cell_map(make_partition("uniform", [3, 6]), pooling.D4["mirror_diagonal"]) is None


def test_collimated_directions_map_onto_directions():
    from gonio.binning import Directions

    in_plane = Directions.from_degrees([[0.0, 0.0], [30.0, 0.0], [60.0, 0.0]])
    np.testing.assert_array_equal(pooling.cell_map(in_plane, pooling.D4["mirror_y"]), [0, 1, 2])
    assert pooling.cell_map(in_plane, pooling.D4["mirror_x"]) is None  # (30, 180) is not among them
    pair = Directions.from_degrees([[30.0, 0.0], [30.0, 90.0]])
    np.testing.assert_array_equal(pooling.cell_map(pair, pooling.D4["mirror_diagonal"]), [1, 0])
    table = run(
        {
            "surface": GAUSSIAN,
            "incident": {"scheme": "directions", "directions": [[0.0, 0.0], [40.0, 0.0]]},
            "receiver": {"resolution": 8},
            "simulation": {"rays_per_cell": 4000},
        }
    )
    assert table.pooling["symmetries"] == ["identity", "mirror_y"]
    po = pooling.cell_map(table.outgoing, pooling.D4["mirror_y"])
    np.testing.assert_allclose(table.brdf[:, po], table.brdf, rtol=1e-12, atol=1e-15)  # the lobe's mirror halves


def test_the_process_decides_the_symmetries():
    iso = pooling.process_symmetries(GAUSSIAN)
    assert set(iso) == set(pooling.D4)
    aniso = pooling.process_symmetries(GAUSSIAN | {"alpha": [0.1, 0.4]})
    assert set(aniso) == {"identity", "turn_180", "mirror_x", "mirror_y"}
    assert set(pooling.process_symmetries(GAUSSIAN | {"alpha": [0.1, 0.4], "rotation": 45.0})) == {
        "identity",
        "turn_180",
        "mirror_diagonal",
        "mirror_antidiagonal",
    }
    # turned by 30 deg: its mirrors are no maps of the square; the half turn holds for any stationary Gaussian field
    assert set(pooling.process_symmetries(GAUSSIAN | {"alpha": [0.1, 0.4], "rotation": 30.0})) == {
        "identity",
        "turn_180",
    }
    assert set(pooling.process_symmetries({"generator": "v_grooves", "facet_angle": [30.0, 60.0]})) == {
        "identity",
        "mirror_x",
    }
    assert pooling.process_symmetries({"generator": "file"}) == ("identity",)


def images(table, name):
    cells_in, cells_out = table.incident, table.outgoing
    return pooling.cell_map(cells_in, pooling.D4[name]), pooling.cell_map(cells_out, pooling.D4[name])


def test_a_pooled_table_has_the_symmetries_exactly_and_agrees_with_its_unpooled_self(figure):
    table = table_of(GAUSSIAN | {"realisations": 6}, rays=24_000)
    assert table.pooling["symmetries"][0] == "identity"
    assert table.pooling["elements"] == 8
    for name in pooling.D4:
        pi, po = images(table, name)
        np.testing.assert_allclose(table.brdf[pi][:, po], table.brdf, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(table.stderr_surface[pi][:, po], table.stderr_surface, rtol=1e-9, atol=1e-15)
    u = table.unpooled
    use = u["brdf"] > 0.05 * u["brdf"].max()
    z = (table.brdf - u["brdf"])[use] / u["stderr_surface"][use]
    shrink = np.median(table.stderr_surface[use] / u["stderr_surface"][use])
    assert np.sqrt(np.mean(z**2)) < 1.2  # the pooled estimate is within the unpooled one's error
    assert 0.2 < shrink < 0.9  # pooling lowers the error, by less than sqrt(8): the images are not independent
    # closure of the pooled energy books, per incident cell
    e = table.energy
    np.testing.assert_allclose(e["reflected"] + e["absorbed"] + e["trapped"] + e["unresolved"], 1.0, atol=1e-12)
    assert table.images.max() == 8
    assert table.images.min() >= 2
    figure(
        "pooled against unpooled",
        f"rms z {np.sqrt(np.mean(z**2)):.2f} over {z.size} bins; median surface error pooled / unpooled {shrink:.2f}",
    )


def test_reciprocity_pools_both_sides_when_they_have_the_same_cells():
    table = table_of(incident=4, receiver=4, rays=5000)
    assert "reciprocity" in table.pooling["symmetries"]
    assert table.pooling["elements"] == 16
    np.testing.assert_allclose(table.brdf, table.brdf.transpose(1, 0, 2), rtol=1e-12, atol=1e-15)
    check = table.reciprocity_error()  # of the traced pairs themselves, not of their reciprocal mean
    assert check.dof > 20
    assert check.relative > 0
    assert 0.5 < check.chi2 / check.dof < 1.6
    assert "reciprocity" not in table_of(incident=4, receiver=8, rays=500).pooling["symmetries"]


def test_a_flat_mirror_stays_a_mirror():
    table = table_of({"generator": "flat", "resolution": 8}, incident=4, receiver=4, rays=2000)
    w = table.incident.centers
    mirror = table.outgoing.cell_of(w * np.array([-1.0, -1.0, 1.0]))
    P = table.outgoing.projected_solid_angle
    np.testing.assert_allclose(table.brdf[np.arange(table.incident.n), mirror, 0] * P[mirror], 1.0, atol=1e-12)


def test_surfaces_without_the_symmetry_and_the_key_are_never_pooled(tmp_path):
    hf = gonio.Heightfield.gaussian(resolution=64, correlation_length=1 / 8, alpha=0.4, seed=2)
    np.save(tmp_path / "h.npy", hf.height)
    measured = table_of({"generator": "file", "path": str(tmp_path / "h.npy")}, incident=4, receiver=4, rays=500)
    assert measured.pooling == {}
    assert measured.unpooled == {}
    off = table_of(rays=500, pool="none")
    assert off.pooling == {}
    assert off.images is None
    turned = table_of(GAUSSIAN | {"alpha": [0.2, 0.5], "rotation": 30.0}, rays=500)
    assert turned.pooling["symmetries"] == ["identity", "turn_180"]
    stages = {s.name: s for s in make_plan(gonio.Scene.from_dict({"effects": {"pool": "none"}}), 1 << 10).stages}
    assert not stages["symmetries of the material"].on
    assert "pool = 'none'" in stages["symmetries of the material"].detail
    stages = {s.name: s for s in make_plan(gonio.Scene.default(), 1 << 10).stages}
    assert stages["symmetries of the material"].on


def test_a_pooled_table_keeps_both_through_its_file(tmp_path, in_tmp):
    from gonio.cli import main

    scene = tmp_path / "s.toml"
    scene.write_text(
        '[surface]\ngenerator = "gaussian"\nresolution = 64\ncorrelation_length = 0.125\nalpha = 0.4\n'
        "[incident]\nresolution = 3\n[receiver]\nresolution = 8\n[simulation]\nrays_per_cell = 3000\n"
    )
    assert main(["simulate", str(scene), "-o", "t.h5", "--quiet"]) == 0
    with h5py.File("t.h5", "r") as f:
        assert "unpooled/brdf" in f
        assert "pooling/images" in f
        assert "pooling" in f.attrs
        pooled, alone = f["brdf"][()], f["unpooled/brdf"][()]
    back = gonio.BRDFTable.load("t.h5")
    np.testing.assert_array_equal(back.brdf, pooled)
    np.testing.assert_array_equal(back.unpooled["brdf"], alone)
    assert not np.array_equal(pooled, alone)
    again = back.save(tmp_path / "again.h5")
    np.testing.assert_array_equal(gonio.BRDFTable.load(again).unpooled["brdf"], alone)
    wi, wo = spherical(0.4, 0.3), spherical(0.5, 3.0)
    assert np.isfinite(back.eval(wi, wo)).all()


def test_the_calibration_measures_the_pooled_error():
    """The plan's calibration traces the images of its cells: its errors are the pooled table's, below each pair's own."""
    from gonio.simulate import calibrate

    raw = {
        "surface": GAUSSIAN | {"realisations": 4},
        "incident": {"resolution": 4},
        "receiver": {"resolution": 8},
        "simulation": {"rays_per_cell": 4000, "target_error": 0.02, "target_error_kind": "surface"},
    }
    pooled = calibrate(gonio.Scene.from_dict(raw), rays=4000)
    alone = calibrate(gonio.Scene.from_dict(raw | {"effects": {"pool": "none"}}), rays=4000)
    assert pooled["pooled"]
    assert not alone["pooled"]
    assert pooled["traced_cells"] > len(pooled["cells"])  # the images of the calibration cells
    assert np.all(np.array(pooled["surface_floor"]) < np.array(alone["surface_floor"]))
