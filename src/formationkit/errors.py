"""Exception hierarchy of formationkit.

Every error says what was wrong *and* what to do about it; the CLI prints the
message and exits non-zero.  Catch :class:`FormationError` to catch them all.
"""

from __future__ import annotations


class FormationError(Exception):
    """Base class of every error raised by formationkit on purpose."""


class ScenarioError(FormationError, ValueError):
    """A scenario file or value is malformed (names the key, value and expectation)."""


class ModelError(FormationError, ValueError):
    """A model's own parameters are invalid (agent matrices, vehicle or controller parameters).

    Raised by the domain classes (``LinearAgent``, ``QuadrotorParams``, ``PidGains`` ...) with
    the parameter's own name; the scenario loader and ``design`` add the scenario key.
    """


class TopologyError(FormationError, ValueError):
    """A graph is malformed (bad node ids, negative weights, self loops)."""


class AssumptionError(FormationError):
    """A theorem's assumption (4.12)-(4.14), (4.17), (4.25) or (4.5) does not hold."""


class DesignError(FormationError):
    """A gain design failed (infeasible LMI, non-Hurwitz closed loop)."""


class SimulationError(FormationError):
    """The simulation could not be carried out as configured."""


class OutputError(FormationError):
    """An output path cannot be written, or writing it would replace something not asked to be replaced.

    Raised before any work is done where possible (``formationkit run`` checks its
    output directory before simulating); the message names the path and what to do
    (``--overwrite``, another path, fix the permissions).
    """


class InputFileError(FormationError):
    """An input file (scenario, contour, shape, run directory) cannot be read or is not what it claims to be."""
