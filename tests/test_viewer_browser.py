"""The viewer in a real browser: headless Chromium (Debian's) through Playwright, pages from ``file://``.

Without Chromium or Playwright these tests skip with the command that installs them; with
``FORMATIONKIT_CI=1`` they fail instead.  Every request that is not ``file://`` is refused and
recorded (none may happen), and so is every console error.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.scenarios.load import builtin_names
from formationkit.viz.browser import INSTALL_HINT, chromium_path, launch, open_page, wait_for
from formationkit.viz.positions import world_positions
from formationkit.viz.viewer import RunFiles, read_run, viewer_html

runner = CliRunner()


def _browser_missing() -> str | None:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return f"Playwright is not installed: {INSTALL_HINT}"
    if chromium_path() is None:
        return f"Chromium is not installed: {INSTALL_HINT}"
    return None


@pytest.fixture(scope="module")
def context():
    missing = _browser_missing()
    if missing:
        if os.environ.get("FORMATIONKIT_CI") == "1":
            pytest.fail(f"FORMATIONKIT_CI=1 and the browser tests cannot run: {missing}")
        pytest.skip(missing)
    with launch() as ctx:
        yield ctx


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, Path]:
    """The viewer page of a short run of every built-in scenario."""
    root = tmp_path_factory.mktemp("builtins")
    out = {}
    for name in builtin_names():
        d = root / name
        # the reference engine spares the fixture numba's compile (the viewer reads any engine's recording)
        res = runner.invoke(
            app,
            [
                "run",
                name,
                "--set",
                "simulation.t_end=0.3",
                "--set",
                "simulation.engine=numpy",
                "--no-figures",
                "-o",
                str(d),
            ],
        )
        assert (d / "trajectory.nc").is_file(), (name, res.output)
        res = runner.invoke(app, ["view", str(d)])
        assert res.exit_code == 0, (name, res.output)
        out[name] = d
    return out


def _clean(log) -> None:
    assert log.errors == [], log.errors
    assert log.outside == [], log.outside


def test_every_builtin_viewer_loads(context, pages):
    for name, d in pages.items():
        page, log = open_page(context, d / "viewer.html")
        info = page.evaluate("fkViewer.info()")
        ds = read_run(d).dataset
        assert info["scenario"] == name and info["frames"] == ds.sizes["time"], name
        assert info["agents"] == list(range(ds.sizes["agent"])), name
        assert page.evaluate("fkViewer.drawn().agents.length") == ds.sizes["agent"], name
        _clean(log)
        page.close()


def _set_slider(page, k: int) -> None:
    """Move the page's time slider to frame ``k`` the way a user's drag does (an ``input`` event)."""
    page.eval_on_selector(
        ".fk-slider", "(el, k) => { el.value = String(k); el.dispatchEvent(new Event('input', {bubbles: true})); }", k
    )


def test_slider_moves_agents_to_the_recorded_positions(context, pages):
    d = pages["ch4-ex2"]
    ds = read_run(d).dataset
    pos, _ = world_positions(ds)
    page, log = open_page(context, d / "viewer.html")
    times = ds.time.values
    for k in (0, times.size // 2, times.size - 1):
        _set_slider(page, k)
        drawn = page.evaluate("fkViewer.drawn()")
        assert drawn["frame"] == k and drawn["time"] == pytest.approx(times[k])
        got = np.array([[a["x"], a["y"], a["z"]] for a in drawn["agents"]])
        np.testing.assert_allclose(got, pos[k], rtol=1e-6, atol=1e-5)
        assert [a["id"] for a in drawn["agents"]] == list(range(ds.sizes["agent"]))
    assert page.eval_on_selector(".fk-time", "el => el.textContent").startswith(f"{times[-1]:.2f}")
    _clean(log)
    page.close()


def test_toggling_an_agent_hides_it_and_clicking_selects_it(context, pages):
    page, log = open_page(context, pages["ch4-ex2"] / "viewer.html")
    page.click('input[data-agent="3"]')
    assert page.evaluate("fkViewer.visible(3)") is False
    assert 3 not in [a["id"] for a in page.evaluate("fkViewer.drawn().agents")]
    page.click('input[data-agent="3"]')
    assert 3 in [a["id"] for a in page.evaluate("fkViewer.drawn().agents")]
    target = next(a for a in page.evaluate("fkViewer.drawn().agents") if a["id"] == 2)
    box = page.locator(".fk-scene").bounding_box()
    page.mouse.click(box["x"] + target["sx"], box["y"] + target["sy"])
    assert page.evaluate("fkViewer.selected()") == 2
    assert page.locator('label[data-row="2"]').get_attribute("class") == "fk-selected"
    _clean(log)
    page.close()


def test_views_switch_and_a_drag_orbits_the_camera(context, pages):
    page, log = open_page(context, pages["ch4-ex2"] / "viewer.html")
    assert page.evaluate("fkViewer.info().view") == {"mode": "3d", "ortho": False, "follow": False}
    before = page.evaluate("fkViewer.drawn().agents")
    box = page.locator(".fk-scene").bounding_box()
    page.mouse.move(box["x"] + 200, box["y"] + 200)
    page.mouse.down()
    page.mouse.move(box["x"] + 320, box["y"] + 240, steps=4)
    page.mouse.up()
    after = page.evaluate("fkViewer.drawn().agents")
    assert [a["x"] for a in after] == [a["x"] for a in before]  # same recorded positions
    assert max(abs(a["sx"] - b["sx"]) for a, b in zip(after, before)) > 5  # seen from elsewhere
    page.click(".fk-view-top")
    assert page.evaluate("fkViewer.info().view.mode") == "top" and page.evaluate("fkViewer.info().view.ortho")
    page.click(".fk-view-3d")
    page.click(".fk-view-ortho")
    assert page.evaluate("fkViewer.info().view") == {"mode": "3d", "ortho": True, "follow": False}
    _clean(log)
    page.close()


def test_screenshot_is_not_blank(context, pages):
    import matplotlib.image as mpimg

    page, log = open_page(context, pages["ch4-ex2"] / "viewer.html")
    png = page.locator(".fk-scene").screenshot()
    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    colours = np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 20 and img.std() > 0.01
    # the agents are drawn in their colours: agent 1's blue is on the canvas
    assert (np.abs(img - np.array([0x1F, 0x77, 0xB4]) / 255).sum(axis=2) < 0.05).sum() > 10
    _clean(log)
    page.close()


def test_playback_of_the_full_ch4_ex2_run(context, pages, tmp_path):
    """Frames rendered per second while playing the full-length ch4-ex2 page (reported, not asserted)."""
    run = read_run(pages["ch4-ex2"])
    ds = run.dataset
    T = 4501  # t_end = 45 s at save_every = 0.01 s
    full = ds.isel(time=np.arange(T) % ds.sizes["time"]).assign_coords(time=np.arange(T) * 0.01)
    html = tmp_path / "ch4-ex2-full.html"
    html.write_text(viewer_html(RunFiles(run.directory, full, run.plan, run.metrics, run.scenario, "", ())))
    page, log = open_page(context, html)
    assert page.evaluate("fkViewer.info().frames") == T
    page.evaluate("fkViewer.play()")
    stats = wait_for(page, "() => fkViewer.stats().playFrames >= 90 && fkViewer.stats()")
    page.evaluate("fkViewer.pause()")
    frame = page.evaluate("fkViewer.frame()")
    print(
        f"\nch4-ex2 playback in headless Chromium: {stats['fps']:.1f} frames/s ({stats['playFrames']} frames), "
        f"{stats['meanRenderMs']:.2f} ms per frame drawn"
    )
    assert stats["playFrames"] >= 90 and stats["fps"] > 0 and frame > 0
    _clean(log)
    page.close()


def test_report_loads_and_sorts(context, pages, tmp_path):
    out = tmp_path / "report.html"
    res = runner.invoke(app, ["report", str(pages["fleet-20"]), "-o", str(out)])
    assert res.exit_code == 0, res.output
    page, log = open_page(context, out)
    table = page.locator("table.fk-sort").first
    header = table.locator("th", has_text="output_error_final")
    column = [h.inner_text() for h in table.locator("th").all()].index(header.inner_text())
    header.click()
    values = [float(v) for v in table.locator(f"tbody tr td:nth-child({column + 1})").all_inner_texts()]
    assert values == sorted(values) and len(values) == 20
    assert page.evaluate("fkViewer.info().scenario") == "fleet-20"
    _clean(log)
    page.close()
