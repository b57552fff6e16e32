"""``formationkit shape fit | show``: EFDs and implicit polynomials of closed contours.

``fit`` reads a contour (CSV, .npy, SVG), fits its elliptic Fourier
descriptors (2.1)/(3.1) and implicitizes them (2.5), and writes ``shape.json``::

    {"efd": {"center": [a0, c0], "A": [...], "B": [...], "C": [...], "D": [...],
             "method": "geometric", "n_harmonics": 4, "reconstruction_error": 0.01},
     "implicit": {"degree": 8, "terms": [{"i": 0, "j": 0, "coefficient": ...}, ...],
                  "acnodes": [{"position": [x, y], "distance_to_curve": d}, ...],
                  "acnode_search": {"complete": true, "radius": R}}}

The default method, ``geometric``, fits the curve nearest to the points (coefficients and every point's
parameter, :class:`~formationkit.shapes.efd.FitMethod`): it reproduces points of an EFD curve however they are
spaced (the thesis's chapter-2 curve, on 200 points: to 1e-14 m, with its acnode at (-3.632, -41.790)), where
``uniform`` (2.2) needs points at equal steps of the parameter and ``arclength`` (Kuhl-Giardina) fits another
parametrization of the curve (0.743 m off on the same points with 2 harmonics).  The reconstruction error (the
largest distance from a point to the fitted curve) is printed every time, with a warning when it exceeds
1 % of the contour's size: the implicit polynomial and its acnodes are then those of the fitted curve.
The acnodes are found from the fitted curve's parametrization wherever they are, with a proven radius
beyond which there is none (``acnode_search``, :mod:`formationkit.shapes.double_points`), and from the
critical points of ``H`` near the curve; they do not depend on the method beyond the curve it fits.

Bounded work: a contour of more than :data:`MAX_CONTOUR_POINTS` points is refused (its self-intersection
check grows with the square of the points) unless ``--resample`` brings it down to at most that many
first; more than :data:`MAX_HARMONICS` harmonics are refused (the implicit polynomial of ``n_h`` harmonics
has degree ``2 n_h`` and ``(2 n_h + 1)(2 n_h + 2) / 2`` coefficients, found by an SVD of six times as many
curve points: degree 100 would take minutes and gigabytes).

(3-D contours: ``center`` has three entries, ``E`` and ``F`` are added, the
terms carry ``k`` for ``z^k`` and acnode positions have three entries: the
in-plane point mapped by (3.2).)  ``implicit.acnodes`` lists the isolated real
zeros of ``H`` off the curve (:func:`~formationkit.shapes.implicit.acnodes`),
attracting equilibria of the deployment flow (2.22); it is ``[]`` when there
are none.  ``fit`` and ``show`` print each one, and any extraneous zero-set
branch, as ``warning: ...`` on stderr; ``show`` marks them on the figure.
``show`` draws a ``shape.json``.  Errors print ``error: ...`` on stderr and
exit with status 2; no partial output file is left, and an existing output is
refused unless ``--overwrite``.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import warnings
from pathlib import Path
from typing import Annotated

import typer

from ..errors import FormationError, InputFileError
from .common import Busy, FormationGroup, OverwriteOption, fail, not_an_input, output_file, warn

__all__ = ["shape_app"]


class Method(str, enum.Enum):
    """The choices of :class:`formationkit.shapes.efd.FitMethod`, here so that the start does not import SymPy."""

    UNIFORM = "uniform"
    ARCLENGTH = "arclength"
    GEOMETRIC = "geometric"


MAX_CONTOUR_POINTS = 10_000
"""Most contour points ``shape fit`` takes (after ``--resample``)."""

MAX_HARMONICS = 10
"""Most harmonics ``shape fit`` implicitizes (degree 20, 231 coefficients)."""

RECONSTRUCTION_WARNING = 0.01
"""Reconstruction error, relative to the contour's size, above which ``shape fit`` warns."""


shape_app = typer.Typer(
    cls=FormationGroup,
    add_completion=False,
    no_args_is_help=True,
    help="Elliptic Fourier descriptors and implicit polynomials of closed contours.",
)


def _implicit_with_warnings(make, curve, lift=None):
    """``H = make()`` and its acnodes on ``curve``; warnings (extraneous branches, acnodes) echoed to stderr.

    ``lift`` (optional) maps the acnodes to the positions printed (e.g. plane to world for a 3-D shape);
    the returned acnodes are not lifted.
    """
    from ..shapes.implicit import acnodes, warn_acnodes

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        H = make()
        found = acnodes(H, curve)
        warn_acnodes(found if lift is None else [lift(cp) for cp in found])
    for w in caught:
        warn(str(w.message))
    return H, found


