"""Every analytic BRDF: reference values from formulas written here in angles, broadcasting,
stability at the pole and the horizon, reciprocity and energy exactly as each model claims,
and demonstrations of what Phong, Blinn-Phong, modified Blinn-Phong, Ward and Cook-Torrance violate."""

import numpy as np
import pytest
from scipy.special import erf

from gonio import models as m
from gonio.errors import GonioError


def direction(theta, phi):
    """Unit vectors; theta = 90 deg lies exactly in the plane (z = 0, not cos(pi/2) = 6e-17)."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    z = np.where(theta == np.pi / 2, 0.0, np.cos(theta))
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), z], -1)


def albedo(model, theta_i, phi_i=0.4, n_theta=600, n_phi=480):
    """int f cos(theta_o) dwo by a (theta, phi) midpoint rule in sin^2 theta (uniform in projected solid angle)."""
    u = (np.arange(n_theta) + 0.5) / n_theta  # u = sin^2 theta_o
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    wo = direction(np.arcsin(np.sqrt(u))[:, None], phi[None, :])
    return np.pi * model.eval(direction(theta_i, phi_i), wo).mean()


def beckmann_g1(theta, alpha):
    """Smith G1 of isotropic Beckmann (Walter et al. 2007, eq. 27)."""
    a = 1 / (alpha * np.tan(theta))
    return 2 / (1 + erf(a) + np.exp(-a * a) / (a * np.sqrt(np.pi)))


def half_angles(ti, pi_, to, po):
    h = direction(ti, pi_) + direction(to, po)
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    return np.arccos(h[..., 2]), np.arctan2(h[..., 1], h[..., 0]), h


def phong_ref(ti, pi_, to, po, ks, kd, n):
    r = direction(ti, pi_ + np.pi) * np.array([1, 1, 1])  # the mirror direction: same theta, opposite phi
    cos_r = np.sum(r * direction(to, po), -1)
    return ks * np.maximum(cos_r, 0) ** n / np.cos(ti) + kd


def blinn_ref(ti, pi_, to, po, ks, kd, n, divide=True):
    th, _, _ = half_angles(ti, pi_, to, po)
    return ks * np.cos(th) ** n / (np.cos(ti) if divide else 1) + kd


def walter_beckmann_ref(ti, pi_, to, po, alpha):
    th, _, _ = half_angles(ti, pi_, to, po)
    d = np.exp(-(np.tan(th) ** 2) / alpha**2) / (np.pi * alpha**2 * np.cos(th) ** 4)
    return d * beckmann_g1(ti, alpha) * beckmann_g1(to, alpha) / (4 * np.cos(ti) * np.cos(to))


def ward_ref(ti, pi_, to, po, ax, ay, rho_s, rho_d):
    th, ph, _ = half_angles(ti, pi_, to, po)
    e = -(np.tan(th) ** 2) * (np.cos(ph) ** 2 / ax**2 + np.sin(ph) ** 2 / ay**2)
    return rho_d / np.pi + rho_s * np.exp(e) / (4 * np.pi * ax * ay * np.sqrt(np.cos(ti) * np.cos(to)))


def oren_nayar_ref(ti, pi_, to, po, sigma, rho):
    s2 = sigma**2
    A, B = 1 - 0.5 * s2 / (s2 + 0.33), 0.45 * s2 / (s2 + 0.09)
    a, b = np.maximum(ti, to), np.minimum(ti, to)
    return rho / np.pi * (A + B * np.maximum(0, np.cos(pi_ - po)) * np.sin(a) * np.tan(b))


def torrance_sparrow_ref(ti, pi_, to, po):
    """The lecture notes' G = min(1, 2 (N.H)(N.V) / (V.H), 2 (N.H)(N.L) / (V.H))."""
    th, _, h = half_angles(ti, pi_, to, po)
    vh = np.sum(direction(to, po) * h, -1)
    return np.minimum(1, np.minimum(2 * np.cos(th) * np.cos(to) / vh, 2 * np.cos(th) * np.cos(ti) / vh))


