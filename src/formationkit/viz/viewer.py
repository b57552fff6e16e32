"""The interactive viewer of a run: one self-contained HTML page built from a run directory.

The page holds everything (data, script, style) and makes no network request: a
Content-Security-Policy of ``default-src 'none'`` forbids any.  What it shows is
chosen from the run's files, never from a vehicle kind:

* positions: the signal a plant declares with role ``POSITION`` (else the output plane, see
  :func:`~formationkit.viz.positions.world_positions`);
* the desired formation: the leader plus ``h_i(t)`` (Definition 4.10) for chapter 4, the desired
  ``curve`` (and, for chapter 3, its plane) for chapters 2 and 3
  (:func:`~formationkit.viz.positions.desired_formation`);
* the communication graph: the recorded ``link_state`` flags
  (:class:`~formationkit.network.links.LinkState`); chapter 2's leader broadcast; chapter 3's
  nearest neighbours (3.13), recomputed from the recorded reference particles;
* the time series: the formation-level errors and inputs of the runtimes (:data:`FORMATION_SERIES`)
  and every signal the plants declare (``fk_signal`` attributes), so a new vehicle's signals appear
  without a change here.

Decimation rule (:class:`Decimation`): the page shows every ``s``-th saved time plus the last,
``s = ceil(T / (F - 1))`` for ``T`` saved times, where ``F = min(max_frames, frames that fit in
max_megabytes)`` and a frame costs the bytes its base64-encoded ``float32`` values take (the scene,
the series and one byte per link).  A run that does not fit ``MIN_FRAMES`` frames is refused with
the options that would make it fit.
"""

from __future__ import annotations

import base64
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import xarray as xr

from ..enums import MissionKind
from ..errors import FormationError, InputFileError
from ..graphs import nearest_neighbours
from ..io.netcdf import read_dataset
from ..io.run_directory import RunDirectory
from ..network.links import LinkState
from ..plants.base import SignalRole, declared_signals
from .positions import desired_formation, world_positions

__all__ = [
    "FORMATION_SERIES",
    "RUN_FILES",
    "SWEEP_FILES",
    "Decimation",
    "RunFiles",
    "asset",
    "is_run_directory",
    "is_sweep_directory",
    "page_data",
    "page_head",
    "read_run",
    "viewer_fragment",
    "viewer_html",
    "viewer_page",
]

RUN_FILES = RunDirectory.FILES
SWEEP_FILES = ("sweep.toml", "results.parquet")

#: Formation-level variables the runtimes record (not plant signals), drawn first when present:
#: (name, title, shown as a norm by default).
FORMATION_SERIES = (
    ("output_error", "Tracking error ||y_i - y_0 - C h_i|| (Definition 4.10)", True),
    ("tracking_error", "Robot-frame tracking error (2.23)", False),
    ("distance_to_curve", "Distance to the curve", False),
    ("plane_distance", "Distance to the curve's plane (3.12)", False),
    ("ipf", "H at the robot (implicit polynomial)", False),
    ("c", "Coupling weight c_i", False),
    ("u", "Input u_i", False),
)

#: Colours of the link states, in flag order (the legend is built from them).
LINK_COLOURS = {
    "up": "#1f9d55",
    "lossy": "#e69500",
    "delayed": "#8e44ad",
    "cut_by_schedule": "#9aa0a6",
    "cut_by_fault": "#d62728",
    "out_of_range": "#c7c7c7",
}

_B64 = 4 / 3  # base64 bytes per byte
_FIXED_BYTES = 200_000  # script, style, metadata


