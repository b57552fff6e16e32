"""Figures of studies, drawn from their result rows (never during the runs)."""

from __future__ import annotations

import pathlib
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from .plots import DPI, _save

__all__ = ["plot_sweep", "plot_convergence", "plot_delay_margins"]

METRIC = "output_error_final_max"


def _numeric(rows: list[dict], key: str) -> np.ndarray | None:
    values = [r.get(key) for r in rows]
    if not values or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return None
    return np.asarray(values, float)


def plot_sweep(
    rows: list[dict], axes: Sequence[str], directory: str | pathlib.Path, metric: str = METRIC
) -> list[pathlib.Path]:
    """One figure per numeric swept key: ``metric`` of every run against the key (``figures/<metric>-vs-<key>.png``).

    Runs that did not finish are drawn as red crosses at the bottom of the axis; the line joins the
    median over the other axes (seeds, other keys) at each value.
    """
    directory = pathlib.Path(directory)
    paths = []
    ok = [r for r in rows if r.get("status") in ("finished", "degraded") and isinstance(r.get(metric), (int, float))]
    bad = [r for r in rows if r not in ok]
    for key in axes:
        x = _numeric(rows, key)
        if x is None or not ok:
            continue
        fig = Figure(figsize=(6.5, 4.0), dpi=DPI, layout="constrained")
        ax = fig.add_subplot()
        xo, yo = np.asarray([r[key] for r in ok], float), np.asarray([r[metric] for r in ok], float)
        ax.plot(xo, yo, "o", alpha=0.6, label="runs")
        levels = np.unique(xo)
        ax.plot(levels, [np.median(yo[xo == v]) for v in levels], "-", color="black", lw=1, label="median")
        if bad:
            floor = np.nanmin(yo[yo > 0]) if np.any(yo > 0) else 1e-12
            ax.plot([r[key] for r in bad], [floor] * len(bad), "x", color="red", label="not finished")
        if np.all(yo > 0):
            ax.set_yscale("log")
        ax.set_xlabel(key)
        ax.set_ylabel(metric)
        ax.set_title(f"{metric} against {key} ({len(rows)} runs)")
        ax.grid(True, alpha=0.3)
        ax.legend()
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in key)
        paths.append(_save(fig, directory / f"{metric}-vs-{safe}.png"))
    return paths


def plot_convergence(rows: list[dict], path: str | pathlib.Path) -> pathlib.Path:
    """Fitted convergence rate of the tracking error against ``lambda_0`` of Lemma 4.2, one point per graph.

    ``rows`` carry ``lambda0``, ``convergence_rate`` and ``mean_in_degree``; the colour is the in-degree.
    """
    use = [r for r in rows if r.get("convergence_rate") is not None and r.get("lambda0") is not None]
    fig = Figure(figsize=(6.5, 4.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    if use:
        lam = np.asarray([r["lambda0"] for r in use], float)
        rate = np.asarray([r["convergence_rate"] for r in use], float)
        deg = np.asarray([r.get("mean_in_degree", np.nan) for r in use], float)
        sc = ax.scatter(lam, rate, c=deg, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="mean in-degree")
    ax.set_xlabel(r"$\lambda_0$ of Lemma 4.2")
    ax.set_ylabel("convergence rate of max ||e_y|| [1/s]")
    ax.set_title(f"Remark 4.28: decay rate against the graph ({len(use)} random graphs)", fontsize=10)
    ax.grid(True, alpha=0.3)
    return _save(fig, pathlib.Path(path))


def plot_delay_margins(rows: list[dict], path: str | pathlib.Path) -> pathlib.Path:
    """Output- and input-delay margins [ms] of each graph of a family, against its ``lambda_0``."""
    fig = Figure(figsize=(6.5, 4.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    rows = [r for r in rows if r.get("output_delay_margin") is not None]
    lam = np.asarray([r["lambda0"] for r in rows], float)
    for which, marker in (("output_delay_margin", "o"), ("input_delay_margin", "s")):
        ax.plot(lam, np.asarray([r[which] for r in rows], float) * 1e3, marker, label=which.replace("_", " "))
    for r in rows:
        ax.annotate(
            r["graph"],
            (r["lambda0"], r["output_delay_margin"] * 1e3),
            fontsize=7,
            textcoords="offset points",
            xytext=(3, 3),
        )
    ax.set_xlabel(r"$\lambda_0$ of Lemma 4.2")
    ax.set_ylabel("largest delay that still settles [ms]")
    ax.set_title("Delay margins over a graph family")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return _save(fig, pathlib.Path(path))
