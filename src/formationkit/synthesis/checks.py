"""Checks of ``design`` that are not gains: PBH tests of Assumptions 4.12 (stabilizable) and 4.13
(detectable); every scenario expression evaluated on its domain (the run's time grid, every follower);
the recording's memory against a budget (issue 13)."""

from __future__ import annotations

import os
import re

import numpy as np

from ..errors import AssumptionError, ScenarioError
from ..expressions import require_finite

__all__ = [
    "uncontrollable_modes",
    "unobservable_modes",
    "require_stabilizable",
    "require_detectable",
    "time_grid",
    "check_time_expressions",
    "check_formation_offsets",
    "check_initial_expressions",
    "check_coupling_expression",
    "check_plant_profiles",
    "check_delays",
    "check_path",
    "check_dynamic_shape",
    "check_shape_table",
    "check_encloses_area",
    "require_finite_flow",
    "check_start_positions",
    "memory_budget",
    "recording_floats_per_sample",
    "check_recording_memory",
    "DEFAULT_MEMORY_BUDGET",
    "MAX_GRID_POINTS",
]


def _rank_deficient_modes(A: np.ndarray, M: np.ndarray, *, side: str, rtol: float) -> list[complex]:
    """Eigenvalues ``s`` of ``A`` where ``[sI - A, M]`` (or its dual) loses rank."""
    n = A.shape[0]
    modes = []
    scale = max(1.0, float(np.abs(A).max()), float(np.abs(M).max()))
    for s in np.linalg.eigvals(A):
        block = np.hstack([s * np.eye(n) - A, M]) if side == "right" else np.vstack([s * np.eye(n) - A, M])
        sv = np.linalg.svd(block, compute_uv=False)
        if sv[n - 1] <= rtol * scale and not any(abs(s - m) <= 1e-8 * scale for m in modes):
            modes.append(complex(s))
    return modes


def uncontrollable_modes(A: np.ndarray, B: np.ndarray, *, rtol: float = 1e-9) -> list[complex]:
    """Eigenvalues ``s`` of ``A`` with ``rank [sI - A, B] < n`` (PBH test)."""
    return _rank_deficient_modes(np.asarray(A, float), np.asarray(B, float), side="right", rtol=rtol)


def unobservable_modes(A: np.ndarray, C: np.ndarray, *, rtol: float = 1e-9) -> list[complex]:
    """Eigenvalues ``s`` of ``A`` with ``rank [sI - A; C] < n`` (PBH test)."""
    return _rank_deficient_modes(np.asarray(A, float), np.asarray(C, float), side="left", rtol=rtol)


def _fmt(s: complex) -> str:
    return f"{s.real:.6g}" if abs(s.imag) < 1e-12 else f"{s.real:.6g}{s.imag:+.6g}j"


def require_stabilizable(A: np.ndarray, B: np.ndarray) -> None:
    """Raise :class:`AssumptionError` naming each uncontrollable eigenvalue with Re >= 0."""
    bad = [s for s in uncontrollable_modes(A, B) if s.real >= 0]
    if bad:
        raise AssumptionError(
            f"(A, B) is not stabilizable (Assumption 4.12): the eigenvalue(s) {', '.join(map(_fmt, bad))} "
            "of A are uncontrollable and not stable; change B so that these modes are actuated"
        )


def require_detectable(A: np.ndarray, C: np.ndarray) -> None:
    """Raise :class:`AssumptionError` naming each unobservable eigenvalue with Re >= 0."""
    bad = [s for s in unobservable_modes(A, C) if s.real >= 0]
    if bad:
        raise AssumptionError(
            f"(A, C) is not detectable (Assumption 4.13): the eigenvalue(s) {', '.join(map(_fmt, bad))} "
            "of A are unobservable and not stable; measure more outputs (change C)"
        )


# --------------------------------------------------------------------------- expressions on their domains
#: Most time points an expression is evaluated on; a longer run's grid is sampled uniformly.
MAX_GRID_POINTS = 1 << 18
#: ``eta`` values (each follower's seeded U[0, 1) sample) initial-state expressions are evaluated at.
ETA_GRID = np.linspace(0.0, 1.0, 32, endpoint=False)


