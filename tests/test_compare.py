"""Projection of models onto a table's cells, the metrics, and fitting."""

import numpy as np
import pytest

import gonio
from gonio import compare as C
from gonio import fitting
from gonio import models as m
from gonio.binning import Directions, ShirleyChiu, Uniform

from .conftest import run, shirley_chiu_cell_points, synthetic_table


def test_lambert_projects_exactly_on_every_partition():
    for incident, outgoing in [(ShirleyChiu(4), ShirleyChiu(8)), (Uniform(3, 4), Uniform(5, 8))]:
        f = C.project(m.Lambert(0.8), incident, outgoing, 2, 3)
        np.testing.assert_allclose(f, 0.8 / np.pi, rtol=1e-14)
    f = C.project(m.Lambert(0.8), Directions(np.array([0.1, 1.2]), np.array([0.0, 2.0])), ShirleyChiu(4))
    np.testing.assert_allclose(f, 0.8 / np.pi, rtol=1e-14)


def test_projection_is_the_projected_solid_angle_average_of_both_cells():
    """Against the cell average written independently (conftest's concentric map, 48 x 48 nodes).

    The midpoint rule converges as 1/k^2; slowest in cells the square-to-disk
    map folds along a diagonal and at the rim, where the lift is not smooth.
    """
    model = m.MicrofacetBRDF(m.Beckmann(0.3))
    inc, out = ShirleyChiu(4), ShirleyChiu(8)
    coarse, fine = C.project(model, inc, out, 6, 6), C.project(model, inc, out, 12, 12)

    def folded(N, cell):
        ib, ia = divmod(cell, N)
        return ia == ib or ia + ib == N - 1 or 0 in (ia, ib) or N - 1 in (ia, ib)

    for i, j in [(1, 20), (7, 21), (2, 37), (9, 27), (0, 63), (15, 40)]:
        wi, wo = shirley_chiu_cell_points(4, i, 48), shirley_chiu_cell_points(8, j, 48)
        reference = model.eval(wi[:, None, :], wo[None, :, :]).mean()
        error = abs(coarse[i, j] / reference - 1)
        assert error < (2e-2 if folded(4, i) or folded(8, j) else 4e-3), (i, j, error)
        assert abs(fine[i, j] / reference - 1) < error / 2.5


def test_comparing_a_table_with_the_model_it_holds_gives_zero():
    model = m.MicrofacetBRDF(m.GGX(0.25))
    table = synthetic_table(model, ShirleyChiu(4), ShirleyChiu(12))
    c = C.compare(table, model, grid=C.GRID)  # the grid the table was made on
    assert c.overall["relative_l2"] < 1e-12
    assert c.overall["chi2"] < 1e-20
    np.testing.assert_allclose(c.albedo_model, c.albedo_table, rtol=1e-12)
    assert C.compare(table, m.MicrofacetBRDF(m.GGX(0.3)), grid=C.GRID).overall["relative_l2"] > 0.05
    converged = C.compare(table, model)  # converged: what the grid misses
    assert 1e-4 < converged.overall["relative_l2"] < 0.05


def test_chi_square_of_noise_alone_is_one_per_degree_of_freedom():
    model = m.MicrofacetBRDF(m.Beckmann(0.4))
    table = synthetic_table(model, ShirleyChiu(4), ShirleyChiu(16), noise=1.0, seed=3, k=4)
    c = C.compare(table, model, k_in=4, k_out=4, min_rays=0)
    dof = c.overall["dof"]
    assert abs(c.overall["chi2_per_dof"] - 1) < 4 * np.sqrt(2 / dof)
    assert c.overall["relative_l2"] == pytest.approx(c.overall["noise_l2"], rel=0.1)


def test_theta_max_leaves_out_grazing_cells():
    model = m.Lambert(0.5)
    table = synthetic_table(model, ShirleyChiu(4), ShirleyChiu(8))
    c = C.compare(table, model, theta_max=np.radians(60))
    assert not c.mask[table.incident.theta_center > np.radians(60)].any()
    assert not c.mask[:, table.outgoing.theta_center > np.radians(60)].any()
    with pytest.raises(gonio.GonioError, match="theta_max"):
        C.compare(table, model, theta_max=0.0)


