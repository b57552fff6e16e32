"""A run directory, as ``formationkit run SCENARIO -o DIR`` writes it: the one place that knows its file names.

::

    DIR/
      scenario.resolved.toml   the scenario with every default filled in (``formationkit run DIR/...`` reruns it)
      plan.json                the design (``formationkit check --json``)
      trajectory.nc            the run (netCDF, :class:`~formationkit.sim.trajectory.Trajectory`'s Dataset)
      metrics.json             its metrics (:func:`formationkit.evaluate`)
      figures/*.png            its figures (:func:`formationkit.plot_run`)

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

    def looks_like_a_run(self) -> bool:
        """True if the path is a directory with at least one of :attr:`FILES`."""
        return self.path.is_dir() and any((self.path / name).exists() for name in self.FILES)
