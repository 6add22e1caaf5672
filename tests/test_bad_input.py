"""The bad-input battery: every refusal is one line on stderr naming what is wrong and what is allowed, exit
code 2, no traceback, and nothing written. (Ctrl-C during a run: tests/test_checkpoint.py.)"""

import h5py
import numpy as np
import pytest
from skimage import io

import gonio
from gonio import plan
from gonio.cli import main
from gonio.plan import check_memory, memory_needed

from .conftest import one_line_error
from .test_cli import small_scene


def scene_text(text):
    return lambda d: (d / "s.toml").write_text(text)


def image_scene(d, write):
    """A scene whose surface is the bump map ``write`` puts at ``d / "h.png"``."""
    write(d / "h.png")
    small_scene(d / "s.toml", generator="image", path="h.png")


SIMULATE_CASES = {
    # malformed TOML
    "unclosed-table": (scene_text("[surface\n"), ["s.toml"], "is not valid TOML"),
    "bad-value": (scene_text("[simulation]\nrays_per_cell = \n"), ["s.toml"], "is not valid TOML"),
    "not-utf8": (lambda d: (d / "s.toml").write_bytes(b"\xff\xfe[surface]"), ["s.toml"], "cannot be read"),
    # wrong types
    "table-is-a-number": (scene_text("surface = 3\n"), ["s.toml"], "must be a table [surface]"),
    "bool-for-int": (scene_text("[simulation]\nseed = true\n"), ["s.toml"], "simulation.seed = True"),
    "string-for-int": (scene_text('[simulation]\nrays_per_cell = "many"\n'), ["s.toml"], "rays_per_cell = 'many'"),
    "float-for-int": (
        scene_text("[simulation]\nmax_bounces = 1.5\n"),
        ["s.toml"],
        "max_bounces = 1.5: must be an integer",
    ),
    "string-for-number": (scene_text('[surface]\nalpha = "rough"\n'), ["s.toml"], "surface.alpha = 'rough'"),
    "number-for-list": (scene_text("[effects]\nchannels = 5\n"), ["s.toml"], 'must be "rgb" or a list'),
    "pair-for-one": (scene_text("[incident]\nresolution = [3, 4]\n"), ["s.toml"], "needs one integer N"),
    # unknown keys
    "unknown-key": (scene_text("[surface]\nroughness = 0.3\n"), ["s.toml"], "unknown scene key surface.roughness"),
    "unknown-table": (scene_text("[light]\npower = 1\n"), ["s.toml"], "unknown scene table [light]"),
    "unknown-choice": (scene_text('[receiver]\nscheme = "hexagons"\n'), ["s.toml"], "receiver.scheme = 'hexagons'"),
    # negative or absurd sizes
    "negative-rays": (scene_text("[simulation]\nrays_per_cell = -100\n"), ["s.toml"], "rays_per_cell = -100"),
    "absurd-rays": (scene_text("[simulation]\nrays_per_cell = 1000000000000\n"), ["s.toml"], "[1, 10000000000]"),
    "negative-resolution": (scene_text("[surface]\nresolution = -3\n"), ["s.toml"], "[2, 65536]"),
    "negative-threads": (scene_text("[simulation]\nthreads = -1\n"), ["s.toml"], "threads = -1"),
    "zero-size": (scene_text("[surface]\nsize = 0.0\n"), ["s.toml"], "surface.size"),
    "absurd-surface": (scene_text("[surface]\nresolution = 60000\n"), ["s.toml"], "scene needs about"),
    "absurd-receiver": (scene_text("[receiver]\nresolution = 60000\n"), ["s.toml"], "GiB (table "),
    # surfaces that cannot be read
    "nan-heightfield": (
        lambda d: (
            np.save(d / "nan.npy", np.array([[0.0, np.nan], [1.0, 0.0]]))
            or (small_scene(d / "s.toml", generator="file", path="nan.npy") and None)
        ),
        ["s.toml"],
        "non-finite",
    ),
    "missing-surface-file": (
        lambda d: small_scene(d / "s.toml", generator="file", path="nowhere.npy"),
        ["s.toml"],
        "does not exist",
    ),
    "unreadable-image": (
        lambda d: image_scene(d, lambda p: p.write_text("not an image")),
        ["s.toml"],
        "cannot be read as an image",
    ),
    "colour-image": (
        lambda d: image_scene(
            d, lambda p: io.imsave(p, np.random.default_rng(0).integers(0, 255, (16, 16, 3), np.uint8))
        ),
        ["s.toml"],
        "grey-scale",
    ),
    # the command line
    "missing-scene": (lambda d: None, ["missing.toml"], "does not exist"),
    "negative-rays-flag": (lambda d: None, ["--rays", "-3"], "must not be negative"),
    "zero-rays-flag": (lambda d: None, ["--rays", "0"], "rays_per_cell = 0"),
    "unknown-flag": (lambda d: None, ["--bogus"], "unrecognized arguments"),
}


