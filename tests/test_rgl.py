"""RGL .bsdf export, judged by Mitsuba 3's own ``measured`` BSDF: its albedo, and its eval over the lobe."""

import numpy as np
import pytest

from gonio import export
from gonio.vec import rotate_z

from .conftest import run

mi = pytest.importorskip("mitsuba")

ROUGH = {"generator": "gaussian", "resolution": 128, "correlation_length": 1 / 16, "alpha": 0.3, "seed": 3}


def table_albedo(table, wi, n=160):
    """The table's directional albedo at wi, by its lookup: pi <f> over (sin^2, phi); its cell's albedo."""
    u, phi = (np.arange(n) + 0.5) / n, (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi
    s = np.sqrt(u)[:, None]
    wo = np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi), np.sqrt(1 - u)[:, None]), -1).reshape(-1, 3)
    return np.pi * table.eval(np.broadcast_to(wi, wo.shape), wo, "linear-outgoing")[:, 0].mean()


def judge(table, path, rng, samples=20_000):
    """Mitsuba's sampled albedo and its eval (f cos / cos) against the table's, at theta_i 0, 30, 60 deg."""
    mi.set_variant("scalar_rgb")
    bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
    context = mi.BSDFContext()
    rows = []
    for theta in (0.0, 30.0, 60.0):
        wi = np.array([np.sin(np.radians(theta)), 0.0, np.cos(np.radians(theta))])
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*wi)
        weights = [
            bsdf.sample(context, si, float(rng.random()), mi.Point2f(*rng.random(2)))[1][1] for _ in range(samples)
        ]
        wo = rng.standard_normal((4000, 3))
        wo[:, 2] = np.abs(wo[:, 2])
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        f = table.eval(np.broadcast_to(wi, wo.shape), wo, "linear-outgoing")[:, 0]
        if theta == 0 and table.symmetry == "isotropic":  # azimuths from the incidence mean nothing at the pole:
            turns = np.linspace(0, 2 * np.pi, 32, endpoint=False)  # the file holds the lookup averaged over them
            f = np.mean(
                [table.eval(np.broadcast_to(wi, wo.shape), rotate_z(wo, t), "linear-outgoing")[:, 0] for t in turns], 0
            )
        lobe = (f > 0.2 * f.max()) & (wo[:, 2] > np.cos(np.radians(85)))  # f cos vanishes at the horizon
        mitsuba = np.array([bsdf.eval(context, si, mi.Vector3f(*w))[1] / w[2] for w in wo[lobe]])
        l2 = np.sqrt(np.sum((mitsuba - f[lobe]) ** 2) / np.sum(f[lobe] ** 2))
        own = table.albedo()[int(table.incident.cell_of(wi)), 0]
        np.testing.assert_allclose(table_albedo(table, wi), own, rtol=2e-3)  # the lookup keeps the cell's albedo
        rows.append((theta, np.mean(weights), np.std(weights) / np.sqrt(samples), own, l2))
    return rows


@pytest.mark.parametrize("symmetry", ["none", "isotropic"])
def test_mitsuba_reads_the_rgl_file_as_the_table(symmetry, tmp_path, rng, figure):
    """Albedo by Mitsuba's own sampling within 2% of the table's; its eval within 10% (relative L2) over the lobe."""
    cells = (
        {"incident": {"resolution": 6}, "receiver": {"resolution": 24}}
        if symmetry == "none"
        else {"incident": {"scheme": "uniform", "resolution": [12, 1]}, "receiver": {"resolution": 24}}
    )
    table = run({"surface": ROUGH, **cells, "simulation": {"rays_per_cell": 40_000}, "effects": {"symmetry": symmetry}})
    done = export(table, tmp_path / "t.bsdf", "rgl")
    rows = judge(table, done.path, rng)
    figure(
        f"Mitsuba measured, {symmetry}",
        "; ".join(f"{t:g} deg: albedo {a:.4f} +- {e:.4f} / table {b:.4f}, eval L2 {l2:.3f}" for t, a, e, b, l2 in rows),
    )
    for _, albedo, error, own, l2 in rows:
        assert abs(albedo / own - 1) < 0.02 + 3 * error
        assert l2 < 0.10
