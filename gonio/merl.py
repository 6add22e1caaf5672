"""BRDF tables in the MERL binary format (Matusik et al. 2003): isotropic BRDFs on half and difference angles.

The layout, as the MERL reference reader (``BRDFRead.cpp``) reads it:

- a header of three int32: 90, 90, 180 (samples of theta_h, theta_d, phi_d);
- then R, G and B in turn, each 90 * 90 * 180 float64 in the order
  ``phi_d + 180 (theta_d + 90 theta_h)``; the BRDF (1/sr) is the stored
  value times the channel's scale, 1/1500, 1.15/1500 and 1.66/1500.
- Sample ``k`` of theta_h covers ``theta_h = 90 deg (k / 90)^2`` to
  ``(k + 1)``: dense near the specular peak; theta_d is uniform over
  [0, 90 deg], phi_d over [0, 180 deg) (reciprocity folds phi_d + 180 deg
  onto phi_d).

The half and difference angles are Rusinkiewicz's (1998): ``h`` halves wi
and wo; the difference vector is wi seen from a frame whose pole is h.
gonio writes each sample as the table's value at the middle of its range,
wi and wo from ``phi_h = 0``; below the horizon (no such pair of directions)
0, and -1 (the format's "no data") where the table's incident cell was not
simulated.

An isotropic table (``symmetry = "isotropic"``) is sampled as it is. A full
table is averaged over the azimuth of the pair, if its surface is drawn from
an isotropic process (:func:`declared_isotropy`: gaussian or fbm with one
alpha and correlation length; brushed grooves, v-grooves and sinusoids are
not). For a measured surface (an image or a height file) the table itself
must say so: turned a quarter round, its cells must agree within its errors
(:func:`anisotropy`). Spectral tables are refused for now.

References
----------
- Matusik, W., Pfister, H., Brand, M. and McMillan, L. (2003). A data-driven
  reflectance model. ACM Transactions on Graphics 22(3).
- Rusinkiewicz, S. (1998). A new change of variables for efficient BRDF
  representation. Eurographics Workshop on Rendering.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import GonioError
from .vec import rotate_z, spherical

SAMPLES = (90, 90, 180)  # theta_h, theta_d, phi_d
SCALES = np.array([1 / 1500, 1.15 / 1500, 1.66 / 1500])  # R, G, B
TURNS = 32  # azimuths a full table is averaged over
ANISOTROPIC = 4.0  # chi2/dof of a table against itself turned a quarter round beyond which it is anisotropic


def sample_directions() -> tuple[np.ndarray, np.ndarray]:
    """wi and wo at the middle of every sample, phi_h = 0. ``-> 2 x (90, 90, 180, 3)``"""
    n_h, n_d, n_p = SAMPLES
    theta_h = np.radians(90 * ((np.arange(n_h) + 0.5) / n_h) ** 2)
    theta_d = np.radians(90 * (np.arange(n_d) + 0.5) / n_d)
    phi_d = np.radians(180 * (np.arange(n_p) + 0.5) / n_p)
    h_angle, d_theta, d_phi = np.meshgrid(theta_h, theta_d, phi_d, indexing="ij")
    d = spherical(d_theta, d_phi)
    c, s = np.cos(h_angle), np.sin(h_angle)
    wi = np.stack([c * d[..., 0] + s * d[..., 2], d[..., 1], c * d[..., 2] - s * d[..., 0]], -1)  # R_y(theta_h) d
    h = np.stack([s, np.zeros_like(s), c], -1)
    wo = 2 * np.sum(wi * h, -1, keepdims=True) * h - wi
    return wi, wo


def rgb(table) -> tuple[np.ndarray, str]:
    """Which of the table's channels fill R, G, B: ``(3,)`` indices, and what that is."""
    labels = [str(c) for c in table.channels]
    if labels == ["1"]:
        return np.zeros(3, int), "its one channel in R, G and B"
    if labels == ["R", "G", "B"]:
        return np.arange(3), "its R, G, B channels"
    raise GonioError(
        f"merl export takes a grey or rgb table; this one has spectral channels {', '.join(labels)} nm "
        "(simulate with effects.channels = 'rgb', or one channel)"
    )


def quarter_turn(partition) -> np.ndarray | None:
    """The cell each cell goes to when turned 90 deg about the normal, if cells go to cells. ``(n,) int``"""
    turned = rotate_z(partition.centers, np.pi / 2)
    cells = partition.cell_of(turned)
    ok = np.allclose(partition.centers[cells], turned, atol=1e-9)
    return cells if ok and np.allclose(partition.solid_angle[cells], partition.solid_angle) else None


def declared_isotropy(surface: dict) -> bool | None:
    """Whether a scene's ``[surface]`` is drawn from an isotropic process; None for a measured one (not known)."""
    generator = surface.get("generator")
    if generator == "flat":
        return True
    if generator in ("gaussian", "fbm"):
        pairs = [surface.get(key) for key in ("alpha", "correlation_length")]
        return all(v is None or np.ndim(v) == 0 or v[0] == v[1] for v in pairs)
    if generator in ("brushed", "v_grooves", "sinusoid"):
        return False
    return None


