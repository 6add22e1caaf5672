"""Per-hit optics of a facet.

Facets are perfect mirrors; the directions of the reflected rays follow the
law of reflection and each ray keeps its power (F = 1).
"""

from __future__ import annotations

import numpy as np

from .vec import dot


def reflect(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Mirror reflection of travel directions ``d`` about unit normals ``n``. ``(k, 3), (k, 3) -> (k, 3)``"""
    return d - (2 * dot(d, n))[:, None] * n
