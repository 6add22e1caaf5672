"""The error of the material: surface errors against independent surfaces, realisations, warnings.

Every statistical claim here is checked against independent repetitions
(other surface seeds), never against the code's own formula for it.
"""

from pathlib import Path

import numpy as np
import pytest

import gonio
from gonio.checkpoint import TableWriter
from gonio.cli import main
from gonio.mesh import build_tile
from gonio.run import Run, SurfaceWarning
from gonio.tracer import Tracer

from .conftest import one_line_error, run


def gaussian(seed=0, resolution=128, samples=4, alpha=0.3, **extra) -> dict:
    return {
        "generator": "gaussian",
        "resolution": resolution,
        "correlation_length": samples / resolution,
        "alpha": alpha,
        "seed": seed,
        **extra,
    }


def collimated(surface: dict, rays=40_000, receiver=16, seed=0, **simulation) -> dict:
    return {
        "surface": surface,
        "incident": {"scheme": "directions", "directions": [[0.0, 0.0], [50.0, 0.0]]},
        "receiver": {"resolution": receiver},
        "simulation": {"rays_per_cell": rays, "seed": seed, **simulation},
    }


def lobe(f: np.ndarray, P: np.ndarray, mass=0.9) -> np.ndarray:
    """Bins holding ``mass`` of the energy of the mean lobe ``f (n_out,)``."""
    e = f * P
    order = np.argsort(-e)
    return order[(np.cumsum(e[order]) - e[order]) < mass * e.sum()]


def spread_ratios(tables, error="surface"):
    """Per incident cell: spread of f_ij over the tables / their mean reported error, over the lobe bins."""
    f = np.array([t.brdf[..., 0] for t in tables])
    s = np.array([t.errors(error)[..., 0] for t in tables])
    P = tables[0].outgoing.projected_solid_angle
    out = []
    for i in range(f.shape[1]):
        bins = lobe(f[:, i].mean(0), P)
        out.append(f[:, i].std(0, ddof=1)[bins] / s[:, i].mean(0)[bins])
    return out


def test_surface_error_matches_the_spread_between_independent_surfaces(figure):
    """Eight surfaces of one process: f_ij scatters as /stderr_surface says, several times what /stderr says.

    With 8 surfaces the spread has 7 degrees of freedom: a right error bar
    gives a median ratio of about 0.95 (the median of sqrt(chi2_7 / 7)) and
    an RMS ratio of 1.
    """
    tables = [run(collimated(gaussian(seed))) for seed in range(8)]
    assert tables[0].has_surface_error
    assert tables[0].surface_error["pieces"] >= 32
    for theta, surface, mc in zip((0, 50), spread_ratios(tables), spread_ratios(tables, "mc"), strict=True):
        median, rms = np.median(surface), np.sqrt(np.mean(surface**2))
        figure(
            f"8 surfaces, theta_i {theta}",
            f"spread / stderr_surface median {median:.3f}, RMS {rms:.3f} over {len(surface)} lobe bins; "
            f"spread / stderr (Monte Carlo) median {np.median(mc):.2f}",
        )
        assert 0.8 < median < 1.2
        assert 0.85 < rms < 1.2
        assert np.median(mc) > 1.3  # the Monte Carlo error alone misses the surface


def test_realisations_are_pieces_too(figure):
    """A period of 2 correlation lengths has no blocks to spare; 16 realisations make the surface error."""
    surface = gaussian(resolution=32, samples=16, realisations=16)
    one = Run(gonio.Scene.from_dict(collimated({**surface, "realisations": 1}))).pieces
    assert not one.estimable
    assert one.count == 1
    tables = [run(collimated({**surface, "seed": seed}, rays=32_000, receiver=8)) for seed in range(6)]
    assert tables[0].surface_error["pieces"] == 16
    ratios = np.concatenate(spread_ratios(tables))
    figure(
        "6 x 16 realisations of 2 x 2 correlation lengths", f"spread / stderr_surface median {np.median(ratios):.3f}"
    )
    assert 0.7 < np.median(ratios) < 1.3


