"""Fresnel terms against the lecture notes' sin/tan form, and conductors against Born & Wolf's sin/tan real form
and their complex amplitudes."""

import numpy as np
import pytest

from gonio.models import Conductor, Dielectric, Schlick


def fresnel_sin_tan(phi, mu):
    """The lecture notes: F = (sin^2(phi - t) / sin^2(phi + t) + tan^2(phi - t) / tan^2(phi + t)) / 2."""
    t = np.arcsin(np.sin(phi) / mu)
    return 0.5 * (np.sin(phi - t) ** 2 / np.sin(phi + t) ** 2 + np.tan(phi - t) ** 2 / np.tan(phi + t) ** 2)


def conductor_real_form(theta, n, k):
    """Unpolarised conductor reflectance in real arithmetic (Born & Wolf §13.2; Cook & Torrance 1982 appendix)."""
    s2, c = np.sin(theta) ** 2, np.cos(theta)
    root = np.sqrt((n * n - k * k - s2) ** 2 + 4 * n * n * k * k)
    a = np.sqrt(0.5 * (root + n * n - k * k - s2))
    b2 = 0.5 * (root - (n * n - k * k - s2))
    rs = (a * a + b2 - 2 * a * c + c * c) / (a * a + b2 + 2 * a * c + c * c)
    st = np.sin(theta) * np.tan(theta)
    rp = rs * (a * a + b2 - 2 * a * st + st * st) / (a * a + b2 + 2 * a * st + st * st)
    return 0.5 * (rs + rp)


ANGLES = np.radians([1.0, 15.0, 30.0, 45.0, 60.0, 75.0, 85.0, 89.0])


@pytest.mark.parametrize("ior", [1.33, 1.5, 2.4])
def test_dielectric_matches_the_sin_tan_form(ior):
    np.testing.assert_allclose(Dielectric(ior)(np.cos(ANGLES)), fresnel_sin_tan(ANGLES, ior), rtol=1e-10)


def test_dielectric_is_stable_at_normal_and_grazing_incidence():
    f = Dielectric(1.5)
    assert f(1.0) == pytest.approx(0.04, rel=1e-12)  # ((n - 1) / (n + 1))^2, where sin/tan is 0/0
    assert f(np.float32(1.0)) == pytest.approx(0.04, rel=1e-7)
    assert f(0.0) == 1.0
    assert f(1 - 1e-15) == pytest.approx(0.04, rel=1e-9)
    assert Dielectric(1.0)(np.array([0.0, 0.5, 1.0])).tolist() == [0.0, 0.0, 0.0]


def test_total_internal_reflection_from_inside():
    f = Dielectric(1.5)
    critical = np.arcsin(1 / 1.5)
    inside = -np.cos(np.array([critical + 1e-6, 1.0, 1.5]))  # negative cosine: arriving from inside
    assert np.all(f(inside) == 1.0)
    below = -np.cos(np.radians([0.0, 20.0, 40.0]))
    np.testing.assert_allclose(f(below), fresnel_sin_tan(np.radians([1e-9, 20.0, 40.0]), 1 / 1.5), rtol=1e-6)
    assert np.all(f(-np.cos(np.linspace(0, critical, 50))) <= 1)


@pytest.mark.parametrize(("n", "k"), [(0.27, 2.78), (1.2, 7.3), (0.05, 3.9), (1.5, 0.0)])
def test_conductor_matches_the_real_form(n, k):
    np.testing.assert_allclose(Conductor(n, k)(np.cos(ANGLES)), conductor_real_form(ANGLES, n, k), rtol=1e-9)
    normal = ((n - 1) ** 2 + k * k) / ((n + 1) ** 2 + k * k)
    assert Conductor(n, k)(1.0) == pytest.approx(normal, rel=1e-12)
    assert Conductor(n, k)(0.0) == pytest.approx(1.0, abs=1e-12)


def conductor_amplitudes(cos_theta, n, k):
    """Unpolarised conductor reflectance from the complex Fresnel amplitudes r_s, r_p (Born & Wolf §13.2)."""
    eta2 = complex(n, k) ** 2
    root = np.sqrt(eta2 - (1 - cos_theta**2) + 0j)  # eta cos(theta_t), principal branch
    rs = (cos_theta - root) / (cos_theta + root)
    rp = (eta2 * cos_theta - root) / (eta2 * cos_theta + root)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


@pytest.mark.parametrize(("n", "k"), [(0.27, 2.78), (1.2, 7.3), (0.05, 3.9), (1.5, 0.0), (0.6, 0.0), (2.5, 1e-6)])
def test_conductor_matches_the_complex_amplitudes_from_pole_to_horizon(n, k):
    """Including n < 1 with k = 0 (total reflection beyond the critical angle) and the end points."""
    c = np.r_[0.0, 1e-12, np.cos(np.linspace(0, np.pi / 2, 200)), 1.0]
    np.testing.assert_allclose(Conductor(n, k)(c), conductor_amplitudes(c, n, k), rtol=1e-10, atol=1e-14)


def test_conductor_without_an_interface_reflects_nothing():
    np.testing.assert_array_equal(Conductor(1.0, 0.0)(np.array([0.0, 0.5, 1.0])), 0.0)


def test_conductor_without_absorption_is_the_dielectric():
    c = np.linspace(0, 1, 101)
    np.testing.assert_allclose(Conductor(1.7, 0.0)(c), Dielectric(1.7)(c), rtol=1e-12, atol=1e-15)


def test_schlick_end_points_and_range():
    f = Schlick.from_ior(1.5)
    assert f(1.0) == pytest.approx(0.04)
    assert f(0.0) == 1.0
    values = f(np.linspace(0, 1, 1001))
    assert np.all((values >= 0.04 - 1e-15) & (values <= 1))
    # an approximation: within 0.02 of the exact dielectric below 70 deg, below it everywhere there
    c = np.cos(np.radians(np.arange(0, 70, 5.0)))
    exact = Dielectric(1.5)(c)
    assert np.all(np.abs(f(c) - exact) < 0.02)
    assert np.all(f(c[1:]) < exact[1:])
