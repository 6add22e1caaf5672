"""Small vector helpers shared by the modules: dot products, normalisation and spherical angles."""

from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product along the last axis, broadcast. ``(..., 3), (..., 3) -> (...)``; faster than einsum."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def unit(w) -> np.ndarray:
    """``w / |w|`` along the last axis. ``(..., 3) -> (..., 3)``; nan for zero vectors."""
    w = np.asarray(w, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return w / np.sqrt(dot(w, w))[..., None]


def rotate_z(w: np.ndarray, angle) -> np.ndarray:
    """Vectors turned counter-clockwise by ``angle`` (radians) about +z. ``(..., 3), (...) -> (..., 3)``"""
    c, s = np.cos(angle), np.sin(angle)
    x, y = w[..., 0], w[..., 1]
    return np.stack(np.broadcast_arrays(c * x - s * y, s * x + c * y, w[..., 2]), axis=-1)


def spherical(theta, phi) -> np.ndarray:
    """Unit vectors from spherical angles in radians. ``(...), (...) -> (..., 3)``."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(phi, dtype=float))
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def angles(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(theta, phi)`` of directions ``(..., 3)``; phi in [0, 2 pi)."""
    w = np.asarray(w, dtype=float)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    theta = np.arctan2(np.hypot(x, y), z)  # hypot: no under- or overflow for tiny or huge vectors
    phi = np.mod(np.arctan2(y, x), 2 * np.pi)
    return theta, phi


def principal_axes(cov: np.ndarray) -> tuple[float, float, float]:
    """Variances along the principal axes (u, v) of a 2 x 2 covariance, and the angle of u from x.

    u is the principal axis nearer x, so the angle is in [-pi/4, pi/4].
    """
    values, vectors = np.linalg.eigh(cov)
    near_x = int(np.argmax(np.abs(vectors[0])))
    u = vectors[:, near_x] * np.sign(vectors[0, near_x])
    return float(values[near_x]), float(values[1 - near_x]), float(np.arctan2(u[1], u[0]))