def test_realisations_give_the_mean_of_their_surfaces():
    """The table of N realisations is the mean of N tables, one per surface, each on its share of the rays."""
    raw = collimated(gaussian(realisations=3), rays=30_000, receiver=8)
    scene = gonio.Scene.from_dict(raw)
    table = gonio.simulate(scene)
    r = Run(scene)
    units = [r.job(i, k).run(Tracer(build_tile(scene.heightfield(k)))) for k in range(3) for i in range(2)]
    assert [u.rays for u in units] == [10_000] * 6
    for i in range(2):
        mean = np.mean([u.brdf for u in units if u.cell == i], axis=0)
        np.testing.assert_allclose(table.unpooled["brdf"][i], mean, rtol=1e-12, atol=1e-14)  # before pooling
    heights = [scene.heightfield(k).height for k in range(3)]
    assert not np.array_equal(heights[0], heights[1])
    assert not np.array_equal(heights[1], heights[2])
    single = gonio.Scene.from_dict({**raw, "surface": {**raw["surface"], "realisations": 1}})
    np.testing.assert_array_equal(single.heightfield().height, heights[0])  # realisation k whatever N


def test_a_deterministic_surface_has_its_monte_carlo_error_as_surface_error():
    t = run(collimated({"generator": "v_grooves", "facet_angle": 30.0, "grooves": 4}, rays=4000, receiver=8))
    assert t.has_surface_error
    assert t.surface_error["kind"] == "deterministic"
    np.testing.assert_array_equal(t.stderr_surface, t.stderr)


def test_albedo_surface_error_follows_the_spread_between_surfaces(figure):
    """The energy terms' surface errors: the albedo of 16 surfaces at grazing incidence (masking varies most)."""
    raw = gaussian(alpha=0.8)
    tables = [
        run(
            {
                **collimated({**raw, "seed": s}, rays=20_000),
                "incident": {"scheme": "directions", "directions": [[75.0, 0.0]]},
            }
        )
        for s in range(16)
    ]
    albedo = np.array([t.albedo()[0, 0] for t in tables])
    reported = np.mean([t.albedo_stderr("surface")[0, 0] for t in tables])
    binomial = np.sqrt(albedo.mean() * (1 - albedo.mean()) / 20_000)  # the rays' part alone
    figure(
        "albedo at 75 deg, alpha 0.8, 16 surfaces",
        f"spread {albedo.std(ddof=1):.4f}, surface error {reported:.4f} (binomial Monte Carlo {binomial:.4f})",
    )
    assert 0.6 < albedo.std(ddof=1) / reported < 1.6
    assert np.allclose([t.energy["reflected"][0, 0] for t in tables], albedo)
    assert reported > 1.2 * binomial  # one surface's masking is not the material's


# -- what comparisons make of it ----------------------------------------------------------


@pytest.fixture(scope="module")
def surfaces():
    """Six independent surfaces of Beckmann alpha 0.3 (Shirley-Chiu 3 x 3 incident cells)."""
    return [
        gonio.simulate(
            gonio.Scene.from_dict(
                {
                    "surface": gaussian(seed, alpha=0.3),
                    "incident": {"resolution": 3},
                    "receiver": {"resolution": 12},
                    "simulation": {"rays_per_cell": 40_000, "seed": seed},
                    # each bin alone: pooled over its 8 images, the error is small enough to show that a mesh of
                    # 4 samples per correlation length is not quite Beckmann (20 surfaces: chi2/dof 6.3 of their mean)
                    "effects": {"pool": "none"},
                }
            )
        )
        for seed in range(6)
    ]


def test_compare_uses_the_surface_error_and_the_generating_model_passes(surfaces, figure):
    beckmann = gonio.models.MicrofacetBRDF(gonio.models.Beckmann(0.3))
    surface = [gonio.compare.compare(t, beckmann, grid=gonio.compare.GRID) for t in surfaces]
    mc = [gonio.compare.compare(t, beckmann, error="mc", grid=gonio.compare.GRID) for t in surfaces]
    assert all(c.error == "surface" for c in surface)
    assert all(c.error == "mc" for c in mc)
    chi2 = [c.overall["chi2_per_dof"] for c in surface]
    figure(
        "Beckmann 0.3 against its own surfaces",
        f"chi2/dof with the surface error {np.round(chi2, 2).tolist()}; "
        f"with the Monte Carlo error {min(c.overall['chi2_per_dof'] for c in mc):.2f}..",
    )
    assert 0.6 < np.mean(chi2) < 1.4
    assert np.mean([c.overall["chi2_per_dof"] for c in mc]) > 1.3 * np.mean(chi2)
    assert all(np.isnan(c.overall["p_value"]) for c in surface)  # bins that share a surface are not independent
    o = surface[0].overall
    assert o["surface_l2"] > 0
    assert o["noise_l2"] > 0


