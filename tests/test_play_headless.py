"""Headless `jaxwater play --frames N --out DIR --keys ...`: a key script drives the same game
(the paper's scene, the renderer) into an EGL framebuffer and records PNG frames plus a state
dump. Owned by the play helper.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from jaxwater.play._app import camera_for

pytestmark = pytest.mark.gl


def screen_right(camera: str, w: int, h: int) -> np.ndarray:
    """The unit (x, z) direction that points right on the screen, from the view matrix."""
    r = camera_for(camera, w, h)["view"][0, :3]  # the camera's x axis in world space
    return np.array([r[0], r[2]]) / np.hypot(r[0], r[2])


def pixel_of(camera: str, w: int, h: int, point) -> tuple[float, float]:
    """The (column, row) pixel a world point falls on."""
    clip = camera_for(camera, w, h)["view_proj"] @ np.r_[np.asarray(point, float), 1.0]
    return (clip[0] / clip[3] + 1) / 2 * w - 0.5, (1 - clip[1] / clip[3]) / 2 * h - 0.5


def play_env(tmp_path_factory) -> dict:
    """The environment for a `jaxwater play` subprocess: one compile cache per test session
    (shared with test_play_window.py), so the scene step compiles once, not per process."""
    cache = tmp_path_factory.getbasetemp() / "play-jax-cache"
    return dict(os.environ, JAXWATER_CACHE=str(cache))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec")
    # 6 frames still, 10 frames holding D, a screenshot, 8 frames pressing open water at
    # (3, 0, 5), away from the bodies.
    px, py = pixel_of("three_quarter", 320, 240, [3.0, 0.0, 5.0])
    keys = f"_:6,d:10,f12,click@{px:.2f}/{py:.2f}:8"
    cmd = [sys.executable, "-m", "jaxwater.cli", "play", "--frames", "25", "--out", str(out)]
    cmd += ["--size", "320x240", "--keys", keys, "--fps", "25", "--shots", str(out / "shots")]
    cmd += ["--state-file", str(out / "dump.json")]
    run = subprocess.run(
        cmd, env=play_env(tmp_path_factory), capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "25 frames in" in run.stdout
    return out, json.loads((out / "state.json").read_text())


def test_frames_and_state_are_written(recording):
    out, d = recording
    frames = sorted(out.glob("frame_*.png"))
    assert [f.name for f in frames] == [f"frame_{i:04d}.png" for i in range(25)]
    img = np.asarray(Image.open(frames[0]))
    assert img.shape == (240, 320, 3) and img.std() > 10
    state = json.loads((out / "state.json").read_text())
    assert state == json.loads((out / "dump.json").read_text()) == d
    # 25 frames at 25 fps of play time: 50 physics steps of 0.02 s, two per frame
    assert state["steps"] == 50 and state["frames"] == 25
    assert state["t"] == pytest.approx(1.0, abs=1e-5)
    assert [s.name for s in (out / "shots").glob("*.png")] == ["play_0001.png"]
    assert not list(out.glob(".*"))  # atomic writes leave no temporaries


def test_player_moves_only_while_d_is_held(recording):
    _, d = recording
    track = np.asarray(d["player_track"])  # (frames, 4): t, x, y, z
    xz = track[:, [1, 3]]
    assert np.abs(xz[:6] - xz[0]).max() < 0.05  # idle: only the waves' slow drift
    # D moves the player to the right of the screen: the camera's right on the water plane.
    right = screen_right("three_quarter", 320, 240)
    along = (xz - xz[5]) @ right
    assert along[15] > 1.0  # 10 frames = 0.4 s at up to 10 units/s
    assert np.all(np.diff(along[6:16]) > 0)
    across = (xz[15] - xz[5]) @ np.array([-right[1], right[0]])
    assert abs(across) < 0.25 * along[15]


def test_click_presses_the_water_and_the_picture_changes(recording):
    out, d = recording
    assert d["clicks"] == 1
    np.testing.assert_allclose(
        np.take(d["click_point"], [0, 2]), [3.0, 5.0], atol=2e-3
    )  # pixel given to 0.01
    assert d["click_push"] > 0.3  # 8 frames (16 steps) of a 40 N push moved the water there
    a = np.asarray(Image.open(out / "frame_0016.png"), float)
    b = np.asarray(Image.open(out / "frame_0024.png"), float)
    assert np.abs(a - b).mean() > 0.5


def test_click_ray_lands_where_the_renderer_projects():
    # An independent check of the click ray: the renderer's own projection of water points
    # gives pixels; the ray through each pixel meets the water plane at the same point.
    from jaxwater.play import ray_plane, screen_ray
    from jaxwater.render import Renderer

    w, h = 320, 240
    with Renderer(w, h) as r:
        pts = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, -7.0], [-6.5, 0.0, 8.0]])
        px = r.project(pts, camera="three_quarter")
    vp = camera_for("three_quarter", w, h)["view_proj"]
    for p, (col, row) in zip(pts, px):
        o, d = screen_ray(vp, col, row, w, h)
        np.testing.assert_allclose(ray_plane(o, d), p, atol=1e-4)


def test_top_camera_w_moves_up_the_screen(tmp_path, tmp_path_factory):
    # Straight down (x right, z down the image): W must move the player towards -z.
    cmd = [sys.executable, "-m", "jaxwater.cli", "play", "--frames", "12", "--out", str(tmp_path)]
    cmd += ["--size", "240x160", "--camera", "top", "--keys", "_:2,w:10"]
    run = subprocess.run(
        cmd, env=play_env(tmp_path_factory), capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stdout + run.stderr
    track = np.asarray(json.loads((tmp_path / "state.json").read_text())["player_track"])
    dx, dz = track[-1, [1, 3]] - track[1, [1, 3]]
    assert dz < -1.0 and abs(dx) < 0.25 * abs(dz), (dx, dz)


def test_no_opengl_is_a_clear_error(tmp_path, tmp_path_factory):
    # An EGL loader that finds no driver (a vendor file that does not exist): a real failure
    # to get OpenGL, reported with the packages to install, exit status 3, nothing written.
    env = dict(play_env(tmp_path_factory), __EGL_VENDOR_LIBRARY_FILENAMES=str(tmp_path / "no.json"))
    env.pop("DISPLAY", None)
    out = tmp_path / "rec"
    cmd = [sys.executable, "-m", "jaxwater.cli", "play", "--frames", "3", "--out", str(out)]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 3, run.stdout + run.stderr
    assert "could not create a headless OpenGL context" in run.stderr
    assert "libegl1 libgl1-mesa-dri" in run.stderr
    assert not out.exists()


def test_render_scale_below_one_stretches_the_same_picture(tmp_path, tmp_path_factory):
    # --render-scale 0.5 draws a quarter of the pixels into the renderer's frame texture and
    # stretches it over the window: the same scene, softer, at the window's size.
    from skimage.metrics import structural_similarity

    frames = {}
    for scale in ("1", "0.5"):
        out = tmp_path / scale
        cmd = [sys.executable, "-m", "jaxwater.cli", "play", "--frames", "4", "--out", str(out)]
        cmd += ["--size", "320x240", "--keys", "_:4", "--render-scale", scale]
        run = subprocess.run(
            cmd, env=play_env(tmp_path_factory), capture_output=True, text=True, timeout=300
        )
        assert run.returncode == 0, run.stdout + run.stderr
        frames[scale] = np.asarray(Image.open(out / "frame_0003.png"))
        assert json.loads((out / "state.json").read_text())["render_scale"] == float(scale)
    full, half = frames["1"], frames["0.5"]
    assert half.shape == full.shape == (240, 320, 3)
    # the HUD (top left, full resolution in both) is left out of the comparison
    a, b = full[60:], half[60:]
    ssim = structural_similarity(a, b, channel_axis=-1)
    assert 0.6 < ssim < 0.999, ssim
    assert np.abs(a.astype(float) - b).mean() < 12.0
