"""Tests of contour input (CSV, .npy, SVG), validation and resampling."""

from __future__ import annotations

import numpy as np
import pytest

from formationkit.errors import ScenarioError
from formationkit.io.contour import read_contour, resample_closed, self_intersections, validate_contour

SVG = (
    '<svg xmlns="http://www.w3.org/2000/svg" width="100" height="100">'
    '<path d="M 10 10 L 50 10 C 70 30 70 60 50 80 Q 20 90 10 60 Z" fill="none" stroke="black"/></svg>'
)
OPEN_SVG = '<svg xmlns="http://www.w3.org/2000/svg"><path d="M 10 10 L 50 10 L 50 50"/></svg>'


def circle(M=40, r=2.0):
    d = 2 * np.pi * np.arange(M) / M
    return np.stack([r * np.cos(d), r * np.sin(d)], axis=1)


def test_csv_with_and_without_header_and_npy(tmp_path):
    P = circle()
    a = tmp_path / "a.csv"
    a.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in P))
    b = tmp_path / "b.csv"
    b.write_text("\n".join(f"{x}, {y}" for x, y in P) + "\n")
    c = tmp_path / "c.npy"
    np.save(c, P)
    for f in (a, b, c):
        np.testing.assert_allclose(read_contour(f), P)
    z = tmp_path / "z.csv"
    z.write_text("\n".join(f"{x},{y},1.0" for x, y in P))
    assert read_contour(z).shape == (40, 3)
    bom = tmp_path / "bom.csv"  # Excel's "CSV UTF-8" starts with a byte-order mark
    bom.write_bytes(b"\xef\xbb\xbf" + "\n".join(f"{x},{y}" for x, y in P).encode())
    np.testing.assert_allclose(read_contour(bom), P)  # the first point is data, not a header


def test_svg_closed_path(tmp_path):
    f = tmp_path / "d.svg"
    f.write_text(SVG)
    P = read_contour(f, samples=200)
    assert P.shape == (200, 2)
    seg = np.linalg.norm(np.roll(P, -1, 0) - P, axis=1)
    assert seg.std() / seg.mean() < 0.05  # equally spaced in arc length
    assert P[:, 0].min() == pytest.approx(10, abs=0.5) and P[:, 1].max() == pytest.approx(80, abs=5)
    validate_contour(P, source=str(f), n_harmonics=6)


@pytest.mark.parametrize(
    "content, suffix, match",
    [
        (OPEN_SVG, ".svg", "no closed path"),
        ("<svg", ".svg", "not a readable SVG"),
        ("x,y\n1,2\nfoo,bar\n", ".csv", "line 3"),
        ("1,2\n1,2,3\n", ".csv", "same number of coordinates"),
        ("1\n", ".csv", "expected x,y"),
        ("", ".csv", "no points"),
        ("1,2", ".dat", "unknown contour format"),
    ],
)
def test_bad_files(tmp_path, content, suffix, match):
    f = tmp_path / f"bad{suffix}"
    f.write_text(content)
    with pytest.raises(ScenarioError, match=match) as exc:
        read_contour(f)
    assert str(f) in str(exc.value)


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        read_contour(tmp_path / "nope.csv")


def test_validation_errors():
    P = circle()
    bad = P.copy()
    bad[5, 0] = np.nan
    with pytest.raises(ScenarioError, match="c.csv: point 5"):
        validate_contour(bad, source="c.csv")
    with pytest.raises(ScenarioError, match="2\\*n_h \\+ 1 = 9"):
        validate_contour(P[:8], source="c.csv", n_harmonics=4)
    with pytest.raises(ScenarioError, match="looks open"):
        validate_contour(P[:30], source="c.csv")  # three quarters of a circle
    closed = np.vstack([P[:30], P[:1]])  # ... closed explicitly: fine
    assert validate_contour(closed).shape == (30, 2)
    bowtie = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)
    assert self_intersections(bowtie)
    with pytest.raises(ScenarioError, match="intersects itself"):
        validate_contour(bowtie, source="c.csv")
    dup = np.vstack([P[:3], P[2:3], P[3:]])
    assert validate_contour(dup).shape == P.shape  # repeated points dropped
    assert not self_intersections(P)


def test_resample_closed_equal_spacing():
    rng = np.random.default_rng(0)
    d = np.sort(rng.uniform(0, 2 * np.pi, 300))
    P = np.stack([np.cos(d), np.sin(d)], 1)
    Q = resample_closed(P, 100)
    seg = np.linalg.norm(np.roll(Q, -1, 0) - Q, axis=1)
    assert seg.std() / seg.mean() < 1e-2
    np.testing.assert_allclose(Q[0], P[0])
    with pytest.raises(ScenarioError):
        resample_closed(P, 2)