def test_fitted_roughness_errors_follow_the_spread_between_surfaces(surfaces, figure):
    """The surface error moves every bin of a surface together; the fitted alpha's error bar must hold that."""
    fits = [gonio.fit(t, "beckmann", grid=gonio.compare.GRID) for t in surfaces]  # the errors, not the quadrature
    mc = [gonio.fit(t, "beckmann", error="mc", grid=gonio.compare.GRID) for t in surfaces]
    alpha = np.array([f.params["alpha"] for f in fits])
    reported = np.mean([f.stderr["alpha"] for f in fits])
    figure(
        "fitted alpha over 6 surfaces",
        f"mean {alpha.mean():.4f}, spread {alpha.std(ddof=1):.4f}; reported surface {reported:.4f}, "
        f"Monte Carlo {np.mean([f.stderr['alpha'] for f in mc]):.5f}",
    )
    assert 0.5 < alpha.std(ddof=1) / reported < 2.0
    assert np.mean([f.stderr["alpha"] for f in mc]) < reported / 4
    assert abs(alpha.mean() - 0.3) < 3 * reported  # the mean of unbiased surfaces


def test_a_fitted_ratio_error_follows_the_spread_between_surfaces(figure):
    """alpha_x / alpha_y of anisotropic Beckmann, with the parameters' covariance, over 6 independent surfaces."""
    fits = []
    for seed in range(6):
        raw = {
            "surface": gaussian(seed, alpha=[0.2, 0.4]),
            "incident": {"resolution": 3},
            "receiver": {"resolution": 12},
            "simulation": {"rays_per_cell": 40_000, "seed": seed},
            "effects": {"pool": "none"},  # pooled over its axes' mirrors the fitted axis would be x exactly
        }
        fits.append(gonio.fit(gonio.simulate(gonio.Scene.from_dict(raw)), "beckmann-aniso", grid=gonio.compare.GRID))
    ratios = np.array([f.ratio("alpha_x", "alpha_y") for f in fits])
    spread, reported = ratios[:, 0].std(ddof=1), ratios[:, 1].mean()
    alone = np.mean(
        [
            np.hypot(f.stderr["alpha_x"] / f.params["alpha_x"], f.stderr["alpha_y"] / f.params["alpha_y"])
            * f.params["alpha_x"]
            / f.params["alpha_y"]
            for f in fits
        ]
    )
    figure(
        "fitted alpha_x / alpha_y over 6 surfaces",
        f"mean {ratios[:, 0].mean():.4f}, spread {spread:.4f}; reported {reported:.4f} "
        f"(without the covariance {alone:.4f})",
    )
    assert 0.5 < spread / reported < 2.0
    assert abs(ratios[:, 0].mean() - 0.5) < 3 * reported  # the mean of unbiased surfaces


