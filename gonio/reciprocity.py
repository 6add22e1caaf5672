"""Helmholtz reciprocity of a table, and the chi-square test it and the comparisons use.

A passive surface's BRDF is reciprocal, f(wi, wo) = f(wo, wi); with the same
partition on both sides a table's entries are so in expectation (DESIGN
§3), and their difference in units of the error bars says whether they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtrc

from .binning import Directions
from .errors import GonioError


def chi_square(z: np.ndarray, fitted: int = 0) -> dict:
    """Goodness of fit of standard scores ``z``: chi2, dof (less ``fitted`` parameters), chi2/dof, p-value, max |z|."""
    chi2, dof = float(np.sum(z**2)), max(int(z.size) - fitted, 0)
    return {
        "chi2": chi2,
        "dof": dof,
        "chi2_per_dof": chi2 / dof if dof else math.nan,
        "p_value": float(chdtrc(dof, chi2)) if dof else math.nan,  # chi-square survival
        "max_abs_z": float(np.abs(z).max(initial=0.0)),
    }


@dataclass(frozen=True)
class Reciprocity:
    """How far ``f_ij`` is from ``f_ji``, absolutely and in units of the error bars.

    Attributes
    ----------
    relative : float
        ``||f - f^T|| / ||f||`` over all bins (Frobenius norm).
    chi2, dof, p_value : float, int, float
        ``sum z^2`` with ``z = (f_ij - f_ji) / sqrt(s_ij^2 + s_ji^2)`` over pairs
        i < j where both bins were reached, and its chi-square p-value.
    max_abs_z : float
        Largest ``|z|``.
    """

    relative: float
    chi2: float
    dof: int
    p_value: float
    max_abs_z: float


def reciprocity(table, min_rays: int = 20) -> Reciprocity:
    """Compare f_ij with f_ji; needs equal incident and outgoing partitions.

    The chi-square uses the pairs of bins that at least ``min_rays`` rays
    reached on both sides (``f_ij P_j x rays_i``), where the error bars
    are close to Gaussian. A table pooled over the material's symmetries
    (:mod:`gonio.pooling`) is tested on each cell pair's own estimates
    (``unpooled``): pooled over reciprocity, f_ij = f_ji by construction.
    """
    if not table.incident.same_as(table.outgoing) or isinstance(table.incident, Directions):
        raise GonioError("reciprocity needs the same partition on the incident and outgoing side")
    f, s = (table.unpooled["brdf"], table.unpooled["stderr"]) if table.unpooled else (table.brdf, table.stderr)
    ft, st = f.transpose(1, 0, 2), s.transpose(1, 0, 2)
    upper = np.triu(np.ones(f.shape[:2], bool), k=1)[..., None]
    var = s**2 + st**2
    reached = f * table.P_out[:, :, None] * table.stats["rays"][:, None, None]
    use = upper & (var > 0) & (reached >= min_rays) & (reached.transpose(1, 0, 2) >= min_rays)
    test = chi_square((f - ft)[use] / np.sqrt(var[use]))
    return Reciprocity(
        relative=float(np.linalg.norm(f - ft) / np.linalg.norm(f)),
        **{k: test[k] for k in ("chi2", "dof", "p_value", "max_abs_z")},
    )
