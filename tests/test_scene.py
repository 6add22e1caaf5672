"""Scene files: validation that names the key, the value and what is allowed."""

from pathlib import Path

import numpy as np
import pytest

from gonio import GonioError, Heightfield, Scene


def test_defaults_fill_every_key():
    s = Scene.from_dict({})
    assert s.surface["generator"] == "gaussian"
    assert s.surface["alpha"] == 0.4
    assert s.surface["resolution"] == 512
    assert s.surface["correlation_length"] == 0.015625
    assert s.incident == {"scheme": "shirley-chiu", "resolution": 8}
    assert s.receiver == {"scheme": "shirley-chiu", "resolution": 32}
    assert s.simulation == {"rays_per_cell": 100000, "max_bounces": 1, "seed": 0, "threads": 0, "sampler": "random"}
    assert s.effects == {
        "fresnel": "none",
        "facet": "mirror",
        "symmetry": "none",
        "pool": "auto",
        "transmission": False,
    }


def test_toml_round_trip():
    s = Scene.from_dict(
        {
            "surface": {
                "generator": "gaussian",
                "resolution": [64, 32],
                "size": [2.0, 1.0],
                "correlation_length": [0.1, 0.05],
                "rms_height": 0.01,
            },
            "incident": {"scheme": "directions", "directions": [[30, 0], [60, 90.5]]},
            "receiver": {"scheme": "uniform", "resolution": [9, 36]},
        }
    )
    assert Scene.from_toml_text(s.to_toml()) == s


def test_default_scene():
    s = Scene.default()
    assert s.surface["alpha"] == 0.3
    assert s.surface["resolution"] == 256
    assert s.incident["resolution"] == 8
    assert s.receiver["resolution"] == 32
    hf = s.heightfield()
    assert hf.shape == (256, 256)
    assert np.sqrt(np.mean(hf.height**2)) == pytest.approx(0.3 * (1 / 32) / 2)


def test_relative_surface_path_is_relative_to_the_scene_file(tmp_path):
    (tmp_path / "maps").mkdir()
    np.save(tmp_path / "maps" / "h.npy", np.zeros((4, 4)))
    (tmp_path / "scene.toml").write_text('[surface]\ngenerator = "file"\npath = "maps/h.npy"\n')
    s = Scene.from_toml(tmp_path / "scene.toml")
    assert s.heightfield().shape == (4, 4)


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"surface": {"alpah": 0.3}}, "unknown scene key surface.alpah"),
        ({"surfaces": {}}, r"unknown scene table \[surfaces\]"),
        ({"simulation": {"rays_per_cell": -5}}, r"simulation.rays_per_cell = -5: must be an integer in \[1, "),
        ({"simulation": {"rays_per_cell": 10.5}}, "simulation.rays_per_cell"),
        ({"simulation": {"max_bounces": True}}, "simulation.max_bounces"),
        ({"surface": {"alpha": "rough"}}, "surface.alpha = 'rough'"),
        ({"surface": {"alpha": [0.1, 0.2, 0.3]}}, "surface.alpha"),
        ({"surface": {"generator": "fractal"}}, "surface.generator = 'fractal': must be one of"),
        ({"surface": {"generator": "flat", "alpha": 0.3}}, "unknown scene key surface.alpha"),
        ({"surface": {"alpha": 0.3, "rms_height": 0.1}}, "give one of them"),
        ({"surface": {"generator": "file"}}, "surface.path is required"),
        ({"surface": {"boundary": "finite"}}, "surface.boundary"),
        ({"incident": {"scheme": "directions"}}, "incident.directions is required"),
        ({"incident": {"scheme": "directions", "directions": [[95, 0]]}}, "incident.directions"),
        ({"incident": {"resolution": [8, 8]}}, "shirley-chiu needs one integer"),
        ({"receiver": {"scheme": "uniform"}}, "uniform needs"),
        ({"receiver": {"scheme": "directions"}}, "receiver.scheme = 'directions'"),
        ({"effects": {"fresnel": "schlick"}}, "fresnel = 'schlick' needs ior or material, not neither"),
        ({"effects": {"fresnel": "dielectric", "ior": 1.5, "material": "Au"}}, "not both"),
        ({"effects": {"fresnel": "dielectric", "material": "Au"}}, "is a conductor"),
        ({"effects": {"fresnel": "conductor", "ior": 1.5}}, r"needs ior = \[n, k\]"),
        ({"effects": {"fresnel": "dielectric", "ior": [[1.5, 0.1]]}}, "takes a real ior"),
        ({"effects": {"fresnel": "dielectric", "ior": [1.5, 1.6], "channels": "rgb"}}, "2 indices for 3 channels"),
        ({"effects": {"fresnel": "conductor", "material": "Pt"}}, "effects.material = 'Pt': must be one of"),
        ({"effects": {"channels": [550.0, 550.0]}}, "distinct wavelengths"),
        ({"effects": {"channels": "cmyk"}}, "effects.channels"),
        ({"effects": {"ior": -1}}, "effects.ior = -1: must be a positive number"),
        ({"effects": {"fresnel": "fresnell"}}, "effects.fresnel = 'fresnell': must be one of"),
        ({"surface": []}, "must be a table"),
        ({"surface": {"generator": ["gaussian"]}}, "surface.generator = .*must be one of"),
        ({"incident": {"scheme": "klems", "resolution": "eighth"}}, "klems needs one of 'full', 'half', 'quarter'"),
        ({"receiver": {"scheme": "klems", "resolution": 145}}, "klems needs one of"),
        ({"incident": {"scheme": "uniform", "resolution": "full"}}, "uniform needs"),
        ({"effects": {"ior": 1.5}}, "effects.ior needs fresnel = "),
        ({"effects": {"transmission": True}}, "transmission = true needs fresnel"),
        ({"effects": {"transmission": "yes"}}, "effects.transmission = .yes.: must be true or false"),
        ({"simulation": {"max_rays_per_cell": 10}}, "applies to runs with simulation.target_error"),
        ({"simulation": {"target_error": 0.05, "rays_per_cell": 100, "max_rays_per_cell": 10}}, "is below"),
        ({"simulation": {"target_error": 0}}, r"target_error = 0: must be a number in \(0.0, 1.0\)"),
        ({"incident": {"scheme": "directions", "directions": [[30, 0]], "resolution": 4}}, "does not apply"),
    ],
)
def test_bad_scenes_name_the_key(raw, message):
    with pytest.raises(GonioError, match=message):
        Scene.from_dict(raw)


