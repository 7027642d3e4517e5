"""Browser test of tutorial 08: JupyterLab on 127.0.0.1 with a token, Debian's chromium driven by
Playwright (the system browser: nothing is downloaded), run all cells, then use the pool like
a person: keys move the player and change the frame, a slider changes a parameter (and an
out-of-range one is refused with a message), the pyvista view draws a canvas.

Owned by the tutorials work (issue 6). Screenshots go to the test's tmp dir. The server is
started with ``--allow-root`` when running as root and stopped by its process id.
"""

from __future__ import annotations

import io
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "tutorials" / "08_interactive_pool.ipynb"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
# Lab settings for a clean, unattended session: no news/update toasts, start the kernel the
# notebook names without asking.
LAB_SETTINGS = {
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {
        "fetchNews": "false",
        "checkForUpdates": False,
    },
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"autoStartDefaultKernel": True},
}

pytestmark = [pytest.mark.browser, pytest.mark.gl]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """Stop the server by its process id: SIGTERM (it shuts its kernels down), then SIGKILL."""
    if proc.poll() is not None:
        return
    os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server on 127.0.0.1 serving a copy of notebook 08; yields (url, token)."""
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)")
    if not NOTEBOOK.exists():
        pytest.fail(f"{NOTEBOOK} is missing")
    work = tmp_path / "notebooks"
    work.mkdir()
    shutil.copy(NOTEBOOK, work / NOTEBOOK.name)  # the browser saves; never touch the original
    home = tmp_path / "jupyter"
    settings = home / "settings"
    for rel, value in LAB_SETTINGS.items():
        p = settings / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(value))
    env = dict(os.environ)
    env.update(
        JAXWATER_SMOKE="1",
        JAXWATER_PYVISTA_BACKEND="trame",  # the users' backend: vtk.js draws a canvas
        JUPYTER_CONFIG_DIR=str(home / "config"),
        JUPYTER_RUNTIME_DIR=str(home / "runtime"),
        JUPYTERLAB_SETTINGS_DIR=str(settings),
        JUPYTERLAB_WORKSPACES_DIR=str(home / "workspaces"),
        IPYTHONDIR=str(home / "ipython"),
    )
    env.pop("DISPLAY", None)
    port = _free_port()
    token = secrets.token_hex(16)
    cmd = [
        sys.executable,
        "-m",
        "jupyterlab",
        "--no-browser",
        "--ip=127.0.0.1",
        f"--port={port}",
        f"--IdentityProvider.token={token}",
        f"--ServerApp.root_dir={work}",
        "--expose-app-in-browser",  # window.jupyterapp: run commands, read kernel status
    ]
    if os.geteuid() == 0:
        cmd.append("--allow-root")
    log = open(tmp_path / "server.log", "w")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while True:
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited: {(tmp_path / 'server.log').read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail("JupyterLab did not answer within 90 s")
                time.sleep(0.3)
        yield url, token
    finally:
        _stop(proc)
        log.close()
    assert proc.returncode is not None


def _status(page) -> dict:
    el = page.locator(".jaxwater-pool-status").first
    return {
        k: float(el.get_attribute(f"data-{k}")) for k in ("x", "z", "spring", "damping", "frames")
    }


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=float)


def test_pool_notebook_in_jupyterlab(lab, tmp_path):
    from playwright.sync_api import sync_playwright

    url, token = lab
    shots = tmp_path / "screenshots"
    shots.mkdir()
    t0 = time.monotonic()
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path / "chromium-profile"),  # a fresh user-data-dir
            executable_path=CHROMIUM,
            args=CHROMIUM_ARGS,
            headless=True,
            viewport={"width": 1280, "height": 1000},
        )
        try:
            page = ctx.new_page()
            page.goto(f"{url}/lab/tree/{NOTEBOOK.name}?token={token}")
            page.wait_for_function(
                "() => window.jupyterapp?.shell?.currentWidget?.sessionContext", timeout=90_000
            )
            page.wait_for_function(
                """() => { const k = window.jupyterapp.shell.currentWidget.sessionContext
                           .session?.kernel;
                           return k && k.connectionStatus === 'connected' && k.status === 'idle'; }""",
                timeout=90_000,
            )
            page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
            page.wait_for_function(
                """() => { const ps = [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')];
                           const k = window.jupyterapp.shell.currentWidget.sessionContext
                           .session?.kernel;
                           return ps.length > 0 && k.status === 'idle'
                                  && ps.every(p => /\\[\\d+\\]/.test(p.textContent)); }""",
                timeout=150_000,
            )
            ran = time.monotonic() - t0
            page.screenshot(path=str(shots / "01_ran_all.png"), full_page=True)
            errors = page.locator("[data-mime-type='application/vnd.jupyter.error']")
            assert errors.count() == 0, errors.first.inner_text()[:2000]

            # --- the pool: frames arrive ---------------------------------------------------
            frame = page.locator(".renderview-wrapper img").first
            frame.scroll_into_view_if_needed()
            page.wait_for_function(
                "() => +document.querySelector('.jaxwater-pool-status')?.dataset.frames > 2",
                timeout=60_000,
            )
            box = frame.bounding_box()
            assert box and box["width"] > 100 and box["height"] > 50
            # Start from the pool's initial state (the cells above moved the player).
            page.get_by_role("button", name="reset").click()
            page.wait_for_function(
                "() => document.querySelector('.jaxwater-pool-status')?.parentElement"
                ".innerText.includes('reset')",
                timeout=20_000,
            )
            # Focus the frame with a click on its top edge (sky/floor side, away from water).
            frame.click(position={"x": 5, "y": 5})
            page.wait_for_timeout(500)
            before = _status(page)
            assert abs(before["x"]) < 0.5 and before["z"] == pytest.approx(-6.0, abs=0.5)
            img_before = _png(frame.screenshot())
            # --- keys move the player ------------------------------------------------------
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
            # --- a click on the water pushes it there ----------------------------------------
            frame.click(position={"x": box["width"] / 2, "y": box["height"] * 0.62})
            page.wait_for_function(
                "() => document.querySelector('.jaxwater-pool-status').parentElement"
                ".innerText.includes('push at x=')",
                timeout=20_000,
            )

            # --- a slider changes a parameter at once ----------------------------------------
            spring = page.locator(".widget-slider", has_text="spring").first
            assert spring.is_visible()
            handle = spring.locator(".noUi-handle")
            handle.click()
            for _ in range(4):
                page.keyboard.press("ArrowRight")
            # wait for all four steps to reach the kernel (under load they arrive one by one:
            # a wait for the first of them once saw 21.5 of the 22.0), then check the value
            page.wait_for_function(
                f"() => +document.querySelector('.jaxwater-pool-status').dataset.spring"
                f" > {before['spring'] + 1.99}",
                timeout=20_000,
            )
            assert _status(page)["spring"] == pytest.approx(before["spring"] + 2.0)
            # --- an out-of-range value is refused with a message, the state stays ------------
            damping = page.locator(".widget-slider", has_text="damping").first
            damping.locator(".noUi-handle").click()
            page.keyboard.press("End")  # 60 per second: damping * dt = 1.2 >= 1
            page.wait_for_function(
                "() => document.body.innerText.includes('refused')", timeout=20_000
            )
            assert _status(page)["damping"] == pytest.approx(before["damping"])
            page.screenshot(path=str(shots / "03_refused.png"))

            # --- the pyvista view draws a canvas ----------------------------------------------
            iframe = page.locator("iframe[src*='index.html']").first
            iframe.scroll_into_view_if_needed()
            canvas = page.frame_locator("iframe[src*='index.html']").locator("canvas").first
            canvas.wait_for(state="visible", timeout=60_000)
            cbox = canvas.bounding_box()
            assert cbox and cbox["width"] > 100 and cbox["height"] > 100
            page.wait_for_timeout(1500)
            view = _png(iframe.screenshot())
            assert view.std() > 10, "the pyvista view is blank"
            page.screenshot(path=str(shots / "04_pyvista.png"))
            print(f"ran all cells in {ran:.0f} s; whole test {time.monotonic() - t0:.0f} s")
        finally:
            ctx.close()