def time_grid(settings, start: float = 0.0, end: float | None = None) -> np.ndarray:
    """The times in ``[start, end)`` (``end`` None or beyond ``t_end``: up to ``t_end`` included) at which a run
    evaluates time-varying expressions: every step and half step (RK4's stages), ``k dt / 2``.

    Longer grids than :data:`MAX_GRID_POINTS` are replaced by that many points spaced uniformly over the
    interval (a pole between them may then be missed, the run's divergence check still catches it).
    """
    t_end, half = float(settings.t_end), 0.5 * float(settings.dt)
    stop = t_end if end is None or end > t_end else float(end)
    closed = end is None or end > t_end
    start = max(0.0, float(start))
    if stop < start or (stop == start and not closed):
        return np.zeros(0)
    first, last = int(np.ceil(start / half - 1e-9)), int(np.floor(stop / half + 1e-9))
    if not closed and last * half >= stop - 1e-12 * max(1.0, stop):
        last -= 1
    count = last - first + 1
    if count <= 0:
        return np.array([start])
    if count > MAX_GRID_POINTS:
        return np.linspace(start, stop, MAX_GRID_POINTS, endpoint=closed)
    return np.arange(first, last + 1) * half


def _grid_text(settings, start: float = 0.0, end: float | None = None, shift: float = 0.0, symbol: str = "t") -> str:
    stop = settings.t_end if end is None else min(float(end), settings.t_end)
    return (
        f"for {symbol} in [{start - shift:g}, {stop - shift:g}] s (the run's time grid, dt/2 = {settings.dt / 2:g} s)"
    )


def check_time_expressions(
    vector,
    keys,
    settings,
    *,
    start: float = 0.0,
    end: float | None = None,
    shift: float = 0.0,
    symbol: str = "t",
    also_derivatives: int = 0,
) -> None:
    """Refuse expressions in one time symbol that are not finite on the run's grid in ``[start, end)``.

    ``shift`` is subtracted from the run's time (a mission's task time ``tau = t - switch_time``);
    ``also_derivatives`` checks that many exact time derivatives too (a reference's velocity and
    acceleration).

    Raises
    ------
    ScenarioError
        The key, the expression, the time and the value where it is NaN or infinite.
    """
    grid = time_grid(settings, start + shift, None if end is None else end + shift) - shift
    what = _grid_text(settings, start + shift, None if end is None else end + shift, shift, symbol)
    keys = list(keys)
    for order in range(also_derivatives + 1):
        require_finite(vector, {symbol: grid}, keys=keys, what=what)
        if order < also_derivatives:
            vector = vector.diff(symbol)
            keys = [f"{k.split(' (')[0]} (its {_ORDINAL[order + 1]} time derivative)" for k in keys]


_ORDINAL = {1: "first", 2: "second", 3: "third", 4: "fourth"}


