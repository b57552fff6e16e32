"""A run directory, as ``formationkit run SCENARIO -o DIR`` writes it: the one place that knows its file names.

::

    DIR/
      scenario.resolved.toml   the scenario with every default filled in (``formationkit run DIR/...`` reruns it)
      plan.json                the design (``formationkit check --json``)
      trajectory.nc            the run (netCDF, :class:`~formationkit.sim.trajectory.Trajectory`'s Dataset)
      metrics.json             its metrics (:func:`formationkit.evaluate`)
      figures/*.png            its figures (:func:`formationkit.plot_run`)
      viewer.html, report.html, animation.gif, animation.mp4
                               written into it later by ``view``, ``report`` and ``animate``

The directory is written under a temporary name and renamed into place
(:func:`~formationkit.io.atomic.atomic_directory`), so a directory with these names is a finished run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["RunDirectory"]


@dataclass(frozen=True)
class RunDirectory:
    """The files of one run directory.

    Attributes
    ----------
    path : pathlib.Path
        The directory.
    """

    path: Path

    SCENARIO = "scenario.resolved.toml"
    PLAN = "plan.json"
    TRAJECTORY = "trajectory.nc"
    METRICS = "metrics.json"
    FIGURES = "figures"
    FILES = (SCENARIO, PLAN, TRAJECTORY, METRICS)
    """The files a finished run directory holds (beside ``figures/``, which ``--no-figures`` leaves out)."""
    DERIVED = ("viewer.html", "report.html", "animation.gif", "animation.mp4")
    """Files ``view``, ``report`` and ``animate`` write into a run directory by default."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))

    @property
    def scenario(self) -> Path:
        """``scenario.resolved.toml``."""
        return self.path / self.SCENARIO

    @property
    def plan(self) -> Path:
        """``plan.json``."""
        return self.path / self.PLAN

    @property
    def trajectory(self) -> Path:
        """``trajectory.nc``."""
        return self.path / self.TRAJECTORY

    @property
    def metrics(self) -> Path:
        """``metrics.json``."""
        return self.path / self.METRICS

    @property
    def figures(self) -> Path:
        """``figures/``."""
        return self.path / self.FIGURES

    def figure_files(self) -> tuple[Path, ...]:
        """The PNG figures, sorted by name (none when there is no ``figures/``)."""
        return tuple(sorted(self.figures.glob("*.png"))) if self.figures.is_dir() else ()

    def derived_files(self) -> tuple[Path, ...]:
        """The :attr:`DERIVED` files present (a rerun with ``--overwrite`` removes them with the run)."""
        return tuple(self.path / name for name in self.DERIVED if (self.path / name).is_file())

    def foreign_entries(self) -> list[str]:
        """What in the directory formationkit does not write there (relative names, sorted).

        A run directory holds :attr:`FILES`, ``figures/*.png`` and :attr:`DERIVED`, and hidden
        temporaries of formationkit's own naming; anything else (a directory, a symlink where a file
        belongs, ``notes.txt``) is the user's, and ``run --overwrite`` refuses to delete it.
        """
        from .atomic import is_temporary_name

        known = set(self.FILES) | set(self.DERIVED)
        foreign = []
        for entry in sorted(self.path.iterdir()):
            name = entry.name
            if is_temporary_name(name):
                continue
            if name == self.FIGURES and entry.is_dir() and not entry.is_symlink():
                foreign.extend(
                    f"{self.FIGURES}/{f.name}"
                    for f in sorted(entry.iterdir())
                    if not (f.suffix == ".png" and f.is_file() and not f.is_symlink()) and not is_temporary_name(f.name)
                )
            elif name not in known or entry.is_symlink() or not entry.is_file():
                foreign.append(name + ("/" if entry.is_dir() and not entry.is_symlink() else ""))
        return foreign

    def looks_like_a_run(self) -> bool:
        """True if the path is a directory with at least one of :attr:`FILES`."""
        return self.path.is_dir() and any((self.path / name).exists() for name in self.FILES)