def test_malformed_toml_and_missing_file(tmp_path):
    (tmp_path / "bad.toml").write_text("[surface\nalpha = 0.3\n")
    with pytest.raises(GonioError, match="not valid TOML"):
        Scene.from_toml(tmp_path / "bad.toml")
    with pytest.raises(GonioError, match="does not exist"):
        Scene.from_toml(tmp_path / "missing.toml")


def test_overrides_are_validated():
    s = Scene.default()
    assert s.replace(rays_per_cell=10, seed=3).simulation["rays_per_cell"] == 10
    with pytest.raises(GonioError, match="rays_per_cell"):
        s.replace(rays_per_cell=0)


@pytest.mark.parametrize(
    "surface",
    [
        {"generator": "gaussian", "resolution": 32, "alpha": [0.1, 0.3], "rotation": 30.0},
        {
            "generator": "brushed",
            "resolution": 32,
            "correlation_length": 0.125,
            "along_length": 0.5,
            "noise_alpha": 0.05,
        },
        {"generator": "v_grooves", "facet_angle": [30.0, 60.0], "grooves": 2},
        {"generator": "sinusoid", "amplitude": [0.01, 0.0], "cycles": [2, 0], "resolution": 32},
        {"generator": "fbm", "resolution": 32, "hurst": 0.5, "alpha": 0.2},
    ],
)
def test_every_generator_builds_from_a_scene_and_round_trips(surface):
    scene = Scene.from_dict({"surface": surface})
    hf = scene.heightfield()
    assert hf.periodic
    assert min(hf.shape) >= 2
    again = Scene.from_toml_text(scene.to_toml())
    assert again == scene
    np.testing.assert_array_equal(again.heightfield().height, hf.height)


def test_measured_surfaces_take_boundary_and_margin(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((8, 8)))
    (tmp_path / "scene.toml").write_text('[surface]\ngenerator = "file"\npath = "h.npy"\nboundary = "finite"\n')
    scene = Scene.from_toml(tmp_path / "scene.toml")
    assert scene.surface["margin"] == 0.25
    assert scene.surface["path"] == str(tmp_path / "h.npy")
    assert not scene.heightfield().periodic


