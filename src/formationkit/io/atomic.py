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
  included, and so are the parent directories created for the output.  A Ctrl-C during
  the final rename is deferred until the rename is done.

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
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from ..errors import OutputError

__all__ = ["check_output", "atomic_directory", "atomic_file", "write_text", "write_json"]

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


def _probe(path: Path) -> None:
    """Create and remove a temporary file where ``path`` will be written (and any parents made for it)."""
    parent = next((p for p in (path.parent, *path.parent.parents) if p.exists()), _existing_ancestor(path.parent))
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: {parent} is a file, not a directory")
    created: list[Path] = []
    try:
        created = _make_parents(path.parent)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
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


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT) until the block is done, then raise it (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    except (ValueError, OSError):  # no signals here (embedded interpreter)
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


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
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
    aside.rmdir()
    os.rename(target, aside)
    try:
        os.rename(tmp, target)
    except BaseException:
        os.rename(aside, target)
        raise
    _remove(aside)


@contextlib.contextmanager
def _staged(target: Path, make, overwrite: bool) -> Iterator[Path]:
    created: list[Path] = []
    tmp: Path | None = None
    try:
        created = _make_parents(target.parent)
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
            raise _output_error(target, exc) from exc
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _make_directory(target: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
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
        fd, name = tempfile.mkstemp(prefix=f".{t.name}.", suffix=f".tmp{suffix}", dir=t.parent)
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
