"""The BRDF by scattering order (``effects.brdf_by_order``): what it must add up to, and what off costs.

Mirror paths do not depend on how many bounces a run allows, so the first
order of a run of many bounces is, ray for ray, a run of one bounce; the
orders add up to the total; their energies are the energy books by bounce;
their error bars hold against other ray seeds.
"""

import h5py
import numpy as np
import pytest

import gonio
from gonio.cli import main

from .conftest import one_line_error
from .test_surface_error import interrupt_after_sums

SCENE = {
    "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 0.0625, "alpha": 0.8},
    "incident": {"resolution": 2},
    "receiver": {"resolution": 8},
    "simulation": {"rays_per_cell": 20_000, "max_bounces": 8},
    "effects": {"brdf_by_order": True},
}


def scene(**changes) -> gonio.Scene:
    raw = {k: dict(v) for k, v in SCENE.items()}
    for path, value in changes.items():
        if "__" not in path:  # a whole section
            raw[path] = value
            continue
        section, key = path.split("__")
        raw[section][key] = value
    return gonio.Scene.from_dict(raw)


def test_orders_add_up_and_the_first_is_a_run_of_one_bounce():
    t = gonio.simulate(scene(surface__realisations=2))
    orders = t.by_order
    assert orders["brdf"].shape == (4, 3, 64, 1)
    np.testing.assert_allclose(orders["brdf"].sum(1), t.brdf, rtol=1e-12, atol=1e-15)
    P = t.outgoing.projected_solid_angle
    energy = np.einsum("ikjc,j->ikc", orders["brdf"], P)[..., 0]
    books = t.energy["by_bounce"][..., 0]
    np.testing.assert_allclose(energy, np.stack([books[:, 0], books[:, 1], books[:, 2:].sum(1)], 1), rtol=1e-12)
    assert (energy[:, 1] > 0.05).all()  # alpha 0.8: a second order worth testing
    single = gonio.simulate(scene(surface__realisations=2, simulation__max_bounces=1, effects__brdf_by_order=False))
    np.testing.assert_array_equal(t.unpooled["by_order_brdf"][:, 0], single.unpooled["brdf"])
    np.testing.assert_array_equal(t.unpooled["by_order_stderr"][:, 0], single.unpooled["stderr"])
    np.testing.assert_allclose(orders["brdf"][:, 0], single.brdf, rtol=1e-12)  # pooled alike
    np.testing.assert_allclose(orders["stderr_surface"][:, 0], single.stderr_surface, rtol=1e-9)  # its own groups


def test_off_costs_nothing(in_tmp):
    """Without the key the scene, the tally and the file are what they were."""
    plain = scene(effects__brdf_by_order=False)
    assert "brdf_by_order" not in plain.effects
    assert "brdf_by_order" not in plain.to_toml()
    t = gonio.simulate(plain)
    assert t.by_order == {}
    t.save(in_tmp / "t.h5")
    with h5py.File(in_tmp / "t.h5") as f:
        assert "by_order" not in f
    from gonio.run import Run

    assert Run(plain).job(0).tally().orders is None


GLASS = {"effects__fresnel": "dielectric", "effects__ior": 1.5, "effects__transmission": True}


COLLIMATED = {"scheme": "directions", "directions": [[0.0, 0.0], [40.0, 0.0], [70.0, 0.0]]}


