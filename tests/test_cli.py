"""The command line: the README's main command, info, lookup, and bad input."""

import json
import subprocess
import sys
from importlib import metadata

import numpy as np
import pytest

from gonio import BRDFTable, simulate
from gonio.cli import main

from .conftest import one_line_error


def small_scene(scene_path, rays=2000, **surface):
    surface = surface or {"generator": "gaussian", "resolution": 32, "correlation_length": 0.25, "alpha": 0.4}
    lines = ["[surface]"] + [f"{k} = {v!r}".replace("'", '"') for k, v in surface.items()]
    lines += ["[incident]", "resolution = 3", "[receiver]", "resolution = 6", "[simulation]", f"rays_per_cell = {rays}"]
    scene_path.write_text("\n".join(lines) + "\n")
    return scene_path


def test_default_scene_writes_outputs_default(in_tmp, capsys):
    assert main(["simulate", "--rays", "500"]) == 0
    out = capsys.readouterr().out
    assert (in_tmp / "outputs" / "default.h5").exists()
    assert "albedo" in out
    assert "M rays/s" in out
    assert "largest relative standard error" in out
    assert "Monte Carlo" in out
    assert "surface" in out
    table = BRDFTable.load(in_tmp / "outputs" / "default.h5")
    assert table.brdf.shape == (64, 1024, 1)
    assert table.complete
    assert np.all(table.stats["rays"] == 500)


