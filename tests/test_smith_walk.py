"""The random walk on the Smith microsurface (Heitz et al. 2016) against what it must be.

Every check is against an independent formula or a conservation law: the
visible normals against their density integrated by quadrature, the white
furnace (F = 1: every walk escapes, the albedo is 1), the first order
against the height-correlated Smith BRDF of :mod:`gonio.models`,
reciprocity; each within the walk's own Monte Carlo error.
"""

import numpy as np
import pytest

from gonio import models as m
from gonio.microfacet import GGX, Beckmann
from gonio.smith_walk import ORDERS, D_visible, SmithWalk, lambda_full, sample_visible
from gonio.vec import spherical

DISTRIBUTIONS = {
    "beckmann 0.3": Beckmann(0.3),
    "beckmann 1": Beckmann(1.0),
    "ggx 0.3": GGX(0.3),
    "ggx 1": GGX(1.0),
}


def mean_and_error(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return x.mean(0), x.std(0, ddof=1) / np.sqrt(len(x))


@pytest.mark.parametrize(
    "distribution", [Beckmann(0.4), GGX(0.4), Beckmann(0.2, 0.6, rotation=0.5), GGX(0.6, 0.2, rotation=-0.3)]
)
@pytest.mark.parametrize("theta", [10.0, 60.0, 100.0, 125.0])  # up, grazing, and from below (a ray going up)
def test_visible_normals_follow_their_density(distribution, theta):
    """Moments of sampled normals against a quadrature of D_wi over the hemisphere of normals."""
    wi = spherical(np.radians(theta), 0.7)[None, :]
    rng = np.random.default_rng(1)
    n = 200_000
    wm = sample_visible(distribution, np.repeat(wi, n, 0), rng)
    dt, dp = (np.pi / 2) / 800, (2 * np.pi) / 1600  # a midpoint grid over the hemisphere of normals
    t, p = np.meshgrid((np.arange(800) + 0.5) * dt, (np.arange(1600) + 0.5) * dp - np.pi, indexing="ij")
    grid = spherical(t, p)
    density = D_visible(distribution, np.broadcast_to(wi, grid.shape), grid) * np.sin(t) * dt * dp
    assert density.sum() == pytest.approx(1.0, abs=2e-3)  # D_wi is a density (the quadrature's own check)
    for k in range(3):
        expected = np.sum(density * grid[..., k]) / density.sum()
        sampled, error = mean_and_error(wm[:, k])
        assert abs(sampled - expected) < 4 * error + 1e-3, (k, sampled, expected, error)
    assert np.all(np.sum(wm * wi, -1) > -1e-9)  # only normals that face the ray


def test_lambda_below_the_horizon_is_minus_one_minus_lambda_above():
    w = spherical(np.radians([20.0, 70.0, 89.0]), np.array([0.1, 1.0, 2.0]))
    for d in DISTRIBUTIONS.values():
        np.testing.assert_allclose(lambda_full(d, -w), -1.0 - d.Lambda(w), rtol=1e-12)


@pytest.mark.parametrize("name", list(DISTRIBUTIONS))
def test_white_furnace_every_walk_escapes_and_next_event_estimation_integrates_to_one(name, figure):
    """F = 1: the albedo is 1 at every incidence, by the walks' escapes and by integrating eval over wo."""
    walk = SmithWalk(DISTRIBUTIONS[name])
    rng = np.random.default_rng(2)
    found = []
    for theta in (0.0, 40.0, 70.0, 85.0):
        wi = spherical(np.radians(theta), 0.0)
        wo, order, _ = walk.scatter(np.repeat(wi[None], 20_000, 0), rng)
        assert (order > 0).all()  # none trapped
        assert (wo[:, 2] > 0).all()  # every escape is upward
        # albedo = int f cos dwo, wo cosine-weighted: mean of eval / (cos / pi); its terms are heavy-tailed
        n = 100_000
        u = rng.random((n, 2))
        wo = spherical(np.arcsin(np.sqrt(u[:, 0])), 2 * np.pi * u[:, 1])
        values = walk.eval(np.repeat(wi[None], n, 0), wo, rng).sum(1)[:, 0] * np.pi / wo[:, 2]
        albedo, error = mean_and_error(values)
        found.append(f"{theta:g} deg {albedo:.4f} +- {error:.4f}")
        assert abs(albedo - 1) < 4 * error, (theta, albedo, error)
    figure(f"white furnace of the Smith walk, {name}", "; ".join(found))


@pytest.mark.parametrize("name", ["beckmann 0.3", "beckmann 1", "ggx 1"])
def test_the_first_order_is_the_height_correlated_smith_brdf(name):
    d = DISTRIBUTIONS[name]
    walk = SmithWalk(d)
    smith = m.MicrofacetBRDF(d, masking="height-correlated")
    rng = np.random.default_rng(3)
    pairs = [((0.0, 0.0), (30.0, 180.0)), ((40.0, 0.0), (40.0, 180.0)), ((70.0, 0.0), (50.0, 150.0))]
    n = 100_000
    for (ti, pi), (to, po) in pairs:
        wi, wo = spherical(np.radians(ti), np.radians(pi)), spherical(np.radians(to), np.radians(po))
        first = walk.eval(np.repeat(wi[None], n, 0), np.repeat(wo[None], n, 0), rng)[:, 0, 0]
        value, error = mean_and_error(first)
        expected = float(smith.eval(wi[None], wo[None])[0]) * wo[2]
        assert abs(value - expected) < 4 * error + 1e-12 * expected, (ti, to, value, expected, error)


def test_multiple_scattering_is_reciprocal():
    """f(wi, wo) = f(wo, wi): eval gives f cos(theta_o), so the two sides differ by their cosines."""
    walk = SmithWalk(Beckmann(0.8))
    rng = np.random.default_rng(4)
    wi, wo = spherical(np.radians(20.0), 0.0), spherical(np.radians(65.0), np.radians(120.0))
    n = 200_000
    a, ea = mean_and_error(walk.eval(np.repeat(wi[None], n, 0), np.repeat(wo[None], n, 0), rng)[:, 1:, 0].sum(1))
    b, eb = mean_and_error(walk.eval(np.repeat(wo[None], n, 0), np.repeat(wi[None], n, 0), rng)[:, 1:, 0].sum(1))
    assert abs(a / wo[2] - b / wi[2]) < 4 * np.hypot(ea / wo[2], eb / wi[2])
    assert a > 10 * ea  # a value worth testing: orders >= 2 are there


def single_scattering_albedo(distribution, theta_i: float, n: int = 600) -> float:
    """``int f cos(theta_o) dwo`` of the height-correlated Smith BRDF, by a midpoint rule over the hemisphere."""
    brdf = m.MicrofacetBRDF(distribution, masking="height-correlated")
    dt, dp = (np.pi / 2) / n, (2 * np.pi) / (2 * n)
    t, p = np.meshgrid((np.arange(n) + 0.5) * dt, (np.arange(2 * n) + 0.5) * dp, indexing="ij")
    wo = spherical(t, p).reshape(-1, 3)
    wi = np.repeat(spherical(np.radians(theta_i), 0.0)[None], len(wo), 0)
    return float(np.sum(brdf.eval(wi, wo) * wo[:, 2] * np.sin(t).ravel()) * dt * dp)


@pytest.mark.parametrize("name", ["beckmann 1", "ggx 1"])
def test_walks_escape_by_order_and_the_first_is_single_scattering(name, figure):
    """The energy of order 1 is the height-correlated Smith albedo; the rest is what multiple scattering restores."""
    walk = SmithWalk(DISTRIBUTIONS[name])
    rng = np.random.default_rng(5)
    found = []
    for theta in (0.0, 60.0):
        n = 100_000
        _, order, _ = walk.scatter(np.repeat(spherical(np.radians(theta), 0.0)[None], n, 0), rng)
        share = np.bincount(np.minimum(order, ORDERS), minlength=ORDERS + 1)[1:] / n
        error = np.sqrt(share * (1 - share) / n)
        expected = single_scattering_albedo(DISTRIBUTIONS[name], theta)
        found.append(f"{theta:g} deg: orders 1, 2, >=3 {np.round(share, 4).tolist()} (Smith {expected:.4f})")
        assert share.sum() == pytest.approx(1.0)
        assert abs(share[0] - expected) < 4 * error[0] + 2e-4  # 2e-4: the quadrature's own error
        assert share[1] > 10 * error[1]
    figure(f"energy by order of the Smith walk, {name}", "; ".join(found))


def test_walk_table_order_one_is_the_projected_smith_brdf_and_the_energy_closes(figure):
    """Cell averages of the walks' first order against the height-correlated Smith BRDF projected onto the cells."""
    from gonio.binning import ShirleyChiu
    from gonio.projection import project_converged
    from gonio.smith_walk import walk_table

    d = Beckmann(0.5)
    incident, outgoing = ShirleyChiu(2), ShirleyChiu(8)
    t = walk_table(SmithWalk(d), incident, outgoing, 100_000, np.random.default_rng(6))
    smith = project_converged(m.MicrofacetBRDF(d, masking="height-correlated"), incident, outgoing).values
    f, s = t["brdf"][..., 0, 0], t["stderr"][..., 0, 0]
    seen = s > 0
    z = (f - smith)[seen] / s[seen]
    figure("Smith walk, order 1 on 4 x 64 cells", f"chi2/dof {np.mean(z**2):.2f} over {seen.sum()} bins")
    assert 0.8 < np.mean(z**2) < 1.25
    P = outgoing.projected_solid_angle
    np.testing.assert_allclose((t["brdf"][..., ORDERS, 0] * P).sum(1), 1.0, rtol=1e-12)  # F = 1: all of it leaves
    np.testing.assert_allclose(t["energy"][:, :ORDERS].sum(1), t["energy"][:, ORDERS], rtol=1e-12)


def test_a_conductor_walk_keeps_the_facets_reflectance_and_its_first_order_is_smith_with_fresnel(figure):
    """Gold-like facets: order 1 is the Fresnel-weighted height-correlated Smith BRDF; what is lost is absorbed."""
    from gonio.binning import ShirleyChiu
    from gonio.fresnel import Conductor
    from gonio.smith_walk import walk_table

    d, gold = Beckmann(0.6), Conductor(0.47, 2.4)
    walk, rng = SmithWalk(d, fresnel=gold), np.random.default_rng(8)
    smith = m.MicrofacetBRDF(d, fresnel=gold, masking="height-correlated")
    n = 100_000
    for (ti, pi), (to, po) in [((0.0, 0.0), (30.0, 180.0)), ((60.0, 0.0), (50.0, 170.0))]:
        wi, wo = spherical(np.radians(ti), np.radians(pi)), spherical(np.radians(to), np.radians(po))
        value, error = mean_and_error(walk.eval(np.repeat(wi[None], n, 0), np.repeat(wo[None], n, 0), rng)[:, 0, 0])
        expected = float(smith.eval(wi[None], wo[None])[0]) * wo[2]
        assert abs(value - expected) < 4 * error + 1e-12 * expected, (ti, value, expected, error)
    t = walk_table(walk, ShirleyChiu(1), ShirleyChiu(8), 100_000, rng)
    white = walk_table(SmithWalk(d), ShirleyChiu(1), ShirleyChiu(8), 100_000, rng)
    e, w = t["energy"][0, :, 0], white["energy"][0, :, 0]
    figure(
        "gold walk, Beckmann 0.6", f"energy by order {np.round(e[:3], 4).tolist()}, all {e[3]:.4f}; F = 1: {w[3]:.4f}"
    )
    assert 0 < e[3] < w[3]  # the facets absorb
    assert e[1] / w[1] < e[0] / w[0]  # a second bounce loses more: two reflectances


def test_channels_share_their_paths_and_keep_their_own_reflectance():
    """A walk of three conductors at once is, channel by channel, the walk of each alone on the same random numbers."""
    from gonio.fresnel import Conductor

    d = Beckmann(0.7)
    metals = (Conductor(0.18, 3.4), Conductor(0.47, 2.4), Conductor(1.3, 1.9))
    wi = np.repeat(spherical(np.radians(35.0), 0.2)[None], 5_000, 0)
    wo = np.repeat(spherical(np.radians(50.0), 2.9)[None], 5_000, 0)
    every = SmithWalk(d, fresnel=metals).eval(wi, wo, np.random.default_rng(11))
    assert every.shape == (5_000, ORDERS, 3)
    for c, metal in enumerate(metals):
        alone = SmithWalk(d, fresnel=metal).eval(wi, wo, np.random.default_rng(11))
        np.testing.assert_array_equal(every[..., c], alone[..., 0])
    assert len({float(every[..., c].mean()) for c in range(3)}) == 3  # the channels differ


def walter_btdf_cos(d, ior: float, wi: np.ndarray, wo: np.ndarray) -> float:
    """``f_t cos(theta_o)`` of a rough dielectric, single scattering (Walter et al. 2007, eq. 21), written afresh.

    ``wo`` below; ``eta = ior``; the masking-shadowing height-correlated for
    transmission, ``G2 = B(1 + Lambda(wi), 1 + Lambda(-wo))`` (Heitz 2014, eq. 101).
    """
    from scipy.special import beta

    from gonio.fresnel import Dielectric

    ht = -(wi + ior * wo)
    ht = ht / np.linalg.norm(ht) * np.sign(ht[2])
    i, o = wi @ ht, wo @ ht
    if i <= 0 or o >= 0:
        return 0.0
    G2 = beta(1 + d.Lambda(wi[None])[0], 1 + d.Lambda(-wo[None])[0])
    F = Dielectric(ior)(i)
    D = d.D(ht[None])[0]
    return float(abs(i) * abs(o) * ior**2 * (1 - F) * D * G2 / (wi[2] * (i + ior * o) ** 2))


@pytest.mark.parametrize("name", ["beckmann 0.3", "ggx 1"])
def test_a_dielectric_walk_reflects_or_refracts_and_its_first_order_is_walter(name):
    """Index 1.5: order 1 is the height-correlated single-scattering BSDF, reflected (with F) and transmitted."""
    from gonio.fresnel import Dielectric

    d = DISTRIBUTIONS[name]
    walk, rng = SmithWalk(d, fresnel=Dielectric(1.5), transmission=True), np.random.default_rng(12)
    smith = m.MicrofacetBRDF(d, fresnel=Dielectric(1.5), masking="height-correlated")
    n = 100_000
    for (ti, pi), (to, po) in [
        ((0.0, 0.0), (160.0, 180.0)),
        ((40.0, 0.0), (150.0, 180.0)),
        ((70.0, 0.0), (140.0, 170.0)),
        ((30.0, 0.0), (35.0, 180.0)),
    ]:
        wi, wo = spherical(np.radians(ti), np.radians(pi)), spherical(np.radians(to), np.radians(po))
        value, error = mean_and_error(walk.eval(np.repeat(wi[None], n, 0), np.repeat(wo[None], n, 0), rng)[:, 0, 0])
        expected = walter_btdf_cos(d, 1.5, wi, wo) if wo[2] < 0 else float(smith.eval(wi[None], wo[None])[0]) * wo[2]
        assert expected > 0
        assert abs(value - expected) < 4 * error + 1e-12 * expected, (ti, to, value, expected, error)


@pytest.mark.parametrize("name", ["beckmann 0.3", "beckmann 1", "ggx 1"])
def test_dielectric_white_furnace_what_is_not_reflected_is_transmitted(name, figure):
    """No absorption: R + T = 1 by integrating eval over the whole sphere; and each order's transmitted share
    is the same by the walks' escapes and by next-event estimation over the lower hemisphere."""
    from gonio.fresnel import Dielectric

    walk = SmithWalk(DISTRIBUTIONS[name], fresnel=Dielectric(1.5), transmission=True)
    rng = np.random.default_rng(13)
    found, tested = [], []
    for theta in (0.0, 40.0, 70.0, 85.0):
        wi = spherical(np.radians(theta), 0.0)
        m = 100_000
        wo, order, _ = walk.scatter(np.repeat(wi[None], m, 0), rng)
        assert (order > 0).all()  # none trapped
        down = wo[:, 2] < 0
        escaped = np.array([np.mean(down & (np.minimum(order, ORDERS) == k)) for k in range(1, ORDERS + 1)])
        escaped_error = np.sqrt(escaped * (1 - escaped) / m)
        n = 100_000  # wo cosine-weighted on the upper or lower hemisphere, each with probability 1/2
        u = rng.random((n, 3))
        wo = spherical(np.arcsin(np.sqrt(u[:, 0])), 2 * np.pi * u[:, 1])
        below = u[:, 2] >= 0.5
        wo[:, 2] *= np.where(below, -1.0, 1.0)
        values = walk.eval(np.repeat(wi[None], n, 0), wo, rng)[..., 0] * 2 * np.pi / np.abs(wo[:, 2])[:, None]
        total, error = mean_and_error(values.sum(1))
        estimated, estimated_error = mean_and_error(values * below[:, None])  # (ORDERS,): the lower half alone
        found.append(
            f"{theta:g} deg R + T {total:.4f} +- {error:.4f}, T by order {np.round(escaped, 4).tolist()} "
            f"escaped, {np.round(estimated, 4).tolist()} estimated"
        )
        assert abs(total - 1) < 4 * error, (theta, total, error)
        assert 0 < escaped.sum() < 1  # some of each
        # an order's next-event estimate is heavy-tailed where few walks reach it and its lobe is sharp: compare
        # the orders that carry 0.5% of the light or more
        shown = escaped > 0.005
        assert np.all((np.abs(escaped - estimated) <= 4 * np.hypot(escaped_error, estimated_error))[shown]), found[-1]
        tested.append(escaped[1] > 10 * escaped_error[1])
    assert any(tested)  # a second order worth testing, at some incidence
    figure(f"dielectric white furnace of the Smith walk, {name}, index 1.5", "; ".join(found))
