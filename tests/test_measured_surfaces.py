"""Measured surfaces: bump-map images and height files, and their boundaries."""

import h5py
import numpy as np
import pytest
from skimage import io

from gonio import GonioError, Heightfield
from gonio.heightfield import SeamWarning, seam_jump
from gonio.mesh import build_tile
from gonio.surface import surface_stats

from .conftest import run


def periodic_surface():
    return Heightfield.gaussian(resolution=[96, 64], correlation_length=6 / 64, alpha=0.3, size=[1.5, 1.0], seed=4)


def window():
    """A window cut from a larger surface: its edges do not meet."""
    return Heightfield.gaussian(resolution=256, correlation_length=8 / 256, alpha=0.3, seed=9).height[10:74, 30:110]


def write_png(path, height, bits=16):
    lo, hi = height.min(), height.max()
    top = (1 << bits) - 1
    grey = np.round((height - lo) / (hi - lo) * top).astype(np.uint16 if bits == 16 else np.uint8)
    io.imsave(path, grey, check_contrast=False)
    return hi - lo, lo


def test_png_round_trip_keeps_heights_and_stats(tmp_path):
    """PNG -> heightfield -> stats: heights to the 16-bit step, slopes to 1e-4, the seam stays closed."""
    hf = periodic_surface()
    scale, lo = write_png(tmp_path / "bump.png", hf.height)
    back = Heightfield.from_image(tmp_path / "bump.png", height_scale=scale, pixel_size=1.5 / 96)
    assert back.shape == hf.shape
    assert back.size == pytest.approx(hf.size)
    np.testing.assert_allclose(back.height + lo, hf.height, atol=scale / 65535)
    a, b = surface_stats(hf), surface_stats(back)
    np.testing.assert_allclose(b.alpha, a.alpha, rtol=1e-4)
    np.testing.assert_allclose(b.correlation_length, a.correlation_length, rtol=1e-3)
    assert max(b.seam_jump) < 2


def test_8_bit_and_grey_rgb_images_read_as_heights(tmp_path):
    h = periodic_surface().height
    write_png(tmp_path / "g8.png", h, bits=8)
    grey8 = Heightfield.from_image(tmp_path / "g8.png", height_scale=2.0)
    assert grey8.height.min() == 0
    assert grey8.height.max() == 2.0
    rgb = np.repeat(io.imread(tmp_path / "g8.png")[..., None], 3, axis=-1)
    io.imsave(tmp_path / "rgb.png", rgb, check_contrast=False)
    np.testing.assert_array_equal(Heightfield.from_image(tmp_path / "rgb.png", height_scale=2.0).height, grey8.height)
    assert grey8.size == (1.0, 64 / 96)  # default: longer side 1, square pixels


def test_non_periodic_image_warns_about_its_seam_and_mirror_closes_it(tmp_path):
    scale, _ = write_png(tmp_path / "window.png", window())
    with pytest.warns(SeamWarning, match="edges do not meet"):
        Heightfield.from_image(tmp_path / "window.png", height_scale=scale)
    mirrored = Heightfield.from_image(tmp_path / "window.png", height_scale=scale, boundary="mirror")
    assert mirrored.shape == (2 * 64 - 2, 2 * 80 - 2)
    assert max(seam_jump(mirrored.height)) < 1.5
    # Mirroring keeps the slope statistics (each slope appears once more with its sign flipped).
    finite = Heightfield.from_image(tmp_path / "window.png", height_scale=scale, boundary="finite")
    np.testing.assert_allclose(surface_stats(mirrored).alpha, surface_stats(finite).alpha, rtol=0.02)


def test_finite_patch_mesh_spans_its_samples():
    hf = Heightfield(window(), size=(80 / 64, 1.0), periodic=False)
    tile = build_tile(hf)
    assert len(tile.mesh.faces) == 2 * 79 * 63
    assert np.multiply(tile.period, tile.scale) == pytest.approx((79 / 64, 63 / 64))
    assert surface_stats(hf).seam_jump is None


