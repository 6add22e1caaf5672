"""Incident cells as Dask tasks (a local cluster), sweeps, and tables that do not depend on the executor."""

import numpy as np
import pytest

import gonio
from gonio.cli import main
from gonio.run import simulate_many
from gonio.simulate import BATCH
from gonio.table import BRDFTable

from .conftest import one_line_error

pytest.importorskip("dask.distributed")

RAW = {
    "surface": {"generator": "gaussian", "resolution": 96, "correlation_length": 0.08, "alpha": 0.5},
    "incident": {"resolution": 3},
    "receiver": {"resolution": 8},
    "simulation": {"rays_per_cell": 6000, "max_bounces": 3, "seed": 5},
    "effects": {"fresnel": "conductor", "material": "Au", "channels": "rgb"},
}


def same(a: BRDFTable, b: BRDFTable) -> None:
    np.testing.assert_array_equal(a.brdf, b.brdf)
    np.testing.assert_array_equal(a.stderr, b.stderr)
    for term in a.energy:
        np.testing.assert_array_equal(a.energy[term], b.energy[term])
    np.testing.assert_array_equal(a.stats["rays"], b.stats["rays"])
    np.testing.assert_array_equal(a.stats["segments"], b.stats["segments"])


@pytest.fixture(scope="module")
def threads_table():
    return gonio.simulate(gonio.Scene.from_dict(RAW).replace(threads=2))


@pytest.mark.slow
def test_dask_local_cluster_gives_the_threads_table(threads_table, figure):
    dask_table = gonio.simulate(gonio.Scene.from_dict(RAW), scheduler="local:2")
    assert dask_table.complete
    same(dask_table, threads_table)
    figure("Dask local:2 vs 2 threads", f"{dask_table.incident.n} cells, 3 channels, 3 bounces: equal bit for bit")


@pytest.mark.slow
def test_dask_with_realisations_gives_the_threads_table(figure):
    """Units of one cell on different realisations finish in any order on the workers; they add up in order."""
    raw = {**RAW, "surface": {**RAW["surface"], "realisations": 3}}
    threads = gonio.simulate(gonio.Scene.from_dict(raw).replace(threads=2))
    dask_table = gonio.simulate(gonio.Scene.from_dict(raw), scheduler="local:2")
    same(dask_table, threads)
    np.testing.assert_array_equal(dask_table.stderr_surface, threads.stderr_surface)
    np.testing.assert_array_equal(dask_table.batches, threads.batches)
    figure("Dask local:2 vs 2 threads, 3 realisations", "equal bit for bit, surface errors and batches included")


def test_one_thread_gives_the_two_thread_table(threads_table):
    same(gonio.simulate(gonio.Scene.from_dict(RAW).replace(threads=1)), threads_table)


def test_a_cell_split_over_threads_gives_the_serial_table():
    """A cell of several batches: its batches run in parallel and add up in batch order."""
    raw = {**RAW, "simulation": {**RAW["simulation"], "rays_per_cell": 2 * BATCH + 1000}, "incident": {"resolution": 1}}
    raw["effects"] = {}
    two = gonio.simulate(gonio.Scene.from_dict(raw).replace(threads=2))
    one = gonio.simulate(gonio.Scene.from_dict(raw).replace(threads=1))
    same(two, one)
    assert two.stats["rays"][0] == 2 * BATCH + 1000


@pytest.mark.slow
def test_sweep_on_a_local_cluster_writes_one_table_per_point(in_tmp, capsys):
    (in_tmp / "s.toml").write_text(
        '[surface]\ngenerator = "gaussian"\nresolution = 64\ncorrelation_length = 0.125\n'
        "[incident]\nresolution = 2\n[receiver]\nresolution = 6\n[simulation]\nrays_per_cell = 4000\n"
    )
    (in_tmp / "out").mkdir()
    args = ["sweep", "s.toml", "--vary", "surface.alpha=0.1,0.6", "-o", "out"]  # not quiet: the summary is read
    assert main([*args, "--scheduler", "local:2"]) == 0
    out = capsys.readouterr().out
    paths = [in_tmp / "out" / f"s_surface.alpha={a}.h5" for a in ("0.1", "0.6")]
    tables = [BRDFTable.load(p) for p in paths]
    assert all(t.complete for t in tables)
    assert str(paths[0].relative_to(in_tmp)) in out
    # Each table is its own scene: the smoother surface keeps more light out of the trap (less masking).
    assert tables[0].energy["trapped"].max() < tables[1].energy["trapped"].min()
    assert gonio.Scene.from_toml_text(tables[1].scene).surface["alpha"] == 0.6
    # The same sweep on threads: the same tables.
    assert main([*args, "--overwrite"]) == 0
    for p, t in zip(paths, tables, strict=True):
        same(BRDFTable.load(p), t)