MODELS = [
    m.Lambert(0.7),
    m.Phong(0.4, 0.05, 12.0),
    m.BlinnPhong(0.4, 0.05, 30.0),
    m.ModifiedBlinnPhong(0.4, 0.05, 30.0),
    m.ModifiedBlinnPhong(0.6, 0.3, 30.0, normalised=True),
    m.MicrofacetBRDF(m.Beckmann(0.3)),
    m.MicrofacetBRDF(m.GGX(0.2, 0.5, 0.4), fresnel=m.Dielectric(1.5), masking="height-correlated"),
    m.MicrofacetBRDF(m.Gaussian(0.4), fresnel=m.Conductor(0.27, 2.78)),
    m.MicrofacetBRDF(m.Beckmann(0.5), fresnel=m.Schlick(0.9), masking="v-groove"),
    m.CookTorrance(m.Gaussian(0.3), fresnel=m.Dielectric(1.5), s=0.6, rho_d=0.5),
    m.CookTorrance(m.Beckmann(0.2)),
    m.Ward(0.2, 0.4, 0.3, 0.2, rotation=0.5),
    m.OrenNayar(0.5, 0.8),
    m.KullaConty(m.MicrofacetBRDF(m.GGX(0.5), masking="height-correlated")),
]
IDS = [f"{type(x).__name__}-{k}" for k, x in enumerate(MODELS)]


@pytest.fixture
def angles(rng):
    n = 200
    return rng.uniform(0, 1.45, n), rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 1.45, n), rng.uniform(0, 2 * np.pi, n)


@pytest.mark.parametrize(
    ("model", "reference"),
    [
        (m.Phong(0.4, 0.05, 12.0), lambda *a: phong_ref(*a, 0.4, 0.05, 12.0)),
        (m.BlinnPhong(0.4, 0.05, 30.0), lambda *a: blinn_ref(*a, 0.4, 0.05, 30.0)),
        (m.ModifiedBlinnPhong(0.4, 0.05, 30.0), lambda *a: blinn_ref(*a, 0.4, 0.05, 30.0, divide=False)),
        (
            m.ModifiedBlinnPhong(0.6, 0.3, 30.0, normalised=True),
            lambda *a: blinn_ref(*a, 0.6 * 38 / (8 * np.pi), 0.3 / np.pi, 30.0, divide=False),
        ),
        (m.MicrofacetBRDF(m.Beckmann(0.3)), lambda *a: walter_beckmann_ref(*a, 0.3)),
        (m.Ward(0.2, 0.4, 0.3, 0.2), lambda *a: ward_ref(*a, 0.2, 0.4, 0.3, 0.2)),
        (m.OrenNayar(0.5, 0.8), lambda *a: oren_nayar_ref(*a, 0.5, 0.8)),
        (m.Lambert(0.7), lambda ti, *_: np.full_like(ti, 0.7 / np.pi)),
        (
            m.CookTorrance(m.Beckmann(0.3), s=0.7, rho_d=0.4),
            lambda *a: (
                0.7
                * 4
                / np.pi
                * walter_beckmann_ref(*a, 0.3)
                / (beckmann_g1(a[0], 0.3) * beckmann_g1(a[2], 0.3))
                * torrance_sparrow_ref(*a)
                + 0.3 * 0.4 / np.pi
            ),
        ),
    ],
    ids=lambda x: type(x).__name__ if isinstance(x, m.BRDF) else "",
)
def test_values_match_formulas_written_in_angles(model, reference, angles):
    ti, pi_, to, po = angles
    np.testing.assert_allclose(model.eval(direction(ti, pi_), direction(to, po)), reference(ti, pi_, to, po), rtol=1e-9)


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_broadcasting_and_unnormalised_directions(model, rng):
    wi = direction(rng.uniform(0, 1.4, (4, 1)), rng.uniform(0, 6, (4, 1)))
    wo = direction(rng.uniform(0, 1.4, (1, 5)), rng.uniform(0, 6, (1, 5)))
    values = model.eval(wi, wo)
    assert values.shape == (4, 5)
    loop = np.array([[model.eval(wi[a, 0], wo[0, b]) for b in range(5)] for a in range(4)])
    np.testing.assert_allclose(values, loop, rtol=1e-12)
    np.testing.assert_allclose(model.eval(2.5 * wi, 0.5 * wo), values, rtol=1e-12)


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_finite_and_non_negative_at_the_pole_and_the_horizon(model):
    theta = np.radians([0.0, 45.0, 89.99, 90.0])
    phi = np.radians([0.0, 90.0, 180.0, 270.0])
    t_i, p_i, t_o, p_o = np.meshgrid(theta, phi, theta, phi, indexing="ij")
    f = model.eval(direction(t_i, p_i), direction(t_o, p_o))  # a RuntimeWarning fails the test (pytest config)
    assert np.all(np.isfinite(f))
    assert np.all(f >= 0)
    assert np.all(f[t_i == np.pi / 2] == 0)
    assert np.all(f[t_o == np.pi / 2] == 0)
    below = model.eval(direction(0.3, 0.0), np.array([0.2, 0.1, -0.5]))
    assert below == 0


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_reciprocity_exactly_where_claimed(model, angles):
    ti, pi_, to, po = angles
    a, b = direction(ti, pi_), direction(to, po)
    forward, backward = model.eval(a, b), model.eval(b, a)
    if model.reciprocal:
        np.testing.assert_allclose(forward, backward, rtol=1e-12, atol=1e-300)
    else:
        assert np.max(np.abs(forward - backward) / np.maximum(forward, backward)) > 0.1


