"""``export`` and ``import``: a run out to the lab's tools (Crazyswarm2, ROS 2 bags, MCAP, CSV, MATLAB), a flight
log in as a run directory (:mod:`formationkit.lab`)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from ..errors import FormationError
from .common import OverwriteOption, SetOption, escape, fail, load, out, output_directory, output_file

__all__ = ["ExportFormat", "export", "import_command"]


class ExportFormat(str, Enum):
    """What ``export --format`` writes."""

    CRAZYSWARM2 = "crazyswarm2"
    ROSBAG2 = "rosbag2"
    MCAP = "mcap"
    CSV = "csv"
    MAT = "mat"


#: Formats written as a directory (the others are one file).
DIRECTORY_FORMATS = (ExportFormat.CRAZYSWARM2, ExportFormat.ROSBAG2)
#: What an export writes in its directory (``--overwrite`` replaces only a directory holding no more than that).
DIRECTORY_LAYOUTS = {
    ExportFormat.CRAZYSWARM2: ("agent*.csv", "manifest.json"),
    ExportFormat.ROSBAG2: ("*.mcap", "*.db3", "metadata.yaml"),
}
#: Formats that need ``formationkit[ros]``.
ROS_FORMATS = (ExportFormat.ROSBAG2, ExportFormat.MCAP)


def _write_bag(tracks, target: Path, overwrite: bool, storage: str) -> dict:
    """The bag directory, written under a temporary name (``rosbags`` makes the directory it writes)."""
    import os

    from ..io.atomic import atomic_directory
    from ..lab.rosbag import write_rosbag

    with atomic_directory(target, overwrite=overwrite) as tmp:
        inner = tmp / target.name
        counts = write_rosbag(tracks, inner, storage)
        for item in inner.iterdir():  # the bag's files up into the directory that becomes the target
            os.replace(item, tmp / item.name)
        inner.rmdir()
    return counts


def export(
    run_dir: Annotated[Path, typer.Argument(help="a run directory ('formationkit run' or 'formationkit import')")],
    format: Annotated[ExportFormat, typer.Option("--format", case_sensitive=False, help="what to write")],
    output: Annotated[Path, typer.Option("-o", "--output", help="directory (crazyswarm2, rosbag2) or file to write")],
    tolerance: Annotated[
        float, typer.Option("--tolerance", help="crazyswarm2: largest position deviation [m] of the polynomials")
    ] = 0.01,
    max_pieces: Annotated[
        int, typer.Option("--max-pieces", help="crazyswarm2: most polynomial pieces per quadrotor")
    ] = 31,
    storage: Annotated[str, typer.Option("--storage", help="rosbag2: storage plugin, mcap or sqlite3")] = "mcap",
    overwrite: OverwriteOption = False,
) -> None:
    """Write a run for the lab: Crazyswarm2 trajectories, a ROS 2 bag, an MCAP file for Foxglove, CSV or MATLAB.

    crazyswarm2: a directory with agentI.csv per vehicle (quadrotors: Crazyswarm's uav_trajectory polynomials,
    7th-degree pieces continuous to the 6th derivative; ground robots: t, x, y, theta, v, w) and manifest.json
    (durations, start poses, the largest position and velocity deviations from the simulation); refused (exit 2)
    when --max-pieces cannot meet --tolerance.  rosbag2: /agentI/pose (PoseStamped), /agentI/odom (Odometry),
    /formation_error (Float64MultiArray).  mcap: the same ROS 2 topics plus Foxglove scene entities (/scene)
    and plots (/signals).  csv: one tidy table time, agent, signal, component, value.  mat: scipy.io.savemat.
    rosbag2 and mcap need the optional extra "ros" of formationkit (rosbags, mcap).
    """
    from ..io.atomic import atomic_directory, atomic_file

    try:
        if format in ROS_FORMATS:
            from ..lab.ros import require_ros

            require_ros(f"--format {format.value}")
        if format is ExportFormat.CRAZYSWARM2 and not (tolerance > 0 and max_pieces >= 1):
            raise FormationError(
                f"--tolerance {tolerance:g}, --max-pieces {max_pieces}: expected a tolerance > 0 m and at least one piece"
            )
        if format is ExportFormat.ROSBAG2 and storage not in ("mcap", "sqlite3"):
            raise FormationError(f"--storage {storage!r}: expected mcap or sqlite3")
        if format in DIRECTORY_FORMATS:
            target = output_directory(output, overwrite, layout=DIRECTORY_LAYOUTS[format])
        else:
            target = output_file(output, overwrite, default=f"run.{format.value}")
        from ..lab.tracks import read_tracks

        tracks = read_tracks(run_dir)
        if format is ExportFormat.CRAZYSWARM2:
            from ..lab.crazyswarm import write_crazyswarm

            with atomic_directory(target, overwrite=overwrite) as tmp:
                manifest = write_crazyswarm(tracks, tmp, tolerance=tolerance, max_pieces=max_pieces)
            for v in manifest["vehicles"]:
                if v["format"] == "uav_trajectory":
                    what = (
                        f"{v['pieces']} pieces, {v['duration']:.3f} s, deviation {v['max_position_deviation']:.2e} m "
                        f"(velocity {v['max_velocity_deviation']:.2e} m/s)"
                    )
                else:
                    what = f"pose CSV, {v['duration']:.3f} s"
                out.print(f"  {v['name']} ({v['kind']}): {what}", highlight=False)
        elif format is ExportFormat.ROSBAG2:
            counts = _write_bag(tracks, target, overwrite, storage)
            out.print(f"  {len(counts)} topics, {sum(counts.values())} messages ({storage} storage)", highlight=False)
        elif format is ExportFormat.MCAP:
            from ..lab.foxglove import write_mcap

            with atomic_file(target, ".mcap", overwrite=overwrite) as tmp:
                counts = write_mcap(tracks, tmp)
            out.print(f"  {len(counts)} channels, {sum(counts.values())} messages", highlight=False)
        else:
            from ..io.netcdf import read_dataset
            from ..io.run_directory import RunDirectory
            from ..lab.tables import write_csv, write_mat

            ds = read_dataset(RunDirectory(run_dir).trajectory)
            with atomic_file(target, f".{format.value}", overwrite=overwrite) as tmp:
                n = write_csv(ds, tmp) if format is ExportFormat.CSV else write_mat(ds, tmp)
            out.print(f"  {n} {'rows' if format is ExportFormat.CSV else 'variables'}", highlight=False)
    except FormationError as exc:
        fail(exc)
    out.print(f"wrote {escape(str(target))}{'/' if format in DIRECTORY_FORMATS else ''}", highlight=False)


def import_command(
    log: Annotated[Path, typer.Argument(help="a ROS 2 bag directory, an .mcap file or a CSV t, agent, x, y, z[, yaw]")],
    scenario: Annotated[str, typer.Option("--scenario", help="the chapter-4 scenario that was flown")],
    output: Annotated[str, typer.Option("-o", "--output", help="run directory to write")],
    maps: Annotated[
        list[str] | None,
        typer.Option("--map", help="SOURCE=AGENT (repeatable): a topic, tf frame or CSV agent to a node id"),
    ] = None,
    map_file: Annotated[
        Path | None,
        typer.Option("--map-file", help='TOML file whose table "map" maps sources to node ids, e.g. "/cf3/pose" = 2'),
    ] = None,
    overwrite: OverwriteOption = False,
    sets: SetOption = None,
) -> None:
    """Turn a flight log into a run directory of SCENARIO, for evaluate, view, report and compare.

    Positions are resampled on the scenario's save grid (linearly; orientations by slerp), velocities are the
    Odometry twists or else a Savitzky-Golay derivative, the desired formation is the scenario's.  Without a
    map, node I reads /agentI/odom, /agentI/pose, the tf frame agentI or the CSV agent I.  Metrics a pose
    log cannot give (effort, coupling, chattering, floats exchanged) are null.
    """
    from ..io.atomic import atomic_directory
    from ..lab.importer import import_run, parse_map, read_map_file

    if not log.exists():
        fail(FormationError(f"{log}: no such flight log"))
    try:
        if log.is_dir() or log.suffix.lower() == ".mcap":
            from ..lab.ros import require_ros

            require_ros(f"importing {log}")
        mapping = read_map_file(map_file) if map_file is not None else {}
        for source, agent in parse_map(maps).items():
            if source in mapping and mapping[source] != agent:
                raise FormationError(
                    f"--map {source}={agent}: {map_file} maps {source} to {mapping[source]} (overlapping maps)"
                )
            mapping[source] = agent
    except FormationError as exc:
        fail(exc)
    sc = load(scenario, sets)
    from ..synthesis.plan import design

    try:
        plan = design(sc)
    except FormationError as exc:
        fail(f"{scenario}: {exc}")
    target = output_directory(output, overwrite)
    try:
        with atomic_directory(target, overwrite=overwrite) as tmp:
            result = import_run(log, plan, scenario, mapping, tmp)
    except FormationError as exc:
        fail(exc)
    for agent, source in sorted(result.mapping.items()):
        how = "velocity from the log" if result.velocities_from_log[agent] else "velocity by Savitzky-Golay"
        out.print(f"  agent {agent} <- {escape(source)} ({how})", highlight=False)
    if result.unmapped:
        out.print(f"  unmapped: {escape(', '.join(result.unmapped))}", highlight=False)
    s = result.metrics["summary"]
    out.print(f"max final output error {s['output_error_final_max']:.3e} m over {s['t_end']:g} s", highlight=False)
    out.print(
        f"wrote {escape(str(target))}/ (compare it: formationkit compare SIM_RUN {escape(str(target))})",
        highlight=False,
    )
