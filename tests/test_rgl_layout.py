"""The rgl layout: outgoing cells that follow each incident node's lobe, and the RGL readers' point value.

Judged by Mitsuba 3 itself: its warp, its ``measured`` BSDF's eval, and its
render of a sphere against its own ``roughconductor``.
"""

import numpy as np
import pytest

import gonio
from gonio import GonioError, export, models
from gonio.cli import main
from gonio.lobe import RGLIncident, RGLReceiver
from gonio.microfacet import Beckmann
from gonio.rgl_space import LobeDistribution
from gonio.table import BRDFTable
from gonio.warp import Warp, bilinear, parameter_weights

from .conftest import one_line_error, run

mi = pytest.importorskip("mitsuba")


def unit_hemisphere(rng, n):
    w = rng.standard_normal((n, 3))
    w[:, 2] = np.abs(w[:, 2])
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def cosine_directions(rng, n):
    """Directions distributed as cos(theta) dw: the measure a table's cells average over."""
    u = rng.random((n, 2))
    r, phi = np.sqrt(u[:, 0]), 2 * np.pi * u[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u[:, 0])], -1)


def test_the_warp_is_mitsubas(rng):
    """Samples, inversions and bilinear reads of a 2-D density with 2 parameters, between nodes too, as Mitsuba's."""
    mi.set_variant("scalar_rgb")
    data = (rng.random((3, 4, 9, 13)) ** 3 + 0.01).astype(np.float32)
    nodes = [np.array([-1.0, 0.2, 1.0]), np.array([0.0, 0.3, 0.5, 1.2])]
    theirs = mi.MarginalContinuous2D2(data, [list(n) for n in nodes])
    plain = mi.MarginalContinuous2D2(data, [list(n) for n in nodes], normalize=False)
    warp = Warp.of(data)
    params = np.stack([rng.uniform(-1.2, 1.2, 60), rng.uniform(-0.1, 1.3, 60)], 1)
    points = rng.random((60, 2))
    slices, weights = parameter_weights(nodes, params)
    s, pdf = warp.invert(points, slices, weights)
    u, pdf_u = warp.sample(points, slices, weights)
    for k, (p, q) in enumerate(zip(points, params, strict=True)):
        si, pi = theirs.invert(mi.Point2f(*p), mi.Point2f(*q))
        su, pu = theirs.sample(mi.Point2f(*p), mi.Point2f(*q))
        np.testing.assert_allclose(s[k], [si[0], si[1]], atol=1e-5)
        np.testing.assert_allclose(u[k], [su[0], su[1]], atol=1e-5)
        np.testing.assert_allclose([pdf[k], pdf_u[k]], [pi, pu], rtol=1e-4)
        assert bilinear(data.reshape(-1, 9, 13), p, slices[k : k + 1], weights[k : k + 1])[0] == pytest.approx(
            plain.eval(mi.Point2f(*p), mi.Point2f(*q)), rel=1e-5
        )
    np.testing.assert_allclose(warp.invert(u, slices, weights)[0], points, atol=1e-12)  # each the other's inverse


@pytest.mark.parametrize("isotropic", [False, True])
def test_cells_tile_the_hemisphere_and_hold_their_directions(isotropic, rng):
    """Per incident node the cells' projected solid angles add up to pi and their solid angles to 2 pi; a direction
    warped from a point of a cell's square is found in that cell; the cells share a lobe's energy alike."""
    incident = RGLIncident(5, 1 if isotropic else 5)
    D = Beckmann(0.25) if isotropic else Beckmann(0.2, 0.35, 0.3)
    receiver = RGLReceiver(incident, LobeDistribution(D), 13)
    np.testing.assert_allclose(receiver.projected_solid_angle.sum(axis=1), np.pi, rtol=1e-4)
    np.testing.assert_allclose(receiver.solid_angle.sum(axis=1), 2 * np.pi, rtol=1e-4)
    s, _ = receiver.grid.quadrature(3)
    for i in range(incident.n):
        wo, J = receiver.directions(i, s.reshape(-1, 2))
        cells = np.repeat(np.arange(receiver.n), s.shape[1])
        up = (wo[:, 2] > 1e-3) & (J > 0)
        found = receiver.cells(i).cell_of(wo[up])
        assert np.mean(found == cells[up]) > 0.999
    brdf = models.MicrofacetBRDF(models.Beckmann(D.alpha_x, D.alpha_y, D.rotation))
    energy = np.stack([receiver.project(brdf.eval, i) for i in range(3)]) * receiver.projected_solid_angle[:3]
    for e in energy:  # the lobe is followed: its bins hold similar energies
        top = np.sort(e)[::-1]
        bins = np.searchsorted(np.cumsum(top), 0.9 * top.sum())
        assert bins > 0.6 * receiver.n
        assert top[0] < 2.5 * top[:bins].mean()


