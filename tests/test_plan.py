"""The plan: stages on and off as the scene says, the budget, storage in the table, calibration."""

import json

import gonio
from gonio.cli import main
from gonio.plan import make_plan
from gonio.simulate import BATCH, calibrate

from .conftest import run

SMALL = {
    "surface": {"generator": "gaussian", "resolution": 32, "correlation_length": 0.25, "alpha": 0.4},
    "incident": {"resolution": 2},
    "receiver": {"resolution": 4},
    "simulation": {"rays_per_cell": 500},
}


def on(plan) -> dict:
    return {s.name: s.on for s in plan.stages}


def test_default_scene_runs_only_what_it_asks_for():
    plan = make_plan(gonio.Scene.default(), BATCH)
    assert on(plan) == {
        "surface": True,
        "tracing": True,
        "multiple scattering": False,
        "fresnel": False,
        "spectral channels": False,
        "lambertian facets": False,
        "accuracy target": False,
        "quasi-Monte Carlo": False,
        "transmission": False,
        "isotropic symmetry": False,
        "rgl layout": False,
        "realisations": False,
        "surface error": True,
        "symmetries of the material": True,  # an isotropic Gaussian process: bins pooled over the 8 maps of the square
    }
    assert plan.rays == (64 * 100_000, 64 * 100_000)
    assert plan.facets == 2 * 256 * 256
    assert plan.channels == 1


def test_effects_switch_their_stages_on():
    scene = gonio.Scene.from_dict(
        SMALL
        | {
            "simulation": {"rays_per_cell": 500, "max_bounces": 4, "target_error": 0.1},
            "effects": {"fresnel": "conductor", "material": "Cu"},
        }
    )
    plan = make_plan(scene, BATCH)
    stages = on(plan)
    assert stages["multiple scattering"]
    assert stages["fresnel"]
    assert stages["spectral channels"]
    assert stages["accuracy target"]
    assert not stages["lambertian facets"]
    assert plan.rays == (4 * 500, 4 * 500 * 100)
    plan.calibrated(calibrate(scene, rays=200))
    assert plan.calibration["rays_per_second"] > 0
    assert 0 < plan.seconds[0] <= plan.seconds[1]


def test_every_table_stores_its_plan(tmp_path):
    table = run(SMALL | {"effects": {"facet": "lambertian", "albedo": 0.5}})
    table.save(tmp_path / "t.h5")
    stored = json.loads(gonio.BRDFTable.load(tmp_path / "t.h5").plan)
    assert {s["name"]: s["on"] for s in stored["stages"]}["lambertian facets"]
    assert stored["rays"] == [2000, 2000]


def test_plan_command(in_tmp, capsys):
    (in_tmp / "s.toml").write_text("[surface]\ngenerator = 'flat'\nresolution = 8\n[simulation]\nrays_per_cell = 300\n")
    assert main(["plan", "s.toml"]) == 0
    out = capsys.readouterr().out
    assert "off  fresnel" in out
    assert "time: about" in out
    assert main(["plan", "s.toml", "--json", "--no-calibrate"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["seconds"] is None
    assert report["rays"] == [64 * 300, 64 * 300]


def test_bounces_that_are_not_needed_are_not_traced():
    """On a flat mirror every ray leaves after one hit: max_bounces = 8 traces exactly what 1 does."""
    flat = {"generator": "flat", "resolution": 8}
    one = run(SMALL | {"surface": flat})
    eight = run(SMALL | {"surface": flat, "simulation": {"rays_per_cell": 500, "max_bounces": 8}})
    assert one.stats["segments"].tolist() == eight.stats["segments"].tolist()
    assert one.stats["segments"].sum() == 2 * one.stats["rays"].sum()  # the way down, and the way out
