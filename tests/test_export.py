"""Export to the formats renderers and lighting tools read, judged by their own readers."""

import dataclasses

import numpy as np
import pytest

from gonio import GonioError, export
from gonio.cli import main

from .conftest import run

bsdf = pytest.importorskip("pyradiance.bsdf")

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


def _query(sd, wi_deg, wo_deg):
    """Radiance's value (CIE Y) at gonio's (theta, phi) pairs: its library reads a WINDOW front at -z."""
    (ti, pi), (to, po) = wi_deg, wo_deg
    return bsdf.query(sd, 180.0 - ti, pi, 180.0 - to, po)[1]


def test_radiance_reads_the_klems_xml_back_at_every_pair(klems_table, tmp_path, figure):
    """All 145 x 145 pairs at the cell centres: Radiance's value is the table's, to 1e-3."""
    path = export(klems_table, tmp_path / "t.xml", "klems")
    sd = bsdf.load_file(str(path))
    k = klems_table.incident
    theta, phi = np.degrees(k.theta_center), np.degrees(k.phi_center)
    values = np.array([[_query(sd, (theta[i], phi[i]), (theta[o], phi[o])) for o in range(k.n)] for i in range(k.n)])
    table = klems_table.brdf[..., 0]
    assert np.count_nonzero(table) > 0.5 * table.size  # a rough surface reaches most pairs
    worst = np.max(np.abs(values - table) / np.maximum(np.abs(table), 1e-12 * np.abs(table).max()))
    # directional albedo, Radiance's own integral over its cells
    cells = [0, 5, 40, 100, 140]
    radiance = [bsdf.direct_hemi(sd, 180.0 - theta[i], phi[i], bsdf.SAMPLE_R | bsdf.SAMPLE_SP) for i in cells]
    albedo = klems_table.albedo()[cells, 0]
    figure(
        "Radiance reads the Klems XML",
        f"worst relative difference over 145 x 145 pairs {worst:.1e}; directional albedo Radiance / table at theta "
        + ", ".join(f"{theta[i]:g}: {r:.5f} / {a:.5f}" for i, r, a in zip(cells, radiance, albedo, strict=True)),
    )
    assert worst <= 1e-3
    np.testing.assert_allclose(radiance, albedo, rtol=1e-3)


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
    sd = bsdf.load_file(str(export(t, tmp_path / "m.xml", "klems")))
    k = t.incident
    theta, phi = np.degrees(k.theta_center), np.degrees(k.phi_center)
    for i in (0, 3, 12, 30, 40):
        mirror = (theta[i], (phi[i] + 180.0) % 360.0)
        P = k.projected_solid_angle[int(k.cell_of(k.centers[i] * [-1, -1, 1]))]
        assert _query(sd, (theta[i], phi[i]), mirror) == pytest.approx(1 / P, rel=1e-3)
        assert _query(sd, (theta[i], phi[i]), (theta[i], phi[i])) == (0.0 if i else pytest.approx(1 / P, rel=1e-3))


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
    """Written once; an existing output, a directory, a missing directory: one line, exit 2, nothing written."""
    table = klems_table.save(tmp_path / "k.h5")
    out = tmp_path / "k.xml"
    assert main(["export", str(table), "--format", "klems", "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    first = out.read_bytes()
    for target, message in (
        (out, "exists; pass --overwrite"),
        (tmp_path, "is a directory"),
        (tmp_path / "no" / "k.xml", "cannot write"),
    ):
        assert main(["export", str(table), "--format", "klems", "-o", str(target)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err
        assert len(err.splitlines()) == 1
    assert out.read_bytes() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.h5", "k.xml"]
    assert main(["export", str(table), "--format", "klems", "-o", str(out), "--overwrite"]) == 0
