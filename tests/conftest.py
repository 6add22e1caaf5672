import os

import numpy as np
import pytest

import gonio
from gonio.compare import project
from gonio.table import BRDFTable

_FIGURES: list[tuple[str, str]] = []


def record(name: str, text: str) -> None:
    """Record a number the running test measured; all of them are printed after the run.

    The assertions say what must hold; the figures say by how much it held in this run.
    """
    test = os.environ.get("PYTEST_CURRENT_TEST", "?").split("::")[-1].removesuffix(" (call)")
    _FIGURES.append((test, f"{name}: {text}"))


@pytest.fixture
def figure():
    """:func:`record`, for a test to ask for by name."""
    return record


def pytest_terminal_summary(terminalreporter):
    if _FIGURES:
        terminalreporter.section("measured figures")
        for test, line in _FIGURES:
            terminalreporter.write_line(f"{test}  {line}")


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run in a fresh temporary directory."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def one_line_error(capsys, code, expected_code=2):
    """The command failed with ``expected_code`` and one line on stderr, no traceback; that line."""
    _out, err = capsys.readouterr()
    assert code == expected_code
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def rough(effects: dict, rays: int, bounces: int) -> gonio.BRDFTable:
    """A small rough Gaussian surface (alpha 0.6) with ``effects``: for energy books, not for lobes."""
    return run(
        {
            "surface": {"generator": "gaussian", "resolution": 64, "correlation_length": 1 / 8, "alpha": 0.6},
            "incident": {"resolution": 3},
            "receiver": {"resolution": 8},
            "simulation": {"rays_per_cell": rays, "max_bounces": bounces},
            "effects": effects,
        }
    )


def run(raw: dict, **kwargs) -> gonio.BRDFTable:
    """Simulate a scene given as a nested dict (as parsed from TOML)."""
    return gonio.simulate(gonio.Scene.from_dict(raw), **kwargs)


def concentric(a, b):
    """Shirley & Chiu (1997) square -> disk map, written independently of gonio.binning."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    x, y = np.zeros_like(a), np.zeros_like(a)
    wide = np.abs(a) > np.abs(b)
    tall = ~wide & (b != 0)
    phi = np.pi / 4 * b[wide] / a[wide]
    x[wide], y[wide] = a[wide] * np.cos(phi), a[wide] * np.sin(phi)
    phi = np.pi / 2 - np.pi / 4 * a[tall] / b[tall]
    x[tall], y[tall] = b[tall] * np.cos(phi), b[tall] * np.sin(phi)
    return x, y


def shirley_chiu_cell_points(N: int, cell: int, m: int = 24):
    """Midpoint quadrature nodes (m x m) of a Shirley-Chiu cell, as unit directions.

    Each node carries equal projected solid angle, so a plain mean over the nodes is
    the projected-solid-angle average over the cell (DESIGN §3).
    """
    ib, ia = divmod(cell, N)
    u = (np.arange(m) + 0.5) / m
    A, B = np.meshgrid(-1 + (ia + u) * 2 / N, -1 + (ib + u) * 2 / N)
    x, y = concentric(A, B)
    return np.stack([x, y, np.sqrt(np.maximum(0, 1 - x**2 - y**2))], -1).reshape(-1, 3)


def synthetic_table(model, incident, outgoing, rays=200_000, noise=0.0, seed=0, k=None):
    """A table holding a model's cell averages (k x k nodes per cell, by default as gonio compare projects),
    with Gaussian noise of Poisson size if asked."""
    table = BRDFTable.empty(incident, outgoing, ["1"], 1, scene="")
    f = project(model, incident, outgoing, k, k)
    s = np.sqrt(f / (rays * outgoing.projected_solid_angle[None, :]))  # one-ray-per-bin Poisson scale
    rng = np.random.default_rng(seed)
    table.brdf[..., 0] = f + noise * s * rng.standard_normal(f.shape)
    table.stderr[..., 0] = s
    table.stats["rays"][:] = rays
    table.stats["done"][:] = True
    table.energy["reflected"][:, 0] = table.albedo()[:, 0]
    table.energy["trapped"][:, 0] = 1 - table.energy["reflected"][:, 0]
    table.complete = True
    return table
