"""Animations of a saved run: the fleet, the leader, the desired formation and trails.

Reads ``trajectory.nc`` of a run directory (never re-simulates).  Runs whose
plants declare a position signal (:class:`~formationkit.plants.base.SignalRole`)
are drawn in 3-D from it (nodes of plants without one at their output plane's
``Z = 0``); other runs in their output plane.  The view follows the leader.  Writes a GIF (Pillow, always available with matplotlib) and an
MP4 where ``ffmpeg`` is on the PATH, each to a temporary name first.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib import animation
from matplotlib.figure import Figure

from ..errors import FormationError
from ..io.atomic import atomic_file
from ..io.netcdf import read_dataset
from .positions import world_positions

__all__ = ["animate_run"]


def _positions(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(positions (T, N+1, 3), desired (T, k, 3), three_d)`` from a run's Dataset.

    ``desired`` is the desired formation drawn as a closed ring: the leader plus ``h_i`` (chapter 4), or
    the desired curve itself (``curve``: chapter 2's at ``Z = 0``, chapter 3's in space).
    """
    pos, three_d = world_positions(ds)
    if "curve" in ds:
        curve = ds["curve"].values
        if curve.shape[2] == 2:                      # a curve in the ground plane (chapter 2)
            curve = np.concatenate([curve, np.zeros(curve.shape[:2] + (1,))], axis=2)
        return pos, curve, three_d
    offsets = ds["y"].values[:, 1:, :2] - ds["output_error"].values[:, 1:, :2] - ds["y"].values[:, :1, :2]
    desired = np.repeat(pos[:, :1, :], pos.shape[1] - 1, axis=1).copy()
    desired[..., : offsets.shape[2]] += offsets
    return pos, desired, three_d


def animate_run(run_dir: str | Path, *, frames: int = 150, fps: int = 15, trail: float = 5.0,
                progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """Render ``run_dir/animation.gif`` (and ``.mp4`` with ffmpeg) from ``run_dir/trajectory.nc``.

    Parameters
    ----------
    frames : int
        Number of frames (the run is subsampled evenly).
    trail : float
        Length of the trails [s].
    progress : callable, optional
        ``progress(frame, total)`` while writing.

    Raises
    ------
    FormationError
        If the directory holds no ``trajectory.nc``.
    """
    run_dir = Path(run_dir)
    path = run_dir / "trajectory.nc"
    if not path.is_file():
        raise FormationError(f"{run_dir}: no trajectory.nc here (run 'formationkit run SCENARIO -o {run_dir}' first)")
    ds = read_dataset(path)
    t = ds["time"].values
    pos, desired, three_d = _positions(ds)
    idx = np.unique(np.linspace(0, t.size - 1, max(2, min(frames, t.size))).round().astype(int))
    fig = Figure(figsize=(7, 6), dpi=100)
    ax = fig.add_subplot(projection="3d" if three_d else None)
    lo = np.nanmin(pos.reshape(-1, 3), axis=0) - 1.0
    hi = np.nanmax(pos.reshape(-1, 3), axis=0) + 1.0
    n_f = pos.shape[1] - 1
    colors = [f"C{k % 10}" for k in range(n_f)]
    dims = 3 if three_d else 2

    def coords(a: np.ndarray) -> list[np.ndarray]:
        return [a[..., d] for d in range(dims)]

    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    if three_d:
        ax.set_zlim(lo[2], hi[2])
        ax.set_zlabel("Z [m]")
    else:
        ax.set_aspect("equal", adjustable="box")
    leader = ax.plot(*[[v] for v in pos[0, 0, :dims]], "k*", ms=14, label="leader")[0]
    followers = [ax.plot(*[[v] for v in pos[0, i + 1, :dims]], "o", color=colors[i])[0] for i in range(n_f)]
    trails = [ax.plot([], [], *([[]] if three_d else []), "-", color=colors[i], lw=1, alpha=0.6)[0]
              for i in range(n_f)]
    ring = ax.plot([], [], *([[]] if three_d else []), "k:", lw=1, label="desired formation")[0]
    title = ax.set_title("")
    ax.legend(loc="upper left", fontsize="small")
    scenario = ds.attrs.get("scenario", "")

    def set_data(line, xyz: list[np.ndarray]) -> None:
        line.set_data(xyz[0], xyz[1])
        if three_d:
            line.set_3d_properties(xyz[2])

    # a camera that follows the leader, wide enough for the formation
    half = max(5.0, 1.3 * float(np.nanmax(np.abs(desired[..., :2] - pos[:, :1, :2]))))

    def draw(frame: int):
        k = idx[frame]
        centre = pos[k, 0]
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        set_data(leader, [np.atleast_1d(c) for c in coords(pos[k, 0])])
        start = np.searchsorted(t, t[k] - trail)
        for i in range(n_f):
            set_data(followers[i], [np.atleast_1d(c) for c in coords(pos[k, i + 1])])
            set_data(trails[i], coords(pos[start:k + 1, i + 1]))
        closed = np.vstack([desired[k], desired[k][:1]])
        set_data(ring, coords(closed))
        title.set_text(f"{scenario}  t = {t[k]:.1f} s")
        return [leader, ring, title, *followers, *trails]

    anim = animation.FuncAnimation(fig, draw, frames=len(idx), blit=False)
    written = []
    callback = None if progress is None else (lambda i, n: progress(i + 1, n))
    writers = [("animation.gif", animation.PillowWriter(fps=fps))]
    if shutil.which("ffmpeg"):
        writers.append(("animation.mp4", animation.FFMpegWriter(fps=fps)))
    for name, writer in writers:
        target = run_dir / name
        with atomic_file(target, target.suffix) as tmp:
            anim.save(tmp, writer=writer, progress_callback=callback)
        written.append(target)
    return written
