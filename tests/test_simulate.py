"""The gonioreflectometer against physics: mirrors, energy, invariances, microfacet theory."""

import resource
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy import special, stats

import gonio
from gonio import Heightfield
from gonio.mesh import build_tile
from gonio.run import reuse_freed_memory
from gonio.simulate import trace_cell
from gonio.tracer import Tracer
from gonio.vec import spherical

from .conftest import run, shirley_chiu_cell_points


def chi2_test(a, b):
    """p-value that tables a and b estimate the same f_ij, from their stderr.

    Uses bins that at least 20 rays reached in both (where the normal approximation holds).
    """
    use = (a.rays_per_bin() >= 20) & (b.rays_per_bin() >= 20)
    z = (a.brdf - b.brdf)[use] / np.hypot(a.stderr, b.stderr)[use]
    return stats.chi2.sf(np.sum(z**2), use.sum()), int(use.sum())


def gaussian(resolution=128, alpha=0.5, seed=0, **extra):
    return {
        "generator": "gaussian",
        "resolution": resolution,
        "correlation_length": 8 / resolution,
        "alpha": alpha,
        "seed": seed,
        **extra,
    }


# -- flat mirror ---------------------------------------------------------------


def _klems_mirror(k: int, n_phi: list[int]) -> int:
    """The Klems cell 180 deg round in azimuth: same ring, index + n / 2."""
    first = np.concatenate([[0], np.cumsum(n_phi)])
    ring = int(np.searchsorted(first, k, side="right") - 1)
    n = n_phi[ring]
    return int(first[ring] + (k - first[ring] + n // 2) % n)


@pytest.mark.parametrize(
    ("partition", "mirror"),
    [
        ({"scheme": "shirley-chiu", "resolution": 8}, lambda k: 63 - k),  # (ia, ib) -> (7 - ia, 7 - ib)
        ({"scheme": "uniform", "resolution": [4, 8]}, lambda k: (k // 8) * 8 + (k % 8 + 4) % 8),
        ({"scheme": "klems", "resolution": "full"}, lambda k: _klems_mirror(k, [1, 8, 16, 20, 24, 24, 24, 16, 12])),
        ({"scheme": "klems", "resolution": "quarter"}, lambda k: _klems_mirror(k, [1, 8, 12, 12, 8])),
    ],
    ids=["shirley-chiu", "uniform", "klems-full", "klems-quarter"],
)
def test_flat_surface_is_a_mirror(partition, mirror, figure):
    """Every incident cell sends all its power into the mirror cell, with f = 1 / P_j there."""
    t = run(
        {
            "surface": {"generator": "flat"},
            "incident": partition,
            "receiver": partition,
            "simulation": {"rays_per_cell": 3000},
        }
    )
    P = t.outgoing.projected_solid_angle
    for i in range(t.incident.n):
        j = mirror(i)
        assert t.brdf[i, j, 0] == pytest.approx(1 / P[j], rel=1e-12)
        others = np.delete(t.brdf[i, :, 0], j)
        assert np.all(others == 0)
        assert t.stderr[i, j, 0] == 0
    assert np.abs(t.energy_closure()).max() < 1e-12
    mirror_cells = [mirror(i) for i in range(t.incident.n)]
    worst = np.abs(t.brdf[np.arange(t.incident.n), mirror_cells, 0] * P[mirror_cells] - 1).max()
    figure("flat mirror", f"worst |f P_j - 1| {worst:.1e}, worst |closure| {np.abs(t.energy_closure()).max():.1e}")
    np.testing.assert_allclose(t.energy["reflected"], 1, rtol=1e-12)
    np.testing.assert_allclose(t.albedo(), 1, rtol=1e-12)
    assert t.energy["unresolved"].max() == 0
    assert t.energy["trapped"].max() == 0


# -- energy --------------------------------------------------------------------


@pytest.mark.parametrize("max_bounces", [1, 4])
def test_energy_closes_on_a_rough_surface(max_bounces, figure):
    """reflected + trapped + unresolved = 1 per cell; unresolved < 1e-4 up to theta_i = 80 deg."""
    scene = {
        "surface": gaussian(alpha=0.8),
        "receiver": {"resolution": 8},
        "simulation": {"rays_per_cell": 20000, "max_bounces": max_bounces},
    }
    rings = run({**scene, "incident": {"scheme": "uniform", "resolution": [9, 2]}})  # 10 deg rings
    cells = run({**scene, "incident": {"scheme": "shirley-chiu", "resolution": 6}})
    directions = run(
        {**scene, "incident": {"scheme": "directions", "directions": [[0, 0], [45, 10], [70, 100], [80, 0], [80, 225]]}}
    )
    for t in (rings, cells, directions):
        assert np.abs(t.energy_closure()).max() < 1e-12
        np.testing.assert_allclose(t.energy["by_bounce"].sum(axis=1), t.energy["reflected"], rtol=1e-12)
        np.testing.assert_allclose(t.albedo(), t.energy["reflected"], rtol=1e-12)
    up_to_80 = rings.incident.theta_hi <= np.radians(80) + 1e-12
    assert up_to_80.sum() == 16
    assert rings.energy["unresolved"][up_to_80].max() < 1e-4
    assert directions.energy["unresolved"].max() < 1e-4
    assert cells.energy["unresolved"].max() < 1e-3  # the outer ring reaches the horizon
    closure = max(np.abs(t.energy_closure()).max() for t in (rings, cells, directions))
    figure(
        f"alpha 0.8, {max_bounces} bounce(s)",
        f"worst |closure| {closure:.1e}, unresolved up to 80 deg {rings.energy['unresolved'][up_to_80].max():.1e}, "
        f"to the horizon {cells.energy['unresolved'].max():.1e}",
    )
    if max_bounces == 4:  # interreflection returns the masked light: far less is trapped
        assert directions.energy["trapped"].max() < 0.01


# -- invariances -------------------------------------------------------------


def test_cyclic_shift_of_the_surface_leaves_the_brdf_unchanged(tmp_path, figure):
    """np.roll of the heightfield: same table within the error bars (chi-square); a rougher surface is not."""
    hf = Heightfield.gaussian(resolution=128, correlation_length=8 / 128, alpha=0.5, seed=5)
    np.save(tmp_path / "h.npy", hf.height)
    np.save(tmp_path / "rolled.npy", np.roll(hf.height, (37, 101), axis=(0, 1)))
    np.save(tmp_path / "rougher.npy", 1.15 * hf.height)
    base = {"incident": {"resolution": 4}, "receiver": {"resolution": 8}, "simulation": {"rays_per_cell": 40000}}

    def table(name, seed):
        return run(
            {
                **base,
                "surface": {"generator": "file", "path": str(tmp_path / name)},
                "simulation": {**base["simulation"], "seed": seed},
            }
        )

    original = table("h.npy", 0)
    p, dof = chi2_test(original, table("rolled.npy", 1))
    assert dof > 200
    assert p > 1e-3, p
    p_control, _ = chi2_test(original, table("rougher.npy", 1))
    figure("np.roll by (37, 101)", f"chi-square p = {p:.3f} over {dof} bins; 15% rougher control p = {p_control:.1e}")
    assert p_control < 1e-6  # the test can tell a 15% rougher surface apart


def test_reciprocity(figure):
    """With equal Shirley-Chiu partitions, f_ij - f_ji is consistent with the error bars."""
    t = run(
        {
            "surface": gaussian(alpha=0.5, seed=2),
            "incident": {"resolution": 5},
            "receiver": {"resolution": 5},
            "simulation": {"rays_per_cell": 60000},
        }
    )
    r = t.reciprocity_error()
    figure("reciprocity f_ij - f_ji", f"p = {r.p_value:.3f} over {r.dof} pairs, max |z| = {r.max_abs_z:.2f}")
    assert r.dof > 150
    assert r.p_value > 1e-3, r
    assert r.max_abs_z < 5


def test_thread_count_does_not_change_results():
    scene = {
        "surface": gaussian(resolution=64),
        "incident": {"resolution": 3},
        "receiver": {"resolution": 8},
        "simulation": {"rays_per_cell": 5000, "max_bounces": 3},
    }
    one = run({**scene, "simulation": {**scene["simulation"], "threads": 1}})
    two = run({**scene, "simulation": {**scene["simulation"], "threads": 2}})
    np.testing.assert_array_equal(one.brdf, two.brdf)
    np.testing.assert_array_equal(one.stderr, two.stderr)
    for term in one.energy:
        np.testing.assert_array_equal(one.energy[term], two.energy[term])
    np.testing.assert_array_equal(one.stats["segments"], two.stats["segments"])


@pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="glibc's malloc thresholds; page faults from getrusage"
)
def test_batches_in_a_worker_thread_reuse_the_memory_of_the_last():
    """After a first cell, a thread's batches take their arrays from freed memory, not fresh pages from the kernel."""
    scene = gonio.Scene.from_dict({"surface": gaussian(resolution=64), "incident": {"resolution": 2}})
    incident, outgoing = scene.incident_partition(), scene.receiver_partition()
    tracer, rays = Tracer(build_tile(scene.heightfield())), 100_000

    def faults_per_ray():
        trace_cell(tracer, incident, outgoing, 0, rays, 8, np.random.SeedSequence(0))  # the heap grows once
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for cell in range(incident.n):
            trace_cell(tracer, incident, outgoing, cell, rays, 8, np.random.SeedSequence(cell))
        return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / (incident.n * rays)

    reuse_freed_memory()  # as every run does when it starts
    with ThreadPoolExecutor(1) as worker:
        assert worker.submit(faults_per_ray).result() < 0.003  # 0.0009; 0.01 with glibc's adaptive thresholds


def test_error_bars_match_the_spread_between_seeds(figure):
    """Over independent seeds the scatter of f_ij is what stderr says (stratification may only lower it)."""
    scene = {
        "surface": gaussian(resolution=64, alpha=0.4),
        "incident": {"resolution": 2},
        "receiver": {"resolution": 6},
    }
    runs = [run({**scene, "simulation": {"rays_per_cell": 4000, "seed": s}}) for s in range(12)]
    f = np.array([t.brdf for t in runs])
    s = np.array([t.stderr for t in runs])
    use = np.mean([t.rays_per_bin() for t in runs], axis=0) > 30
    ratio = f.std(0, ddof=1)[use] / s.mean(0)[use]
    figure("12 seeds", f"median spread / stderr = {np.median(ratio):.3f}")
    assert 0.8 < np.median(ratio) < 1.1, np.median(ratio)
    # the directional albedo: its spread between seeds against its stated Monte Carlo error, which for unit
    # weights is the binomial sqrt(a (1 - a) / N), far below the bins' errors added as if independent
    albedo = np.array([t.albedo()[:, 0] for t in runs])
    stated = np.mean([t.albedo_stderr()[:, 0] for t in runs], axis=0)
    as_if_independent = np.mean(
        [np.sqrt((t.stderr[..., 0] ** 2) @ t.outgoing.projected_solid_angle**2) for t in runs], 0
    )
    spread = albedo.std(0, ddof=1)
    figure(
        "12 seeds, albedo",
        f"spread / stated error = {np.round(spread / stated, 2)}; bins as if independent: "
        f"{np.round(spread / as_if_independent, 2)}",
    )
    assert 0.6 < np.median(spread / stated) < 1.2, spread / stated


# -- microfacet theory -------------------------------------------------------


def beckmann_smith(wi, wo, alpha):
    """Beckmann D with uncorrelated Smith masking: D G1(wi) G1(wo) / (4 cos_i cos_o).

    Walter et al. 2007, eqs. 20, 25-27 (Smith G1 for Beckmann via Lambda with erf).
    """
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    cos_h = h[..., 2]
    tan2 = (1 - cos_h**2) / cos_h**2
    D = np.exp(-tan2 / alpha**2) / (np.pi * alpha**2 * cos_h**4)

    def G1(w):
        cos = w[..., 2]
        a = cos / (alpha * np.sqrt(np.maximum(1 - cos**2, 1e-300)))
        Lambda = (special.erf(a) - 1) / 2 + np.exp(-(a**2)) / (2 * a * np.sqrt(np.pi))
        return 1 / (1 + Lambda)

    return D * G1(wi) * G1(wo) / (4 * wi[..., 2] * wo[..., 2])


@pytest.mark.slow
def test_gaussian_surface_matches_beckmann_smith(figure):
    """alpha 0.4, 512^2, l = 8 samples, theta_i = 30 deg, single scattering, F = 1: relative L2 < 6%."""
    N = 16
    t = run(
        {
            "surface": gaussian(resolution=512, alpha=0.4, seed=0),
            "receiver": {"resolution": N},
            "incident": {"scheme": "directions", "directions": [[30.0, 0.0]]},
            "simulation": {"rays_per_cell": 1_000_000},
        }
    )
    wi = spherical(np.radians(30), 0.0)
    reference = np.array([beckmann_smith(wi, shirley_chiu_cell_points(N, j), 0.4).mean() for j in range(N * N)])
    f = t.brdf[0, :, 0]
    P = t.outgoing.projected_solid_angle
    rel_l2 = np.sqrt(np.sum(P * (f - reference) ** 2) / np.sum(P * reference**2))
    noise = np.sqrt(np.sum(P * t.stderr[0, :, 0] ** 2) / np.sum(P * reference**2))
    figure("Beckmann-Smith, alpha 0.4, theta_i 30", f"relative L2 {rel_l2:.2%} (Monte Carlo part {noise:.2%})")
    assert rel_l2 < 0.06
    # Uncorrelated Smith over-counts shadowing: the real surface reflects a little more.
    assert t.albedo()[0, 0] == pytest.approx(np.sum(P * reference), abs=0.01)


def _mirror(d, n):
    return d - 2 * np.dot(d, n) * n


@pytest.mark.parametrize("orientation", ["x", "y"])
def test_v_grooves_reflect_into_the_two_mirror_directions(orientation, figure):
    """beta = 20 deg at normal incidence: half the power at theta = 2 beta on either side, nothing else."""
    beta = np.radians(20)
    t = run(
        {
            "surface": {"generator": "v_grooves", "facet_angle": 20.0, "grooves": 8, "orientation": orientation},
            "incident": {"scheme": "directions", "directions": [[0.0, 0.0]]},
            "receiver": {"resolution": 31},
            "simulation": {"rays_per_cell": 40000},
        }
    )
    across = np.array([0.0, 1.0, 0.0]) if orientation == "x" else np.array([1.0, 0.0, 0.0])
    cells = []
    for sign in (1, -1):
        n = sign * np.sin(beta) * across + np.array([0, 0, np.cos(beta)])
        cells.append(int(t.outgoing.cell_of(_mirror(np.array([0, 0, -1.0]), n))))
    fraction = t.brdf[0, :, 0] * t.outgoing.projected_solid_angle
    assert fraction[cells].sum() == pytest.approx(1, rel=1e-12)
    sigma = np.sqrt(0.25 / 40000)
    figure("V-grooves 20 deg", f"shares {fraction[cells[0]]:.4f} + {fraction[cells[1]]:.4f} (expected 0.5 each)")
    for j in cells:
        assert abs(fraction[j] - 0.5) < 4 * sigma
    assert t.energy["trapped"][0, 0] == 0  # beta < 30 deg: no second bounce


def test_v_grooves_follow_torrance_sparrow_masking(figure):
    """beta = 40 deg at normal incidence: a share 2 cos(2 beta) escapes after one bounce, the rest after two."""
    beta = np.radians(40)
    rays = 50000
    scene = {
        "surface": {"generator": "v_grooves", "facet_angle": 40.0, "grooves": 4},
        "incident": {"scheme": "directions", "directions": [[0.0, 0.0]]},
        "receiver": {"resolution": 31},
    }
    single = run({**scene, "simulation": {"rays_per_cell": rays, "max_bounces": 1}})
    # V-groove G at normal incidence: min(1, 2 (n.h)(n.wo) / (wo.h)) = 2 cos(2 beta) (Torrance & Sparrow 1967)
    G = 2 * np.cos(2 * beta)
    sigma = np.sqrt(G * (1 - G) / rays)
    assert abs(single.energy["reflected"][0, 0] - G) < 4 * sigma
    assert single.energy["trapped"][0, 0] == pytest.approx(1 - single.energy["reflected"][0, 0], abs=1e-12)

    multiple = run({**scene, "simulation": {"rays_per_cell": rays, "max_bounces": 8}})
    by_bounce = multiple.energy["by_bounce"][0, :, 0]
    assert abs(by_bounce[0] - G) < 4 * sigma
    assert by_bounce[1] == pytest.approx(1 - by_bounce[0], abs=1e-12)  # 180 - 4 beta = 20 deg: escapes
    # Directions: one bounce leaves at 2 beta = 80 deg, two bounces at 180 - 4 beta = 20 deg.
    fraction = multiple.brdf[0, :, 0] * multiple.outgoing.projected_solid_angle
    down = np.array([0, 0, -1.0])
    expected = set()
    for sign in (1, -1):
        n1 = np.array([0, sign * np.sin(beta), np.cos(beta)])
        n2 = np.array([0, -sign * np.sin(beta), np.cos(beta)])
        once = _mirror(down, n1)
        twice = _mirror(once, n2)
        np.testing.assert_allclose(np.degrees(np.arccos([once[2], twice[2]])), [80, 20], atol=1e-9)
        expected |= {int(multiple.outgoing.cell_of(once)), int(multiple.outgoing.cell_of(twice))}
    assert fraction[sorted(expected)].sum() == pytest.approx(1, rel=1e-12)
    figure(
        "V-grooves 40 deg",
        f"one bounce {by_bounce[0]:.4f} (Torrance-Sparrow 2 cos 2 beta = {G:.4f}), two bounces {by_bounce[1]:.4f}",
    )


def _scored_tally(rng, rays=5000, n_out=7, pieces=1):
    """A tally of ``rays`` weighted rays escaping into random bins, from random pieces; and what went in."""
    from gonio.tally import Tally

    bins, w = rng.integers(0, n_out, rays), rng.uniform(0.2, 1.0, (rays, 2))
    piece = rng.integers(0, pieces, rays)
    tally = Tally(n_out, 1, 2, pieces)
    tally.launch(piece)
    tally.escape(1, bins, np.arange(rays), w, piece)
    return tally, bins, w, piece


def test_estimates_are_the_mean_and_standard_error_of_ray_scores(rng):
    """With weights: f_j = mean score / P_j, stderr = std(score, ddof=1) / sqrt(R) / P_j."""
    from gonio.estimate import Moments

    rays, n_out = 5000, 7
    tally, bins, w, _ = _scored_tally(rng, rays, n_out)
    P = rng.uniform(0.1, 0.5, n_out)
    e = Moments.of(tally, rays, 0).estimate(P, "none")
    f, s = e.brdf, e.stderr
    for j in range(n_out):
        score = np.where((bins == j)[:, None], w, 0.0)  # (rays, 2)
        np.testing.assert_allclose(f[j], score.mean(0) / P[j], rtol=1e-12)
        np.testing.assert_allclose(s[j], score.std(0, ddof=1) / np.sqrt(rays) / P[j], rtol=1e-9)
    np.testing.assert_allclose(e.energy["reflected"], w.mean(0), rtol=1e-12)


def test_surface_error_is_the_ratio_estimator_over_pieces_and_adds_up_over_units(rng):
    """stderr_surface = sqrt(B/(B-1) sum_b (S_b - f n_b)^2) / N / P, written out here from the rays; two units add."""
    from gonio.estimate import Moments

    rays, n_out, B = 4000, 5, 12
    parts = [_scored_tally(rng, rays, n_out, B) for _ in range(2)]
    P = rng.uniform(0.1, 0.5, n_out)
    both = Moments.of(parts[0][0], rays, 0) + Moments.of(parts[1][0], rays, 0, first_piece=B)
    e = both.estimate(P, "pieces")
    scores = np.concatenate(
        [np.where((bins[:, None] == np.arange(n_out))[..., None], w[:, None], 0.0) for _, bins, w, _ in parts]
    )
    pieces = np.concatenate([piece + k * B for k, (*_, piece) in enumerate(parts)])  # (2 rays, n_out, 2) and (2 rays,)
    N, f = len(pieces), scores.mean(0)
    S = np.stack([scores[pieces == b].sum(0) for b in range(2 * B)])
    n = np.bincount(pieces, minlength=2 * B)[:, None, None]
    expected = np.sqrt(2 * B / (2 * B - 1) * ((S - f * n) ** 2).sum(0)) / N / P[:, None]
    np.testing.assert_allclose(e.stderr_surface, np.maximum(expected, e.stderr), rtol=1e-9)
    np.testing.assert_allclose(e.brdf, f / P[:, None], rtol=1e-12)
    # the groups of pieces: each group's own estimate, the same pieces in every cell
    group = np.arange(2 * B) % 16
    for g in range(16):
        mine = np.isin(pieces, np.flatnonzero(group == g))
        np.testing.assert_allclose(e.batches[g], scores[mine].mean(0) / P[:, None], rtol=1e-9)


def test_target_error_stops_at_the_target_and_its_error_bars_are_honest(figure):
    """Each cell runs until its error meets the target; an independent 10x run agrees within the bars."""
    common = {
        "surface": {"generator": "gaussian", "resolution": 128, "correlation_length": 1 / 16, "alpha": 0.4},
        "incident": {"resolution": 3},
        "receiver": {"resolution": 10},
    }
    table = run(common | {"simulation": {"rays_per_cell": 4000, "target_error": 0.06, "seed": 1}})
    rays = table.stats["rays"]
    assert np.all(table.relative_error()[:, 0] <= 0.06)
    assert np.all(rays % 4000 == 0)
    assert rays.min() > 4000
    assert len(set(rays.tolist())) > 1
    reference = run(common | {"simulation": {"rays_per_cell": int(10 * rays.max()), "seed": 2}})
    main = table.rays_per_bin()[..., 0] > 100  # bins with Gaussian error bars
    z = (table.brdf - reference.brdf)[..., 0][main] / np.hypot(table.stderr, reference.stderr)[..., 0][main]
    figure(
        "target_error 0.06",
        f"achieved {table.relative_error()[:, 0].min():.4f}..{table.relative_error()[:, 0].max():.4f} with "
        f"{rays.min():,}..{rays.max():,} rays; z against a 10x run: mean {np.mean(z):+.3f}, std {np.std(z):.3f}",
    )
    assert abs(np.std(z) - 1) < 0.1
    assert abs(np.mean(z)) < 0.1


def test_ray_cap_bounds_a_target_that_cannot_be_met():
    table = run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.4},
            "incident": {"resolution": 2},
            "receiver": {"resolution": 16},
            "simulation": {"rays_per_cell": 1000, "target_error": 0.001, "max_rays_per_cell": 3000},
        }
    )
    assert np.all(table.stats["rays"] == 3000)
    assert np.all(table.relative_error()[:, 0] > 0.001)


