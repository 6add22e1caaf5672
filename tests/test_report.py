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

from .conftest import one_line_error, run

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


def test_an_incomplete_table_says_which_cells_are_missing(table, tmp_path):
    t = BRDFTable.load(table)
    t.stats["done"][[1, 5]] = False
    t.complete = False
    partial = t.save(tmp_path / "p.h5")
    assert main(["report", str(partial), "-o", str(tmp_path / "p.html")]) == 0
    _, page = read(tmp_path / "p.html")
    assert page.ids["missing"].strip() == "Incident cells not in the table: 1, 5."


def test_bad_input_is_one_line(table, tmp_path, capsys):
    (tmp_path / "foreign.h5").write_bytes(b"not an hdf5 file at all")
    one_line_error(capsys, main(["report", str(tmp_path / "foreign.h5")]))
    (tmp_path / "out").mkdir()
    err = one_line_error(capsys, main(["report", str(table), "-o", str(tmp_path / "out")]))
    assert "is a directory" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign.h5", "out"]


def test_simulate_writes_the_report_beside_the_table(tmp_path, capsys):
    from .test_cli import small_scene

    scene = small_scene(tmp_path / "s.toml", rays=500)
    assert main(["simulate", str(scene), "-o", str(tmp_path / "t.h5"), "--quiet", "--report"]) == 0
    _, page = read(tmp_path / "t.html")
    assert len(page.sources) >= 2
