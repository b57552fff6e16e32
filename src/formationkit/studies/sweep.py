"""Parameter sweeps: a sweep file, its expansion into runs, and a sweep directory that resumes.

A sweep file names a base scenario and the axes of the study::

    scenario = "ch4-ex1"            # a built-in name, or a scenario file (relative to the sweep file)
    seeds = 4                       # the scenario's top-level seed = 0, 1, 2, 3 (or a list: [3, 7])
    [set]                           # fixed overrides for every run: the dotted keys of --set
    "simulation.t_end" = 5.0
    [grid]                          # the cartesian product of these
    "protocol.c0" = [0.5, 1.0]
    [random]                        # `draws` points, each key drawn from its distribution
    draws = 3
    seed = 7
    "leader.x0[0]" = { uniform = [0.0, 1.0] }
    [[variants]]                    # named variants, each with its own overrides
    name = "lossy"
    set = { "network.loss" = { probability = 0.1 } }

The runs are ``variants x grid x random draws x seeds`` in that nesting order (seeds innermost).  A key
under ``[set]`` or ``[grid]`` that contains a dot is one dotted key whatever its value; a key without
one holding a table is a prefix (TOML's unquoted ``a.b = 1`` is the same as ``"a.b" = 1``).  Every
run's scenario is validated before any run starts; a sweep directory holds ``sweep.toml`` (the
resolved spec: every default filled in, the base scenario inline), ``results.parquet``, ``rows/``
(one finished row per content key), ``runs/`` (trajectories, on request) and ``figures/``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..errors import FormationError, ScenarioError
from ..io.atomic import atomic_file, write_text
from ..scenarios.key import scenario_key
from ..scenarios.load import builtin_names, parse_scenario
from ..scenarios.overrides import apply_values
from .runs import Pool, RowStore, RunTask, SweepProgress, execute, missing

__all__ = [
    "Distribution",
    "Variant",
    "RandomAxes",
    "SweepSpec",
    "SweepRun",
    "load_sweep",
    "parse_sweep",
    "base_document",
    "expand",
    "prepare",
    "SweepDirectory",
    "sweep_directory",
    "run_sweep",
    "summarize",
    "write_table",
    "read_table",
    "flatten",
    "DEFAULT_LIMIT",
]

DEFAULT_LIMIT = 1000
"""Sweeps of more runs than this need ``--yes`` (``formationkit sweep``)."""

_BUILTIN = "formationkit.scenarios.builtin"
_DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integers", "choice")


def _is_dotted(key: str) -> bool:
    return "." in key or "[" in key


def flatten(table: dict, leaf: Callable[[str, Any], bool], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` as ``{"a.b": 1}``: descend into tables until ``leaf(key, value)`` holds."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        found = (
            flatten(v, leaf, key) if isinstance(v, dict) and not leaf(key, v) and not _is_dotted(str(k)) else {key: v}
        )
        for name, value in found.items():
            if name in out:  # "a.b" = ... and [a] b = ... name one key twice: refuse, never merge
                raise ValueError(
                    f"key {name!r} is given twice (once as a quoted dotted key, once in a table); give it once"
                )
            out[name] = value
    return out


def _set_leaf(key: str, value) -> bool:
    return not isinstance(value, dict)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Distribution(_Strict):
    """One random axis: exactly one of ``uniform = [lo, hi]``, ``loguniform = [lo, hi]`` (lo > 0),
    ``normal = [mean, std]``, ``integers = [lo, hi]`` (both included) or ``choice = [a, b, ...]``."""

    uniform: tuple[float, float] | None = None
    loguniform: tuple[float, float] | None = None
    normal: tuple[float, float] | None = None
    integers: tuple[int, int] | None = None
    choice: list[Any] | None = None

    @model_validator(mode="after")
    def _one(self):
        given = [name for name in _DISTRIBUTIONS if getattr(self, name) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of {', '.join(_DISTRIBUTIONS)} (got {given or 'none'})")
        name = given[0]
        if name in ("uniform", "loguniform"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} = [{lo}, {hi}]: expected lo < hi")
            if name == "loguniform" and lo <= 0:
                raise ValueError(f"loguniform = [{lo}, {hi}]: expected 0 < lo")
        if name == "integers" and not all(-(2**63) <= v < 2**63 - 1 for v in self.integers):
            raise ValueError(f"integers = {list(self.integers)}: expected bounds within 64-bit integers")
        if name == "integers" and self.integers[0] > self.integers[1]:
            raise ValueError(f"integers = {list(self.integers)}: expected lo <= hi (both included)")
        if name == "normal" and self.normal[1] <= 0:
            raise ValueError(f"normal = {list(self.normal)}: expected [mean, std] with std > 0")
        if name == "choice" and not self.choice:
            raise ValueError("choice = []: expected at least one value")
        return self

    def draw(self, rng: np.random.Generator):
        """One sample as a plain Python value."""
        if self.uniform is not None:
            return float(rng.uniform(*self.uniform))
        if self.loguniform is not None:
            lo, hi = self.loguniform
            return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        if self.normal is not None:
            return float(rng.normal(*self.normal))
        if self.integers is not None:
            return int(rng.integers(self.integers[0], self.integers[1] + 1))
        return self.choice[int(rng.integers(len(self.choice)))]


class RandomAxes(_Strict):
    """``[random]``: ``draws`` points, drawn with ``numpy.random.default_rng(seed)``, key by key in file order."""

    draws: Annotated[int, Field(ge=1)]
    seed: Annotated[int, Field(ge=0)] = 0
    keys: dict[str, Distribution]

    @model_validator(mode="before")
    @classmethod
    def _gather(cls, data):
        if isinstance(data, dict) and "keys" not in data:
            rest = {k: v for k, v in data.items() if k not in ("draws", "seed")}
            data = {k: v for k, v in data.items() if k in ("draws", "seed")} | {
                "keys": flatten(rest, lambda k, v: any(d in v for d in _DISTRIBUTIONS))
            }
        return data

    @field_validator("keys")
    @classmethod
    def _some(cls, keys):
        if not keys:
            raise ValueError('[random] has no keys to draw: add e.g. "protocol.c0" = { uniform = [0.5, 2.0] }')
        return keys


class Variant(_Strict):
    """A named variant: its own overrides (dotted keys), applied after ``[set]``."""

    name: Annotated[str, Field(min_length=1)]
    set: dict[str, Any] = {}

    @field_validator("set", mode="before")
    @classmethod
    def _flat(cls, v):
        return flatten(v, _set_leaf) if isinstance(v, dict) else v


class SweepSpec(_Strict):
    """A validated sweep file (see the module docstring).

    Attributes
    ----------
    scenario : str
        Built-in name or scenario file; in a resolved spec, the label of ``base``.
    base : dict or None
        The base scenario document itself (a resolved spec holds it inline, so the sweep
        directory is self-contained); read from ``scenario`` when absent.
    seeds : list of int or None
        The scenario's top-level ``seed`` per run (None: the scenario's own).
    set, grid : dict
        Fixed overrides and the grid axes, by dotted key.
    random : RandomAxes or None
    variants : list of Variant
    """

    scenario: Annotated[str, Field(min_length=1)]
    base: dict | None = None
    seeds: list[int] | None = None
    set: dict[str, Any] = {}
    grid: dict[str, list[Any]] = {}
    random: RandomAxes | None = None
    variants: list[Variant] = []

    @field_validator("seeds", mode="before")
    @classmethod
    def _seeds(cls, v):
        if isinstance(v, bool):
            raise ValueError("expected a number of seeds or a list of seeds")
        if isinstance(v, int):
            if v < 1:
                raise ValueError(f"seeds = {v}: expected at least 1 (the seeds 0..n-1) or a list")
            if v > 10**6:
                raise ValueError(f"seeds = {v}: expected at most 1000000 seeds")
            return list(range(v))
        if isinstance(v, list) and not v:
            raise ValueError("seeds = []: expected at least one seed (or leave seeds out: the scenario's own seed)")
        return v

    @field_validator("set", mode="before")
    @classmethod
    def _flat_set(cls, v):
        return flatten(v, _set_leaf) if isinstance(v, dict) else v

    @field_validator("grid", mode="before")
    @classmethod
    def _flat_grid(cls, v):
        if not isinstance(v, dict):
            return v
        flat = flatten(v, lambda k, x: not isinstance(x, dict))
        for key, values in flat.items():
            if not isinstance(values, list):
                raise ValueError(f"grid key {key!r} = {values!r}: expected a list of values, e.g. [0.5, 1.0]")
            if not values:
                raise ValueError(f"grid key {key!r} = []: an empty axis makes an empty sweep; give at least one value")
        return flat

    @model_validator(mode="after")
    def _disjoint(self):
        if self.seeds is not None and len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds = {self.seeds}: each seed once")
        names = [v.name for v in self.variants]
        if len(set(names)) != len(names):
            raise ValueError(f"variants: names must be unique (got {names})")
        axes = {
            "[grid]": set(self.grid),
            "[random]": set(self.random.keys) if self.random else set(),
            "seeds": {"seed"} if self.seeds is not None else set(),
        }
        axes["[set]"] = set(self.set)
        for (a, ka), (b, kb) in itertools.combinations(axes.items(), 2):
            if ka & kb:
                raise ValueError(f"{sorted(ka & kb)} in both {a} and {b}: give each key in one place")
        for v in self.variants:
            both = set(v.set) & (axes["[grid]"] | axes["[random]"] | axes["seeds"])
            if both:
                raise ValueError(f"variant {v.name!r} sets {sorted(both)}, which the sweep also varies")
        return self

    @property
    def count(self) -> int:
        """The number of runs, without expanding them."""
        return (
            max(1, len(self.variants))
            * math.prod(len(v) for v in self.grid.values())
            * (self.random.draws if self.random else 1)
            * (len(self.seeds) if self.seeds else 1)
        )

    def resolved(self, base: dict) -> SweepSpec:
        """This spec with its base scenario inline (what ``DIR/sweep.toml`` holds)."""
        return self.model_copy(update={"base": base})

    def to_toml(self) -> str:
        """The spec as a sweep file (keys flattened, defaults written)."""
        data = self.model_dump(mode="json", exclude_none=True)
        if self.random is not None:
            data["random"] = {"draws": self.random.draws, "seed": self.random.seed} | {
                k: d.model_dump(mode="json", exclude_none=True) for k, d in self.random.keys.items()
            }
        base = data.pop("base", None)
        return tomli_w.dumps(data if base is None else data | {"base": base})  # the axes first, the base last

    @property
    def hash(self) -> str:
        """SHA-256 of the canonical JSON of the spec (with its base inline): equal hashes, the same sweep."""
        text = json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _format_errors(source: str, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = (
                "unknown key; a sweep file has scenario, seeds, [set], [grid], [random] and [[variants]] "
                "(the scenario's own keys go under [set] or [grid] as dotted keys)"
            )
        shown = "(missing)" if e["type"] == "missing" else repr(e.get("input"))
        if len(shown) > 80:
            shown = shown[:77] + "..."
        lines.append(f"  {loc} = {shown}: {msg}" if loc else f"  {msg}")
    return f"{source}: invalid sweep file\n" + "\n".join(lines)


def parse_sweep(data: dict, *, source: str) -> SweepSpec:
    """Validate a parsed sweep document; errors name the file, the key, the value and what was expected."""
    try:
        return SweepSpec.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_errors(source, err)) from None


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file; a relative scenario path is taken relative to the file.

    Raises
    ------
    ScenarioError
        If the file is missing, is not TOML or does not match the sweep schema (naming file, key, value).
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such sweep file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    spec = parse_sweep(data, source=str(path))
    if spec.base is None and spec.scenario not in builtin_names():
        target = Path(spec.scenario)
        if not target.is_absolute():
            target = (path.parent / target).resolve()
        spec = spec.model_copy(update={"scenario": str(target)})
    return spec


def base_document(spec: SweepSpec) -> dict:
    """The base scenario document (before any override): ``spec.base``, a file or a built-in."""
    if spec.base is not None:
        return spec.base
    if spec.scenario in builtin_names():
        text = resources.files(_BUILTIN).joinpath(f"{spec.scenario}.toml").read_text()
        return tomllib.loads(text)
    path = Path(spec.scenario)
    try:
        found = path.is_file()
    except OSError as exc:  # e.g. a name too long for the file system
        raise ScenarioError(f"scenario = {spec.scenario[:80]!r}: not a usable file name ({exc.strerror})") from None
    if not found:
        raise ScenarioError(
            f"scenario = {spec.scenario!r}: neither a scenario file nor a built-in scenario; "
            f"built-in names: {', '.join(builtin_names())}"
        )
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


# ---------------------------------------------------------------------------- expansion
@dataclass(frozen=True)
class SweepRun:
    """One point of a sweep: its index, the swept values (columns) and the overrides that make it."""

    index: int
    values: dict
    overrides: tuple[tuple[str, Any], ...]

    @property
    def label(self) -> str:
        """``run 3 (protocol.c0=0.5, seed=2)``; long values (edge lists) shortened."""
        parts = []
        seed = dict(self.overrides).get("seed")
        for k, v in {**self.values, **({} if seed is None else {"seed": seed})}.items():
            text = v if isinstance(v, str) else json.dumps(v)
            parts.append(f"{k}={text if len(text) <= 40 else text[:37] + '...'}")
        return f"run {self.index}" + (f" ({', '.join(parts)})" if parts else "")


def expand(spec: SweepSpec) -> list[SweepRun]:
    """Every run of ``spec``: variants, then the grid's cartesian product, then random draws, then seeds."""
    variants = spec.variants or [None]
    grid_keys = list(spec.grid)
    points = list(itertools.product(*(spec.grid[k] for k in grid_keys)))
    draws: list[dict] = [{}]
    if spec.random is not None:
        rng = np.random.default_rng(spec.random.seed)
        draws = [{k: d.draw(rng) for k, d in spec.random.keys.items()} for _ in range(spec.random.draws)]
    seeds = spec.seeds or [None]
    runs = []
    for variant, point, draw, seed in itertools.product(variants, points, draws, seeds):
        values: dict = {}
        overrides: list = list(spec.set.items())
        if variant is not None:
            values["variant"] = variant.name
            overrides += list(variant.set.items())
        values.update(zip(grid_keys, point))
        values.update(draw)
        overrides += list(zip(grid_keys, point)) + list(draw.items())
        if seed is not None:
            overrides.append(("seed", seed))
        runs.append(SweepRun(len(runs), values, tuple(overrides)))
    return runs


