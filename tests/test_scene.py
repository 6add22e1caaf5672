"""Scene files: validation that names the key, the value and what is allowed."""

import numpy as np
import pytest

from gonio import GonioError, Scene


def test_defaults_fill_every_key():
    s = Scene.from_dict({})
    assert s.surface["generator"] == "gaussian"
    assert s.surface["alpha"] == 0.4
    assert s.surface["resolution"] == 512
    assert s.surface["correlation_length"] == 0.015625
    assert s.incident == {"scheme": "shirley-chiu", "resolution": 8}
    assert s.receiver == {"scheme": "shirley-chiu", "resolution": 32}
    assert s.simulation == {"rays_per_cell": 100000, "max_bounces": 1, "seed": 0, "threads": 0}
    assert s.effects == {"fresnel": "none"}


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
        ({"effects": {"fresnel": "schlick"}}, "effects.fresnel = 'schlick' is not available"),
        ({"effects": {"fresnel": "fresnell"}}, "effects.fresnel = 'fresnell': must be one of"),
        ({"surface": []}, "must be a table"),
        ({"surface": {"generator": ["gaussian"]}}, "must be a string"),
        ({"incident": {"scheme": "klems"}}, "not available in this version"),
        ({"effects": {"ior": 1.5}}, "effects.ior is not available"),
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
