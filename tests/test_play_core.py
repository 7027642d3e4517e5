"""Unit tests of the window-independent core of `jaxwater play` (clock, controls, key
scripts, click rays) and its argument checks. Owned by the play helper. No window, no GL.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from jaxwater.play import (
    FixedStepClock,
    parse_keys,
    ray_plane,
    register,
    screen_ray,
    validate,
)
from jaxwater.play._core import HeldKeys, clamp_param

# ----------------------------------------------------------------------------- the clock


@pytest.mark.parametrize("fps", [144.0, 60.0, 50.0, 30.0, 24.0, 17.0])
def test_clock_tracks_wall_time_at_any_frame_rate(fps):
    # 10 s of frames: the steps taken equal floor(10 / 0.02) whatever the frame rate, and no
    # frame takes more than ceil(dt_frame / dt) steps.
    clock = FixedStepClock(0.02, max_steps=8)
    frame_dt = 1.0 / fps
    per_frame = [clock.tick(frame_dt) for _ in range(int(round(10 * fps)))]
    assert sum(per_frame) in (499, 500)  # float rounding of the last frame only
    assert max(per_frame) <= math.ceil(frame_dt / 0.02)
    assert clock.dropped == 0.0
    if fps > 50:
        assert min(per_frame) == 0  # faster frames than physics: some frames take no step
    if fps < 50:
        assert min(per_frame) >= 1 and max(per_frame) >= 2  # slow frames: several per call


def test_clock_exact_multiples_and_alpha():
    clock = FixedStepClock(0.02)
    assert clock.tick(0.06) == 3  # despite 0.06 / 0.02 = 2.9999999999999996
    assert clock.tick(0.01) == 0
    assert clock.alpha == pytest.approx(0.5)
    assert clock.tick(0.01) == 1
    assert clock.alpha == pytest.approx(0.0, abs=1e-9)


def test_clock_drops_a_stall_instead_of_catching_up():
    clock = FixedStepClock(0.02, max_steps=8)
    assert clock.tick(2.0) == 8  # a 2 s compile stall: 8 steps, the rest dropped
    assert clock.dropped == pytest.approx(2.0 - 8 * 0.02)
    assert clock.tick(0.02) == 1  # and the next frame is normal again


@pytest.mark.parametrize(
    "kw, msg",
    [(dict(dt=0.0), "dt must be finite and > 0"), (dict(max_steps=0), "max_steps must be >= 1")],
)
def test_clock_bad_input(kw, msg):
    with pytest.raises(ValueError, match=msg):
        FixedStepClock(**kw)
    with pytest.raises(ValueError, match="elapsed must be finite and >= 0"):
        FixedStepClock().tick(-1.0)


# ----------------------------------------------------------------------------- controls


def test_controls_follow_the_camera():
    c = HeldKeys()
    assert np.all(c.move() == 0)
    c.press("d")
    # camera looking along -z (screen up is -z): right is +x
    np.testing.assert_allclose(c.move((0.0, -1.0)), [1.0, 0.0])
    # camera looking along +x: right is +z
    np.testing.assert_allclose(c.move((1.0, 0.0)), [0.0, 1.0], atol=1e-12)
    c.press("w")  # diagonal: unit length
    np.testing.assert_allclose(c.move((0.0, -1.0)), [math.sqrt(0.5), -math.sqrt(0.5)])
    c.press("s")  # w and s cancel
    np.testing.assert_allclose(c.move((0.0, -1.0)), [1.0, 0.0])
    c.release("d")
    c.press("left")
    c.press("right")
    assert np.all(c.move() == 0)


def test_live_params_are_clamped_to_stable_values():
    assert clamp_param("spring", -5) == 0.5
    assert clamp_param("spring", 1e9) == 1000.0
    assert clamp_param("damping", -1) == 0.0
    assert clamp_param("damping", 99) == 45.0
    # the extremes are stable at the 50 Hz step (docs/architecture.md): dt sqrt(spring) < 2, damping dt < 1
    assert 0.02 * math.sqrt(1000.0) < 2 and 45.0 * 0.02 < 1


# ----------------------------------------------------------------------------- key scripts


def test_parse_keys():
    s = parse_keys("d:30, w+d:20,space,_:10,click@640/360:5,-:2,]")
    assert [(st.keys, st.frames) for st in s.steps] == [
        (("d",), 30),
        (("w", "d"), 20),
        (("space",), 1),
        ((), 10),
        ((), 5),
        (("-",), 2),
        (("]",), 1),
    ]
    assert s.steps[4].click == (640.0, 360.0)
    assert s.n_frames == 69
    assert s.at(0).keys == ("d",) and s.at(29).keys == ("d",) and s.at(30).keys == ("w", "d")
    assert s.at(69) is None
    assert s.starts_at(30) and not s.starts_at(31) and s.starts_at(50)
    assert parse_keys("Escape,bracketright,minus").steps[0].keys == ("esc",)


@pytest.mark.parametrize(
    "text, msg",
    [
        ("d:30,jump", "unknown key 'jump'"),
        ("d:0", "frame count in 'd:0' must be 1..1000000"),
        ("d,,w", "empty entry"),
        ("click@640:3", "a click is click@X/Y"),
        ("click@-5/3", "click pixel must be finite and >= 0"),
    ],
)
def test_parse_keys_bad_input(text, msg):
    with pytest.raises(ValueError, match=msg):
        parse_keys(text)


# ----------------------------------------------------------------------------- click rays


def test_screen_ray_hits_the_projected_point():
    # Project world points with the renderer's three-quarter camera, then cast rays back
    # through their pixels: the water-plane hit is the point itself.
    from jaxwater.play._app import camera_for

    w, h = 1280, 720
    cam = camera_for("three_quarter", w, h)
    for p in ([0.0, 0.0, 0.0], [3.0, 0.0, -6.5], [-7.0, 0.0, 9.0]):
        clip = cam["view_proj"] @ np.array([*p, 1.0])
        ndc = clip[:3] / clip[3]
        px, py = (ndc[0] + 1) / 2 * w - 0.5, (1 - ndc[1]) / 2 * h - 0.5  # pixel index
        o, d = screen_ray(cam["view_proj"], px, py, w, h)
        assert np.linalg.norm(d) == pytest.approx(1.0)
        np.testing.assert_allclose(ray_plane(o, d, 0.0), p, atol=1e-6)
    # the top camera (orthographic): the centre pixel looks straight down at the pool centre
    top = camera_for("top", w, h)
    o, d = screen_ray(top["view_proj"], w / 2 - 0.5, h / 2 - 0.5, w, h)
    np.testing.assert_allclose(d, [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(ray_plane(o, d), [0, 0, 0], atol=1e-6)


def test_ray_plane_misses():
    assert ray_plane([0, 5, 0], [1, 0, 0]) is None  # parallel
    assert ray_plane([0, 5, 0], [0, 1, 0]) is None  # pointing away


# ----------------------------------------------------------------------------- arguments


def _args(*argv):
    p = argparse.ArgumentParser()
    register(p)
    return p.parse_args(list(argv))


def test_validate_defaults_and_headless():
    config, opts = validate(_args())
    assert (config.width, config.height, config.spring, config.damping) == (1280, 720, 20.0, 5.0)
    assert opts["headless"] is False
    config, opts = validate(
        _args("--frames", "5", "--out", "x", "--keys", "d:3", "--size", "320x240")
    )
    assert opts["headless"] and opts["frames"] == 5 and opts["script"].n_frames == 3
    assert (config.width, config.height) == (320, 240)


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--preset", "ocean"], "unknown --preset 'ocean'; choose one of: paper-pool"),
        (["--camera", "side"], "unknown --camera 'side'"),
        (["--spring", "nan"], r"--spring must be in \[0.5, 1000\]"),
        (["--spring", "2000"], r"--spring must be in \[0.5, 1000\]"),
        (["--damping", "-1"], r"--damping must be in \[0, 45\]"),
        (["--size", "1280"], "--size must be WIDTHxHEIGHT"),
        (["--size", "100x100"], "--size must be between 160x120 and 3840x2160"),
        (["--click-force", "-3"], r"--click-force must be in \[0, 1000\]"),
        (["--frames", "10"], "needs both --frames N and --out DIR"),
        (["--frames", "0", "--out", "x"], r"--frames must be an int in \[1, 100000\]"),
        (["--frames", "3", "--out", "x", "--fps", "0"], r"--fps must be in \[1, 240\]"),
        (["--quit-after", "0"], r"--quit-after must be in \(0, 86400\]"),
        (["--keys", "d:3,fly"], "unknown key 'fly'"),
    ],
)
def test_validate_bad_input(argv, msg):
    with pytest.raises(ValueError, match=msg):
        validate(_args(*argv))


# ----------------------------------------------------------------------------- resolution


def test_dynamic_resolution_steps_down_when_slow_and_back_when_fast():
    from jaxwater.play._view import SCALES, ScaleController

    c = ScaleController("auto", target_fps=60.0, period=1.0)
    assert c.scale == 1.0

    def second(fps):  # frames at ``fps`` up to the end of one decision period
        n, changed = c.decisions, 0
        while c.decisions == n:
            changed += c.frame(1 / fps)
        return changed

    # slow: straight to the step 20 fps asks for if all the time were per pixel,
    # 1.0 * sqrt(20 / 60) = 0.577, rounded up to a step
    assert second(20) == 1 and c.scale == 0.6
    assert second(40) == 1 and c.scale == 0.5  # 0.6 * sqrt(40 / 60) = 0.49 -> 0.5
    assert second(70) == 0 and c.scale == 0.5  # inside the band (60..96 fps): stays
    assert second(58) == 1 and c.scale == 0.42  # just under the target: at least one step
    assert second(90) == 0 and c.scale == 0.42
    assert second(200) == 1 and c.scale == 0.5  # fast: one step back up
    assert second(200) == 1 and c.scale == 0.6
    assert second(12) == 1 and c.scale == 0.3  # 0.6 * sqrt(12 / 60) = 0.268 -> 0.3
    for _ in range(20 * 100):  # never below the smallest step
        c.frame(1 / 5)
    assert c.scale == SCALES[-1]
    fixed = ScaleController(0.5)
    assert not any(fixed.frame(1.0) for _ in range(10)) and fixed.scale == 0.5


def test_dynamic_resolution_counts_the_slow_frames():
    # a second of frames at 70 fps with one 45 ms frame in every 8: the median frame is
    # 70 fps, but 55 frames a second come out; auto must step down
    from jaxwater.play._view import ScaleController

    c = ScaleController("auto", target_fps=60.0, period=1.0)
    k = changed = 0
    while c.decisions == 0:
        changed += c.frame(0.045 if k % 8 == 7 else 1 / 70)
        k += 1
    assert 50 < k < 60 and changed == 1 and c.scale < 1.0


@pytest.mark.parametrize("value", ["0.1", "2", "big"])
def test_render_scale_bad_input(value):
    with pytest.raises(ValueError, match=r"--render-scale must be"):
        validate(_args("--render-scale", value))
