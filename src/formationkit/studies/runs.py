"""Many runs at once: the one run loop under sweeps, ``compare-protocols``, ``delay-margin`` and the built-in studies.

A :class:`RunTask` is picklable data (a validated scenario or a designed plan, the values that
label it and its content key).  :func:`execute` sends the tasks that a :class:`RowStore` does not
hold yet to a :class:`Pool` (in-process, or a ``dask.distributed`` cluster), turns every result
into one flat row (the swept values, ``seed``, ``key``, ``status``, ``message`` and the headline
metrics under their ``metrics.json`` names) and persists each row the moment it arrives, so an
interrupted or resumed study recomputes only what is missing.

Runs that share their structure are integrated together through
:func:`formationkit.sim.ensemble.simulate_ensemble` when that module exists (grouped by its
``batch_key``); its results equal separate runs bit for bit, so a row never depends on how its run
was batched.

The design, simulation and metrics layers are imported where runs are computed (:func:`run_chunk`), not
with this module: telling what a study has left to do (:func:`missing`) reads its rows and nothing more.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import json
import math
import os
import socket
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlparse

from ..errors import FormationError
from ..io.atomic import write_json

if TYPE_CHECKING:  # the simulation layers are imported where runs are computed, not to read what is done
    from ..scenarios.schema import Scenario
    from ..synthesis.plan import Plan

__all__ = [
    "RunTask",
    "SweepProgress",
    "RowStore",
    "Pool",
    "InProcessPool",
    "DaskPool",
    "open_pool",
    "missing",
    "execute",
    "run_chunk",
    "FAILED_STATUSES",
    "ensemble_available",
]

FAILED_STATUSES = frozenset({"refused", "failed", "diverged"})
"""Row statuses counted as failed by the progress report (``degraded`` runs finished, with a flag)."""

ENSEMBLE_MODULE = "formationkit.sim.ensemble"
CONNECT_TIMEOUT_S = 5.0
"""How long a ``--scheduler`` address may take to answer before the study is refused [s]."""


@dataclass(frozen=True)
class RunTask:
    """One run of a study: picklable data only.

    Attributes
    ----------
    key : str
        The content key of the run's scenario (:func:`formationkit.synthesis.specs.scenario_key`),
        equal to ``plan.key`` once designed: the row's name on disk.
    label : str
        The run as a person names it (``"run 3 (protocol.c0=0.5, seed=2)"``), for messages.
    values : dict
        The row's leading columns (the swept values; scalars, or JSON text for lists and tables).
    scenario : Scenario or None
        Designed on the worker; exactly one of ``scenario`` and ``plan`` is given.
    plan : Plan or None
        Already designed (studies that change only the network design once).
    measures : tuple of callables
        Module-level functions ``measure(plan, trajectory) -> dict`` whose scalars join the row.
    """

    key: str
    label: str
    values: dict
    scenario: Scenario | None = None
    plan: Plan | None = None
    measures: tuple[Callable, ...] = ()


@dataclass
class SweepProgress:
    """What a progress report shows: ``done`` of ``total`` rows (``reused`` of them from disk), ``failed``."""

    total: int
    done: int = 0
    failed: int = 0
    reused: int = 0
    started: float = field(default_factory=time.perf_counter)

    def eta(self) -> float | None:
        """Seconds left, from the rate of the runs computed so far; None before the first one."""
        computed = self.done - self.reused
        if computed <= 0:
            return None
        rate = computed / max(time.perf_counter() - self.started, 1e-9)
        return (self.total - self.done) / rate


def ensemble_available() -> bool:
    """Whether :mod:`formationkit.sim.ensemble` exists (runs are then batched where they can be)."""
    return importlib.util.find_spec(ENSEMBLE_MODULE) is not None


# ---------------------------------------------------------------------------- rows
def _scalar(value):
    """A table cell: numbers, strings, bools and None as they are (NaN as None), anything else as JSON text."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return None if not math.isfinite(value) else value
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:  # numpy scalars
        return _scalar(value.item())
    return json.dumps(value, separators=(",", ":"))