def test_fit_error_bars_are_the_spread_of_fits_to_independent_noise():
    """The sandwich standard error of alpha matches the scatter of alpha over 12 noise realisations."""
    truth = m.MicrofacetBRDF(m.Beckmann(0.35))
    exact = C.project(truth, ShirleyChiu(3), ShirleyChiu(10), 3, 3)
    fits = []
    for seed in range(12):
        table = synthetic_table(truth, ShirleyChiu(3), ShirleyChiu(10), rays=20_000, noise=1.0, seed=seed, k=3)
        fits.append(fitting.fit(table, "beckmann", k_in=3, k_out=3))
    assert np.allclose(exact, C.project(truth, ShirleyChiu(3), ShirleyChiu(10), 3, 3))
    alphas = np.array([f.params["alpha"] for f in fits])
    stderr = np.mean([f.stderr["alpha"] for f in fits])
    assert abs(alphas.mean() - 0.35) < 3 * stderr / np.sqrt(len(fits))
    assert 0.6 < alphas.std(ddof=1) / stderr < 1.5, (alphas.std(ddof=1), stderr)
    last = fits[-1]
    assert last.success
    assert last.comparison.overall["dof"] == np.sum(last.comparison.dof) - 1  # one fitted parameter


def test_anisotropic_fit_recovers_axes_and_rotation_in_canonical_form():
    truth = m.MicrofacetBRDF(m.Beckmann(0.4, 0.15, np.radians(110)))  # = (0.15, 0.4) at 20 deg
    table = synthetic_table(truth, ShirleyChiu(4), ShirleyChiu(16), k=4)
    a_u, a_v, rotation = C.lobe_moments(table)  # the start, read off the lobe at normal incidence
    assert a_u < a_v
    assert abs(np.degrees(rotation) - 20) < 5
    result = fitting.fit(table, "beckmann-aniso", k_in=4, k_out=4)
    assert result.params["alpha_x"] == pytest.approx(0.15, rel=0.02)
    assert result.params["alpha_y"] == pytest.approx(0.4, rel=0.02)
    assert np.degrees(result.params["rotation"]) == pytest.approx(20, abs=1.0)


def test_canonical_form_moves_errors_with_their_axes():
    cov = {"alpha_x": {"alpha_x": 1e-4, "alpha_y": 2e-5}, "alpha_y": {"alpha_x": 2e-5, "alpha_y": 4e-4}}
    values, moved = fitting._canonical({"alpha_x": 0.2, "alpha_y": 0.5, "rotation": 2.0}, cov)
    assert values["alpha_x"] == 0.5
    assert values["alpha_y"] == 0.2
    assert moved == {"alpha_y": {"alpha_y": 1e-4, "alpha_x": 2e-5}, "alpha_x": {"alpha_y": 2e-5, "alpha_x": 4e-4}}
    assert values["rotation"] == pytest.approx(2.0 - np.pi / 2)


def test_collimated_incidence_compares_and_fits():
    """A directions table has no incident cells to weight by: each direction counts once."""
    truth = m.MicrofacetBRDF(m.GGX(0.3))
    table = synthetic_table(truth, Directions(np.radians([0.0, 30.0, 60.0]), np.zeros(3)), ShirleyChiu(16))
    c = C.compare(table, m.MicrofacetBRDF(m.GGX(0.35)))
    assert 0.01 < c.overall["relative_l2"] < 1
    assert fitting.fit(table, "ggx", grid=16).params["alpha"] == pytest.approx(0.3, rel=0.01)


def test_a_table_with_no_finished_cell_is_refused():
    table = synthetic_table(m.Lambert(0.5), ShirleyChiu(2), ShirleyChiu(4))
    table.stats["done"][:] = False
    with pytest.raises(gonio.GonioError, match="no finished incident cell"):
        C.compare(table, m.Lambert(0.5))


def test_fit_refuses_unknown_families_and_parameters():
    table = synthetic_table(m.Lambert(0.5), ShirleyChiu(2), ShirleyChiu(4))
    with pytest.raises(gonio.GonioError, match="must be one of"):
        fitting.fit(table, "torrance")
    with pytest.raises(gonio.GonioError, match="no parameter"):
        fitting.fit(table, "beckmann", {"roughness": 0.2})
    assert fitting.fit(table, "lambert", grid=8).params["albedo"] == pytest.approx(0.5, rel=1e-6)


