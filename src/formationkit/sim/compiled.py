"""The compiled engine: a run, or a batch of runs, integrated by the fused numba kernel of :mod:`.kernels`.

Chapter 4's linear protocols on a perfect network spend a NumPy engine's step in per-call overhead
(some 40 small array operations per right-hand side: 130 us per RK4 step at N = 10 on the project's
machine).  This path packs everything a run needs into arrays once and integrates chunks of steps
in one call of a compiled kernel that fuses, per stage, the protocol, the linear plant (4.4) and the
network's relative sums of all messages (one CSR pass).  Time-dependent references (``h``, ``h'``
and ``u_0``) are evaluated for a whole chunk of stage times at once (:meth:`Formation.evaluate_many`),
outside the kernel.

It covers (:func:`compiled_support` says why not otherwise): RK4; one group on every node, of
linear agents (4.4) or of Example-2's quadrotors with their cascade in acceleration mode (4.74)-(4.77),
on the thesis model (2.9) or the rigid body (2.6)-(2.7) (not RotorPy's); a perfect network or one
whose only effect is a topology schedule (``network.schedule``, faults folded in: the run is cut into
chunks where a graph changes, each integrated on the graph in force at its steps' starts, and the
channel counts the traffic as the NumPy engine's would) or delays (``network.output_delay``,
``input_delay``: the kernel keeps both histories as the NumPy engine does, one run per call);
protocols (4.34), (4.56) (switching or boundary layer), (4.25) and (4.11) (not on schedules or
delays).  Anything else (loss, noise, range links) runs on the NumPy reference
(``simulation.engine = "auto"``).
A quadrotor's altitude references ``Z_r, Zd_r, Zdd_r`` are evaluated per chunk like ``h``.

A batch (:class:`CompiledBatch`) is several runs of the same structure (fleet size, protocol kind,
step, duration, save interval) integrated in one kernel call per chunk; each member has its own
gains, graph, formation, leader input, initial state and protocol start, and its arithmetic is that
of its run alone (see :mod:`.kernels`), so a member's recording equals the run's bit for bit.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..controllers.pid import PidGains
from ..controllers.quadrotor_cascade import AttitudeMap, CascadeController, GuidanceMode
from ..dynamics.quadrotor import RotationalModel
from ..enums import Engine, Integrator, MissionKind
from ..network.channel import Links
from ..plants.linear import LinearPlant
from ..plants.quadrotor import QuadrotorPlant
from ..protocols.edge_adaptive import EdgeAdaptiveProtocol
from ..protocols.full_access import FullAccessProtocol
from ..protocols.observer_tvf import LeaderInputProtocol, ObserverProtocol
from ..synthesis.specs import SimulationSettings
from .recording import Recording, RunStatus, Status, divergence_status
from .runtime import Runtime

__all__ = [
    "AUTO_MAX_NODES",
    "CHUNK_FLOATS",
    "CompiledBatch",
    "compiled_support",
    "has_delays",
    "integrate_compiled",
    "plan_support",
    "plant_kind",
    "plant_support",
    "protocol_mode",
    "quadrotor_parameters",
    "uses_compiled",
]

#: Floats of references (``h``, ``h'``) one chunk may hold: bounds the chunk's steps for large fleets.
CHUNK_FLOATS = 1_000_000
#: Most steps one kernel call integrates (a progress report between calls).
CHUNK_STEPS = 2000
#: Steps of each of the four short chunks that load and time the tiles on one thread and on threads
#: (:class:`TileThreads`).
PROBE_STEPS = 1
#: A run whose steps would take less than this on one thread [s] never starts threads (:class:`TileThreads`).
THREADED_MIN_SECONDS = 1.0

#: Largest fleet of linear agents (nodes, leader included) that ``engine = "auto"`` integrates on the
#: kernel.  Measured on the project's 2-core machine (protocol (4.34), double integrators, wall clock, two
#: threads): the kernel 10x the NumPy engine at N = 10, 2.3x at N = 1 000, 1.7x at N = 10 000, 1.4x at
#: N = 30 000, 0.93x at N = 50 000 and 0.72x at N = 100 000, where the kernel's per-stage passes no longer
#: fit the caches and NumPy's whole-row products stream better.  Quadrotor fleets are compiled at any
#: size (their per-vehicle cascade dominates: 4x NumPy at N = 6 000).
AUTO_MAX_NODES = 32_768

_MODES = {ObserverProtocol: 0, LeaderInputProtocol: 1, FullAccessProtocol: 2, EdgeAdaptiveProtocol: 3}
#: The kernel's plant kinds (``kernels.LINEAR, QUAD_THESIS, QUAD_RIGID``), spelled here so that numba
#: is imported only when a kernel runs.
LINEAR, QUAD_THESIS, QUAD_RIGID = 0, 1, 2
_QUAD_KINDS = {RotationalModel.THESIS: QUAD_THESIS, RotationalModel.RIGID_BODY: QUAD_RIGID}


@functools.cache
def _threadsafe_layer() -> bool:
    """numba's threading layer may be entered by several Python threads at once (``omp``, ``tbb``).

    ``workqueue``, numba's fallback, aborts the process when two threads launch parallel regions
    together; under it only the main thread runs tiles in parallel (:func:`parallel_tiles`).
    """
    try:
        import numba
        from numba.np.ufunc import parallel

        parallel._launch_threads()
        return numba.threading_layer() != "workqueue"
    except (ImportError, AttributeError, ValueError, RuntimeError):  # another numba: serial off the main thread
        return False


def _thread_count() -> int:
    """numba's thread count (``NUMBA_NUM_THREADS``, or what ``numba.set_num_threads`` set)."""
    import numba

    return numba.get_num_threads()