def prepare(
    spec: SweepSpec, *, source: str, limit: int = DEFAULT_LIMIT, yes: bool = False, measures: tuple[Callable, ...] = ()
) -> list[RunTask]:
    """Validate every run's scenario before any run starts; one :class:`RunTask` per run.

    Raises
    ------
    ScenarioError
        If the sweep has more than ``limit`` runs and ``yes`` is not set, if a run's overrides or
        scenario are invalid (the message names the run and its values), or if two runs are the
        same scenario.
    """
    if spec.count > limit and not yes:
        raise ScenarioError(
            f"{source}: the sweep has {spec.count} runs, more than the limit of {limit}: "
            "pass --yes to run it (or --limit N), or shrink the grid"
        )
    base = base_document(spec)
    tasks, seen = [], {}
    for run in expand(spec):
        where = f"{source}: {run.label}"
        try:
            scenario = parse_scenario(apply_values(base, run.overrides), source=where)
        except ScenarioError as exc:
            text = str(exc)
            raise ScenarioError(text if text.startswith(where) else f"{where}: {text}") from None
        key = scenario_key(scenario)
        if key in seen:
            raise ScenarioError(
                f"{source}: {run.label} is the same scenario as {seen[key]} (content key "
                f"{key[:12]}...): drop one of the values that make them equal"
            )
        seen[key] = run.label
        tasks.append(RunTask(key=key, label=run.label, values=run.values, scenario=scenario, measures=measures))
    return tasks