def test_info_and_lookup(in_tmp, capsys):
    scene = small_scene(in_tmp / "s.toml")
    assert main(["simulate", str(scene), "-o", "t.h5", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", "t.h5", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["complete"]
    assert info["cells_done"] == 9
    assert info["rays"] == 9 * 2000
    assert main(["info", "t.h5"]) == 0
    assert "incident:" in capsys.readouterr().out
    assert main(["lookup", "t.h5", "--wi", "30,0", "--wo", "30,180", "--json"]) == 0
    answer = json.loads(capsys.readouterr().out)
    table = BRDFTable.load(in_tmp / "t.h5")
    assert answer["brdf"] == table.brdf[answer["incident_cell"], answer["outgoing_cell"]].tolist()
    assert main(["lookup", "t.h5", "--wi", "30,0", "--wo", "30,180"]) == 0
    assert "1/sr" in capsys.readouterr().out


def test_scene_name_sets_the_default_output(in_tmp, capsys):
    small_scene(in_tmp / "rough.toml", rays=200)
    assert main(["simulate", "rough.toml", "--quiet"]) == 0
    assert (in_tmp / "outputs" / "rough.h5").exists()


def test_existing_output_is_refused_without_overwrite(in_tmp, capsys):
    scene = small_scene(in_tmp / "s.toml", rays=200)
    assert main(["simulate", str(scene), "-o", "t.h5", "--quiet"]) == 0
    before = (in_tmp / "t.h5").read_bytes()
    capsys.readouterr()  # the first run's output and its small surface's warnings
    err = one_line_error(capsys, main(["simulate", str(scene), "-o", "t.h5", "--quiet", "--seed", "4"]))
    assert "exists" in err
    assert "--overwrite" in err
    assert (in_tmp / "t.h5").read_bytes() == before
    assert main(["simulate", str(scene), "-o", "t.h5", "--quiet", "--seed", "4", "--overwrite"]) == 0


def test_interrupted_run_resumes_to_the_same_table(in_tmp, capsys, monkeypatch):
    """Kill after some cells, resume: identical to an uninterrupted run with the same seed."""

    scene = small_scene(in_tmp / "s.toml", rays=3000)
    assert main(["simulate", str(scene), "-o", "full.h5", "--quiet"]) == 0
    full = BRDFTable.load(in_tmp / "full.h5")

    real_store, stored = BRDFTable.store, []

    def store_then_interrupt(table, cell, estimates, moments):
        real_store(table, cell, estimates, moments)
        stored.append(cell)
        if len(stored) == 4:
            raise KeyboardInterrupt

    monkeypatch.setattr(BRDFTable, "store", store_then_interrupt)
    code = main(["simulate", str(scene), "-o", "part.h5", "--quiet", "--threads", "1"])
    assert code == 130
    assert "--resume" in capsys.readouterr().err
    assert not (in_tmp / "part.h5").exists()
    partial = BRDFTable.load(in_tmp / "part.h5.partial")
    assert 1 <= partial.stats["done"].sum() < 9
    assert not partial.complete
    monkeypatch.setattr(BRDFTable, "store", real_store)

    err = one_line_error(capsys, main(["simulate", str(scene), "-o", "part.h5", "--quiet"]))
    assert "--resume" in err  # a partial run is never silently thrown away
    assert main(["simulate", str(scene), "-o", "part.h5", "--quiet", "--resume", "--threads", "2"]) == 0
    resumed = BRDFTable.load(in_tmp / "part.h5")
    assert resumed.complete
    assert not (in_tmp / "part.h5.partial").exists()
    np.testing.assert_array_equal(resumed.brdf, full.brdf)
    np.testing.assert_array_equal(resumed.stderr, full.stderr)
    for term in full.energy:
        np.testing.assert_array_equal(resumed.energy[term], full.energy[term])


def test_resume_refuses_a_different_scene(in_tmp, capsys, monkeypatch):
    scene = small_scene(in_tmp / "s.toml", rays=500)
    with monkeypatch.context() as patch:
        patch.setattr(BRDFTable, "store", lambda *cell: (_ for _ in ()).throw(KeyboardInterrupt))
        assert main(["simulate", str(scene), "-o", "p.h5", "--quiet"]) == 130
    capsys.readouterr()
    err = one_line_error(capsys, main(["simulate", str(scene), "-o", "p.h5", "--quiet", "--resume", "--seed", "9"]))
    assert "different scene" in err


def test_python_dash_m_gonio(in_tmp):
    done = subprocess.run([sys.executable, "-m", "gonio", "--help"], capture_output=True, text=True, check=False)
    assert done.returncode == 0
    assert "simulate" in done.stdout
    done = subprocess.run([sys.executable, "-m", "gonio", "--version"], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == f"gonio {metadata.version('gonio')}"
    done = subprocess.run(
        [sys.executable, "-m", "gonio", "info", "nothing.h5"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 2
    assert done.stderr.startswith("gonio: error:")
    assert "Traceback" not in done.stderr


def test_the_command_line_loads_trimesh_only_to_build_a_mesh(in_tmp):
    """trimesh takes most of a second to import: --help, info and lookup do without it, a run loads it."""
    probe = (
        "import contextlib, io, sys, gonio.cli\n"
        "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
        "    gonio.cli.main(sys.argv[1:])\n"
        "print('trimesh' in sys.modules)"
    )
    runs = [
        ["simulate", str(small_scene(in_tmp / "s.toml")), "-o", "t.h5", "--quiet"],
        ["--help"],
        ["info", "t.h5"],
        ["lookup", "t.h5", "--wi", "30,0", "--wo", "30,180"],
    ]
    loaded = [
        subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, check=True).stdout.strip()
        for argv in runs
    ]
    assert loaded == ["True", "False", "False", "False"]


def test_simulate_api_without_output():
    from gonio import Scene

    t = simulate(
        Scene.from_dict(
            {
                "surface": {"generator": "flat"},
                "incident": {"resolution": 2},
                "receiver": {"resolution": 2},
                "simulation": {"rays_per_cell": 100},
            }
        )
    )
    assert t.complete
    assert t.brdf.shape == (4, 4, 1)


def test_surface_stats_json_reports_what_the_issue_asks(in_tmp, capsys):
    scene = small_scene(in_tmp / "s.toml", generator="gaussian", resolution=64, correlation_length=0.125, alpha=0.3)
    assert main(["surface", "stats", str(scene), "--json", "--rays", "500"]) == 0
    report = json.loads(capsys.readouterr().out)
    stats = report["stats"]
    for key in (
        "rms_height",
        "rms_slope",
        "slope_covariance",
        "alpha",
        "alpha_principal",
        "rotation_deg",
        "correlation_length",
        "seam_jump",
        "facets",
        "facet_area",
    ):
        assert key in stats
    assert stats["facets"] == 2 * 64 * 64
    assert report["ndf"]["normalisation"] == pytest.approx(1.0, abs=1e-12)
    assert set(report["ndf"]["errors"]) == {"Beckmann", "GGX"}
    assert len(report["masking"]["G1_mean_over_phi"]) == 18


def test_surface_stats_text_and_show_figure_for_an_image(in_tmp, capsys):
    from skimage import io

    h = np.random.default_rng(0).random((24, 32))
    io.imsave(in_tmp / "bump.png", (h * 255).astype(np.uint8), check_contrast=False)
    code = main(["surface", "stats", "bump.png", "--pixel-size", "0.01", "--height-scale", "0.002", "--rays", "200"])
    out, _err = capsys.readouterr()
    assert code == 0
    assert "alpha (Beckmann)" in out
    assert "masking G1" in out
    assert main(["surface", "show", "bump.png", "--boundary", "mirror", "--rays", "200", "-o", "fig.png"]) == 0
    assert (in_tmp / "fig.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(in_tmp.glob("*.partial*"))


def test_surface_seam_warning_is_one_line(in_tmp, capsys):
    y = np.linspace(0, 1, 32)
    np.save(in_tmp / "ramp.npy", np.repeat(y[:, None], 32, axis=1))  # a ramp: a cliff where it wraps
    assert main(["surface", "stats", "ramp.npy", "--rays", "0"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("gonio: warning: ")
    assert "edges do not meet" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("make", "args", "message"),
    [
        (lambda p: np.save(p / "h.npy", np.full((4, 4), np.nan)), ["h.npy"], "non-finite"),
        (lambda p: np.save(p / "h.npy", np.zeros((1, 9))), ["h.npy"], "at least 2 x 2"),
        (lambda p: (p / "h.png").write_text("not an image"), ["h.png"], "cannot be read as an image"),
        (lambda p: np.savez(p / "h.npz", a=np.zeros((4, 4))), ["h.npz", "--dataset", "b"], "no array named 'b'"),
        (lambda p: np.save(p / "h.npy", np.zeros((4, 4))), ["h.npy", "--pixel-size", "-1"], "must be a positive"),
        (lambda p: None, ["missing.npy"], "does not exist"),
        (lambda p: small_scene(p / "s.toml"), ["s.toml", "--height-scale", "2"], "applies to image and height files"),
        (lambda p: small_scene(p / "s.toml", generator="gaussian", alpha=0.0), ["s.toml"], "surface.alpha = 0.0"),
        (
            lambda p: small_scene(p / "s.toml", generator="gaussian", correlation_length=-0.1),
            ["s.toml"],
            "correlation_length",
        ),
        (lambda p: small_scene(p / "s.toml", generator="gaussian", size=0.0), ["s.toml"], "surface.size"),
    ],
)
def test_bad_surfaces_exit_2_with_one_line(in_tmp, capsys, make, args, message):
    make(in_tmp)
    err = one_line_error(capsys, main(["surface", "stats", *args, "--rays", "0"]))
    assert message in err
