"""BRDFTable: HDF5 schema (DESIGN §7), round trip, lookup."""

import h5py
import numpy as np
import pytest

from gonio import BRDFTable, GonioError, Scene
from gonio.vec import spherical

from .conftest import run


@pytest.fixture(scope="module")
def table():
    return run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 0.125, "alpha": 0.4},
            "incident": {"resolution": 3},
            "receiver": {"resolution": 6},
            "simulation": {"rays_per_cell": 3000, "max_bounces": 2},
        }
    )


def test_schema(table, tmp_path):
    path = table.save(tmp_path / "t.h5")
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "gonio.brdf"
        assert f.attrs["format_version"] == 1
        assert f.attrs["units"] == "1/sr"
        assert bool(f.attrs["complete"]) is True
        for key in ("gonio_version", "created", "scene"):
            assert key in f.attrs
        assert "[surface]" in f.attrs["scene"]
        assert f["brdf"].shape == (9, 36, 1)
        assert f["stderr"].shape == (9, 36, 1)
        assert f["brdf"].chunks == (1, 36, 1)
        assert f["brdf"].compression == "gzip"
        assert f["channels"].shape == (1,)
        for side, n in (("incident", 9), ("outgoing", 36)):
            g = f[side]
            assert g.attrs["scheme"] == "shirley-chiu"
            cells = ["theta_lo", "theta_hi", "phi_lo", "phi_hi", "theta_center", "phi_center"]
            for name in [*cells, "solid_angle", "projected_solid_angle"]:
                assert g[name].shape == (n,)
        for term in ("reflected", "absorbed", "trapped", "unresolved"):
            assert f["energy"][term].shape == (9, 1)
        assert f["energy/by_bounce"].shape == (9, 2, 1)
        for name in ("rays", "segments", "seconds", "done"):
            assert f["stats"][name].shape == (9,)
        assert f["stats/done"][()].all()
        assert np.all(f["stats/segments"][()] >= f["stats/rays"][()])


def test_round_trip(table, tmp_path):
    back = BRDFTable.load(table.save(tmp_path / "t.h5"))
    np.testing.assert_array_equal(back.brdf, table.brdf)
    np.testing.assert_array_equal(back.stderr, table.stderr)
    for term in table.energy:
        np.testing.assert_array_equal(back.energy[term], table.energy[term])
    for name in table.stats:
        np.testing.assert_array_equal(back.stats[name], table.stats[name])
    assert back.incident.same_as(table.incident)
    assert back.outgoing.same_as(table.outgoing)
    assert back.scene == table.scene
    assert back.complete
    assert list(back.channels) == ["1"]


def test_save_refuses_to_overwrite(table, tmp_path):
    table.save(tmp_path / "t.h5")
    with pytest.raises(GonioError, match="exists"):
        table.save(tmp_path / "t.h5")
    table.save(tmp_path / "t.h5", overwrite=True)
    assert not (tmp_path / "t.h5.partial").exists()


def test_eval_is_the_value_of_the_cells_holding_the_directions(table):
    wi, wo = table.incident.centers, table.outgoing.centers
    f = table.eval(wi[:, None, :], wo[None, :, :])
    assert f.shape == (9, 36, 1)
    np.testing.assert_array_equal(f, table.brdf)
    # Any direction inside the same cell gives the same value (nearest cell, no interpolation).
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(
        table.eval(table.incident.sample(4, 10, rng), table.outgoing.sample(7, 10, rng)),
        np.repeat(table.brdf[4, 7][None], 10, axis=0),
    )
    below = np.array([0.3, 0.0, -0.95])
    np.testing.assert_array_equal(table.eval(wi[0], below), [0.0])
    assert np.isnan(table.eval(wi[0], [0.0, 0.0, 0.0])).all()
    assert np.isnan(table.eval([np.nan, 0.0, 1.0], wo[0])).all()
    assert table.eval(spherical(0.3, 1.0), spherical(0.5, 4.0)).shape == (1,)


def test_albedo_is_the_reflected_energy(table):
    np.testing.assert_allclose(table.albedo(), table.energy["reflected"], rtol=1e-12)
    assert np.all(table.albedo() <= 1 + 1e-12)


def test_relative_error_covers_the_bright_bins(table):
    rel = table.relative_error(mass=0.9)
    assert rel.shape == (9, 1)
    assert np.all((rel > 0) & (rel < 1))
    assert np.all(table.relative_error(mass=0.5) <= rel)


def test_loading_foreign_or_broken_files_fails_cleanly(tmp_path):
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(GonioError, match="not a readable HDF5"):
        BRDFTable.load(tmp_path / "text.h5")
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(GonioError, match="not a gonio table"):
        BRDFTable.load(tmp_path / "foreign.h5")
    with pytest.raises(GonioError, match="does not exist"):
        BRDFTable.load(tmp_path / "missing.h5")


def test_rays_per_bin_sum_to_the_reflected_rays(table):
    table = run(Scene.from_toml_text(table.scene).to_dict() | {"effects": {"pool": "none"}})  # each pair's own rays
    reached = table.rays_per_bin()
    np.testing.assert_allclose(reached.sum(axis=1), table.energy["reflected"] * table.stats["rays"][:, None], rtol=1e-9)
    np.testing.assert_allclose(reached, np.round(reached), atol=1e-6)  # whole rays with unit weights


def test_a_klems_table_keeps_its_basis_through_the_file(tmp_path):
    """Klems cells on both sides: the basis' name in the file, the same cells back, closure kept."""
    table = run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 0.125, "alpha": 0.4},
            "incident": {"scheme": "klems", "resolution": "quarter"},
            "receiver": {"scheme": "klems", "resolution": "half"},
            "simulation": {"rays_per_cell": 2000},
        }
    )
    path = table.save(tmp_path / "k.h5")
    with h5py.File(path) as f:
        assert f["incident"].attrs["scheme"] == "klems"
        assert f["incident"].attrs["resolution"] == "quarter"
        assert f["outgoing"].attrs["resolution"] == "half"
    back = BRDFTable.load(path)
    assert (back.incident.n, back.outgoing.n) == (41, 73)
    assert back.incident.same_as(table.incident)
    assert back.outgoing.same_as(table.outgoing)
    np.testing.assert_array_equal(back.brdf, table.brdf)
    assert np.abs(back.energy_closure()).max() < 1e-9