@pytest.mark.parametrize(
    ("facets", "side"),
    [({}, "brdf"), (GLASS | {"incident": COLLIMATED}, "btdf")],
    ids=["mirror", "glass btdf"],
)
def test_order_error_bars_follow_other_ray_seeds(figure, facets, side):
    """The Monte Carlo error of each order against the spread over 8 ray seeds on one surface.

    Glass splits every ray at every hit: copies of one primary ray of the
    same order that meet in a bin must be squared together. Its rays are
    collimated: directions stratified over a cell make the spread of the
    BTDF, which follows the incident direction closely, about 8% smaller
    than the independent rays' error says.
    """
    rays = 100_000
    tables = [
        gonio.simulate(scene(simulation__seed=seed, simulation__rays_per_cell=rays, effects__pool="none", **facets))
        for seed in range(8)
    ]
    error = "stderr" if side == "brdf" else "btdf_stderr"
    f = np.array([t.by_order[side][..., 0] for t in tables])  # (seeds, n_in, orders, n_out)
    s = np.array([t.by_order[error][..., 0] for t in tables])
    counts = f.mean(0) * rays * tables[0].outgoing.projected_solid_angle
    found = []
    for k in range(3):
        enough = counts[:, k] > 30  # bins with rays enough for a spread (weighted: a lower bound on rays)
        if facets and k == 2 and enough.sum() < 20:
            found.append(f"order 3: {enough.sum()} bins, too few")  # glass sends little into order >= 3
            continue
        ratio = f[:, :, k].std(0, ddof=1)[enough] / s[:, :, k].mean(0)[enough]
        rms = float(np.sqrt(np.mean(ratio**2)))
        found.append(f"order {k + 1}: {rms:.2f} over {enough.sum()} bins")
        assert 0.85 < rms < 1.15, found
    figure(f"by-order {side} spread over 8 ray seeds / stated Monte Carlo error (RMS)", "; ".join(found))


def test_an_interrupted_run_by_order_resumes_to_the_same_table(in_tmp, capsys, monkeypatch):
    (in_tmp / "s.toml").write_text(scene(surface__realisations=3).to_toml())
    assert main(["simulate", "s.toml", "-o", "full.h5", "--quiet"]) == 0
    real = interrupt_after_sums(monkeypatch, 5)
    assert main(["simulate", "s.toml", "-o", "part.h5", "--quiet", "--threads", "1"]) == 130
    monkeypatch.setattr(gonio.checkpoint.TableWriter, "write_moments", real)
    assert main(["simulate", "s.toml", "-o", "part.h5", "--quiet", "--resume"]) == 0
    full, resumed = gonio.BRDFTable.load(in_tmp / "full.h5"), gonio.BRDFTable.load(in_tmp / "part.h5")
    for name, values in full.by_order.items():
        np.testing.assert_array_equal(resumed.by_order[name], values)


def test_orders_need_bounces(in_tmp, capsys):
    (in_tmp / "s.toml").write_text("[simulation]\nmax_bounces = 1\n[effects]\nbrdf_by_order = true\n")
    assert "max_bounces >= 2" in one_line_error(capsys, main(["simulate", "s.toml", "--quiet"]))


def test_a_dielectric_splits_its_btdf_by_order_too(in_tmp):
    """Index 1.5 with transmission: the BTDF's orders add up to it; order 1 of both sides is a run of one bounce."""
    t = gonio.simulate(scene(surface__realisations=2, **GLASS))
    assert t.by_order["btdf"].shape == (4, 3, 64, 1)
    for name in ("brdf", "btdf"):
        np.testing.assert_allclose(t.by_order[name].sum(1), getattr(t, name), rtol=1e-12, atol=1e-15)
    P = t.outgoing.projected_solid_angle
    through = np.einsum("ikjc,j->ikc", t.by_order["btdf"], P)[..., 0]
    assert (through[:, 1] > 0.01).all()  # light that refracts after a reflection, or leaves and comes back
    single = gonio.simulate(
        scene(surface__realisations=2, simulation__max_bounces=1, effects__brdf_by_order=False, **GLASS)
    )
    first = t.order(1)
    for name in ("brdf", "stderr", "btdf", "btdf_stderr", "btdf_stderr_surface"):
        np.testing.assert_allclose(getattr(first, name), getattr(single, name), rtol=1e-9, atol=1e-15, err_msg=name)
    np.testing.assert_allclose(first.energy["transmitted"], single.energy["transmitted"], rtol=1e-9)
    assert (first.energy_stderr_surface["transmitted"] > 0).all()
    np.testing.assert_allclose(t.energy["transmitted_by_order"][..., 0], through, rtol=1e-9)
    np.testing.assert_allclose(t.energy_closure(), 0.0, atol=1e-9)  # the breakdown is not counted twice
    t.save(in_tmp / "t.h5")
    back = gonio.BRDFTable.load(in_tmp / "t.h5")
    np.testing.assert_array_equal(back.order(2).btdf, t.order(2).btdf)


