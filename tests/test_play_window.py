"""`jaxwater play` in a real window under Xvfb: keys via xdotool move the player, a mouse press
deforms the water, ] and = change spring and damping live, F12 writes a PNG, Esc exits 0.

Owned by the play helper. One Xvfb server per module on a display number Xvfb picks itself
(-displayfd), one play session driven through the whole script (the compile happens once).
"""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from jaxwater.play._app import camera_for
from jaxwater.play._xvfb import xvfb as private_xvfb

pytestmark = pytest.mark.display

W, H = 640, 360


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} is not installed (apt-get install xvfb xdotool; see .ci/sysdeps.sh)")
    return path


@pytest.fixture(scope="module")
def xvfb():
    """A private Xvfb server on a display number it picks itself; yields DISPLAY (":N")."""
    _need("Xvfb")
    _need("xdotool")
    with private_xvfb(1280, 720) as display:
        yield display


@pytest.fixture(scope="module", autouse=True)
def _compile_cache(tmp_path_factory):
    # One compile cache per test session, shared with test_play_headless.py: the scene step
    # compiles once for all play processes.
    os.environ["JAXWATER_CACHE"] = str(tmp_path_factory.getbasetemp() / "play-jax-cache")
    yield
    os.environ.pop("JAXWATER_CACHE", None)


def _env(display: str | None) -> dict:
    env = dict(os.environ)
    env.pop("DISPLAY", None)
    if display is not None:
        env["DISPLAY"] = display
    return env


def _xdo(display: str, *args: str) -> str:
    out = subprocess.run(
        ["xdotool", *args], env=_env(display), capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 0, f"xdotool {args}: {out.stderr}"
    return out.stdout


def _play(*args: str, display: str | None, **kw) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "jaxwater.cli", "play", *args]
    return subprocess.Popen(
        cmd, env=_env(display), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw
    )


def _wait_line(proc: subprocess.Popen, needle: str, timeout: float) -> list[str]:
    lines, t_end = [], time.monotonic() + timeout
    while time.monotonic() < t_end:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line)
            if needle in line:
                return lines
        elif proc.poll() is not None:
            break
    proc.kill()
    pytest.fail(f"play never printed {needle!r}; output so far:\n{''.join(lines)}")


def _wait_for(pred, timeout: float, what: str) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}")


def _state(path: Path) -> dict:
    return json.loads(path.read_text())