def test_sobol_sampler_estimates_and_error_bars_agree_with_a_reference(figure):
    """Randomised QMC: 16 scrambles, error bars from their spread; z against an independent 8x run is N(0, 1)."""
    common = {
        "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.5},
        "incident": {"resolution": 3},
        "receiver": {"resolution": 8},
    }
    table = run(common | {"simulation": {"rays_per_cell": 16 * 4096, "sampler": "sobol", "seed": 1}})
    reference = run(common | {"simulation": {"rays_per_cell": 8 * 16 * 4096, "seed": 2}})
    np.testing.assert_allclose(table.energy_closure(), 0, atol=1e-12)
    assert np.all(table.stats["rays"] == 16 * 4096)
    main = reference.rays_per_bin()[..., 0] > 800  # >= 100 rays per bin in the Sobol run
    z = (table.brdf - reference.brdf)[..., 0][main] / np.hypot(table.stderr, reference.stderr)[..., 0][main]
    assert z.size > 100
    figure(
        "Sobol, 16 scrambles",
        f"z against an 8x random run over {z.size} bins: mean {np.mean(z):+.3f}, std {np.std(z):.3f}",
    )
    assert abs(np.std(z) - 1) < 0.2
    assert abs(np.mean(z)) < 0.2


@pytest.mark.parametrize(
    ("simulation", "message"),
    [
        ({"sampler": "sobol", "rays_per_cell": 100_000}, r"16 x a power of 2 \(e\.g\. 131,072"),
        ({"sampler": "sobol", "rays_per_cell": 16 * 1024, "target_error": 0.05}, "target_error is for"),
    ],
)
def test_sobol_budget_is_checked(simulation, message):
    with pytest.raises(gonio.GonioError, match=message):
        gonio.Scene.from_dict({"simulation": simulation})


def test_a_theta_range_simulates_only_its_incident_cells(tmp_path):
    table = run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.3},
            "incident": {"resolution": 4, "theta": [0.0, 40.0]},
            "receiver": {"resolution": 8},
            "simulation": {"rays_per_cell": 2000},
        },
        output=tmp_path / "t.h5",
    )
    inner = table.incident.theta_center <= np.radians(40)
    assert 0 < inner.sum() < table.incident.n
    np.testing.assert_array_equal(table.stats["done"], inner)
    assert np.all(table.stats["rays"][~inner] == 0)
    assert np.all(table.stats["segments"][~inner] == 0)
    assert table.complete
    low, high = spherical(np.radians(10.0), 0.3), spherical(np.radians(70.0), 0.3)
    up = np.array([0.0, 0.0, 1.0])
    assert np.isfinite(table.eval(low, up)).all()
    assert np.isnan(table.eval(high, up)).all()  # not simulated: no value, rather than a zero
    assert gonio.BRDFTable.load(tmp_path / "t.h5").stats["done"].sum() == inner.sum()
    with pytest.raises(gonio.GonioError, match="holds no incident cell centre"):
        gonio.Scene.from_dict({"incident": {"resolution": 2, "theta": [0.0, 5.0]}}).incident_cells()