def parallel_tiles() -> bool:
    """Whether a kernel called from this thread may run its tiles on numba's threads."""
    return threading.current_thread() is threading.main_thread() or _threadsafe_layer()


class TileThreads:
    """Whether the next kernel call runs a large block's tiles on numba's threads: measured, not assumed.

    Threads pay on free cores; with a core busy with another process, each of a step's eight parallel
    regions waits at its barrier for a descheduled thread (measured: 15x slower than one thread at
    N = 1e4 on the project's 2-core machine with one busy process).  So a run times a short chunk of
    :data:`PROBE_STEPS` steps on the calling thread first (after one untimed chunk there: a mode's first
    call loads its kernel, or compiles it on a machine's first run).  If the rest of the run would take
    less than :data:`THREADED_MIN_SECONDS` there, it stays there: loading the threaded kernel and starting
    numba's threads (a few hundred ms in a fresh process) could cost more than they save.  Otherwise it
    starts the threads, times a chunk on them (again after an untimed one), keeps the faster, and times the other again once the time spent
    since its last timing is ``1 / overhead`` times what that timing would cost (so timing the slower
    mode costs at most ``overhead`` of the run), since the load on a machine changes.  The results are
    the same bit for bit either way (a tile writes only its own columns): the choice changes the speed
    of a run, never its numbers.

    Parameters
    ----------
    allowed : bool
        Whether threads may run at all (:func:`parallel_tiles`, a block large enough, more than one thread).
    steps : int
        The run's steps.
    overhead : float
        The largest share of a run spent timing the mode not in use.
    """

    def __init__(self, allowed: bool, steps: int, overhead: float = 0.05) -> None:
        self.allowed = allowed
        self.overhead = overhead
        self.left = steps
        self.per_step = {True: math.inf, False: math.inf}
        self._calls = {True: 0, False: 0}
        self._since = 0.0  # seconds spent in the chosen mode since the other was last timed
        self._steps = 1

    def choose(self) -> bool:
        """The mode of the next call: one thread first, then threads, then the faster, the other now and then."""
        if not self.allowed or math.isinf(self.per_step[False]):
            return False
        if math.isinf(self.per_step[True]):
            if self.per_step[False] * self.left < THREADED_MIN_SECONDS:
                self.allowed = False  # a short run: threads cannot pay
                return False
            _launch_threads()
            return True
        best = self.per_step[True] <= self.per_step[False]
        cost = self.per_step[not best] * self._steps
        return (not best) if self._since * self.overhead >= cost else best

    def record(self, threads: bool, steps: int, seconds: float) -> None:
        """The time one call with ``threads`` took for ``steps`` steps (a mode's first call is not timed)."""
        self.left -= steps
        self._calls[threads] += 1
        if steps <= 0 or self._calls[threads] == 1:
            return
        best = self.per_step[True] <= self.per_step[False]
        self.per_step[threads] = seconds / steps
        self._steps = steps
        self._since = self._since + seconds if threads == best else 0.0


def _launch_threads() -> None:
    """Start numba's thread pool now, so that a timing of the threaded tiles does not include it."""
    from numba.np.ufunc import parallel

    parallel._launch_threads()


def protocol_mode(protocol) -> int | None:
    """The kernel's mode of ``protocol`` (exact type), or None if the kernel does not implement it."""
    return _MODES.get(type(protocol))


def plan_support(plan, settings: SimulationSettings | None = None) -> str | None:
    """Why the compiled kernel cannot integrate ``plan`` (with ``settings``, default the plan's); None when it can."""
    settings = plan.settings if settings is None else settings
    if plan.scenario.mission_kind is not MissionKind.TVF:
        return "only chapter-4 runs (not the chapter-2 and chapter-3 missions) are compiled"
    if plan.scenario.safety is not None and plan.scenario.safety.filter != "none":
        return "[safety] filter = 'cbf' (the barrier filter's per-agent QP is not compiled)"
    if settings.integrator != Integrator.RK4:
        return f"simulation.integrator = {settings.integrator.value!r} (the kernel is RK4)"
    team = plan.team
    if len(team) != 1:
        return "the team has several groups (one group on every node is compiled)"
    reason = plant_support(team[0].plant)
    if reason is not None:
        return reason
    spec = plan.network
    if spec is not None and _effects_beyond_schedule_and_delays(spec):
        return "the [network] table has effects beyond a schedule and delays (range links, loss or noise)"
    if protocol_mode(plan.protocol) is None:
        return f"protocol {plan.protocol.equation} of type {type(plan.protocol).__name__} has no kernel"
    if has_delays(plan) and protocol_mode(plan.protocol) == _MODES[EdgeAdaptiveProtocol]:
        return "protocol (4.11) reads its neighbours per link, which the kernel does not delay"
    if plan.design.leader_input is not None and len(plan.design.leader_input) != plan.design.agent.p:
        return "the leader input has entries beyond the model's p"
    return None


