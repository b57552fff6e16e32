"""Compile the compiled engine's kernels before a run needs them (``formationkit warmup``)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

from .compiled import CompiledBatch, plant_kind, protocol_mode, uses_compiled
from .simulate import build_runtime

__all__ = ["kernel_of", "warm_up"]


def kernel_of(plan) -> tuple[int, int] | None:
    """``(protocol mode, plant kind)`` of the compiled kernel ``simulate(plan)`` runs on; None on NumPy."""
    if not uses_compiled(plan):
        return None
    return protocol_mode(plan.protocol), plant_kind(plan.team[0].plant)


def warm_up(
    plans: Sequence, *, threaded: bool = False, report: Callable[[tuple[int, int, bool], float], None] | None = None
) -> list[tuple[int, int, bool]]:
    """Compile (or load from numba's cache) the kernels that ``plans`` run on, before any run needs them.

    One step of the first plan of each distinct kernel (:func:`kernel_of`) is integrated, so the kernel
    is compiled for exactly the argument types a run passes; with ``threaded`` the threaded kernel of
    each is compiled too, for the same types (fleets of :data:`~formationkit.sim.kernels.PARALLEL_NODES` nodes or more).
    ``report(kernel, seconds)`` is called after each kernel, ``kernel = (mode, plant, threaded)``.

    Returns
    -------
    list of (mode, plant, threaded)
        The kernels now compiled, in order.
    """
    from .kernels import chunk_kernel

    first: dict[tuple[int, int], object] = {}
    for plan in plans:
        key = kernel_of(plan)
        if key is not None:
            first.setdefault(key, plan)
    done = []
    for (mode, plant), plan in first.items():
        began = time.perf_counter()
        settings = dataclasses.replace(plan.settings, t_end=plan.settings.dt, save_every=plan.settings.dt)
        loop, X0 = build_runtime(plan)
        CompiledBatch([(loop, X0)], settings).run()
        done.append((mode, plant, False))
        if report is not None:
            report(done[-1], time.perf_counter() - began)
        if threaded:
            began = time.perf_counter()
            serial = chunk_kernel(mode, plant, False)
            chunk_kernel(mode, plant, True).compile(serial.signatures[0])
            done.append((mode, plant, True))
            if report is not None:
                report(done[-1], time.perf_counter() - began)
    return done
