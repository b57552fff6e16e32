"""PNG figures of a simulated time-varying formation (TVF) tracking run.

The figures mirror those of A. Allam (2021), chapter 4, Figs. 4.7-4.12:
agent trajectories, TVF tracking errors, distributed observer states,
local-observer errors, adaptive coupling weights and control inputs.

The module depends only on numpy, xarray and matplotlib.  It builds
:class:`matplotlib.figure.Figure` objects directly on an Agg canvas, so no
global pyplot state or interactive backend is involved.

Drawing costs what a line has points, and a figure about 1000 pixels wide shows
no more than a few thousand of them: a time series longer than `MAX_POINTS`
samples is drawn from the smallest and the largest value of each of
``MAX_POINTS // 2`` runs of consecutive samples (:func:`_decimate`), so a peak,
however short, is still drawn at its height; paths in the plane or in space are
thinned evenly (:func:`_thin`).  Shorter runs are drawn sample for sample.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba_array
from matplotlib.figure import Figure

from ..enums import FigureSet
from ..io.atomic import atomic_file
from ..plants.base import SignalRole, declared_signals
from ..plants.registry import plant_entry, registered_kinds
from .positions import world_positions

__all__ = ["plot_tvf_run", "plot_delay_margin", "declared_figures", "SUMMARY"]

MAX_LINES = 50
"""Most followers (or edges) drawn in one figure; more are evenly subsampled."""
MAX_LEGEND = 12
"""A legend is drawn only when at most this many lines are shown."""
MAX_POINTS = 4000
"""Most points drawn per line: longer time series are decimated by their extremes (:func:`_decimate`),
longer paths thinned evenly (:func:`_thin`); the first and the last sample are always drawn."""
DPI = 120
SUMMARY = ("trajectories", "tracking_errors")
"""The figures of :attr:`~formationkit.enums.FigureSet.SUMMARY` (Figs. 4.7 and 4.8)."""


@dataclass(frozen=True)
class _View:
    """What every figure needs: the (thinned) run and the followers shown."""

    ds: xr.Dataset  # the leader (position 0 along ``agent``) and the followers drawn, every saved time
    t: np.ndarray
    labels: list[str]  # one per follower drawn
    note: str  # e.g. "50 of 10000 followers shown", or ""


def _pick(count: int) -> np.ndarray:
    """Return at most `MAX_LINES` evenly spread positions in ``range(count)``."""
    if count <= MAX_LINES:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, MAX_LINES).round().astype(int))


def _note(shown: int, count: int, what: str) -> str:
    return f"{shown} of {count} {what} shown, evenly chosen" if shown < count else ""


def _decimate(t: np.ndarray, y: np.ndarray, points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` that draw the time series ``y`` against ``t`` with at most about ``points`` points per line.

    Parameters
    ----------
    t : (T,) array
        Times [s].
    y : (T,) or (T, L) array
        One series per column; NaN where nothing is drawn.
    points : int
        The most points drawn per line (plus the first and last sample).

    Returns
    -------
    x, y : arrays
        ``t, y`` themselves when ``T <= points``.  Otherwise the samples are cut into
        ``points // 2`` buckets of consecutive times and each line keeps, per bucket, its smallest
        and its largest value in time order (NaN only where a bucket holds nothing else), then
        the first and last sample: ``(2 * buckets + 2,)`` or ``(2 * buckets + 2, L)`` arrays, ``x``
        column-matched to ``y`` (each line has its own times).  A bucket is narrower than a
        pixel of the figure, so the line's envelope, its peaks included, is drawn as is.
    """
    n = len(t)
    if n <= points:
        return t, y
    one = y.ndim == 1
    y2 = y[:, None] if one else y
    width = -(-n // max(1, points // 2))  # samples per bucket
    buckets = -(-n // width)
    padded = np.full((buckets * width, y2.shape[1]), np.nan)
    padded[:n] = y2
    blocks = padded.reshape(buckets, width, y2.shape[1])
    finite = np.isfinite(blocks)
    low = np.where(finite, blocks, np.inf).argmin(axis=1)  # (buckets, L); an all-NaN bucket gives 0
    high = np.where(finite, blocks, -np.inf).argmax(axis=1)
    start = (np.arange(buckets) * width)[:, None]
    first, second = start + np.minimum(low, high), start + np.maximum(low, high)
    idx = np.stack([first, second], axis=1).reshape(2 * buckets, y2.shape[1])
    idx = np.clip(idx, 0, n - 1)
    edge = np.zeros((1, y2.shape[1]), dtype=idx.dtype)
    idx = np.concatenate([edge, idx, edge + n - 1])
    x_out = np.asarray(t)[idx]
    y_out = np.take_along_axis(y2, idx, axis=0)
    return (x_out[:, 0], y_out[:, 0]) if one else (x_out, y_out)


def _thin(path: np.ndarray, points: int = MAX_POINTS) -> np.ndarray:
    """At most about ``points`` evenly spaced samples of ``path(time, ...)`` (a path in the plane or in
    space, where extremes in time mean nothing), the last sample always kept."""
    n = len(path)
    if n <= points:
        return path
    return path[np.unique(np.r_[np.arange(0, n, -(-n // points)), n - 1])]


def _values(da: xr.DataArray, *dims: str) -> np.ndarray:
    """Return `da` as floats with axes ordered as `dims`; non-finite -> NaN."""
    a = np.asarray(da.transpose(*dims).values, dtype=float)
    return np.where(np.isfinite(a), a, np.nan)


def _positions_model(kinds: set[str]) -> bool:
    """Whether every kind's registry entry says its formation-level model is positions and velocities
    (:attr:`~formationkit.plants.registry.PlantEntry.positions`); unknown kinds are not."""
    known = set(registered_kinds())
    return bool(kinds) and all(k in known and plant_entry(k, where="kind").positions for k in kinds)


def _unit(ds: xr.Dataset, name: str, j: int | None = None) -> str:
    """The unit of component ``j`` of the model variable ``name`` (``x``, ``y``, ``u``, errors, observer states).

    Teams of vehicles whose registry entries say so (``positions``) expose a double integrator: the first half of a state are
    positions [m], the second velocities [m/s], outputs are positions [m] and inputs accelerations [m/s^2].
    A linear agent's units are those of its matrices A, B, C, which formationkit does not know: the
    variable's ``units`` attribute when it names one, else ``model units``.  A signal a plant declares
    (:class:`~formationkit.plants.base.Signal`) has its own unit.
    """
    attrs = ds[name].attrs if name in ds else {}
    if attrs.get("fk_signal"):  # a plant's declared signal carries its own unit
        unit = str(attrs.get("units", ""))
        return "-" if unit in ("", "1") else unit
    kinds = set(map(str, ds["kind"].values)) if "kind" in ds.coords else set()
    if _positions_model(kinds):
        if name in ("y", "output_error"):
            return "m"
        if name == "u":
            return "m/s$^2$"
        n = ds.sizes.get("component", 0)
        return "m" if j is None or j < n // 2 else "m/s"
    units = str(ds[name].attrs.get("units", "")) if name in ds else ""
    return units if units and units not in ("SI", "1") else "model units"


def _snapshots(v: _View, count: int = 4) -> Figure:
    """3-D positions of the fleet at a few instants, with the desired formation (cf. Fig. 4.13)."""
    pos, _ = world_positions(v.ds)
    h = _values(v.ds["h"], "time", "agent", "component")
    idx = np.unique(np.linspace(0, len(v.t) - 1, count).round().astype(int))
    fig = _figure(v, "Position snapshots of the fleet and the target (cf. Fig. 4.13)", 1, width=4.0 * len(idx))
    for k, ti in enumerate(idx):
        ax = fig.add_subplot(1, len(idx), k + 1, projection="3d")
        ax.plot(*_thin(pos[: ti + 1, 0]).T, "k-", lw=1)
        ax.scatter(*pos[ti, 0], c="k", marker="*", s=80, label="target")
        ax.scatter(
            *pos[ti, 1:].T,
            c=_COLORS[: pos.shape[1] - 1] if pos.shape[1] - 1 <= len(_COLORS) else "C0",
            s=25,
            label="followers",
        )
        desired = pos[ti, 0][None, :] + np.column_stack([h[ti, 1:, :2], np.zeros(pos.shape[1] - 1)])
        ring = np.vstack([desired, desired[:1]])
        ax.plot(*ring.T, "k:", lw=1, label="desired")
        ax.set_title(f"t = {v.t[ti]:.1f} s", fontsize="small")
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        ax.set_zlabel("Z [m]")
        if k == 0:
            ax.legend(fontsize="x-small", loc="upper left")
    return fig


_COLORS = [f"C{k}" for k in range(10)]


def _view(ds: xr.Dataset) -> _View:
    followers = ds.sizes["agent"] - 1
    shown = 1 + _pick(followers)
    ds = ds.isel(agent=np.r_[0, shown])  # leader + drawn followers: keeps large runs cheap
    return _View(
        ds=ds,
        t=np.asarray(ds["time"].values, dtype=float),
        labels=[f"agent {a}" for a in ds["agent"].values[1:]],
        note=_note(shown.size, followers, "followers"),
    )


def _figure(v: _View, title: str, rows: int, width: float = 8.0, note: str | None = None) -> Figure:
    """Create a figure whose title names the figure, the run and any subsampling."""
    attrs = v.ds.attrs
    run = f"{attrs.get('scenario', '')}, protocol {attrs.get('protocol', '?')}, {attrs.get('status', '?')}"
    note = v.note if note is None else note
    fig = Figure(figsize=(width, 1.2 + 2.2 * rows), layout="constrained")
    FigureCanvasAgg(fig)  # rendered by Agg, whatever backend the process has chosen
    fig.suptitle(f"{title}\n{run}" + (f" ({note})" if note else ""))
    return fig


def _lines(ax: Axes, x: np.ndarray, y: np.ndarray, labels: list[str]) -> list:
    """Draw one line per column of `y`: a time series against the times `x` (1-D, decimated by
    :func:`_decimate`), or a path whose coordinates are the column-matched `x` and `y` (2-D, thinned by
    :func:`_thin`)."""
    x, y = _decimate(x, y) if np.ndim(x) == 1 else (_thin(x), _thin(y))
    lines = ax.plot(x, y, lw=0.8 if len(labels) > MAX_LEGEND else 1.3)
    for line, label in zip(lines, labels):
        line.set_label(label)
    return lines


def _legend(ax: Axes, shown: int, loc: str = "upper right") -> None:
    if shown <= MAX_LEGEND:
        ax.legend(loc=loc, fontsize="small", ncol=min(4, 1 + shown // 4))


def _component_figure(v: _View, name: str, title: str, symbol: str, *, leader: bool = False, extra: int = 0) -> Figure:
    """One subplot per component of ``name(time, agent, *)``, one line per follower.

    `extra` further (empty) subplots are appended below for the caller to fill.
    """
    da = v.ds[name]
    dims = [d for d in da.dims if d not in ("time", "agent")]
    vals = _values(da, "time", "agent", *dims) if dims else _values(da, "time", "agent")[:, :, None]
    count = vals.shape[2]
    fig = _figure(v, title, count + extra)
    axes = fig.subplots(count + extra, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes[:count]):
        _lines(ax, v.t, vals[:, 1:, j], v.labels)
        if leader:
            ax.plot(*_decimate(v.t, vals[:, 0, j]), "k--", lw=2, label="leader")
        ax.set_ylabel(f"${symbol}[{j}]$ [{_unit(v.ds, name, j)}]")
        ax.grid(alpha=0.3)
    _legend(axes[0], len(v.labels))
    axes[-1].set_xlabel("time [s]")
    return fig


def _endpoints(ax: Axes, paths: np.ndarray, colors: np.ndarray) -> None:
    """Mark start (circle) and end (square) of ``paths(time, line, coordinate)``."""
    ax.scatter(*paths[0].T, c=colors, marker="o", s=25, zorder=3, label="start")
    ax.scatter(*paths[-1].T, c=colors, marker="s", s=25, zorder=3, label="end")


def _formation(ax: Axes, points: np.ndarray, colors: np.ndarray) -> None:
    """Draw desired positions ``points(follower, coordinate)`` as a closed polygon."""
    ax.plot(*np.vstack([points, points[:1]]).T, ":", color="0.35", lw=1.2, label="desired formation at $t_f$")
    ax.scatter(*points.T, facecolors="none", edgecolors=colors, marker="o", s=80, lw=1.5, zorder=4)


def _trajectories(v: _View) -> Figure:
    ds = v.ds
    three_d = ds.sizes["component"] == 3
    fig = _figure(v, "Agent trajectories (cf. Fig. 4.7)", 2, width=14.0 if three_d else 8.0)
    ax = fig.add_subplot(1, 2 if three_d else 1, 1)
    y = _values(ds["y"], "time", "agent", "output")
    desired = y[-1, 1:] - _values(ds["output_error"], "time", "agent", "output")[-1, 1:]  # y_0 + C h_i
    if y.shape[2] >= 2:
        colors = to_rgba_array([line.get_color() for line in _lines(ax, y[:, 1:, 0], y[:, 1:, 1], v.labels)])
        ax.plot(*_thin(y[:, 0, :2]).T, "k-", lw=2.5, label="leader")
        _endpoints(ax, y[:, :, :2], np.vstack([to_rgba_array("k"), colors]))
        _formation(ax, desired[:, :2], colors)
        unit = _unit(ds, "y")
        ax.set(xlabel=f"$y_i[0]$ [{unit}]", ylabel=f"$y_i[1]$ [{unit}]", title="outputs $y_i$ in the output plane")
        ax.set_aspect("equal", adjustable="datalim")
    else:
        colors = to_rgba_array([line.get_color() for line in _lines(ax, v.t, y[:, 1:, 0], v.labels)])
        ax.plot(*_decimate(v.t, y[:, 0, 0]), "k-", lw=2.5, label="leader")
        ax.scatter(
            np.full(len(v.labels), v.t[-1]),
            desired[:, 0],
            facecolors="none",
            edgecolors=colors,
            s=80,
            lw=1.5,
            zorder=4,
            label="desired $y_0 + C h_i$ at $t_f$",
        )
        ax.set(xlabel="time [s]", ylabel=f"$y_i$ [{_unit(ds, 'y')}]", title="outputs $y_i$")
    ax.grid(alpha=0.3)
    _legend(ax, len(v.labels), loc="best")
    if three_d:
        ax3 = fig.add_subplot(1, 2, 2, projection="3d")
        x = _values(ds["x"], "time", "agent", "component")
        for k, color in enumerate(colors, start=1):
            ax3.plot(*_thin(x[:, k]).T, color=color, lw=1.0)
        ax3.plot(*_thin(x[:, 0]).T, "k-", lw=2.5)
        _endpoints(ax3, x, np.vstack([to_rgba_array("k"), colors]))
        _formation(ax3, x[-1, 0] + _values(ds["h"], "time", "agent", "component")[-1, 1:], colors)  # x_0 + h_i
        ax3.set(
            xlabel=f"$x_i[0]$ [{_unit(ds, 'x', 0)}]",
            ylabel=f"$x_i[1]$ [{_unit(ds, 'x', 1)}]",
            zlabel=f"$x_i[2]$ [{_unit(ds, 'x', 2)}]",
            title="states $x_i$",
        )
    return fig


def _tracking_errors(v: _View) -> Figure:
    fig = _component_figure(v, "state_error", "TVF tracking errors $x_i - x_0 - h_i$ (cf. Fig. 4.8)", "e_i", extra=1)
    ax = fig.axes[-1]
    err = _values(v.ds["output_error"], "time", "agent", "output")[:, 1:]
    norm = np.sqrt(np.sum(err**2, axis=2))  # NaN stays NaN
    norm[~(norm > 0)] = np.nan  # log axis: drop zeros and NaN alike
    _lines(ax, v.t, norm, v.labels)
    ax.set_ylabel(rf"$\|y_i - y_0 - C h_i\|$ [{_unit(v.ds, 'output_error')}]")
    ax.set_xlabel("time [s]")
    if np.isfinite(norm).any():
        ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    return fig


def _coupling(v: _View) -> Figure:
    ds = v.ds
    if "c" in ds:
        fig = _figure(v, "Adaptive coupling weights $c_i$ (cf. Fig. 4.11)", 1)
        ax = fig.subplots()
        _lines(ax, v.t, _values(ds["c"], "time", "agent")[:, 1:], v.labels)
        ax.set_ylabel("$c_i$ [-]")
        shown = len(v.labels)
    else:
        count = ds.sizes["edge"]
        pick = _pick(count)
        src = ds["edge_source"].values[pick] if "edge_source" in ds.coords else pick
        dst = ds["edge_target"].values[pick] if "edge_target" in ds.coords else pick
        labels = [f"edge {s}\u2192{d}" for s, d in zip(src, dst)]
        fig = _figure(
            v, "Adaptive edge coupling weights $c_{ij}$ (cf. Fig. 4.11)", 1, note=_note(len(pick), count, "edges")
        )
        ax = fig.subplots()
        _lines(ax, v.t, _values(ds["c_edge"], "time", "edge")[:, pick], labels)
        ax.set_ylabel("$c_{ij}$ [-]")
        shown = len(pick)
    ax.set_xlabel("time [s]")
    ax.grid(alpha=0.3)
    _legend(ax, shown)
    return fig


def _save(fig: Figure, path: pathlib.Path, overwrite: bool = True) -> pathlib.Path:
    """Write `fig` to a temporary file next to `path`, then move it into place."""
    try:
        with atomic_file(path, ".png", overwrite=overwrite) as tmp:
            fig.savefig(tmp, format="png", dpi=DPI)
    finally:
        fig.clear()
    return path


def write_figures(
    figures: list, directory: pathlib.Path | str, which: FigureSet | str, summary: tuple[str, ...]
) -> list[pathlib.Path]:
    """Draw and write the figures ``(stem, present, make)`` that ``which`` selects, in their order.

    :attr:`~formationkit.enums.FigureSet.ALL` writes every present figure, ``SUMMARY`` those whose stem is
    in ``summary``, ``NONE`` nothing (and creates no directory).  Only the figures written are drawn.
    """
    which = FigureSet(which)
    chosen = [(name, make) for name, present, make in figures if present]
    if which is not FigureSet.ALL:
        chosen = [(name, make) for name, make in chosen if which is FigureSet.SUMMARY and name in summary]
    if not chosen:
        return []
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    return [_save(make(), directory / f"{name}.png") for name, make in chosen]


def plot_tvf_run(
    ds: xr.Dataset, directory: pathlib.Path | str, which: FigureSet | str = FigureSet.ALL
) -> list[pathlib.Path]:
    """Write the PNG figures of one simulation run.

    Parameters
    ----------
    ds : xarray.Dataset
        Run results with dimensions ``time``, ``agent`` (0 = leader),
        ``component``, ``output``, ``input`` (and optionally ``edge``); data
        variables ``x``, ``y``, ``h``, ``u``, ``output_error``, ``state_error``
        and, depending on the protocol, ``v``, ``local_observer_error``, ``c``
        or ``c_edge``; attributes ``scenario``, ``protocol`` and ``status``.
    directory : pathlib.Path or str
        Output directory; created if missing.  Existing files are replaced
        atomically.
    which : FigureSet or str
        ``"all"`` (the default), ``"summary"`` (:data:`SUMMARY`: trajectories and
        tracking errors) or ``"none"``.

    Returns
    -------
    list of pathlib.Path
        The written files, a subset (in this order) of ``trajectories.png``,
        ``tracking_errors.png``, ``observer.png``, ``local_observer.png``,
        ``coupling.png`` and ``inputs.png``, then the figures the plants' signals
        declare (:class:`~formationkit.plants.base.FigureSpec`); figures whose
        data are absent are skipped.

    Notes
    -----
    With more than `MAX_LINES` followers (or edges) only that many, evenly
    chosen, are drawn, and the figure title says so.  Time series longer than
    `MAX_POINTS` samples are decimated by their extremes (:func:`_decimate`).
    """
    v = _view(ds)
    figures = [
        ("trajectories", True, lambda: _trajectories(v)),
        ("tracking_errors", True, lambda: _tracking_errors(v)),
        (
            "observer",
            "v" in ds,
            lambda: _component_figure(v, "v", "Distributed observer states $v_i$ (cf. Fig. 4.9)", "v_i"),
        ),
        (
            "local_observer",
            "local_observer_error" in ds,
            lambda: _component_figure(
                v, "local_observer_error", "Local-observer errors $w_i - q_i$ (cf. Fig. 4.10)", "(w_i - q_i)"
            ),
        ),
        ("coupling", "c" in ds or "c_edge" in ds, lambda: _coupling(v)),
        ("inputs", True, lambda: _component_figure(v, "u", "Control inputs $u_i$ (cf. Fig. 4.12)", "u_i", leader=True)),
    ]
    figures += declared_figures(v)
    return write_figures(figures, directory, which, SUMMARY)


def declared_figures(v: _View) -> list:
    """``(stem, present, make)`` of the figures the plants' signals declare (snapshots for a position)."""
    figures = []
    for signal in declared_signals(v.ds.data_vars):
        if signal.role is SignalRole.POSITION and "h" in v.ds:
            figures.append(("snapshots", True, lambda: _snapshots(v)))
        if signal.figure is not None:
            f = signal.figure
            figures.append(
                (
                    f.stem,
                    True,
                    lambda name=signal.name, f=f: _component_figure(v, name, f.title, f.symbol, leader=f.leader),
                )
            )
    return figures


def plot_delay_margin(curves: dict, band: float, path: str | pathlib.Path, *, overwrite: bool = True) -> pathlib.Path:
    """Final output error against a uniform delay, one line per delay kind (``formationkit delay-margin``).

    Parameters
    ----------
    curves : dict
        ``{"output_delay": [(delay [s], final error, status), ...], "input_delay": [...]}``.
    band : float
        The error that counts as settled, drawn as a horizontal line.
    path : path-like
        The PNG to write (atomically; parents are created).
    overwrite : bool
        Whether an existing file may be replaced.

    Diverged runs (no final error) are marked with a red x above the band; degraded runs
    (finished, :func:`formationkit.analysis.metrics.degradation`) are drawn with their error.
    """
    fig = Figure(figsize=(7.0, 4.0), dpi=DPI)
    ax = fig.add_subplot()
    diverged_label = "diverged (no final error)"
    for which, points in curves.items():
        pts = sorted(points)
        d = np.array([p[0] for p in pts]) * 1e3
        e = np.array(
            [p[1] if p[2] in ("finished", "degraded") and p[1] is not None else np.nan for p in pts], dtype=float
        )
        ax.semilogy(d, e, "o-", label=which.replace("_", " "))
        bad = [p[0] * 1e3 for p in pts if p[2] == "diverged"]
        if bad:
            ax.plot(bad, [band * 10] * len(bad), "x", color="red", label=diverged_label)
            diverged_label = None
    ax.axhline(band, color="black", ls="--", lw=1, label=f"settled band {band:g}")
    ax.set_xlabel("uniform delay [ms]")
    ax.set_ylabel("final max ||y_i - y_0 - C h_i|| [output units]")
    ax.set_title("Delay margin: final error against delay")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return _save(fig, pathlib.Path(path), overwrite)