def _effects_beyond_schedule_and_delays(spec) -> bool:
    """Whether ``[network]`` does more to messages than switch the graph on a schedule (faults folded in) and
    delay them (``output_delay``, ``input_delay``)."""
    return spec.link_range is not None or spec.loss is not None or spec.noise_std > 0


def has_delays(plan) -> bool:
    """Whether ``plan``'s network delays messages or commands at some time (``network.output_delay``,
    ``network.input_delay``)."""
    spec = plan.network
    if spec is None:
        return False
    return any(d is not None and d.active for d in (spec.output_delay, spec.input_delay))


def _schedule_of(loop: Runtime):
    """The run's topology schedule (:class:`~formationkit.network.schedule.TopologySchedule`), None for a fixed graph."""
    spec = loop.plan.network
    return None if spec is None else spec.schedule


def plant_kind(plant) -> int | None:
    """The kernel's plant kind of ``plant`` (:data:`kernels.LINEAR`, ``QUAD_THESIS``, ``QUAD_RIGID``), None if none."""
    if type(plant) is LinearPlant:
        return LINEAR
    if type(plant) is QuadrotorPlant:
        return _QUAD_KINDS[plant.quadrotor.model]
    return None


def plant_support(plant) -> str | None:
    """Why the kernel cannot fly ``plant``; None when it can (linear agents, Example-2's quadrotors)."""
    kind = plant_kind(plant)
    if kind is None:
        return f"the team's plant {type(plant).__name__} has no kernel (linear agents and quadrotor groups have)"
    if kind != LINEAR:
        c = plant.controller
        if (
            plant.path is not None
            or c.mode is not GuidanceMode.ACCELERATION
            or c.attitude_map is not AttitudeMap.FEEDBACK_LINEARIZATION
            or plant.altitude is None
        ):
            return "the quadrotors are not flown in acceleration mode with the map (4.76) (chapter 4's case)"
    return None


def quadrotor_parameters(controller: CascadeController) -> np.ndarray:
    """The kernel's parameter vector (``kernels.QP_SIZE``) of a cascade and its vehicle (layout: ``kernels.QP_*``).

    Every derived constant is computed here as the NumPy reference computes it (``b l``,
    ``omega_max^2``, ``(I_y - I_z) / I_x``, ``1 / (k_i T_t)`` ...), so the kernel uses the same doubles.
    """
    from . import kernels as k

    P = controller.quadrotor.params
    qp = np.zeros(k.QP_SIZE)
    qp[k.QP_MASS], qp[k.QP_G], qp[k.QP_IX], qp[k.QP_IY], qp[k.QP_IZ] = P.mass, P.g, P.Ix, P.Iy, P.Iz
    qp[k.QP_B], qp[k.QP_BL], qp[k.QP_SIGMA] = P.b, P.b * P.arm, P.sigma
    qp[k.QP_KFX], qp[k.QP_KFY], qp[k.QP_KFZ] = P.Kf
    qp[k.QP_WMIN], qp[k.QP_WMAX], qp[k.QP_WMIN2], qp[k.QP_WMAX2] = (
        P.omega_min,
        P.omega_max,
        P.omega_min**2,
        P.omega_max**2,
    )
    qp[k.QP_TILT] = controller.reference_tilt
    qp[k.QP_ROLL_C], qp[k.QP_PITCH_C], qp[k.QP_YAW_C] = (P.Iy - P.Iz) / P.Ix, (P.Iz - P.Ix) / P.Iy, (P.Ix - P.Iy) / P.Iz
    qp[k.QP_JR_X], qp[k.QP_JR_Y], qp[k.QP_JR] = P.Jr / P.Ix, P.Jr / P.Iy, P.Jr
    for offset, pid in ((k.QP_ALT, controller.altitude), (k.QP_YAW, controller.yaw), (k.QP_ATT, controller.attitude)):
        qp[offset : offset + k.PID_SIZE] = _pid_parameters(pid)
    return qp


def _pid_parameters(pid: PidGains) -> list[float]:
    limited = not (pid.u_min == -math.inf and pid.u_max == math.inf)
    return [
        pid.kp,
        pid.ki,
        pid.kd,
        pid.tau,
        pid.u_min,
        pid.u_max,
        1.0 / (pid.ki * pid.tracking_tau) if pid.ki > 0.0 else 0.0,
        1.0 / pid.tau if pid.tau > 0.0 else 0.0,
        1.0 if limited else 0.0,
    ]


def compiled_support(loop, settings: SimulationSettings) -> str | None:
    """Why the compiled kernel cannot integrate the runtime ``loop`` with ``settings``; None when it can."""
    if loop.plan.scenario.mission_kind is not MissionKind.TVF:
        return "only chapter-4 runs (not the chapter-2 and chapter-3 missions) are compiled"
    reason = plan_support(loop.plan, settings)
    if reason is None and loop.layout.single is None:
        reason = "the runtime has run state the kernel does not model"
    return reason


