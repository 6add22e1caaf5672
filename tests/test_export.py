"""Export to the formats renderers and lighting tools read, judged by their own readers."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import gonio
from gonio import GonioError, Heightfield, export
from gonio.cli import main
from gonio.renderers import rtrace_floor

from .conftest import run

pytest.importorskip("pyradiance.bsdf")

ROUGH = {"generator": "gaussian", "resolution": 64, "correlation_length": 0.125, "alpha": 0.3, "seed": 3}


@pytest.fixture(scope="module")
def klems_table():
    return run(
        {
            "surface": ROUGH,
            "incident": {"scheme": "klems", "resolution": "full"},
            "receiver": {"scheme": "klems", "resolution": "full"},
            "simulation": {"rays_per_cell": 4000},
        }
    )


RADIANCE = """
import sys, numpy as np, pyradiance.bsdf as B
sd = B.load_file(sys.argv[1])
pairs, incident = np.load(sys.argv[2])["pairs"], np.load(sys.argv[2])["incident"]
z = (lambda t: t) if sys.argv[4] == "interior" else (lambda t: 180 - t)  # the exterior is Radiance's -z side
values = [B.query(sd, z(ti), pi, z(to), po) for ti, pi, to, po in pairs]
albedo = [B.direct_hemi(sd, z(t), p, B.SAMPLE_R | B.SAMPLE_SP) for t, p in incident]
np.savez(sys.argv[3], values=values, albedo=albedo)
"""


def radiance(xml, pairs, incident=(), side="interior"):
    """Radiance's BSDF library on ``xml``, in a process of its own (pyradiance frees its data on its own terms).

    ``pairs (m, 4)``: gonio's (theta_i, phi_i, theta_o, phi_o) in degrees -> CIE X, Y, Z ``(m, 3)``; ``incident (k, 2)``
    -> directional albedos. ``side``: the interior is Radiance's +z (its front), the exterior its -z, where theta
    goes to 180 deg - theta.
    """
    given, answer = xml.with_suffix(".in.npz"), xml.with_suffix(".out.npz")
    np.savez(given, pairs=np.reshape(pairs, (-1, 4)), incident=np.reshape(incident, (-1, 2)))
    subprocess.run([sys.executable, "-c", RADIANCE, str(xml), str(given), str(answer), side], check=True)
    out = np.load(answer)
    given.unlink()
    answer.unlink()
    return out["values"], out["albedo"]


@pytest.mark.parametrize("side", ["interior", "exterior"])
def test_radiance_reads_the_klems_xml_back_at_every_pair(klems_table, side, tmp_path, figure):
    """All 145 x 145 pairs at the cell centres, on the side asked: Radiance's value is the table's, to 1e-3."""
    path = export(klems_table, tmp_path / "t.xml", "klems", side=side).path
    k = klems_table.incident
    theta, phi = np.degrees(k.theta_center), np.degrees(k.phi_center)
    i, o = np.meshgrid(np.arange(k.n), np.arange(k.n), indexing="ij")
    cells = [0, 5, 40, 100, 140]
    values, radiance_albedo = radiance(
        path, np.stack([theta[i], phi[i], theta[o], phi[o]], -1), np.stack([theta[cells], phi[cells]], -1), side
    )
    values = values[:, 1].reshape(k.n, k.n)
    table = klems_table.brdf[..., 0]
    assert np.count_nonzero(table) > 0.5 * table.size  # a rough surface reaches most pairs
    worst = np.max(np.abs(values - table) / np.maximum(np.abs(table), 1e-12 * np.abs(table).max()))
    # directional albedo: Radiance's own integral over its cells
    albedo = klems_table.albedo()[cells, 0]
    figure(
        f"Radiance reads the Klems XML, {side}",
        f"worst relative difference over 145 x 145 pairs {worst:.1e}; directional albedo Radiance / table at theta "
        + ", ".join(f"{theta[i]:g}: {r:.5f} / {a:.5f}" for i, r, a in zip(cells, radiance_albedo, albedo, strict=True)),
    )
    assert worst <= 1e-3
    np.testing.assert_allclose(radiance_albedo, albedo, rtol=1e-3)


def unit_vectors(theta_phi_deg):
    t, p = np.radians(np.asarray(theta_phi_deg, float)).T
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)


@pytest.mark.parametrize("side", ["interior", "exterior"])
def test_a_floor_in_rtrace_shows_the_table_from_the_side_asked(klems_table, side, tmp_path, figure):
    """An up-facing floor of the klems export, lit by a sun and seen by ``rtrace``: pi f of the table at each pair.

    Interior (the default): sun and eye above the floor, in the room; exterior: both below it, where a gonio
    direction (x, y, z) is (x, y, -z). The other side is black, as Radiance draws a BSDF with no reflection there.
    Radiance traces from the eye and reads the BSDF by reciprocity, the view as the incident direction: the
    pair it shows is f(view, sun).
    """
    path = export(klems_table, tmp_path / "floor.xml", "klems", side=side).path
    sun_gonio = unit_vectors([[40.0, 200.0]])[0]
    views_gonio = unit_vectors([[40.0, 20.0], [10.0, 0.0], [30.0, 100.0], [60.0, 250.0], [70.0, 15.0]])
    flip = np.array([1.0, 1.0, 1.0 if side == "interior" else -1.0])
    seen = rtrace_floor(path, sun_gonio * flip, views_gonio * flip, tmp_path)
    expected = np.pi * klems_table.eval(views_gonio, np.broadcast_to(sun_gonio, views_gonio.shape))[:, 0]
    other = rtrace_floor(path, sun_gonio * -flip * [-1, -1, 1], views_gonio * -flip * [-1, -1, 1], tmp_path)
    figure(
        f"rtrace floor, {side}",
        "pi f rtrace / table: " + ", ".join(f"{a:.4f}/{b:.4f}" for a, b in zip(seen, expected, strict=True)),
    )
    assert expected.max() > 1.0  # the mirror direction is among the views
    np.testing.assert_allclose(seen, expected, rtol=2e-3, atol=1e-4)
    np.testing.assert_allclose(other, 0.0, atol=1e-6)


def test_a_flat_mirror_reaches_radiance_as_its_mirror_cells(tmp_path):
    """Light from each Klems cell leaves by the cell 180 deg round, with f = 1 / P_j, in Radiance's reading."""
    t = run(
        {
            "surface": {"generator": "flat"},
            "incident": {"scheme": "klems", "resolution": "quarter"},
            "receiver": {"scheme": "klems", "resolution": "quarter"},
            "simulation": {"rays_per_cell": 500},
        }
    )
    path = export(t, tmp_path / "m.xml", "klems").path
    k = t.incident
    theta, phi = np.degrees(k.theta_center), np.degrees(k.phi_center)
    cells = np.array([0, 3, 12, 30, 40])
    mirror = np.stack([theta[cells], phi[cells], theta[cells], (phi[cells] + 180.0) % 360.0], -1)
    same = np.stack([theta[cells], phi[cells], theta[cells], phi[cells]], -1)
    values = radiance(path, np.concatenate([mirror, same]))[0][:, 1]
    P = k.projected_solid_angle[k.cell_of(k.centers[cells] * [-1, -1, 1])]
    np.testing.assert_allclose(values[: len(cells)], 1 / P, rtol=1e-3)
    np.testing.assert_allclose(values[len(cells) + 1 :], 0.0)  # the cap is its own mirror cell
    assert values[len(cells)] == pytest.approx(1 / P[0], rel=1e-3)


