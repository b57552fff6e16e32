"""A run for Crazyswarm2: each quadrotor as a ``uav_trajectory`` polynomial CSV, each ground robot as a
time-stamped pose CSV, and a manifest of what was written and how closely.

The polynomial CSV is Crazyswarm's layout (``crazyflie_py.uav_trajectory.Trajectory.loadcsv``): a header
row, then one row per piece with 33 columns ``Duration, x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7``, the
coefficients in increasing powers of the time since the piece's start (yaw in radians).  The pieces are the
C6 least-squares fit of :func:`~formationkit.lab.polynomial.fit_piecewise`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormationError
from .polynomial import DEGREE, PiecewisePolynomial, fit_piecewise
from .tracks import Tracks, agent_name

__all__ = [
    "DEFAULT_MAX_PIECES",
    "DEFAULT_TOLERANCE",
    "POLYNOMIAL_HEADER",
    "POSE_HEADER",
    "VehiclePolynomial",
    "fit_vehicles",
    "polynomial_rows",
    "write_crazyswarm",
]

#: Pieces a Crazyflie holds by default.
DEFAULT_MAX_PIECES = 31
#: Largest position deviation [m] accepted by default.
DEFAULT_TOLERANCE = 0.01
#: The header row of a ``uav_trajectory`` CSV.
POLYNOMIAL_HEADER = ["Duration"] + [f"{axis}^{k}" for axis in ("x", "y", "z", "yaw") for k in range(DEGREE + 1)]
#: The header row of a ground robot's pose CSV.
POSE_HEADER = ["t", "x", "y", "theta", "v", "w"]


@dataclass(frozen=True)
class VehiclePolynomial:
    """One quadrotor's fitted trajectory and how far it is from the simulation.

    Attributes
    ----------
    agent : int
    polynomial : PiecewisePolynomial
    position_deviation : float
        Largest ``||p_poly(t) - p_sim(t)||`` [m] over the saved times.
    velocity_deviation : float
        Largest ``||v_poly(t) - v_sim(t)||`` [m/s] over the saved times.
    within_tolerance : bool
    worst_time : float
        Time [s] of the largest position deviation.
    """

    agent: int
    polynomial: PiecewisePolynomial
    position_deviation: float
    velocity_deviation: float
    within_tolerance: bool
    worst_time: float = 0.0


def fit_vehicles(tracks: Tracks, *, tolerance: float, max_pieces: int) -> list[VehiclePolynomial]:
    """Fit every flying node of ``tracks`` (not the ground robots).

    Parameters
    ----------
    tracks : Tracks
    tolerance : float
        Largest position deviation [m].
    max_pieces : int
        Most pieces per vehicle.
    """
    t = tracks.times
    fits = []
    for a in range(tracks.n_nodes):
        if tracks.is_ground(a):
            continue
        samples = np.column_stack([tracks.positions[:, a], np.unwrap(tracks.euler[:, a, 2])])
        fit = fit_piecewise(t - t[0], samples, tolerance=tolerance, max_pieces=max_pieces)
        poly = fit.polynomial
        dp = np.linalg.norm(poly.evaluate(t - t[0])[:, :3] - tracks.positions[:, a], axis=1).max()
        dv = np.linalg.norm(poly.evaluate(t - t[0], 1)[:, :3] - tracks.velocities[:, a], axis=1).max()
        fits.append(VehiclePolynomial(a, poly, float(dp), float(dv), bool(dp <= tolerance), t[0] + fit.worst_time))
    return fits


def polynomial_rows(poly: PiecewisePolynomial) -> np.ndarray:
    """The 33 columns of every piece, ``(P, 33)``: duration, then x, y, z, yaw coefficients (increasing powers)."""
    return np.column_stack([poly.durations, poly.coefficients.reshape(poly.durations.size, -1)])


def _csv(path: Path, header: list[str], rows: np.ndarray) -> None:
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_crazyswarm(tracks: Tracks, directory: Path, *, tolerance: float, max_pieces: int) -> dict:
    """Write ``agentI.csv`` per vehicle and ``manifest.json`` into ``directory`` (an empty temporary one).

    Parameters
    ----------
    tracks : Tracks
    directory : pathlib.Path
    tolerance : float
        Largest position deviation [m].
    max_pieces : int
        Most pieces per quadrotor.

    Returns
    -------
    dict
        The manifest.

    Raises
    ------
    FormationError
        A quadrotor's fit deviates by more than ``tolerance`` with ``max_pieces`` pieces: the message names
        each such vehicle, its deviation, and the tolerance or the piece budget that would fit.
    """
    fits = fit_vehicles(tracks, tolerance=tolerance, max_pieces=max_pieces)
    failed = [f for f in fits if not f.within_tolerance]
    if failed:
        hints = []
        needed = []
        for f in failed:
            more, exhausted = _pieces_needed(tracks, f.agent, tolerance, max_pieces)
            needed.append(more)
            if more:
                budget = f"--max-pieces {more} fits"
            elif exhausted:
                budget = (
                    f"its {tracks.times.size} saved times support no finer fit: save more often "
                    "(simulation.save_every) or accept a larger tolerance"
                )
            else:
                budget = f"more than {4 * max_pieces} pieces would be needed"
            hints.append(
                f"{agent_name(f.agent)} deviates {f.position_deviation:.4g} m at t = {f.worst_time:.3g} s with "
                f"{f.polynomial.durations.size} pieces ({budget}; --tolerance {f.position_deviation:.3g} fits this "
                "budget)"
            )
        fits_all = f"--tolerance {max(f.position_deviation for f in failed):.3g}"
        if all(n is not None for n in needed):
            fits_all += f" or --max-pieces {max(needed)}"
        hints.append(f"for every vehicle: {fits_all}")
        raise FormationError(
            f"{tracks.run}: the polynomials cannot follow the simulation within --tolerance {tolerance:g} m in "
            f"--max-pieces {max_pieces} (pieces continuous to the 6th derivative follow a step in the acceleration, "
            "such as the protocol's start or a formation switch, only with short pieces around it): " + "; ".join(hints)
        )
    t = tracks.times
    vehicles = []
    for f in fits:
        name = agent_name(f.agent)
        _csv(directory / f"{name}.csv", POLYNOMIAL_HEADER, polynomial_rows(f.polynomial))
        vehicles.append(
            {
                "agent": f.agent,
                "name": name,
                "kind": tracks.kinds[f.agent],
                "format": "uav_trajectory",
                "file": f"{name}.csv",
                "pieces": int(f.polynomial.durations.size),
                "duration": float(f.polynomial.durations.sum()),
                "start_position": [float(v) for v in tracks.positions[0, f.agent]],
                "start_yaw": float(tracks.euler[0, f.agent, 2]),
                "max_position_deviation": f.position_deviation,
                "max_velocity_deviation": f.velocity_deviation,
            }
        )
    for a in range(tracks.n_nodes):
        if not tracks.is_ground(a):
            continue
        name = agent_name(a)
        body = tracks.body_velocity
        if body is not None and np.all(np.isfinite(body[:, a])):
            v = body[:, a]
        else:  # a node without recorded body velocities: speed and turn rate of its recorded motion
            heading = np.unwrap(tracks.euler[:, a, 2])
            v = np.column_stack([np.linalg.norm(tracks.velocities[:, a, :2], axis=1), np.gradient(heading, t)])
        pose = np.column_stack([t, tracks.positions[:, a, :2], tracks.euler[:, a, 2], v])
        _csv(directory / f"{name}.csv", POSE_HEADER, pose)
        vehicles.append(
            {
                "agent": a,
                "name": name,
                "kind": tracks.kinds[a],
                "format": "pose",
                "file": f"{name}.csv",
                "duration": float(t[-1] - t[0]),
                "start_position": [float(v) for v in tracks.positions[0, a]],
                "start_yaw": float(tracks.euler[0, a, 2]),
            }
        )
    manifest = {
        "format": "crazyswarm2",
        "run": str(tracks.run),
        "scenario": tracks.scenario,
        "mission": tracks.mission,
        "tolerance": tolerance,
        "max_pieces": max_pieces,
        "polynomial_columns": POLYNOMIAL_HEADER,
        "pose_columns": POSE_HEADER,
        "vehicles": sorted(vehicles, key=lambda v: v["agent"]),
    }
    from ..io.atomic import write_json

    write_json(directory / "manifest.json", manifest)
    return manifest


def _pieces_needed(tracks: Tracks, agent: int, tolerance: float, max_pieces: int) -> tuple[int | None, bool]:
    """The smallest budget (up to four times ``max_pieces``) whose fit meets ``tolerance`` (None if none does),
    and whether the samples ran out before that budget."""
    t = tracks.times
    samples = np.column_stack([tracks.positions[:, agent], np.unwrap(tracks.euler[:, agent, 2])])
    fit = fit_piecewise(t - t[0], samples, tolerance=tolerance, max_pieces=4 * max_pieces)
    return (int(fit.polynomial.durations.size) if fit.within_tolerance else None), fit.exhausted
