"""Small vector helpers shared by the modules: dot products and spherical angles."""

from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product. ``(k, 3), (k, 3) -> (k,)``; faster than einsum for three columns."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def spherical(theta, phi) -> np.ndarray:
    """Unit vectors from spherical angles in radians. ``(...), (...) -> (..., 3)``."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(phi, dtype=float))
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def angles(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(theta, phi)`` of directions ``(..., 3)``; phi in [0, 2 pi)."""
    w = np.asarray(w, dtype=float)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    theta = np.arctan2(np.sqrt(x * x + y * y), z)
    phi = np.mod(np.arctan2(y, x), 2 * np.pi)
    return theta, phi
