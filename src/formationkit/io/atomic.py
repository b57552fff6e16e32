"""Safe outputs: check a path before any work, build under a temporary sibling name, rename into place.

The one place formationkit writes results.  Three rules:

* **Nothing is replaced unasked.**  :func:`check_output` refuses an existing file or
  non-empty directory unless ``overwrite`` is given (an empty directory may be filled),
  and refuses to replace the current directory or one of its parents at all.
* **A failed write leaves the target as it was.**  Outputs are built under a hidden
  temporary sibling (``.NAME.XXXX.tmp``) and renamed into place in one step; an existing
  directory is swapped with ``renameat2(RENAME_EXCHANGE)`` where the kernel offers it,
  else moved aside and removed in a ``finally``, so no ``.old`` copy survives.
* **Every temporary is removed on every failure**, a Ctrl-C (``KeyboardInterrupt``)
  included, and so are the parent directories created for the output.  A Ctrl-C (or the
  SIGTERM and SIGHUP the command line turns into one) during the final rename is deferred
  until the rename is done.
* **What a killed process left is removed by the next write there.**  A temporary's name
  carries the id of the process writing it (``.NAME.fk<pid>-XXXXXXXX.tmp``); the next write of
  ``NAME`` removes those whose process is gone (SIGKILL, a crash, a power cut), and those of the
  earlier naming without a process id (``.NAME.XXXXXXXX.tmp``), which no running formationkit
  writes any more (:func:`remove_stale_temporaries`).

Errors are :class:`~formationkit.errors.OutputError` naming the path the user gave,
never a temporary name.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import json
import os
import re
import shutil
import signal
import tempfile
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path

from ..errors import OutputError

__all__ = [
    "check_output",
    "atomic_directory",
    "atomic_file",
    "write_text",
    "write_json",
    "remove_stale_temporaries",
    "temporary_prefix",
    "is_temporary_name",
    "check_removable",
]

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _describe(exc: OSError) -> str:
    """``Permission denied`` -> ``permission denied``: the errno's text without its number or file names."""
    text = exc.strerror or (errno.errorcode.get(exc.errno or 0, "") if exc.errno else "") or str(exc)
    return text[:1].lower() + text[1:]


def _output_error(target: Path, exc: OSError, doing: str = "cannot write") -> OutputError:
    hint = ""
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        hint = "; choose a directory you can write to (-o)"
    elif exc.errno == errno.ENOSPC:
        hint = "; free some space or write elsewhere (-o)"
    elif exc.errno in (errno.ENOTDIR, errno.ENOENT):
        hint = "; a component of the path is not a directory or cannot be created"
    return OutputError(f"{doing} {target}: {_describe(exc)}{hint}")


def temporary_prefix(name: str) -> str:
    """The start of a temporary's name for output ``name``: ``.NAME.fk<pid>-`` (the process writing it)."""
    return f".{name}.fk{os.getpid()}-"


_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?:fk(?P<pid>\d+)-)?[a-z0-9_]{8}\.(?:tmp.*|probe|old)")


def is_temporary_name(name: str) -> bool:
    """Whether ``name`` is of formationkit's temporaries' naming (``.NAME.fk<pid>-XXXXXXXX.tmp`` and the like)."""
    return _TEMPORARY.fullmatch(name) is not None


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):  # exists, someone else's
        return True
    return True


def remove_stale_temporaries(target: str | Path) -> list[Path]:
    """Remove the temporaries of ``target``'s name in its directory that no live process is writing.

    Parameters
    ----------
    target : str or Path
        The output about to be written; ``.NAME.fk<pid>-XXXXXXXX.tmp*`` (and ``.probe``, ``.old``)
        beside it whose process no longer exists are removed, and so are ``.NAME.XXXXXXXX.tmp*`` of
        the naming before process ids.

    Returns
    -------
    list of Path
        What was removed (for the caller to report); nothing that cannot be removed is reported.
    """
    target = Path(target)
    directory = target.parent
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return []
    removed = []
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name)
        if match is None or match["name"] != target.name:
            continue
        pid = match["pid"]
        if pid is not None and _process_alive(int(pid)):
            continue
        path = Path(entry.path)
        _remove(path)
        if not (path.is_symlink() or path.exists()):
            removed.append(path)
    return removed


