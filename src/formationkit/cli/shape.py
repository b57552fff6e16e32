"""``formationkit shape fit | show``: EFDs and implicit polynomials of closed contours.

``fit`` reads a contour (CSV, .npy, SVG), fits its elliptic Fourier
descriptors (2.1)/(3.1) and implicitizes them (2.5), and writes ``shape.json``::

    {"efd": {"center": [a0, c0], "A": [...], "B": [...], "C": [...], "D": [...],
             "method": "arclength", "n_harmonics": 4, "reconstruction_error": 0.01},
     "implicit": {"degree": 8, "terms": [{"i": 0, "j": 0, "coefficient": ...}, ...],
                  "acnodes": [{"position": [x, y], "distance_to_curve": d}, ...]}}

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
from .common import Busy, FormationGroup, OverwriteOption, fail, output_file, warn

__all__ = ["shape_app"]


class Method(str, enum.Enum):
    """The choices of :class:`formationkit.shapes.efd.FitMethod`, here so that the start does not import SymPy."""

    UNIFORM = "uniform"
    ARCLENGTH = "arclength"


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


@shape_app.command("fit")
def fit_command(
    contour: Annotated[Path, typer.Argument(help="contour file: .csv (x,y[,z] per line), .npy or .svg")],
    harmonics: Annotated[int, typer.Option("--harmonics", "-n", help="number of harmonics n_h")] = 4,
    method: Annotated[
        Method,
        typer.Option(help="uniform: points equally spaced in delta, (2.2) with its factor 2; arclength: Kuhl-Giardina"),
    ] = Method.ARCLENGTH,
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
    from ..io.atomic import write_text
    from ..io.contour import read_contour, resample_closed, validate_contour
    from ..shapes.efd import EFD, FitMethod, PlanarEFD3D, choose_n_harmonics
    from ..shapes.implicit import PlanarImplicit3D, implicitize

    method = FitMethod(method.value)
    try:
        P = read_contour(contour, samples=samples)
        P = validate_contour(P, source=str(contour), n_harmonics=1 if max_error is not None else harmonics)
        if resample is not None:
            P = resample_closed(P, resample)
            P = validate_contour(P, source=f"{contour} (resampled)", n_harmonics=harmonics)
        degree = "" if max_error is not None else f" (degree {2 * harmonics})"
        with Busy(f"fitting {contour} and implicitizing{degree}"):
            if P.shape[1] == 2:
                if max_error is not None:
                    efd = choose_n_harmonics(P, max_error, method)
                else:
                    efd = EFD.fit(P, harmonics, method)
                H, found = _implicit_with_warnings(lambda: implicitize(efd), efd)
                doc = {"efd": efd.to_dict(), "implicit": H.to_dict()}
            else:
                planar = PlanarEFD3D.fit(P, harmonics, method)
                H, found = _implicit_with_warnings(lambda: PlanarImplicit3D.of(planar), planar)
                doc = {"efd": planar.to_efd3d().to_dict(), "implicit": H.to_dict()}
        doc["implicit"]["acnodes"] = [cp.to_dict() for cp in found]
        write_text(target, json.dumps(doc, indent=2) + "\n", overwrite=overwrite)
    except IsADirectoryError:
        fail(InputFileError(f"{contour} is a directory; expected a contour file (.csv, .npy or .svg)"))
    e = doc["efd"]
    typer.echo(
        f"wrote {target}: {e['n_harmonics']} harmonics ({e['method']}), reconstruction error "
        f"{e['reconstruction_error']:.3g}, implicit degree {doc['implicit']['degree']}, "
        f"{len(found)} acnode(s)"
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
