"""gonio report: one self-contained HTML page, well formed, its figures whole, nothing fetched, the table's numbers."""

import base64
import io
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from PIL import Image

from gonio import BRDFTable
from gonio.cli import main

from .conftest import one_line_error, run, shirley_chiu_cell_points

VOID = {"meta", "img", "br", "hr", "link", "input"}


class Page(HTMLParser):
    """Checks nesting as it reads; keeps every image source, every link, and the text of elements with an id."""

    def __init__(self):
        super().__init__()
        self.open, self.sources, self.links, self.ids, self._capture = [], [], [], {}, None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.sources.append(attrs["src"])
        self.links += [attrs[key] for key in ("href", "src") if key in attrs and tag != "img"]
        if tag in VOID:
            return
        self.open.append(tag)
        if "id" in attrs:
            self._capture = (attrs["id"], len(self.open))
            self.ids[attrs["id"]] = ""

    def handle_endtag(self, tag):
        assert self.open
        assert self.open[-1] == tag, (tag, self.open[-3:])
        if self._capture is not None and self._capture[1] == len(self.open):
            self._capture = None
        self.open.pop()

    def handle_data(self, data):
        if self._capture is not None:
            self.ids[self._capture[0]] += data


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "t.h5"
    t = run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 0.125, "alpha": 0.3},
            "incident": {"resolution": 4},
            "receiver": {"resolution": 12},
            "simulation": {"rays_per_cell": 4000},
        }
    )
    t.save(path)
    return path


def read(path) -> tuple[str, Page]:
    text = path.read_text()
    page = Page()
    page.feed(text)
    page.close()
    assert page.open == []  # every element closed
    return text, page


def test_the_page_is_whole_loads_nothing_and_says_the_tables_numbers(table, capsys):
    assert main(["report", str(table), "-o", str(table.with_suffix(".html"))]) == 0
    assert "wrote" in capsys.readouterr().out
    text, page = read(table.with_suffix(".html"))
    assert text.startswith("<!DOCTYPE html>")
    assert len(page.sources) >= 2
    for source in page.sources:  # every figure decodes, and is embedded
        assert source.startswith("data:image/png;base64,")
        Image.open(io.BytesIO(base64.b64decode(source.split(",", 1)[1]))).verify()
    assert page.links == []
    assert not re.search(r"(https?:)?//[a-z]", text.split("<body>", 1)[1].split("data:image")[0])
    t = BRDFTable.load(table)
    assert float(page.ids["seconds"]) == pytest.approx(t.stats["seconds"].sum(), abs=0.006)
    assert page.ids["max-mc"] == f"{np.nanmax(t.relative_error()[:, 0]):.2%}"
    assert f"{t.incident.n} x {t.outgoing.n} cells" in text
    assert "alpha (Beckmann)" in text  # the surface, rebuilt from the scene and measured
    assert "masking G1" in text


def test_with_a_model_the_page_compares(table, tmp_path):
    out = tmp_path / "m.html"
    assert main(["report", str(table), "--model", "beckmann", "--alpha", "0.3", "-o", str(out)]) == 0
    text, _ = read(out)
    assert "Against the model" in text
    assert "chi2/dof" in text


def test_an_incomplete_table_says_which_cells_are_missing(table, tmp_path, capsys):
    t = BRDFTable.load(table)
    t.stats["done"][[1, 5]] = False
    t.complete = False
    partial = t.save(tmp_path / "p.h5")
    assert main(["report", str(partial), "-o", str(tmp_path / "p.html")]) == 0
    _, page = read(tmp_path / "p.html")
    assert page.ids["missing"].strip() == "Incident cells not in the table: 1, 5."
    theta, phi = np.degrees(t.incident.theta_center), np.degrees(t.incident.phi_center)
    asked = [f"{theta[k]},{phi[k]}" for k in (2, 0, 2)]  # the lobes of these cells, once each, in this order
    out = tmp_path / "i.html"
    assert main(["report", str(partial), "-o", str(out), *(a for d in asked for a in ("--incident", d))]) == 0
    assert re.findall(r"<h3>Incident cell (\d+):", out.read_text()) == ["2", "0"]
    args = ["report", str(partial), "-o", str(tmp_path / "j.html"), "--incident", f"{theta[5]},{phi[5]}"]
    assert "cell 5 is not in the table" in one_line_error(capsys, main(args))


