"""Figures of EFD shapes: contour and reconstruction, H as a filled contour map and a 3-D surface.

The analogue of Figs. 2.2 and 2.7.  Figures are :class:`matplotlib.figure.Figure`
objects (no pyplot state); :func:`save_png` writes atomically (:mod:`formationkit.io.atomic`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io.atomic import atomic_file
from ..shapes.efd import EFD

__all__ = ["shape_figure", "save_png"]


def shape_figure(efd: EFD, H=None, points=None, *, grid: int = 120, margin: float = 0.4, acnodes=()) -> Figure:
    """Contour points, the EFD reconstruction and, when given, ``H`` as a contour map and a surface.

    Parameters
    ----------
    efd : EFD
        The (2-D) shape.
    H : ImplicitPolynomial, optional
        Its implicit polynomial (2.5).
    points : (M, 2) array, optional
        The original contour points.
    grid : int
        Grid points per side for ``H``.
    margin : float
        Plot range beyond the curve's bounding box, as a fraction of its size.
    acnodes : sequence of CriticalPoint
        Isolated real zeros of ``H`` (:func:`formationkit.shapes.implicit.acnodes`, in the figure's
        coordinates), marked on the map of ``H``: at their position when inside the plotted range, else
        on its border in their direction, labelled with position and distance to the curve.
    """
    delta = np.linspace(0.0, 2.0 * np.pi, 400)
    C = efd.points(delta)
    ncols = 1 if H is None else 3
    fig = Figure(figsize=(5.0 * ncols, 4.6), layout="constrained")
    ax = fig.add_subplot(1, ncols, 1)
    if points is not None:
        P = np.asarray(points)
        ax.plot(P[:, 0], P[:, 1], ".", ms=3, color="tab:blue", label="contour points")
    ax.plot(C[:, 0], C[:, 1], "-", color="tab:red", lw=1.5, label=f"EFD, n_h = {efd.n_harmonics} (2.1)")
    ax.plot(*efd.center, "k+", label="centre (a0, c0)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("contour and reconstruction")
    if H is None:
        return fig
    lo, hi = C.min(axis=0), C.max(axis=0)
    size = float((hi - lo).max())
    xs = np.linspace(lo[0] - margin * size, hi[0] + margin * size, grid)
    ys = np.linspace(lo[1] - margin * size, hi[1] + margin * size, grid)
    X, Y = np.meshgrid(xs, ys)
    Z = H.value(X, Y)
    lim = float(np.percentile(np.abs(Z), 95)) or 1.0
    ax2 = fig.add_subplot(1, 3, 2)
    cs = ax2.contourf(X, Y, np.clip(Z, -lim, lim), levels=30, cmap="RdBu_r")
    ax2.contour(X, Y, Z, levels=[0.0], colors="k", linewidths=1.2)
    ax2.plot([], [], "-", color="k", lw=1.2, label="H = 0 (zero set)")  # contour sets have no legend entry
    ax2.plot(C[:, 0], C[:, 1], "--", color="yellow", lw=0.8, label="EFD curve")
    fig.colorbar(cs, ax=ax2, shrink=0.8, label="H(x, y) [m] (mean |grad H| = 1 on the curve)")
    _mark_acnodes(ax2, acnodes, xs, ys)
    ax2.set_aspect("equal")
    ax2.set_title(f"H (degree {H.degree}): zero set black, EFD yellow dashed")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    if not acnodes:
        ax2.legend(loc="upper right", fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3, projection="3d")
    ax3.plot_surface(X, Y, np.clip(Z, -lim, lim), cmap="RdBu_r", linewidth=0, antialiased=True, alpha=0.9)
    ax3.plot(C[:, 0], C[:, 1], np.zeros(len(C)), "k-", lw=1.5)
    ax3.set_title("H as a surface (cf. Fig. 2.7)")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("H [m]")
    return fig


def _mark_acnodes(ax, acnodes, xs, ys) -> None:
    """Magenta X at each acnode; one outside the range: a triangle on the border pointing at it; labelled."""
    if not acnodes:
        return
    lo = np.array([xs[0], ys[0]])
    hi = np.array([xs[-1], ys[-1]])
    mid = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    for k, cp in enumerate(acnodes):
        q = np.asarray(cp.position, dtype=float)[:2]
        r = q - mid
        t = float(np.max(np.abs(r) / half))
        inside = t <= 1.0
        shown = q if inside else mid + r / t * 0.97
        marker = "X" if inside else (3, 0, float(np.degrees(np.arctan2(r[1], r[0]))) - 90.0)  # points at it
        ax.plot(
            *shown,
            marker=marker,
            ls="none",
            color="magenta",
            ms=8,
            mec="k",
            mew=0.6,
            label="acnode (H = 0, grad H = 0)" if k == 0 else None,
        )
        text = (
            f"acnode ({q[0]:.3g}, {q[1]:.3g}){'' if inside else ', off view'}\n{cp.distance_to_curve:.3g} m from curve"
        )
        offset = (0.0, 14.0) if inside else tuple(-42.0 * r / max(float(np.linalg.norm(r)), 1e-300))
        ax.annotate(
            text,
            shown,
            xytext=offset,
            textcoords="offset points",
            fontsize=7,
            color="magenta",
            ha="center",
            va="center",
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.75, "lw": 0},
        )
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.legend(loc="upper right", fontsize=7)


def save_png(fig: Figure, path: str | Path, dpi: int = 120, *, overwrite: bool = True) -> Path:
    """Write ``fig`` to ``path`` atomically (temporary file in the same directory, then rename).

    ``overwrite = False`` refuses to replace an existing file (:class:`~formationkit.errors.OutputError`).
    """
    with atomic_file(path, ".png", overwrite=overwrite) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)
