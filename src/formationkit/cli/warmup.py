"""``formationkit warmup``: compile the engine's kernels once, up front, instead of in a first run."""

from __future__ import annotations

from typing import Annotated

import typer

from .common import err, out

__all__ = ["warmup"]

_PROTOCOLS = ("(4.34) with the observer (4.53)", "(4.56)", "(4.25)", "edge-based (4.11)")
_PLANTS = ("linear agents", "quadrotors, thesis model", "quadrotors, rigid body")


def warmup(
    scenarios: Annotated[
        list[str] | None,
        typer.Argument(help="built-in names or scenario files whose kernels to compile (default: every built-in)"),
    ] = None,
    threaded: Annotated[
        bool, typer.Option(help="also compile the threaded kernels (fleets of 2048 nodes or more)")
    ] = False,
) -> None:
    """Compile the compiled engine's kernels now (numba keeps them on disk), so that no run waits for them.

    A machine's first run of each protocol and vehicle kind compiles its kernel (tens of seconds);
    later runs load it from the cache in about a second.  This command pays that up front, one line
    per kernel, for the given scenarios or every built-in.
    """
    from ..scenarios.load import builtin_names, load_scenario
    from ..sim.warmup import warm_up
    from ..synthesis.plan import design

    names = scenarios or builtin_names()
    plans = []
    with err.status("designing the scenarios ..."):
        for name in names:
            plans.append(design(load_scenario(name)))

    def report(kernel: tuple[int, int, bool], seconds: float) -> None:
        mode, plant, threads = kernel
        where = "threaded" if threads else "one thread"
        out.print(f"kernel {_PROTOCOLS[mode]}, {_PLANTS[plant]}, {where}: ready in {seconds:.1f} s")

    with err.status("compiling the kernels (the first time on a machine: tens of seconds each) ..."):
        done = warm_up(plans, threaded=threaded, report=report)
    out.print(f"{len(done)} kernel(s) ready")