def test_window_keys_mouse_screenshot_and_escape(xvfb, tmp_path):
    state_file = tmp_path / "state.json"
    shots = tmp_path / "shots"
    proc = _play(
        "--size",
        f"{W}x{H}",
        "--state-file",
        str(state_file),
        "--shots",
        str(shots),
        "--no-vsync",
        display=xvfb,
        cwd=tmp_path,
    )
    shot_count = lambda: len(_state(state_file)["screenshots"]) if state_file.exists() else 0

    def f12(n: int) -> dict:
        _xdo(xvfb, "key", "F12")
        _wait_for(lambda: shot_count() >= n, 30, f"screenshot {n} (F12)")
        return _state(state_file)

    try:
        _wait_line(proc, "(ready)", timeout=120)
        wid = _xdo(xvfb, "search", "--sync", "--name", "jaxwater play").split()[0]
        # No window manager: keys go to the focused window, or to the one under the pointer.
        _xdo(xvfb, "mousemove", "--window", wid, "5", "5")
        _xdo(xvfb, "windowfocus", "--sync", wid)
        s0 = f12(1)  # the loop is running and takes keys

        # Hold D for 0.6 s: the player moves right on the screen.
        _xdo(xvfb, "keydown", "d")
        time.sleep(0.6)
        _xdo(xvfb, "keyup", "d")
        time.sleep(0.2)
        s1 = f12(2)
        moved = np.subtract(s1["player"]["position"], s0["player"]["position"])[[0, 2]]
        # Right on the screen is the camera's x axis on the water plane. 0.6 s at speed 10 is
        # up to 6 units (event timing under load is loose: ask for > 1).
        r = camera_for("three_quarter", W, H)["view"][0, [0, 2]]
        r = r / np.linalg.norm(r)
        assert moved @ r > 1.0, (s0["player"], s1["player"])
        assert abs(moved @ [-r[1], r[0]]) < 0.3 * (moved @ r), (s0["player"], s1["player"])
        shot = Path(s1["screenshots"][1])
        assert shot.parent == shots and shot.name == "play_0002.png"
        img = np.asarray(Image.open(shot))
        assert img.shape == (H, W, 3)
        assert img.std() > 10  # a picture, not a blank frame
        assert not list(shots.glob(".*"))  # atomic: no temporary left behind

        # Press and hold the mouse on open water at (3, 0, 5): the surface under it goes down.
        target = np.array([3.0, 0.0, 5.0])
        clip = camera_for("three_quarter", W, H)["view_proj"] @ np.r_[target, 1.0]
        px = (clip[0] / clip[3] + 1) / 2 * W - 0.5
        py = (1 - clip[1] / clip[3]) / 2 * H - 0.5
        _xdo(xvfb, "mousemove", "--window", wid, str(round(px)), str(round(py)))
        _xdo(xvfb, "mousedown", "1")
        time.sleep(0.6)
        s2 = f12(3)
        _xdo(xvfb, "mouseup", "1")
        assert s2["clicks"] == 1 and s2["click_point"] is not None
        np.testing.assert_allclose(np.take(s2["click_point"], [0, 2]), [3.0, 5.0], atol=0.1)
        # The scene's click pushes at 0.1 above the surface (the paper's MeshDeformerInput):
        # 40 N for 0.6 s moves the water there by about 1 unit; bodies are far from here.
        assert s2["click_push"] > 0.3, s2

        # Live parameters: ] ] raises spring by 2 x 2, = raises damping by 0.5; space drops.
        _xdo(xvfb, "key", "bracketright", "bracketright", "equal", "space")
        time.sleep(0.4)
        s3 = f12(4)
        assert s3["drops"] == 1 and s3["bodies"]["active"] == 3
        # R: the pool back to its start (2 bodies, the player home); the live values stay.
        _xdo(xvfb, "key", "r")
        time.sleep(0.3)
        _xdo(xvfb, "key", "Escape")
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
    final = _state(state_file)
    assert final["spring"] == pytest.approx(24.0)
    assert final["damping"] == pytest.approx(5.5)
    assert final["resets"] == 1 and final["bodies"]["active"] == 2
    home = np.subtract(final["player"]["position"], final["player"]["start"])
    assert np.linalg.norm(home[[0, 2]]) < 0.5, final["player"]
    assert final["frames"] > 10 and final["steps"] > 25
    # the loop's CPU per frame (what bench_play reports): drawing a frame takes some
    assert 1.0 < final["cpu_ms_per_frame"] < 5000.0, final["cpu_ms_per_frame"]
    # One compilation for the whole session: different step counts per frame and the live
    # spring/damping changes reused it (the counter runs only while JAX traces).
    assert len({n for n in final["recent_steps"] if n}) >= 2, final["recent_steps"]
    assert final["physics_traces"] == 1
    assert final["click_point"] is None  # released
    assert len(list(shots.glob("play_*.png"))) == 4


def test_no_display_names_headless_mode(tmp_path):
    proc = _play("--size", "320x240", display=None, cwd=tmp_path)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 3, out
    assert "no display" in out and "--frames N --out DIR" in out


def test_bad_display_names_headless_mode(tmp_path):
    proc = _play(display=":987654", cwd=tmp_path)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 3, out
    assert "cannot connect" in out and "--frames N --out DIR" in out


@pytest.mark.parametrize(
    "args, needle",
    [
        # (every check has a unit test in test_play_core.py; these two run the real command)
        (["--preset", "ocean"], "unknown --preset 'ocean'; choose one of: paper-pool"),
        (["--spring", "0"], "--spring must be in [0.5, 1000]"),
    ],
)
def test_bad_input_fails_before_any_window(xvfb, tmp_path, args, needle):
    # A display is there: the error must come from validation, before a window opens.
    t0 = time.monotonic()
    proc = _play(*args, display=xvfb, cwd=tmp_path)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    assert needle in out
    assert "compiling" not in out  # nothing was started
    assert time.monotonic() - t0 < 30
