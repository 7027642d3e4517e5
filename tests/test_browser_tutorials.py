"""Browser tests of tutorials 08 and 06. Tutorial 08: JupyterLab on 127.0.0.1 with a token, Debian's chromium driven by
Playwright (the system browser: nothing is downloaded), run all cells, then use the pool like
a person: keys move the player and change the frame, the page's frame rate and key-to-motion
latency are measured from the frames it decodes, a slider changes a parameter (an
out-of-range one is refused and snaps back, with a message), code moves the slider, the
pyvista view draws a canvas, and after a page reload the pool is back or the page says how
to get it back. Tutorial 06: every cell runs, its plots are drawn, and "fit from here" fits
from the sliders and moves them.

Screenshots go to the test's tmp dir (``screenshots/``). Speed is measured properly in ``benchmarks/bench_notebook.py``; here the
figures are printed and held only to floors a loaded machine still meets.
"""

from __future__ import annotations

import io
from pathlib import Path

import _lab
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "tutorials" / "08_interactive_pool.ipynb"

pytestmark = [pytest.mark.browser, pytest.mark.gl]

# Floors for a shared, loaded 2-core machine (the benchmark reports the real figures).
MIN_PAGE_FPS = 3.0
MAX_MEDIAN_LATENCY_MS = 1000.0


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server on 127.0.0.1 serving a copy of notebook 08; yields (url, token)."""
    try:
        with _lab.jupyter_lab(tmp_path, [NOTEBOOK]) as served:
            yield served
    except _lab.LabError as err:
        pytest.fail(str(err))


def _status(page) -> dict:
    el = page.locator(".jaxwater-pool-status").first
    keys = ("x", "z", "spring", "damping", "frames", "page-fps")
    return {k: float(el.get_attribute(f"data-{k}")) for k in keys}


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=float)


def _readout(slider) -> float:
    return float(slider.locator(".widget-readout").inner_text())


def _kernel_exec(page, code: str) -> None:
    page.evaluate(
        """(code) => window.jupyterapp.shell.currentWidget.sessionContext.session.kernel
                     .requestExecute({ code, silent: true }).done""",
        code,
    )


def test_pool_notebook_in_jupyterlab(lab, tmp_path):
    import time

    from playwright.sync_api import sync_playwright

    url, token = lab
    shots = tmp_path / "screenshots"
    shots.mkdir()
    t0 = time.monotonic()
    with sync_playwright() as pw, _lab.chromium(pw, tmp_path / "chromium-profile") as ctx:
        page = ctx.new_page()
        _lab.open_notebook(page, url, token, NOTEBOOK.name)
        _lab.run_all(page)
        ran = time.monotonic() - t0
        page.screenshot(path=str(shots / "01_ran_all.png"), full_page=True)
        errors = page.locator("[data-mime-type='application/vnd.jupyter.error']")
        assert errors.count() == 0, errors.first.inner_text()[:2000]

        # --- the pool: frames arrive -------------------------------------------------------
        frame = page.locator(".renderview-wrapper img").first
        frame.scroll_into_view_if_needed()
        page.wait_for_function(
            "() => +document.querySelector('.jaxwater-pool-status')?.dataset.frames > 2",
            timeout=60_000,
        )
        box = frame.bounding_box()
        assert box and box["width"] == pytest.approx(640, abs=2), box
        assert box["height"] == pytest.approx(360, abs=2), box
        # Start from the pool's initial state (the cells above moved the player).
        page.get_by_role("button", name="reset").click()
        page.wait_for_function(
            "() => document.querySelector('.jaxwater-pool-status')?.parentElement"
            ".innerText.includes('reset')",
            timeout=20_000,
        )
        _lab.install_probe(page)
        # Focus the frame with a click on its top edge (sky/floor side, away from water).
        frame.click(position={"x": 5, "y": 5})
        page.wait_for_timeout(800)
        before = _status(page)
        assert abs(before["x"]) < 0.5 and before["z"] == pytest.approx(-6.0, abs=0.5)
        img_before = _png(frame.screenshot())
        # --- keys move the player ----------------------------------------------------------
        page.keyboard.down("d")
        page.wait_for_timeout(600)
        page.keyboard.up("d")
        page.keyboard.down("ArrowUp")
        page.wait_for_timeout(600)
        page.keyboard.up("ArrowUp")
        page.wait_for_timeout(800)
        after = _status(page)
        # Still in the pool (x in [-7.5, 7.5], z in [-10, 10]) and so still in view.
        assert abs(after["x"]) < 7.5 and abs(after["z"]) < 10, after
        img_after = _png(frame.screenshot())
        moved = np.hypot(after["x"] - before["x"], after["z"] - before["z"])
        assert moved > 0.5, f"player did not move: {before} -> {after}"
        assert after["frames"] > before["frames"]
        # A rendered pool, not noise: smooth (small neighbour differences) with water blue.
        for img in (img_before, img_after):
            rough = np.abs(np.diff(img, axis=1)).mean()
            blue = np.mean(img[..., 2] > img[..., 0] + 40)
            assert rough < 25 and blue > 0.1, f"frame is not the pool: {rough=:.1f} {blue=:.2f}"
        changed = np.abs(img_after - img_before).mean()
        assert changed > 1.0, f"frame barely changed (mean abs diff {changed:.2f})"
        page.screenshot(path=str(shots / "02_after_keys.png"))

        # --- what the page shows: frames per second and key to visible motion ---------------
        fps = _lab.page_fps(page, 3.0)
        lat = _lab.key_latencies(page, presses=6)
        seen = lat[np.isfinite(lat)]
        status = _status(page)
        print(
            f"\npage: {fps['fps']:.1f} frames/s decoded ({fps['frames']} frames, median interval "
            f"{fps['interval_median_ms']:.0f} ms); status line says {status['page-fps']:.1f}; "
            f"key to visible motion {np.round(lat).tolist()} ms, median "
            f"{np.median(seen) if len(seen) else float('nan'):.0f} ms"
        )
        assert fps["fps"] >= MIN_PAGE_FPS, fps
        assert status["page-fps"] > 0, "the status line does not show the page's frame rate"
        assert len(seen) >= len(lat) - 1, f"the player's motion was not seen: {lat}"
        assert np.median(seen) < MAX_MEDIAN_LATENCY_MS, lat
        # The frames came over a kernel websocket with TCP_NODELAY (jaxwater.lab, enabled
        # by installing jaxwater): without it each frame waits ~40 ms on Nagle's algorithm.
        log = (tmp_path / "server.log").read_text()
        assert "jaxwater.lab: kernel websockets send without delay" in log, log[-3000:]

        # --- a click on the water pushes it there ------------------------------------------
        frame.click(position={"x": box["width"] / 2, "y": box["height"] * 0.62})
        page.wait_for_function(
            "() => document.querySelector('.jaxwater-pool-status').parentElement"
            ".innerText.includes('push at x=')",
            timeout=20_000,
        )

        # --- a slider changes a parameter at once (log-scaled: each step a factor) ----------
        spring = page.locator(".widget-slider", has_text="spring").first
        assert spring.is_visible()
        spring.locator(".noUi-handle").click()
        for _ in range(4):
            page.keyboard.press("ArrowRight")
        page.wait_for_function(
            f"() => +document.querySelector('.jaxwater-pool-status').dataset.spring"
            f" > {before['spring'] * 1.08}",
            timeout=20_000,
        )
        page.wait_for_timeout(500)
        now = _status(page)["spring"]
        assert before["spring"] * 1.08 < now < before["spring"] * 1.2, now
        assert _readout(spring) == pytest.approx(now, rel=2e-3)
        # --- an out-of-range value is refused with a message and the slider snaps back -------
        damping = page.locator(".widget-slider", has_text="damping").first
        damping.locator(".noUi-handle").click()
        page.keyboard.press("End")  # 60 per second: damping * dt = 1.2 >= 1
        page.wait_for_function("() => document.body.innerText.includes('refused')", timeout=20_000)
        assert _status(page)["damping"] == pytest.approx(before["damping"])
        page.wait_for_function(
            "(v) => Math.abs(+[...document.querySelectorAll('.widget-slider')].find(e =>"
            " e.innerText.includes('damping')).querySelector('.widget-readout').innerText - v)"
            " < 1e-3",
            arg=before["damping"],
            timeout=20_000,
        )
        message = page.locator(".jaxwater-pool-status").first.locator("xpath=..").inner_text()
        assert "dt=0.02 " in message and "0.0199999" not in message, message
        page.screenshot(path=str(shots / "03_refused.png"))
        # --- code moves the slider ---------------------------------------------------------
        _kernel_exec(page, "pool.set_params(spring=10.0)")
        page.wait_for_function(
            "() => Math.abs([...document.querySelectorAll('.widget-slider')].find(e =>"
            " e.innerText.includes('spring')).querySelector('.widget-readout').innerText - 10)"
            " < 0.3",
            timeout=20_000,
        )
        page.wait_for_timeout(1000)  # the slider's echo must not undo it
        assert _status(page)["spring"] == pytest.approx(10.0)
        assert _readout(spring) == pytest.approx(10.0, rel=0.03)

        # --- the pyvista view draws a canvas ------------------------------------------------
        iframe = page.locator("iframe[src*='index.html']").first
        iframe.scroll_into_view_if_needed()
        canvas = page.frame_locator("iframe[src*='index.html']").locator("canvas").first
        canvas.wait_for(state="visible", timeout=60_000)
        cbox = canvas.bounding_box()
        assert cbox and cbox["width"] > 100 and cbox["height"] > 100
        page.wait_for_timeout(1500)
        view = _png(iframe.screenshot())
        assert view.std() > 10, "the pyvista view is blank"
        assert "Using wasm_dir" not in page.locator("body").inner_text()
        page.screenshot(path=str(shots / "04_pyvista.png"))

        # --- a page reload: the pool comes back, or the page says how to get it back --------
        # (saved first, as Lab's autosave would have done: a reload reads the file)
        page.evaluate("() => window.jupyterapp.commands.execute('docmanager:save')")
        page.wait_for_function(
            "() => !window.jupyterapp.shell.currentWidget.context.model.dirty", timeout=30_000
        )
        page.reload()
        page.wait_for_function(_lab.KERNEL_IDLE, timeout=90_000)
        page.wait_for_timeout(3000)
        back = page.locator(".renderview-wrapper img")
        note = page.locator(".jaxwater-pool-note")
        if back.count():
            back.first.scroll_into_view_if_needed()
            _lab.install_probe(page)  # a new page: frames must stream to it again
            page.wait_for_function("() => window.__pool.frames.length >= 5", timeout=30_000)
            img = _png(back.first.screenshot())
            assert img.std() > 10, "after the reload the pool is a blank frame"
            how = "the pool is back and streaming"
        else:
            assert note.count() and "show()" in note.first.inner_text(), "pool gone, no note"
            note.first.scroll_into_view_if_needed()
            how = "the note says: " + note.first.inner_text()
        page.screenshot(path=str(shots / "05_reloaded.png"))
        print(f"after a reload {how}")
        print(f"ran all cells in {ran:.0f} s; whole test {time.monotonic() - t0:.0f} s; {shots}")


NOTEBOOK_06 = ROOT / "tutorials" / "06_fitting_a_look.ipynb"


def test_fitting_notebook_in_jupyterlab(tmp_path):
    """Tutorial 06 in Lab as a learner uses it: every cell runs without an error, the plots
    are drawn, and in "Fit it yourself" a slider redraws the curve and **fit from here** fits
    from the sliders' values and moves them to the answer."""
    try:
        with _lab.jupyter_lab(tmp_path, [NOTEBOOK_06]) as (url, token):
            _use_fitting_notebook(url, token, tmp_path)
    except _lab.LabError as err:
        pytest.fail(str(err))