@dataclass(frozen=True)
class Decimation:
    """How much of a run the page holds.

    Attributes
    ----------
    max_frames : int
        Most saved times the page keeps (``--max-frames``).
    max_megabytes : float
        Budget of the page's data [MB = 1e6 bytes] (``--max-size-mb``).
    agents : tuple of int or None
        Nodes to show (``--agents``); the leader (node 0) is always shown.  None: all.
    """

    max_frames: int = 5000
    max_megabytes: float = 45.0
    agents: tuple[int, ...] | None = None

    MIN_FRAMES = 100

    def __post_init__(self) -> None:
        if self.max_frames < 2:
            raise FormationError(f"--max-frames = {self.max_frames}: expected at least 2")
        if not self.max_megabytes > 0:
            raise FormationError(f"--max-size-mb = {self.max_megabytes}: expected a positive size")

    def frames(self, n_times: int, bytes_per_frame: float) -> np.ndarray:
        """Indices of the saved times the page keeps (the rule in the module docstring).

        Raises
        ------
        FormationError
            If fewer than ``min(MIN_FRAMES, n_times)`` frames fit in the budget.
        """
        if n_times <= 0:
            raise FormationError("the run recorded no time: nothing to show")
        budget = self.max_megabytes * 1e6 - _FIXED_BYTES
        fit = int(budget // bytes_per_frame) if budget > 0 else 0
        F = min(self.max_frames, n_times, fit)
        if min(fit, n_times) < min(self.MIN_FRAMES, n_times):  # the size budget, not --max-frames, is too small
            need = (min(self.MIN_FRAMES, n_times) * bytes_per_frame + _FIXED_BYTES) / 1e6
            raise FormationError(
                f"the run is too large to display: {min(self.MIN_FRAMES, n_times)} frames of it need {need:.0f} MB, "
                f"more than --max-size-mb {self.max_megabytes:g}; show fewer agents (--agents, e.g. --agents 0-199) "
                f"or allow a larger page (--max-size-mb {math.ceil(need) + 1})"
            )
        if n_times <= F:
            return np.arange(n_times)
        stride = math.ceil(n_times / (F - 1))
        return np.unique(np.r_[np.arange(0, n_times, stride), n_times - 1])


@dataclass(frozen=True, eq=False)
class RunFiles:
    """What a run directory holds, read."""

    directory: Path
    dataset: xr.Dataset
    plan: dict
    metrics: dict
    scenario: dict
    scenario_text: str
    figures: tuple[Path, ...]


def is_run_directory(path: Path) -> bool:
    """True if ``path`` is a directory with a file of a run directory (:class:`RunDirectory`)."""
    return RunDirectory(path).looks_like_a_run()


def is_sweep_directory(path: Path) -> bool:
    return path.is_dir() and any((path / f).exists() for f in SWEEP_FILES)


def _read_json(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: not a readable JSON file ({exc})") from None


def read_run(directory: str | Path) -> RunFiles:
    """Read a run directory written by ``formationkit run``.

    Raises
    ------
    InputFileError
        If ``directory`` is not a run directory, or its ``trajectory.nc`` (or a JSON or TOML file) is
        missing or unreadable.
    """
    d = Path(directory)
    if not d.is_dir():
        raise InputFileError(f"{d}: no such directory (expected a run directory written by 'formationkit run')")
    if not is_run_directory(d):
        raise InputFileError(
            f"{d}: not a run directory (expected {', '.join(RUN_FILES)}, written by "
            f"'formationkit run SCENARIO -o {d}') nor a sweep directory ({', '.join(SWEEP_FILES)})"
        )
    files = RunDirectory(d)
    nc = files.trajectory
    if not nc.is_file():
        raise InputFileError(
            f"{nc}: missing; the run directory is incomplete (write it again with "
            f"'formationkit run SCENARIO -o {d} --overwrite')"
        )
    try:
        ds = read_dataset(nc)
    except FormationError as exc:
        raise InputFileError(str(exc)) from None
    if "time" not in ds.dims or "agent" not in ds.dims:
        raise InputFileError(
            f"{nc}: not a formationkit trajectory (expected dimensions time and agent, found {sorted(ds.dims)})"
        )
    text = ""
    scenario: dict = {}
    toml_path = files.scenario
    if toml_path.is_file():
        try:
            text = toml_path.read_text()
            scenario = tomllib.loads(text)
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise InputFileError(f"{toml_path}: not a readable TOML file ({exc})") from None
    return RunFiles(d, ds, _read_json(files.plan), _read_json(files.metrics), scenario, text, files.figure_files())


# ---------------------------------------------------------------------------------------------- encoding
def _encode(a: np.ndarray, dtype: str = "f4") -> dict:
    """A typed array for the page: little-endian bytes in base64, with its shape."""
    a = np.ascontiguousarray(a, dtype="<f4" if dtype == "f4" else "u1")
    return {"dtype": dtype, "shape": list(a.shape), "data": base64.b64encode(a.tobytes()).decode("ascii")}


def _clean(value):
    """JSON-safe metadata (NaN and inf become None, numpy scalars plain)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


# ---------------------------------------------------------------------------------------------- content
def _series_choices(ds: xr.Dataset) -> list[tuple[str, str, bool]]:
    """``(variable, title, as_norm)`` of every time series to draw, formation-level first."""

    def per_agent(name: str) -> bool:
        v = ds[name]
        return v.dims[:2] == ("time", "agent") and len(v.dims) <= 3

    out = [(n, title, norm) for n, title, norm in FORMATION_SERIES if n in ds.data_vars and per_agent(n)]
    seen = {n for n, _, _ in out}
    for sig in declared_signals(ds.data_vars):
        if sig.role is SignalRole.POSITION or sig.name in seen or not per_agent(sig.name):
            continue
        units = f" [{sig.units}]" if sig.units and sig.units != "1" and "[" not in sig.description else ""
        out.append((sig.name, f"{sig.description}{units}", False))
    return out


def _links(ds: xr.Dataset, run: RunFiles, frames: np.ndarray, shown: np.ndarray):
    """``(sources, targets, states (F, L))`` of the links between shown nodes at the kept frames."""
    mission = MissionKind.of(ds.attrs)
    if "link_state" in ds:
        src = ds["link_source"].values.astype(int)
        dst = ds["link_target"].values.astype(int)
        states = ds["link_state"].values[frames].astype(np.uint8)
    elif mission is MissionKind.SPACE_CURVE and "reference" in ds:
        # a chapter-3 run written before its links were recorded: the neighbour rule on the recorded points
        k = int(run.plan.get("gains", {}).get("neighbours", 0))
        ref = ds["reference"].transpose("time", "agent", ...).values[frames, 1:, :]  # robots
        m = ref.shape[1]
        if k < 1 or m < 2:
            return np.zeros(0, int), np.zeros(0, int), np.zeros((frames.size, 0), np.uint8)
        k = min(k, m - 1)
        keys_t = []
        for P in ref:
            good = np.isfinite(P).all(axis=1)
            if not good.all():
                keys_t.append(np.zeros(0, np.int64))
                continue
            nb = nearest_neighbours(P.T, k) + 1  # node ids of each robot's neighbours
            target = np.repeat(np.arange(1, m + 1), k)
            keys_t.append(nb.ravel().astype(np.int64) * (m + 1) + target)
        keys = np.unique(np.concatenate(keys_t)) if keys_t else np.zeros(0, np.int64)
        src, dst = keys // (m + 1), keys % (m + 1)
        states = np.stack([np.isin(keys, kt) for kt in keys_t]).astype(np.uint8) * np.uint8(LinkState.UP)
    elif mission is MissionKind.UAV_UGV:
        # a chapter-2 run written before its links were recorded: every robot hears the leader's broadcast (Assumption 1)
        n = ds.sizes["agent"]
        src, dst = np.zeros(n - 1, int), np.arange(1, n)
        states = np.full((frames.size, n - 1), np.uint8(LinkState.UP))
    elif run.scenario.get("graph", {}).get("edges") and not run.scenario.get("network"):
        # a run written before link states were recorded, on a perfect network: the scenario's graph
        edges = np.array([e[:2] for e in run.scenario["graph"]["edges"]], dtype=int)
        src, dst = edges[:, 0], edges[:, 1]
        states = np.full((frames.size, src.size), np.uint8(LinkState.UP))
    else:
        return np.zeros(0, int), np.zeros(0, int), np.zeros((frames.size, 0), np.uint8)
    keep = np.isin(src, shown) & np.isin(dst, shown)
    return src[keep], dst[keep], states[:, keep]


def _cut_off_intervals(run: RunFiles) -> list[dict]:
    net = run.metrics.get("network") or {}
    if "no_spanning_tree_intervals" in net:
        return net["no_spanning_tree_intervals"]
    return run.plan.get("diagnostics", {}).get("no_spanning_tree_intervals", []) or []


def _plane_quads(curve: np.ndarray) -> np.ndarray:
    """``(F, 4, 3)`` corners of a rectangle in each frame's curve plane, around the curve (chapter 3)."""
    out = np.full((curve.shape[0], 4, 3), np.nan)
    for k, P in enumerate(curve):
        if not np.isfinite(P).all():
            continue
        c = P.mean(axis=0)
        _, _, Vt = np.linalg.svd(P - c, full_matrices=False)
        e1, e2 = Vt[0], Vt[1]
        a = 1.15 * np.abs((P - c) @ e1).max()
        b = 1.15 * np.abs((P - c) @ e2).max()
        out[k] = [c - a * e1 - b * e2, c + a * e1 - b * e2, c + a * e1 + b * e2, c - a * e1 + b * e2]
    return out


def _shown_nodes(ds: xr.Dataset, agents: tuple[int, ...] | None) -> np.ndarray:
    n = ds.sizes["agent"]
    if agents is None:
        return np.arange(n)
    bad = sorted({a for a in agents if not 0 <= a < n})
    if bad:
        raise FormationError(f"--agents names {bad[:5]}: expected node ids in 0..{n - 1}")
    return np.unique(np.r_[0, np.asarray(agents, int)])


def _labels(ds: xr.Dataset, name: str) -> list[str]:
    v = ds[name]
    if len(v.dims) < 3:
        return [""]
    dim = v.dims[2]
    values = ds[dim].values if dim in ds.coords else np.arange(v.shape[2])
    return [str(x) for x in values]


def page_data(run: RunFiles, decimation: Decimation | None = None) -> dict:
    """Everything the viewer draws, decimated by ``decimation``'s rule, as JSON-ready data.

    Returns
    -------
    dict
        ``meta`` (scenario, status, agents, kinds, the decimation applied), ``times (F,)``,
        ``positions (F, n, 3)``, ``desired`` (``kind`` ``"points"``: ``(F, n-1, 3)`` for the followers,
        or ``"curve"``: ``(F, P, 3)``, with ``plane (F, 4, 3)`` for chapter 3), ``links`` (``sources``,
        ``targets``, ``states (F, L)``, ``delay (F,)`` [s] or None), ``series`` (per variable ``(F, n, k)``) and ``intervals``
        (no spanning tree).  Typed arrays are ``{"dtype", "shape", "data"}`` (base64, little-endian).
    """
    decimation = Decimation() if decimation is None else decimation
    ds = run.dataset
    shown = _shown_nodes(ds, decimation.agents)
    n = shown.size
    T = ds.sizes["time"]
    mission = MissionKind.of(ds.attrs)
    choices = _series_choices(ds)
    widths = [1 if len(ds[name].dims) == 2 else ds[name].shape[2] for name, _, _ in choices]
    if "curve" in ds:
        desired_values = ds.sizes.get("curve_point", ds["curve"].shape[1]) * 3 + (
            12 if mission is MissionKind.SPACE_CURVE else 0
        )
    else:
        desired_values = (n - 1) * 3
    n_links = int(ds.sizes.get("link", n))  # an upper bound elsewhere (leader broadcast, neighbours)
    if mission is MissionKind.SPACE_CURVE:
        n_links = 2 * int(run.plan.get("gains", {}).get("neighbours", 1)) * n
    bytes_per_frame = (4 * (n * 3 + desired_values + n * sum(widths) + 1) + n_links) * _B64
    frames = decimation.frames(T, bytes_per_frame)

    pos_all, three_d = world_positions(ds)
    pos = pos_all[frames][:, shown]
    if "curve" in ds:
        desired = {"kind": "curve", "points": _encode(desired_formation(ds, pos_all)[frames])}
        if mission is MissionKind.SPACE_CURVE:
            desired["plane"] = _encode(_plane_quads(desired_formation(ds, pos_all)[frames]))
    elif {"y", "output_error"} <= set(ds.data_vars):
        followers = shown[shown > 0]
        desired = {
            "kind": "points",
            "agents": followers.tolist(),
            "points": _encode(desired_formation(ds, pos_all)[frames][:, followers - 1]),
        }
    else:
        desired = {"kind": "none"}
    src, dst, states = _links(ds, run, frames, shown)
    series = []
    for (name, title, norm), width in zip(choices, widths):
        values = ds[name].transpose("time", "agent", ...).values[frames][:, shown]
        values = values.reshape(values.shape[0], n, width)
        series.append(
            {
                "name": name,
                "title": title,
                "norm": bool(norm and width > 1),
                "labels": _labels(ds, name),
                "values": _encode(values),
            }
        )
    kinds = ds["kind"].values[shown].tolist() if "kind" in ds.coords else [""] * n
    groups = ds["group"].values[shown].tolist() if "group" in ds.coords else [""] * n
    times = ds["time"].values.astype(float)
    marks = []
    if "switch_time" in ds.attrs and mission is MissionKind.UAV_UGV:
        marks.append({"time": float(ds.attrs["switch_time"]), "label": "task 2"})
    start = (run.scenario.get("protocol") or {}).get("start")
    if start:
        marks.append({"time": float(start), "label": "protocol starts"})
    leader = "curve centre" if mission is MissionKind.SPACE_CURVE else "leader"
    meta = {
        "scenario": str(ds.attrs.get("scenario", run.directory.name)),
        "description": str(run.scenario.get("description", "")).split("\n")[0],
        "protocol": str(ds.attrs.get("protocol", "")),
        "mission": mission.value,
        "status": str(run.metrics.get("status") or ds.attrs.get("status", "")),
        "status_message": "; ".join(str(r) for r in run.metrics.get("degraded_reasons") or ())
        or str((run.metrics.get("status_detail") or {}).get("message") or ds.attrs.get("status_message", "")),
        "agents": shown.tolist(),
        "kinds": [str(k) for k in kinds],
        "groups": [str(g) for g in groups],
        "leader_label": leader,
        "three_d": bool(three_d),
        "decimation": {
            "saved_times": int(T),
            "frames": int(frames.size),
            "stride": int(frames[1] - frames[0]) if frames.size > 1 else 1,
            "max_frames": decimation.max_frames,
            "max_megabytes": decimation.max_megabytes,
            "all_agents": int(ds.sizes["agent"]),
            "rule": "every s-th saved time plus the last, s = ceil(T / (F - 1)), F = min(max_frames, "
            "frames within max_megabytes)",
        },
        "link_flags": [
            {"name": f.name.lower(), "bit": int(f), "colour": LINK_COLOURS[f.name.lower()]} for f in LinkState
        ],
    }
    return _clean(
        {
            "meta": meta,
            "times": times[frames].tolist(),
            "positions": _encode(pos),
            "desired": desired,
            "links": {
                "sources": src.tolist(),
                "targets": dst.tolist(),
                "states": _encode(states, "u1"),
                "delay": ds["message_delay"].values[frames].tolist() if "message_delay" in ds else None,
            },
            "series": series,
            "intervals": _cut_off_intervals(run),
            "marks": marks,
        }
    )


# ---------------------------------------------------------------------------------------------- HTML
def asset(name: str) -> str:
    return resources.files("formationkit.viz").joinpath("assets", name).read_text(encoding="utf-8")


def _script_json(data) -> str:
    """JSON safe inside a ``<script>`` element."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def page_head(title: str) -> str:
    """The ``<head>`` of a self-contained page: no request may leave it (CSP ``default-src 'none'``)."""
    from html import escape

    return (
        '<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:\">"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{escape(title)}</title><style>{asset('viewer.css')}</style></head>\n"
    )


def viewer_fragment(data: dict, element_id: str = "fk-viewer") -> str:
    """The viewer's element, its data and its script, to place in a page made by :func:`page_head`."""
    return (
        f'<div id="{element_id}" class="fk-viewer"></div>\n'
        f'<script type="application/json" id="{element_id}-data">{_script_json(data)}</script>\n'
        f"<script>{asset('viewer.js')}</script>\n"
        f'<script>FKViewer.mount(document.getElementById("{element_id}"), '
        f'JSON.parse(document.getElementById("{element_id}-data").textContent));</script>\n'
    )


def viewer_html(run: RunFiles, decimation: Decimation | None = None) -> str:
    """The viewer page of a run (``formationkit view``)."""
    return viewer_page(page_data(run, decimation))


def viewer_page(data: dict) -> str:
    """The viewer page of :func:`page_data`'s ``data``."""
    return (
        page_head(f"{data['meta']['scenario']}: formationkit viewer")
        + '<body class="fk-page">\n'
        + viewer_fragment(data)
        + "</body></html>\n"
    )
