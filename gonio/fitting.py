"""Model families fitted to a table by least squares.

:func:`fit` adjusts a model family (:data:`FAMILIES`) to a table by least
squares (scipy), minimising that relative L2 error (``weight="projected"``)
or the chi-square (``weight="stderr"``). Parameter standard errors are
statistical: how far the table's noise moves the optimum, not how well the
family describes the table (that is the residual). With the Monte Carlo
error, from the sandwich estimator of independent bins; with the surface
error, from the table's groups of surface pieces (``/surface_batches``):
each group's deviation from the table, carried through the fit's linear
response, so that what the bins share moves the parameters as it should.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import models
from .compare import Comparison, _bin_mask, compare, incident_weights, lobe_moments
from .errors import GonioError
from .projection import GRID, project, project_converged, reproject
from .table import BRDFTable


@dataclass(frozen=True)
class Family:
    """A model family to fit: ``build(**params) -> BRDF`` and each parameter's ``(start, lower, upper)``."""

    name: str
    build: Callable[..., models.BRDF]
    parameters: dict[str, tuple[float, float, float]]
    free: tuple[str, ...] | None = None  # fitted by default; None: all

    def __post_init__(self):
        if self.free is None:
            object.__setattr__(self, "free", tuple(self.parameters))


_INF = np.inf
_ALPHA = (0.3, 1e-3, 4.0)
_ROTATION = (0.0, -np.pi, np.pi)
_SPECULAR = {"ks": (0.2, 0.0, _INF), "kd": (0.0, 0.0, _INF)}


def _height_correlated(distribution) -> models.MicrofacetBRDF:
    """The single scattering Kulla-Conty compensates: F = 1, height-correlated Smith masking."""
    return models.MicrofacetBRDF(distribution, masking="height-correlated")


FAMILIES = {
    f.name: f
    for f in (
        Family("lambert", lambda albedo: models.Lambert(albedo), {"albedo": (0.8, 0.0, 10.0)}),
        Family(
            "oren-nayar",
            lambda sigma, albedo: models.OrenNayar(sigma, albedo),
            {"sigma": (0.3, 0, 2), "albedo": (0.8, 0, 10)},
        ),
        Family("phong", lambda ks, kd, n: models.Phong(ks, kd, n), _SPECULAR | {"n": (20.0, 0.0, 1e5)}),
        Family("blinn-phong", lambda ks, kd, n: models.BlinnPhong(ks, kd, n), _SPECULAR | {"n": (50.0, 0.0, 1e5)}),
        Family(
            "modified-blinn-phong",
            lambda ks, kd, n: models.ModifiedBlinnPhong(ks, kd, n, normalised=True),
            {"ks": (0.8, 0.0, _INF), "kd": (0.0, 0.0, _INF), "n": (50.0, 0.0, 1e5)},
        ),
        Family("beckmann", lambda alpha: models.MicrofacetBRDF(models.Beckmann(alpha)), {"alpha": _ALPHA}),
        Family("ggx", lambda alpha: models.MicrofacetBRDF(models.GGX(alpha)), {"alpha": _ALPHA}),
        Family(
            "kulla-conty",
            lambda alpha: models.KullaConty(_height_correlated(models.Beckmann(alpha))),
            {"alpha": _ALPHA},
        ),
        Family(
            "kulla-conty-ggx", lambda alpha: models.KullaConty(_height_correlated(models.GGX(alpha))), {"alpha": _ALPHA}
        ),
        Family(
            "beckmann-aniso",
            lambda alpha_x, alpha_y, rotation: models.MicrofacetBRDF(models.Beckmann(alpha_x, alpha_y, rotation)),
            {"alpha_x": _ALPHA, "alpha_y": _ALPHA, "rotation": _ROTATION},
        ),
        Family(
            "ggx-aniso",
            lambda alpha_x, alpha_y, rotation: models.MicrofacetBRDF(models.GGX(alpha_x, alpha_y, rotation)),
            {"alpha_x": _ALPHA, "alpha_y": _ALPHA, "rotation": _ROTATION},
        ),
        Family(
            "ward",
            lambda alpha, rho_s, rho_d: models.Ward(alpha, alpha, rho_s, rho_d),
            {"alpha": _ALPHA, "rho_s": (0.8, 0.0, _INF), "rho_d": (0.0, 0.0, _INF)},
        ),
        Family(
            "ward-aniso",
            lambda alpha_x, alpha_y, rotation, rho_s, rho_d: models.Ward(alpha_x, alpha_y, rho_s, rho_d, rotation),
            {
                "alpha_x": _ALPHA,
                "alpha_y": _ALPHA,
                "rotation": _ROTATION,
                "rho_s": (0.8, 0.0, _INF),
                "rho_d": (0.0, 0.0, _INF),
            },
        ),
        Family(
            "cook-torrance",
            lambda m, s, rho_d: models.CookTorrance(models.Gaussian(m), s=s, rho_d=rho_d),
            {"m": (0.3, 1e-3, 1.5), "s": (0.8, 0.0, 1.0), "rho_d": (0.0, 0.0, 10.0)},
        ),
    )
}
ANISOTROPIC = {"beckmann": "beckmann-aniso", "ggx": "ggx-aniso", "ward": "ward-aniso"}
ANGLES = ("rotation", "sigma", "m")  # parameters that are angles: radians here, degrees on the command line


