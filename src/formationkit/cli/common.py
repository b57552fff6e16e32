"""What every command shares: consoles, the one error path, progress, output checks, scenario arguments.

This module is imported on every start (``formationkit --help`` included), so it imports
only Typer and Rich's console at module level; everything heavier is imported where used.

The error path
--------------
Every command runs inside :class:`FormationGroup`, which turns whatever ends a command
into one message on stderr and an exit code:

==========================  ====  ===================================================
what ended the command      code  printed
==========================  ====  ===================================================
success                     0
a run diverged or degraded  1     the metrics, then ``run diverged: ...`` or warnings
bad input (``FormationError``, 2     ``error: <message>`` naming the file, key, value
an unreadable input, an
unwritable output)
Ctrl-C                      130   ``interrupted``; every temporary is removed
a bug in formationkit       3     ``internal error: ...`` and how to see the traceback
==========================  ====  ===================================================

``--debug`` (before the command: ``formationkit --debug run ...``) or
``FORMATIONKIT_DEBUG=1`` prints the traceback as well.  Messages are printed with
Rich markup escaped, so ``[nan, 1.0]`` in a message is shown as written.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from typer.core import TyperGroup

from ..errors import FormationError

__all__ = [
    "out",
    "err",
    "ScenarioArg",
    "SetOption",
    "OverwriteOption",
    "fail",
    "warn",
    "LazyProgress",
    "Busy",
    "load",
    "FormationGroup",
    "EXIT_BAD_INPUT",
    "EXIT_DEGRADED",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "output_directory",
    "output_file",
    "escape",
    "debug_enabled",
    "set_debug",
    "Terminated",
    "not_an_input",
    "printable",
    "check_environment",
    "interrupted_exit",
]

#: Exit codes (also in README's "When something goes wrong").
EXIT_DEGRADED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

out = Console()
err = Console(stderr=True)

ScenarioArg = Annotated[str, typer.Argument(help="built-in scenario name (see 'formationkit list') or a .toml path")]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set simulation.t_end=40 (repeatable; the value is TOML, "
        "a bare word is a string)",
    ),
]
OverwriteOption = Annotated[
    bool, typer.Option("--overwrite", help="replace an existing output (atomically, once the new one is complete)")
]


def _debug_from_environment() -> bool:
    return os.environ.get("FORMATIONKIT_DEBUG", "") not in ("", "0")


_debug = {"on": _debug_from_environment()}


def set_debug(on: bool) -> None:
    """Turn tracebacks on or off for the rest of the process (``--debug``; ``FORMATIONKIT_DEBUG=1`` keeps
    them on).  Each command line sets it, so one ``--debug`` does not carry over to the next call of
    the app in the same process."""
    _debug["on"] = bool(on) or _debug_from_environment()


def debug_enabled() -> bool:
    return _debug["on"]


_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def printable(text: str) -> str:
    """``text`` with its control characters (an ESC that would drive the terminal) shown as ``\\x1b``;
    newlines and tabs are kept."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


