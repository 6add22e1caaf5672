"""Measured surfaces: height grids read from bump-map images and from files.

Images (PNG, TIFF, ...) are read with scikit-image, grey levels scaled to
[0, 1]; arrays from ``.npy``, ``.npz``, HDF5 and plain text grids. Each
reader returns the heights; :func:`spacing` gives their lateral scale, and
:func:`gonio.heightfield.with_boundary` makes them a heightfield.
"""

from __future__ import annotations

import warnings
from io import BytesIO
from pathlib import Path

import numpy as np

from .errors import GonioError, finite_number, positive_pair

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".gif", ".webp")
TEXT_SUFFIXES = (".txt", ".csv", ".dat", ".asc", ".xyz")


def read_image(path, height_scale=1.0) -> np.ndarray:
    """A grey-scale bump map (PNG, TIFF, ...) read with scikit-image.

    Grey levels are scaled to [0, 1] (full white = 1 whatever the bit
    depth) and multiplied by ``height_scale``. Row 0 of the image is
    y = 0. Colour images are refused unless their channels are equal: a
    colour bump map is more likely a normal map than heights.

    Returns the heights ``(ny, nx)``; ``height_scale`` is the height of full
    white, in the unit of the pixel size (:func:`spacing`).
    """
    from skimage import io, util

    path = Path(path)
    if not path.is_file():
        raise GonioError(f"image {str(path)!r} does not exist")
    try:
        # From memory: the readers leave the file open when they fail on it.
        data = BytesIO(path.read_bytes())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # raised by plugins tried in turn
            image = io.imread(data)
    except Exception as err:  # the readers raise many types; any means "not an image we can read"
        raise GonioError(f"image {str(path)!r} cannot be read as an image ({type(err).__name__}: {err})") from None
    if image.ndim == 3 and image.shape[-1] in (2, 4):  # drop an alpha channel
        image = image[..., :-1]
    if image.ndim == 3 and image.shape[-1] == 1:
        image = image[..., 0]
    if image.ndim == 3:
        if image.shape[-1] != 3 or not (
            np.array_equal(image[..., 0], image[..., 1]) and np.array_equal(image[..., 0], image[..., 2])
        ):
            raise GonioError(
                f"image {str(path)!r} has colour (shape {image.shape}); a bump map must be grey-scale "
                "(convert it, or give the heights as a .npy array)"
            )
        image = image[..., 0]
    if image.ndim != 2 or image.dtype.kind not in "uif" or image.dtype == bool:
        raise GonioError(f"image {str(path)!r} is not a single grey-scale picture (shape {image.shape})")
    return util.img_as_float(image) * finite_number(height_scale, "height_scale")


def read_file(path, height_scale=1.0, dataset=None) -> np.ndarray:
    """Heights from a file holding a 2-D array, times ``height_scale``.

    ``.npy``; ``.npz`` and ``.h5``/``.hdf5`` (the array named ``dataset``,
    or the only one there is); plain text grids (``.txt``, ``.csv``,
    ``.dat``, ``.asc``: rows of numbers separated by spaces or commas,
    ``#`` comments). Returns the heights ``(ny, nx)``.
    """
    path = Path(path)
    if not path.is_file():
        raise GonioError(f"surface file {str(path)!r} does not exist")
    height = _read_array(path, dataset)
    if height.dtype.kind not in "iuf" or height.dtype == bool:
        raise GonioError(f"surface file {str(path)!r} holds {height.dtype} data; heights must be numbers")
    if height.ndim != 2 or min(height.shape) < 2:
        raise GonioError(
            f"surface file {str(path)!r} holds an array of shape {height.shape}; "
            "heights must be a 2-D grid of at least 2 x 2 samples"
        )
    return np.asarray(height, dtype=float) * finite_number(height_scale, "height_scale")


def spacing(shape, pixel_size, size) -> tuple[float, float]:
    """Sample spacing ``(dx, dy)`` of a measured grid from either its pixel size or its extent."""
    ny, nx = shape
    if pixel_size is not None and size is not None:
        raise GonioError("give either pixel_size or size for a measured surface, not both")
    if pixel_size is not None:
        return positive_pair(pixel_size, "pixel_size")
    if size is not None:
        Lx, Ly = positive_pair(size, "size")
        return (Lx / nx, Ly / ny)
    return (1.0 / max(nx, ny), 1.0 / max(nx, ny))


def _read_array(path: Path, dataset) -> np.ndarray:
    suffix = path.suffix.lower()
    what = f"surface file {str(path)!r}"
    try:
        if suffix == ".npy":
            return np.load(path, allow_pickle=False)
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                return np.asarray(npz[_pick(list(npz.files), dataset, what)])
        if suffix in (".h5", ".hdf5"):
            import h5py

            with h5py.File(path, "r") as f:
                names = []
                f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
                return np.asarray(f[_pick(names, dataset, what)])
        if suffix in TEXT_SUFFIXES:
            text = path.read_text(encoding="utf-8")
            delimiter = "," if "," in text else None
            return np.loadtxt(path, delimiter=delimiter, ndmin=2)
    except GonioError:
        raise
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as err:
        raise GonioError(f"{what} cannot be read ({type(err).__name__}: {err})") from None
    raise GonioError(
        f"{what}: unknown format {suffix!r}; allowed: .npy, .npz, .h5, .hdf5, {', '.join(TEXT_SUFFIXES)} "
        f"(images {', '.join(IMAGE_SUFFIXES)} use generator = 'image')"
    )


def _pick(names: list[str], dataset, what: str) -> str:
    """The array to read from a container: the named one, or the only one."""
    if dataset is None:
        if len(names) != 1:
            raise GonioError(f"{what} holds {len(names)} arrays ({', '.join(names) or 'none'}); name one with dataset")
        return names[0]
    if dataset not in names:
        raise GonioError(f"{what} has no array named {dataset!r}; it holds: {', '.join(names) or 'none'}")
    return dataset