def _check_bounds(n_points: int, harmonics: int, resample: int | None, contour: Path) -> None:
    """Refuse work beyond :data:`MAX_CONTOUR_POINTS` and :data:`MAX_HARMONICS`, naming the bound and why."""
    if harmonics > MAX_HARMONICS:
        d = 2 * harmonics
        fail(
            FormationError(
                f"--harmonics = {harmonics}: shape fit implicitizes at most {MAX_HARMONICS} harmonics (degree "
                f"{2 * MAX_HARMONICS}); {harmonics} harmonics give an implicit polynomial of degree {d} with "
                f"{(d + 1) * (d + 2) // 2} coefficients, found by an SVD of {6 * (d + 1) * (d + 2) // 2} curve points "
                "(minutes and gigabytes); use fewer harmonics"
            )
        )
    if resample is not None and resample > MAX_CONTOUR_POINTS:
        fail(
            FormationError(
                f"--resample = {resample}: shape fit takes at most {MAX_CONTOUR_POINTS} points (the contour's "
                "self-intersection check grows with the square of the points); resample to fewer"
            )
        )
    if n_points > MAX_CONTOUR_POINTS and resample is None:
        fail(
            FormationError(
                f"{contour}: {n_points} points: shape fit takes at most {MAX_CONTOUR_POINTS} (the contour's "
                f"self-intersection check grows with the square of the points); pass --resample N with "
                f"N <= {MAX_CONTOUR_POINTS} (e.g. --resample 2000) to fit N points equally spaced along it"
            )
        )


