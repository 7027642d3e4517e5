"""JupyterLab + Debian's chromium for the browser test and its benchmark.

Owned by the tutorials work. `jupyter_lab` starts a JupyterLab server on 127.0.0.1 with a
token over a copy of some notebooks (the browser saves; the originals stay untouched) and
stops it by its process id. `run_all` opens a notebook and runs every cell. `measure_pool`
measures the live pool of tutorial 08 *at the page*: it listens to the frame's ``<img>``,
draws every decoded frame into a canvas, finds the purple player in it, and reports the
frames per second the page shows and the time from a key press to the first frame in which
the player has visibly moved.
"""

from __future__ import annotations

import contextlib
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


class LabError(RuntimeError):
    """JupyterLab or chromium could not be started."""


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


@contextlib.contextmanager
def jupyter_lab(tmp: Path, notebooks, smoke: bool = True, env_extra: dict | None = None):
    """A JupyterLab server on 127.0.0.1 over copies of ``notebooks``; yields (url, token)."""
    if not Path(CHROMIUM).exists():
        raise LabError(
            f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)"
        )
    work = tmp / "notebooks"
    work.mkdir()
    for nb in notebooks:
        if not Path(nb).exists():
            raise LabError(f"{nb} is missing")
        shutil.copy(nb, work / Path(nb).name)
    home = tmp / "jupyter"
    settings = home / "settings"
    for rel, value in LAB_SETTINGS.items():
        p = settings / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(value))
    env = dict(os.environ)
    env.update(
        JAXWATER_SMOKE="1" if smoke else "0",
        JAXWATER_PYVISTA_BACKEND="trame",  # the users' backend: vtk.js draws a canvas
        JUPYTER_CONFIG_DIR=str(home / "config"),
        JUPYTER_RUNTIME_DIR=str(home / "runtime"),
        JUPYTERLAB_SETTINGS_DIR=str(settings),
        JUPYTERLAB_WORKSPACES_DIR=str(home / "workspaces"),
        IPYTHONDIR=str(home / "ipython"),
    )
    env.update(env_extra or {})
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
    log_path = tmp / "server.log"
    log = open(log_path, "w")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while True:
            if proc.poll() is not None:
                raise LabError(f"JupyterLab exited: {log_path.read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise LabError("JupyterLab did not answer within 90 s") from None
                time.sleep(0.3)
        yield url, token
    finally:
        _stop(proc)
        log.close()


@contextlib.contextmanager
def chromium(pw, profile: Path, width: int = 1280, height: int = 1000):
    """Debian's chromium (headless, a fresh profile) through Playwright; yields a context."""
    ctx = pw.chromium.launch_persistent_context(
        str(profile),
        executable_path=CHROMIUM,
        args=CHROMIUM_ARGS,
        headless=True,
        viewport={"width": width, "height": height},
    )
    try:
        yield ctx
    finally:
        ctx.close()


KERNEL_IDLE = """() => { const k = window.jupyterapp?.shell?.currentWidget?.sessionContext
                         ?.session?.kernel;
                         return k && k.connectionStatus === 'connected' && k.status === 'idle'; }"""
# From the notebook's model, not its DOM: a cell whose input is collapsed, or one that Lab's
# windowing has not drawn, shows no "[n]" prompt although it ran.
ALL_RAN = """() => { const nb = window.jupyterapp.shell.currentWidget;
                     const k = nb.sessionContext.session?.kernel;
                     const cells = [...nb.content.model.cells].filter(c => c.type === 'code');
                     return cells.length > 0 && k.status === 'idle'
                            && cells.every(c => c.executionCount !== null); }"""


def open_notebook(page, url: str, token: str, name: str) -> None:
    """Open notebook ``name`` in Lab and wait for its kernel to be idle."""
    page.goto(f"{url}/lab/tree/{name}?token={token}")
    page.wait_for_function(
        "() => window.jupyterapp?.shell?.currentWidget?.sessionContext", timeout=90_000
    )
    page.wait_for_function(KERNEL_IDLE, timeout=90_000)


def run_all(page, timeout_ms: int = 150_000) -> None:
    """Run every cell of the open notebook and wait until all have run."""
    page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
    page.wait_for_function(ALL_RAN, timeout=timeout_ms)


# In the page: every decoded frame of the pool's <img> is drawn into a canvas and the purple
# player's centroid found in it (drawn at half size); key presses are time-stamped where the
# browser dispatches them. Times are performance.now() in milliseconds.
PROBE_JS = """(sel) => {
  const img = document.querySelector(sel);
  if (!img) { return false; }
  if (window.__pool) { return true; }
  const rec = window.__pool = { frames: [], keys: [] };
  const cv = document.createElement('canvas');
  const cx = cv.getContext('2d', { willReadFrequently: true });
  img.addEventListener('load', () => {
    const t = performance.now();
    const w = img.naturalWidth, h = img.naturalHeight;
    if (!w || !h) { return; }
    // drawn at half size: a quarter of the pixels to read back, the same centroid
    const cw = w >> 1, ch = h >> 1;
    if (cv.width !== cw) { cv.width = cw; }
    if (cv.height !== ch) { cv.height = ch; }
    cx.drawImage(img, 0, 0, cw, ch);
    const d = cx.getImageData(0, 0, cw, ch).data;
    let n = 0, sx = 0, sy = 0;
    for (let y = 0; y < ch; y++) {
      for (let x = 0; x < cw; x++) {
        const i = 4 * (y * cw + x), r = d[i], g = d[i + 1], b = d[i + 2];
        if (b > r + 20 && r > g + 25 && r > 50) { n++; sx += 2 * x; sy += 2 * y; }
      }
    }
    rec.frames.push([t, n ? sx / n : NaN, n ? sy / n : NaN, n]);
  });
  document.addEventListener('keydown', (e) => {
    if (!e.repeat) { rec.keys.push([performance.now(), e.key]); }
  }, true);
  return true;
}"""


def install_probe(page, selector: str = ".renderview-wrapper img") -> None:
    """Start recording the pool's decoded frames and the key presses in the page."""
    ok = page.evaluate(PROBE_JS, selector)
    if not ok:
        raise AssertionError(f"no {selector} in the page to measure")


def _frames(page) -> np.ndarray:
    f = page.evaluate("() => window.__pool.frames")
    return np.array(f, dtype=float).reshape(-1, 4)


def page_fps(page, seconds: float = 3.0) -> dict:
    """Frames per second that the page decodes, over ``seconds`` of running (no keys)."""
    n0 = len(page.evaluate("() => window.__pool.frames"))
    page.wait_for_timeout(int(seconds * 1000))
    f = _frames(page)[n0:]
    if len(f) < 2:
        return {"fps": 0.0, "frames": len(f), "interval_median_ms": float("nan")}
    dt = np.diff(f[:, 0])
    return {
        "fps": (len(f) - 1) / ((f[-1, 0] - f[0, 0]) / 1000.0),
        "frames": len(f),
        "interval_median_ms": float(np.median(dt)),
        "interval_p90_ms": float(np.percentile(dt, 90)),
    }


def key_latencies(page, presses: int = 8, hold_ms: int = 350, threshold_px: float = 2.0):
    """Milliseconds from each key press to the first decoded frame in which the player has
    moved sideways on screen by more than ``threshold_px`` (alternating D and A, so it stays
    in place). A press whose motion is not seen within the hold gives NaN."""
    out = []
    for i in range(presses):
        key, sign = ("d", 1.0) if i % 2 == 0 else ("a", -1.0)
        page.wait_for_timeout(450)  # at rest: the player stops, frames keep coming
        nk = len(page.evaluate("() => window.__pool.keys"))
        page.keyboard.down(key)
        page.wait_for_timeout(hold_ms)
        page.keyboard.up(key)
        keys = page.evaluate("() => window.__pool.keys")[nk:]
        f = _frames(page)
        if not keys:
            out.append(float("nan"))
            continue
        t_key = keys[0][0]
        before = f[(f[:, 0] < t_key) & (f[:, 3] > 3)]
        after = f[(f[:, 0] >= t_key) & (f[:, 3] > 3)]
        if len(before) == 0 or len(after) == 0:
            out.append(float("nan"))
            continue
        x0 = before[-1, 1]
        moved = np.nonzero(sign * (after[:, 1] - x0) > threshold_px)[0]
        out.append(float(after[moved[0], 0] - t_key) if len(moved) else float("nan"))
    return np.array(out)