def test_simulated_gaussian_surface_fits_beckmann_to_its_slope_alpha():
    """Single scattering, F = 1: the fitted Beckmann alpha is the surface's measured slope alpha within 5%,
    and Phong, which has no masking and no lobe that widens off the normal, fits worse."""
    surface = {"generator": "gaussian", "resolution": 256, "correlation_length": 1 / 32, "alpha": 0.4, "seed": 2}
    table = run(
        {
            "surface": surface,
            "incident": {"scheme": "shirley-chiu", "resolution": 4},
            "receiver": {"scheme": "shirley-chiu", "resolution": 16},
            "simulation": {"rays_per_cell": 40_000, "seed": 1},
        }
    )
    hf = gonio.Heightfield.gaussian(resolution=256, correlation_length=1 / 32, alpha=0.4, seed=2)
    ax, ay = gonio.surface_stats(hf).alpha
    alpha = np.sqrt((ax**2 + ay**2) / 2)
    beckmann = fitting.fit(table, "beckmann", grid=32)
    assert beckmann.params["alpha"] == pytest.approx(alpha, rel=0.05)
    phong = fitting.fit(table, "phong", grid=32)
    assert phong.residual > 2 * beckmann.residual


# -- the converged projection -------------------------------------------------------------------


def beckmann_smith_albedo(alpha: float, theta: float, n: int = 200) -> float:
    """Directional albedo of Beckmann-Smith, written here in slope space (Gauss-Hermite), apart from gonio's cells.

    ``int f cos_o dwo = int P22(p, q) G1(wi) G1(wo) (wi.h) / (cos_i cos_h) dp dq`` (Walter et al. 2007,
    with ``D(h) dwh = P22 dp dq / cos_h`` and ``dwo = 4 |wo.h| dwh``).
    """
    x, w = np.polynomial.hermite.hermgauss(n)
    p, q = np.meshgrid(alpha * x, alpha * x)
    weights = np.outer(w, w) / np.pi
    wi = np.array([np.sin(theta), 0.0, np.cos(theta)])
    h = np.stack([-p, -q, np.ones_like(p)], -1)
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    c = h @ wi
    wo = 2 * c[..., None] * h - wi
    dist = m.Beckmann(alpha)
    value = np.where((wo[..., 2] > 0) & (c > 0), dist.G1(wi) * dist.G1(wo) * c / (wi[2] * h[..., 2]), 0.0)
    return float(np.sum(weights * value))


@pytest.mark.parametrize("alpha", [0.05, 0.01, 0.003])
@pytest.mark.parametrize("theta", [40.0, 80.0])
def test_sharp_lobes_project_to_their_directional_albedo(alpha, theta, figure):
    """The fixed grid gets sharp lobes wrong by up to 100%; the converged projection to 1e-3, grazing included."""
    model = m.MicrofacetBRDF(m.Beckmann(alpha))
    incident, outgoing = Directions(np.radians([theta]), np.zeros(1)), ShirleyChiu(32)
    P = outgoing.projected_solid_angle
    reference = beckmann_smith_albedo(alpha, np.radians(theta))
    grid = float(C.project(model, incident, outgoing)[0] @ P)
    converged = C.project_converged(model, incident, outgoing)
    albedo = float(converged.values[0] @ P)
    figure(
        f"Beckmann {alpha} at {theta:g} deg",
        f"directional albedo {reference:.5f}; fixed grid {grid:.4f}, converged {albedo:.5f} "
        f"({albedo / reference - 1:+.1e}, estimated {converged.albedo_error(outgoing)[0]:.1e}), "
        f"{converged.evaluations:,} evaluations",
    )
    assert converged.converged
    assert abs(albedo / reference - 1) < 1e-3
    assert converged.albedo_error(outgoing)[0] < 2e-3