def cell_values(values: dict) -> dict:
    """``values`` as table cells (see :func:`_scalar`)."""
    return {k: _scalar(v) for k, v in values.items()}


def _headline(metrics_dict: dict) -> dict:
    """The scalar entries of a ``metrics.json`` summary, under their names."""
    return {
        k: _scalar(v)
        for k, v in metrics_dict.get("summary", {}).items()
        if v is None or isinstance(v, (bool, int, float, str))
    }


def _base_row(task: RunTask, seed) -> dict:
    return {**cell_values(task.values), "seed": seed, "key": task.key}


def _failure_row(task: RunTask, status: str, exc: BaseException | str) -> dict:
    seed = task.plan.scenario.seed if task.plan is not None else task.scenario.seed
    return {**_base_row(task, seed), "status": status, "message": str(exc)}


def _result_row(task: RunTask, plan, trajectory) -> dict:
    from ..analysis.lyapunov import evaluate_run

    metrics = evaluate_run(plan, trajectory).to_dict()
    row = {
        **_base_row(task, plan.scenario.seed),
        "status": metrics["status"],
        "message": metrics["status_detail"].get("message") or "",
    }
    report = getattr(plan.design, "topology_report", None)  # the graph report of chapter 4's design
    if report is not None and report.lambda0 is not None:
        row["lambda0"] = float(report.lambda0)
    row.update(_headline(metrics))
    for measure in task.measures:
        row.update(cell_values(measure(plan, trajectory)))
    return row


def _batches(designed: list[tuple[RunTask, object]]) -> list[list[tuple[RunTask, object]]]:
    """Groups of designed runs that one engine run can integrate together (singletons without the module)."""
    if len(designed) < 2 or not ensemble_available():
        return [[d] for d in designed]
    ensemble = importlib.import_module(ENSEMBLE_MODULE)
    groups: dict = {}
    single = []
    for item in designed:
        key = ensemble.batch_key(item[1])
        if key is None:
            single.append([item])
        else:
            groups.setdefault(key, []).append(item)
    return list(groups.values()) + single


def _simulate_batch(batch: list[tuple[RunTask, object]]) -> list[tuple[RunTask, object, object]]:
    """``(task, plan, trajectory or FormationError)`` for every run of a batch."""
    from ..sim.simulate import simulate

    if len(batch) > 1:
        ensemble = importlib.import_module(ENSEMBLE_MODULE)
        try:
            trajectories = ensemble.simulate_ensemble([plan for _, plan in batch])
            return [(t, p, tr) for (t, p), tr in zip(batch, trajectories)]
        except FormationError:
            pass  # one run's trouble must not decide the others': run them singly
    out = []
    for task, plan in batch:
        try:
            out.append((task, plan, simulate(plan)))
        except FormationError as exc:
            out.append((task, plan, exc))
    return out


def run_chunk(tasks: Sequence[RunTask], keep_trajectories: bool = False) -> list[tuple[dict, object]]:
    """Design, simulate and evaluate a chunk of runs (on a worker); ``[(row, dataset or None), ...]``.

    A run whose design raises a :class:`~formationkit.errors.FormationError` is a ``refused`` row, one
    whose simulation raises it a ``failed`` row, both with the message; a diverged run is a
    ``diverged`` row with its metrics.  Other exceptions are bugs and propagate.
    """
    from ..synthesis.plan import design

    results: dict[str, tuple[dict, object]] = {}
    designed = []
    for task in tasks:
        if task.plan is not None:
            designed.append((task, task.plan))
            continue
        try:
            designed.append((task, design(task.scenario)))
        except FormationError as exc:
            results[task.key] = (_failure_row(task, "refused", exc), None)
    for batch in _batches(designed):
        for task, plan, outcome in _simulate_batch(batch):
            if isinstance(outcome, FormationError):
                results[task.key] = (_failure_row(task, "failed", outcome), None)
            else:
                results[task.key] = (_result_row(task, plan, outcome), outcome.dataset if keep_trajectories else None)
    return [results[t.key] for t in tasks]


