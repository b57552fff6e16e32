"""Reading, validating and resampling closed contours (CSV, NumPy .npy, SVG).

* CSV: one point per line, ``x,y`` or ``x,y,z``; an optional header line
  (any line that is not numbers) is skipped.
* ``.npy``: an ``(M, 2)`` or ``(M, 3)`` float array.
* SVG: the first closed path (lines and quadratic/cubic Béziers, arcs too) of
  the file, read with ``svgpathtools``; it is sampled densely and resampled
  to ``samples`` points equally spaced in arc length.  Coordinates are SVG user
  units, y pointing down as in the file (so "counter-clockwise" is meant in
  these coordinates).

A contour is closed implicitly: the last point connects back to the first
(a repeated first point at the end is dropped).  :func:`validate_contour`
refuses NaNs, too few points, open and self-intersecting contours, each with a
message naming the file and what is wrong (:class:`ScenarioError`).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from ..shapes.geometry import self_intersections

__all__ = ["read_contour", "validate_contour", "resample_closed", "self_intersections", "read_svg"]


def read_contour(path: str | Path, *, samples: int = 400) -> np.ndarray:
    """Read the contour points of a CSV, .npy or SVG file (not validated: see :func:`validate_contour`).

    Parameters
    ----------
    path : path-like
    samples : int
        Number of points taken along an SVG path.

    Returns
    -------
    (M, 2) or (M, 3) array

    Raises
    ------
    ScenarioError
        Missing file, unknown extension, unreadable content.
    """
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"{path} is a directory; expected a contour file (.csv, .npy or .svg)")
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file (expected a contour as .csv, .npy or .svg)")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        with path.open("rb") as fh:
            magic = fh.read(6)
        if magic != b"\x93NUMPY":
            raise ScenarioError(
                f"{path}: not a NumPy .npy file (it does not start with the .npy header); write "
                "it with numpy.save, or give the points as .csv (x,y per line)"
            )
        try:
            P = np.load(path, allow_pickle=False)
        except Exception as exc:  # a damaged header or body: ValueError, EOFError, tokenize.TokenError, ...
            raise ScenarioError(f"{path}: not a readable .npy array ({type(exc).__name__}: {exc})") from None
        P = np.asarray(P)
        if np.iscomplexobj(P):
            raise ScenarioError(
                f"{path}: array of dtype {P.dtype}: expected real coordinates (a float (M, 2) or (M, 3) array)"
            )
        if P.ndim != 2 or P.shape[1] not in (2, 3) or not np.issubdtype(P.dtype, np.number):
            raise ScenarioError(
                f"{path}: array of shape {P.shape} and dtype {P.dtype}: expected a numeric (M, 2) "
                "or (M, 3) array of points"
            )
        return P.astype(float)
    if suffix == ".csv" or suffix == ".txt":
        try:
            return _read_csv(path)
        except UnicodeDecodeError:
            raise ScenarioError(f"{path}: not a text file (not UTF-8); expected lines x,y or x,y,z") from None
    if suffix == ".svg":
        return read_svg(path, samples=samples)
    raise ScenarioError(f"{path}: unknown contour format {suffix!r}: expected .csv, .npy or .svg")


def _read_csv(path: Path) -> np.ndarray:
    rows: list[list[float]] = []
    with path.open(newline="", encoding="utf-8-sig") as fh:  # -sig: a BOM (Excel) is not part of x
        for lineno, row in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in row if c.strip() != ""]
            if not cells or cells[0].startswith("#"):
                continue
            try:
                values = [float(c) for c in cells]
            except ValueError:
                if not rows and lineno == 1:  # header
                    continue
                raise ScenarioError(f"{path} line {lineno}: {row!r} is not numbers: expected x,y or x,y,z") from None
            if len(values) not in (2, 3):
                raise ScenarioError(f"{path} line {lineno}: {len(values)} values: expected x,y or x,y,z")
            if rows and len(values) != len(rows[0]):
                raise ScenarioError(
                    f"{path} line {lineno}: {len(values)} values, but earlier lines have "
                    f"{len(rows[0])}: every point needs the same number of coordinates"
                )
            rows.append(values)
    if not rows:
        raise ScenarioError(f"{path}: no points: expected lines x,y or x,y,z")
    return np.array(rows, dtype=float)


def read_svg(path: str | Path, *, samples: int = 400) -> np.ndarray:
    """``samples`` points, equally spaced in arc length, along the first closed path of an SVG file."""
    import svgpathtools

    path = Path(path)
    try:
        paths, _ = svgpathtools.svg2paths(str(path))
    except Exception as exc:  # expat/parsing errors of many kinds
        raise ScenarioError(f"{path}: not a readable SVG file ({type(exc).__name__}: {exc})") from None
    closed = []
    for p in paths:
        for sub in p.continuous_subpaths():
            if len(sub) and sub.isclosed():
                closed.append(sub)
    if not closed:
        raise ScenarioError(
            f"{path}: no closed path: expected a <path> whose last point returns to its first "
            f"(end it with 'Z'); found {len(paths)} path(s), none closed"
        )
    sub = closed[0]
    per_segment = max(32, 4 * samples // max(len(sub), 1))
    t = np.linspace(0.0, 1.0, per_segment, endpoint=False)
    pts = []
    try:
        with np.errstate(all="ignore"):
            for seg in sub:
                length = seg.length()
                if not np.isfinite(length):
                    raise ScenarioError(
                        f"{path}: a segment of the closed path has length {length}: expected finite "
                        "coordinates of a sensible size (rescale the drawing)"
                    )
                if length == 0:
                    continue
                z = np.array([seg.point(tt) for tt in t])
                pts.append(np.stack([z.real, z.imag], axis=1))
    except (ArithmeticError, ValueError, TypeError, IndexError) as exc:  # svgpathtools on degenerate segments
        raise ScenarioError(f"{path}: the closed path cannot be sampled ({type(exc).__name__}: {exc})") from None
    if not pts:
        raise ScenarioError(f"{path}: the closed path has zero length")
    return resample_closed(np.concatenate(pts), samples, source=str(path))


def resample_closed(points, n: int, *, source: str = "contour") -> np.ndarray:
    """``n`` points equally spaced in arc length along the closed polygon through ``points``.

    The first output point is the first input point.  Use it before
    ``--method uniform`` when the contour is unevenly spaced.

    Raises
    ------
    ScenarioError
        Fewer than 3 output points, non-finite or too large coordinates, a contour of zero length.
    """
    P = np.asarray(points, dtype=float)
    if n < 3:
        raise ScenarioError(f"resample to n = {n}: expected at least 3 points")
    _require_sized(P, source)
    Q = np.vstack([P, P[:1]])
    seg = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    L = s[-1]
    if not L > 0:
        raise ScenarioError(f"{source} has zero length: every point is the same")
    target = L * np.arange(n) / n
    return np.stack([np.interp(target, s, Q[:, k]) for k in range(P.shape[1])], axis=1)


#: Largest coordinate magnitude accepted: distances and areas of larger ones overflow doubles.
MAX_COORDINATE = 1e100


def _require_sized(P: np.ndarray, source: str) -> None:
    """Finite coordinates of at most :data:`MAX_COORDINATE` in magnitude."""
    if P.ndim != 2 or P.shape[1] not in (2, 3):
        raise ScenarioError(f"{source}: points of shape {P.shape}: expected (M, 2) or (M, 3)")
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        raise ScenarioError(
            f"{source}: point {int(np.flatnonzero(bad)[0])} is {P[bad][0].tolist()} (NaN or "
            f"infinite; {int(bad.sum())} such point(s)): expected finite coordinates"
        )
    if P.size and float(np.abs(P).max()) > MAX_COORDINATE:
        k = int(np.argmax(np.abs(P).max(axis=1)))
        raise ScenarioError(
            f"{source}: point {k} is {P[k].tolist()}: coordinates beyond {MAX_COORDINATE:g} overflow "
            "the contour's lengths and areas; rescale it"
        )


def validate_contour(points, *, source: str = "contour", n_harmonics: int = 1, open_gap: float = 5.0) -> np.ndarray:
    """Check a contour and return it cleaned (closing duplicate and repeated points dropped).

    Parameters
    ----------
    points : (M, 2) or (M, 3) array
    source : str
        The file name, for messages.
    n_harmonics : int
        Needs ``M >= 2 n_harmonics + 1`` points.
    open_gap : float
        The contour is called open when the gap from the last point back to the
        first exceeds ``open_gap`` times the median spacing and every other
        segment (end a closed contour with its first point to pass any gap).

    Raises
    ------
    ScenarioError
        NaN/inf, wrong shape, too few points, open or self-intersecting contour.
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] not in (2, 3):
        raise ScenarioError(f"{source}: points of shape {P.shape}: expected (M, 2) or (M, 3)")
    _require_sized(P, source)
    if P.shape[0] == 0:
        raise ScenarioError(f"{source}: no points: expected a closed contour of at least {2 * int(n_harmonics) + 1}")
    explicitly_closed = P.shape[0] > 1 and np.allclose(P[0], P[-1], rtol=0, atol=1e-12 * (1 + np.abs(P).max()))
    if explicitly_closed:
        P = P[:-1]
    keep = np.concatenate(([True], np.linalg.norm(np.diff(P, axis=0), axis=1) > 0))
    P = P[keep]
    need = 2 * int(n_harmonics) + 1
    if P.shape[0] < need:
        raise ScenarioError(
            f"{source}: {P.shape[0]} distinct points, but {n_harmonics} harmonics need at least "
            f"2*n_h + 1 = {need}: give more points or fewer harmonics"
        )
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    if not explicitly_closed and P.shape[0] > 3:
        gap, inner = seg[-1], seg[:-1]
        median = float(np.median(inner))
        if gap > open_gap * median and gap > inner.max():
            raise ScenarioError(
                f"{source}: the contour looks open: the gap from the last point back to the first is {gap:.4g}, "
                f"{gap / median:.1f} times the median spacing {median:.4g}; if it is meant to be closed, repeat the "
                "first point at the end"
            )
    if P.shape[1] == 2:
        crossings = self_intersections(P)
        if crossings:
            i, j = crossings[0]
            raise ScenarioError(
                f"{source}: the contour intersects itself (edge {i}-{(i + 1) % len(P)} crosses edge "
                f"{j}-{(j + 1) % len(P)}, {len(crossings)}{'+' if len(crossings) > 10 else ''} crossing(s)): "
                "expected a simple closed curve"
            )
    return P