def test_bad_input_is_one_line(table, tmp_path, capsys):
    (tmp_path / "foreign.h5").write_bytes(b"not an hdf5 file at all")
    one_line_error(capsys, main(["report", str(tmp_path / "foreign.h5")]))
    (tmp_path / "out").mkdir()
    err = one_line_error(capsys, main(["report", str(table), "-o", str(tmp_path / "out")]))
    assert "is a directory" in err
    err = one_line_error(capsys, main(["report", str(table), "-o", str(table), "--overwrite"]))
    assert "is the table it is made from" in err
    err = one_line_error(capsys, main(["report", str(table), "-o", str(tmp_path / "foreign.h5" / "r.html")]))
    assert "is a file, not a directory" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign.h5", "out"]
    assert BRDFTable.load(table).complete  # the table is untouched


def test_simulate_writes_the_report_beside_the_table(tmp_path, capsys):
    from .test_cli import small_scene

    scene = small_scene(tmp_path / "s.toml", rays=500)
    assert main(["simulate", str(scene), "-o", str(tmp_path / "t.h5"), "--quiet", "--report"]) == 0
    _, page = read(tmp_path / "t.html")
    assert len(page.sources) >= 2
    # a table named like a page keeps its name; its page goes beside it
    assert main(["simulate", str(scene), "-o", str(tmp_path / "u.html"), "--quiet", "--report"]) == 0
    assert BRDFTable.load(tmp_path / "u.html").complete
    read(tmp_path / "u.html.html")


def test_against_another_table_of_other_ray_seeds_chi2_is_near_one(table, tmp_path, capsys):
    """Two tables of the same surface, independent rays: they differ by their Monte Carlo noise alone."""
    t = BRDFTable.load(table)
    other = run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 0.125, "alpha": 0.3},
            "incident": {"resolution": 4},
            "receiver": {"resolution": 12},
            "simulation": {"rays_per_cell": 4000, "seed": 1},
        }
    )
    other_path = other.save(tmp_path / "other.h5")
    out = tmp_path / "o.html"
    args = [str(table), "--table", str(other_path), "--error", "mc"]
    assert main(["report", *args, "-o", str(out)]) == 0
    text, page = read(out)
    assert "Against the other table" in text
    chi2 = float(page.ids["chi2"])
    assert 0.7 < chi2 < 1.4  # independent rays: a chi-square of its degrees of freedom
    capsys.readouterr()
    assert main(["compare", *args, "--json"]) == 0  # the page says what compare says
    import json

    said = json.loads(capsys.readouterr().out)
    assert page.ids["chi2"] == f"{said['chi2_per_dof']:.4g}"
    assert page.ids["relative-l2"] == f"{said['relative_l2']:.4g}"
    figure = tmp_path / "o.png"  # the figure of a table against a table (slices have no model curve)
    assert main(["compare", *args, "-o", str(figure)]) == 0
    Image.open(figure).verify()
    assert t.incident.n == other.incident.n


def sweep_tables(directory, alphas=(0.1, 0.2, 0.4)):
    paths = []
    for alpha in alphas:
        t = run(
            {
                "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 0.125, "alpha": alpha},
                "incident": {"resolution": 8},  # cells narrow enough not to widen the lobe by much (~12% at 0.1)
                "receiver": {"resolution": 32},
                "simulation": {"rays_per_cell": 3000},
            }
        )
        paths.append(t.save(directory / f"s_surface.alpha={alpha}.h5"))
    return paths