def test_compare_by_order_is_the_comparison_with_a_run_of_that_order():
    """Order 1 of a many-bounce table compares as a one-bounce run does: the same rays, the same numbers."""
    beckmann = gonio.models.MicrofacetBRDF(gonio.models.Beckmann(0.8), masking="height-correlated")
    t = gonio.simulate(scene(surface__realisations=2))
    single = gonio.simulate(scene(surface__realisations=2, simulation__max_bounces=1, effects__brdf_by_order=False))
    a = gonio.compare.compare(t, beckmann, order=1, grid=16)
    b = gonio.compare.compare(single, beckmann, grid=16)
    np.testing.assert_allclose(a.chi2, b.chi2, rtol=1e-9)
    np.testing.assert_allclose(a.relative_l2, b.relative_l2, rtol=1e-9)
    total = gonio.compare.compare(t, beckmann, grid=16)
    assert total.overall["relative_l2"] > 2 * a.overall["relative_l2"]  # the model is single scattering
    with pytest.raises(gonio.GonioError, match="1, 2 or 3"):
        t.order(4)


def test_the_smith_walk_compares_by_order_against_traced_surfaces(figure):
    """Alpha 1 at normal incidence: the first orders agree, the second does not (docs/comparing.md)."""
    from gonio.microfacet import Beckmann
    from gonio.smith_walk import SmithWalk

    raw = {
        "surface": {
            "generator": "gaussian",
            "resolution": 256,
            "correlation_length": 1 / 32,
            "alpha": 1.0,
            "realisations": 8,
        },
        "incident": {"scheme": "directions", "directions": [[0.0, 0.0]]},
        "receiver": {"resolution": 12},
        "simulation": {"rays_per_cell": 400_000, "max_bounces": 16},
        "effects": {"brdf_by_order": True},
    }
    t = gonio.simulate(gonio.Scene.from_dict(raw))
    walk = SmithWalk(Beckmann(1.0), walks=400_000)
    first, second = (gonio.compare.compare(t, walk, order=k).overall["chi2_per_dof"] for k in (1, 2))
    figure(
        "traced alpha 1 against the Smith walk at normal incidence",
        f"chi2/dof order 1 {first:.2f}, order 2 {second:.2f}",
    )
    assert first < 2.0
    assert second > 4.0


def test_compare_by_order_on_the_command_line(in_tmp, capsys):
    gonio.simulate(scene()).save(in_tmp / "t.h5")
    assert main(["compare", "t.h5", "--model", "beckmann", "--alpha", "0.8", "--order", "1", "--grid", "16"]) == 0
    assert "scattering order 1 alone" in capsys.readouterr().out
    gonio.simulate(scene(effects__brdf_by_order=False)).save(in_tmp / "plain.h5")
    err = one_line_error(capsys, main(["compare", "plain.h5", "--model", "beckmann", "--order", "2"]))
    assert "brdf_by_order = true" in err
    err = one_line_error(capsys, main(["compare", "t.h5", "--table", "plain.h5", "--order", "2"]))
    assert "--table plain.h5 has no BRDF by order" in err


def test_kulla_conty_fits_a_rough_multiply_scattering_surface_where_single_scattering_cannot(figure):
    """Alpha 1 with 16 bounces: single scattering fits a smaller roughness to make up for the light it loses."""
    raw = {
        "surface": {
            "generator": "gaussian",
            "resolution": 128,
            "correlation_length": 1 / 16,
            "alpha": 1.0,
            "realisations": 4,
        },
        "incident": {"resolution": 3},
        "receiver": {"resolution": 12},
        "simulation": {"rays_per_cell": 100_000, "max_bounces": 16},
    }
    t = gonio.simulate(gonio.Scene.from_dict(raw))
    single, compensated = (gonio.fit(t, name, grid=16) for name in ("beckmann", "kulla-conty"))
    figure(
        "fitting alpha 1, 16 bounces",
        f"Beckmann alpha {single.params['alpha']:.3f} (residual {single.residual:.3f}); Kulla-Conty alpha "
        f"{compensated.params['alpha']:.3f} +- {compensated.stderr['alpha']:.3f} (residual {compensated.residual:.3f})",
    )
    assert compensated.residual < single.residual / 3
    assert abs(compensated.params["alpha"] - 1.0) < abs(single.params["alpha"] - 1.0) / 3
