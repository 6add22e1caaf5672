"""The renderers that read gonio's exports, driven as their users drive them: the judges of an export.

A round trip through gonio's own reader proves little about a file; what
counts is what the consumer draws. These functions run the consumers
themselves on a small scene whose answer is known in closed form, so that
tests and studies can set the picture against the table or the analytic
material:

- :func:`rtrace_floor`: Radiance's ``rtrace`` (shipped with pyradiance) on
  an up-facing floor of material ``BSDF`` (a Klems XML), lit by a small
  sun, seen from the room; each value over that of a white Lambertian floor
  lit the same is ``pi f``.

pyradiance is in the ``test`` extra, not a dependency of gonio: it is
imported when a function here runs.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np

_FLOOR = "12 -10 -10 0 10 -10 0 10 10 0 -10 10 0"  # counterclockwise seen from +z: its normal is +z


def _radiance() -> tuple[Path, Path]:
    """Radiance's programs and its library of function files, as pyradiance ships them."""
    from pyradiance import __file__ as init

    return Path(init).parent / "bin", Path(init).parent / "lib"


def rtrace_floor(xml: Path | str, sun: np.ndarray, views: np.ndarray, work: Path | str, jitter: bool = False):
    """Radiance's ``rtrace`` of a floor polygon (normal +z) of material ``BSDF`` from ``xml``, lit by a sun.

    Parameters
    ----------
    xml : path
        The BSDF XML file (copied next to the scene in ``work``).
    sun : (3,) float
        Unit direction toward the sun (0.5 deg across), from the floor.
    views : (m, 3) float
        Unit directions from the floor's centre toward the eye; each eye ray starts 2 units away and aims at
        the centre.
    work : path
        A directory for the scene files.
    jitter : bool
        Radiance's default jitter of the BSDF's cells about the view direction (``-ss 1``: four lookups a few
        cells apart averaged). Off (``-ss 0``), each value is one pair of cells.

    Returns
    -------
    (m,) float
        The radiance over that of a white Lambertian floor (``plastic``, reflectance 1) lit the same, direct
        light alone (``-ab 0``): ``pi f`` of the pair Radiance reads. Radiance traces from the eye and looks
        the BSDF up by reciprocity, the view as the incident direction: that pair is f(view, sun).
    """
    bin_dir, lib = _radiance()
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    (work / "floor.xml").write_bytes(Path(xml).read_bytes())
    env = os.environ | {"RAYPATH": f"{work}{os.pathsep}{lib}"}
    s = np.asarray(sun, float)
    sky = f"void light solar\n0\n0\n3 1e4 1e4 1e4\nsolar source sun\n0\n0\n4 {s[0]:.9g} {s[1]:.9g} {s[2]:.9g} 0.5\n"
    rays = "".join(f"{2 * x:.9g} {2 * y:.9g} {2 * z:.9g} {-x:.9g} {-y:.9g} {-z:.9g}\n" for x, y, z in views)
    out = {}
    for name, material in (
        ("bsdf", "void BSDF floormat\n6 0 floor.xml 0 1 0 .\n0\n0\n"),
        ("white", "void plastic floormat\n0\n0\n5 1 1 1 0 0\n"),
    ):
        (work / f"{name}.rad").write_text(f"{material}floormat polygon floor\n0\n0\n{_FLOOR}\n{sky}")
        octree = subprocess.run(
            [str(bin_dir / "oconv"), f"{name}.rad"], cwd=work, env=env, check=True, capture_output=True
        ).stdout
        (work / f"{name}.oct").write_bytes(octree)
        answer = subprocess.run(
            [str(bin_dir / "rtrace"), "-h", "-ab", "0", "-ss", "1" if jitter else "0", f"{name}.oct"],
            cwd=work,
            env=env,
            input=rays.encode(),
            check=True,
            capture_output=True,
        ).stdout.decode()
        out[name] = np.array([float(line.split()[1]) for line in answer.splitlines() if line.strip()])
    return out["bsdf"] / out["white"]


def mitsuba_sphere(bsdf: dict, light_deg: float, size: int = 160, spp: int = 64, seed: int = 0) -> np.ndarray:
    """Mitsuba 3's render of a unit sphere of material ``bsdf`` (a plugin dict), as a BRDF viewer shows one.

    ``scalar_rgb``, an orthographic camera on +z framing the sphere, the ``direct`` integrator and one
    directional light of irradiance 1 at ``light_deg`` from the view (turned about y, toward +x);
    ``spp`` samples per pixel from the ``independent`` sampler of ``seed``, so that two materials are
    drawn from the same pixel samples. Returns the ``(size, size, 3)`` radiance.
    """
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    t = np.radians(light_deg)
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "direct"},
            "sensor": {
                "type": "orthographic",
                "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0])
                @ mi.ScalarTransform4f().scale([1.05, 1.05, 1.0]),
                "film": {"type": "hdrfilm", "width": size, "height": size, "rfilter": {"type": "box"}},
                "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
            },
            "sphere": {"type": "sphere", "bsdf": bsdf},
            "light": {"type": "directional", "direction": [-np.sin(t), 0.0, -np.cos(t)], "irradiance": 1.0},
        }
    )
    return np.array(mi.render(scene, spp=spp), dtype=float)


def relative_l2(image: np.ndarray, reference: np.ndarray) -> float:
    """``||image - reference|| / ||reference||`` over the pixels lit in either (a relative L2 of the render)."""
    lit = (image.sum(axis=-1) > 0) | (reference.sum(axis=-1) > 0)
    return float(np.sqrt(np.sum((image[lit] - reference[lit]) ** 2) / np.sum(reference[lit] ** 2)))