def uses_compiled(plan, settings: SimulationSettings | None = None) -> bool:
    """True if ``simulate(plan)`` integrates on the compiled kernel (``simulation.engine`` and the support).

    ``auto`` compiles every run the kernel supports, discontinuous (4.56) with the switching function
    (4.58) included.  There the compiled engine is the reference: chattering amplifies rounding, so
    its results and the NumPy engine's part by more than rounding (measured: 1.7e-5 relative in the
    states of ``double-integrator-leader-input`` over 45 s) while agreeing on what the run shows
    (final errors, settling times; ``tests/test_compiled_chattering.py`` states the tolerances).
    ``auto`` keeps fleets of more than :data:`AUTO_MAX_NODES` linear agents on NumPy, whose
    whole-array operations are as fast there (see the constant).
    """
    settings = plan.settings if settings is None else settings
    if settings.engine == Engine.NUMPY or plan_support(plan, settings) is not None:
        return False
    if settings.engine == Engine.COMPILED:
        return True
    return plan.topology.n_nodes <= AUTO_MAX_NODES or plant_kind(plan.team[0].plant) != LINEAR


# ---------------------------------------------------------------------------------------------- packing
def _triplets(per_kind: Sequence[Sequence[np.ndarray | None]]) -> tuple:
    """The triplet store of :func:`kernels.matvec`: ``per_kind[k][m]`` is matrix ``k`` of block ``m`` (None: empty).

    Returns ``(ptr (kinds, blocks + 1), rows, cols, vals)``, each matrix's nonzeros row-major.
    """
    kinds, blocks = len(per_kind), len(per_kind[0])
    ptr = np.zeros((kinds, blocks + 1), dtype=np.int64)
    rows, cols, vals = [], [], []
    total = 0
    for k, matrices in enumerate(per_kind):
        ptr[k, 0] = total
        for m, M in enumerate(matrices):
            if M is None:
                r = c = np.zeros(0, dtype=np.int64)
                v = np.zeros(0)
            else:
                M = np.asarray(M, dtype=float)
                r, c = np.nonzero(M)
                v = M[r, c]
            rows.append(r.astype(np.int64))
            cols.append(c.astype(np.int64))
            vals.append(np.asarray(v, dtype=float))
            total += r.size
            ptr[k, m + 1] = total
    return (ptr, np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))


def _member_matrices(loop: Runtime, mode: int) -> tuple:
    """``(C, A, B, K, Q, Mz, FF, B^+, B^T S, B^T Q)`` of one run (None where the mode needs none)."""
    a = loop.mission.agent
    proto = loop.protocol
    g = proto.gains
    if mode in (0, 1):
        Mz, FF = proto._M, proto._FF
    else:
        Mz, FF = g.Acl, g.F
    BtS = proto._BtS if mode == 1 else None
    BtQ = proto._BtQ if mode == 1 else None
    return (a.C, a.A, a.B, g.K, g.Q, Mz, FF, loop.mission._Bpinv, BtS, BtQ)


def _csr(topology) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """In-edges of every node in the graph's order: ``(indptr (N+2,), src, w, edge index)``; none for the leader."""
    order = np.argsort(topology.targets, kind="stable")
    counts = np.bincount(np.asarray(topology.targets, dtype=np.int64), minlength=topology.n_nodes)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return (
        indptr,
        np.asarray(topology.sources, dtype=np.int64)[order],
        np.asarray(topology.weights, dtype=float)[order],
        order.astype(np.int64),
    )


def _unsigned(a: np.ndarray) -> np.ndarray:
    """Indices as ``uint64``: numba then skips the negative-index test of every gather."""
    return np.asarray(a).astype(np.uint64)


def _formation_key(loop: Runtime) -> str:
    """Equal keys, equal references ``h(t)``: the formation table and what it is built for."""
    sc = loop.plan.scenario
    return json.dumps(
        [sc.formation.model_dump(mode="json"), sc.graph.followers, loop.mission.agent.n, loop.mission.agent.q],
        sort_keys=True,
    )


def _leader_key(loop: Runtime) -> str | None:
    u0 = loop.mission.leader_input
    return None if u0 is None else repr([str(e) for e in u0.exprs])


def _plant_parameters(loop: Runtime) -> np.ndarray | None:
    """The quadrotors' parameter vector of a run (:func:`quadrotor_parameters`); None for linear agents."""
    plant = loop.blocks[0].plant
    return None if plant_kind(plant) == LINEAR else quadrotor_parameters(plant.controller)


def _altitude_key(loop: Runtime) -> str | None:
    plant = loop.blocks[0].plant
    return None if plant_kind(plant) == LINEAR else repr([str(e) for e in plant.altitude.exprs])


def _block_key(mats: tuple, loop: Runtime, qp: np.ndarray | None) -> bytes:
    """Runs with equal keys share every matrix, scalar gain and vehicle: they can be stacked into one block."""
    proto = loop.protocol
    parts = [
        np.asarray(
            [
                loop.mission.start,
                float(getattr(proto, "alpha", 0.0)),
                float(getattr(proto, "epsilon", 0.0)),
                float(getattr(proto, "k", 0.0)),
            ]
        ).tobytes(),
        b"-" if qp is None else qp.tobytes(),
    ]
    for M in mats:
        parts.append(b"-" if M is None else np.asarray(M, dtype=float).tobytes() + str(np.shape(M)).encode())
    return b"|".join(parts)


