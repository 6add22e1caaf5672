"""Scene files (TOML) -> a validated, frozen configuration, and what it describes.

The keys, their defaults and their checks are :mod:`gonio.schema`. The
resolved scene, with every default filled in, is stored in each output
table; a :class:`Scene` builds its surface and its partitions.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType

import numpy as np
import tomli_w

from .binning import Partition, make_partition
from .errors import GonioError
from .heightfield import Heightfield
from .lobe import RGLIncident, RGLReceiver
from .realisations import realisation_seed
from .rgl_space import LobeDistribution
from .schema import SECTIONS, check


def _freeze(d: dict) -> Mapping:
    return MappingProxyType({k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass(frozen=True)
class Scene:
    """A validated scene; build it with :meth:`from_toml`, :meth:`from_dict` or :meth:`default`.

    Each section is a read-only mapping holding every key, defaults filled in.
    """

    surface: Mapping
    incident: Mapping
    receiver: Mapping
    simulation: Mapping
    effects: Mapping
    source: str = field(default="<dict>", compare=False)

    @classmethod
    def from_dict(cls, raw: Mapping, base_dir: Path | str = ".", source: str = "<dict>") -> Scene:
        """Validate a nested mapping (as parsed from TOML)."""
        sections = check(raw, base_dir)
        return cls(*(_freeze(sections[name]) for name in SECTIONS), source=source)

    @classmethod
    def from_toml(cls, path: Path | str) -> Scene:
        """Read and validate a scene file. Relative surface paths are relative to the file."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise GonioError(f"scene file {str(path)!r} does not exist") from None
        except (OSError, UnicodeDecodeError) as err:
            raise GonioError(f"scene file {str(path)!r} cannot be read: {err}") from None
        return cls.from_toml_text(text, base_dir=path.parent, source=str(path))

    @classmethod
    def from_toml_text(cls, text: str, base_dir: Path | str = ".", source: str = "<text>") -> Scene:
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise GonioError(f"scene {source} is not valid TOML: {err}") from None
        return cls.from_dict(raw, base_dir=base_dir, source=source)

    @classmethod
    def default(cls) -> Scene:
        """The built-in default scene: Gaussian alpha 0.3, 256 x 256, shirley-chiu 8 / 32."""
        return cls.from_toml_text(cls.default_toml(), source="<built-in default scene>")

    @staticmethod
    def default_toml() -> str:
        """The TOML text of the built-in default scene."""
        return resources.files("gonio").joinpath("default_scene.toml").read_text(encoding="utf-8")

    def to_dict(self) -> dict:
        return {
            name: {k: list(v) if isinstance(v, tuple) else v for k, v in getattr(self, name).items()}
            for name in ("surface", "incident", "receiver", "simulation", "effects")
        }

    def to_toml(self) -> str:
        """The resolved scene as TOML text; ``Scene.from_toml_text`` reads it back equal."""
        return tomli_w.dumps(self.to_dict())

    def replace(self, **simulation) -> Scene:
        """A copy with some ``[simulation]`` keys changed (validated)."""
        raw = self.to_dict()
        raw["simulation"].update({k: v for k, v in simulation.items() if v is not None})
        return Scene.from_dict(raw, source=self.source)

    def resolved(self, realisations: int, rays_per_realisation: int) -> Scene:
        """The scene of a surface-error target worked out (``realisations = "auto"``, :func:`gonio.run.resolved`).

        ``realisations`` surfaces of ``rays_per_realisation`` rays per incident
        cell each, and no target: every unit traces its rays, so the run is
        fixed and this scene alone reproduces its table.
        """
        raw = self.to_dict()
        raw["surface"]["realisations"] = realisations
        sim = {k: v for k, v in raw["simulation"].items() if k not in ("target_error", "target_error_kind")}
        sim.pop("max_rays_per_cell", None)
        raw["simulation"] = sim | {"rays_per_cell": realisations * rays_per_realisation}
        return Scene.from_dict(raw, source=self.source)

    def physics_key(self) -> str:
        """The resolved scene without the keys that cannot change results (threads)."""
        raw = self.to_dict()
        raw["simulation"].pop("threads")
        return tomli_w.dumps(raw)

    # -- what the scene describes --------------------------------------------

    def heightfield(self, realisation: int = 0) -> Heightfield:
        """Build the surface the scene names: its realisation ``realisation`` (:mod:`gonio.realisations`)."""
        s = {k: list(v) if isinstance(v, tuple) else v for k, v in self.surface.items()}
        generator = s.pop("generator")
        s.pop("margin", None)
        s.pop("realisations", None)
        if "seed" in s:
            s["seed"] = realisation_seed(s["seed"], realisation)
        return _GENERATORS[generator](**s)

    def incident_partition(self) -> Partition:
        if self.incident["scheme"] == "rgl":
            return RGLIncident(*self.incident["resolution"])
        return _partition(self.incident)

    def incident_cells(self) -> np.ndarray:
        """The incident cells this scene simulates: those whose centre lies in ``[incident] theta``, or all."""
        part = self.incident_partition()
        if self.incident.get("theta") is None:
            return np.arange(part.n)
        lo, hi = np.radians(self.incident["theta"])
        cells = np.flatnonzero((part.theta_center >= lo) & (part.theta_center <= hi))
        if cells.size == 0:
            raise GonioError(f"incident.theta = {list(self.incident['theta'])} holds no incident cell centre")
        return cells

    def receiver_partition(self, heightfield: Heightfield | None = None) -> Partition:
        """The outgoing cells; rgl cells follow the lobe of the surface (``heightfield``; by default realisation 0)."""
        if self.receiver["scheme"] == "rgl":
            hf = self.heightfield() if heightfield is None else heightfield
            distribution = LobeDistribution.of_surface(hf, self.effects["symmetry"] == "isotropic")
            return RGLReceiver(self.incident_partition(), distribution, self.receiver["resolution"])
        return _partition(self.receiver)


_GENERATORS = {
    "flat": Heightfield.flat,
    "gaussian": Heightfield.gaussian,
    "brushed": Heightfield.brushed,
    "v_grooves": Heightfield.v_grooves,
    "sinusoid": Heightfield.sinusoid,
    "fbm": Heightfield.fbm,
    "image": Heightfield.from_image,
    "file": Heightfield.from_file,
}


def _partition(section: Mapping) -> Partition:
    res = section.get("resolution")
    return make_partition(section["scheme"], list(res) if isinstance(res, tuple) else res, section.get("directions"))
