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

__all__ = ["RunDirectory", "safe_figures", "read_json_object", "PNG_SIGNATURE"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
"""The first eight bytes of every PNG file."""


def safe_figures(figures: Path, root: Path) -> tuple[Path, ...]:
    """The ``*.png`` in ``figures`` that are regular PNG files inside ``root``; the others with a warning.

    Parameters
    ----------
    figures : Path
        The figures directory (``DIR/figures``).
    root : Path
        The directory none of them may lie outside of (``DIR``).

    Returns
    -------
    tuple of Path
        Sorted by name; empty when ``figures`` is missing, not a directory, or a symlink.
    """
    import warnings

    if figures.is_symlink() or not figures.is_dir():
        if figures.is_symlink():
            warnings.warn(f"{figures} is a symlink; its figures are left out", stacklevel=3)
        return ()
    inside = root.resolve()
    kept = []
    for p in sorted(figures.glob("*.png")):
        problem = None
        if p.is_symlink():
            problem = "a symlink"
        elif not p.is_file():
            problem = "not a regular file"
        elif not p.resolve().is_relative_to(inside):
            problem = f"outside {root}"
        else:
            try:
                with open(p, "rb") as f:
                    if f.read(8) != PNG_SIGNATURE:
                        problem = "not a PNG file (no PNG signature)"
            except OSError as exc:
                problem = f"not readable ({exc.strerror or exc})"
        if problem is None:
            kept.append(p)
        else:
            warnings.warn(f"{p} is {problem}; it is left out", stacklevel=3)
    return tuple(kept)


def read_json_object(path: Path, required: dict[str, type | tuple[type, ...]]) -> dict:
    """``path`` read as a JSON object holding ``required`` keys of the given types.

    Parameters
    ----------
    path : Path
        ``plan.json`` or ``metrics.json`` of a run directory.
    required : dict
        Key -> the type (or types) its value must have.

    Raises
    ------
    InputFileError
        Naming the file and what is wrong: missing, a symlink, not JSON, not an object, a key missing
        or of another type.
    """
    import json

    from ..errors import InputFileError

    again = "write the run again with 'formationkit run SCENARIO -o DIR --overwrite'"
    if path.is_symlink():
        raise InputFileError(f"{path} is a symlink; a run directory's files are its own ({again})")
    if not path.is_file():
        raise InputFileError(f"{path}: missing; the run directory is incomplete ({again})")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputFileError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(data, dict):
        raise InputFileError(f"{path}: a JSON {type(data).__name__}, expected an object ({again})")
    for key, kind in required.items():
        if key not in data:
            raise InputFileError(f"{path}: no {key!r} key; not a formationkit {path.name} ({again})")
        if not isinstance(data[key], kind):
            raise InputFileError(
                f"{path}: {key!r} is a {type(data[key]).__name__}; not a formationkit {path.name} ({again})"
            )
    return data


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
        """The PNG figures, sorted by name (none when there is no ``figures/``).

        Only what ``run`` wrote there counts: regular files (no symlink, which could point anywhere,
        ``/etc/passwd`` included, and would be embedded in a report meant to be mailed) inside the
        directory, starting with the PNG signature.  Anything else is left out with a warning.
        """
        return safe_figures(self.figures, self.path)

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

    def validate(self, complete: bool = True) -> None:
        """Check ``trajectory.nc``, ``plan.json`` and ``metrics.json`` before a page is made of them.

        Parameters
        ----------
        complete : bool
            True (``report``): both JSON files must be there; False (``view``, which shows the
            trajectory alone): each is checked only if present.

        Raises
        ------
        InputFileError
            Naming the file and what is wrong (:func:`read_json_object`).
        """
        from ..errors import InputFileError

        for name in (*self.FILES, self.FIGURES):
            if (self.path / name).is_symlink():
                raise InputFileError(
                    f"{self.path / name} is a symlink; a run directory's files are its own, and a page made "
                    "of it would embed whatever it points to"
                )
        if not self.trajectory.is_file():
            raise InputFileError(
                f"{self.trajectory}: missing; the run directory is incomplete (write it again with "
                f"'formationkit run SCENARIO -o {self.path} --overwrite')"
            )
        if complete or self.plan.exists():
            read_json_object(self.plan, {"key": str, "mission": str})
        if complete or self.metrics.exists():
            read_json_object(self.metrics, {"status": str, "summary": dict})

    def looks_like_a_run(self) -> bool:
        """True if the path is a directory with at least one of :attr:`FILES`."""
        return self.path.is_dir() and any((self.path / name).exists() for name in self.FILES)