def _existing_ancestor(path: Path) -> Path:
    """The nearest existing ancestor of ``path`` (absolute), ``path`` itself if it exists."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output(
    target: str | Path, *, overwrite: bool, directory: bool, option: str = "-o", file_name: str = "output"
) -> Path:
    """Check an output path before any work is done; return it as a :class:`Path`.

    Parameters
    ----------
    target : str or Path
        The path given by the user.
    overwrite : bool
        Whether an existing output may be replaced (``--overwrite``).
    directory : bool
        True for a directory output (a run directory), False for a file.
    option : str
        The option's name, used in messages.
    file_name : str
        For a file output, the name suggested inside a directory given instead.

    Raises
    ------
    OutputError
        If the path is empty, would replace the current directory or one of its parents, exists
        without ``overwrite`` (a non-empty directory or a file; a file where a directory is
        expected counts too), is a directory where a file is expected, or cannot be written
        (checked by creating and removing a temporary file next to it).
    """
    text = os.fspath(target)
    if not text.strip():
        example = "out/run" if directory else f"out/{file_name}"
        raise OutputError(f"{option} {text!r}: expected a path, e.g. {option} {example}")
    path = Path(text)
    absolute = Path(os.path.abspath(path))
    if absolute == absolute.parent:
        raise OutputError(f"{option} {text}: the root directory cannot be an output; name a new path")
    cwd = Path.cwd().resolve()
    resolved = path.resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise OutputError(
            f"{option} {text}: refusing to replace the current directory or one of its parents; "
            "name a new path such as out/run"
        )
    if path.is_symlink() or path.exists():
        if directory:
            if path.is_dir() and not path.is_symlink():
                if not overwrite and any(path.iterdir()):
                    raise OutputError(
                        f"{path} already exists and is not empty; pass --overwrite to replace it "
                        "(atomically, when the new output is complete), or choose another path"
                    )
                if overwrite:
                    check_removable(path)
            elif not overwrite:
                raise OutputError(
                    f"{path} already exists and is not a directory; pass --overwrite to replace it "
                    "with the run directory, or choose another path"
                )
        else:
            if path.is_dir() and not path.is_symlink():
                raise OutputError(f"{option} {path} is a directory; expected a file name, e.g. {path / file_name}")
            if not overwrite:
                raise OutputError(f"{path} already exists; pass --overwrite to replace it, or choose another path")
    _probe(path)
    return path


def check_removable(path: str | Path) -> None:
    """Check that ``path`` (a directory to replace) and everything in it can be removed.

    Parameters
    ----------
    path : str or Path
        The directory ``--overwrite`` would replace.

    Raises
    ------
    OutputError
        Naming the first directory whose entries cannot be removed (no write or search permission):
        the replacement would otherwise succeed and leave the old output behind in a hidden directory.
    """
    path = Path(path)
    for dirpath, dirnames, _ in os.walk(path):
        if not os.access(dirpath, os.W_OK | os.X_OK):
            raise OutputError(
                f"cannot replace {path}: {dirpath} is not writable, so the old output could not be removed; "
                "nothing was changed (make it writable or choose another path)"
            )
        dirnames[:] = [d for d in dirnames if not Path(dirpath, d).is_symlink()]


def _probe(path: Path) -> None:
    """Create and remove a temporary file where ``path`` will be written (and any parents made for it)."""
    parent = next((p for p in (path.parent, *path.parent.parents) if p.exists()), _existing_ancestor(path.parent))
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: {parent} is a file, not a directory")
    created: list[Path] = []
    try:
        created = _make_parents(path.parent)
        fd, name = tempfile.mkstemp(prefix=temporary_prefix(path.name), suffix=".probe", dir=path.parent)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise _output_error(path, exc) from None
    finally:
        _remove_created(created)


def _make_parents(directory: Path) -> list[Path]:
    """``mkdir -p directory``; the directories it created, outermost first."""
    missing = []
    p = Path(os.path.abspath(directory))
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    created = []
    try:
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
    except BaseException:
        _remove_created(created)
        raise
    return created


def _remove_created(created: list[Path]) -> None:
    """Remove the directories :func:`_make_parents` created, innermost first, if they are still empty."""
    for d in reversed(created):
        with contextlib.suppress(OSError):
            d.rmdir()


_DEFERRED_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT), SIGTERM or SIGHUP until the block is done, then deliver it (main thread only).

    The signal is delivered to the handler that was in place (the command line's, which raises
    :class:`KeyboardInterrupt` or its subclass for SIGTERM); a default handler gets the signal re-raised.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous: dict[int, object] = {}
    try:
        for signum in _DEFERRED_SIGNALS:
            previous[signum] = signal.signal(signum, lambda signum, frame: caught.append(signum))
    except (ValueError, OSError):  # no signals here (embedded interpreter)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        yield
        return
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if caught:
        signum = caught[0]
        handler = previous.get(signum)
        if callable(handler):
            handler(signum, None)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        signal.raise_signal(signum)


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where not offered."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _replace(tmp: Path, target: Path, overwrite: bool) -> None:
    """Move ``tmp`` to ``target``; an existing target (only with ``overwrite``) is replaced in one step."""
    exists = target.is_symlink() or target.exists()
    if exists and not overwrite and not (target.is_dir() and not target.is_symlink() and not any(target.iterdir())):
        raise OutputError(
            f"{target} appeared while formationkit was working; nothing was replaced (pass --overwrite to replace it)"
        )
    if not exists:
        os.rename(tmp, target)
        return
    if not tmp.is_dir() or (target.is_dir() and not target.is_symlink() and not any(target.iterdir())):
        os.replace(tmp, target)  # a file over a file, or anything over an empty directory
        return
    if _exchange(tmp, target):  # tmp now holds the old output
        _remove(tmp)
        if tmp.is_symlink() or tmp.exists():
            warnings.warn(
                f"{target} was replaced, but the previous output could not be removed entirely; what is "
                f"left of it is {tmp} (the next write of {target.name} removes it)",
                stacklevel=3,
            )
        return
    aside = Path(tempfile.mkdtemp(prefix=temporary_prefix(target.name), suffix=".old", dir=target.parent))
    aside.rmdir()
    os.rename(target, aside)
    try:
        os.rename(tmp, target)
    except BaseException:
        os.rename(aside, target)
        raise
    _remove(aside)


def _named_for_user(exc: OutputError, tmp: Path, target: Path) -> OutputError:
    """An error of a write inside the temporary ``tmp``, naming ``target`` instead (``.out.fk1-x.tmp/a`` -> ``out/a``)."""
    text = str(exc)
    return OutputError(text.replace(str(tmp), str(target))) if str(tmp) in text else exc


@contextlib.contextmanager
def _staged(target: Path, make, overwrite: bool) -> Iterator[Path]:
    created: list[Path] = []
    tmp: Path | None = None
    try:
        created = _make_parents(target.parent)
        stale = remove_stale_temporaries(target)
        if stale:
            warnings.warn(
                f"removed {len(stale)} temporary output{'s' * (len(stale) > 1)} of {target} left by an "
                f"interrupted formationkit ({', '.join(p.name for p in stale)})",
                stacklevel=3,
            )
        tmp = make(target)
    except OSError as exc:
        _remove_created(created)
        raise _output_error(target, exc) from None
    try:
        yield tmp
        with _interrupts_deferred():
            try:
                _replace(tmp, target, overwrite)
            except OSError as exc:
                raise _output_error(target, exc) from None
    except BaseException as exc:
        _remove(tmp)
        _remove_created(created)
        if isinstance(exc, OSError) and (exc.filename is None or str(exc.filename).startswith(str(tmp))):
            name = os.fsdecode(exc.filename) if exc.filename is not None else ""
            inside = Path(name.replace(str(tmp), str(target), 1)) if name.startswith(str(tmp)) else target
            raise _output_error(inside, exc) from None
        if isinstance(exc, OutputError):
            raise _named_for_user(exc, tmp, target) from None
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _make_directory(target: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=temporary_prefix(target.name), suffix=".tmp", dir=target.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; the result gets the usual mode
    return tmp


@contextlib.contextmanager
def atomic_directory(target: str | Path, *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary directory that becomes ``target`` only if the block succeeds.

    Parameters
    ----------
    target : str or Path
    overwrite : bool
        Whether an existing ``target`` may be replaced.  The command line checks first
        (:func:`check_output`); this is checked again at the rename.

    Raises
    ------
    OutputError
        If the temporary directory cannot be made, the block fails to write (``OSError``
        naming a temporary), or the rename fails; the target is then left as it was.
    """
    with _staged(Path(target), _make_directory, overwrite) as tmp:
        yield tmp


@contextlib.contextmanager
def atomic_file(target: str | Path, suffix: str = "", *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path next to ``target`` that replaces it only if the block succeeds.

    ``suffix`` (e.g. ``".png"``) is kept at the end of the temporary name, for writers that
    choose their format from it.  ``overwrite = False`` refuses to replace an existing file.
    """

    def make(t: Path) -> Path:
        fd, name = tempfile.mkstemp(prefix=temporary_prefix(t.name), suffix=f".tmp{suffix}", dir=t.parent)
        os.close(fd)
        os.chmod(name, 0o666 & ~_umask())  # mkstemp makes 0600; the result gets the usual mode
        return Path(name)

    with _staged(Path(target), make, overwrite) as tmp:
        yield tmp


def write_text(path: str | Path, text: str, *, overwrite: bool = True) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_file(path, overwrite=overwrite) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, data, *, overwrite: bool = True) -> Path:
    """Write JSON atomically (NaN is not JSON: callers pass plain floats or None)."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n", overwrite=overwrite)