@pytest.mark.parametrize(("setup", "args", "message"), SIMULATE_CASES.values(), ids=SIMULATE_CASES.keys())
def test_bad_scenes_are_one_line_exit_2_and_write_nothing(in_tmp, capsys, setup, args, message):
    setup(in_tmp)
    before = set(in_tmp.iterdir())
    err = one_line_error(capsys, main(["simulate", *args, "-o", "out.h5", "--quiet"]))
    assert message in err
    assert set(in_tmp.iterdir()) == before  # no table, no partial file, no outputs/


def test_absurd_sizes_are_refused_before_allocating():
    """The estimate comes from the keys alone: refusing a 60000^2 surface allocates nothing of it."""
    scene = gonio.Scene.from_dict({"surface": {"resolution": 60000}})
    need = memory_needed(scene)
    assert need["mesh"] == 230 * 2 * 60000**2  # bytes per facet times facets
    with pytest.raises(gonio.GonioError, match=r"needs about .* GiB .* more than the 1.0 GiB available"):
        check_memory(scene, available=2**30)
    check_memory(gonio.Scene.default(), available=2**30)  # the default scene fits in 1 GiB


def test_a_sweep_is_refused_when_its_points_fit_alone_but_not_together(in_tmp, capsys, monkeypatch):
    """Every table and heightfield is held to the end and two meshes can be alive at once (cells of two
    points in flight): checking each point alone would let the sweep run out of memory half way."""
    (in_tmp / "s.toml").write_text('[surface]\ngenerator = "gaussian"\nresolution = 2048\ncorrelation_length = 0.01\n')
    alone = memory_needed(gonio.Scene.from_toml(in_tmp / "s.toml"))
    available = int(1.5 * sum(alone.values()))  # one point fits, two meshes do not
    monkeypatch.setattr(plan, "available_memory", lambda: available)
    check_memory(gonio.Scene.from_toml(in_tmp / "s.toml"))
    (in_tmp / "out").mkdir()
    code = main(["sweep", "s.toml", "--vary", "surface.alpha=0.1,0.2,0.4", "-o", "out", "--quiet"])
    err = one_line_error(capsys, code)
    assert "3 scenes run together need about" in err
    assert f"mesh {2 * alone['mesh'] / 2**30:.1f} GiB" in err
    assert "sweep fewer points at a time" in err
    assert not any((in_tmp / "out").iterdir())  # no table, no partial file


def test_output_that_cannot_be_written(in_tmp, capsys):
    small_scene(in_tmp / "s.toml", rays=100)
    (in_tmp / "afile").write_text("")
    for target in ("/proc/gonio-out.h5", "afile/out.h5"):
        err = one_line_error(capsys, main(["simulate", "s.toml", "-o", target, "--quiet"]))
        assert "cannot write" in err
    assert sorted(p.name for p in in_tmp.iterdir()) == ["afile", "s.toml"]


@pytest.fixture
def good_table(in_tmp):
    small_scene(in_tmp / "s.toml", rays=200)
    assert main(["simulate", "s.toml", "-o", "good.h5", "--quiet"]) == 0
    return in_tmp / "good.h5"


def _truncated(d, good):
    data = good.read_bytes()
    (d / "t.h5").write_bytes(data[: len(data) // 2])


def _foreign(d, good):
    with h5py.File(d / "t.h5", "w") as f:
        f["x"] = np.arange(3)


def _gutted(d, good):
    with h5py.File(d / "t.h5", "w") as f:
        f.attrs.update(format="gonio.brdf", format_version=1)


def _future(d, good):
    (d / "t.h5").write_bytes(good.read_bytes())
    with h5py.File(d / "t.h5", "r+") as f:
        f.attrs["format_version"] = 99


def _zeros(d, good):
    (d / "t.h5").write_bytes(b"\x00" * 64)


TABLE_CASES = {
    "truncated": (_truncated, "not a readable HDF5 file"),
    "foreign-hdf5": (_foreign, "is not a gonio table"),
    "missing-datasets": (_gutted, "damaged or incomplete"),
    "newer-format": (_future, "format_version 99"),
    "not-hdf5": (_zeros, "not a readable HDF5"),
}


@pytest.mark.parametrize(("make", "message"), TABLE_CASES.values(), ids=TABLE_CASES.keys())
@pytest.mark.parametrize("command", [["info"], ["lookup", "--wi", "10,0", "--wo", "20,180"]], ids=["info", "lookup"])
def test_bad_tables_for_info_and_lookup(in_tmp, capsys, good_table, make, message, command):
    make(in_tmp, good_table)
    capsys.readouterr()
    err = one_line_error(capsys, main([command[0], "t.h5", *command[1:]]))
    assert message in err


def test_bad_lookup_arguments(in_tmp, capsys, good_table):
    capsys.readouterr()  # the table's own run (its small surface has warnings)
    assert "does not exist" in one_line_error(capsys, main(["lookup", "none.h5", "--wi", "0,0", "--wo", "0,0"]))
    assert "THETA,PHI" in one_line_error(capsys, main(["lookup", "good.h5", "--wi", "0", "--wo", "0,0"]))