def analytic_table(brdf, incident, receiver):
    """A complete table holding ``brdf``'s cell averages on the layout (no rays: the layout's own error)."""
    table = BRDFTable.empty(incident, receiver, np.array(["1"]), 1, "")
    table.brdf[...] = np.stack([receiver.project(brdf.eval, i) for i in range(incident.n)])[..., None]
    table.stats["done"][:] = True
    table.complete, table.symmetry = True, "isotropic" if incident.isotropic else "none"
    return table


def sphere_errors(path, alpha) -> list[float]:
    """Mitsuba's sphere of the file against its roughconductor (Beckmann ``alpha = (u, v)``, F = 1), lights 0/50/75."""
    from gonio.renderers import mitsuba_sphere, relative_l2

    reference = {"type": "roughconductor", "distribution": "beckmann", "alpha_u": alpha[0], "alpha_v": alpha[1]}
    reference["material"] = "none"
    measured = {"type": "measured", "filename": str(path)}
    return [relative_l2(mitsuba_sphere(measured, a, 80, 8), mitsuba_sphere(reference, a, 80, 8)) for a in (0, 50, 75)]


def mitsuba_eval(path, wi, wo):
    mi.set_variant("scalar_rgb")
    bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
    context = mi.BSDFContext()
    out = []
    for a, b in zip(wi, wo, strict=True):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*a)
        out.append(bsdf.eval(context, si, mi.Vector3f(*b))[0] / b[2])
    return np.array(out)


@pytest.mark.parametrize(("alpha", "nodes", "bound"), [((0.3, 0.3), (25, 1), 0.015), ((0.15, 0.4), (9, 9), 0.03)])
def test_a_lobe_on_the_layout_is_read_by_mitsuba_as_by_gonio(alpha, nodes, bound, tmp_path, rng, figure):
    """Beckmann-Smith cell averages exported: Mitsuba's eval is gonio's to 1e-3 at random pairs, in every load
    (Mitsuba 3.9 leaves an isotropic file's symmetry reduction unset), and within a few per cent of the model at
    theta_o <= 85 deg (the interpolation between incident nodes, 45 deg apart in azimuth on the small anisotropic
    layout); Mitsuba's sphere within 1% of its roughconductor."""
    brdf = models.MicrofacetBRDF(models.Beckmann(*alpha))
    incident = RGLIncident(*nodes)
    receiver = RGLReceiver(incident, LobeDistribution(Beckmann(*alpha)), 25)
    table = analytic_table(brdf, incident, receiver)
    path = export(table, tmp_path / "lobe.bsdf", "rgl").path
    wi, wo = unit_hemisphere(rng, 400), unit_hemisphere(rng, 400)
    wi[:40] = [0.0, 0.0, 1.0]  # normal incidence, where a reader may take the incidence's azimuth to be anything
    ours = table.eval(wi, wo)[:, 0]
    for _ in range(2):
        theirs = mitsuba_eval(path, wi, wo)
        scale = np.maximum(np.abs(theirs), 1e-3 * np.abs(theirs).max())
        assert np.max(np.abs(ours - theirs) / scale) < 1e-3
    wi = np.repeat(unit_hemisphere(rng, 200) * [1, 1, 2], 50, axis=0)
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = cosine_directions(rng, len(wi))
    lobe = wo[:, 2] > np.cos(np.radians(85))
    f, g = table.eval(wi[lobe], wo[lobe])[:, 0], brdf.eval(wi[lobe], wo[lobe])
    point = float(np.sqrt(np.sum((f - g) ** 2) / np.sum(g**2)))
    renders = sphere_errors(path, alpha)
    figure(
        f"layout, alpha {alpha}", f"eval {point:.4f} from the model; spheres " + ", ".join(f"{r:.4f}" for r in renders)
    )
    assert point < bound
    assert max(renders) < 0.01


def test_a_simulated_isotropic_table_is_its_material_in_mitsuba(tmp_path, figure):
    """A Gaussian surface of alpha 0.3 on the rgl layout: Mitsuba's sphere within 5% of roughconductor of the
    surfaces' alpha; the table's error as reported covers its point values' distance from Beckmann-Smith."""
    from gonio.surface import surface_stats

    surface = {
        "generator": "gaussian",
        "resolution": 128,
        "correlation_length": 1 / 16,
        "alpha": 0.3,
        "realisations": 4,
    }
    table = run(
        {
            "surface": surface,
            "incident": {"scheme": "rgl", "resolution": [13, 1]},
            "receiver": {"scheme": "rgl", "resolution": 17},
            "simulation": {"rays_per_cell": 400_000},
            "effects": {"symmetry": "isotropic"},
        }
    )
    scene = gonio.Scene.from_toml_text(table.scene)
    alpha = float(np.mean([np.sqrt(np.mean(np.square(surface_stats(scene.heightfield(k)).alpha))) for k in range(4)]))
    assert table.outgoing.n == 17 * 9  # the folded halves
    np.testing.assert_allclose(table.energy_closure(), 0.0, atol=1e-12)
    path = export(table, tmp_path / "iso.bsdf", "rgl").path
    renders = sphere_errors(path, (alpha, alpha))
    figure(
        "simulated isotropic rgl table", f"mean alpha {alpha:.4f}; spheres " + ", ".join(f"{r:.4f}" for r in renders)
    )
    assert max(renders) < 0.05