# ---------------------------------------------------------------------------- storage
class RowStore:
    """Finished rows on disk, one JSON file per content key (``DIR/rows/<key>.json``), written atomically.

    ``None`` as the directory keeps them in memory only (a study without ``-o``).  With
    ``trajectories``, a run counts as finished only once ``DIR/runs/<key>.nc`` exists too.
    """

    def __init__(self, directory: Path | None, trajectories: Path | None = None) -> None:
        self.directory = None if directory is None else Path(directory)
        self.trajectories = None if trajectories is None else Path(trajectories)
        self._memory: dict[str, dict] = {}

    def _path(self, key: str) -> Path:
        return self.directory / f"{key}.json"

    def get(self, key: str) -> dict | None:
        """The stored row of ``key``, or None when it is missing (or its trajectory is)."""
        if key in self._memory:
            return self._memory[key]
        if self.directory is None or not self._path(key).is_file():
            return None
        row = self._read(key)
        if row is None:
            return None
        if (
            self.trajectories is not None
            and not (self.trajectories / f"{key}.nc").is_file()
            and row.get("status") not in ("refused", "failed")
        ):  # those have no trajectory to wait for
            return None
        self._memory[key] = row
        return row

    def _read(self, key: str) -> dict | None:
        """The row file of ``key``, or None (with a warning: the run is computed again) if it is not a row.

        A row file truncated or garbled (a disk that filled, a hand edit) must not stop every resume:
        it is reported, naming the file and what is wrong, and the run counts as missing.
        """
        import warnings

        path = self._path(key)
        try:
            row = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            problem = f"not readable JSON ({exc})"
        else:
            if not isinstance(row, dict):
                problem = f"a JSON {type(row).__name__}, expected an object"
            elif row.get("key") != key:
                problem = f"its key is {row.get('key')!r}, expected {key!r}"
            elif not isinstance(row.get("status"), str):
                problem = "it has no status"
            else:
                return row
        warnings.warn(f"{path}: {problem}; that run is computed again", stacklevel=3)
        return None

    def put(self, row: dict, dataset=None) -> None:
        """Persist one row (its trajectory first: the row file is what marks the run as done)."""
        if dataset is not None and self.trajectories is not None:
            from ..io.netcdf import write_dataset

            write_dataset(dataset, self.trajectories / f"{row['key']}.nc")
        if self.directory is not None:
            write_json(self._path(row["key"]), row)
        self._memory[row["key"]] = row