# ---------------------------------------------------------------------------- directory and table
def write_table(rows: list[dict], path: Path, leading: tuple[str, ...] = ()) -> Path:
    """``rows`` as a Parquet table (pyarrow), written atomically; columns are the union of the rows' keys."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: dict[str, None] = dict.fromkeys(leading)
    for row in rows:
        columns.update(dict.fromkeys(row))
    cells = {c: [row.get(c) for row in rows] for c in columns}
    for c, values in cells.items():
        kinds = {type(v) for v in values if v is not None}
        if len(kinds) > 1 and not kinds <= {int, float}:  # e.g. a grid of numbers and expressions
            cells[c] = [v if v is None or isinstance(v, str) else json.dumps(v) for v in values]
    table = pa.table(cells) if cells else pa.table({})
    with atomic_file(path, ".parquet") as tmp:
        pq.write_table(table, tmp)
    return path


def read_table(path: Path) -> list[dict]:
    """A results table as a list of rows."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


class SweepDirectory:
    """A study's output directory: its spec file, ``rows/``, ``runs/``, ``results.parquet``, ``figures/``.

    Opening it refuses a directory that holds another study (a different spec hash) or anything
    that is not a study directory; nothing is written until :meth:`create`.
    """

    def __init__(
        self,
        path: Path,
        spec_text: str,
        spec_hash: str,
        spec_name: str = "sweep.toml",
        load_hash: Callable[[Path], str] | None = None,
    ) -> None:
        self.path, self.spec_text, self.spec_hash, self.spec_name = Path(path), spec_text, spec_hash, spec_name
        spec_file = self.path / spec_name
        if spec_file.is_file():
            try:
                old = load_hash(spec_file) if load_hash is not None else _text_hash(spec_file.read_text())
            except (FormationError, OSError) as exc:
                raise FormationError(
                    f"{spec_file}: cannot read the study it holds ({exc}); choose another -o"
                ) from None
            if old != spec_hash:
                raise FormationError(
                    f"{self.path} holds the results of another study ({spec_name} differs: spec hash "
                    f"{old[:12]}... against {spec_hash[:12]}...); choose another -o, or delete {self.path} to start over"
                )
        elif self.path.exists() and any(self.path.iterdir()):
            raise FormationError(
                f"{self.path} exists and is not a study directory (no {spec_name}); "
                "choose another -o (nothing was written)"
            )

    @property
    def rows(self) -> Path:
        return self.path / "rows"

    @property
    def runs(self) -> Path:
        return self.path / "runs"

    @property
    def table(self) -> Path:
        return self.path / "results.parquet"

    @property
    def figures(self) -> Path:
        return self.path / "figures"

    def create(self) -> None:
        """Write the spec file (atomically); from here on, rows may be stored."""
        self.rows.mkdir(parents=True, exist_ok=True)
        if not (self.path / self.spec_name).is_file():
            write_text(self.path / self.spec_name, self.spec_text)

    def store(self, trajectories: bool = False) -> RowStore:
        return RowStore(self.rows, self.runs if trajectories else None)

    def table_is_current(self, keys: list[str]) -> bool:
        """Whether ``results.parquet`` was written after the row of every key in ``keys`` (all stored):
        consolidating them again would write the same table."""
        try:
            written = self.table.stat().st_mtime_ns
            return all((self.rows / f"{key}.json").stat().st_mtime_ns <= written for key in keys)
        except FileNotFoundError:
            return False

    def figures_are_current(self) -> bool:
        """Whether ``figures/`` was drawn after ``results.parquet`` was written (see :meth:`figures_drawn`)."""
        try:
            return self.figures.stat().st_mtime_ns >= self.table.stat().st_mtime_ns
        except FileNotFoundError:
            return False

    def figures_drawn(self) -> None:
        """Mark ``figures/`` as drawn from the table now (its time stamp; also when there was nothing to draw)."""
        self.figures.mkdir(parents=True, exist_ok=True)
        os.utime(self.figures)