def test_finite_flat_patch_is_a_mirror_and_a_rough_patch_loses_rays_sideways(tmp_path):
    """A flat finite patch reflects everything into the mirror cell; a rough one loses rays
    through its sides (counted as unresolved, energy still closed), more at grazing incidence."""
    np.save(tmp_path / "flat.npy", np.zeros((32, 32)))
    flat = run(
        {
            "surface": {"generator": "file", "path": str(tmp_path / "flat.npy"), "boundary": "finite"},
            "incident": {"resolution": 4},
            "receiver": {"resolution": 4},
            "simulation": {"rays_per_cell": 2000},
        }
    )
    np.testing.assert_allclose(flat.albedo()[:, 0], 1.0)
    assert flat.energy["unresolved"].max() == 0
    np.save(tmp_path / "rough.npy", window())
    rough = run(
        {
            "surface": {
                "generator": "file",
                "path": str(tmp_path / "rough.npy"),
                "pixel_size": 1 / 256,  # as generated: alpha 0.3
                "boundary": "finite",
                "margin": 0.3,
            },
            "incident": {"scheme": "directions", "directions": [[0.0, 0.0], [80.0, 0.0]]},
            "receiver": {"resolution": 8},
            "simulation": {"rays_per_cell": 20000},
        }
    )
    np.testing.assert_allclose(rough.energy_closure(), 0, atol=1e-12)
    lost = rough.energy["unresolved"][:, 0]
    print(f"\n  finite patch, rays lost sideways: {lost[0]:.2%} at normal incidence, {lost[1]:.2%} at 80 deg")
    assert lost[1] > max(5 * lost[0], 1e-3)


@pytest.mark.parametrize("suffix", [".npy", ".npz", ".h5", ".txt", ".csv"])
def test_height_files_of_every_format_read_the_same(tmp_path, suffix):
    h = periodic_surface().height
    path = tmp_path / f"h{suffix}"
    if suffix == ".npy":
        np.save(path, h)
    elif suffix == ".npz":
        np.savez(path, other=np.zeros(3), heights=h)
    elif suffix == ".h5":
        with h5py.File(path, "w") as f:
            f["scan/heights"] = h
            f["scan/x"] = np.arange(3.0)
    else:
        np.savetxt(path, h, delimiter="," if suffix == ".csv" else " ", header="heights in um")
    dataset = {".npz": "heights", ".h5": "scan/heights"}.get(suffix)
    hf = Heightfield.from_file(path, size=[1.5, 1.0], dataset=dataset)
    np.testing.assert_allclose(hf.height, h, rtol=1e-15 if suffix in (".npy", ".npz", ".h5") else 1e-12)
    assert hf.size == (1.5, 1.0)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: np.save(p / "a.npy", np.array([[0.0, np.nan], [1, 2]])), "non-finite"),
        (lambda p: np.save(p / "a.npy", np.array([[0.0, np.inf], [1, 2]])), "non-finite"),
        (lambda p: np.save(p / "a.npy", np.zeros((1, 50))), "at least 2 x 2"),
        (lambda p: np.save(p / "a.npy", np.zeros(50)), "at least 2 x 2"),
        (lambda p: np.save(p / "a.npy", np.array([["a", "b"], ["c", "d"]])), "heights must be numbers"),
        (lambda p: (p / "a.npy").write_bytes(b"not numpy"), "cannot be read"),
    ],
)
def test_bad_height_files_are_refused(tmp_path, make, message):
    make(tmp_path)
    with pytest.raises(GonioError, match=message):
        Heightfield.from_file(tmp_path / "a.npy")


def test_containers_need_an_existing_dataset_name(tmp_path):
    np.savez(tmp_path / "two.npz", a=np.zeros((4, 4)), b=np.ones((4, 4)))
    with pytest.raises(GonioError, match=r"holds 2 arrays .*name one with dataset"):
        Heightfield.from_file(tmp_path / "two.npz")
    with h5py.File(tmp_path / "s.h5", "w") as f:
        f["heights"] = np.zeros((4, 4))
    with pytest.raises(GonioError, match="no array named 'height'; it holds: heights"):
        Heightfield.from_file(tmp_path / "s.h5", dataset="height")
    (tmp_path / "h.xyz2").write_text("1 2\n3 4\n")
    with pytest.raises(GonioError, match=r"unknown format '\.xyz2'"):
        Heightfield.from_file(tmp_path / "h.xyz2")


def test_bad_images_are_refused(tmp_path):
    (tmp_path / "broken.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(GonioError, match="cannot be read as an image"):
        Heightfield.from_image(tmp_path / "broken.png")
    colour = np.zeros((8, 8, 3), np.uint8)
    colour[..., 0] = 200
    io.imsave(tmp_path / "colour.png", colour, check_contrast=False)
    with pytest.raises(GonioError, match="has colour"):
        Heightfield.from_image(tmp_path / "colour.png")
    with pytest.raises(GonioError, match="does not exist"):
        Heightfield.from_image(tmp_path / "missing.png")
    io.imsave(tmp_path / "ok.png", np.zeros((8, 8), np.uint8), check_contrast=False)
    with pytest.raises(GonioError, match="boundary = 'wrap'"):
        Heightfield.from_image(tmp_path / "ok.png", boundary="wrap")
    with pytest.raises(GonioError, match="pixel_size or size"):
        Heightfield.from_image(tmp_path / "ok.png", pixel_size=0.1, size=1.0)
