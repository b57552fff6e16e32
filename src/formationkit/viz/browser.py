"""Headless Chromium for the viewer pages: one launch recipe for the browser tests and the README screenshot.

Debian's ``chromium`` is driven through Playwright (a development dependency, imported only here, and
only when a browser is asked for).  Pages are opened from ``file://`` with every other request refused
and recorded, so a page that reached for the network is caught.

    python -m formationkit.viz.browser out/demo/viewer.html docs/viewer.png --time 20 --select 2
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import FormationError

__all__ = ["CHROMIUM_ARGS", "INSTALL_HINT", "PageLog", "chromium_path", "launch", "open_page", "screenshot", "wait_for"]

CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
INSTALL_HINT = "sudo apt-get install chromium (Debian/Ubuntu; or set FORMATIONKIT_CHROMIUM) and pip install playwright"


def chromium_path() -> str | None:
    """The Chromium executable: ``$FORMATIONKIT_CHROMIUM`` when set (None if it is not a file), else
    ``/usr/bin/chromium``, else ``chromium`` on the PATH, else None."""
    given = os.environ.get("FORMATIONKIT_CHROMIUM")
    candidates = (given,) if given else ("/usr/bin/chromium", shutil.which("chromium"))
    for candidate in candidates:
        if candidate and Path(candidate).is_file():
            return candidate
    return None


@contextlib.contextmanager
def launch(viewport: tuple[int, int] = (1300, 1000)) -> Iterator[object]:
    """A fresh headless Chromium context (its own user-data-dir, removed afterwards).

    Raises
    ------
    FormationError
        If Playwright or Chromium is missing (with the command that installs them).
    """
    executable = chromium_path()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise FormationError(f"the viewer's browser needs Playwright and Chromium: {INSTALL_HINT}") from None
    if executable is None:
        raise FormationError(f"no Chromium found: {INSTALL_HINT}")
    profile = tempfile.mkdtemp(prefix="formationkit-chromium-")
    try:
        with sync_playwright() as p:
            context = p.chromium.launch_persistent_context(
                profile,
                executable_path=executable,
                headless=True,
                args=list(CHROMIUM_ARGS),
                viewport={"width": viewport[0], "height": viewport[1]},
            )
            try:
                yield context
            finally:
                context.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


@dataclass
class PageLog:
    """What a page did: console errors, uncaught exceptions, and the requests refused (not ``file://``)."""

    errors: list[str] = field(default_factory=list)
    outside: list[str] = field(default_factory=list)


def open_page(context, path: str | Path, *, timeout_ms: int = 30000):
    """Open ``path`` from ``file://`` with every other request refused; wait for the viewer.

    Returns ``(page, log)``.  ``window.fkViewer`` is ready when this returns (for pages with a viewer).
    """
    log = PageLog()
    page = context.new_page()
    page.on("console", lambda m: log.errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: log.errors.append(f"uncaught: {e}"))

    def route(r):
        url = r.request.url
        if url.startswith("file://"):
            r.continue_()
        else:
            log.outside.append(url)
            r.abort()

    page.route("**/*", route)
    page.goto(Path(path).resolve().as_uri(), timeout=timeout_ms)
    wait_for(page, "() => window.fkViewer !== undefined || document.querySelector('.fk-viewer') === null")
    return page, log


def wait_for(page, predicate: str):
    """Wait, frame by frame, until the JavaScript function ``predicate`` returns a truthy value; return it.

    (``page.wait_for_function`` evaluates strings, which the pages' Content-Security-Policy forbids.)
    """
    return page.evaluate(
        f"() => new Promise(resolve => {{ const f = {predicate}; (function check() {{ "
        "const v = f(); if (v) resolve(v); else setTimeout(check, 16); })(); })"
    )


def screenshot(
    html: str | Path, png: str | Path, *, time: float | None = None, select: int | None = None, height: int = 1000
) -> Path:
    """Save a PNG of a viewer page (the top ``height`` pixels), at ``time`` [s] with agent ``select`` highlighted.

    Raises
    ------
    FormationError
        If the browser is missing or the page reports an error.
    """
    from ..io.atomic import atomic_file

    with launch((1300, height)) as context:
        page, log = open_page(context, html)
        if time is not None:
            page.evaluate("t => fkViewer.setTime(t)", time)
        if select is not None:
            page.evaluate("i => fkViewer.select(i)", select)
        page.wait_for_timeout(200)
        if log.errors or log.outside:
            raise FormationError(f"{html}: the page reported {log.errors + log.outside}")
        with atomic_file(png, ".png") as tmp:
            page.screenshot(path=str(tmp), clip={"x": 0, "y": 0, "width": 1300, "height": height})
    return Path(png)


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - a make target
    parser = argparse.ArgumentParser(description="screenshot of a formationkit viewer page")
    parser.add_argument("html")
    parser.add_argument("png")
    parser.add_argument("--time", type=float, default=None)
    parser.add_argument("--select", type=int, default=None)
    a = parser.parse_args(argv)
    try:
        print(f"wrote {screenshot(a.html, a.png, time=a.time, select=a.select)}")
    except FormationError as exc:
        raise SystemExit(f"error: {exc}") from None


if __name__ == "__main__":  # pragma: no cover
    main()
