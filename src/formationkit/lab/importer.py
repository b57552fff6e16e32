"""A flight log as a run directory of a chapter-4 scenario: what ``formationkit import LOG --scenario S`` writes.

The run has the layout of a simulated run of ``S`` (``trajectory.nc`` with ``x``, ``y``, ``h``, the errors
(4.13) and of Definition 4.10, ``position``; ``plan.json``, ``metrics.json``, ``scenario.resolved.toml``), so that
``evaluate``, ``view``, ``report`` and ``compare`` read it as they read a simulation:

1. each node's source (``--map``; by default ``/agentI/odom``, else ``/agentI/pose``, else tf frame or CSV agent
   ``agentI`` or ``I``) is resampled on the scenario's save grid ``0, save_every, ..., t_end``, time 0 being the
   earliest first stamp of the mapped sources: positions linearly (``numpy.interp``), orientations by spherical
   linear interpolation (``scipy.spatial.transform.Slerp``);
2. velocities are the Odometry twists (rotated into the world frame, interpolated linearly) where the log has
   them; otherwise the positions' derivative by a Savitzky-Golay filter (cubic, over a window of
   :data:`VELOCITY_WINDOW` seconds, at least five samples; ``scipy.signal.savgol_filter``);
3. the agents' model states are ``x_i = [p_i, p_i']`` in the output plane (the model (4.4) with
   ``C = [I 0]``, the quadrotors' formation state), the desired formation ``h_i(t)`` is the scenario's
   (its offsets (4.5)), and the errors are ``x_i - x_0 - h_i`` and ``y_i - y_0 - C h_i``;
4. the metrics are :func:`formationkit.evaluate`'s, but those a pose log does not hold (inputs, coupling
   weights, messages: control effort, chattering, coupling, floats exchanged) are null.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormationError
from .logs import LogContents, Samples, check_samples, read_log

__all__ = [
    "VELOCITY_WINDOW",
    "NOT_IN_A_LOG",
    "SUMMARY_NOT_IN_A_LOG",
    "parse_map",
    "read_map_file",
    "resolve_map",
    "resample",
    "imported_dataset",
    "import_run",
]

#: Width [s] of the Savitzky-Golay window differentiating positions where the log has no velocities.
VELOCITY_WINDOW = 0.1
#: Per-follower metrics a pose log cannot give (set to null).
NOT_IN_A_LOG = ("coupling_final", "control_effort")
#: Summary metrics a pose log cannot give (set to null).
SUMMARY_NOT_IN_A_LOG = (
    "coupling_settled",
    "coupling_final_max",
    "control_effort_total",
    "chattering_index",
    "floats_sent_per_agent_step",
    "floats_received_per_agent_step",
)


def parse_map(items: list[str] | None) -> dict[str, int]:
    """``["/cf3/pose=2", ...]`` -> ``{"/cf3/pose": 2}``.

    Parameters
    ----------
    items : list of str or None
    """
    out: dict[str, int] = {}
    for item in items or ():
        source, sep, agent = item.rpartition("=")
        if not sep or not source.strip():
            raise FormationError(f"--map {item!r}: expected SOURCE=AGENT, e.g. --map /cf3/pose=2")
        try:
            value = int(agent)
        except ValueError:
            raise FormationError(f"--map {item!r}: the agent {agent!r} is not a node id (an integer)") from None
        source = source.strip()
        if source in out and out[source] != value:
            raise FormationError(f"--map: {source} is mapped twice (to {out[source]} and to {value})")
        out[source] = value
    return out


def read_map_file(path: str | Path) -> dict[str, int]:
    """A TOML map file: a ``[map]`` table ``"/cf3/pose" = 2``.

    Parameters
    ----------
    path : str or Path
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FormationError(f"{path}: cannot read the map file ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise FormationError(f"{path}: not a TOML file ({exc})") from None
    table = data.get("map")
    if not isinstance(table, dict):
        raise FormationError(f'{path}: expected a [map] table of "SOURCE" = AGENT, e.g. "/cf3/pose" = 2')
    for key, value in table.items():
        if not isinstance(value, int) or isinstance(value, bool):
            raise FormationError(f"{path}: map.{key!r} = {value!r}: expected a node id (an integer)")
    return dict(table)


def _default_source(contents: LogContents, agent: int) -> str | None:
    for name in (f"/agent{agent}/odom", f"/agent{agent}/pose", f"agent{agent}", str(agent)):
        if name in contents.sources:
            return name
    return None


def resolve_map(contents: LogContents, mapping: dict[str, int], n_nodes: int) -> tuple[dict[int, str], list[str]]:
    """``({agent: source}, unmapped sources)`` for a team of ``n_nodes`` (leader 0).

    Without ``mapping``, each node takes its default source (see the module docstring).

    Parameters
    ----------
    contents : LogContents
    mapping : dict
        ``{source: agent}`` (``--map`` and the map file).
    n_nodes : int
    """
    log = contents.path
    listed = ", ".join(sorted(contents.sources)) or "none"
    if mapping:
        by_agent: dict[int, str] = {}
        for source, agent in mapping.items():
            if source not in contents.sources:
                known = f"{source} ({contents.others[source]})" if source in contents.others else None
                if known:
                    raise FormationError(
                        f"{log}: topic {known}: a message type formationkit cannot read poses from; expected "
                        "geometry_msgs/msg/PoseStamped, nav_msgs/msg/Odometry or tf2_msgs/msg/TFMessage"
                    )
                raise FormationError(f"{log}: the map names {source}, which is not in the log (sources: {listed})")
            if not 0 <= agent < n_nodes:
                raise FormationError(
                    f"{log}: the map sends {source} to agent {agent}; the scenario has nodes 0..{n_nodes - 1}"
                )
            if agent in by_agent:
                raise FormationError(
                    f"{log}: overlapping map: {by_agent[agent]} and {source} are both mapped to agent {agent}"
                )
            by_agent[agent] = source
    else:
        by_agent = {a: s for a in range(n_nodes) if (s := _default_source(contents, a)) is not None}
    missing = [a for a in range(n_nodes) if a not in by_agent]
    if missing:
        unmapped = sorted(set(contents.sources) - set(by_agent.values()))
        raise FormationError(
            f"{log}: agents {', '.join(map(str, missing))} of the scenario's {n_nodes} nodes are missing from the "
            f"map; unmapped sources: {', '.join(unmapped) or 'none'} (map them with --map SOURCE=AGENT)"
        )
    unmapped = sorted(set(contents.sources) - set(by_agent.values())) + sorted(contents.others)
    return by_agent, unmapped


def _velocity_filter(p: np.ndarray, dt: float) -> np.ndarray:
    from scipy.signal import savgol_filter

    T = p.shape[0]
    window = max(5, 2 * math.ceil(VELOCITY_WINDOW / dt / 2) + 1)
    if window > T:
        window = T if T % 2 else T - 1
    if window < 5:
        return np.gradient(p, dt, axis=0)
    return savgol_filter(p, window, 3, deriv=1, delta=dt, axis=0, mode="interp")


def resample(s: Samples, times: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """``(positions (T, 3), orientations (T, 4), velocities (T, 3), from the log)`` of ``s`` at ``times``.

    Parameters
    ----------
    s : Samples
        Times already relative to the log's start.
    times : (T,) array
    dt : float
        The grid's spacing [s] (for the differentiating filter).
    """
    from scipy.spatial.transform import Rotation, Slerp

    pos = np.column_stack([np.interp(times, s.t, s.position[:, k]) for k in range(3)])
    t_unique, first = np.unique(s.t, return_index=True)
    if t_unique.size >= 2:
        quat = Slerp(t_unique, Rotation.from_quat(s.orientation[first]))(np.clip(times, t_unique[0], t_unique[-1]))
        quat = quat.as_quat()
    else:
        quat = np.repeat(s.orientation[:1], times.size, axis=0)
    if s.velocity is not None:
        vel = np.column_stack([np.interp(times, s.t, s.velocity[:, k]) for k in range(3)])
        return pos, quat, vel, True
    return pos, quat, _velocity_filter(pos, dt), False


def _leader_nan(v: np.ndarray) -> np.ndarray:
    v = v.copy()
    v[:, 0] = np.nan
    return v


def imported_dataset(plan, times, positions, quats, velocities, attrs: dict):
    """The run's Dataset from the resampled log (steps 3 of the module docstring).

    Parameters
    ----------
    plan : Plan
        A chapter-4 plan whose model is ``x = [p, p']``, ``C = [I 0]``.
    times : (T,) array
    positions : (T, N+1, 3) array
    quats : (T, N+1, 4) array
    velocities : (T, N+1, 3) array
    attrs : dict
        The run's attributes.
    """
    from scipy.spatial.transform import Rotation

    from ..plants.base import Signal, SignalRole
    from ..sim.recording import RunStatus, Status
    from ..sim.simulate import build_runtime
    from ..sim.trajectory import assemble_dataset

    a = plan.design.agent
    q = a.q
    T, n_nodes = positions.shape[:2]
    x = np.concatenate([positions[..., :q], velocities[..., :q]], axis=2)
    y = x @ a.C.T
    h = np.zeros((T, n_nodes, a.n))
    for k, t in enumerate(times):
        h[k, 1:] = plan.design.formation.evaluate(float(t))[0].T
    euler = Rotation.from_quat(quats.reshape(-1, 4)).as_euler("ZYX")[:, ::-1].reshape(T, n_nodes, 3)
    runtime, _ = build_runtime(plan)
    kinds, groups = runtime.node_kinds()
    position = Signal(
        "position", "position X, Y, Z [m] (from the log)", "m", ("X", "Y", "Z"), "xyz", role=SignalRole.POSITION
    )
    data = {
        "x": (
            ("time", "agent", "component"),
            x,
            {"long_name": "state x_i = [p_i, p_i'] (from the log)", "units": "SI"},
        ),
        "y": (("time", "agent", "output"), y, {"long_name": "output y_i = C x_i", "units": "SI"}),
        "h": (("time", "agent", "component"), h, {"long_name": "formation offset h_i(t)", "units": "SI"}),
        "u": (
            ("time", "agent", "input"),
            np.full((T, n_nodes, a.p), np.nan),
            {"long_name": "control input u_i: not in a flight log (NaN; its metrics are null)"},
        ),
        "state_error": (
            ("time", "agent", "component"),
            _leader_nan(x - x[:, :1] - h),
            {"long_name": "TVF tracking error x_i - x_0 - h_i (4.13)"},
        ),
        "output_error": (
            ("time", "agent", "output"),
            _leader_nan(y - y[:, :1] - h @ a.C.T),
            {"long_name": "output TVF tracking error y_i - y_0 - C h_i (Definition 4.10)"},
        ),
        "position": (("time", "agent", "xyz"), positions, position.to_attrs()),
        "attitude": (
            ("time", "agent", "angle"),
            euler,
            {"long_name": "Euler angles phi, theta, psi [rad] (from the log)", "units": "rad"},
        ),
    }
    coords = {
        "time": times,
        "agent": np.arange(n_nodes),
        "kind": ("agent", kinds),
        "group": ("agent", groups),
        "component": np.arange(a.n),
        "output": np.arange(q),
        "input": np.arange(a.p),
        "xyz": ["X", "Y", "Z"],
        "angle": ["phi", "theta", "psi"],
    }
    return assemble_dataset(data, coords, attrs, RunStatus(Status.FINISHED))


@dataclass(frozen=True)
class ImportResult:
    """What :func:`import_run` did.

    Attributes
    ----------
    mapping : dict
        ``{agent: source}``.
    unmapped : list of str
        Sources and topics of the log not used.
    velocities_from_log : dict
        ``{agent: True where the velocities are the log's (Odometry), False where filtered}``.
    metrics : dict
        ``metrics.json``.
    """

    mapping: dict[int, str]
    unmapped: list[str]
    velocities_from_log: dict[int, bool]
    metrics: dict


def _check_plan(plan, scenario: str) -> None:
    from ..enums import MissionKind

    kind = plan.scenario.mission_kind
    if kind is not MissionKind.TVF:
        raise FormationError(
            f"--scenario {scenario}: a {kind.value} mission; import reads logs of chapter-4 (tvf) scenarios, whose "
            "errors follow from the poses and the formation alone (the references of chapters 2 and 3 are states "
            "of the simulated closed loop, which a flight log does not hold)"
        )
    a = plan.design.agent
    C = np.asarray(a.C, dtype=float)
    expected = np.hstack([np.eye(a.q), np.zeros((a.q, a.n - a.q))])
    if a.n != 2 * a.q or a.q > 3 or C.shape != expected.shape or not np.array_equal(C, expected):
        raise FormationError(
            f"--scenario {scenario}: the agents' model has n = {a.n} states and C = {C.tolist()}; import needs "
            "the model x = [position, velocity] with C = [I 0] (the quadrotors' and double integrators'), so that "
            "a pose log gives the state"
        )


def import_run(log: Path, plan, scenario_label: str, mapping: dict[str, int], target: Path) -> ImportResult:
    """Read ``log``, build the run of ``plan`` and write it to the run directory ``target`` (a temporary one).

    Parameters
    ----------
    log : pathlib.Path
    plan : Plan
        The scenario's plan (:func:`formationkit.design`).
    scenario_label : str
        The scenario as the user named it (for messages).
    mapping : dict
        ``{source: agent}``; empty for the default map.
    target : pathlib.Path
        An existing empty directory.
    """
    from ..analysis.metrics import evaluate
    from ..io.atomic import write_json
    from ..io.netcdf import write_dataset
    from ..io.run_directory import RunDirectory
    from ..scenarios.load import scenario_to_toml
    from ..sim.trajectory import Trajectory

    _check_plan(plan, scenario_label)
    contents = read_log(log)
    n_nodes = plan.topology.n_nodes
    by_agent, unmapped = resolve_map(contents, mapping, n_nodes)
    chosen = {a: contents.sources[s] for a, s in by_agent.items()}
    for s in chosen.values():
        check_samples(log, s)
    t0 = min(float(s.t[0]) for s in chosen.values())
    times = np.asarray(plan.settings.save_times, dtype=float)
    t_end = float(times[-1])
    step = float(plan.settings.save_every)
    slack = 0.5 * step
    for a, s in sorted(chosen.items()):
        start, end = float(s.t[0]) - t0, float(s.t[-1]) - t0
        if start > slack or end < t_end - slack:
            raise FormationError(
                f"{log}: {s.source} (agent {a}) spans {start:.3f}..{end:.3f} s of the log; shorter than the "
                f"scenario's 0..{t_end:g} s (simulation.t_end; a shorter run: --set simulation.t_end=...)"
            )
    T = times.size
    positions = np.empty((T, n_nodes, 3))
    quats = np.empty((T, n_nodes, 4))
    velocities = np.empty((T, n_nodes, 3))
    from_log = {}
    for a, s in chosen.items():
        rel = Samples(s.source, s.msgtype, s.t - t0, s.position, s.orientation, s.velocity)
        positions[:, a], quats[:, a], velocities[:, a], from_log[a] = resample(rel, times, step)
    attrs = {
        "mission": plan.scenario.mission_kind.value,
        "scenario": plan.scenario.name,
        "plan_key": plan.key,
        "protocol": plan.protocol.equation,
        "source": "flight log",
        "log": str(log),
        "log_start_stamp_ns": int(contents.start_ns + round(t0 * 1e9)),
        "velocity": f"Odometry twists where the log has them, else Savitzky-Golay (cubic, {VELOCITY_WINDOW:g} s)",
    }
    ds = imported_dataset(plan, times, positions, quats, velocities, attrs)
    from ..sim.recording import RunStatus, Status

    trajectory = Trajectory(ds, RunStatus(Status.FINISHED))
    doc = evaluate(trajectory, plan.scenario.metrics).to_dict()
    for f in doc["followers"]:
        for key in NOT_IN_A_LOG:
            if key in f:
                f[key] = None
    for key in SUMMARY_NOT_IN_A_LOG:
        if key in doc["summary"]:
            doc["summary"][key] = None
    doc["source"] = {
        "kind": "flight log",
        "log": str(log),
        "map": {str(a): s for a, s in sorted(by_agent.items())},
        "unmapped": unmapped,
        "velocities_from_log": {str(a): v for a, v in sorted(from_log.items())},
        "not_in_a_log": list(NOT_IN_A_LOG) + list(SUMMARY_NOT_IN_A_LOG),
    }
    files = RunDirectory(target)
    files.scenario.write_text(scenario_to_toml(plan.scenario))
    write_json(files.plan, plan.to_dict())
    write_dataset(ds, files.trajectory)
    write_json(files.metrics, doc)
    return ImportResult(by_agent, unmapped, from_log, doc)