def test_sweep_grid_is_every_combination(in_tmp):
    raw = {**RAW, "simulation": {"rays_per_cell": 500}}
    scenes = [gonio.Scene.from_dict({**raw, "surface": {**raw["surface"], "alpha": a}}) for a in (0.2, 0.4)]
    tables = simulate_many(scenes, [in_tmp / "a.h5", in_tmp / "b.h5"])
    assert [t.complete for t in tables] == [True, True]
    from gonio.cli import _vary, sweep_points

    points = sweep_points({"surface": {}}, [_vary("surface.alpha=0.1,0.2"), _vary("effects.material=Au,Ag")])
    assert [name for name, _ in points] == [
        "surface.alpha=0.1_effects.material=Au",
        "surface.alpha=0.1_effects.material=Ag",
        "surface.alpha=0.2_effects.material=Au",
        "surface.alpha=0.2_effects.material=Ag",
    ]
    assert points[3][1] == {"surface": {"alpha": 0.2}, "effects": {"material": "Ag"}}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["simulate", "--scheduler", "nowhere"], "must be local:N or a scheduler address"),
        (["simulate", "--scheduler", "local:0"], "N >= 1"),
        (["sweep", "--vary", "alpha=0.1"], "SECTION.KEY=V1,V2"),
        (["sweep", "--vary", "surface.alpha="], "SECTION.KEY=V1,V2"),
        (["sweep", "--vary", "surface.alpha=-1"], "surface.alpha"),
        (["sweep", "--vary", "surface.nope=1"], "unknown scene key surface.nope"),
        (["sweep", "--vary", "surface.alpha=0.1", "-o", "missing-dir"], "not a directory"),
    ],
)
def test_bad_scheduler_and_sweep_arguments(in_tmp, capsys, args, message):
    assert message in one_line_error(capsys, main(args))
    assert list(in_tmp.iterdir()) == []


@pytest.mark.slow
def test_a_running_scheduler_by_address_gives_the_threads_table(threads_table):
    """--scheduler tcp://HOST:PORT joins a cluster it did not start, and leaves it running."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, worker_dashboard_address=None) as lc:
        table = gonio.simulate(gonio.Scene.from_dict(RAW), scheduler=lc.scheduler_address)
        same(table, threads_table)
        assert lc.scheduler_address.startswith("tcp://")
        assert lc.status.name == "running"


def test_an_interrupted_sweep_keeps_finished_tables_and_resumes(in_tmp, capsys, monkeypatch):
    (in_tmp / "s.toml").write_text(
        '[surface]\ngenerator = "gaussian"\nresolution = 32\ncorrelation_length = 0.25\n'
        "[incident]\nresolution = 2\n[receiver]\nresolution = 4\n[simulation]\nrays_per_cell = 1000\nthreads = 1\n"
    )
    (in_tmp / "full").mkdir()
    (in_tmp / "cut").mkdir()
    vary = ["--vary", "surface.alpha=0.2,0.5"]  # not quiet: the summary is read
    assert main(["sweep", "s.toml", "-o", "full", *vary]) == 0
    real_store, stored = BRDFTable.store, []

    def store_then_interrupt(table, cell, estimates, moments):
        real_store(table, cell, estimates, moments)
        stored.append(cell)
        if len(stored) == 6:  # the first point's 4 cells and 2 of the second's
            raise KeyboardInterrupt

    monkeypatch.setattr(BRDFTable, "store", store_then_interrupt)
    assert main(["sweep", "s.toml", "-o", "cut", *vary]) == 130
    names = ["s_surface.alpha=0.2.h5", "s_surface.alpha=0.5.h5"]
    assert (in_tmp / "cut" / names[0]).exists()  # finished as soon as its last cell was in
    assert (in_tmp / "cut" / (names[1] + ".partial")).exists()
    monkeypatch.setattr(BRDFTable, "store", real_store)
    capsys.readouterr()
    assert main(["sweep", "s.toml", "-o", "cut", *vary, "--resume"]) == 0
    assert "1 finished before" in capsys.readouterr().out
    for name in names:
        same(BRDFTable.load(in_tmp / "cut" / name), BRDFTable.load(in_tmp / "full" / name))