def test_an_rgb_table_reaches_radiance_as_cie_xyz(tmp_path):
    """Gold mirror facets (CIE RGB channels): Radiance's X, Y, Z are the CIE 1931 matrix of R, G, B.

    Y to 1e-3; the chromaticity to 0.005, as Radiance keeps colour: a spectrum fitted to it (C_COLOR).
    """
    table = run(
        {
            "surface": ROUGH,
            "incident": {"scheme": "klems", "resolution": "full"},
            "receiver": {"scheme": "klems", "resolution": "full"},
            "simulation": {"rays_per_cell": 2000},
            "effects": {"fresnel": "conductor", "material": "Au", "channels": "rgb"},
        }
    )
    k = table.incident
    theta, phi = np.degrees(k.theta_center), np.degrees(k.phi_center)
    pairs = [
        (i, o) for i in (0, 20, 60, 120) for o in range(k.n) if table.brdf[i, o, 1] > 0.05 * table.brdf[i, :, 1].max()
    ]
    i, o = np.array(pairs).T
    xyz, _ = radiance(
        export(table, tmp_path / "gold.xml", "klems").path, np.stack([theta[i], phi[i], theta[o], phi[o]], -1)
    )
    cie = np.array([[0.49, 0.31, 0.20], [0.17697, 0.81240, 0.01063], [0.0, 0.01, 0.99]])  # CIE 1931 RGB -> XYZ
    expected = table.brdf[i, o] @ cie.T
    np.testing.assert_allclose(xyz[:, 1], expected[:, 1], rtol=1e-3)
    chromaticity = xyz[:, :2] / xyz.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(chromaticity, expected[:, :2] / expected.sum(axis=1, keepdims=True), atol=5e-3)
    assert expected[:, 2].mean() < 0.7 * expected[:, 0].mean()  # gold: little blue