# ---------------------------------------------------------------------------- pools
class Pool:
    """Where chunks of runs are computed; :meth:`map_unordered` yields ``(chunk, result or exception)``."""

    workers: int = 1

    def map_unordered(self, fn: Callable, chunks: list) -> Iterator[tuple[object, object]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the pool's processes (nothing for the in-process pool)."""


class InProcessPool(Pool):
    """Every run in this process, in order, without Dask (``--workers 1``)."""

    def map_unordered(self, fn: Callable, chunks: list) -> Iterator[tuple[object, object]]:
        for chunk in chunks:
            yield chunk, fn(chunk)


class DaskPool(Pool):
    """Runs on a ``dask.distributed`` cluster: a local one of worker processes, or an existing scheduler.

    A worker that dies mid-run loses only its chunk, which the scheduler gives to another worker;
    a chunk that kills every worker it is tried on (``KilledWorker``) is returned as its exception.
    """

    def __init__(self, client, cluster=None) -> None:
        self.client, self.cluster = client, cluster
        self.workers = max(1, len(client.scheduler_info().get("workers", {})))

    def map_unordered(self, fn: Callable, chunks: list) -> Iterator[tuple[object, object]]:
        from distributed import as_completed

        futures = {self.client.submit(fn, chunk, pure=False): k for k, chunk in enumerate(chunks)}
        try:
            for future in as_completed(futures):
                chunk = chunks[futures[future]]
                try:
                    yield chunk, future.result()
                except Exception as exc:  # KilledWorker, lost connection: the chunk's runs fail
                    if _is_bug(exc):
                        raise
                    yield chunk, exc
        finally:
            self.client.cancel(list(futures))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


def _is_bug(exc: Exception) -> bool:
    """An exception raised by formationkit's own code on the worker (re-raised), not by the cluster."""
    from distributed import KilledWorker

    if isinstance(exc, (KilledWorker, OSError, TimeoutError)):
        return False
    return type(exc).__module__.split(".")[0] not in ("distributed", "tornado", "asyncio")


def machine_workers() -> int:
    """Cores this process may use (one worker process each)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _connect(scheduler: str, timeout: float):
    """A ``distributed.Client`` of ``scheduler``, or FormationError within about ``timeout`` seconds.

    A port that accepts connections but is no Dask scheduler (a web server, ``nc -l``) never answers
    the handshake, and ``Client`` then waits for ever whatever its ``timeout``: the client is made in
    a daemon thread, and given up on when it has not connected in time.
    """
    import threading

    from distributed import Client

    box: dict = {}

    def make() -> None:
        try:
            box["client"] = Client(scheduler, timeout=f"{timeout}s")
        except Exception as exc:  # reported below
            box["error"] = exc

    thread = threading.Thread(target=make, daemon=True, name="formationkit-connect")
    thread.start()
    thread.join(timeout + 2)  # past the client's own timeout, which reports a real scheduler's failure
    if "client" in box:
        return box["client"]
    if "error" in box:
        raise FormationError(f"--scheduler {scheduler}: cannot connect ({box['error']})")
    raise FormationError(
        f"--scheduler {scheduler}: something listens there but does not answer as a Dask scheduler within "
        f"{timeout + 2:g} s; check the address (a scheduler's is printed by 'dask scheduler')"
    )


def _require_reachable(address: str, timeout: float) -> None:
    expected = f"--scheduler {address!r}: expected tcp://HOST:PORT with a port 1-65535, e.g. tcp://127.0.0.1:8786"
    try:
        parsed = urlparse(address if "://" in address else f"tcp://{address}")
        port = parsed.port  # ValueError for a port out of range or not a number
    except ValueError as exc:
        raise FormationError(f"{expected} ({exc})") from None
    if parsed.scheme not in ("tcp", "tls") or not parsed.hostname or port is None or port == 0:
        raise FormationError(expected)
    try:
        with socket.create_connection((parsed.hostname, parsed.port), timeout=timeout):
            pass
    except OSError as exc:
        raise FormationError(
            f"--scheduler {address}: no Dask scheduler answers within {timeout:g} s ({exc}); start one with "
            "'dask scheduler' (and workers with 'dask worker ADDRESS'), or leave --scheduler out to run on a "
            "local cluster"
        ) from None


def open_pool(
    workers: int = 0, scheduler: str | None = None, timeout: float = CONNECT_TIMEOUT_S, runs: int | None = None
) -> Pool:
    """The pool a study runs on.

    Parameters
    ----------
    workers : int
        1: in this process, without Dask; ``n > 1``: a local cluster of ``n`` worker processes;
        0: a local cluster with one worker process per core.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of an existing cluster (``workers`` is then ignored).
    timeout : float
        Seconds the scheduler may take to answer [s].
    runs : int, optional
        How many runs are left to compute (:func:`missing`), when known: none, and the pool is this
        process (no cluster is started, no scheduler contacted); a local cluster gets at most one
        worker per run (a single run is computed in this process).

    Raises
    ------
    FormationError
        If ``workers < 0`` or the scheduler does not answer within ``timeout``.
    """
    if workers < 0:
        raise FormationError(f"--workers = {workers}: expected 0 (one per core), 1 (in-process) or more")
    if runs is not None and runs <= 0:
        return InProcessPool()  # nothing to compute: nothing to start
    if scheduler is not None:
        _require_reachable(scheduler, timeout)
        client = _connect(scheduler, timeout)
        try:
            client.wait_for_workers(1, timeout=timeout)  # a cluster without workers would wait for ever
        except (TimeoutError, OSError):
            client.close()
            raise FormationError(
                f"--scheduler {scheduler}: the scheduler answers but has no workers after "
                f"{timeout:g} s; start some with 'dask worker {scheduler}'"
            ) from None
        return DaskPool(client)
    cores = machine_workers()
    n = workers or cores
    if n > cores:
        import warnings

        warnings.warn(
            f"--workers = {workers}: this machine gives formationkit {cores} core{'s' * (cores > 1)}; "
            f"using {cores} worker{'s' * (cores > 1)} (more would only wait for each other)",
            stacklevel=2,
        )
        n = cores
    if runs is not None:
        n = min(n, runs)  # a worker per run at most: more would wait for nothing
    if n == 1:
        return InProcessPool()
    import logging

    from distributed import Client, LocalCluster

    # each worker process gets its share of the cores for the compiled engine's threads (numba)
    threads = max(1, (os.cpu_count() or 1) // n)
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
        env={"NUMBA_NUM_THREADS": str(threads)},
    )
    return DaskPool(Client(cluster), cluster)


# ---------------------------------------------------------------------------- the loop
def _chunks(tasks: list[RunTask], workers: int) -> list[tuple[RunTask, ...]]:
    """One run per chunk, or, when runs can be batched, chunks that keep each worker busy a few times."""
    if not ensemble_available() or len(tasks) < 2:
        return [(t,) for t in tasks]
    size = 64 if workers == 1 else max(1, min(64, math.ceil(len(tasks) / (4 * workers))))
    return [tuple(tasks[i : i + size]) for i in range(0, len(tasks), size)]


def missing(tasks: Iterable[RunTask], store: RowStore | None) -> list[RunTask]:
    """The tasks whose rows ``store`` does not hold yet (each content key once, in order): what a study
    has left to compute.  Reads the stored rows only; nothing is imported, started or written."""
    unique = {t.key: t for t in tasks}
    if store is None:
        return list(unique.values())
    return [task for key, task in unique.items() if store.get(key) is None]


def execute(
    tasks: Iterable[RunTask],
    pool: Pool,
    store: RowStore | None = None,
    progress: Callable[[SweepProgress], None] | None = None,
    keep_trajectories: bool = False,
) -> list[dict]:
    """The rows of ``tasks``, in their order: stored ones reused, missing ones computed on ``pool``.

    Each computed row is persisted in ``store`` as soon as its chunk returns, so an interruption
    (Ctrl-C, a killed client) loses only the runs in flight.  Tasks with equal keys are one run.

    Parameters
    ----------
    tasks : iterable of RunTask
    pool : Pool
        From :func:`open_pool`.
    store : RowStore, optional
        Where rows persist (in memory if None).
    progress : callable, optional
        Called with a :class:`SweepProgress` once at the start and after every chunk.
    keep_trajectories : bool
        Ship each run's Dataset back and store it (``store.trajectories``).
    """
    tasks = list(tasks)
    store = store if store is not None else RowStore(None)
    unique = {t.key: t for t in tasks}
    state = SweepProgress(total=len(unique))
    pending = missing(unique.values(), store)
    left = {t.key for t in pending}
    for key in unique:
        if key not in left:
            state.done += 1
            state.reused += 1
            state.failed += store.get(key).get("status") in FAILED_STATUSES
    state.started = time.perf_counter()
    if progress is not None:
        progress(state)
    keep = keep_trajectories and store.trajectories is not None
    fn = _ChunkRunner(keep)
    chunks = _chunks(pending, pool.workers) if pending else []  # nothing missing: the pool is not asked
    for chunk, result in pool.map_unordered(fn, chunks):
        if isinstance(result, BaseException):
            result = [
                (_failure_row(t, "failed", f"the worker running it died ({type(result).__name__}: {result})"), None)
                for t in chunk
            ]
        for row, dataset in result:
            store.put(row, dataset)
            state.done += 1
            state.failed += row["status"] in FAILED_STATUSES
        if progress is not None:
            progress(state)
    return [store.get(t.key) for t in tasks]


@dataclass(frozen=True)
class _ChunkRunner:
    """:func:`run_chunk` with its option bound (picklable, unlike a lambda)."""

    keep_trajectories: bool

    def __call__(self, chunk):
        return run_chunk(chunk, self.keep_trajectories)