@pytest.mark.parametrize("cls", [m.Phong, m.BlinnPhong])
def test_phong_and_blinn_phong_break_reciprocity_by_cos_ratio(cls, angles):
    """The lecture notes: not reciprocal. Without kd, f(wi, wo) / f(wo, wi) = cos(theta_o) / cos(theta_i)."""
    ti, pi_, to, po = angles
    model = cls(0.5, 0.0, 8.0)
    a, b = direction(ti, pi_), direction(to, po)
    forward, backward = model.eval(a, b), model.eval(b, a)
    lit = backward > 1e-6
    np.testing.assert_allclose(forward[lit] / backward[lit], np.cos(to[lit]) / np.cos(ti[lit]), rtol=1e-9)


@pytest.mark.parametrize("cls", [m.Phong, m.BlinnPhong])
def test_phong_and_blinn_phong_gain_energy_toward_grazing(cls, figure):
    """The lecture notes: not energy conserving. A lobe reflecting 0.4 at normal incidence reflects > 1 near grazing."""
    n = 20.0
    ks = 0.4 / albedo(cls(1.0, 0.0, n), 0.0)
    model = cls(ks, 0.0, n)
    assert albedo(model, 0.0) == pytest.approx(0.4, rel=1e-6)
    grazing = albedo(model, np.radians(89.5)), albedo(model, np.radians(89.9))
    figure(cls.__name__, f"albedo 0.4 at normal incidence, {grazing[0]:.2f} at 89.5 deg, {grazing[1]:.2f} at 89.9 deg")
    assert grazing[0] > 1.0
    assert grazing[1] > 2 * grazing[0]


def test_modified_blinn_phong_normalisation_is_approximate():
    """(n + 8) / (8 pi) reflects more than ks near normal incidence: it does not conserve energy."""
    for n, lo, hi in [(10.0, 1.05, 1.10), (100.0, 1.005, 1.03)]:
        assert lo < albedo(m.ModifiedBlinnPhong(1.0, 0.0, n, normalised=True), 0.0) < hi
    assert albedo(m.ModifiedBlinnPhong(1.0, 0.0, 10.0, normalised=True), np.radians(80.0)) < 0.25


def test_ward_gains_energy_at_grazing_incidence():
    model = m.Ward(0.5, rho_s=1.0)
    assert albedo(model, 0.0) < 0.7
    assert albedo(model, np.radians(89.9), n_theta=3000) > 1.2


def test_oren_nayar_qualitative_model_passes_its_albedo_at_grazing_for_small_sigma():
    assert albedo(m.OrenNayar(0.2), np.radians(89.0), n_theta=2000) > 1.01
    for sigma in (0.5, 1.0, 3.0):
        values = [albedo(m.OrenNayar(sigma), t) for t in np.radians([0.0, 45.0, 80.0, 89.0])]
        assert max(values) < 0.96
        assert values == sorted(values)