def test_tables_klems_xml_cannot_hold_are_refused_and_nothing_is_written(klems_table, tmp_path):
    shirley = run({"surface": ROUGH, "incident": {"resolution": 2}, "receiver": {"resolution": 4}})
    with pytest.raises(GonioError, match="needs a table on Klems cells on both sides; this one is shirley-chiu"):
        export(shirley, tmp_path / "s.xml", "klems")
    with pytest.raises(GonioError, match="incomplete"):
        export(dataclasses.replace(klems_table, complete=False), tmp_path / "i.xml", "klems")
    with pytest.raises(GonioError, match="format 'merl2'"):
        export(klems_table, tmp_path / "x.xml", "merl2")
    assert list(tmp_path.iterdir()) == []


def test_export_on_the_command_line(klems_table, tmp_path, capsys):
    """Written once; an existing output, a directory, a file as directory, the table itself: one line, exit 2."""
    table = klems_table.save(tmp_path / "k.h5")
    out = tmp_path / "k.xml"
    assert main(["export", str(table), "--format", "klems", "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    first = out.read_bytes()
    for target, overwrite, message in (
        (out, [], "exists; pass --overwrite"),
        (tmp_path, [], "is a directory"),
        (out / "k.xml", [], "is a file, not a directory"),
        (table, ["--overwrite"], "is the table it is made from"),
    ):
        assert main(["export", str(table), "--format", "klems", "-o", str(target), *overwrite]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err
        assert len(err.splitlines()) == 1
    assert out.read_bytes() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.h5", "k.xml"]
    assert main(["export", str(table), "--format", "klems", "-o", str(out), "--overwrite"]) == 0


# -- MERL ------------------------------------------------------------------------------------------

MERL_SCALES = (1 / 1500, 1.15 / 1500, 1.66 / 1500)  # R, G, B, from the format's reference reader


def read_merl(path):
    """The MERL file as ``(3, 90, 90, 180)`` BRDF values: header of three int32, then R, G, B as float64."""
    raw = np.fromfile(path, dtype="<i4", count=3)
    assert tuple(raw) == (90, 90, 180)
    data = np.fromfile(path, dtype="<f8", offset=12)
    assert data.size == 3 * 90 * 90 * 180
    return data.reshape(3, 90, 90, 180) * np.array(MERL_SCALES)[:, None, None, None]


def merl_lookup(values, wi, wo):
    """f(wi, wo) per channel from MERL's half/difference angles (Rusinkiewicz 1998), written from the layout."""
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    theta_h, phi_h = np.arccos(np.clip(h[..., 2], -1, 1)), np.arctan2(h[..., 1], h[..., 0])
    c, s = np.cos(-phi_h), np.sin(-phi_h)  # wi turned by -phi_h about z, then by -theta_h about y
    x, y, z = c * wi[..., 0] - s * wi[..., 1], s * wi[..., 0] + c * wi[..., 1], wi[..., 2]
    c, s = np.cos(-theta_h), np.sin(-theta_h)
    x, z = c * x + s * z, -s * x + c * z
    theta_d, phi_d = np.arccos(np.clip(z, -1, 1)), np.arctan2(y, x)
    phi_d = np.where(phi_d < 0, phi_d + np.pi, phi_d)
    ih = np.clip((np.sqrt(theta_h / (np.pi / 2)) * 90).astype(int), 0, 89)
    idd = np.clip((theta_d / (np.pi / 2) * 90).astype(int), 0, 89)
    ip = np.clip((phi_d / np.pi * 180).astype(int), 0, 179)
    return np.moveaxis(values[:, ih, idd, ip], 0, -1)


def merl_albedo(values, theta_i, n=240):
    """int f cos dwo = pi <f> over (sin^2 theta_o, phi_o) uniform, midpoint nodes."""
    u = (np.arange(n) + 0.5) / n
    phi = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi
    sin_o = np.sqrt(u)[:, None]
    wo = np.stack(np.broadcast_arrays(sin_o * np.cos(phi), sin_o * np.sin(phi), np.sqrt(1 - u)[:, None]), -1)
    wi = np.broadcast_to([np.sin(theta_i), 0.0, np.cos(theta_i)], wo.shape)
    return np.pi * merl_lookup(values, wi, wo).reshape(-1, 3).mean(axis=0)


def isotropic_table(rays: int):
    """The rough surface on rings of incidence 10 deg wide, isotropic: what MERL's format holds."""
    return run(
        {
            "surface": ROUGH | {"resolution": 128},
            "incident": {"scheme": "uniform", "resolution": [9, 1]},
            "receiver": {"scheme": "uniform", "resolution": [16, 32]},
            "simulation": {"rays_per_cell": rays},
            "effects": {"symmetry": "isotropic"},
        }
    )


def test_merl_through_its_own_reader_keeps_the_albedo(tmp_path, figure):
    """An isotropic table (rings of 10 deg): the albedo the MERL file integrates to at 15-55 deg, within 3%."""
    table = isotropic_table(40_000)
    done = export(table, tmp_path / "t.binary", "merl")
    values = read_merl(done.path)
    rows = []
    for theta in (15, 25, 35, 45, 55):
        cell = int(table.incident.cell_of(np.array([np.sin(np.radians(theta)), 0, np.cos(np.radians(theta))])))
        merl, own = merl_albedo(values, np.radians(theta)), table.albedo()[cell, 0]
        rows.append((theta, merl[1], own))
        np.testing.assert_allclose(merl, own, rtol=0.03)
    figure("MERL albedo", ", ".join(f"{t} deg: {a:.4f} / table {b:.4f}" for t, a, b in rows))


def test_merl_takes_an_isotropic_full_table_averaged_and_refuses_brushed_grooves(tmp_path, capsys):
    iso = run({"surface": ROUGH, "incident": {"resolution": 4}, "receiver": {"resolution": 8}})
    done = export(iso, tmp_path / "iso.binary", "merl")
    assert any("averaged over 32 azimuths" in note for note in done.notes)
    brushed = run(
        {
            "surface": {"generator": "brushed", "resolution": 128, "alpha": 0.4},
            "incident": {"resolution": 4},
            "receiver": {"resolution": 8},
            "simulation": {"rays_per_cell": 20_000},
        }
    )
    with pytest.raises(GonioError, match=r"merl holds isotropic BRDFs; this table's surface \(brushed"):
        export(brushed, tmp_path / "b.binary", "merl")
    saved = brushed.save(tmp_path / "b.h5")
    assert main(["export", str(saved), "--format", "merl", "-o", str(tmp_path / "b.binary")]) == 2
    err = capsys.readouterr().err.strip()
    assert "anisotropic" in err
    assert len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.h5", "iso.binary"]


def test_merl_refuses_a_measured_surface_whose_table_is_not_isotropic(tmp_path):
    """A height file holds no declared process: the table turned 90 deg must agree with itself, and grooves do not."""
    np.save(tmp_path / "h.npy", Heightfield.brushed(resolution=128, alpha=0.4, seed=2).height)
    table = run(
        {
            "surface": {"generator": "file", "path": str(tmp_path / "h.npy")},
            "incident": {"resolution": 4},
            "receiver": {"resolution": 8},
            "simulation": {"rays_per_cell": 20_000},
        }
    )
    with pytest.raises(GonioError, match=r"this table is anisotropic: turned 90 deg it differs by chi2/dof \d+"):
        export(table, tmp_path / "b.binary", "merl")
    assert not (tmp_path / "b.binary").exists()


# -- reading them back -----------------------------------------------------------------------------


def test_a_klems_xml_reads_back_as_the_table_and_compares_as_one(klems_table, tmp_path, capsys):
    path = export(klems_table, tmp_path / "t.xml", "klems").path
    back = gonio.foreign.from_klems_xml(path)
    assert back.incident.same_as(klems_table.incident)
    np.testing.assert_allclose(back.brdf, klems_table.brdf, rtol=1e-6)
    assert np.all(np.isnan(back.stderr))
    table = klems_table.save(tmp_path / "t.h5")
    assert main(["compare", str(table), "--table", str(path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["relative_l2"] < 1e-6
    assert result["chi2_per_dof"] < 1e-6


def test_merl_reads_back_onto_the_cells_it_came_from(tmp_path, figure):
    """Written and read back onto the isotropic table's own cells: the albedo within 3%.

    The lobe is sampled twice by nearest cell (table -> MERL's samples -> cells), which blurs it: reported.
    """
    table = isotropic_table(20_000)
    path = export(table, tmp_path / "t.binary", "merl").path
    back = gonio.foreign.from_merl(path, table.incident, table.outgoing, "isotropic")
    rings = slice(1, 6)  # 10-60 deg
    np.testing.assert_allclose(back.albedo()[rings, 1], table.albedo()[rings, 0], rtol=0.03)
    P = table.outgoing.projected_solid_angle
    lobe = np.sqrt(((back.brdf[rings, :, 1] - table.brdf[rings, :, 0]) ** 2) @ P / (table.brdf[rings, :, 0] ** 2 @ P))
    figure("MERL round trip", "relative L2 of the lobe at 15-55 deg: " + ", ".join(f"{x:.3f}" for x in lobe))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"not xml at all <", "is not a BSDF XML file"),
        (b"<WindowElement><IncidentDataStructure>TensorTree3</IncidentDataStructure></WindowElement>", "tensor trees"),
        (b"<WindowElement><IncidentDataStructure>Columns</IncidentDataStructure></WindowElement>", "angle basis"),
    ],
)
def test_foreign_xml_is_refused_in_one_line(tmp_path, klems_table, capsys, content, message):
    table = klems_table.save(tmp_path / "t.h5")
    (tmp_path / "b.xml").write_bytes(content)
    assert main(["compare", str(table), "--table", str(tmp_path / "b.xml")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1


def test_truncated_xml_and_merl_files_are_refused_in_one_line(tmp_path, klems_table, capsys):
    table = klems_table.save(tmp_path / "t.h5")
    text = export(klems_table, tmp_path / "t.xml", "klems").path.read_text()
    cut = text[: text.index("</ScatteringData>") - 2000] + text[text.index("</ScatteringData>") :]
    (tmp_path / "cut.xml").write_text(cut)
    merl = export(klems_table, tmp_path / "t.binary", "merl").path.read_bytes()
    (tmp_path / "cut.binary").write_bytes(merl[:-8])
    (tmp_path / "head.binary").write_bytes(np.array([90, 90, 360], "<i4").tobytes() + merl[12:])
    for name, message in (
        ("cut.xml", "values; LBNL/Klems Full needs 145 x 145"),
        ("cut.binary", "MERL holds 3 x 1458000 float64"),
        ("head.binary", "is not a MERL file"),
    ):
        assert main(["compare", str(table), "--table", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err, err
        assert len(err.splitlines()) == 1


def test_the_side_on_the_command_line_and_in_reading(klems_table, tmp_path, capsys):
    """--side exterior writes WINDOW's front; read back by side, the other side is refused naming the one there."""
    table = klems_table.save(tmp_path / "k.h5")
    out = tmp_path / "outside.xml"
    assert main(["export", str(table), "--format", "klems", "-o", str(out), "--side", "exterior"]) == 0
    assert "'Reflection Front': the surface seen from -z" in capsys.readouterr().out
    assert "Reflection Back" not in out.read_text()
    np.testing.assert_allclose(gonio.foreign.from_klems_xml(out).brdf, klems_table.brdf, rtol=1e-6)
    with pytest.raises(GonioError, match=r"no luminous .* 'Reflection Back' block .* it has 'Reflection Front'"):
        gonio.foreign.from_klems_xml(out, side="interior")
    assert main(["export", str(table), "--format", "rgl", "-o", str(tmp_path / "x.bsdf"), "--side", "exterior"]) == 2
    err = capsys.readouterr().err.strip()
    assert "applies to the klems format" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "x.bsdf").exists()