def test_a_sweep_page_follows_the_swept_key(tmp_path, capsys):
    from gonio.compare import lobe_moments

    paths = sweep_tables(tmp_path)
    assert main(["report", *map(str, paths)]) == 0
    out = tmp_path / "s_sweep.html"  # beside the tables, named by their common stem
    assert f"wrote {out}" in capsys.readouterr().out
    text, page = read(out)
    assert page.ids["swept"] == "surface.alpha"
    assert len(page.sources) == 6
    for source in page.sources:
        Image.open(io.BytesIO(base64.b64decode(source.split(",", 1)[1]))).verify()
    assert page.links == []
    widths = []
    for path in paths:
        t = BRDFTable.load(path)
        albedo = t.albedo()[:, 0]
        assert f"{albedo.min():.4f} - {albedo.max():.4f}" in text
        alpha_u, alpha_v, _ = lobe_moments(t)
        assert f"{alpha_u:.3f} x {alpha_v:.3f}" in text
        widths.append(alpha_u * alpha_v)
    # Near normal incidence the lobe is the distribution of facet slopes (alpha^2 / 2 per axis), widened by the
    # incident cell: a ray from wi reflects to wo_xy ~ 2 m_xy - wi_xy, so the half vector taken from the cell's
    # centre strays from m by (wi_c - wi)_xy / 2, whose variance the cell's spread of directions gives.
    cell = int(np.argmax(t.incident.centers[:, 2]))
    wi = shirley_chiu_cell_points(8, cell)
    spread = np.var(wi[:, 0]) / 4 + np.var(wi[:, 1]) / 4  # both axes, per axis twice the slope variance
    expected = np.sqrt(np.array([mesh_alpha(BRDFTable.load(p)) for p in paths]) ** 2 + spread)
    assert np.allclose(np.sqrt(widths), expected, rtol=0.05), (np.sqrt(widths), expected)


def mesh_alpha(table) -> float:
    """sqrt(alpha_x alpha_y) of the facets the rays met, alpha^2 = 2 var(slope); grid triangles have equal area."""
    from gonio import Scene
    from gonio.mesh import build_tile

    n = build_tile(Scene.from_toml_text(table.scene).heightfield()).planes[:, :3]
    return float(np.sqrt(2 * np.sqrt(np.var(n[:, 0] / n[:, 2]) * np.var(n[:, 1] / n[:, 2]))))


def test_sweep_report_and_its_bad_input(in_tmp, capsys):
    from .test_cli import small_scene

    small_scene(in_tmp / "s.toml", rays=300)
    (in_tmp / "out").mkdir()
    args = ["sweep", "s.toml", "--vary", "simulation.max_bounces=1,3", "-o", "out", "--quiet", "--report"]
    assert main(args) == 0
    _, page = read(in_tmp / "out" / "s_sweep.html")
    assert page.ids["swept"] == "simulation.max_bounces"
    tables = sorted(str(p) for p in (in_tmp / "out").glob("*.h5"))
    capsys.readouterr()
    err = one_line_error(capsys, main(["report", *tables, "--model", "ggx"]))
    assert "--model" in err
    t = BRDFTable.load(tables[0])
    t.stats["done"][:] = False
    t.complete = False
    empty = t.save(in_tmp / "empty.h5")
    err = one_line_error(capsys, main(["report", tables[1], str(empty), "-o", "e.html"]))
    assert "no finished incident cell" in err
    (in_tmp / "foreign.h5").write_bytes(b"\x89HDF\r\n")
    one_line_error(capsys, main(["report", tables[1], "foreign.h5", "-o", "f.html"]))
    assert sorted(p.name for p in in_tmp.glob("*.html")) == []


def test_the_sweep_axis_is_a_numeric_key_when_lines_join_points():
    from gonio.sweep_report import sweep_axis

    grid = {"simulation.max_bounces": [1, 4, 1, 4], "surface.alpha": [0.2, 0.2, 0.4, 0.4]}
    x, label, _, lines = sweep_axis(grid, 4)  # floats before counts; the other key makes the lines
    assert label == "surface.alpha"
    assert list(x) == [0.2, 0.2, 0.4, 0.4]
    assert [(name, list(m)) for name, m in lines] == [
        ("simulation.max_bounces = 1", [0, 2]),
        ("simulation.max_bounces = 4", [1, 3]),
    ]
    unrelated = {"effects.fresnel": ["conductor", "dielectric"], "simulation.max_bounces": [1, 8]}
    x, label, labels, lines = sweep_axis(unrelated, 2)  # no line would join two points
    assert label == "sweep point"
    assert list(x) == [1.0, 2.0]
    assert labels == ["point 1", "point 2"]  # too long for a legend: the table below has them