def fail(exc: Exception | str, code: int = EXIT_BAD_INPUT) -> None:
    """Print ``error: <message>`` once on stderr (markup escaped) and exit with ``code`` (2: bad input)."""
    if debug_enabled():
        if isinstance(exc, BaseException) and exc.__traceback__ is not None:
            traceback.print_exception(exc, file=sys.stderr)
        elif sys.exc_info()[1] is not None:  # called while handling the error it reports
            traceback.print_exc(file=sys.stderr)
    err.print(f"[bold red]error:[/] {escape(printable(str(exc)))}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def warn(text: str) -> None:
    """Print ``warning: <text>`` on stderr (markup escaped)."""
    err.print(f"[yellow]warning:[/] {escape(printable(text))}", highlight=False, soft_wrap=True)


def _os_message(exc: OSError) -> str:
    """Raw errno text as a sentence naming the path: ``[Errno 21] Is a directory: 'x'`` -> ``x: is a directory``."""
    what = exc.strerror or str(exc)
    what = what[:1].lower() + what[1:]
    if exc.filename is None:
        return what
    name = os.fsdecode(exc.filename)
    if exc.errno == errno.EISDIR:
        return f"{name} is a directory; expected a file"
    if exc.errno == errno.ENOENT:
        return f"{name}: no such file or directory"
    return f"{name}: {what}"


def check_environment(environ=None) -> None:
    """Refuse environment variables that would crash a command later (exit 2, naming the variable).

    Parameters
    ----------
    environ : mapping, optional
        The environment (default ``os.environ``).

    Raises
    ------
    FormationError
        ``NUMBA_NUM_THREADS`` not a whole number >= 1, ``MPLBACKEND`` not a backend matplotlib
        knows (checked only when set, importing ``matplotlib.rcsetup``).
    """
    env = os.environ if environ is None else environ
    threads = env.get("NUMBA_NUM_THREADS")
    if threads is not None:
        try:
            ok = int(threads) >= 1
        except ValueError:
            ok = False
        if not ok:
            raise FormationError(
                f"NUMBA_NUM_THREADS = {threads!r}: expected a whole number of threads >= 1 (or unset it)"
            )
    backend = env.get("MPLBACKEND")
    if backend:
        import sys

        if "matplotlib" not in sys.modules and environ is None:
            # matplotlib reads MPLBACKEND when first imported and, for an unknown one, fails half-way,
            # leaving its submodules behind; import it without the variable, then apply what it would have
            os.environ.pop("MPLBACKEND")
            try:
                import matplotlib
            finally:
                os.environ["MPLBACKEND"] = backend
        else:
            import matplotlib
        from matplotlib import rcsetup

        try:
            matplotlib.rcParams["backend"] = rcsetup.validate_backend(backend)
        except (ValueError, TypeError, KeyError):
            raise FormationError(
                f"MPLBACKEND = {backend!r}: not a matplotlib backend; formationkit writes files and needs none "
                "(unset it, or set MPLBACKEND=Agg)"
            ) from None


def _usage_error_types() -> tuple[type, ...]:
    """Click's exception classes, which Typer's ``main`` reports itself (``Usage: ...``, ``Error: ...``, exit 2).

    Typer 0.29 raises those of its vendored click (``typer._click.exceptions``); older Typers, and
    code calling click directly, raise ``click.exceptions``: both are usage errors, never a bug.
    """
    types: list[type] = []
    try:
        from typer._click.exceptions import ClickException as vendored

        types.append(vendored)
    except ImportError:  # a Typer without a vendored click
        pass
    if "click" in sys.modules:  # an exception of click's can only come from a loaded click
        from click.exceptions import ClickException

        types.append(ClickException)
    return tuple(types)


def _debug_first(args: list[str]) -> list[str]:
    """``run --debug x`` -> ``--debug run x``: ``--debug`` is the root group's option, wherever it is typed.

    Only words before a ``--`` are moved; an option value that happens to read ``--debug`` is not
    a case anyone types.
    """
    end = args.index("--") if "--" in args else len(args)
    head = [a for a in args[:end] if a != "--debug"]
    if len(head) == end or (args and args[0] == "--debug" and args[:end].count("--debug") == 1):
        return args
    return ["--debug", *head, *args[end:]]


class FormationGroup(TyperGroup):
    """The root command group: every exception that ends a command goes through :meth:`invoke`.

    A usage error (unknown option or command, missing argument, bad choice) is click's exception and
    is passed on to Typer's ``main``, which prints click's message and suggestion and exits 2.
    """

    def main(self, *args, **kwargs):
        _hide_flag_metavars(self)
        return super().main(*args, **kwargs)

    def parse_args(self, ctx, args):
        if ctx.parent is None:  # the root group only: a --debug typed after the command is moved before it
            args = _debug_first(list(args))
        return super().parse_args(ctx, args)

    def invoke(self, ctx):
        if _handled_above(ctx):  # a group inside the app: the outermost FormationGroup handles everything
            return super().invoke(ctx)
        try:
            with _terminations_as_interrupts(), _warnings_as_messages():
                set_debug(bool(ctx.params.get("debug")))  # this command line's --debug, before anything can fail
                check_environment()
                return super().invoke(ctx)
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except Exception as exc:  # click's own usage errors pass through unchanged
            if isinstance(exc, _usage_error_types()):
                raise
            _report(exc)
        except KeyboardInterrupt as exc:
            if debug_enabled():
                traceback.print_exc(file=sys.stderr)
            if isinstance(exc, Terminated):
                err.print(f"[bold red]terminated[/] by {exc.name} (nothing partial was left behind)", highlight=False)
                raise typer.Exit(128 + exc.signum) from None
            err.print("[bold red]interrupted[/] (nothing partial was left behind)", highlight=False)
            raise typer.Exit(EXIT_INTERRUPTED) from None


def interrupted_exit(exc: KeyboardInterrupt, where: str = "") -> None:
    """End a command that a Ctrl-C, SIGTERM or SIGHUP stopped: one line (``where``: what was kept), exit
    130 or ``128 + signum``."""
    what = f"terminated by {exc.name}" if isinstance(exc, Terminated) else "interrupted"
    err.print(f"{what}{escape(where)}", highlight=False, soft_wrap=True)
    raise typer.Exit(128 + exc.signum if isinstance(exc, Terminated) else EXIT_INTERRUPTED) from None


def _hide_flag_metavars(command) -> None:
    """Show a flag (``--overwrite``) in ``--help`` without Typer's ``<bool>``: a flag takes no value."""
    for sub in getattr(command, "commands", {}).values():
        _hide_flag_metavars(sub)
    for param in getattr(command, "params", ()):
        if getattr(param, "is_flag", False) and getattr(param, "metavar", None) is None:
            param.metavar = ""
    made = getattr(command, "get_help_option", None)
    if made is not None and not getattr(made, "_formationkit", False):  # --help is made when help is shown

        def get_help_option(ctx, made=made):
            option = made(ctx)
            if option is not None and getattr(option, "metavar", None) is None:
                option.metavar = ""
            return option

        get_help_option._formationkit = True
        command.get_help_option = get_help_option


def _handled_above(ctx) -> bool:
    """Whether a :class:`FormationGroup` above ``ctx`` already turns errors into messages."""
    parent = ctx.parent
    while parent is not None:
        if isinstance(parent.command, FormationGroup):
            return True
        parent = parent.parent
    return False


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread like a Ctrl-C, so that every temporary is removed.

    ``timeout``, Slurm, systemd and ``docker stop`` send SIGTERM; closing a terminal sends SIGHUP.  The
    command exits ``128 + signum`` (143 for SIGTERM, 129 for SIGHUP), as the shell reports a process
    the signal ended.
    """

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signum)
        self.signum = int(signum)
        self.name = signal.Signals(signum).name


@contextlib.contextmanager
def _terminations_as_interrupts():
    """SIGTERM and SIGHUP raise :class:`Terminated` in the main thread while the command runs."""
    import signal

    def handler(signum, frame):
        raise Terminated(signum)

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            signum = getattr(signal, name, None)
            if signum is None:
                continue
            with contextlib.suppress(ValueError, OSError):  # no signals here
                previous[signum] = signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextlib.contextmanager
def _warnings_as_messages():
    """Python warnings printed as one ``warning: ...`` line each, without the source line and path.

    The filters are left as they are (``-W error`` and pytest's still turn warnings into errors); a
    library's warning names its category and the package it came from, e.g. ``warning: numpy
    RuntimeWarning: overflow encountered in multiply``.
    """
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        if not issubclass(category, UserWarning) or "formationkit" not in filename:
            package = _package_of(filename)
            text = f"{package + ' ' if package else ''}{category.__name__}: {text}"
        warn(text)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def _package_of(filename: str) -> str:
    """``.../site-packages/numpy/core/x.py`` -> ``numpy``; ``''`` when not in an installed package."""
    parts = Path(filename).parts
    for marker in ("site-packages", "dist-packages"):
        if marker in parts:
            i = parts.index(marker)
            if i + 1 < len(parts):
                return parts[i + 1].removesuffix(".py")
    return "formationkit" if "formationkit" in parts else ""


def _report(exc: Exception) -> None:
    if debug_enabled():
        traceback.print_exception(exc, file=sys.stderr)
    if isinstance(exc, FormationError):
        message, code = str(exc), EXIT_BAD_INPUT
    elif isinstance(exc, OSError):
        message, code = _os_message(exc), EXIT_BAD_INPUT
    elif isinstance(exc, MemoryError):
        message = (
            "out of memory; shorten the run (simulation.t_end), save less often (simulation.save_every) "
            "or use fewer agents"
        )
        code = EXIT_BAD_INPUT
    else:
        text = printable(f"{type(exc).__name__}: {exc}")
        hint = "" if debug_enabled() else "; rerun with 'formationkit --debug ...' to see the traceback"
        err.print(
            f"[bold red]internal error[/] (a bug in formationkit, please report it): {escape(text)}{hint}",
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(EXIT_INTERNAL) from None
    err.print(f"[bold red]error:[/] {escape(printable(message))}", highlight=False, soft_wrap=True)
    raise typer.Exit(code) from None


def output_directory(path: str | Path, overwrite: bool, option: str = "-o", layout: tuple[str, ...] = ()) -> Path:
    """A run directory to write, checked before any work (:func:`formationkit.io.atomic.check_output`).

    ``--overwrite`` replaces a directory only if formationkit wrote it: one holding anything but a run
    directory's files (:meth:`~formationkit.io.run_directory.RunDirectory.foreign_entries`), or, where the
    command writes another kind of directory, anything but plain files matching its ``layout`` (glob
    patterns, e.g. an export's ``("*.mcap", "metadata.yaml")``), is refused, naming what would have been deleted.
    """
    from ..errors import OutputError
    from ..io.atomic import check_output
    from ..io.run_directory import RunDirectory

    target = check_output(path, overwrite=overwrite, directory=True, option=option)
    if overwrite and (target.is_symlink() or (target.exists() and not target.is_dir())):
        raise OutputError(
            f"{target} is a {'symlink' if target.is_symlink() else 'file'}, not a run directory formationkit "
            "wrote: --overwrite would delete it; nothing was changed (choose another path)"
        )
    if overwrite and target.is_dir() and not target.is_symlink():
        foreign = _foreign_to(target, layout) if layout else RunDirectory(target).foreign_entries()
        if foreign:
            shown = ", ".join(foreign[:8]) + (f" and {len(foreign) - 8} more" if len(foreign) > 8 else "")
            what = "an output" if layout else "a run directory"
            raise OutputError(
                f"{target} is not {what} formationkit wrote: --overwrite would delete {shown}; "
                "nothing was changed (move those away, or choose another path)"
            )
    return target


def _foreign_to(directory: Path, layout: tuple[str, ...]) -> list[str]:
    """The entries of ``directory`` that are not plain files named by one of the ``layout`` patterns (sorted)."""
    from ..io.atomic import is_temporary_name

    return [
        e.name
        for e in sorted(directory.iterdir())
        if not is_temporary_name(e.name)
        and not (e.is_file() and not e.is_symlink() and any(e.match(pattern) for pattern in layout))
    ]


def output_file(path: str | Path, overwrite: bool, option: str = "-o", default: str = "output") -> Path:
    """A file to write, checked before any work (:func:`formationkit.io.atomic.check_output`); ``default``
    is the file name suggested when a directory is given."""
    from ..io.atomic import check_output

    return check_output(path, overwrite=overwrite, directory=False, option=option, file_name=Path(default).name)


def not_an_input(target: str | Path, inputs, option: str = "-o") -> None:
    """Refuse an output that is one of the files the command reads, or a directory holding one.

    Parameters
    ----------
    target : str or Path
        The output path given (``-o``, ``--plot``).
    inputs : iterable of str or Path
        The files the command reads; those that do not exist are ignored.
    option : str
        The option's name, used in the message.

    Raises
    ------
    OutputError
        If ``target`` resolves to one of ``inputs`` (a symlink to it included) or is a directory
        that holds one: ``--overwrite`` would replace what the command is reading.
    """
    from ..errors import OutputError

    path = Path(target)
    if not (path.exists() or path.is_symlink()):
        return
    where = path.resolve()
    for item in inputs:
        item = Path(item)
        if not item.exists():
            continue
        read = item.resolve()
        if read == where:
            what = "a file this command reads" if item == path else f"{item}, which this command reads"
            raise OutputError(
                f"{option} {path} is {what}; writing there would replace its own input: choose another output path"
            )
        if where.is_dir() and read.is_relative_to(where):
            raise OutputError(
                f"{option} {path} holds {item}, which this command reads; replacing it would delete its own "
                "input: choose another output path"
            )


def load(scenario: str, sets: list[str] | None):
    """The scenario with its ``--set`` overrides; a loader error ends the command (exit 2)."""
    from ..scenarios.load import load_scenario

    return load_scenario(scenario, overrides=tuple(sets or ()))


def _fmt_seconds(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"


class LazyProgress:
    """Progress of a long computation in simulated time ``t`` out of ``total``.

    On a terminal: a Rich bar that appears once the work has taken more than a second.
    Otherwise (a pipe, a log file, CI): a plain line on stderr after ``first`` seconds and
    then every ``interval`` seconds, e.g. ``simulating demo: t = 12.0 of 40 s (30 %), 6 s
    elapsed, about 14 s left``; ``unit`` formats ``done`` and ``total`` (default: simulated
    seconds).  Calling it with ``total`` updates the total.  Use as a context manager, or
    call :meth:`close`; as a context manager with ``starting`` (a hint: why the start may take long), it
    says the work is starting until it first advances (:class:`Busy`).
    """

    def __init__(
        self,
        total: float,
        label: str,
        *,
        first: float = 2.0,
        interval: float = 10.0,
        terminal: bool | None = None,
        unit: str = "t = {done:.4g} of {total:g} s",
        starting: str | None = None,
    ) -> None:
        self.total, self.label, self.unit = float(total), printable(label), unit
        self.starting = starting
        self.start = time.perf_counter()
        self.first, self.interval = first, interval
        self.terminal = err.is_terminal if terminal is None else terminal
        self.next_line = self.start + first
        self.bar = None
        self.task = None
        # (time, progress) of the first advance: the rate is taken from it; until then (imports, a design,
        # a first run's kernel compile) a Busy says the work goes on
        self._since: tuple[float, float] | None = None
        self._starting: Busy | None = None

    def _left(self, now: float, t: float) -> str:
        """``", about 14 s left"`` at the rate since the work first advanced (what came before, a first
        compile or imports, says nothing about the rest); empty until that rate is measured."""
        since_time, since_t = self._since
        if t <= since_t or now <= since_time:
            return ""
        return f", about {_fmt_seconds((now - since_time) * (self.total - t) / (t - since_t))} left"

    def __call__(self, t: float, total: float | None = None) -> None:
        if total is not None:
            self.total = float(total)
        now = time.perf_counter()
        if self._since is None and t > 0:
            self._since = (now, float(t))
            self._stop_starting()
        if not self.terminal:
            if now >= self.next_line:
                self.next_line = now + self.interval
                elapsed = now - self.start
                frac = min(max(t / self.total, 0.0), 1.0) if self.total > 0 else 1.0
                left = self._left(now, t) if 0 < frac < 1 else ""
                print(
                    f"{self.label}: {self.unit.format(done=t, total=self.total)} ({100 * frac:.0f} %), "
                    f"{_fmt_seconds(elapsed)} elapsed{left}",
                    file=sys.stderr,
                    flush=True,
                )
            return
        if self.bar is None:
            if now - self.start < 1.0 or self._starting is not None:  # (one live display at a time)
                return
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("t = {task.completed:.2f} s"),
                TimeRemainingColumn(),
                console=err,
                transient=True,
            )
            self.bar.start()
            self.task = self.bar.add_task(escape(self.label), total=self.total)
        self.bar.update(self.task, completed=min(t, self.total))

    def _stop_starting(self) -> None:
        if self._starting is not None:
            self._starting.__exit__(None, None, None)
            self._starting = None

    def close(self) -> None:
        self._stop_starting()
        if self.bar is not None:
            self.bar.stop()
            self.bar = None

    def __enter__(self) -> LazyProgress:
        """With ``starting``, say until the work first advances that it is starting (from 3 s on, then every
        ``interval``): a first compiled run on a machine compiles its kernel for a minute or more."""
        if self.starting is not None:
            self._starting = Busy(
                f"{self.label}: starting ({self.starting})",
                first=max(self.first, 3.0),
                interval=self.interval,
                terminal=self.terminal,
            ).__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Busy:
    """Work without a measure of progress (one long SymPy call): say it is still going.

    On a terminal a Rich spinner; otherwise a plain line on stderr after ``first`` seconds
    and every ``interval`` seconds (``fitting shape.json: still working, 12 s``).
    """

    def __init__(self, label: str, *, first: float = 2.0, interval: float = 10.0, terminal: bool | None = None) -> None:
        self.label, self.first, self.interval = label, first, interval
        self.terminal = err.is_terminal if terminal is None else terminal
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._status = None

    def _tick(self) -> None:
        start = time.perf_counter()
        wait = self.first
        while not self._stop.wait(wait):
            print(
                f"{self.label}: still working, {_fmt_seconds(time.perf_counter() - start)}", file=sys.stderr, flush=True
            )
            wait = self.interval

    def __enter__(self) -> Busy:
        if self.terminal:
            self._status = err.status(escape(self.label))
            self._status.start()
        else:
            self._thread = threading.Thread(target=self._tick, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._status is not None:
            self._status.stop()