def _use_fitting_notebook(url: str, token: str, tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright

    shots = tmp_path / "screenshots"
    shots.mkdir()
    with sync_playwright() as pw, _lab.chromium(pw, tmp_path / "chromium-profile") as ctx:
        page = ctx.new_page()
        _lab.open_notebook(page, url, token, NOTEBOOK_06.name)
        try:
            _lab.run_all(page, timeout_ms=300_000)
        finally:
            page.screenshot(path=str(shots / "06_ran_all.png"), full_page=True)
        errors = page.locator("[data-mime-type='application/vnd.jupyter.error']")
        assert errors.count() == 0, errors.first.inner_text()[:2000]
        plots = page.locator(".jp-OutputArea-output img")
        assert plots.count() >= 3, f"{plots.count()} plots drawn"
        for i in range(plots.count()):
            plots.nth(i).scroll_into_view_if_needed()
            img = _png(plots.nth(i).screenshot())
            assert img.std() > 5, f"plot {i} is blank"
        # --- "Fit it yourself": the sliders redraw, the button fits from them ---------------
        spring = page.locator(".widget-slider", has_text="spring").first
        spring.scroll_into_view_if_needed()
        info = page.locator(".widget-html", has_text="want").first
        before = info.inner_text()
        spring.locator(".noUi-handle").click()
        for _ in range(10):
            page.keyboard.press("ArrowLeft")  # 0.01 a step: spring 20 -> 19.9
        page.wait_for_function(
            "(b) => [...document.querySelectorAll('.widget-html')].some(e =>"
            " e.innerText.includes('want') && e.innerText !== b)",
            arg=before,
            timeout=30_000,
        )
        assert _readout(spring) == pytest.approx(19.9)
        page.get_by_role("button", name="fit from here").click()
        page.wait_for_function(
            "() => [...document.querySelectorAll('.widget-html pre')].some(e =>"
            " e.innerText.includes('params:'))",
            timeout=120_000,
        )
        # The table stays: the sliders' echoes redraw the curve, not the fit's report.
        page.wait_for_timeout(1500)
        table = page.locator(".widget-html pre").first
        table.scroll_into_view_if_needed()
        page.screenshot(path=str(shots / "06_fit_from_here.png"))
        text = table.inner_text()
        print(f"\nfit from here:\n{text}\n{shots}")
        assert text.startswith("target jelly:"), text
        assert _readout(spring) != pytest.approx(19.9, abs=0.05), "the fit did not move the slider"
