"""Animations of a saved run: the fleet, the leader, the desired formation and trails.

Reads ``trajectory.nc`` of a run directory (never re-simulates).  Runs whose
plants declare a position signal (:class:`~formationkit.plants.base.SignalRole`)
are drawn in 3-D from it (nodes of plants without one at their output plane's
``Z = 0``); other runs in their output plane.  The view follows the leader.  Writes a GIF (Pillow, always available with matplotlib) and an
MP4 (H.264 through matplotlib's ``FFMpegWriter`` with the ffmpeg binary of ``imageio-ffmpeg``,
so no system ffmpeg is needed), each to a temporary name first.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import matplotlib
import numpy as np
import xarray as xr
from matplotlib import animation
from matplotlib.figure import Figure

from ..errors import FormationError, InputFileError, OutputError
from ..io.atomic import atomic_file
from ..io.netcdf import read_dataset
from ..io.run_directory import RunDirectory
from .positions import desired_formation, world_positions

__all__ = ["animate_run", "ffmpeg_executable"]


def _positions(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(positions (T, N+1, 3), desired (T, k, 3), three_d)`` of a run's Dataset
    (:func:`~formationkit.viz.positions.world_positions`, :func:`~formationkit.viz.positions.desired_formation`)."""
    pos, three_d = world_positions(ds)
    return pos, desired_formation(ds, pos), three_d


def _check_run(ds: xr.Dataset, path: Path) -> None:
    """Refuse a netCDF file that is not a formationkit trajectory, naming what it lacks."""
    missing = [d for d in ("time", "agent") if d not in ds.dims]
    if not missing and "curve" not in ds:
        missing = [v for v in ("y", "output_error") if v not in ds]
    if missing:
        raise InputFileError(
            f"{path}: not a formationkit trajectory (it lacks {', '.join(missing)}); "
            "animate a directory written by 'formationkit run'"
        )
    if ds.sizes["time"] < 2 or ds.sizes["agent"] < 2:
        raise InputFileError(
            f"{path}: {ds.sizes['time']} saved time(s) and {ds.sizes['agent']} node(s); an "
            "animation needs at least 2 of each"
        )


def ffmpeg_executable() -> str | None:
    """The ffmpeg binary shipped with ``imageio-ffmpeg`` (else one on the PATH); None if there is none."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError, OSError):
        return shutil.which("ffmpeg")


def animate_run(
    run_dir: str | Path,
    *,
    frames: int = 150,
    fps: int = 15,
    trail: float = 5.0,
    mp4: bool = True,
    overwrite: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Render ``run_dir/animation.gif`` and ``run_dir/animation.mp4`` from ``run_dir/trajectory.nc``.

    Parameters
    ----------
    run_dir : str or Path
        The run's output directory (``formationkit run SCENARIO -o run_dir``), holding
        ``trajectory.nc``; the animations are written there.
    frames : int
        Number of frames (the run is subsampled evenly).
    fps : int
        Frames per second.
    trail : float
        Length of the trails [s].
    mp4 : bool
        Also write the MP4 (skipped, with the GIF still written, where no ffmpeg exists).
    overwrite : bool
        Whether existing animations may be replaced.
    progress : callable, optional
        ``progress(frame, total)`` while writing.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    FormationError
        If the directory holds no ``trajectory.nc``.
    InputFileError
        If ``trajectory.nc`` is unreadable or not a formationkit trajectory.
    OutputError
        If an animation exists and ``overwrite`` is False, or cannot be written.
    """
    run_dir = Path(run_dir)
    path = RunDirectory(run_dir).trajectory
    if not path.is_file():
        raise FormationError(f"{run_dir}: no trajectory.nc here (run 'formationkit run SCENARIO -o {run_dir}' first)")
    try:
        ds = read_dataset(path)
    except FormationError as exc:
        raise InputFileError(str(exc)) from None
    _check_run(ds, path)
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
    trails = [ax.plot([], [], *([[]] if three_d else []), "-", color=colors[i], lw=1, alpha=0.6)[0] for i in range(n_f)]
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
            set_data(trails[i], coords(pos[start : k + 1, i + 1]))
        closed = np.vstack([desired[k], desired[k][:1]])
        set_data(ring, coords(closed))
        title.set_text(f"{scenario}  t = {t[k]:.1f} s")
        return [leader, ring, title, *followers, *trails]

    anim = animation.FuncAnimation(fig, draw, frames=len(idx), blit=False)
    written = []
    callback = None if progress is None else (lambda i, n: progress(i + 1, n))
    writers = [("animation.gif", animation.PillowWriter(fps=fps))]
    ffmpeg = ffmpeg_executable() if mp4 else None
    if ffmpeg is not None:
        matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg
        # yuv420p: H.264 that every player opens; even pixel sizes are guaranteed by 7 x 6 in at 100 dpi
        writers.append(
            ("animation.mp4", animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"]))
        )
    for name, writer in writers:
        target = run_dir / name
        if not overwrite and target.exists():
            raise OutputError(f"{target} already exists; pass --overwrite to replace it")
        with atomic_file(target, target.suffix, overwrite=overwrite) as tmp:
            anim.save(tmp, writer=writer, progress_callback=callback)
        written.append(target)
    return written
