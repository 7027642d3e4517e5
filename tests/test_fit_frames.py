"""Fitting a look given as frames: clips rendered from hidden parameters come back.

The clips are made the way a user makes them (`jaxwater.fit._frames.save_look` /
`render_look`: `jaxwater.scene.advance` and the real renderer), the fit rolls its
candidates out through `jaxwater.scene.step` and renders them again; it never sees the
parameters. Small frames (160 x 90) and short clips (2 s at 5 fps) keep this file fast;
the rendered clips are shared by module fixtures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from jaxwater.fit import _cli, _fit_frames, _frames, load_target, target_from_dict
from jaxwater.render import Camera, save_gif, save_mp4, save_png

pytestmark = pytest.mark.gl

SIZE = (160, 90)
CAM = Camera(eye=(0.0, 5.0, -8.0), target=(0.0, -0.5, 0.0), fov_y=35.0)
CAM_TOML = {"eye": [0.0, 5.0, -8.0], "target": [0.0, -0.5, 0.0], "fov": 35.0}
BOX = {"spring": [5.0, 100.0], "damping": [0.5, 30.0]}
FPS, SECONDS = 5.0, 2.0
LATE = 3  # frames the damaged clip starts late
PICTURE_S = 12.0  # the picture's moment (see the fixture `picture`)


def _raw(frames, **target):
    return {
        "test": {"kind": "pool", "mass": 2.0},
        "target": {"frames": Path(frames).name, "camera": CAM_TOML, **target},
        "free": dict(BOX),
    }


def _target(frames, raw=None, **target):
    """The target of a look TOML beside ``frames`` (a clip is read from the TOML's folder)."""
    raw = _raw(frames, **target) if raw is None else raw
    return target_from_dict(raw, path=Path(frames).parent / "look.toml")


def _close(got, want, rel):
    return abs(got - want) <= rel * want


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    from jaxwater.fit import enable_compilation_cache

    enable_compilation_cache()
    return tmp_path_factory.mktemp("looks")


@pytest.fixture(scope="module")
def cli_look(folder):
    """A look saved as a TOML + exact frames (a folder of PNGs) of spring 10, damping 1.5,
    fitted by `jaxwater fit`."""
    toml = _frames.save_look(
        folder,
        10.0,
        1.5,
        name="soft",
        seconds=SECONDS,
        fps=FPS,
        camera=CAM,
        size=SIZE,
        clip="png",
    )
    parser = argparse.ArgumentParser()
    _cli.register(parser)  # the `jaxwater fit` command's own arguments
    rc = _cli.main(parser.parse_args([str(toml), "--quiet", "--no-cache"]))
    return toml, rc


def test_cli_fit_of_a_saved_look_writes_result_montage_and_ssim_plot(cli_look):
    toml, rc = cli_look
    assert rc == 0
    res = json.loads(toml.with_suffix(".json").read_text())
    assert res["kind"] == "frames" and res["success"]
    assert _close(res["params"]["spring"], 10.0, 0.05), res["params"]
    assert _close(res["params"]["damping"], 1.5, 0.05), res["params"]
    assert res["mean_ssim"] > 0.99
    assert res["identified"] == {"spring": True, "damping": True}
    lo, hi = res["ranges"]["spring"]
    assert lo <= res["params"]["spring"] <= hi
    assert res["evaluations"] > 0 and res["renders"] > 0
    from PIL import Image

    with Image.open(toml.with_name("soft.montage.png")) as m:
        assert m.size[0] > 2 * SIZE[0] and m.size[1] > 2 * SIZE[1]  # 2 rows of frames
    with Image.open(toml.with_name("soft.ssim.png")) as s:
        assert s.size[0] > 100


@pytest.fixture(scope="module")
def damaged(folder):
    """Spring 50, damping 10: MP4 (imageio-ffmpeg's default quality 5) of frames 10 % darker
    with noise (sigma 4 of 255), starting LATE frames late."""
    frames = _frames.render_look(
        50.0, 10.0, seconds=SECONDS + LATE / FPS, fps=FPS, camera=CAM, size=SIZE
    )
    rng = np.random.default_rng(0)
    bad = frames[LATE:].astype(float) * 0.9 + rng.normal(0.0, 4.0, frames[LATE:].shape)
    path = save_mp4(folder / "damaged.mp4", list(np.clip(bad, 0, 255).astype(np.uint8)), FPS, 5)
    tg = _target(path, fps=FPS, max_late=4)
    return tg, _fit_frames.fit_frames(tg, progress=False)


def test_mp4_noise_darker_and_late_clip_recovers_within_10_percent(damaged):
    _, r = damaged
    assert r.late == LATE
    assert _close(r.params["spring"], 50.0, 0.10), r.params
    assert _close(r.params["damping"], 10.0, 0.10), r.params
    assert r.identified == {"spring": True, "damping": True}


def test_a_failed_fit_never_overwrites_a_result(damaged, tmp_path):
    _, r = damaged
    out = tmp_path / "look.json"
    assert _fit_frames.save_frame_result(r, out) == out
    before = out.read_text()
    failed = dataclasses.replace(r, success=False)
    written = _fit_frames.save_frame_result(failed, out)
    assert written.name == "look.failed.json" and out.read_text() == before


@pytest.fixture(scope="module")
def picture(folder):
    """One PNG of the resting dent of spring 30, damping 5, after 12 s.

    Not 6 s: then the heavily damped corner of the box (damping ~28, an overdamped dent that
    creeps to its depth at ~spring / damping per second) is not at rest yet, a softer spring
    there makes the same dent at that moment, and which of the two valleys the search ends in
    was decided by rounding: spring 29.3, damping unidentified with AVX-512 and AVX2, but
    27.7 with damping "identified" at 27.7 with SSE4_2. At 12 s every damping of the box down
    to ~1.4 has settled, as the test's premise needs: 30.9 (AVX-512, AVX2), 30.4 (SSE4_2)."""
    f = _frames.render_look(30.0, 5.0, seconds=PICTURE_S, picture=True, camera=CAM, size=SIZE)
    return save_png(folder / "dent.png", f[0])


def test_picture_pins_spring_and_reports_damping_unidentified(picture):
    tg = _target(picture, time=PICTURE_S)
    assert tg.picture
    r = _fit_frames.fit_frames(tg, progress=False)
    assert _close(r.params["spring"], 30.0, 0.05), r.params
    assert r.identified["spring"] and not r.identified["damping"]
    lo, hi = r.ranges["damping"]
    assert lo < 5.0 and hi == pytest.approx(BOX["damping"][1])  # flat up to the bound
    assert "UNIDENTIFIED" in r.table()
    assert r.to_json()["identified"]["damping"] is False


# ---- bad input: each error names its key --------------------------------------------------
def test_wrong_size(picture):
    with pytest.raises(ValueError, match=r"\[target\] frames.*160 x 90.*size is 320 x 180"):
        _target(picture, time=PICTURE_S, size=[320, 180])
    small = picture.with_name("tiny.png")
    save_png(small, np.zeros((20, 30, 3), np.uint8))
    with pytest.raises(ValueError, match=r"\[target\] frames.*30 x 20 pixels"):
        _target(small, time=PICTURE_S)


def test_too_few_frames(tmp_path):
    two = [np.full((90, 160, 3), v, np.uint8) for v in (0, 200)]  # (a GIF merges equal frames)
    gif = save_gif(tmp_path / "two.gif", two, fps=5)
    with pytest.raises(ValueError, match=r"\[target\] frames.*at least 3 frames; got 2"):
        _target(gif, fps=FPS)


def test_unreadable_and_missing_files(tmp_path):
    bad = tmp_path / "clip.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(ValueError, match=r"\[target\] frames.*cannot read clip.mp4"):
        _target(bad, fps=FPS)
    with pytest.raises(FileNotFoundError, match=r"\[target\] frames"):
        _target(tmp_path / "none.mp4", fps=FPS)


def test_a_camera_that_sees_no_water(picture):
    away = {"eye": [0.0, 5.0, -8.0], "target": [0.0, 5.0, -20.0], "fov": 30.0}
    raw = _raw(picture, time=PICTURE_S)
    raw["target"]["camera"] = away
    with pytest.raises(ValueError, match=r"\[target\] camera.*sees no water"):
        _target(picture, raw)


def test_bad_timing_keys_name_the_key(cli_look, picture):
    d = cli_look[0].with_name("soft")  # the saved look's folder of PNGs
    with pytest.raises(ValueError, match=r"\[target\] fps.*50 divided by a whole number"):
        _target(d, fps=7)
    with pytest.raises(ValueError, match=r"\[target\].*a clip needs fps"):
        _target(d)
    with pytest.raises(ValueError, match=r"\[target\] fps.*a picture"):
        _target(picture, fps=5)
    toml = d.parent / "bad_key.toml"
    toml.write_text(
        f'[test]\nkind = "pool"\nmass = 2.0\n[target]\nframes = "{d.name}"\nfps = 5\nspeed = 3\n'
        "[free]\nspring = [5, 100]\n"
    )
    with pytest.raises(ValueError, match=r"bad_key.toml: \[target\] speed \(line 7\): unknown key"):
        load_target(toml)


def test_a_player_path_is_part_of_the_scene_script(folder):
    """[test] move: the fit's renders of the true parameters are the saved clip's frames."""
    move = (((0.0, 1.0), 0.4), ((0.0, 0.0), 0.8))
    toml = _frames.save_look(
        folder,
        20.0,
        5.0,
        name="pushed",
        seconds=1.2,
        fps=FPS,
        camera=CAM,
        size=SIZE,
        clip="png",
        move=move,
    )
    tg = load_target(toml)
    assert tg.move == move
    look = _frames.LookRenderer(tg)
    frames, _ = look.render(np.array([[20.0, 5.0, 1.0]]))
    look.close()
    assert _fit_frames.look_distance(tg.frames, frames[0], tg.max_late) == (0.0, 0)
    still = dataclasses.replace(tg, move=())  # the same clip without the player's path
    look = _frames.LookRenderer(still)
    frames, _ = look.render(np.array([[20.0, 5.0, 1.0]]))
    look.close()
    assert _fit_frames.look_distance(tg.frames, frames[0], tg.max_late)[0] > 1e-3