def anisotropy(table) -> tuple[float, str]:
    """chi2/dof of the table against itself turned a quarter round, in units of its error, and which error.

    An isotropic surface gives about 1: the table of the material is the same
    turned. Its surface error is used where the table has it (one patch of
    an isotropic process is not quite isotropic), else the Monte Carlo error.
    """
    turn_in, turn_out = quarter_turn(table.incident), quarter_turn(table.outgoing)
    if turn_in is None or turn_out is None:
        raise GonioError(
            f"merl export of a full table checks that it is isotropic by turning it 90 deg, which "
            f"{table.incident.scheme} x {table.outgoing.scheme} cells of these resolutions do not allow "
            "(use shirley-chiu, klems, or uniform with n_phi a multiple of 4; or symmetry = 'isotropic')"
        )
    kind = "surface" if table.has_surface_error else "mc"
    e = table.errors(kind)
    f, g = table.brdf, table.brdf[turn_in][:, turn_out]
    variance = e**2 + e[turn_in][:, turn_out] ** 2
    done = table.stats["done"] & table.stats["done"][turn_in]
    use = done[:, None, None] & (variance > 0) & np.isfinite(variance)
    return float(np.mean((f - g)[use] ** 2 / variance[use])), kind


def merl_values(table) -> tuple[np.ndarray, list[str]]:
    """The table on MERL's samples, per R, G, B: ``(3, 90, 90, 180)`` in 1/sr, and notes on what was done."""
    channels, what = rgb(table)
    notes = [f"R, G, B: {what}"]
    wi, wo = sample_directions()
    if table.symmetry == "isotropic":
        values = table.eval(wi, wo)
    else:
        notes.append(f"a full table averaged over {TURNS} azimuths ({_why_isotropic(table)})")
        values = np.mean([table.eval(rotate_z(wi, a), rotate_z(wo, a)) for a in _turns()], axis=0)
    values = values[..., channels]
    below = (wi[..., 2] <= 0) | (wo[..., 2] <= 0)
    values = np.where(below[..., None], 0.0, np.where(np.isnan(values), -1.0, values))
    return np.moveaxis(values, -1, 0), notes


def merl_bytes(table, name: str = "") -> tuple[bytes, list[str]]:
    """The MERL binary file of ``table``, and notes on what was done."""
    values, notes = merl_values(table)
    stored = np.where(values < 0, -1.0, values / SCALES[:, None, None, None])
    return np.asarray(SAMPLES, "<i4").tobytes() + stored.astype("<f8").tobytes(), notes


def _why_isotropic(table) -> str:
    """Why a full table may be averaged over azimuth; refused with one line where it may not."""
    surface = tomllib.loads(table.scene).get("surface", {})
    declared = declared_isotropy(surface)
    if declared is False:
        raise GonioError(
            f"merl holds isotropic BRDFs; this table's surface ({surface.get('generator')}, or alpha or "
            "correlation_length given per axis) is anisotropic"
        )
    if declared:
        return f"its surface, {surface['generator']}, is isotropic"
    chi2, kind = anisotropy(table)
    error = "surface error" if kind == "surface" else "Monte Carlo error"
    if chi2 > ANISOTROPIC:
        raise GonioError(
            f"merl holds isotropic BRDFs; this table is anisotropic: turned 90 deg it differs by "
            f"chi2/dof {chi2:.1f} in units of its {error} (isotropic: about 1)"
        )
    return f"turned 90 deg it agrees with itself: chi2/dof {chi2:.2f} in units of its {error}"


def _turns() -> np.ndarray:
    return np.arange(TURNS) * (2 * np.pi / TURNS)


@dataclass(frozen=True)
class MERL:
    """A MERL file's BRDF: ``values (3, 90, 90, 180)`` in 1/sr (negative: no data), looked up as its reader does."""

    values: np.ndarray

    @classmethod
    def read(cls, path) -> MERL:
        """Refuses with one line a file that is not MERL's: a wrong header, or too few or too many values."""
        try:
            data = Path(path).read_bytes()
        except OSError as err:
            raise GonioError(f"cannot read {str(path)!r}: {err.strerror or err}") from None
        n = int(np.prod(SAMPLES))
        header = tuple(np.frombuffer(data[:12], "<i4")) if len(data) >= 12 else ()
        if header != SAMPLES:
            raise GonioError(f"{str(path)!r} is not a MERL file: its header is {header}, not {SAMPLES}")
        if len(data) != 12 + 3 * n * 8:
            raise GonioError(f"{str(path)!r}: {len(data) - 12} bytes of samples; MERL holds 3 x {n} float64")
        stored = np.frombuffer(data[12:], "<f8").reshape(3, *SAMPLES)
        return cls(np.where(stored < 0, -1.0, stored * SCALES[:, None, None, None]))

    def eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """f_r in 1/sr of the sample holding (wi, wo), per R, G, B; 0 below the horizon or without data. ``(..., 3)``"""
        wi, wo = np.broadcast_arrays(np.asarray(wi, float), np.asarray(wo, float))
        h = wi + wo
        h = h / np.linalg.norm(h, axis=-1, keepdims=True)
        theta_h, phi_h = np.arccos(np.clip(h[..., 2], -1, 1)), np.arctan2(h[..., 1], h[..., 0])
        d = rotate_z(wi, -phi_h)
        c, s = np.cos(theta_h), np.sin(theta_h)  # then R_y(-theta_h)
        x, z = c * d[..., 0] - s * d[..., 2], s * d[..., 0] + c * d[..., 2]
        theta_d, phi_d = np.arccos(np.clip(z, -1, 1)), np.mod(np.arctan2(d[..., 1], x), np.pi)
        n_h, n_d, n_p = SAMPLES
        ih = np.clip((np.sqrt(theta_h / (np.pi / 2)) * n_h).astype(int), 0, n_h - 1)
        id_ = np.clip((theta_d / (np.pi / 2) * n_d).astype(int), 0, n_d - 1)
        ip = np.clip((phi_d / np.pi * n_p).astype(int), 0, n_p - 1)
        f = np.moveaxis(self.values[:, ih, id_, ip], 0, -1)
        up = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        return np.where(up[..., None], np.maximum(f, 0.0), 0.0)