def test_rgl_tables_save_load_and_lookup_as_they_were(tmp_path, capsys):
    """Written and read back: the same layout (no recomputation) and the same values; gonio lookup reads the
    reconstruction by default, the cells with --interpolation nearest."""
    table = run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.3},
            "incident": {"scheme": "rgl", "resolution": [5, 5]},
            "receiver": {"scheme": "rgl", "resolution": 9},
            "simulation": {"rays_per_cell": 20_000},
        }
    )
    path = table.save(tmp_path / "t.h5")
    back = BRDFTable.load(path)
    assert back.outgoing.same_as(table.outgoing)
    for name in ("projected_solid_angle", "reference", "theta_center"):
        np.testing.assert_array_equal(getattr(back.outgoing, name), getattr(table.outgoing, name))
    wi, wo = np.array([0.3, 0.1, 0.9]), np.array([-0.2, 0.0, 0.95])
    np.testing.assert_allclose(back.eval(wi, wo), table.eval(wi, wo))
    assert main(["lookup", str(path), "--wi", "25,10", "--wo", "20,190", "--json"]) == 0
    assert '"interpolation": "linear"' in capsys.readouterr().out
    assert main(["lookup", str(path), "--wi", "25,10", "--wo", "20,190", "--interpolation", "nearest"]) == 0
    assert "outgoing cell" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("scene", "message"),
    [
        ({"receiver": {"scheme": "rgl"}}, "(set it to 'rgl')"),
        ({"incident": {"scheme": "rgl", "resolution": [9, 1]}}, "one azimuth is the isotropic table"),
        ({"incident": {"scheme": "rgl", "resolution": [9, 2]}}, "n_phi = 2"),
        ({"incident": {"scheme": "rgl"}, "receiver": {"scheme": "rgl", "resolution": 2}}, "N >= 3"),
        (
            {
                "incident": {"scheme": "rgl"},
                "receiver": {"scheme": "rgl"},
                "effects": {"fresnel": "dielectric", "ior": 1.5, "transmission": True},
            },
            "reflection only",
        ),
    ],
)
def test_rgl_scenes_that_cannot_be_are_refused_in_one_line(scene, message, tmp_path, capsys):
    text = "\n".join(
        f"[{section}]\n"
        + "\n".join(f"{k} = {gonio.scene.tomli_w.dumps({'v': v})[4:].strip()}" for k, v in keys.items())
        for section, keys in scene.items()
    )
    (tmp_path / "s.toml").write_text(text)
    err = one_line_error(capsys, main(["plan", str(tmp_path / "s.toml")]))
    assert message in err, err
    with pytest.raises(GonioError, match="use cells"):
        RGLReceiver(RGLIncident(3, 1), LobeDistribution(Beckmann(0.3)), 5).cell_of(np.array([0.0, 0.0, 1.0]))


RGL_SCENE = """
[surface]
generator = "gaussian"
resolution = 128
alpha = 0.3
correlation_length = 0.0625
realisations = 2
[incident]
scheme = "rgl"
resolution = [9, 1]
[receiver]
scheme = "rgl"
resolution = 13
[simulation]
rays_per_cell = 300000
threads = 1
seed = 7
[effects]
symmetry = "isotropic"
"""


