"""The concentric map of Shirley and Chiu (1997) between the square [-1, 1]^2 and the disk, lifted to the hemisphere.

Uniform points of the square go to uniform points of the disk (the map
preserves area up to pi / 4), and Malley's lift takes those to
cosine-distributed directions: equal areas of the square are equal
projected solid angles. The map switches formula between the wedges
``|a| > |b|`` ("wide") and ``|b| >= |a|`` ("tall"), on the square's
diagonals. :class:`gonio.binning.ShirleyChiu` cuts the square into cells.

References
----------
- Shirley, P. and Chiu, K. (1997). A low distortion map between disk and
  square. Journal of Graphics Tools 2(3).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_QUARTER_PI = np.pi / 4
_WEDGES = {None: 0, "wide": 1, "tall": 2}  # square_to_hemisphere's choice of formula


def square_to_disk(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shirley-Chiu concentric map from [-1, 1]^2 to the unit disk. Area-preserving up to pi/4.

    ``(...), (...) -> (..., 2)``: the (x, y) of :func:`square_to_hemisphere`.
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return square_to_hemisphere(a.ravel(), b.ravel())[:, :2].reshape(*a.shape, 2)


def square_to_hemisphere(a: np.ndarray, b: np.ndarray, wedge: str | None = None) -> np.ndarray:
    """Concentric map then Malley lift: uniform (a, b) give cosine-distributed directions.

    ``(n,), (n,) -> (n, 3)``. ``wedge = "wide"`` (all |a| > |b|) or ``"tall"``
    (all |b| >= |a|) skips the per-point choice of formula.
    """
    a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
    out = np.empty((len(a), 3))
    _square_to_hemisphere(a, b, _WEDGES[wedge], out)
    return out


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _square_to_hemisphere(a, b, wedge, out):
    for i in range(len(a)):
        ai, bi = a[i], b[i]
        if wedge == 1 or (wedge == 0 and abs(ai) > abs(bi)):  # wide: r = a, phi = pi/4 b/a
            r, phi = ai, bi * (_QUARTER_PI / ai)
        elif bi != 0:  # tall: r = b, phi = pi/2 - pi/4 a/b
            r, phi = bi, 2 * _QUARTER_PI - ai * (_QUARTER_PI / bi)
        else:  # the centre
            r, phi = 0.0, 0.0
        out[i, 0] = math.cos(phi) * r
        out[i, 1] = math.sin(phi) * r
        out[i, 2] = math.sqrt(max(1.0 - r * r, 0.0))


def disk_to_square(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`square_to_disk`. ``(...), (...) -> (a, b)``, each in [-1, 1]."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    xy = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], -1)
    ab = np.empty((x.size, 2))
    _to_square(*wedge_angles(xy, False), ab)
    return ab[:, 0].reshape(x.shape), ab[:, 1].reshape(x.shape)


def wedge_angles(w: np.ndarray, normalise: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where directions ``w`` (n, 3) (or disk points (x, y, 1)) fall in the wedges of the concentric map.

    Returns the signed radius (+-r on the wedge's axis), the angle to that
    axis in units of pi/4, and whether the wedge is |x| >= |y| ("wide").
    The arctan runs on the whole array (numpy's SIMD arctan: 5x faster than
    a compiled scalar loop), the rest in compiled loops.
    """
    signed_r, angle, wide = np.empty(len(w)), np.empty(len(w)), np.empty(len(w), np.bool_)
    _wedge_ratios(np.ascontiguousarray(w), normalise, signed_r, angle, wide)
    np.arctan(angle, out=angle)
    angle *= 1 / _QUARTER_PI
    return signed_r, angle, wide


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _wedge_ratios(w, normalise, signed_r, ratio, wide):
    """Per point: the signed radius, minor / major coordinate (|ratio| <= 1, 0 at the centre), the wedge."""
    for i in range(len(w)):
        x, y = w[i, 0], w[i, 1]
        if normalise:
            z = w[i, 2]
            norm = math.sqrt(x * x + y * y + z * z)
            if not (norm > 1e-150 and norm < 1e150):  # squares under- or overflow: the slow, exact norm
                norm = math.hypot(math.hypot(x, y), z)
            x, y = x / norm, y / norm
        wide[i] = abs(x) >= abs(y)
        major, minor = (x, y) if wide[i] else (y, x)
        signed_r[i] = math.copysign(min(math.sqrt(x * x + y * y), 1.0), major)
        ratio[i] = minor / major if major != 0 else 0.0


@numba.njit(nogil=True, cache=True)
def _to_square(signed_r, angle, wide, ab):
    for i in range(len(wide)):
        ab[i, 0], ab[i, 1] = square_point(signed_r[i], angle[i], wide[i])


@numba.njit(nogil=True, cache=True)
def square_point(signed_r, angle, wide):
    """(a, b): the wedge's axis coordinate is +-r, the other +-r times the angle to that axis."""
    along = signed_r * angle
    return (signed_r, along) if wide else (along, signed_r)
