"""gonio plot | compare | fit: exact projection through files, fitting, figures, bad input."""

import json

import numpy as np
import pytest

from gonio import models as m
from gonio.binning import ShirleyChiu
from gonio.cli import main

from .conftest import one_line_error, synthetic_table


@pytest.fixture
def beckmann_file(in_tmp):
    """A table holding Beckmann(0.3)'s cell averages on gonio's fixed grid (compare with --grid 48 to match)."""
    table = synthetic_table(m.MicrofacetBRDF(m.Beckmann(0.3)), ShirleyChiu(4), ShirleyChiu(12))
    table.save(in_tmp / "b.h5")
    return in_tmp / "b.h5"


def test_compare_a_table_with_its_own_model_gives_zero(beckmann_file, capsys):
    args = ["compare", str(beckmann_file), "--model", "beckmann", "--alpha", "0.3", "--json", "--grid", "48"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["relative_l2"] < 1e-14
    assert report["chi2"] < 1e-20
    assert report["model"]["distribution"]["alpha_x"] == 0.3
    assert len(report["incident"]) == 16
    assert main(["compare", str(beckmann_file), "--model", "beckmann", "--alpha", "0.3"]) == 0
    text = capsys.readouterr().out
    assert "relative L2 error" in text
    assert "chi2/dof" in text
    assert "estimated quadrature error" in text  # converged by default, and says how well


def test_compare_lambert_projection_is_exact(in_tmp, capsys, figure):
    table = synthetic_table(m.Lambert(0.6), ShirleyChiu(3), ShirleyChiu(8))
    table.save(in_tmp / "l.h5")
    assert main(["compare", "l.h5", "--model", "lambert", "--albedo", "0.6", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    figure(
        "Lambert projected, then compared",
        f"relative L2 {report['relative_l2']:.1e}, max albedo difference {report['max_albedo_difference']:.1e}",
    )
    assert report["relative_l2"] < 1e-14
    assert report["max_albedo_difference"] < 1e-14


def test_fit_recovers_alpha_and_writes_a_figure(beckmann_file, capsys):
    args = ["fit", str(beckmann_file), "--model", "beckmann", "--json", "-o", "fit.png", "--incident", "40,10"]
    args += ["--grid", "24"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["params"]["alpha"] == pytest.approx(0.3, rel=1e-2)  # a coarser quadrature than the table's
    assert report["residual"] < 0.02
    assert (beckmann_file.parent / "fit.png").stat().st_size > 10_000


def test_angles_on_the_command_line_are_degrees(beckmann_file, capsys):
    args = ["compare", str(beckmann_file), "--model", "ggx-aniso", "--alpha-x", "0.2", "--rotation", "30", "--json"]
    args += ["--grid", "12"]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["model"]["distribution"]["rotation"] == pytest.approx(np.radians(30))
    args = ["fit", str(beckmann_file), "--model", "ggx", "--anisotropic"]
    args += ["--alpha-x", "0.2", "--alpha-y", "0.25", "--rotation", "10", "--theta-max", "75", "--grid", "12"]
    assert main(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("ggx-aniso: alpha_x = ")
    assert "rotation = " in first
    assert first.endswith("deg")


def test_fit_holds_fixed_parameters_and_starts_the_others(beckmann_file, capsys):
    args = ["fit", str(beckmann_file), "--model", "ward", "--alpha", "0.25", "--rho-d", "0", "--fix", "rho_d", "--json"]
    args += ["--grid", "12"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["params"]["rho_d"] == 0
    assert set(report["stderr"]) == {"alpha", "rho_s"}  # alpha was only a start value
    assert main(["fit", str(beckmann_file), "--model", "ward", "--fix", "sigma"]) == 2
    assert "--fix sigma: ward takes alpha, rho_s, rho_d" in capsys.readouterr().err


def test_chi_square_weighted_fit_of_a_noisy_table(in_tmp, capsys):
    table = synthetic_table(m.MicrofacetBRDF(m.GGX(0.25)), ShirleyChiu(4), ShirleyChiu(12), rays=50_000, noise=1.0)
    table.save(in_tmp / "n.h5")
    args = ["fit", "n.h5", "--model", "ggx", "--weight", "stderr", "--json"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["weight"] == "stderr"
    assert report["params"]["alpha"] == pytest.approx(0.25, abs=5 * report["stderr"]["alpha"] + 1e-3)
    assert 0.8 < report["chi2_per_dof"] < 1.3  # the same nodes as the table: only its noise is left


def test_plot_table_alone_and_with_a_model(beckmann_file, capsys):
    assert main(["plot", str(beckmann_file), "--incident", "30,0", "-o", "a.png"]) == 0
    assert main(["plot", str(beckmann_file), "-o", "b.svg", "--model", "ggx", "--alpha", "0.3", "--grid", "12"]) == 0
    assert (beckmann_file.parent / "a.png").exists()
    assert (beckmann_file.parent / "b.svg").exists()
    assert not list(beckmann_file.parent.glob("*.partial*"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["compare", "b.h5"], "compare needs --model"),
        (["compare", "b.h5", "--model", "beckmann", "--ks", "2"], "has no parameter ks: it takes alpha"),
        (["compare", "b.h5", "--model", "torrance"], "invalid choice"),
        (["fit", "b.h5", "--model", "phong", "--anisotropic"], "--anisotropic applies to"),
        (["plot", "b.h5", "-o", "x.png", "--alpha", "0.2"], "model parameters need --model"),
        (["plot", "b.h5", "-o", "x.bmp"], "must end in .png, .pdf, .svg"),
        (["plot", "b.h5", "-o", "nowhere/x.png"], "does not exist"),
        (["compare", "b.h5", "--model", "lambert", "--theta-max", "1"], "leaves no cell"),
        (["compare", "missing.h5", "--model", "lambert"], "missing.h5"),
        (["compare", "b.h5", "--model", "beckmann", "--alpha", "-1"], "alpha_x = -1.0: must be a positive number"),
        (["plot", "empty.h5", "-o", "x.png"], "no finished incident cell"),
    ],
    ids=lambda v: v[1] if isinstance(v, list) else None,
)
def test_bad_input_is_one_line_exit_2(beckmann_file, capsys, args, message):
    empty = synthetic_table(m.Lambert(0.5), ShirleyChiu(2), ShirleyChiu(4))
    empty.stats["done"][:] = False
    empty.save(beckmann_file.parent / "empty.h5")
    err = one_line_error(capsys, main(args))
    assert message in err
    assert not list(beckmann_file.parent.glob("x.*"))
