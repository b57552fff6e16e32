"""Figures of a chapter-2 mission, the analogues of Figs. 2.11-2.16.

* ``paths.png`` (Fig. 2.11): the robots' and the leader's paths in the plane, with the desired curve at a few
  instants (task 1: fixed around the hovering leader; task 2: carried by it);
* ``ipf.png`` (Fig. 2.12): ``|H|`` at every robot against time, log scale, with the decay ``exp(-lambda_1 t)``
  of the reference flow for comparison;
* ``tracking_errors.png`` (Fig. 2.14): the robot-frame errors (2.23) ``e_x``, ``e_y``, ``e_theta``;
* the figures the plants declare: UGV velocities (Fig. 2.15) and torques (Fig. 2.16), the quadrotor's
  altitude and attitude errors and its thrust and torques (Fig. 2.13).
"""

from __future__ import annotations

import pathlib

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from ..enums import FigureSet
from .plots import _component_figure, _decimate, _figure, _legend, _lines, _thin, _view, declared_figures, write_figures

__all__ = ["plot_uav_ugv", "SUMMARY"]

SUMMARY = ("paths", "tracking_errors")
"""The figures of :attr:`~formationkit.enums.FigureSet.SUMMARY` (Figs. 2.11 and 2.14)."""


def _paths(v) -> Figure:
    ds = v.ds
    pose = ds["pose"].values
    curve = ds["curve"].values
    task = ds["task"].values
    fig = _figure(v, "Paths of the leader and the ground robots, with the desired curve (cf. Fig. 2.11)", 2, width=8.0)
    ax = fig.add_subplot()
    lines = _lines(ax, pose[:, 1:, 0], pose[:, 1:, 1], v.labels)
    ax.plot(*_thin(pose[:, 0, :2]).T, "k-", lw=2.5, label="leader")
    switch = int(np.argmax(task == 2)) if (task == 2).any() else len(task) - 1
    for k in sorted({0, switch, (switch + len(task) - 1) // 2, len(task) - 1}):
        ring = np.vstack([curve[k], curve[k][:1]])
        ax.plot(*ring.T, ":", color="0.35", lw=1.2)
        ax.annotate(f"t = {v.t[k]:.1f} s", ring[0], fontsize="x-small", color="0.35")
    for line, j in zip(lines, range(1, pose.shape[1])):
        ax.plot(*pose[0, j, :2], "o", color=line.get_color())
        ax.plot(*pose[-1, j, :2], "s", color=line.get_color())
    ax.set(xlabel="X [m]", ylabel="Y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    _legend(ax, len(v.labels), loc="best")
    return fig


def _ipf(v) -> Figure:
    ds = v.ds
    H = np.abs(ds["ipf"].values[:, 1:])
    fig = _figure(v, "Deployment error $|H(x_j, y_j)|$ (cf. Fig. 2.12)", 1)
    ax = fig.subplots()
    H = np.where(H > 0, H, np.nan)
    _lines(ax, v.t, H, v.labels)
    lam = float(ds.attrs.get("lambda1", np.nan))
    if np.isfinite(lam) and np.isfinite(H[0]).any():
        ax.plot(*_decimate(v.t, np.nanmax(H[0]) * np.exp(-lam * v.t)), "k--", lw=1, label="$|H_0| e^{-\\lambda_1 t}$")
    ax.axvline(float(ds.attrs.get("switch_time", np.nan)), color="0.5", lw=1, ls=":")
    ax.set(xlabel="time [s]", ylabel="$|H|$ [m]", yscale="log")
    ax.grid(alpha=0.3, which="both")
    _legend(ax, len(v.labels))
    return fig


def plot_uav_ugv(
    ds: xr.Dataset, directory: pathlib.Path | str, which: FigureSet | str = FigureSet.ALL
) -> list[pathlib.Path]:
    """Write the PNG figures of a mission run (see the module docstring; ``which``: all, :data:`SUMMARY`
    or none); returns the files written."""
    v = _view(ds)
    figures = [
        ("paths", True, lambda: _paths(v)),
        ("ipf", True, lambda: _ipf(v)),
        (
            "tracking_errors",
            True,
            lambda: _component_figure(
                v,
                "tracking_error",
                "Robot-frame tracking errors $e_x, e_y$ [m], $e_\\theta$ [rad] (2.23) (cf. Fig. 2.14)",
                "e_j",
            ),
        ),
    ]
    figures += declared_figures(v)
    return write_figures(figures, directory, which, SUMMARY)
