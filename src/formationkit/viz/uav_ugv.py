"""Figures of a chapter-2 mission, the analogues of Figs. 2.11-2.16.

* ``paths.png`` (Fig. 2.11): the robots' and the leader's paths in the plane, with the desired curve at a few
  instants (task 1: fixed around the hovering leader; task 2: carried by it);
* ``ipf.png`` (Fig. 2.12): ``|H|`` at every robot against time, log scale, with the decay ``exp(-lambda_1 t)``
  of the reference flow for comparison;
* ``tracking_errors.png`` (Fig. 2.14): the robot-frame errors (2.23) ``e_x``, ``e_y``, ``e_theta``;
* the figures the plants declare: UGV velocities (Fig. 2.15) and torques (Fig. 2.16), the quadrotor's
  altitude and attitude errors and its thrust and torques (Fig. 2.13).  A declared figure of a signal only
  the leader records (the quadrotor's altitude and attitude errors: the robots have no attitude) is drawn
  for the leader, not for the followers (whose lines would all be missing).
"""

from __future__ import annotations

import pathlib

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from ..enums import FigureSet
from ..plants.base import declared_signals
from .plots import (
    _component_figure,
    _decimate,
    _figure,
    _legend,
    _lines,
    _thin,
    _unit,
    _values,
    _view,
    declared_figures,
    write_figures,
)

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


def _tracking_errors(v) -> Figure:
    """The robot-frame errors (2.23), one subplot per component, labelled with their own units (m, m, rad)."""
    fig = _component_figure(
        v,
        "tracking_error",
        "Robot-frame tracking errors $e_x, e_y$ [m], $e_\\theta$ [rad] (2.23) (cf. Fig. 2.14)",
        "e_j",
    )
    units = [u.strip() for u in str(v.ds["tracking_error"].attrs.get("units", "")).split(",")]
    for ax, label, unit in zip(fig.axes, ("e_x", "e_y", "e_\\theta"), units):
        ax.set_ylabel(f"${label}$ [{unit}]")
    return fig


def _leader_only(ds: xr.Dataset) -> dict[str, str]:
    """``{figure stem: signal}`` of the declared figures whose signal has values for the leader only."""
    out = {}
    for signal in declared_signals(ds.data_vars):
        values = ds[signal.name].values
        if signal.figure is not None and np.isfinite(values[:, 0]).any() and not np.isfinite(values[:, 1:]).any():
            out[signal.figure.stem] = signal.name
    return out


def _leader_figure(v, name: str, title: str, symbol: str) -> Figure:
    """One subplot per component of the leader's signal ``name`` (cf. Fig. 2.13: the UAV leader's errors)."""
    da = v.ds[name]
    dims = [d for d in da.dims if d not in ("time", "agent")]
    vals = _values(da, "time", "agent", *dims) if dims else _values(da, "time", "agent")[:, :, None]
    title = title.split(" (cf.")[0] + " of the quadrotor leader (cf. Fig. 2.13)"
    fig = _figure(v, title, vals.shape[2], note="")
    axes = fig.subplots(vals.shape[2], 1, sharex=True, squeeze=False)[:, 0]
    labels = [str(c) for c in da[dims[0]].values] if dims else [name]
    for j, ax in enumerate(axes):
        ax.plot(*_decimate(v.t, vals[:, 0, j]), "k-", lw=1.3, label="leader")
        ax.set_ylabel(f"${symbol}[{j}]$ [{_unit(v.ds, name, j)}]\n({labels[j]})")
        ax.axvline(float(v.ds.attrs.get("switch_time", np.nan)), color="0.5", lw=1, ls=":")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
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
        ("tracking_errors", True, lambda: _tracking_errors(v)),
    ]
    leader_only = _leader_only(v.ds)
    signals = {s.figure.stem: s for s in declared_signals(v.ds.data_vars) if s.figure is not None}
    for stem, present, make in declared_figures(v):
        if stem in leader_only:
            f = signals[stem].figure
            make = lambda name=leader_only[stem], f=f: _leader_figure(v, name, f.title, f.symbol)  # noqa: E731
        figures.append((stem, present, make))
    return write_figures(figures, directory, which, SUMMARY)
