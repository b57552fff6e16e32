"""End-to-end tests of ``formationkit shape fit | show``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from formationkit.cli.shape import shape_app
from formationkit.shapes.efd import EFD
from formationkit.shapes.implicit import ImplicitPolynomial
from test_contour_io import OPEN_SVG, SVG

THESIS = EFD([10, 20], [7, 0.5], [3, 0], [1, 0.2], [7, 1])
PNG = b"\x89PNG\r\n\x1a\n"

app = typer.Typer()
app.add_typer(shape_app, name="shape")
runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


@pytest.fixture
def thesis_csv(tmp_path):
    P = THESIS.points(2 * np.pi * np.arange(50) / 50)
    f = tmp_path / "contour.csv"
    np.savetxt(f, P, delimiter=",", header="x,y", comments="")
    return f, P


def test_fit_csv_uniform_writes_documented_format(tmp_path, thesis_csv):
    f, P = thesis_csv
    out = tmp_path / "shape.json"
    r = invoke("shape", "fit", f, "--harmonics", 2, "--method", "uniform", "-o", out)
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert set(doc) == {"efd", "implicit"}
    e = doc["efd"]
    assert set(e) == {"center", "A", "B", "C", "D", "method", "n_harmonics", "reconstruction_error"}
    np.testing.assert_allclose(e["center"], [10, 20], atol=1e-10)
    np.testing.assert_allclose(e["A"], [7, 0.5], atol=1e-10)
    assert e["method"] == "uniform" and e["n_harmonics"] == 2 and e["reconstruction_error"] < 1e-10
    imp = doc["implicit"]
    assert imp["degree"] == 4 and all(set(t) == {"i", "j", "coefficient"} for t in imp["terms"])
    # usable without formationkit: evaluate the world monomials on the input points
    x, y = P.T
    H = sum(t["coefficient"] * x ** t["i"] * y ** t["j"] for t in imp["terms"])
    assert np.abs(H).max() < 1e-8
    assert sum(t["coefficient"] * 10 ** t["i"] * 20 ** t["j"] for t in imp["terms"]) < 0


def test_fit_npy_arclength_and_show(tmp_path, thesis_csv):
    _, P = thesis_csv
    f = tmp_path / "c.npy"
    np.save(f, P[::-1])  # clockwise: normalized to counter-clockwise
    out = tmp_path / "s.json"
    assert invoke("shape", "fit", f, "--harmonics", 4, "--method", "arclength", "-o", out).exit_code == 0
    e = EFD.from_dict(json.loads(out.read_text())["efd"])
    assert e.method.value == "arclength" and e.is_counter_clockwise
    png = tmp_path / "fig" / "s.png"
    r = invoke("shape", "show", out, "-o", png, "--points", f)
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == PNG
    assert [p.name for p in png.parent.iterdir()] == ["s.png"]


def test_fit_svg_and_max_error(tmp_path):
    f = tmp_path / "d.svg"
    f.write_text(SVG)
    out = tmp_path / "s.json"
    r = invoke("shape", "fit", f, "--harmonics", 6, "-o", out)
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert doc["implicit"]["degree"] == 12
    r = invoke("shape", "fit", f, "--max-error", 2.0, "-o", out, "--overwrite")  # issue 13: replace when asked
    assert r.exit_code == 0
    assert json.loads(out.read_text())["efd"]["reconstruction_error"] <= 2.0


def test_fit_3d_points(tmp_path):
    from formationkit.shapes.efd import PlanarEFD3D

    R = np.array([[1, 0, 0], [0, np.cos(0.4), -np.sin(0.4)], [0, np.sin(0.4), np.cos(0.4)]])
    P3 = PlanarEFD3D(THESIS, R, [0, 0, 5]).points(2 * np.pi * np.arange(40) / 40)
    f = tmp_path / "c3.csv"
    np.savetxt(f, P3, delimiter=",")
    out = tmp_path / "s3.json"
    assert invoke("shape", "fit", f, "--harmonics", 2, "--method", "uniform", "-o", out).exit_code == 0
    doc = json.loads(out.read_text())
    assert len(doc["efd"]["center"]) == 3 and {"E", "F"} <= set(doc["efd"])
    x, y, z = P3.T
    H = sum(t["coefficient"] * x ** t["i"] * y ** t["j"] * z ** t["k"] for t in doc["implicit"]["terms"])
    assert np.abs(H).max() < 1e-7
    assert invoke("shape", "show", out, "-o", tmp_path / "s3.png").exit_code == 0


@pytest.mark.parametrize(
    "name, content, args, match",
    [
        ("few.csv", "0,0\n1,0\n1,1\n0,1\n", ["--harmonics", "4"], "2\\*n_h \\+ 1 = 9"),
        ("nan.csv", "0,0\n1,0\nnan,1\n0,1\n0.5,0.5\n", ["--harmonics", "1"], "NaN"),
        ("bow.csv", "0,0\n1,1\n1,0\n0,1\n", ["--harmonics", "1"], "intersects itself"),
        ("open.svg", OPEN_SVG, ["--harmonics", "1"], "no closed path"),
        ("ok.csv", "0,0\n1,0\n1,1\n0,1\n", ["--harmonics", "0"], "--harmonics = 0"),
    ],
)
def test_fit_bad_input_exit_2_no_output(tmp_path, name, content, args, match):
    f = tmp_path / name
    f.write_text(content)
    out = tmp_path / "out" / "shape.json"
    r = invoke("shape", "fit", f, *args, "-o", out)
    assert r.exit_code == 2
    assert "error:" in r.output and match.replace("\\", "") in r.output.replace("\n", " ")
    assert not out.exists()
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_open_csv_contour(tmp_path):
    d = np.linspace(0, 1.5 * np.pi, 30)
    f = tmp_path / "arc.csv"
    np.savetxt(f, np.stack([np.cos(d), np.sin(d)], 1), delimiter=",")
    r = invoke("shape", "fit", f, "--harmonics", 2, "-o", tmp_path / "s.json")
    assert r.exit_code == 2 and "looks open" in r.output and str(f) in r.output.replace("\n", "")
    assert not (tmp_path / "s.json").exists()


def test_show_bad_json(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    png = tmp_path / "x.png"
    r = invoke("shape", "show", bad, "-o", png)
    assert r.exit_code == 2 and "not valid JSON" in r.output and not png.exists()
    bad.write_text(json.dumps({"efd": {"center": [0, 0], "A": [1]}}))
    r = invoke("shape", "show", bad, "-o", png)
    assert r.exit_code == 2 and "lacks" in r.output and not png.exists()


def test_main_cli_has_shape_group():
    from formationkit.cli import app as main_app

    r = CliRunner().invoke(main_app, ["shape", "--help"])
    assert r.exit_code == 0 and "fit" in r.output and "show" in r.output


def test_terms_are_world_coordinates_for_thesis_shape(tmp_path, thesis_csv):
    f, P = thesis_csv
    out = tmp_path / "s.json"
    invoke("shape", "fit", f, "-n", 2, "--method", "uniform", "-o", out)
    imp = json.loads(out.read_text())["implicit"]
    H = ImplicitPolynomial.from_terms(imp["terms"], imp["degree"], center=(10, 20), scale=8)
    assert np.abs(H.value(*P.T)).max() < 1e-10


def test_fit_and_show_3d_report_acnodes_in_world_coordinates(tmp_path):
    from formationkit.shapes.efd import PlanarEFD3D

    R = np.array([[1, 0, 0], [0, np.cos(0.4), -np.sin(0.4)], [0, np.sin(0.4), np.cos(0.4)]])
    P3 = PlanarEFD3D(THESIS, R, [0, 0, 5]).points(2 * np.pi * np.arange(40) / 40)
    f = tmp_path / "c3.csv"
    np.savetxt(f, P3, delimiter=",")
    out = tmp_path / "s3.json"
    r = invoke("shape", "fit", f, "--harmonics", 2, "--method", "uniform", "-o", out)
    assert r.exit_code == 0 and "acnode" in r.stderr
    (a,) = json.loads(out.read_text())["implicit"]["acnodes"]
    assert len(a["position"]) == 3
    # the chapter-2 acnode (-3.632, -41.790) of the plane, mapped by (3.2)
    np.testing.assert_allclose(a["position"], R[:, :2] @ [-3.6318676, -41.7895153] + [0, 0, 5], atol=1e-5)
    np.testing.assert_allclose(a["distance_to_curve"], 55.51720, atol=1e-4)
    r = invoke("shape", "show", out, "-o", tmp_path / "s3.png")
    shown = [float(v) for v in r.stderr.split("acnode) at [")[1].split("]")[0].split(",")]
    np.testing.assert_allclose(shown, a["position"], atol=1e-4)


def test_show_draws_3d_points_in_the_shapes_plane(tmp_path, monkeypatch):
    import formationkit.viz.shapes as viz_shapes
    from formationkit.shapes.efd import PlanarEFD3D

    R = np.array([[1, 0, 0], [0, np.cos(0.4), -np.sin(0.4)], [0, np.sin(0.4), np.cos(0.4)]])
    P3 = PlanarEFD3D(THESIS, R, [0, 0, 5]).points(2 * np.pi * np.arange(40) / 40)
    f = tmp_path / "c3.csv"
    np.savetxt(f, P3, delimiter=",")
    out = tmp_path / "s3.json"
    assert invoke("shape", "fit", f, "--harmonics", 2, "--method", "uniform", "-o", out).exit_code == 0
    drawn = {}
    real = viz_shapes.shape_figure
    monkeypatch.setattr(
        viz_shapes, "shape_figure", lambda efd, H, P, **kw: drawn.update(efd=efd, P=P) or real(efd, H, P, **kw)
    )
    assert invoke("shape", "show", out, "--points", f, "-o", tmp_path / "s3.png").exit_code == 0
    # the contour's points lie on the in-plane curve the figure draws, not at their world (X, Y)
    curve = drawn["efd"].points(np.linspace(0, 2 * np.pi, 4000, endpoint=False))
    gap = np.linalg.norm(drawn["P"][:, None, :] - curve[None, :, :], axis=2).min(axis=1)
    assert gap.max() < 1e-2 * np.ptp(curve, axis=0).max()


# ------------------------------------------------------------------ issue 22: the default fit; issue 26: bounds
def test_the_default_fit_reproduces_the_thesis_curve_and_its_acnode(tmp_path):
    """200 points of the thesis's chapter-2 curve, default options: the curve itself (not 0.743 m off, as
    the former default arclength fit), its acnode at (-3.632, -41.790), and the search's proven bound."""
    f = tmp_path / "thesis.csv"
    np.savetxt(f, THESIS.points(2 * np.pi * np.arange(200) / 200), delimiter=",")
    out = tmp_path / "s.json"
    r = invoke("shape", "fit", f, "-o", out)
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert doc["efd"]["method"] == "geometric" and doc["efd"]["reconstruction_error"] < 1e-9
    assert doc["implicit"]["degree"] == 4
    (a,) = doc["implicit"]["acnodes"]
    np.testing.assert_allclose(a["position"], [-3.632, -41.790], atol=1e-3)
    search = doc["implicit"]["acnode_search"]
    assert search["complete"] is True and np.hypot(*(np.array(a["position"]) - [10, 20])) <= search["radius"]
    assert "reconstruction error" in r.output and "search complete" in r.output