@shape_app.command("fit")
def fit_command(
    contour: Annotated[Path, typer.Argument(help="contour file: .csv (x,y[,z] per line), .npy or .svg")],
    harmonics: Annotated[int, typer.Option("--harmonics", "-n", help="number of harmonics n_h")] = 4,
    method: Annotated[
        Method,
        typer.Option(
            help="geometric: the curve nearest to the points (any spacing); uniform: points equally spaced in "
            "delta, (2.2) with its factor 2; arclength: Kuhl-Giardina"
        ),
    ] = Method.GEOMETRIC,
    output: Annotated[str, typer.Option("--output", "-o", help="shape.json to write")] = "shape.json",
    resample: Annotated[
        int | None,
        typer.Option(
            help="first resample to this many points equally spaced in "
            "arc length (for uneven contours with --method uniform)"
        ),
    ] = None,
    samples: Annotated[int, typer.Option(help="points taken along an SVG path")] = 400,
    max_error: Annotated[
        float | None,
        typer.Option(help="instead of --harmonics, the fewest harmonics whose reconstruction error is at most this"),
    ] = None,
    overwrite: OverwriteOption = False,
) -> None:
    """Fit EFDs (and the implicit polynomial H) to a closed contour; write shape.json.

    An existing output file is refused unless --overwrite.
    """
    if harmonics < 1:
        fail(FormationError(f"--harmonics = {harmonics}: expected an integer >= 1"))
    if samples < 3:
        fail(FormationError(f"--samples = {samples}: expected an integer >= 3"))
    if max_error is not None and not max_error > 0:
        fail(FormationError(f"--max-error = {max_error}: expected a positive number"))
    target = output_file(output, overwrite, default="shape.json")
    not_an_input(target, [contour])
    from ..io.atomic import write_text
    from ..io.contour import read_contour, resample_closed, validate_contour
    from ..shapes.efd import EFD, FitMethod, PlanarEFD3D, choose_n_harmonics
    from ..shapes.implicit import PlanarImplicit3D, acnode_search_bound, implicitize

    method = FitMethod(method.value)
    try:
        P = read_contour(contour, samples=samples)
        _check_bounds(P.shape[0], harmonics, resample, contour)
        if resample is not None and P.shape[0] > MAX_CONTOUR_POINTS:
            P = resample_closed(P, resample, source=str(contour))  # first, so that the checks stay bounded
        P = validate_contour(P, source=str(contour), n_harmonics=1 if max_error is not None else harmonics)
        if resample is not None:
            P = resample_closed(P, resample)
            P = validate_contour(P, source=f"{contour} (resampled)", n_harmonics=harmonics)
        degree = "" if max_error is not None else f" (degree {2 * harmonics})"
        with Busy(f"fitting {contour} and implicitizing{degree}"):
            if P.shape[1] == 2:
                if max_error is not None:
                    efd = choose_n_harmonics(P, max_error, method, n_max=min(MAX_HARMONICS, (P.shape[0] - 1) // 2))
                else:
                    efd = EFD.fit(P, harmonics, method)
                H, found = _implicit_with_warnings(lambda: implicitize(efd), efd)
                doc = {"efd": efd.to_dict(), "implicit": H.to_dict()}
            else:
                planar = PlanarEFD3D.fit(P, harmonics, method)
                H, found = _implicit_with_warnings(lambda: PlanarImplicit3D.of(planar), planar)
                doc = {"efd": planar.to_efd3d().to_dict(), "implicit": H.to_dict()}
        bound = acnode_search_bound(efd if P.shape[1] == 2 else planar)
        doc["implicit"]["acnodes"] = [cp.to_dict() for cp in found]
        doc["implicit"]["acnode_search"] = {"complete": bound.proven, "radius": bound.radius}
        size = float((P.max(axis=0) - P.min(axis=0)).max())
        error = doc["efd"]["reconstruction_error"]
        if error is not None and error > RECONSTRUCTION_WARNING * size:
            warn(
                f"the fit is {error:.3g} m off the contour ({100 * error / size:.2g} % of its size {size:.3g}): the "
                "implicit polynomial and its acnodes are those of the fitted curve; use more harmonics or "
                + ("--method geometric" if method.value != "geometric" else "check the contour")
            )
        write_text(target, json.dumps(doc, indent=2) + "\n", overwrite=overwrite)
    except IsADirectoryError:
        fail(InputFileError(f"{contour} is a directory; expected a contour file (.csv, .npy or .svg)"))
    e = doc["efd"]
    typer.echo(
        f"wrote {target}: {e['n_harmonics']} harmonics ({e['method']}), reconstruction error "
        f"{e['reconstruction_error']:.3g} m, implicit degree {doc['implicit']['degree']}, "
        f"{len(found)} acnode(s) (search {bound.describe()})"
    )


def _load_shape(path: Path):
    """``(efd, H, planar)``: the 2-D (in-plane) EFD, ``H`` from ``implicit.terms`` (2-D only, else None) and
    the :class:`PlanarEFD3D` of a 3-D shape (else None)."""
    import numpy as np

    from ..shapes.efd import EFD, EFD3D
    from ..shapes.implicit import ImplicitPolynomial

    if path.is_dir():
        raise InputFileError(f"{path} is a directory; expected a shape.json from 'formationkit shape fit'")
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise FormationError(f"{path}: no such file (expected a shape.json from 'formationkit shape fit')") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormationError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or "efd" not in doc:
        raise FormationError(f"{path}: no 'efd' object: expected the output of 'formationkit shape fit'")
    e = doc["efd"]
    if isinstance(e, dict) and len(e.get("center", [])) == 3:
        planar = EFD3D.from_dict(e, where=f"{path}: efd").planar()
        return planar.efd, None, planar
    efd = EFD.from_dict(e, where=f"{path}: efd")
    H = None
    imp = doc.get("implicit")
    if imp is not None:
        if not isinstance(imp, dict) or not isinstance(imp.get("terms"), list):
            raise FormationError(f"{path}: implicit = {imp!r}: expected {{degree, terms: [{{i, j, coefficient}}]}}")
        radius = float(np.linalg.norm(efd.offsets(np.linspace(0, 2 * np.pi, 64)), axis=1).max())
        H = ImplicitPolynomial.from_terms(
            imp["terms"], imp.get("degree"), center=efd.center, scale=radius, where=f"{path}: implicit.terms"
        )
    return efd, H, None


@shape_app.command("show")
def show_command(
    shape: Annotated[Path, typer.Argument(help="shape.json written by 'formationkit shape fit'")],
    output: Annotated[str, typer.Option("--output", "-o", help="PNG to write")] = "shape.png",
    points: Annotated[Path | None, typer.Option(help="also draw the contour points of this file")] = None,
    overwrite: OverwriteOption = False,
) -> None:
    """Draw a shape: contour, reconstruction, H as filled contours and as a surface (cf. Fig. 2.7).

    An existing output file is refused unless --overwrite.
    """
    target = output_file(output, overwrite, default="shape.png")
    not_an_input(target, [shape] + ([points] if points is not None else []))
    from ..io.contour import read_contour
    from ..shapes.implicit import implicitize
    from ..viz.shapes import save_png, shape_figure

    efd, H, planar = _load_shape(shape)
    lift = None
    if planar is not None:  # the figure is drawn in the plane; warnings give world positions

        def lift(cp):
            return dataclasses.replace(cp, position=planar.R[:, :2] @ cp.position + planar.p)

    make = (lambda: implicitize(efd)) if H is None else (lambda loaded=H: loaded)
    H, found = _implicit_with_warnings(make, efd, lift)
    P = None if points is None else read_contour(points)
    if P is not None and planar is not None and P.shape[1] == 3:
        P = (P - planar.p) @ planar.R  # world points into the plane the figure is drawn in: R^T (x - p)
    P = None if P is None else P[:, :2]
    save_png(shape_figure(efd, H, P, acnodes=found), target, overwrite=overwrite)
    typer.echo(f"wrote {target}")