@pytest.mark.parametrize(
    ("surface", "message"),
    [
        ({"generator": "gaussian", "boundary": "mirror"}, "periodic by construction"),
        ({"generator": "file", "path": "h.npy", "margin": 0.1}, "unknown scene key surface.margin"),
        ({"generator": "file", "path": "h.npy", "boundary": "finite", "margin": 0.5}, r"surface.margin = 0.5"),
        ({"generator": "image", "path": "a.png", "boundary": "tiled"}, "surface.boundary = 'tiled': must be one of"),
        ({"generator": "image", "path": "a.png", "pixel_size": 0.1, "size": 1.0}, "give one of them"),
        ({"generator": "image", "path": "a.png", "dataset": "x"}, "unknown scene key surface.dataset"),
        ({"generator": "gaussian", "correlation_length": 0.0}, "surface.correlation_length = 0.0"),
        ({"generator": "gaussian", "correlation_length": -1.0}, "surface.correlation_length = -1.0"),
        ({"generator": "gaussian", "alpha": 0.0}, "surface.alpha = 0.0"),
        ({"generator": "gaussian", "size": [1.0, 0.0]}, "surface.size"),
        ({"generator": "gaussian", "resolution": [1, 64]}, "surface.resolution"),
        ({"generator": "fbm", "hurst": 1.5}, "surface.hurst = 1.5"),
        ({"generator": "v_grooves", "facet_angle": [30.0, 95.0]}, "surface.facet_angle"),
        ({"generator": "sinusoid", "cycles": -1}, "surface.cycles = -1"),
    ],
)
def test_bad_surfaces_name_the_key(surface, message):
    with pytest.raises(GonioError, match=message):
        Scene.from_dict({"surface": surface})


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Heightfield.brushed(correlation_length=0.1, along_length=0.05), "along_length"),
        (lambda: Heightfield.fbm(resolution=64, short_cutoff=1 / 128), "cut-offs"),
        (lambda: Heightfield.gaussian(resolution=64, rotation=float("nan")), "rotation"),
        (lambda: Heightfield.sinusoid(amplitude=-0.1), "amplitude"),
        (lambda: Heightfield(np.zeros((1, 8))), "at least 2 x 2"),
        (lambda: Heightfield(np.zeros((4, 4)), size=(1.0, -1.0)), "size"),
    ],
)
def test_bad_generator_arguments_are_refused(make, message):
    with pytest.raises(GonioError, match=message):
        make()


PRESETS = sorted((Path(__file__).parent.parent / "heightfields").glob("*.toml"))


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_every_preset_loads_and_builds_its_surface(path):
    """Presets are valid scenes; none warns (the sample bump map is mirrored)."""
    hf = Scene.from_toml(path).heightfield()
    assert min(hf.shape) >= 2
    assert np.all(np.isfinite(hf.height))


def test_presets_hold_what_their_comments_promise():
    from gonio.surface import surface_stats

    brushed = surface_stats(Scene.from_toml(PRESETS[0].parent / "brushed_aluminium.toml").heightfield())
    assert brushed.alpha[0] / brushed.alpha[1] == pytest.approx(0.205, rel=0.05)
    aniso = surface_stats(Scene.from_toml(PRESETS[0].parent / "anisotropic_gaussian.toml").heightfield())
    np.testing.assert_allclose(aniso.alpha, (0.1, 0.4), rtol=0.06)


def test_ray_cap_follows_the_rays_it_defaults_from():
    s = Scene.from_dict({"simulation": {"rays_per_cell": 1000, "target_error": 0.05}})
    assert "max_rays_per_cell" not in s.simulation
    bigger = s.replace(rays_per_cell=200_000)
    from gonio.schema import ray_cap

    assert ray_cap(bigger.simulation) == 20_000_000


@pytest.mark.parametrize(
    ("effects", "message"),
    [
        ({"fresnel": "dielectric", "ior": [[1.5, 0.0]], "transmission": True}, "one real ior"),
        ({"fresnel": "dielectric", "ior": [1.5, 0.0]}, "a real index must be positive"),
    ],
)
def test_more_bad_indices_are_one_line_errors(effects, message):
    with pytest.raises(GonioError, match=message):
        Scene.from_dict({"effects": effects})


def test_conductor_pair_with_no_absorption_is_accepted():
    assert Scene.from_dict({"effects": {"fresnel": "conductor", "ior": [1.5, 0.0]}}).effects["ior"] == (1.5, 0.0)