def test_a_fit_far_from_its_contour_is_reported(tmp_path):
    f = tmp_path / "thesis.csv"
    np.savetxt(f, THESIS.points(2 * np.pi * np.arange(200) / 200), delimiter=",")
    r = invoke("shape", "fit", f, "-n", 2, "--method", "arclength", "-o", tmp_path / "s.json")
    assert r.exit_code == 0, r.output
    assert "0.743 m off the contour" in r.output and "those of the fitted curve" in r.output


def test_bounded_work_is_refused_with_its_bound(tmp_path):
    """Issue 26: --harmonics 50 used to hang (degree 100), a 1e6-point contour to grow to 24 GB."""
    from formationkit.cli.shape import MAX_CONTOUR_POINTS, MAX_HARMONICS

    f = tmp_path / "thesis.csv"
    np.savetxt(f, THESIS.points(2 * np.pi * np.arange(200) / 200), delimiter=",")
    r = invoke("shape", "fit", f, "-n", 50, "-o", tmp_path / "s.json")
    assert r.exit_code == 2 and f"at most {MAX_HARMONICS} harmonics" in r.output and "degree 100" in r.output
    big = tmp_path / "big.csv"
    m = MAX_CONTOUR_POINTS + 1
    np.savetxt(big, THESIS.points(2 * np.pi * np.arange(m) / m), delimiter=",")
    r = invoke("shape", "fit", big, "-n", 2, "-o", tmp_path / "s.json")
    assert r.exit_code == 2 and f"at most {MAX_CONTOUR_POINTS}" in r.output and "--resample" in r.output
    r = invoke("shape", "fit", big, "-n", 2, "--resample", m, "-o", tmp_path / "s.json")
    assert r.exit_code == 2 and "--resample" in r.output
    assert not (tmp_path / "s.json").exists()
    r = invoke("shape", "fit", big, "-n", 2, "--resample", 400, "-o", tmp_path / "s.json")
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "s.json").read_text())["efd"]["reconstruction_error"] < 1e-3