def test_converged_cell_averages_agree_with_a_fine_independent_quadrature():
    """Pairs of wide cells (Shirley-Chiu 4 and 8, all folded or at the rim), against conftest's own map.

    The reference: 48 x 48 midpoint nodes per side, give or take its own
    error (a third of its difference from 24 x 24). Such wide cells may use
    up the refinement's budget; then the error it states must hold.
    """
    model = m.MicrofacetBRDF(m.Beckmann(0.2))
    inc, out = ShirleyChiu(4), ShirleyChiu(8)
    converged = C.project_converged(model, inc, out)

    def midpoint(i, j, k):
        wi, wo = shirley_chiu_cell_points(4, i, k), shirley_chiu_cell_points(8, j, k)
        return model.eval(wi[:, None, :], wo[None, :, :]).mean()

    for i, j in [(5, 18), (10, 45), (0, 63), (15, 40), (6, 9)]:  # folded, folded, rim to rim, rim, near normal
        reference = midpoint(i, j, 48)
        own = abs(reference - midpoint(i, j, 24)) / 3
        albedo = float(converged.values[i] @ out.projected_solid_angle)
        tolerance = max(1e-3 * abs(reference), 1e-5 * albedo / out.projected_solid_angle[j])  # RTOL, or FLOOR
        stated = max(tolerance, converged.error[i, j])
        assert abs(converged.values[i, j] - reference) < 2.5 * stated + 2 * own, (i, j)


@pytest.mark.parametrize("N", [1, 3, 4])
def test_folded_cells_are_tiled_by_their_triangles(N):
    """A folded cell's triangles carry its whole area and its mean direction (conftest's own map as the judge)."""
    from gonio.projection import FINE, _Refinement

    sc = ShirleyChiu(N)
    cells = np.arange(sc.n)
    refinement = _Refinement(None, sc, sc, False, None, 1)
    quarters = np.array([[0, 0], [0.5, 0], [0, 0.5], [0.5, 0.5]])
    for cell in cells[sc.folds(cells)[:, 0] > 1]:
        w, jac = refinement._directions(np.full(4, cell), sc, quarters, np.full(4, 0.5), FINE[0])
        weights = jac * FINE[1] / 4
        assert weights.sum() == pytest.approx(1.0, abs=1e-12)
        reference = shirley_chiu_cell_points(N, cell, 400).mean(axis=0)
        np.testing.assert_allclose(np.einsum("bq,bqk->k", weights, w), reference, atol=2e-4)


@pytest.mark.slow
def test_a_default_sized_table_converges_on_every_pair_grazing_corners_included():
    """64 x 1024 cells against Beckmann 0.3: every pair within its tolerance, checked where it is hardest.

    The pairs: corner to opposite corner (both cells folded by the concentric
    map's diagonals and reaching the horizon on two sides: forward grazing),
    rim to rim, and a pole cell; the reference is conftest's own midpoint map
    (96 x 96 nodes a side, give or take a third of its difference from 48).
    """
    model = m.MicrofacetBRDF(m.Beckmann(0.3))
    inc, out = ShirleyChiu(8), ShirleyChiu(32)
    converged = C.project_converged(model, inc, out)
    assert converged.converged

    def midpoint(i, j, k):
        wi, wo = shirley_chiu_cell_points(8, i, k), shirley_chiu_cell_points(32, j, k)
        return np.mean([model.eval(wi[a : a + 256, None, :], wo[None, :, :]).mean() for a in range(0, len(wi), 256)])

    P = out.projected_solid_angle
    for i, j in [(7, 992), (39, 448), (27, 528)]:  # corner to corner, rim to rim, pole cell
        reference = midpoint(i, j, 96)
        own = abs(reference - midpoint(i, j, 48)) / 3
        albedo = float(converged.values[i] @ P)
        tolerance = max(1e-3 * abs(reference), 1e-5 * albedo / P[j])
        assert abs(converged.values[i, j] - reference) < max(tolerance, converged.error[i, j]) + 2 * own, (i, j)


def test_lambert_projects_exactly_by_the_converged_rule():
    converged = C.project_converged(m.Lambert(0.7), ShirleyChiu(3), ShirleyChiu(6))
    np.testing.assert_allclose(converged.values, 0.7 / np.pi, rtol=1e-12)
    assert converged.refined == 0


def test_a_fit_whose_axes_swap_with_one_alpha_held_keeps_its_errors():
    """The canonical form renames alpha_x and alpha_y; the errors follow whichever is free."""
    truth = m.MicrofacetBRDF(m.Beckmann(0.2, 0.5))
    table = synthetic_table(truth, ShirleyChiu(3), ShirleyChiu(10), rays=20_000, noise=1.0, seed=1, k=3)
    f = fitting.fit(table, "beckmann-aniso", fixed={"alpha_x": 0.5}, start={"rotation": np.radians(80)}, grid=16)
    assert set(f.stderr) == set(f.covariance)
    assert len(f.stderr) == 2  # alpha_y (under whichever name) and rotation
