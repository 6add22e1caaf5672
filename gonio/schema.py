"""The scene file's keys: each with a type, a range and a default, and the checks between them.

Unknown keys, wrong types and out-of-range values are errors naming the key
path, the value and what is allowed (DESIGN §6); so are keys that do not go
together (a surface target without a target, transmission without a
dielectric, ...). :func:`check` gives the sections with every default
filled in; :class:`gonio.scene.Scene` holds them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from .binning import KLEMS_BASES
from .effects import MATERIALS
from .errors import GonioError
from .heightfield import BOUNDARIES
from .keys import (
    boolean,
    channel_list,
    choice,
    degrees,
    direction_list,
    facet_angle,
    grid_size,
    integer,
    integer_or,
    ior,
    one_or_pair,
    positive,
    positive_or_pair,
    real,
    reflectance,
    resolution_value,
    string,
    theta_range,
)
from .lobe import PHI_NODES, RESOLUTION, THETA_NODES, RGLIncident
from .realisations import RANDOM

# independent surfaces, or "auto": as many as a surface-error target needs (gonio.run.resolved)
REALISATIONS = integer_or("auto", 1, 1 << 16)
_GRID = {"resolution": (grid_size, 512), "size": (positive_or_pair, 1.0)}
_MEASURED = {
    "path": (string, None),
    "height_scale": (real(), 1.0),
    "pixel_size": (positive_or_pair, None),
    "size": (positive_or_pair, None),
}
# key -> (check, default); a default of None means the key is optional.
_SURFACE = {
    "flat": {"resolution": (grid_size, 2), "size": (positive_or_pair, 1.0)},
    "gaussian": {
        **_GRID,
        "correlation_length": (positive_or_pair, 0.015625),
        "alpha": (positive_or_pair, None),
        "rms_height": (real(0.0), None),
        "rotation": (degrees, 0.0),
        "seed": (integer(0), 0),
        "realisations": (REALISATIONS, 1),
    },
    "brushed": {
        **_GRID,
        "correlation_length": (positive, 0.015625),
        "along_length": (positive, 0.25),
        "alpha": (positive, 0.2),
        "noise_alpha": (real(0.0), 0.0),
        "noise_correlation_length": (positive, None),
        "seed": (integer(0), 0),
        "rotation": (degrees, 0.0),
        "realisations": (REALISATIONS, 1),
    },
    "v_grooves": {
        "facet_angle": (facet_angle, 45.0),
        "grooves": (integer(1, 1 << 15), 1),
        "resolution": (grid_size, None),
        "size": (positive_or_pair, 1.0),
        "orientation": (choice("x", "y"), "x"),
    },
    "sinusoid": {
        "amplitude": (one_or_pair(real(0.0), "a non-negative number"), 0.01),
        "cycles": (one_or_pair(integer(0, 1 << 15), "a non-negative integer"), 4),
        "resolution": (grid_size, 256),
        "size": (positive_or_pair, 1.0),
    },
    "fbm": {
        **_GRID,
        "hurst": (real(0.0, 1.0, lo_open=True), 0.8),
        "alpha": (positive, None),
        "rms_height": (real(0.0), None),
        "long_cutoff": (positive, None),
        "short_cutoff": (positive, None),
        "seed": (integer(0), 0),
        "realisations": (REALISATIONS, 1),
    },
    "image": dict(_MEASURED),
    "file": {**_MEASURED, "dataset": (string, None)},
}
_MEASURED_GENERATORS = ("image", "file")
FINITE_MARGIN = 0.25  # default share of each side of a finite patch kept free of launched rays
_PLANNED = {
    "effects": (),
}
_SECTIONS = {
    "incident": {
        "scheme": (choice("shirley-chiu", "uniform", "klems", "directions", "rgl"), "shirley-chiu"),
        "resolution": (resolution_value, None),
        "directions": (direction_list, None),
        "theta": (theta_range, None),
    },
    "receiver": {
        "scheme": (choice("shirley-chiu", "uniform", "klems", "rgl"), "shirley-chiu"),
        "resolution": (resolution_value, None),
    },
    "simulation": {
        "rays_per_cell": (integer(1, 10**10), 100_000),
        "max_bounces": (integer(1, 1000), 1),
        "seed": (integer(0), 0),
        "threads": (integer(0, 4096), 0),
        "target_error": (real(0.0, 1.0, lo_open=True, hi_open=True), None),
        "max_rays_per_cell": (integer(1, 10**11), None),
        "sampler": (choice("random", "sobol"), "random"),
        "target_error_kind": (choice("mc", "surface"), None),  # default "mc"
    },
    "effects": {
        "fresnel": (choice("none", "schlick", "dielectric", "conductor"), "none"),
        "ior": (ior, None),
        "material": (choice(*MATERIALS), None),
        "channels": (channel_list, None),
        "facet": (choice("mirror", "lambertian"), "mirror"),
        "symmetry": (choice("none", "isotropic"), "none"),
        "pool": (choice("auto", "none"), "auto"),  # each bin from all its images under the material's symmetries
        "transmission": (boolean, False),
        "brdf_by_order": (boolean, None),  # true: f_ij of orders 1, 2, >= 3 beside the total (default off)
        "albedo": (reflectance, None),
    },
}
_DEFAULT_RESOLUTION = {"incident": 8, "receiver": 32}
SECTIONS = ("surface", *_SECTIONS)  # the tables of a scene file, in the order a scene holds them


def _check_table(path: str, raw: Mapping, spec: Mapping) -> dict:
    unknown = sorted(set(raw) - set(spec))
    planned = [k for k in unknown if k in _PLANNED.get(path, ())]
    if planned:
        raise GonioError(
            f"scene key {path}.{planned[0]} is not available in this version; "
            f"allowed keys in [{path}]: {', '.join(sorted(spec))}"
        )
    for key in set(raw) & set(spec):
        if isinstance(raw[key], str) and raw[key] in _PLANNED.get(f"{path}.{key}", ()):
            raise GonioError(f"scene key {path}.{key} = {raw[key]!r} is not available in this version")
    if unknown:
        raise GonioError(f"unknown scene key {path}.{unknown[0]}; allowed keys in [{path}]: {', '.join(sorted(spec))}")
    out = {}
    for key, (check, default) in spec.items():
        if key in raw:
            try:
                out[key] = check(raw[key])
            except ValueError as err:
                raise GonioError(f"scene key {path}.{key} = {raw[key]!r}: {err}") from None
        elif default is not None:
            out[key] = default
    return out


def _check_surface(raw: Mapping, base_dir: Path) -> dict:
    generator = raw.get("generator", "gaussian")
    if not isinstance(generator, str) or generator not in _SURFACE:
        raise GonioError(
            f"scene key surface.generator = {generator!r}: must be one of {', '.join(map(repr, _SURFACE))}"
        )
    spec = dict(_SURFACE[generator])
    if raw.get("realisations") == 1 and "realisations" not in spec and type(raw["realisations"]) is int:
        raw = {k: v for k, v in raw.items() if k != "realisations"}  # one patch is one realisation
    if "realisations" in raw and "realisations" not in spec:
        what = (
            "one measured patch" if generator in _MEASURED_GENERATORS else "not random: every realisation is the same"
        )
        raise GonioError(
            f"scene key surface.realisations = {raw['realisations']!r}: a {generator!r} surface is {what}; "
            f"realisations apply to the random generators {', '.join(map(repr, RANDOM))}"
        )
    if generator in _MEASURED_GENERATORS:
        spec["boundary"] = (choice(*BOUNDARIES), "periodic")
        if raw.get("boundary") == "finite":
            spec["margin"] = (real(0.0, 0.5, hi_open=True), FINITE_MARGIN)
    elif raw.get("boundary", "periodic") != "periodic":
        raise GonioError(
            f"scene key surface.boundary = {raw['boundary']!r}: a {generator!r} surface is periodic by "
            "construction; boundary applies to generator = 'image' or 'file'"
        )
    rest = {k: v for k, v in raw.items() if k != "generator" and not (k == "boundary" and "boundary" not in spec)}
    surface = {"generator": generator, **_check_table("surface", rest, spec)}
    for a, b in (("alpha", "rms_height"), ("pixel_size", "size")):
        if a in surface and b in surface:
            raise GonioError(f"scene keys surface.{a} and surface.{b}: give one of them, not both")
    if generator == "gaussian" and "rms_height" not in surface:
        surface.setdefault("alpha", 0.4)
    if generator in _MEASURED_GENERATORS:
        if "path" not in surface:
            raise GonioError(f"scene key surface.path is required with generator = {generator!r}")
        surface["path"] = str((base_dir / surface["path"]).resolve())
    return surface


SOBOL_REPLICATES = 16  # independent scrambles per cell: randomised QMC error bars come from their spread


def _check_symmetry(effects: dict, incident: dict) -> None:
    """The isotropic reduction tabulates one azimuth of incidence: rings (uniform, one azimuth) or rgl nodes.

    An rgl incident side takes its default azimuths from the symmetry: 1 (isotropic) or 17.
    """
    isotropic = effects["symmetry"] == "isotropic"
    if incident["scheme"] == "rgl":
        res = incident.get("resolution")
        n_theta, n_phi = (res, None) if isinstance(res, int) else (res[0], res[1]) if res is not None else (None, None)
        n_phi = (1 if isotropic else PHI_NODES) if n_phi is None else n_phi
        incident["resolution"] = [THETA_NODES if n_theta is None else n_theta, n_phi]
        if isotropic != (n_phi == 1):
            raise GonioError(
                f"[incident] scheme = 'rgl' with resolution = {incident['resolution']}: one azimuth is the isotropic "
                "table (effects.symmetry = 'isotropic'), a full table takes 3 or more azimuths over [-180, 180] deg"
            )
        try:
            RGLIncident(*incident["resolution"])
        except GonioError as err:
            raise GonioError(f"scene key incident.resolution = {incident['resolution']!r}: {err}") from None
        return
    if not isotropic:
        return
    if incident["scheme"] != "uniform" or list(incident["resolution"])[1] != 1:
        raise GonioError(
            "symmetry = 'isotropic' needs [incident] scheme = 'uniform' with resolution = [n_theta, 1] "
            "(rings of incidence; the azimuth of incidence is sampled over the whole ring) or scheme = 'rgl'"
        )


def ray_cap(sim: Mapping) -> int:
    """Rays per cell a target_error run may spend: max_rays_per_cell, by default 100 x rays_per_cell."""
    return sim.get("max_rays_per_cell") or 100 * sim["rays_per_cell"]


def _check_budget(sim: dict) -> None:
    """max_rays_per_cell belongs to target_error runs (default: 100 x rays_per_cell) and bounds them from above.

    Sobol runs take 16 replicates of a power of 2 each, and a fixed number of rays.
    """
    if sim["sampler"] == "sobol":
        n = sim["rays_per_cell"] // SOBOL_REPLICATES
        if sim["rays_per_cell"] % SOBOL_REPLICATES or n < 2 or n & (n - 1):
            k = max(1, round(math.log2(max(sim["rays_per_cell"], 32) / SOBOL_REPLICATES)))
            raise GonioError(
                f"sampler = 'sobol' needs rays_per_cell = 16 x a power of 2 (e.g. {16 * 2**k:,} or "
                f"{16 * 2 ** (k + 1):,}), got {sim['rays_per_cell']:,}"
            )
        if "target_error" in sim:
            raise GonioError("sampler = 'sobol' runs a fixed number of rays; target_error is for sampler = 'random'")
    if "target_error" not in sim:
        for key in ("max_rays_per_cell", "target_error_kind"):
            if key in sim:
                raise GonioError(f"scene key simulation.{key} applies to runs with simulation.target_error")
        return
    cap = ray_cap(sim)
    if cap < sim["rays_per_cell"]:
        raise GonioError(
            f"simulation.max_rays_per_cell = {cap} is below rays_per_cell = {sim['rays_per_cell']} (the first batch)"
        )


def _check_realisations(surface: dict, sim: dict) -> None:
    """Each realisation takes its share of a cell's rays: at least one, and for Sobol rays 16 x a power of 2.

    ``"auto"`` realisations are worked out from a surface-error target, which the scene must then have.
    """
    N = surface.get("realisations", 1)
    if N == "auto":
        if "target_error" not in sim or sim.get("target_error_kind") != "surface":
            raise GonioError(
                "scene key surface.realisations = 'auto' is worked out from a surface-error target: set "
                "simulation.target_error and simulation.target_error_kind = 'surface', or give a number"
            )
        return
    if N == 1:
        return
    if sim["rays_per_cell"] < N:
        raise GonioError(
            f"simulation.rays_per_cell = {sim['rays_per_cell']:,} is the total over surface.realisations = {N}; "
            "give each realisation at least one ray"
        )
    share = sim["rays_per_cell"] // N
    if sim["sampler"] == "sobol" and (
        sim["rays_per_cell"] % N or share % SOBOL_REPLICATES or share & (share - 1) or share < 32
    ):
        raise GonioError(
            f"sampler = 'sobol' with surface.realisations = {N}: each realisation's share of rays_per_cell "
            f"({sim['rays_per_cell']:,} / {N}) must be 16 x a power of 2"
        )


def _check_orders(effects: dict, sim: dict) -> None:
    """The BRDF (and BTDF) by scattering order: of rays that may bounce more than once; off is omitted."""
    if not effects.get("brdf_by_order", False):
        effects.pop("brdf_by_order", None)
        return
    if sim["max_bounces"] < 2:
        raise GonioError(
            "effects.brdf_by_order = true splits the BRDF by scattering order: set simulation.max_bounces >= 2 "
            "(with 1 every ray is of order 1)"
        )


def _check_effects(effects: dict) -> None:
    """Keys of [effects] that only make sense together; a material without channels gets "rgb"."""
    kind, ior, material = effects["fresnel"], effects.get("ior"), effects.get("material")
    channels = effects.get("channels")
    n_channels = 1 if channels is None else 3 if channels == "rgb" else len(channels)
    if effects["facet"] == "lambertian":
        if kind != "none":
            raise GonioError("facet = 'lambertian' scatters diffusely and takes no Fresnel term; set fresnel = 'none'")
        albedo = effects.setdefault("albedo", 1.0)
        if isinstance(albedo, list) and len(albedo) not in (1, n_channels):
            raise GonioError(f"effects.albedo gives {len(albedo)} values for {n_channels} channels")
    elif "albedo" in effects:
        raise GonioError("scene key effects.albedo applies to facet = 'lambertian' (mirror facets reflect by Fresnel)")
    if isinstance(ior, list) and not isinstance(ior[0], list) and kind != "conductor" and min(ior) <= 0:
        raise GonioError(f"effects.ior = {ior!r}: a real index must be positive (conductors take [n, k])")
    if effects["transmission"]:
        one = isinstance(ior, float) or (isinstance(ior, list) and all(x == ior[0] for x in ior))
        if kind != "dielectric" or not one or (isinstance(ior, list) and isinstance(ior[0], list)):
            raise GonioError(
                "transmission = true needs fresnel = 'dielectric' with one real ior for every channel "
                "(the refracted geometry is traced once)"
            )
    if kind == "none":
        for key in ("ior", "material"):
            if key in effects:
                raise GonioError(
                    f"scene key effects.{key} needs fresnel = 'dielectric', 'conductor' or 'schlick' "
                    "(fresnel is 'none': facets reflect everything)"
                )
        return
    if (ior is None) == (material is None):
        what = "both" if ior is not None else "neither"
        raise GonioError(f"fresnel = {kind!r} needs ior or material, not {what}")
    if material is not None:
        if kind == "dielectric":
            raise GonioError(f"material = {material!r} is a conductor; use fresnel = 'conductor' or 'schlick'")
        effects.setdefault("channels", "rgb")
        return
    pairs = isinstance(ior, list) and isinstance(ior[0], list)
    if kind == "conductor":
        if not (pairs or (isinstance(ior, list) and len(ior) == 2)):
            raise GonioError(f"fresnel = 'conductor' needs ior = [n, k] or one [n, k] per channel, got {ior!r}")
        per_channel = len(ior) if pairs else 1
    else:
        if pairs:
            raise GonioError(f"fresnel = {kind!r} takes a real ior (a number or one per channel), got {ior!r}")
        per_channel = len(ior) if isinstance(ior, list) else 1
    if per_channel not in (1, n_channels):
        raise GonioError(f"effects.ior gives {per_channel} indices for {n_channels} channels")


def _check_partition(name: str, section: dict) -> None:
    scheme = section["scheme"]
    if scheme == "rgl":
        res = section.get("resolution")
        if name == "receiver":
            section.setdefault("resolution", RESOLUTION)
            if not isinstance(section["resolution"], int) or section["resolution"] < 3:
                raise GonioError(
                    f"scene key receiver.resolution = {section['resolution']!r}: rgl needs one integer N >= 3 "
                    "(N x N sample nodes per incident node)"
                )
        elif res is not None and not isinstance(res, (int, list)):
            raise GonioError(f"scene key incident.resolution = {res!r}: rgl needs n_theta or [n_theta, n_phi]")
        return
    if scheme == "directions":
        if "theta" in section:
            raise GonioError(f"scene key {name}.theta selects cells; with scheme = 'directions' list the directions")
        if "directions" not in section:
            raise GonioError(f"scene key {name}.directions is required with scheme = 'directions'")
        if "resolution" in section:
            raise GonioError(f"scene key {name}.resolution does not apply with scheme = 'directions'")
        return
    if "directions" in section:
        raise GonioError(f"scene key {name}.directions applies only with scheme = 'directions'")
    section.setdefault("resolution", _DEFAULT_RESOLUTION[name] if scheme == "shirley-chiu" else None)
    if scheme == "klems" and section["resolution"] is None:
        section["resolution"] = "full"
    res = section["resolution"]
    if scheme == "klems" and res not in KLEMS_BASES:
        raise GonioError(
            f"scene key {name}.resolution = {res!r}: klems needs one of {', '.join(map(repr, KLEMS_BASES))}"
        )
    if scheme == "shirley-chiu" and not isinstance(res, int):
        raise GonioError(f"scene key {name}.resolution = {res!r}: shirley-chiu needs one integer N (N x N cells)")
    if scheme == "uniform" and not isinstance(res, list):
        raise GonioError(f"scene key {name}.resolution = {res!r}: uniform needs [n_theta, n_phi]")


def check(raw: Mapping, base_dir: Path | str = ".") -> dict[str, dict]:
    """A nested mapping (as parsed from TOML) checked: each section of :data:`SECTIONS`, defaults filled in.

    Relative surface paths are taken relative to ``base_dir``.
    """
    unknown = sorted(set(raw) - set(SECTIONS))
    if unknown:
        raise GonioError(f"unknown scene table [{unknown[0]}]; allowed tables: {', '.join(SECTIONS)}")
    for name in SECTIONS:
        if name in raw and not isinstance(raw[name], Mapping):
            raise GonioError(f"scene key {name} must be a table [{name}], got {raw[name]!r}")
    surface = _check_surface(raw.get("surface", {}), Path(base_dir))
    checked = {name: _check_table(name, raw.get(name, {}), spec) for name, spec in _SECTIONS.items()}
    for name in ("incident", "receiver"):
        _check_partition(name, checked[name])
    if checked["receiver"]["scheme"] == "rgl" and checked["incident"]["scheme"] != "rgl":
        raise GonioError(
            f"[receiver] scheme = 'rgl' follows the lobe of each rgl incident node; [incident] scheme is "
            f"{checked['incident']['scheme']!r} (set it to 'rgl')"
        )
    if checked["receiver"]["scheme"] == "rgl" and checked["effects"]["transmission"]:
        raise GonioError(
            "[receiver] scheme = 'rgl' follows the reflected lobe and the RGL format holds reflection only; "
            "with effects.transmission = true use another receiver (shirley-chiu, uniform or klems)"
        )
    _check_effects(checked["effects"])
    _check_orders(checked["effects"], checked["simulation"])
    _check_symmetry(checked["effects"], checked["incident"])
    _check_budget(checked["simulation"])
    _check_realisations(surface, checked["simulation"])
    return {"surface": surface, **checked}