@pytest.mark.slow
def test_an_rgl_run_killed_then_resumed_is_the_uninterrupted_table(tmp_path):
    """SIGKILL mid-run, then --resume: the table of an uninterrupted run, bit for bit, its layout the same."""
    import signal
    import subprocess
    import sys

    from .test_checkpoint import assert_same_table, wait_for_cells

    (tmp_path / "s.toml").write_text(RGL_SCENE)
    cmd = [sys.executable, "-m", "gonio", "simulate", "s.toml", "-o", "t.h5", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_cells(tmp_path, proc, 3)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    done = subprocess.run([*cmd, "--resume", "--threads", "2"], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    resumed = BRDFTable.load(tmp_path / "t.h5")
    whole = gonio.simulate(gonio.Scene.from_toml(tmp_path / "s.toml"))
    assert_same_table(resumed, whole)
    assert resumed.outgoing.same_as(whole.outgoing)
    np.testing.assert_array_equal(resumed.stderr_surface, whole.stderr_surface)


@pytest.mark.slow
def test_an_rgl_table_on_dask_is_the_threads_table():
    pytest.importorskip("dask.distributed")
    scene = gonio.Scene.from_toml_text(RGL_SCENE)
    threads = gonio.simulate(scene.replace(threads=2, rays_per_cell=60_000))
    dask = gonio.simulate(scene.replace(rays_per_cell=60_000), scheduler="local:2")
    np.testing.assert_array_equal(dask.brdf, threads.brdf)
    np.testing.assert_array_equal(dask.stderr_surface, threads.stderr_surface)


def test_a_target_error_on_the_rgl_layout_is_met_per_node(figure):
    """target_error of the Monte Carlo kind: each node stops once its lobe's bins hold the error asked."""
    table = run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.3},
            "incident": {"scheme": "rgl", "resolution": [5, 1]},
            "receiver": {"scheme": "rgl", "resolution": 9},
            "simulation": {"rays_per_cell": 20_000, "target_error": 0.05},
            "effects": {"symmetry": "isotropic"},
        }
    )
    reached = table.relative_error()[:, 0]
    figure("rgl target_error 5%", "reached " + ", ".join(f"{r:.3f}" for r in reached) + f" with {table.stats['rays']}")
    assert np.all(reached <= 0.05)
    assert table.stats["rays"].min() > 20_000  # more than one round was needed


def test_compare_and_fit_on_the_rgl_layout_find_the_surfaces_roughness(figure):
    """Beckmann fitted to a simulated rgl table (theta_i <= 60 deg): the surfaces' alpha within 3 of its errors."""
    from gonio.surface import surface_stats

    surface = {"generator": "gaussian", "resolution": 128, "correlation_length": 1 / 16, "alpha": 0.3}
    raw = {
        "surface": surface | {"realisations": 4},
        "incident": {"scheme": "rgl", "resolution": [9, 1]},
        "receiver": {"scheme": "rgl", "resolution": 13},
        "simulation": {"rays_per_cell": 200_000},
        "effects": {"symmetry": "isotropic"},
    }
    table = run(raw)
    scene = gonio.Scene.from_dict(raw)
    alpha = float(np.mean([np.sqrt(np.mean(np.square(surface_stats(scene.heightfield(k)).alpha))) for k in range(4)]))
    fitted = gonio.fit(table, "beckmann", theta_max=np.radians(60))
    c = fitted.comparison
    figure(
        "fit on the rgl layout",
        f"alpha {fitted.params['alpha']:.4f} +- {fitted.stderr['alpha']:.4f} (surface), surfaces' {alpha:.4f}; "
        f"relative L2 {c.overall['relative_l2']:.3f}, chi2/dof {c.overall['chi2_per_dof']:.2f}",
    )
    assert abs(fitted.params["alpha"] - alpha) < 3 * fitted.stderr["alpha"] + 0.005
    assert c.overall["quadrature_error"] < 2e-3  # of the albedo, an upper bound (the coarse rule against the fine)


def test_the_commands_that_show_a_table_take_the_rgl_layout(tmp_path, capsys):
    """info, plan, plot (with its lit sphere), report (its sphere section) and a page over two rgl tables."""
    raw = {
        "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.3},
        "incident": {"scheme": "rgl", "resolution": [5, 1]},
        "receiver": {"scheme": "rgl", "resolution": 9},
        "simulation": {"rays_per_cell": 20_000},
        "effects": {"symmetry": "isotropic"},
    }
    paths = []
    for k, alpha in enumerate((0.2, 0.3)):
        raw["surface"]["alpha"] = alpha
        paths.append(str(run(raw).save(tmp_path / f"t{k}.h5")))
    assert main(["info", paths[0], "--json"]) == 0
    assert '"scheme": "rgl"' in capsys.readouterr().out
    assert (
        main(
            ["plot", paths[1], "--model", "beckmann", "--alpha", "0.3", "--light", "75", "-o", str(tmp_path / "f.png")]
        )
        == 0
    )
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert main(["report", paths[1], "--model", "beckmann", "--alpha", "0.3", "-o", str(tmp_path / "r.html")]) == 0
    page = (tmp_path / "r.html").read_text()
    sphere = page[page.index("The material on a sphere") : page.index("<h2>Lobes")]
    assert sphere.count("data:image/png") == 9  # table, model and difference under each of 3 lights
    assert main(["report", *paths, "-o", str(tmp_path / "sweep.html")]) == 0
    assert "surface.alpha" in (tmp_path / "sweep.html").read_text()