def family(name: str) -> Family:
    if name not in FAMILIES:
        raise GonioError(f"model {name!r}: must be one of {', '.join(FAMILIES)}")
    return FAMILIES[name]


def resolve(name: str, params: dict | None = None) -> dict:
    """All parameters of family ``name``: those given, the rest at the family's start values."""
    fam = family(name)
    params = dict(params or {})
    unknown = set(params) - set(fam.parameters)
    if unknown:
        raise GonioError(
            f"model {name!r} has no parameter {', '.join(sorted(unknown))}: it takes {', '.join(fam.parameters)}"
        )
    return {p: float(params.get(p, start)) for p, (start, _, _) in fam.parameters.items()}


def build(name: str, params: dict | None = None):
    """A model of family ``name``; parameters not given take the family's start values."""
    return family(name).build(**resolve(name, params))


@dataclass
class Fit:
    """A fitted model: parameters with statistical standard errors, and what is left over.

    ``residual`` is the projected-weighted relative L2 error of the fitted
    model (``comparison.overall["relative_l2"]``); ``stderr`` the
    parameters' standard errors from the table's own error bars, and
    ``covariance`` their covariance (what a ratio or a difference of two
    parameters needs: :meth:`ratio`).
    """

    family: str
    model: object
    params: dict
    stderr: dict
    covariance: dict  # {p: {q: cov}} of the fitted parameters, of the same error as stderr
    comparison: Comparison
    weight: str
    nfev: int
    seconds: float
    success: bool
    message: str

    @property
    def residual(self) -> float:
        return self.comparison.overall["relative_l2"]

    def ratio(self, p: str, q: str) -> tuple[float, float]:
        """``params[p] / params[q]`` and its standard error (first order, with the parameters' covariance)."""
        a, b, r = self.params[p], self.params[q], self.params[p] / self.params[q]

        def c(x, y):  # a parameter held fixed has no variance
            return self.covariance.get(x, {}).get(y, 0.0)

        var = r * r * (c(p, p) / a**2 + c(q, q) / b**2 - 2 * c(p, q) / (a * b))
        return r, float(np.sqrt(max(var, 0.0)))

    def to_dict(self) -> dict:
        return {
            "family": self.family,
            "params": self.params,
            "stderr": self.stderr,
            "covariance": self.covariance,
            "error": self.comparison.error,
            "residual": self.residual,
            "chi2_per_dof": self.comparison.overall["chi2_per_dof"],
            "weight": self.weight,
            "nfev": self.nfev,
            "seconds": self.seconds,
            "success": self.success,
            "message": self.message,
            "comparison": self.comparison.to_dict(),
        }