def check_formation_offsets(formation, settings, where: str = "formation") -> None:
    """``h_i(t)`` and ``h_i'(t)`` of every phase finite on the phase's part of the run's grid, every follower.

    Explicit offsets are evaluated as expressions in ``(t, i)``; polygon phases through their
    scale and rotation coefficients in ``t`` and their curve at the anchors' angles ``theta``.
    """
    for k, phase in enumerate(formation.phases):
        key = f"{where}.phases[{k}]"
        grid = time_grid(settings, phase.start, phase.end)
        what = _grid_text(settings, phase.start, phase.end)
        off = phase.offsets
        if hasattr(off, "h") and hasattr(off, "hdot"):
            n = len(off.h)
            keys = [f"{key}.h[{c}]" for c in range(n)] + [f"{key}.h[{c}] (its time derivative)" for c in range(n)]
            followers = np.arange(1, off.n_followers + 1, dtype=float)
            require_finite(off.h + off.hdot, {"t": grid, "i": followers}, keys=keys, what=what + ", every follower")
            continue
        coeffs, curve = getattr(off, "_coeffs", None), getattr(off, "_curve", None)
        if coeffs is None or curve is None:  # an offset kind of its own: sample it
            for t in grid[:: max(1, grid.size // 2000)]:
                h, hdot = off.evaluate(float(t))
                if not (np.isfinite(h).all() and np.isfinite(hdot).all()):
                    raise ScenarioError(f"{key}: the formation offsets are not finite at t = {t:g} s")
            continue
        keys = [f"{where}.omega (its integral phi(t))"] + [
            f"{key}.scale or {where}.omega (derivative coefficient {j})" for j in range(len(coeffs) - 1)
        ]
        require_finite(coeffs, {"t": grid}, keys=keys, what=what)
        sampled = grid[:: max(1, grid.size // 4096)]
        with np.errstate(all="ignore"):
            phi = np.asarray(coeffs.stacked(sampled)[0], dtype=float).ravel()
        beta = 2 * np.pi * np.arange(off.n_anchors) / off.n_anchors
        theta = (phi[:, None] + beta[None, :]).ravel() if phi.size else beta
        q = len(off.anchor)
        keys = [
            f"{where}.anchor[{j % q}]" + ("" if j < q else f" (its derivative {j // q} in theta)")
            for j in range(len(curve))
        ]
        require_finite(curve, {"theta": theta}, keys=keys, what="at the anchors' angles over the run")


def check_initial_expressions(followers, team, scenario) -> None:
    """Initial-state expressions finite for every follower of their group and every ``eta`` in [0, 1)."""
    for _k, (group, spec) in enumerate(zip(team, followers)):
        if spec is None or not hasattr(spec, "exprs"):
            continue
        key = "initial.x" if scenario.agents is not None else _group_key(scenario, group.name, "initial")
        nodes = np.asarray(group.nodes, dtype=float)
        require_finite(
            spec,
            {"i": nodes[nodes > 0], "eta": ETA_GRID},
            keys=[f"{key}[{c}]" for c in range(len(spec))],
            what="for every follower i of the group and eta in [0, 1)",
        )


def _group_key(scenario, name: str, leaf: str) -> str:
    for k, g in enumerate(scenario.groups or ()):
        if g.name == name:
            return f"groups[{k}].{leaf}" if g.initial is not None or leaf != "initial" else "initial.x"
    return leaf


def check_coupling_expression(coupling, n_followers: int, key: str = "protocol.c0") -> None:
    """``c_i(0)`` finite for every follower and ``eta`` in [0, 1)."""
    require_finite(
        coupling,
        {"i": np.arange(1, n_followers + 1, dtype=float), "eta": ETA_GRID},
        keys=[key],
        what="for every follower i and eta in [0, 1)",
    )


def check_plant_profiles(team, scenario, settings) -> None:
    """The altitude profiles of quadrotor groups (``[quadrotor] altitude``, or the leader's from ``leader.x0``
    and ``leader.input``) finite, with their derivatives, on the run's grid."""
    for group in team:
        profile = getattr(group.plant, "altitude", None)
        if profile is None or not hasattr(profile, "exprs"):
            continue
        source = (
            "leader.input (the leader's vertical acceleration)"
            if int(group.nodes[0]) == 0
            else (
                _group_key(scenario, group.name, "quadrotor.altitude")
                if scenario.groups
                else "agents.quadrotor.altitude"
            )
        )
        names = ("Z_r", "dZ_r/dt", "d2Z_r/dt2")
        keys = [f"{source}: altitude profile {names[j] if j < 3 else j}" for j in range(len(profile))]
        check_time_expressions(profile, keys, settings)


def check_delays(delay, key: str, settings) -> None:
    """A :class:`~formationkit.network.history.PiecewiseDelay`'s segments finite where they are in force."""
    for k, (start, end, f) in enumerate(delay.segments):
        check_time_expressions(f, [f"{key}[{k}].delay"], settings, start=start, end=end)


def check_path(path, settings, switch_time: float, where: str = "mission.path") -> None:
    """Every piece of a leader's path, with its two exact derivatives, finite on its part of task 2
    (``tau = t - switch_time`` in ``[0, t_end - switch_time]``)."""
    starts = (0.0,) + tuple(path.ends)
    ends = tuple(path.ends) + (None,)
    names = [f"{n}{d}" for d in ("", " (its velocity)", " (its acceleration)") for n in ("x", "y", "z", "psi")]
    for k, stacked in enumerate(path._derivatives):
        keys = [f"{where}[{k}].{n}" for n in names]
        if k == 0:  # the leader holds the path's start during task 1
            require_finite(stacked, {"t": np.zeros(1)}, keys=keys, what="at the path's start (tau = 0)")
        check_time_expressions(stacked, keys, settings, start=starts[k], end=ends[k], shift=switch_time, symbol="t")


def check_dynamic_shape(dynamic, settings, switch_time: float, where: str = "mission.shape") -> None:
    """The time-varying EFD coefficients (2.3) and their two derivatives finite during task 2."""
    d, n = dynamic.dim, dynamic.n_harmonics
    letters = "ABCD" if d == 2 else "ABCDEF"
    keys = [f"{where}.center[{c}]" for c in range(d)] + [f"{where}.tvf.{L}[{k}]" for L in letters for k in range(n)]
    for vector, suffix in (
        (dynamic.coefficients, ""),
        (dynamic._dt, " (its first time derivative)"),
        (dynamic._dt2, " (its second time derivative)"),
    ):  # derived once, by DynamicEFD
        check_time_expressions(vector, [k + suffix for k in keys], settings, shift=switch_time)


#: Largest coordinate of a mission's curve (centre and EFD coefficients) [m]; beyond it the implicit
#: polynomial's coefficients lose every significant digit.
MAX_SHAPE_SIZE = 1e9


def check_shape_table(table, letters: str, where: str = "mission.shape") -> None:
    """Centre and EFD coefficients of a shape table at most :data:`MAX_SHAPE_SIZE` in magnitude."""
    for name in ("center",) + tuple(letters):
        values = np.asarray(getattr(table, name), dtype=float)
        if values.size and float(np.abs(values).max()) > MAX_SHAPE_SIZE:
            k = int(np.argmax(np.abs(values)))
            raise ScenarioError(
                f"{where}.{name}[{k}] = {values[k]:g}: expected at most {MAX_SHAPE_SIZE:g} m in "
                "magnitude (the curve's implicit polynomial would lose all precision)"
            )


def check_encloses_area(points: np.ndarray, where: str = "mission.shape") -> None:
    """A closed planar curve (``(M, 2)`` points) must enclose an area: a segment or point has no implicit
    polynomial and no deployment flow."""
    x, y = points[:, 0], points[:, 1]
    area = 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))
    if not area > 1e-9 * float(np.ptp(points, axis=0).max()) ** 2:
        raise ScenarioError(
            f"{where}: the EFD curve encloses no area ({area:.3g} m^2): its coefficients describe a "
            "segment or a point; give a closed curve around an area"
        )


def check_start_positions(starts: np.ndarray, key: str) -> None:
    """Robots' initial positions (``(d, m)``) within :data:`MAX_SHAPE_SIZE` of the origin: farther, the
    distances and the implicit polynomial's values overflow."""
    far = np.flatnonzero(~(np.abs(starts) <= MAX_SHAPE_SIZE).all(axis=0))
    if far.size:
        j = int(far[0])
        raise ScenarioError(
            f"{key}: robot {j + 1} starts at {starts[:, j].tolist()}: expected coordinates within {MAX_SHAPE_SIZE:g} m"
        )


def require_finite_flow(ends: np.ndarray, starts: np.ndarray, equation: str, size: float) -> None:
    """The deployment flow's end points (``(d, m)``) must be finite and not far beyond the starts and the
    curve (of extent ``size`` [m]): otherwise the flow cannot be followed from that start (far from the
    curve with a fast decay rate, the fixed-step check integrates an explosion)."""
    reach = 1e3 * (float(np.abs(starts).max(initial=0.0)) + size)
    with np.errstate(all="ignore"):
        bad = np.flatnonzero(~(np.abs(ends) <= reach).all(axis=0))
    if bad.size:
        j = int(bad[0])
        raise AssumptionError(
            f"robot {j + 1} starting at {np.round(starts[:, j], 3).tolist()}: the deployment flow "
            f"{equation} diverges from there (to {ends[:, j].tolist()}: the start is too far from "
            "the curve for its decay rate lambda1); start it closer to the curve or lower lambda1"
        )


# --------------------------------------------------------------------------- recording memory
#: Default memory budget of one run's recording [bytes], overridden by ``FORMATIONKIT_MEMORY_BUDGET``.
DEFAULT_MEMORY_BUDGET = 4 * 1024**3
_UNITS = {
    "": 1,
    "b": 1,
    "k": 1024,
    "kb": 1000,
    "kib": 1024,
    "m": 1024**2,
    "mb": 1000**2,
    "mib": 1024**2,
    "g": 1024**3,
    "gb": 1000**3,
    "gib": 1024**3,
    "t": 1024**4,
    "tb": 1000**4,
    "tib": 1024**4,
}


def memory_budget() -> int:
    """The recording memory budget [bytes]: ``FORMATIONKIT_MEMORY_BUDGET`` (``"8GiB"``, ``"500MB"``,
    a number of bytes), else :data:`DEFAULT_MEMORY_BUDGET` (4 GiB).

    Raises
    ------
    ScenarioError
        The variable is set but is not a positive size.
    """
    text = os.environ.get("FORMATIONKIT_MEMORY_BUDGET", "").strip()
    if not text:
        return DEFAULT_MEMORY_BUDGET
    match = re.fullmatch(r"([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)", text)
    unit = match.group(2).lower() if match else None
    budget = int(float(match.group(1)) * _UNITS[unit]) if match is not None and unit in _UNITS else 0
    if budget < 1:
        raise ScenarioError(
            f"FORMATIONKIT_MEMORY_BUDGET = {text!r}: expected a positive size of at least one "
            "byte, such as 8GiB, 500MB or a number of bytes"
        )
    return budget


def _size(n: float) -> str:
    for unit, scale in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def recording_floats_per_sample(team, protocol, n_nodes: int, n_edges: int = 0) -> int:
    """Floats one saved time costs: the plants' states and declared signals, the formation-level
    variables (``x``, ``h``, their error: ``3 n``; ``y`` and its error: ``2 q``; ``u`` and the applied
    inputs: ``2 p`` per node), the protocol's fields per node and its edge fields per link."""
    per = 0
    for g in team:
        plant = g.plant
        m = getattr(plant, "model", None)
        n, q, p = (int(getattr(m, name, 0)) for name in ("n", "q", "p"))  # 0: not a linear model (4.4)
        signals = sum(int(getattr(s, "size", 1)) for s in getattr(plant, "signals", ()))
        per += len(g.nodes) * (int(plant.n_states) + signals + 3 * n + 2 * q + 2 * max(p, 1))
    fields = sum(int(f.size) for f in getattr(protocol, "fields", ()))
    edge = sum(int(getattr(f, "size", 1)) for f in getattr(protocol, "edge_fields", ()))
    return per + n_nodes * fields + n_edges * edge


def check_recording_memory(
    settings, floats_per_sample: int, *, budget: int | None = None, lower_bound: bool = False
) -> None:
    """Refuse a run whose recording would not fit the memory budget, before anything is simulated.

    The estimate is ``2 x 8 bytes x floats_per_sample x saved times`` (the recorded states, then the
    Dataset built from them).  With ``lower_bound`` the caller gives only a lower bound (before the
    team is built), so the test is only a first guard against absurd sizes.

    Raises
    ------
    ScenarioError
        With the estimate, the budget and the keys that lower it.
    """
    budget = memory_budget() if budget is None else int(budget)
    samples = settings.n_steps // settings.save_stride + 2
    need = 16.0 * float(floats_per_sample) * samples
    if need <= budget:
        return
    fit = max(1, int(budget // (16.0 * max(floats_per_sample, 1))) - 2)
    save_every = settings.t_end / fit
    stride = int(np.ceil(save_every / settings.dt))
    hint = (
        f"record less often (simulation.save_every = {stride * settings.dt:.6g} s or more, a multiple of dt) or "
        f"shorten the run (simulation.t_end = {fit * settings.save_every:.6g} s or less at this save_every)"
        if fit >= 2
        else "the fleet itself is too large for the budget: fewer followers"
    )
    raise ScenarioError(
        f"simulation: the recording would need {'at least ' if lower_bound else 'about '}{_size(need)} "
        f"({samples} saved times of {floats_per_sample} floats: t_end / save_every = {settings.t_end:g} / "
        f"{settings.save_every:g}), above the memory budget of {_size(budget)}: {hint}; or raise the budget with "
        f"the environment variable FORMATIONKIT_MEMORY_BUDGET (e.g. {int(np.ceil(need / 1024**3))}GiB)"
    )
