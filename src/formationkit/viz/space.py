"""Figures of a chapter-3 deployment, the analogues of Figs. 3.6-3.14.

* ``snapshots.png`` (Figs. 3.6, 3.10): the robots in 3-D from several view angles, with the curve in force
  and a patch of its plane;
* ``ipf_plane.png`` (Figs. 3.8, 3.11): ``|H|`` and the plane distance of every robot against time (log scale);
* ``control_terms.png`` (Figs. 3.7, 3.13): the three terms (3.11)-(3.13) of one robot;
* ``position_errors.png`` (Fig. 3.12): reference particle minus position (quadrotors);
* the figures the plants declare (quadrotors: attitude errors, thrust and torques, Figs. 3.12, 3.14).
"""

from __future__ import annotations

import pathlib

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from ..enums import FigureSet
from .plots import _component_figure, _decimate, _figure, _legend, _lines, _thin, _view, declared_figures, write_figures

__all__ = ["plot_space", "SUMMARY"]

SUMMARY = ("snapshots", "ipf_plane")
"""The figures of :attr:`~formationkit.enums.FigureSet.SUMMARY` (Figs. 3.6 and 3.8)."""

VIEWS = ((25, -60), (5, 0), (80, -90), (25, 120))
"""(elevation, azimuth) of the snapshot panels [deg]."""


def _snapshots(v) -> Figure:
    ds = v.ds
    pos = ds["position"].values
    curve = ds["curve"].values
    k = len(v.t) - 1
    fig = _figure(v, "The robots and the curve, several views (cf. Figs. 3.6, 3.10)", 1, width=4.0 * len(VIEWS))
    centre = curve[k].mean(axis=0)
    span = np.ptp(curve[k], axis=0).max()
    # the plane through the curve: two in-plane directions from the curve's own spread
    _, _, Vt = np.linalg.svd(curve[k] - centre)
    a, b = np.meshgrid(np.linspace(-0.7, 0.7, 2) * span, np.linspace(-0.7, 0.7, 2) * span)
    plane = centre[:, None, None] + Vt[0][:, None, None] * a + Vt[1][:, None, None] * b
    for n, (elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, len(VIEWS), n + 1, projection="3d")
        ax.plot_surface(*plane, alpha=0.12, color="0.5")
        ring = np.vstack([curve[k], curve[k][:1]])
        ax.plot(*ring.T, "k:", lw=1.2)
        for j in range(1, pos.shape[1]):
            (line,) = ax.plot(*_thin(pos[:, j]).T, lw=1)
            ax.scatter(*pos[-1, j], color=line.get_color(), s=20)
            ax.scatter(*pos[0, j], color=line.get_color(), s=12, marker="o", alpha=0.5)
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(f"elev {elev}, azim {azim}", fontsize="small")
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        ax.set_zlabel("Z [m]")
    return fig


def _ipf_plane(v) -> Figure:
    ds = v.ds
    fig = _figure(v, "$|H|$ and the plane distance $|D^{RP}|$ of every robot (cf. Figs. 3.8, 3.11)", 2)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, name, label in ((axes[0], "ipf", "$|H|$ [m]"), (axes[1], "plane_distance", "$|D^{RP}|$ [m]")):
        values = np.abs(ds[name].values[:, 1:])
        _lines(ax, v.t, np.where(values > 0, values, np.nan), v.labels)
        ax.set(ylabel=label, yscale="log")
        ax.grid(alpha=0.3, which="both")
    _legend(axes[0], len(v.labels))
    axes[1].set_xlabel("time [s]")
    return fig


def _control_terms(v, robot: int) -> Figure:
    ds = v.ds
    fig = _figure(v, f"Control terms of robot {robot}: (3.11), (3.12), (3.13) (cf. Figs. 3.7, 3.13)", 3, note="")
    axes = fig.subplots(3, 1, sharex=True)
    for ax, name, label in zip(axes, ("u_parallel", "u_normal", "u_coordination"), ("$u^{DP}$", "$u^{DN}$", "$u^{C}$")):
        values = ds[name].sel(agent=robot).values
        for c, comp in enumerate("xyz"):
            ax.plot(*_decimate(v.t, values[:, c]), label=comp)
        ax.set_ylabel(f"{label} [m/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    axes[-1].set_xlabel("time [s]")
    return fig


def plot_space(
    ds: xr.Dataset, directory: pathlib.Path | str, which: FigureSet | str = FigureSet.ALL
) -> list[pathlib.Path]:
    """Write the PNG figures of a chapter-3 run (see the module docstring; ``which``: all, :data:`SUMMARY`
    or none); returns the files written."""
    v = _view(ds)
    robot = int(ds["agent"].values[min(2, ds.sizes["agent"] - 1)])
    quad = "attitude_error" in ds
    if quad:
        ds = ds.assign(
            position_error=ds["reference"]
            - ds["position"].rename(xyz="axis").assign_coords(axis=ds["reference"]["axis"])
        )
        ds["position_error"].attrs["long_name"] = "reference particle minus position"
        v = _view(ds)
    figures = [
        ("snapshots", True, lambda: _snapshots(v)),
        ("ipf_plane", True, lambda: _ipf_plane(v)),
        ("control_terms", True, lambda: _control_terms(v, robot)),
        (
            "position_errors",
            quad,
            lambda: _component_figure(
                v, "position_error", "Position errors $\\chi^r_i - \\chi_i$ [m] (cf. Fig. 3.12)", "\\tilde\\chi_i"
            ),
        ),
    ]
    figures += [f for f in declared_figures(v) if f[0] != "snapshots"]
    return write_figures(figures, directory, which, SUMMARY)