def test_compare_and_fit_take_the_error_on_the_command_line(in_tmp, capsys, surfaces):
    surfaces[0].save(in_tmp / "t.h5")
    assert main(["compare", "t.h5", "--model", "beckmann", "--alpha", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "surface error (the material)" in out
    assert "Monte Carlo" in out
    assert main(["compare", "t.h5", "--model", "beckmann", "--alpha", "0.3", "--error", "mc", "--json"]) == 0
    assert '"error": "mc"' in capsys.readouterr().out
    assert main(["fit", "t.h5", "--model", "beckmann", "--error", "surface"]) == 0
    assert "from the table's surface error" in capsys.readouterr().out


def test_a_table_without_surface_error_compares_with_its_monte_carlo_error(capsys, in_tmp):
    t = run(collimated(gaussian(resolution=32, samples=16), rays=2000, receiver=4))
    assert not t.has_surface_error
    assert np.isnan(t.stderr_surface[t.stats["done"]]).all()
    c = gonio.compare.compare(t, gonio.models.Lambert())
    assert c.error == "mc"
    with pytest.raises(gonio.GonioError, match="no surface error"):
        gonio.compare.compare(t, gonio.models.Lambert(), error="surface")


# -- warnings --------------------------------------------------------------------------------


def warnings_of(surface: dict) -> list[str]:
    return gonio.plan.make_plan(gonio.Scene.from_dict({"surface": surface}), 1).warnings


def test_a_surface_that_cannot_be_what_its_scene_asks_is_not_silent():
    tiny = warnings_of({"generator": "gaussian", "resolution": 256, "correlation_length": 0.0001, "alpha": 0.3})
    assert any("0.0256 samples" in w and "under 2" in w for w in tiny)
    assert any("from the 0.3 surface.alpha asks for" in w for w in tiny)
    big = warnings_of({"generator": "gaussian", "resolution": 256, "correlation_length": 0.4, "alpha": 0.3})
    assert any("2.5 x 2.5 correlation lengths" in w and "/stderr_surface is nan" in w for w in big)
    assert any("realisations = 16" in w for w in big)
    enough = {"generator": "gaussian", "resolution": 256, "correlation_length": 0.4, "alpha": 0.3, "realisations": 16}
    assert not any("/stderr_surface" in w for w in warnings_of(enough))  # the statistics asked are there


def test_presets_are_sound():
    presets = sorted((Path(__file__).parents[1] / "heightfields").glob("*.toml"))
    assert len(presets) >= 8
    for path in presets:
        scene = gonio.Scene.from_toml(path)
        assert gonio.plan.make_plan(scene, 1).warnings == [], path.name


def test_simulate_warns_once_and_the_table_keeps_the_warnings(in_tmp, capsys):
    raw = {"generator": "gaussian", "resolution": 64, "correlation_length": 0.4, "alpha": 0.3}
    with pytest.warns(SurfaceWarning, match="correlation lengths in the period"):
        t = run(collimated(raw, rays=1000, receiver=4))
    assert any("/stderr_surface is nan" in w for w in t.warnings)
    (in_tmp / "s.toml").write_text(
        '[surface]\ngenerator = "gaussian"\nresolution = 64\ncorrelation_length = 0.4\nalpha = 0.3\n'
        "[incident]\nresolution = 2\n[receiver]\nresolution = 4\n[simulation]\nrays_per_cell = 500\n"
    )
    assert main(["simulate", "s.toml", "-o", "t.h5", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("gonio: warning: ")
    assert "correlation lengths in the period" in err
    assert any("correlation lengths in the period" in w for w in gonio.BRDFTable.load(in_tmp / "t.h5").warnings)
    assert main(["info", "t.h5"]) == 0
    assert "/stderr_surface is nan" in capsys.readouterr().out


def interrupt_after_sums(monkeypatch, count: int):
    """``TableWriter.write_moments`` raising KeyboardInterrupt once it has written ``count`` sums; the real one."""
    real, written = TableWriter.write_moments, []

    def write_then_interrupt(self, i, realisations, moments):
        real(self, i, realisations, moments)
        written.append(i)
        if len(written) == count:
            raise KeyboardInterrupt

    monkeypatch.setattr(TableWriter, "write_moments", write_then_interrupt)
    return real


def test_an_interrupted_run_with_realisations_resumes_to_the_same_table(in_tmp, capsys, monkeypatch):
    """Interrupted after some realisations' sums are written: the resumed table is the uninterrupted one."""
    (in_tmp / "s.toml").write_text(
        '[surface]\ngenerator = "gaussian"\nresolution = 64\ncorrelation_length = 0.0625\nalpha = 0.4\n'
        "realisations = 3\n[incident]\nresolution = 3\n[receiver]\nresolution = 6\n[simulation]\nrays_per_cell = 3000\n"
    )
    assert main(["simulate", "s.toml", "-o", "full.h5", "--quiet"]) == 0
    real = interrupt_after_sums(monkeypatch, 11)  # all of realisation 0, and 2 cells of realisation 1
    assert main(["simulate", "s.toml", "-o", "part.h5", "--quiet", "--threads", "1"]) == 130
    monkeypatch.setattr(TableWriter, "write_moments", real)
    assert main(["simulate", "s.toml", "-o", "part.h5", "--quiet", "--resume", "--threads", "2"]) == 0
    full, resumed = gonio.BRDFTable.load(in_tmp / "full.h5"), gonio.BRDFTable.load(in_tmp / "part.h5")
    for name in ("brdf", "stderr", "stderr_surface", "batches"):
        np.testing.assert_array_equal(getattr(resumed, name), getattr(full, name))
    for term in full.energy:
        np.testing.assert_array_equal(resumed.energy_stderr_surface[term], full.energy_stderr_surface[term])
    np.testing.assert_array_equal(resumed.stats["rays"], full.stats["rays"])


# -- a target on the surface error ---------------------------------------------------------------

TARGET = {
    "surface": gaussian(resolution=64, samples=2),
    "incident": {"resolution": 2},
    "receiver": {"resolution": 8},
    "simulation": {"rays_per_cell": 5000, "target_error": 0.02, "target_error_kind": "surface"},
    "effects": {"pool": "none"},  # the target applies to each cell pair's own error
}


def test_more_rays_cannot_reach_a_surface_target_below_what_the_surface_allows(in_tmp, capsys):
    """The surface part of the error does not fall with rays: the run stops early and says so; plan says what would."""
    scene = gonio.Scene.from_dict(TARGET)
    t = gonio.simulate(scene)
    assert t.stats["rays"].max() < 100 * 5000  # stopped long before the cap
    floor = gonio.estimate.relative_error(t.brdf, t.surface_part(), t.outgoing.projected_solid_angle)
    assert (floor.max(axis=1) > 0.02).all()
    from gonio.summary import target_line

    assert "more rays cannot reach it" in target_line(t, scene)
    plan = gonio.plan.make_plan(scene, 1)
    from gonio.simulate import calibrate

    advice = plan.calibrated(calibrate(scene, rays=5000)).advice
    assert "more rays cannot reach it" in advice[0]
    assert "surface.realisations = " in advice[1]
    assert " s)" in advice[1]
    assert "surface.resolution 64 -> " in advice[2]


def test_a_surface_target_is_reached_with_the_realisations_it_needs(figure):
    raw = {**TARGET, "simulation": {**TARGET["simulation"], "target_error": 0.08}}
    raw["surface"] = {**raw["surface"], "realisations": 8}
    t = gonio.simulate(gonio.Scene.from_dict(raw))
    worst = t.relative_error(error="surface").max()
    figure(
        "surface target 8% with 8 realisations",
        f"reached {worst:.2%} with {t.stats['rays'].min():,}..{t.stats['rays'].max():,} rays per cell",
    )
    assert worst <= 0.08 * 1.1  # each realisation aims at 8% x sqrt(8); their mean at 8%


def test_a_surface_target_needs_a_surface_error(in_tmp, capsys):
    (in_tmp / "s.toml").write_text(
        '[surface]\ngenerator = "gaussian"\nresolution = 32\ncorrelation_length = 0.25\n'
        '[simulation]\ntarget_error = 0.05\ntarget_error_kind = "surface"\n'
    )
    err = one_line_error(capsys, main(["simulate", "s.toml", "--quiet"]))
    assert "needs a surface error" in err
    assert "realisations" in err
    (in_tmp / "s.toml").write_text('[simulation]\ntarget_error_kind = "surface"\n')
    assert "applies to runs with simulation.target_error" in one_line_error(capsys, main(["simulate", "s.toml"]))


# -- realisations = "auto": the run works out what its surface target needs ----------------------

AUTO = {
    "surface": gaussian(resolution=64, samples=2, realisations="auto"),
    "incident": {"resolution": 2},
    "receiver": {"resolution": 8},
    "simulation": {"rays_per_cell": 5000, "target_error": 0.02, "target_error_kind": "surface"},
}


def lobe_z(a: gonio.BRDFTable, b: gonio.BRDFTable) -> np.ndarray:
    """(f_a - f_b) / sqrt(s_a^2 + s_b^2) over each cell's lobe bins: two tables of independent surfaces."""
    P, z = a.outgoing.projected_solid_angle, []
    for i in range(a.incident.n):
        bins = lobe((a.brdf[i, :, 0] + b.brdf[i, :, 0]) / 2, P)
        s = np.hypot(a.stderr_surface[i, bins, 0], b.stderr_surface[i, bins, 0])
        z.append((a.brdf[i, bins, 0] - b.brdf[i, bins, 0]) / s)
    return np.concatenate(z)


def test_auto_realisations_reach_a_surface_target_by_themselves(figure):
    """The run works out realisations x rays and reaches the target; the error it states holds against another
    surface seed; the scene it keeps reproduces the table."""
    t = gonio.simulate(gonio.Scene.from_dict(AUTO))
    split = t.target_split
    assert split["realisations"] > 1
    assert split["reached"]
    ran = gonio.Scene.from_toml_text(t.scene)
    assert ran.surface["realisations"] == split["realisations"]
    assert ran.simulation["rays_per_cell"] == split["realisations"] * split["rays_per_realisation"]
    assert "target_error" not in ran.simulation  # a fixed run: no unit stops on its own error
    worst = t.relative_error(error="surface")[:, 0]
    other = {**AUTO, "surface": {**AUTO["surface"], "seed": 1}}
    u = gonio.simulate(gonio.Scene.from_dict(other))
    z = lobe_z(t, u)
    rms = float(np.sqrt(np.mean(z**2)))
    figure(
        "surface target 2%, realisations = 'auto'",
        f"{split['realisations']} x {split['rays_per_realisation']:,} rays: worst lobe bin {worst.max():.2%} "
        f"(expected {split['expected_error']:.2%}); against surface seed 1: rms z {rms:.2f} over {z.size} bins",
    )
    assert worst.max() <= 0.02 * 1.1
    assert 0.75 <= rms <= 1.3  # the stated error is the spread between independent surfaces
    again = gonio.simulate(ran)
    np.testing.assert_array_equal(again.brdf, t.brdf)


def test_an_interrupted_auto_run_resumes_with_the_numbers_it_worked_out(in_tmp, capsys, monkeypatch):
    """Timings differ between runs: the resumed run takes realisations and rays from its partial file."""
    (in_tmp / "s.toml").write_text(gonio.Scene.from_dict(AUTO).to_toml())
    real = interrupt_after_sums(monkeypatch, 6)
    assert main(["simulate", "s.toml", "-o", "part.h5", "--quiet", "--threads", "1"]) == 130
    monkeypatch.setattr(TableWriter, "write_moments", real)

    def no_calibration(*args, **kwargs):
        raise AssertionError("a resumed run calibrated again")

    monkeypatch.setattr(gonio.run, "calibrate", no_calibration)
    assert main(["simulate", "s.toml", "-o", "part.h5", "--quiet", "--resume"]) == 0
    resumed = gonio.BRDFTable.load(in_tmp / "part.h5")
    whole = gonio.simulate(gonio.Scene.from_toml_text(resumed.scene))  # the scene it ran, uninterrupted
    for name in ("brdf", "stderr", "stderr_surface"):
        np.testing.assert_array_equal(getattr(resumed, name), getattr(whole, name))


def test_auto_realisations_need_a_surface_target(in_tmp, capsys):
    surface = '[surface]\ngenerator = "gaussian"\nresolution = 64\ncorrelation_length = 0.03125\n'
    (in_tmp / "s.toml").write_text(surface + 'realisations = "auto"\n')
    err = one_line_error(capsys, main(["simulate", "s.toml", "--quiet"]))
    assert "surface.realisations = 'auto'" in err
    assert "target_error_kind = 'surface'" in err
    (in_tmp / "s.toml").write_text(surface + 'realisations = "many"\n')
    assert "or 'auto'" in one_line_error(capsys, main(["simulate", "s.toml", "--quiet"]))
    assert not list(in_tmp.glob("outputs/*"))  # nothing half-written


def test_plan_shows_what_auto_works_out(in_tmp, capsys):
    (in_tmp / "s.toml").write_text(gonio.Scene.from_dict(AUTO).to_toml())
    assert main(["plan", "s.toml"]) == 0
    out = capsys.readouterr().out
    assert "realisations 'auto': " in out
    assert "surfaces x " in out
    assert main(["plan", "s.toml", "--no-calibrate"]) == 0
    assert "worked out by a calibration at the start of the run" in capsys.readouterr().out


def test_the_split_keeps_within_max_rays_per_cell():
    """The bound sqrt((a^2 + m^2 r / R) / N): the cheapest split reaches it; a cap it cannot meet gives the nearest."""
    scene = gonio.Scene.from_dict({**AUTO, "surface": {**AUTO["surface"], "realisations": 1}})
    c = {"rays_per_second": 1e6, "realisation_seconds": 0.1, "bin_parts": [[0.2, 0.05], [0.1, 0.3]]}
    plan = gonio.plan.make_plan(scene, 1).calibrated(c | {"rays": 40_000, "rays_per_cell": 10_000, "cells": [0]})
    free = plan.split(0.02)
    N, R = free["realisations"], free["rays_per_realisation"]
    assert free["reached"]
    assert np.sqrt((0.2**2 + 0.3**2 * 10_000 / R) / N) <= 0.02
    capped = plan.split(0.02, cap=N * R // 4)
    assert not capped["reached"]
    assert capped["realisations"] * capped["rays_per_realisation"] <= N * R // 4
    assert capped["expected_error"] > 0.02


def test_an_auto_scene_is_a_scene_everywhere(in_tmp, capsys):
    """Commands that read a scene without running it take "auto" as one realisation until a run works it out."""
    (in_tmp / "s.toml").write_text(gonio.Scene.from_dict(AUTO).to_toml())
    assert main(["surface", "stats", "s.toml"]) == 0
    assert gonio.plan.memory_needed(gonio.Scene.from_dict(AUTO))["mesh"] > 0