def test_v_groove_masking_with_a_smooth_distribution_gains_energy_at_grazing():
    model = m.MicrofacetBRDF(m.Beckmann(0.1), masking="v-groove")
    assert not model.energy_conserving
    assert m.MicrofacetBRDF(m.Beckmann(0.1)).energy_conserving
    assert albedo(model, np.radians(89.0), n_theta=3000) > 1.05


def test_cook_torrance_as_written_is_4_over_pi_of_walter():
    """The lecture notes' F / pi D G / (cos cos) with a normalised D reflects 4 / pi of the microfacet form."""
    ct, walter = m.CookTorrance(m.Beckmann(0.1)), m.MicrofacetBRDF(m.Beckmann(0.1), masking="v-groove")
    for theta in np.radians([0.0, 30.0, 60.0]):
        assert albedo(ct, theta) == pytest.approx(4 / np.pi * albedo(walter, theta), rel=1e-9)
    assert albedo(ct, 0.0) > 1.2


ENERGY_CONSERVING = [
    m.Lambert(1.0),
    m.MicrofacetBRDF(m.Beckmann(0.1)),
    m.MicrofacetBRDF(m.Beckmann(0.6)),
    m.MicrofacetBRDF(m.GGX(0.8, 0.3, 1.0), masking="height-correlated"),
    m.MicrofacetBRDF(m.GGX(1.2)),
    m.MicrofacetBRDF(m.Gaussian(0.5)),
    m.MicrofacetBRDF(m.Beckmann(0.4), fresnel=m.Conductor(0.27, 2.78)),
]


@pytest.mark.parametrize("model", ENERGY_CONSERVING, ids=lambda x: repr(x)[:60])
def test_white_furnace_albedo_at_most_one_where_claimed(model):
    assert model.energy_conserving
    values = [albedo(model, t) for t in np.radians([0.0, 30.0, 60.0, 75.0, 85.0, 89.0])]
    assert max(values) <= 1.0 + 2e-3, values


@pytest.mark.parametrize(
    "base",
    [m.MicrofacetBRDF(m.Beckmann(0.3)), m.MicrofacetBRDF(m.GGX(1.0), masking="height-correlated")],
    ids=["beckmann 0.3 smith", "ggx 1 height-correlated"],
)
def test_kulla_conty_puts_back_exactly_what_single_scattering_traps(base, figure):
    """White furnace: the compensated albedo is 1 at every incidence, whatever the base loses."""
    model = m.KullaConty(base)
    thetas = np.radians([0.0, 30.0, 60.0, 75.0, 85.0])
    lost = [1 - albedo(base, t, n_theta=1200) for t in thetas]
    values = [albedo(model, t, n_theta=1200) for t in thetas]
    figure(
        f"Kulla-Conty over {base.distribution}",
        f"single scattering loses {np.round(lost, 4).tolist()}; compensated albedo {np.round(values, 4).tolist()}",
    )
    assert max(lost) > 0.01  # something to put back
    np.testing.assert_allclose(values, 1.0, atol=3e-3)
    with pytest.raises(GonioError, match="isotropic"):
        m.KullaConty(m.MicrofacetBRDF(m.GGX(0.2, 0.4)))