def _text_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _spec_file_hash(path: Path) -> str:
    return load_sweep(path).hash


def sweep_directory(path: Path, spec: SweepSpec) -> SweepDirectory:
    """The directory of a resolved sweep (refusing one that holds another sweep)."""
    return SweepDirectory(path, spec.to_toml(), spec.hash, "sweep.toml", _spec_file_hash)


def summarize(rows: list[dict]) -> dict:
    """Counts by status."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return counts


def run_sweep(
    spec: SweepSpec,
    directory: SweepDirectory | None,
    pool: Pool,
    tasks: list[RunTask],
    progress: Callable[[SweepProgress], None] | None = None,
    trajectories: bool = False,
    figures: bool = True,
) -> list[dict]:
    """Run the prepared ``tasks`` of ``spec`` and write the directory's table (and figures).

    The table is consolidated atomically even when the sweep is interrupted, from the rows
    finished so far, so ``results.parquet`` never holds a half-written run.  A rerun with nothing
    left to compute touches neither ``pool`` nor the simulation layers, and rewrites the table and
    the figures only where they are older than the rows (an earlier run stopped before writing them).
    """
    store = directory.store(trajectories) if directory is not None else None
    keys = list(dict.fromkeys(t.key for t in tasks))
    resumed = directory is not None and not missing(tasks, store)
    if directory is not None:
        directory.create()
    leading = (
        "run",
        *(["variant"] if spec.variants else []),
        *spec.grid,
        *(spec.random.keys if spec.random else ()),
        "seed",
        "key",
        "status",
        "message",
    )
    finished = False
    try:
        rows = execute(tasks, pool, store, progress, keep_trajectories=trajectories)
        finished = True
    finally:
        if directory is not None and not (resumed and directory.table_is_current(keys)):
            done = [(i, store.get(t.key)) for i, t in enumerate(tasks)]
            table_rows = [{"run": i, **row} for i, row in done if row is not None]
            write_table(table_rows, directory.table, leading)
    rows = [{"run": i, **row} for i, row in enumerate(rows)]
    if finished and figures and directory is not None and not directory.figures_are_current():
        from ..viz.studies import plot_sweep

        plot_sweep(rows, [*spec.grid, *(spec.random.keys if spec.random else ())], directory.figures)
        directory.figures_drawn()
    return rows