def fit(
    table: BRDFTable,
    model_family: str,
    params: dict | None = None,
    *,
    start: dict | None = None,
    fixed: dict | None = None,
    weight: str = "projected",
    channel: int = 0,
    theta_max: float | None = None,
    k_in: int | None = None,
    k_out: int | None = None,
    threads: int = 0,
    grid: int | None = None,
    error: str | None = None,
) -> Fit:
    """Least-squares fit of a model family to a table.

    Parameters
    ----------
    model_family : str
        A name in :data:`FAMILIES`.
    params : dict, optional
        Start values of the parameters to fit; if given, only these are
        fitted and the others stay at their defaults. Default: the family's
        free parameters from its start values.
    start : dict, optional
        Start values for some of the fitted parameters, without changing which are fitted.
    fixed : dict, optional
        Values of parameters held fixed.
    weight : "projected" or "stderr"
        Minimise the relative L2 error (``P_i P_j`` weights: the energy of
        the lobe) or the chi-square (each bin by its standard error, floored
        at the one-ray level ``1 / (rays P_j)`` so empty bins still count).
    theta_max : float, optional
        Fit only cells whose centres are within ``theta_max`` (radians).
    k_in, k_out, grid : int, optional
        A fixed midpoint grid for the fit and its comparison
        (:func:`gonio.projection.project`). By default the fit runs on the
        grid of :data:`gonio.projection.GRID`, then checks it at the optimum
        against the converged projection: if the grid is off there by more
        than half of what the table's errors allow (relative L2), the fit
        is run again on the converged projection's quadrature (a sharp
        lobe). The comparison is converged, so the residual is the model's,
        not the grid's.
    error : "surface" or "mc", optional
        The table's error behind ``weight="stderr"``, the parameters'
        standard errors and the comparison (module docstring); by default the
        surface error where the table has it.
    """
    fam = family(model_family)
    error = table.default_error() if error is None else error
    table.errors(error)  # refuses an error the table does not have
    if weight not in ("projected", "stderr"):
        raise GonioError(f"weight = {weight!r}: must be 'projected' or 'stderr'")
    fixed = dict(fixed or {})
    first = _data_start(fam, table, channel) | dict(start or {}) | fixed
    free = tuple(params) if params else tuple(p for p in fam.free if p not in fixed)
    unknown = (set(free) | set(fixed) | set(start or {})) - set(fam.parameters)
    if unknown:
        raise GonioError(
            f"model {model_family!r} has no parameter {', '.join(sorted(unknown))}: "
            f"it takes {', '.join(fam.parameters)}"
        )
    first = {p: float(v) for p, v in (first | (params or {})).items()}
    lo = np.array([fam.parameters[p][1] for p in free])
    hi = np.array([fam.parameters[p][2] for p in free])
    x0 = np.clip([first[p] for p in free], lo, hi)

    t, s = table.brdf[..., channel], table.errors(error)[..., channel]
    mask = _bin_mask(table, theta_max)
    P_in, P_out = incident_weights(table), table.P_out
    # an empty bin's error bar is 0; one ray more would make it 1 / (rays P_j)
    with np.errstate(divide="ignore"):
        one_ray = 1.0 / (np.maximum(table.stats["rays"], 1)[:, None] * P_out)
    s_used = np.maximum(s, one_ray)[mask]
    t_used = t[mask]
    relative = table.symmetry == "isotropic"
    if weight == "projected":
        w = np.sqrt(P_in[:, None] * P_out)[mask]
        w = w / np.sqrt(np.sum((w * t_used) ** 2))
    else:
        w = 1.0 / s_used

    def model_at(x):
        return fam.build(**(first | dict(zip(free, map(float, x), strict=True))))

    from scipy.optimize import least_squares  # here: scipy.optimize takes ~0.5 s to import, fits alone need it

    def solve(projector, start):
        def residual(x):
            return w * (projector(model_at(x))[mask] - t_used)

        return least_squares(residual, start, bounds=(lo, hi), x_scale="jac", diff_step=1e-4)

    def on_grid(model):
        return project(model, table.incident, table.outgoing, k_in, k_out, threads, grid or GRID, relative)

    began = time.perf_counter()
    result, nfev = solve(on_grid, x0), 0
    if grid is None and k_in is None and k_out is None:
        model = model_at(result.x)
        converged = project_converged(model, table.incident, table.outgoing, threads, relative, errors=s)
        energy = np.sqrt(P_in[:, None] * P_out)[mask]
        off = np.linalg.norm(energy * (on_grid(model) - converged.values)[mask])
        allowed = np.linalg.norm(energy * s[mask])
        if off > 0.5 * allowed:  # the grid misplaces the lobe: fit again on the converged projection's rule
            nfev = result.nfev

            def on_rule(m):
                return reproject(converged, m, table.incident, table.outgoing, threads, relative)

            result = solve(on_rule, result.x)
    J = result.jac
    with np.errstate(invalid="ignore", divide="ignore"):
        A = np.linalg.pinv(J.T @ J)
        if error == "surface" and table.batches is not None:
            cov = _batch_covariance(table, channel, mask, A @ J.T * w)
        else:  # independent bins
            cov = A @ (J.T * (w * s_used) ** 2) @ J @ A
    covariance = {p: {q: float(cov[k, m]) for m, q in enumerate(free)} for k, p in enumerate(free)}
    values, covariance = _canonical(first | dict(zip(free, map(float, result.x), strict=True)), covariance)
    errors = {p: float(np.sqrt(max(covariance[p][p], 0.0))) for p in covariance}  # names as canonical
    fitted = fam.build(**values)
    comparison = compare(
        table,
        fitted,
        channel=channel,
        theta_max=theta_max,
        k_in=k_in,
        k_out=k_out,
        threads=threads,
        fitted=len(free),
        grid=grid,
        error=error,
    )
    return Fit(
        family=fam.name,
        model=fitted,
        params=values,
        stderr=errors,
        covariance=covariance,
        comparison=comparison,
        weight=weight,
        nfev=int(result.nfev + nfev),
        seconds=time.perf_counter() - began,
        success=bool(result.success),
        message=str(result.message),
    )