class CompiledBatch:
    """Runs of one structure, packed for the kernel (see the module docstring).

    Runs that share every matrix and gain (seeds, initial states, formations, graphs, leader inputs
    may differ) are stacked on the node axis into one *block*, a block-diagonal system the kernel
    integrates as one wide fleet; runs with other gains form other blocks of the same kernel call.

    Parameters
    ----------
    members : sequence of (Runtime, X0)
        Each run's runtime and flat initial state; :func:`compiled_support` must accept each.
    settings : SimulationSettings
        Shared by every member (step, duration, save interval, divergence limit).

    Raises
    ------
    ValueError
        Members of different structure (fleet size, protocol kind, model sizes, edge count for (4.11)).
    """

    def __init__(self, members: Sequence[tuple[Runtime, np.ndarray]], settings: SimulationSettings) -> None:
        if not members:
            raise ValueError("a compiled batch needs at least one run")
        self.loops = [loop for loop, _ in members]
        first = self.loops[0]
        self.mode = mode = protocol_mode(first.protocol)
        a = first.mission.agent
        self.n, self.p, self.q, self.N1 = a.n, a.p, a.q, first.n_nodes
        self.size = first.size
        self.E = first.layout.n_edge_states
        self.plant = plant_kind(first.blocks[0].plant)
        self.ns = first.blocks[0].plant.n_states if self.plant != LINEAR else self.n
        for loop in self.loops[1:]:
            b = loop.mission.agent
            if (
                protocol_mode(loop.protocol),
                plant_kind(loop.blocks[0].plant),
                b.n,
                b.p,
                b.q,
                loop.n_nodes,
                loop.size,
            ) != (mode, self.plant, self.n, self.p, self.q, self.N1, self.size):
                raise ValueError(
                    "runs of different structure cannot share a compiled batch "
                    "(protocol kind, plant kind, model sizes, fleet size and state size must agree)"
                )
        smooth = {bool(loop.protocol.smooth) for loop in self.loops}
        if len(smooth) != 1:
            raise ValueError("smooth and discontinuous (4.56) runs cannot share a compiled batch")
        self.smooth = smooth.pop()
        self.settings = settings
        M = len(self.loops)
        X0s = [np.asarray(X0, dtype=float) for _, X0 in members]
        per_run = [_member_matrices(loop, mode) for loop in self.loops]
        vehicles = [_plant_parameters(loop) for loop in self.loops]
        blocks: dict[bytes, list[int]] = {}
        for k, (loop, mats, qp) in enumerate(zip(self.loops, per_run, vehicles)):
            blocks.setdefault(_block_key(mats, loop, qp), []).append(k)
        self.blocks = list(blocks.values())
        self.runs = np.concatenate([np.asarray(b, dtype=np.int64) for b in self.blocks])
        self.runs_ptr = np.cumsum([0] + [len(b) for b in self.blocks]).astype(np.int64)
        heads = [b[0] for b in self.blocks]
        self.mats = _triplets([[per_run[h][k] for h in heads] for k in range(10)])
        self.start = np.array([self.loops[h].mission.start for h in heads], dtype=float)
        self.alpha = np.array([float(getattr(self.loops[h].protocol, "alpha", 0.0)) for h in heads])
        self.eps = np.array([float(getattr(self.loops[h].protocol, "epsilon", 0.0)) for h in heads])
        self.kgain = np.array([float(getattr(self.loops[h].protocol, "k", 0.0)) for h in heads])
        self.qp = np.array([np.zeros(1) if vehicles[h] is None else vehicles[h] for h in heads])
        # block layout: [x (n, nb N1) | z (width, nb N1) | edges (nb E)], run b on columns b N1 ... (see kernels._stack)
        rows = self.size - self.E
        states = []
        for block in self.blocks:
            nb = len(block)
            Xb = np.empty(nb * self.size)
            node = Xb[: rows * nb].reshape(rows // self.N1, nb * self.N1)
            for b, k in enumerate(block):
                X0 = X0s[k]
                node[:, b * self.N1 : (b + 1) * self.N1] = X0[:rows].reshape(rows // self.N1, self.N1)
                Xb[rows * nb + b * self.E : rows * nb + (b + 1) * self.E] = X0[rows:]
            states.append(Xb)
        self.X = np.concatenate(states)
        self.xoff = np.cumsum([0] + [s.size for s in states]).astype(np.int64)
        self.delays = any(has_delays(loop.plan) for loop in self.loops)
        if self.delays and M > 1:
            raise ValueError("runs with delays are compiled one per batch (their histories are their own)")
        self._schedules = [_schedule_of(loop) for loop in self.loops]
        self._pack_links(
            [loop.topology if sch is None else sch.topologies[0] for loop, sch in zip(self.loops, self._schedules)]
        )
        self._refs: dict[str, int] = {}
        self.refidx = np.array(
            [self._refs.setdefault(_formation_key(loop), len(self._refs)) for loop in self.loops], dtype=np.int64
        )
        self._ref_loops = {r: loop for loop, r in zip(self.loops, self.refidx)}
        static = all(loop.mission.formation.time_invariant for loop in self._ref_loops.values())
        self._static = self._formation_references(np.zeros(1)) if static else None
        self._u0s: dict[str | None, int] = {}
        self.u0idx = np.array(
            [self._u0s.setdefault(_leader_key(loop), len(self._u0s)) for loop in self.loops], dtype=np.int64
        )
        self._u0_loops = {r: loop for loop, r in zip(self.loops, self.u0idx)}
        self._alts: dict[str | None, int] = {}
        self.altidx = np.array(
            [self._alts.setdefault(_altitude_key(loop), len(self._alts)) for loop in self.loops], dtype=np.int64
        )
        self._alt_loops = {r: loop for loop, r in zip(self.loops, self.altidx)}
        self.bad_step = np.full(M, -1, dtype=np.int64)
        self.bad_X = np.zeros((M, self.size))
        self._begin()

    def _pack_links(self, topologies: Sequence) -> None:
        """The kernel's in-edge arrays (``indptr``, ``iptr``, ``src``, ``w``, ``eidx``) for one graph per member."""
        indptrs, srcs, ws, eidxs = [], [], [], []
        edge_base = 0
        for block in self.blocks:
            ptr = [np.zeros(1, dtype=np.int64)]
            for b, k in enumerate(block):
                indptr, src, w, order = _csr(topologies[k])
                ptr.append(indptr[1:] + edge_base)
                srcs.append(src + b * self.N1)
                ws.append(w)
                eidxs.append(order + b * self.E)
                edge_base += src.size
            indptrs.append(np.concatenate(ptr))
        self.topologies = list(topologies)
        self.deg = np.zeros(self.N1)  # the in-degrees of the one run with delays (its messages' relative sums)
        if self.delays:
            self.deg[1:] = Links(topologies[0]).degree
        self.indptr = _unsigned(np.concatenate(indptrs))
        self.iptr = np.cumsum([0] + [i.size for i in indptrs]).astype(np.int64)
        self.src = _unsigned(np.concatenate(srcs))
        self.w = np.concatenate(ws)
        self.eidx = _unsigned(np.concatenate(eidxs))

    def _graph_steps(self, n_total: int) -> tuple[np.ndarray, list[np.ndarray | None]]:
        """The steps at which some member's scheduled graph changes, and each member's graph index per step.

        A step integrates on the graph in force at its start ``t_k = k dt`` (as
        :meth:`~formationkit.network.channel.NetworkChannel.begin_step` takes it on the NumPy engine).
        """
        t = np.arange(n_total) * self.settings.dt
        per_member = [None if sch is None else sch.index_many(t) for sch in self._schedules]
        changes = [np.flatnonzero(np.diff(idx)) + 1 for idx in per_member if idx is not None]
        steps = np.unique(np.concatenate(changes)) if changes else np.zeros(0, dtype=np.int64)
        return steps, per_member

    def _chunk_steps(self) -> int:
        per_step = 2 * len(self._refs) * 2 * self.n * self.N1
        return int(max(1, min(CHUNK_STEPS, CHUNK_FLOATS // max(1, per_step))))

    def _threaded_blocks(self) -> bool:
        """Whether some block is large enough for the kernel to run its tiles on threads."""
        from .kernels import PARALLEL_NODES

        return any(len(b) * self.N1 >= PARALLEL_NODES for b in self.blocks)

    def _chunks(self, n_total: int, probes: bool, switches: np.ndarray = ()) -> list[tuple[int, int]]:
        """The kernel calls' step ranges ``(k0, k1)``: four probes of :data:`PROBE_STEPS` first where ``probes``,
        and a cut at every step in ``switches`` (a graph in force changes there).

        Where a run is cut does not change its results (the references are functions of the stage
        times, the saved states those of the steps).
        """
        chunk = self._chunk_steps()
        cuts = sorted({int(k) for k in switches if 0 < k < n_total} | {n_total})
        bounds = [0]
        if probes:
            bounds += [min(n_total, k * PROBE_STEPS) for k in range(1, 5)]
        for cut in cuts:
            while bounds[-1] < cut:
                bounds.append(min(cut, bounds[-1] + chunk))
        spans = [(a, b) for a, b in itertools.pairwise(sorted(set(bounds))) if b > a]
        return spans or [(0, 0)]

    def _formation_references(self, tt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``h``, ``h'`` of the distinct formations at the stage times ``tt``, each ``(R, T, n, N1)``."""
        H = np.empty((len(self._refs), tt.size, self.n, self.N1))
        Hd = np.empty((len(self._refs), tt.size, self.n, self.N1))
        H[..., 0] = 0.0  # the leader's columns: h_0 = 0
        Hd[..., 0] = 0.0
        for r, loop in self._ref_loops.items():
            loop.mission.formation.evaluate_many(tt, out=(H[r, :, :, 1:], Hd[r, :, :, 1:]))
        return H, Hd

    def _references(self, tt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The chunk's references; time-invariant formations once for all (a time axis of length 1)."""
        T = tt.size
        H, Hd = self._static if self._static is not None else self._formation_references(tt)
        U0 = np.zeros((len(self._u0s), T, self.p))
        for r, loop in self._u0_loops.items():
            if loop.mission.leader_input is not None:
                U0[r] = np.broadcast_to(loop.mission.leader_input.stacked(tt), (self.p, T)).T
        ALT = np.zeros((len(self._alts), T, 3))
        for r, loop in self._alt_loops.items():
            if self.plant != LINEAR:
                ALT[r] = np.broadcast_to(loop.blocks[0].plant.altitude.stacked(tt), (3, T)).T
        return H, Hd, U0, ALT

    def _links_for(self, k0: int, k1: int, graph_index: list[np.ndarray | None]) -> None:
        """Pack the graphs in force over steps ``k0 .. k1 - 1``, one per member (chunks are cut where one changes)."""
        if k1 <= k0:
            return
        wanted = [
            self.topologies[m] if idx is None else sch.topologies[idx[k0]]
            for m, (sch, idx) in enumerate(zip(self._schedules, graph_index))
        ]
        if any(a is not b for a, b in zip(wanted, self.topologies)):
            self._pack_links(wanted)

    def _account_links(self, k0: int, k1: int, alive: np.ndarray) -> None:
        """Let each member's network channel (a schedule, delays) count the steps ``k0 ..`` it integrated in this chunk: to
        ``k1 - 1``, or to the step after which it diverged (the NumPy engine begins that step and stops)."""
        for m, loop in enumerate(self.loops):
            if not loop.channel.stepped or not alive[m]:
                continue
            kb = int(self.bad_step[m])
            last = k1 - 1 if kb < 0 else min(k1 - 1, kb)
            if last >= k0:
                loop.channel.hold_links(k0 * self.settings.dt, last - k0 + 1)

    @staticmethod
    def _grid(k0: int, k1: int, dt: float, stride: int, S: int, final: bool):
        """Stage times ``tt``, steps and record slots of the chunk of steps ``k0..k1`` (see ``run_chunk``)."""
        T = k1 - k0
        ks = np.arange(k0, k1 + 1)
        t = ks * dt  # t_k = k dt, as the NumPy engine computes it
        hstep = t[1:] - t[:-1]
        tt = np.empty(2 * T + 1)
        tt[0::2] = t
        tt[1::2] = t[:-1] + 0.5 * hstep
        slot = np.where(ks % stride == 0, ks // stride, -1).astype(np.int64)
        if final:
            slot[-1] = S - 1
        return tt, hstep, slot

    def run(self, progress: Callable[[float], None] | None = None) -> list[Recording]:
        """Integrate every member over ``[0, t_end]``; one :class:`Recording` per member, in order.

        ``progress`` is called with the simulated time [s] after each chunk.
        """
        self.advance(self.settings.n_steps, progress)
        return self.recordings()

    def _begin(self) -> None:
        """The run's record arrays, thread choice, graph switches and kernel calls still to make."""
        s = self.settings
        S, M = s.save_times.size, len(self.loops)
        self.k = 0
        self.rec_X = np.empty((M, S, self.size))
        self.rec_u = np.empty((M, S, self.p, self.N1))
        self._threads = TileThreads(parallel_tiles() and self._threaded_blocks() and _thread_count() > 1, s.n_steps)
        switches, self._graph_index = self._graph_steps(s.n_steps)
        self._pending_chunks = self._chunks(s.n_steps, probes=self._threads.allowed, switches=switches)
        self.rec_a = np.empty_like(self.rec_u) if self.delays else self.rec_u
        self._histories = self._empty_histories()

    def _delay_functions(self) -> tuple:
        """``(tau_out, tau_in)`` of the one run (:class:`~formationkit.network.history.PiecewiseDelay`, None where absent)."""
        loop = self.loops[0]
        out = getattr(loop.channel, "output_delay", None)
        return (None if out is None else out.delay), loop.mission.input_delay

    def _empty_histories(self) -> tuple:
        """The delays' rings, sized as :class:`~formationkit.network.history.History` sizes them (one sample where a
        delay is absent), and their commit counts; see ``kernels.chunk_kernel``."""
        s = self.settings
        loop = self.loops[0]
        spec = loop.plan.network
        out, inp = self._delay_functions() if self.delays else (None, None)
        k = sum(m.size for m in loop.protocol.messages)
        cap_out = int(np.ceil(spec.horizon / s.dt)) + 3 if out is not None and out.active else 1
        cap_in = int(np.ceil(spec.input_horizon / s.dt)) + 3 if inp is not None and inp.active else 1
        return (
            np.full(cap_out, np.nan),
            np.zeros((cap_out, k, self.N1)),
            np.full(cap_in, np.nan),
            np.zeros((cap_in, self.p, self.N1)),
            np.zeros(2, dtype=np.int64),
        )

    def _kernel_histories(self, tt: np.ndarray) -> tuple:
        """The ``histories`` argument of a chunk with stage times ``tt`` (the delays at those times)."""
        oh_t, oh_v, ih_t, ih_v, counts = self._histories
        if self.delays:
            out, inp = self._delay_functions()
            tau_out = np.array([out(float(t)) for t in tt]) if out is not None else np.zeros(tt.size)
            tau_in = np.array([inp(float(t)) for t in tt]) if inp is not None else np.zeros(tt.size)
        else:
            tau_out = tau_in = np.zeros(1)
        return (tau_out, tau_in, self.deg, oh_t, oh_v, ih_t, ih_v, counts)

    def advance(self, k_target: int, progress: Callable[[float], None] | None = None) -> None:
        """Integrate every member from its current step to step ``k_target`` (at most ``n_steps``; at ``n_steps``
        the final time is recorded too).  Where the run is cut does not change its results (see :meth:`_chunks`),
        so advancing in several calls gives the recording of one."""
        from .kernels import chunk_kernel  # numba is imported (and the kernel loaded) on first use

        s = self.settings
        dt, n_total, stride = s.dt, s.n_steps, s.save_stride
        S = s.save_times.size
        k_target = min(int(k_target), n_total)
        chunks = []
        while self._pending_chunks and self._pending_chunks[0][0] < k_target:
            k0, k1 = self._pending_chunks.pop(0)
            if k1 > k_target:  # cut here, the rest stays for a later call
                self._pending_chunks.insert(0, (k_target, k1))
                k1 = k_target
            chunks.append((k0, k1))
        if not chunks and n_total == 0 and self._pending_chunks:  # a run of no steps: the final time only
            chunks = [self._pending_chunks.pop(0)]
        if not chunks:
            return
        grids = [self._grid(k0, k1, dt, stride, S, k1 == n_total) for k0, k1 in chunks]
        threads, graph_index, rec_X, rec_u = self._threads, self._graph_index, self.rec_X, self.rec_u
        # the next chunk's references are evaluated (NumPy, another thread) while the kernel integrates
        # this one (it releases the GIL): they are pure functions of the stage times, so nothing changes
        with ThreadPoolExecutor(max_workers=1) as pool:
            pending = pool.submit(self._references, grids[0][0])
            for c, ((k0, k1), (tt, hstep, slot)) in enumerate(zip(chunks, grids)):
                H, Hd, U0, ALT = pending.result()
                if c + 1 < len(chunks):
                    pending = pool.submit(self._references, grids[c + 1][0])
                self._links_for(k0, k1, graph_index)
                alive = self.bad_step < 0
                use_threads = threads.choose()
                began = time.perf_counter()
                chunk_kernel(self.mode, self.plant, use_threads, self.delays)(
                    self.n,
                    self.p,
                    self.q,
                    self.N1,
                    self.E,
                    self.X,
                    self.xoff,
                    self.runs_ptr,
                    self.runs,
                    tt,
                    hstep,
                    k1 - k0,
                    k1 == n_total,
                    slot,
                    H,
                    Hd,
                    self.refidx,
                    U0,
                    self.u0idx,
                    self.start,
                    self.alpha,
                    self.eps,
                    self.kgain,
                    self.smooth,
                    float(s.divergence_limit),
                    self.mats,
                    self.indptr,
                    self.iptr,
                    self.src,
                    self.w,
                    self.eidx,
                    rec_X,
                    rec_u,
                    self.bad_step,
                    self.bad_X,
                    k0,
                    self.ns,
                    self.qp,
                    ALT,
                    self.altidx,
                    self._kernel_histories(tt),
                    self.rec_a,
                )
                threads.record(use_threads, k1 - k0, time.perf_counter() - began)
                self._account_links(k0, k1, alive)
                self.k = k1
                if progress is not None:
                    progress(float(k1 * dt))
                if np.all(self.bad_step >= 0):
                    self._pending_chunks = []
                    break

    @property
    def done(self) -> bool:
        """Every member reached ``t_end`` or diverged."""
        return not self._pending_chunks or bool(np.all(self.bad_step >= 0))

    def recordings(self) -> list[Recording]:
        """What every member has recorded so far, one :class:`Recording` each, in order (the whole run once
        :attr:`done`)."""
        s = self.settings
        dt, stride, save_times = s.dt, s.save_stride, s.save_times
        S = save_times.size
        finished = not self._pending_chunks
        out = []
        for m, loop in enumerate(self.loops):
            kb = int(self.bad_step[m])
            if kb >= 0:
                count = kb // stride + 1
                status = divergence_status(loop, self.bad_X[m], kb * dt + dt, s.divergence_limit, Integrator.RK4)
            else:
                count = S if finished else (0 if self.k == 0 else (self.k - 1) // stride + 1)
                status = RunStatus(Status.FINISHED)
            inputs = self.rec_u[m, :count]
            applied = self.rec_a[m, :count]
            out.append(Recording.from_arrays(save_times[:count].copy(), self.rec_X[m, :count], inputs, applied, status))
        return out


def integrate_compiled(
    loop: Runtime, X0: np.ndarray, settings: SimulationSettings, *, progress: Callable[[float], None] | None = None
) -> Recording:
    """One run on the compiled kernel (a batch of one); see :func:`formationkit.sim.engine.integrate`."""
    rec = CompiledBatch([(loop, X0)], settings).run(progress)[0]
    if progress is not None:
        progress(settings.t_end if rec.status.status == Status.FINISHED else rec.status.time)
    return rec