def test_kulla_conty_with_fresnel_facets_adds_a_series_of_lossy_bounces(figure):
    """Conductor facets: the added lobe reflects ``(1 - E(mu)) F_avg^2 E_avg / (1 - F_avg (1 - E_avg))`` (Kulla and
    Conty 2017), F_avg and E_avg integrated afresh; at F = 1 the form is the white one exactly."""
    from scipy.integrate import quad

    from gonio.fresnel import Conductor, Schlick

    d = m.Beckmann(1.0)
    white = m.KullaConty(m.MicrofacetBRDF(d, masking="height-correlated"))
    one = m.KullaConty(m.MicrofacetBRDF(d, fresnel=Schlick(1.0), masking="height-correlated"))
    wi, wo = direction(0.3, 0.0), direction(np.array([0.2, 0.9, 1.3]), np.array([2.0, 3.0, 0.5]))
    np.testing.assert_allclose(one.eval(wi, wo), white.eval(wi, wo), rtol=1e-12)
    metal = Conductor(0.47, 2.4)
    gold = m.KullaConty(m.MicrofacetBRDF(d, fresnel=metal, masking="height-correlated"))
    F_avg = 2 * quad(lambda mu: float(metal(mu)) * mu, 0, 1)[0]

    def E(theta):  # the single-scattering albedo with F = 1, by the midpoint rule of this file
        return albedo(white.base, theta, n_theta=1200)

    E_avg = 2 * quad(lambda mu: E(np.arccos(mu)) * mu, 0, 1, limit=20, epsabs=1e-4)[0]
    scale = F_avg**2 * E_avg / (1 - F_avg * (1 - E_avg))
    found = []
    for t in np.radians([0.0, 45.0, 80.0]):
        added = albedo(gold, t, n_theta=1200) - albedo(gold.base, t, n_theta=1200)
        expected = (1 - E(t)) * scale
        found.append(f"{np.degrees(t):g} deg: added {added:.4f}, expected {expected:.4f}")
        assert added == pytest.approx(expected, rel=3e-3, abs=1e-3), found
        assert albedo(gold, t) < 1
    figure(f"Kulla-Conty over gold-like facets, Beckmann 1 (F_avg {F_avg:.4f})", "; ".join(found))


def test_lambert_albedo_is_exact_and_smooth_microfacets_reflect_all():
    assert albedo(m.Lambert(0.6), 0.7) == pytest.approx(0.6, rel=1e-12)
    # with F = 1 only masking loses light: a smooth surface at normal incidence reflects ~everything
    assert albedo(m.MicrofacetBRDF(m.Beckmann(0.05)), 0.0, n_theta=4000) == pytest.approx(1.0, abs=2e-3)


def test_microfacet_smith_default_and_pinned_example():
    """DESIGN §8: MicrofacetBRDF(Beckmann(0.3, 0.3)).eval(wi, wo) is F = 1, separable Smith, Walter form."""
    model = m.MicrofacetBRDF(m.Beckmann(0.3, 0.3))
    assert model.fresnel is None
    assert model.masking == "smith"
    ti, to = np.radians(40.0), np.radians(25.0)
    got = model.eval(direction(ti, 0.0), direction(to, np.pi))
    assert got == pytest.approx(walter_beckmann_ref(ti, 0.0, to, np.pi, 0.3), rel=1e-12)


def test_bad_parameters_are_refused():
    from gonio.errors import GonioError

    for make in (
        lambda: m.Lambert(-0.1),
        lambda: m.Phong(0.3, 0.0, -1),
        lambda: m.MicrofacetBRDF(m.Beckmann(0.3), masking="cauchy"),
        lambda: m.CookTorrance(m.Beckmann(0.3), s=1.5),
        lambda: m.Beckmann(0.0),
        lambda: m.Gaussian(-1.0),
        lambda: m.Dielectric(0.0),
        lambda: m.Conductor(1.0, -2.0),
        lambda: m.Schlick(1.5),
    ):
        with pytest.raises(GonioError):
            make()


@pytest.mark.parametrize("masking", ["smith", "height-correlated", "v-groove"])
@pytest.mark.parametrize("dist", [m.Beckmann(0.3), m.GGX(0.2, 0.5, 0.7), m.Gaussian(0.4)], ids=repr)
def test_reflection_masking_is_the_general_masking_at_the_half_vector(masking, dist, angles):
    """The BRDFs' shortcut (chi+ = 1 for a half vector) agrees with MASKING evaluated in full."""
    ti, pi_, to, po = angles
    wi, wo = direction(ti, pi_), direction(to, po)
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    cos_h = np.sum(wi * h, -1)
    fast = m.reflection_masking(masking, dist, wi, wo, h[..., 2], cos_h)
    np.testing.assert_allclose(fast, m.MASKING[masking](dist, wi, wo, h), rtol=1e-12)