def _batch_covariance(table: BRDFTable, channel: int, mask: np.ndarray, response: np.ndarray) -> np.ndarray:
    """Covariance of fitted parameters from the table's groups of surface pieces. ``-> (p, p)``

    ``response (p, bins)``: how the parameters move with the table's values
    in the fitted bins (``(J^T J)^-1 J^T diag(w)``). Group g deviates from
    the table by ``D_g = (n_g / N)(f_g - f)`` in every bin at once, the
    ratio-estimator deviation of :mod:`gonio.estimate`, so the parameters
    by ``response @ D_g``, and their covariance is ``G / (G - 1) sum_g`` of
    the outer products over the G groups that rays met.
    """
    f = table.brdf[..., channel]
    share = table.batch_rays / np.maximum(table.stats["rays"], 1)[None, :]  # (G, n_in)
    D = share[:, :, None] * (table.batches[..., channel] - f[None])  # (G, n_in, n_out)
    moves = response @ D[:, mask].T  # (p, G)
    G = int(np.count_nonzero(table.batch_rays[:, table.stats["done"].astype(bool)].sum(axis=1)))
    return G / max(G - 1, 1) * moves @ moves.T


def _data_start(fam: Family, table: BRDFTable, channel: int) -> dict:
    """Start values: the family's defaults, with the roughness-like ones read off the table's lobe.

    From :func:`lobe_moments`: ``alpha`` (rms of the two axes) for Beckmann,
    GGX, Ward and Cook-Torrance's ``m``; the axes and their angle for the
    anisotropic forms; for the Phong family the exponent whose lobe has that
    width, ``cos^n ~ exp(-n theta^2 / 2)`` against ``exp(-theta_h^2 / alpha^2)``:
    ``n = 2 / alpha^2`` on the half vector, a quarter of it on the mirror
    direction (which moves twice as fast).
    """
    a_u, a_v, rotation = lobe_moments(table, channel)
    alpha = float(np.sqrt((a_u**2 + a_v**2) / 2))
    n = 2 / max(alpha, 1e-3) ** 2
    guess = {"alpha": alpha, "alpha_x": a_u, "alpha_y": a_v, "rotation": rotation, "m": alpha}
    guess["n"] = n / 4 if fam.name == "phong" else n
    values = {}
    for p, (default, lo, hi) in fam.parameters.items():
        value = guess.get(p, default)
        values[p] = float(np.clip(value, lo, hi)) if np.isfinite(value) else default
    return values


def _canonical(values: dict, covariance: dict) -> tuple[dict, dict]:
    """Anisotropic roughness with its u axis the principal axis nearer x: rotation in [-pi/4, pi/4).

    ``(alpha_x, alpha_y, rotation)`` describes the same lobe as
    ``(alpha_y, alpha_x, rotation + pi/2)`` and as ``rotation + pi``; this
    picks the representative :class:`gonio.surface.SurfaceStats` uses.
    ``covariance``: of the parameters, ``{p: {q: cov}}``, renamed alike.
    """
    if not {"alpha_x", "alpha_y", "rotation"} <= set(values):
        return values, covariance
    turns = math.floor((values["rotation"] + math.pi / 4) / (math.pi / 2))
    values = dict(values, rotation=values["rotation"] - turns * math.pi / 2)
    if turns % 2:
        swap = {"alpha_x": "alpha_y", "alpha_y": "alpha_x"}
        values = {swap.get(k, k): v for k, v in values.items()}
        covariance = {swap.get(p, p): {swap.get(q, q): c for q, c in row.items()} for p, row in covariance.items()}
    return values, covariance
