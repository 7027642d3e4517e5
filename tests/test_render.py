"""Tests of jaxwater.render: a real Mesa EGL context (llvmpipe), pixels measured on frames.

Reference images live in tests/images (made by ``python tests/test_render.py --update``).
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import jaxwater as jw
from jaxwater import compare
from jaxwater import render as R

pytestmark = pytest.mark.gl

IMAGES = Path(__file__).parent / "images"
W, H = 320, 180


@pytest.fixture(scope="module")
def renderer():
    r = R.Renderer(W, H)
    yield r
    r.release()


def _frame(renderer, spring=20.0, camera="three_quarter", bodies_off=False, **kw):
    s = R.example_scene(spring=spring)
    bodies = None if bodies_off else s["bodies"]
    return renderer.render(
        s["vertices"], s["mesh"], s["t"], s["waves"], bodies, camera=camera, **kw
    )


def _load(name):
    from PIL import Image

    return np.asarray(Image.open(IMAGES / name).convert("RGB"))


# ---- reference images -----------------------------------------------------------------------
@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_matches_reference_image(renderer, camera):
    ref = _load(f"pool_spring20_{camera}.png")
    img = _frame(renderer, camera=camera)
    assert img.shape == ref.shape == (H, W, 3) and img.dtype == np.uint8
    s = compare.ssim(img, ref)
    print(f"SSIM fresh vs reference ({camera}): {s:.4f}")
    assert s >= 0.98


def test_spring_change_lowers_ssim(renderer):
    ref = _load("pool_spring20_three_quarter.png")
    same = compare.ssim(_frame(renderer), ref)
    soft = _frame(renderer, spring=10.0)
    stiff = _frame(renderer, spring=40.0)
    s_10_40 = compare.ssim(soft, stiff)
    s_ref_10 = compare.ssim(ref, soft)
    print(
        f"SSIM spring 10 vs 40: {s_10_40:.4f}; reference (20) vs 10: {s_ref_10:.4f}; fresh 20: {same:.4f}"
    )
    # a changed spring fails the reference threshold that a fresh render passes
    assert s_10_40 < 0.975
    assert s_ref_10 < 0.985
    assert s_10_40 < same - 0.02


# ---- pixels measured on frames ----------------------------------------------------------------
def _lum(img):
    return img.astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])


def test_deep_water_is_darker_than_shallow():
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    style = R.Style(specular=0.0, normal_strength=0.0, refraction=0.0)
    with R.Renderer(W, H, floor=R.Floor(depth=6.0, shore=9.0), style=style) as r:
        img = r.render(np.asarray(mesh.rest), mesh, camera="top")
        cam = R.Camera.top(mesh.bounds, W / H)
        # shore towards -z: shallow near z = -8 (floor ~ -1.1), deep at z = +6 (floor -6)
        (cs, rs), (cd, rd) = r.project([[0.0, 0.0, -7.0], [0.0, 0.0, 6.0]], cam).round().astype(int)
    shallow = _lum(img[rs - 2 : rs + 3, cs - 10 : cs + 11]).mean()
    deep = _lum(img[rd - 2 : rd + 3, cd - 10 : cd + 11]).mean()
    print(f"luminance shallow {shallow:.1f}, deep {deep:.1f}")
    assert deep < shallow - 15


def _half_submerged_box():
    return {
        "kind": np.array([2], np.int32),
        "position": np.array([[0.0, 0.0, 0.0]], np.float32),
        "quaternion": np.array([[1.0, 0, 0, 0]], np.float32),
        "size": np.array([[1.2, 0.8, 1.2]], np.float32),
        "color": np.array([R.PINK], np.float32),
    }


def _white(img):
    return (img.min(axis=-1) > 225).mean()


def test_foam_at_the_water_line_around_a_half_submerged_body():
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    style = R.Style(specular=0.0)
    with R.Renderer(640, 360, style=style) as r:
        cam = R.Camera.three_quarter(mesh.bounds, 640 / 360)
        with_body = r.render(np.asarray(mesh.rest), mesh, bodies=_half_submerged_box(), camera=cam)
        without = r.render(np.asarray(mesh.rest), mesh, camera=cam)
        (c, row), (c2, row2) = (
            r.project([[0.0, 0.0, 0.0], [-3.5, 0.0, -5.0]], cam).round().astype(int)
        )
    win = lambda img, c, r_: img[r_ - 45 : r_ + 46, c - 60 : c + 61]
    near = _white(win(with_body, c, row))
    open_water = _white(win(with_body, c2, row2))
    empty = _white(win(without, c, row))
    print(
        f"white fraction: around the body {near:.3f}, open water {open_water:.3f}, no body {empty:.3f}"
    )
    assert near > 0.004  # a foam line a few pixels thick along the box's water line
    assert near > 10 * max(open_water, 1e-4)
    assert near > 10 * max(empty, 1e-4)


def test_ripple_layer_brighter_near_a_moving_body(renderer):
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    rip = R.Ripples(seed=3)
    body = {
        "kind": np.array([0], np.int32),
        "position": np.array([[0.0, 0.0, 0.0]], np.float32),
        "quaternion": np.array([[1.0, 0, 0, 0]], np.float32),
        "size": np.array([[0.6, 0, 0]], np.float32),
        "color": np.array([R.PURPLE], np.float32),
    }
    for k in range(25):  # the body moves along +x at 5 units / s
        body["position"][0, 0] = -3.0 + 0.2 * k
        renderer.render(np.asarray(mesh.rest), mesh, t=0.04 * k, bodies=body, ripples=rip)
    layer = renderer.ripple_layer()
    x0, z0, sx, sz = renderer.ripple_rect
    rows, cols = layer.shape
    to_ij = lambda x, z: (int((z - z0) / sz * rows), int((x - x0) / sx * cols))
    near_i, near_j = to_ij(0.0, 0.0)  # along the path just behind the body (x = 1.8 now)
    far_i, far_j = to_ij(0.0, 7.0)
    r = 12
    near = layer[near_i - r : near_i + r, near_j - r : near_j + r].mean()
    far = layer[far_i - r : far_i + r, far_j - r : far_j + r].mean()
    print(f"ripple layer mean near the path {near:.4f}, far {far:.4f}, rings {len(rip)}")
    # 4.8 world units travelled at one ring per `spacing` (1.0) world units
    assert len(rip) >= int(4.8 / rip.spacing)
    assert near > 0.05 and far < 0.01


def _symmetric_top(renderer_kwargs, push_x):
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    params = jw.WaterParams(spring=20.0)
    from jaxwater.reference import water_rollout

    rest = np.asarray(mesh.rest, np.float64)
    u, _ = water_rollout(
        rest,
        0 * rest,
        0 * rest,
        np.array([[push_x, 0.0, 0.0]]),
        np.array([[0.0, 1, 0]]),
        np.array([19.62]),
        float(params.spring),
        5.0,
        1.0,
        0.02,
        50,
    )
    style = R.Style(specular=0.0, sun_dir=(0.0, 1.0, 0.0), normal_strength=0.0, refraction=0.0)
    with R.Renderer(W, H, style=style, **renderer_kwargs) as r:
        img = r.render((rest + u).astype(np.float32), mesh, camera="top")
        cam = R.Camera.top(mesh.bounds, W / H)
        (ca, ra), (cb, rb) = r.project([[-6.5, 0, -9.0], [6.5, 0, 9.0]], cam).round().astype(int)
    return img[ra : rb + 1, ca : cb + 1].astype(np.float64)  # inside the pool, off the walls


def test_top_view_is_symmetric_for_a_symmetric_scene():
    # A push at the centre is symmetric under (x, z) -> (-x, -z), the grid's own symmetry
    # (its diagonals map onto themselves); so is the top view through the pool centre.
    sym = _symmetric_top({}, 0.0)
    asym = _symmetric_top({}, 3.0)
    d_sym = np.abs(sym - sym[::-1, ::-1]).mean()
    d_asym = np.abs(asym - asym[::-1, ::-1]).mean()
    print(f"mean |img - rot180(img)|: symmetric {d_sym:.3f}, off-centre push {d_asym:.3f}")
    assert d_sym < 0.05
    assert d_asym > 0.2 and d_asym > 10 * max(d_sym, 0.01)


@pytest.mark.parametrize("fresh", [True, False])
def test_shader_wave_heights_match_the_solver(renderer, fresh):
    s = R.example_scene(spring=20.0)
    waves = jw.Waves([0.34, 0.1], [1.0, -0.7], [1.0, 0.4], [1.0, 2.3], [0.0, 0.5])
    # a fresh renderer (nothing drawn yet) and the shared one (frames drawn before)
    r = R.Renderer(32, 18) if fresh else renderer
    for t in (0.0, 1.7, 12.3):
        got = r.water_positions(s["vertices"], s["mesh"], t, waves)
        v = s["vertices"]
        want_y = v[:, 1] + np.asarray(jw.wave_height(waves, v[:, 0], v[:, 2], t))
        np.testing.assert_allclose(got[:, [0, 2]], v[:, [0, 2]], atol=1e-6)
        err = np.abs(got[:, 1] - want_y).max()
        assert err < 2e-5, (t, err)
    # and no waves: the vertices pass through unchanged
    got = r.water_positions(s["vertices"], s["mesh"], 3.0, None)
    np.testing.assert_allclose(got, s["vertices"], atol=1e-6)
    if fresh:
        r.release()


def _moving_pool_frames(r, camera, n=8):
    s = R.example_scene()
    rip = R.Ripples(seed=0)
    out = []
    for k in range(n):  # the bodies move 0.3 units a frame: rings spawn and spread
        b = dict(s["bodies"])
        b["position"] = s["bodies"]["position"] + np.array([0.3 * k, 0, 0.1 * k], np.float32)
        out.append(r.render(s["vertices"], s["mesh"], s["t"] + 0.1 * k, s["waves"], b, camera, rip))
    return out


def _moving_pool_args(camera, n=8):
    """The frames of _moving_pool_frames as render_frames dicts (their own Ripples)."""
    s = R.example_scene()
    rip = R.Ripples(seed=0)
    for k in range(n):
        b = dict(s["bodies"])
        b["position"] = s["bodies"]["position"] + np.array([0.3 * k, 0, 0.1 * k], np.float32)
        yield dict(
            vertices=s["vertices"],
            mesh=s["mesh"],
            t=s["t"] + 0.1 * k,
            waves=s["waves"],
            bodies=b,
            camera=camera,
            ripples=rip,
        )


# (the variant sort at this size is forced by a patch the helper process does not see: the
# helper's frames are checked with the sort at 1280x720 in the next test)
@pytest.mark.parametrize(("sort", "processes"), [(False, 1), (True, 1), (False, 2)])
@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_render_frames_gives_the_frames_of_render(renderer, camera, sort, processes, monkeypatch):
    # A sequence overlaps each frame's drawing with the last one's rasterising, in two
    # alternating sets of targets (processes=1), or renders every other frame in a helper
    # process, its ripples advanced here (2; automatic above 640x360); every frame must be the
    # one render() gives, bit
    # for bit (with the variant sort too, whose index buffer changes between frames).
    from jaxwater.render import _renderer

    if sort:
        monkeypatch.setattr(_renderer, "_CULL_MIN_PIXELS", 0)
    one = _moving_pool_frames(renderer, camera)
    seq = list(renderer.render_frames(_moving_pool_args(camera), processes=processes))
    assert len(seq) == len(one) == 8
    for a, b in zip(one, seq, strict=True):
        assert b.shape == (H, W, 3) and b.dtype == np.uint8
        assert np.array_equal(a, b)
    assert len({f.ctypes.data for f in seq}) == len(seq)  # each frame its own buffer
    assert not np.array_equal(seq[0], seq[-1])  # (the bodies moved)
    # and the renderer is back to single frames afterwards
    assert np.array_equal(_moving_pool_frames(renderer, camera, n=3)[-1], one[2])


@pytest.mark.parametrize("processes", [1, 2])
def test_render_frames_from_a_generator_that_refills_its_arrays(renderer, processes):
    # A simulation loop may hand out the same arrays every step, refilled in place; the
    # sequence reads frames ahead of the ones it has given back (and sends some to its
    # helper), so it must not keep views of them: the frames are render()'s.
    want = _moving_pool_frames(renderer, "three_quarter")

    def refilled():
        v = b = None
        for f in _moving_pool_args("three_quarter"):
            if v is None:
                v, b = f["vertices"].copy(), {k: np.array(a) for k, a in f["bodies"].items()}
            v[...] = f["vertices"]
            for k, a in f["bodies"].items():
                b[k][...] = a
            yield dict(f, vertices=v, bodies=b)

    got = list(renderer.render_frames(refilled(), processes=processes))
    assert all(np.array_equal(a, b) for a, b in zip(want, got, strict=True))


def test_render_frames_two_processes_stopped_early(renderer):
    # The helper has up to two frames queued or done; a sequence stopped early collects
    # them, and the next sequence and render() go on as if nothing was pending.
    want = _moving_pool_frames(renderer, "top")
    for stop in (0, 1, 2, 5):
        for k, f in enumerate(renderer.render_frames(_moving_pool_args("top"), processes=2)):
            assert np.array_equal(f, want[k])
            if k == stop:
                break
        assert renderer._helper.pending == 0
    assert np.array_equal(_moving_pool_frames(renderer, "top", n=2)[1], want[1])
    again = list(renderer.render_frames(_moving_pool_args("top", n=5), processes=2))
    assert all(np.array_equal(a, b) for a, b in zip(want, again))


def test_render_frames_helper_process_at_full_size_and_its_lifetime():
    # At 1280x720 (where the water's triangles are sorted into shader variants) the helper
    # process's frames are render()'s too; it is kept between sequences, a borrowed context
    # keeps to one process, a bad `processes` names the allowed values, and release() stops
    # the helper.
    with R.Renderer(1280, 720) as r:
        want = [r.render(**a) for a in _moving_pool_args("three_quarter", n=4)]
        got = list(r.render_frames(_moving_pool_args("three_quarter", n=4)))  # (2: automatic)
        helper = r._helper
        assert helper is not None and helper.alive
        assert all(np.array_equal(a, b) for a, b in zip(want, got, strict=True))
        again = list(r.render_frames(_moving_pool_args("three_quarter", n=3)))
        assert r._helper is helper and all(np.array_equal(a, b) for a, b in zip(want, again))
        borrowed = R.Renderer(1280, 720, ctx=r.ctx)
        try:
            mine = list(borrowed.render_frames(_moving_pool_args("three_quarter", n=2)))
            assert borrowed._helper is None
            assert all(np.array_equal(a, b) for a, b in zip(want, mine))
        finally:
            borrowed.release()
        with pytest.raises(ValueError, match="processes must be 1, 2 or None"):
            r.render_frames([], processes=3)
    assert not helper.alive and r._helper is None


def test_render_frames_without_a_gl_library_to_flush_with(renderer, monkeypatch):
    # where no libGL / libOpenGL loads, a sequence flushes by clearing a 1x1 framebuffer:
    # the same frames
    from jaxwater.render import _renderer

    want = _moving_pool_frames(renderer, "top", n=4)
    calls = []
    monkeypatch.setattr(_renderer, "_gl_flush", lambda: calls.append(1))
    got = list(renderer.render_frames(_moving_pool_args("top", n=4), processes=1))
    # (per frame: once after its opaque pass, once after its water pass)
    assert len(calls) == 8 and hasattr(renderer.ctx, "_jaxwater_flush_fbo")
    assert all(np.array_equal(a, b) for a, b in zip(want, got, strict=True))


def test_render_frames_beside_another_renderer_and_closed_early(renderer):
    # the caller may draw with another renderer (its own context) between frames, and may
    # stop early: the renderer is usable again at once
    want = _moving_pool_frames(renderer, "three_quarter")
    other = R.Renderer(W, H)
    try:
        got, others = [], []
        for k, f in enumerate(renderer.render_frames(_moving_pool_args("three_quarter"))):
            got.append(f)
            others.append(other.render(*_plain(), camera="top"))
            if k == 4:
                break
        assert all(np.array_equal(a, b) for a, b in zip(want[:5], got, strict=True))
        assert all(np.array_equal(o, others[0]) for o in others)
    finally:
        other.release()
    assert np.array_equal(_moving_pool_frames(renderer, "three_quarter", n=1)[0], want[0])


def test_render_frames_bad_input_and_calls_during_a_sequence(renderer):
    v, mesh = _plain()
    with pytest.raises(TypeError, match="frame 0 must be a dict"):
        list(renderer.render_frames([v]))
    with pytest.raises(TypeError, match="frame 1 needs 'vertices'.*got \\['speed'"):
        list(renderer.render_frames([dict(vertices=v, mesh=mesh), dict(speed=1)]))
    with pytest.raises(ValueError, match="vertices must be finite"):
        list(renderer.render_frames([dict(vertices=np.full_like(v, np.nan), mesh=mesh)]))
    frames = renderer.render_frames(dict(vertices=v, mesh=mesh) for _ in range(3))
    first = next(frames)
    with pytest.raises(RuntimeError, match="Renderer.render: this Renderer is rendering a seq"):
        renderer.render(v, mesh)
    with pytest.raises(RuntimeError, match="already rendering a sequence"):
        renderer.render_frames([])
    rest = list(frames)
    assert len(rest) == 2 and all(np.array_equal(first, f) for f in rest)
    assert np.array_equal(renderer.render(v, mesh), first)  # a failed sequence leaves it usable


@pytest.mark.parametrize("path", ["copy", "draw"])
@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_the_copy_and_eye_depth_are_restored_only_where_bodies_were(
    renderer, camera, path, monkeypatch
):
    # Each frame puts the floor back under the opaque pass's colour copy and eye depth only
    # inside the rectangle the last frame's bodies (in the same targets) could cover. With
    # bodies that jump about, vanish, leave the screen and pass behind the camera, the frames
    # must be those of a renderer that puts back every pixel every frame, bit for bit.
    # It copies the rectangles (glCopyImageSubData), or where that does not load draws them.
    from jaxwater.render import _renderer

    copies = []
    if path == "copy":
        fn = _renderer._gl_copy_image()
        assert fn is not None and renderer.ctx.version_code >= 430

        def counted(*args):
            copies.append(args[12:14])
            fn(*args)

        monkeypatch.setattr(_renderer, "_gl_copy_image", lambda: counted)
    else:
        monkeypatch.setattr(_renderer, "_gl_copy_image", lambda: None)

    s = R.example_scene()
    far = {"top": [0.0, 0.0, 60.0], "three_quarter": [0.0, 80.0, 0.0]}[camera]

    def frames():
        rng = np.random.default_rng(0)
        for k in range(12):
            b = {key: np.array(v) for key, v in s["bodies"].items()}
            b["position"] = b["position"] + rng.uniform(-4, 4, (3, 3)) * [1.0, 0.2, 1.0]
            b["active"] = np.array([k % 4 != 1, k != 6, k % 3 != 2])
            if k == 8:
                b["position"][0] = far  # off the screen (three_quarter: behind the camera)
            yield dict(vertices=s["vertices"], mesh=s["mesh"], t=s["t"], bodies=b, camera=camera)

    rects = []
    spy = _renderer.Renderer._bodies_rects

    def record(self, bodies):
        rects.append(spy(self, bodies))
        return rects[-1]

    monkeypatch.setattr(_renderer.Renderer, "_bodies_rects", record)
    one = [renderer.render(**f) for f in frames()]
    seq = list(renderer.render_frames(frames()))
    full = []
    for f in frames():
        for slot in renderer._slots:
            slot["floor_key"] = None  # the floor counts as new: every pixel is put back
        full.append(renderer.render(**f))
    for a, b, c in zip(full, one, seq, strict=True):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    area = [0 if r is None else sum(w * h for _, _, w, h in r) for r in rects[:12]]
    print(
        f"{camera}: restored rectangles (share of the frame) {np.round(np.divide(area, W * H), 2)}"
    )
    assert bool(copies) == (path == "copy")  # colour and eye depth, each rectangle
    assert 0 < min(a for a in area if a) and max(area) <= W * H
    assert (W * H in area) == (camera == "three_quarter")  # behind the camera: all of it
    assert sum(a < 0.5 * W * H for a in area) >= 6  # mostly a part of the frame


def test_a_frame_stopped_before_its_water_pass_leaves_no_body_behind(renderer, monkeypatch):
    # A frame that stops between its opaque and water passes (an error, an interrupt) must
    # still have its bodies taken out of the refracted copy and the eye depth for the next
    # frame (the slot's rectangles to restore are found right after the bodies are drawn).
    s = R.example_scene()
    plain = dict(vertices=s["vertices"], mesh=s["mesh"], t=s["t"], waves=s["waves"])
    want = renderer.render(**plain)
    ranges = renderer._variant_ranges

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    for bodies in (s["bodies"], None):
        monkeypatch.setattr(renderer, "_variant_ranges", interrupted)
        with pytest.raises(KeyboardInterrupt):
            renderer.render(**plain, bodies=s["bodies"])
        monkeypatch.setattr(renderer, "_variant_ranges", ranges)
        if bodies is not None:  # a frame with the bodies elsewhere, then one without
            b = dict(bodies, position=bodies["position"] + np.float32([3.0, 0.0, 3.0]))
            renderer.render(**plain, bodies=b)
        assert np.array_equal(renderer.render(**plain), want)


@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_shader_variants_leave_the_pixels_unchanged(renderer, camera, monkeypatch):
    # Triangles are drawn with the foam / ripple terms left out where _cull shows they are
    # 0; the frame must be the one the full shader on every triangle gives, bit for bit.
    # (This renderer is small enough to skip the sort, see the next test: force it here.)
    from jaxwater.render import _renderer

    monkeypatch.setattr(_renderer, "_CULL_MIN_PIXELS", 0)
    seen = []

    def spy(*args, **kwargs):
        cls = classes(*args, **kwargs)
        seen.append(np.bincount(cls, minlength=4))
        return cls

    classes = _renderer.water_classes
    monkeypatch.setattr(_renderer, "water_classes", spy)
    split = _moving_pool_frames(renderer, camera)
    monkeypatch.setattr(_renderer, "water_classes", lambda *a, **k: np.full_like(spy(*a, **k), 3))
    full = _moving_pool_frames(renderer, camera)
    for a, b in zip(split, full, strict=True):
        assert np.array_equal(a, b)
    counts = np.sum(seen[: len(split)], axis=0)
    print(f"{camera}: triangles plain / foam / ripples / both over 8 frames: {counts}")
    assert counts[0] > 0.3 * counts.sum()  # the split does leave work out
    assert counts[2] + counts[3] > 0  # and rings were live


def test_water_draws_cover_every_triangle_ripple_variants_first(renderer, monkeypatch):
    # The water's draws (a shader variant each) together draw every triangle once, those
    # that read the ripple layer first (so no draw waits for the rest of the water to be
    # rasterised, see Renderer._water_pass); a frame on its own flushes after each draw, a
    # sequence only once at its end (llvmpipe blocks when its command batches run out).
    from jaxwater.render import _renderer

    monkeypatch.setattr(_renderer, "_CULL_MIN_PIXELS", 0)
    seen, flushes = [], []
    water_pass = renderer._water_pass

    def spy(v, ranges, indices, flush_each=False):
        seen.append((list(ranges), flush_each, len(flushes)))
        water_pass(v, ranges, indices, flush_each=flush_each)
        seen[-1] += (len(flushes),)

    real = _renderer._gl_flush()
    assert real is not None  # (this machine's libGL; the fallback is tested above)
    monkeypatch.setattr(_renderer, "_gl_flush", lambda: lambda: (flushes.append(1), real()))
    monkeypatch.setattr(renderer, "_water_pass", spy)
    _moving_pool_frames(renderer, "three_quarter")
    n_single = len(seen)
    list(renderer.render_frames(_moving_pool_args("three_quarter"), processes=1))
    n_tris = 3 * len(renderer._tris)
    for k, (ranges, flush_each, f0, f1) in enumerate(seen):
        spans = sorted((first, first + count) for *_, first, count in ranges)
        assert spans[0][0] == 0 and spans[-1][1] == n_tris
        assert all(a[1] == b[0] for a, b in itertools.pairwise(spans))
        reads = [rip for _, rip, _, _ in ranges]
        assert reads == sorted(reads, reverse=True)  # the ripple variants first
        assert flush_each == (k < n_single)
        assert f1 - f0 == (len(ranges) if flush_each else 0)
    assert any(any(rip for _, rip, _, _ in s[0]) for s in seen)  # rings were live
    assert any(len(s[0]) >= 3 for s in seen)


@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_small_frames_skip_the_variant_sort_with_the_same_pixels(renderer, camera, monkeypatch):
    # Up to _CULL_MIN_PIXELS the water is drawn unsorted with the full shader (the sort's
    # CPU time is more than it saves there): the frames are the sorted ones, bit for bit,
    # also a frame without ripples after frames whose rings filled the ripple layer.
    from jaxwater.render import _renderer

    assert renderer.width * renderer.height <= _renderer._CULL_MIN_PIXELS
    calls = []
    classes = _renderer.water_classes

    def spy(*args, **kwargs):
        calls.append(1)
        return classes(*args, **kwargs)

    monkeypatch.setattr(_renderer, "water_classes", spy)
    s = R.example_scene()

    def frames():
        out = _moving_pool_frames(renderer, camera)
        return [*out, renderer.render(s["vertices"], s["mesh"], s["t"], s["waves"], camera=camera)]

    unsorted = frames()
    assert not calls
    monkeypatch.setattr(_renderer, "_CULL_MIN_PIXELS", 0)
    sorted_ = frames()
    assert calls
    for a, b in zip(unsorted, sorted_, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_culling_the_bodies_back_faces_leaves_the_pixels_unchanged(renderer, camera):
    # bodies are drawn with back faces culled; render() draws upside down (winding mirrored),
    # draw() does not, and test_draw_into_a_given_framebuffer_matches_render covers that side
    culled = _frame(renderer, camera=camera)
    renderer._cull_bodies = False
    try:
        full = _frame(renderer, camera=camera)
    finally:
        renderer._cull_bodies = True
    assert np.array_equal(culled, full)
    assert not np.array_equal(culled, _frame(renderer, camera=camera, bodies_off=True))


def test_render_returns_rgb_rows_top_first_without_a_copy(renderer):
    img = _frame(renderer)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    # a view of the RGBA readback: the alpha dropped, no per-pixel repacking
    assert img.base is not None and img.base.shape == (H, W, 4)
    assert np.all(img.base[..., 3] == 255)


def test_waves_move_the_rendered_surface(renderer):
    s = R.example_scene(spring=20.0)
    a = renderer.render(s["vertices"], s["mesh"], 0.0, s["waves"], camera="top")
    b = renderer.render(s["vertices"], s["mesh"], 0.0, None, camera="top")
    assert compare.ssim(a, b) < 0.97


def test_kept_camera_and_wave_uniforms_follow_every_change():
    # The renderer sets its camera and wave uniforms only when the camera (name, pool,
    # flip) or the Waves object changes: a renderer that switches cameras, waves, meshes and
    # render/draw between frames gives the frames a fresh renderer gives for each.
    s = R.example_scene(spring=20.0)
    other = jw.Waves([0.15], [0.5], [1.0], [2.0])  # another wave than the paper's
    small = jw.grid_mesh((10.0, 12.0), 0.5)
    flat = np.asarray(small.rest, np.float32)
    cases = [
        dict(camera="three_quarter", waves=s["waves"]),
        dict(camera="top", waves=s["waves"]),
        dict(camera="top", waves=other),
        dict(camera="top", waves=None),
        dict(camera="three_quarter", waves=other, vertices=flat, mesh=small),
        dict(camera="three_quarter", waves=s["waves"]),
    ]

    def frame(r, case):
        v, m = case.get("vertices", s["vertices"]), case.get("mesh", s["mesh"])
        return r.render(v, m, s["t"], case["waves"], s["bodies"], camera=case["camera"])

    with R.Renderer(W, H) as kept:
        got = []
        for case in cases:
            got.append(frame(kept, case).copy())
            fbo = kept.ctx.simple_framebuffer((W, H))
            fbo.use()  # a draw (not flipped) between renders
            kept.draw(s["vertices"], s["mesh"], s["t"], other, None, camera="top")
            fbo.release()
    for case, img in zip(cases, got, strict=True):
        with R.Renderer(W, H) as fresh:
            assert np.array_equal(img, frame(fresh, case)), case
    assert not np.array_equal(got[0], got[1]) and not np.array_equal(got[1], got[2])


def test_draw_into_a_given_framebuffer_matches_render(renderer):
    s = R.example_scene()
    img = renderer.render(s["vertices"], s["mesh"], s["t"], s["waves"], s["bodies"])
    fbo = renderer.ctx.simple_framebuffer((W, H))
    fbo.use()
    renderer.draw(s["vertices"], s["mesh"], s["t"], s["waves"], s["bodies"])
    drawn = np.frombuffer(fbo.read(components=3, alignment=1), np.uint8).reshape(H, W, 3)
    fbo.release()
    # a window's framebuffer is bottom row first
    assert np.abs(drawn[::-1].astype(int) - img).max() <= 2


def test_drawing_ahead_shows_each_frame_one_turn_later(renderer):
    # jaxwater.play's loop: start frame k, show frame k - 1, finish frame k. Each frame shown
    # must be the one draw() gives for the same inputs, also across the two sets of targets.
    fbo = renderer.ctx.simple_framebuffer((W, H))

    def read():
        return np.frombuffer(fbo.read(components=3, alignment=1), np.uint8).reshape(H, W, 3)

    args = list(_moving_pool_args("three_quarter", n=5))
    want = []
    for a in _moving_pool_args("three_quarter", n=5):  # (a fresh Ripples)
        renderer.draw(**a, framebuffer=fbo)
        want.append(read())
    with pytest.raises(RuntimeError, match="present: no finished frame"):
        renderer.present(fbo)
    with pytest.raises(RuntimeError, match="finish_ahead: no frame started"):
        renderer.finish_ahead()
    shown = []
    for k, a in enumerate(args):
        renderer.draw_ahead(**a)
        if k == 0:
            with pytest.raises(RuntimeError, match="the frame before was not finished"):
                renderer.draw_ahead(**a)
            assert not renderer.has_frame
        else:
            renderer.present(fbo)
            shown.append(read())
        renderer.finish_ahead()
        assert renderer.has_frame
    renderer.present(fbo)
    shown.append(read())
    fbo.release()
    assert len(shown) == len(want)
    for a, b in zip(want, shown, strict=True):
        assert np.array_equal(a, b)
    assert not np.array_equal(shown[0], shown[-1])


def test_draw_into_a_larger_framebuffer_stretches_the_frame(renderer):
    # Dynamic resolution (jaxwater.play): a framebuffer twice the renderer's size gets the
    # frame stretched over all of it by a linear-filtered full-screen pass.
    s = R.example_scene()
    img = renderer.render(s["vertices"], s["mesh"], s["t"], s["waves"], s["bodies"]).astype(int)
    fbo = renderer.ctx.simple_framebuffer((2 * W, 2 * H))
    fbo.use()
    fbo.clear(0.0, 0.0, 0.0, 1.0)
    renderer.draw(s["vertices"], s["mesh"], s["t"], s["waves"], s["bodies"], framebuffer=fbo)
    a = np.frombuffer(fbo.read(components=3, alignment=1), np.uint8)
    stretched = a.reshape(2 * H, 2 * W, 3)[::-1].astype(int)
    fbo.release()
    # every pixel written (no black border: the whole target is covered)
    assert stretched.sum(-1).min() > 0

    # linear filtering at 2x: output pixel (2i + 1/2 + 1/2) samples source (i + 1/4) and
    # (i + 3/4) of the way between neighbours, i.e. 3/4 of its own source pixel + 1/4 of the
    # next one on each axis; check that against NumPy inside the edges
    def lerp(x, axis):
        lo = np.concatenate([x.take([0], axis), x], axis).take(range(x.shape[axis]), axis)
        hi = np.concatenate([x, x.take([-1], axis)], axis).take(range(1, x.shape[axis] + 1), axis)
        out = np.empty(x.shape[:axis] + (2 * x.shape[axis],) + x.shape[axis + 1 :])
        idx = [slice(None)] * x.ndim
        idx[axis] = slice(0, None, 2)
        out[tuple(idx)] = 0.75 * x + 0.25 * lo
        idx[axis] = slice(1, None, 2)
        out[tuple(idx)] = 0.75 * x + 0.25 * hi
        return out

    expect = lerp(lerp(img.astype(float), 0), 1)
    assert np.abs(stretched - expect)[2:-2, 2:-2].max() <= 2
    # and it is not a same-size copy
    assert not np.array_equal(stretched[:H, :W], img)


def test_existing_context_is_used(renderer):
    other = R.Renderer(64, 48, ctx=renderer.ctx)
    assert other.ctx is renderer.ctx
    img = other.render(*_plain())
    assert img.shape == (48, 64, 3) and img.std() > 5
    other.release()  # frees its own objects only: the shared context keeps working
    assert renderer.render(*_plain()).std() > 5


def test_two_headless_renderers_interleave(renderer):
    # each owns a standalone context; every call makes its own current
    v, mesh = _plain()
    a = renderer.render(v, mesh, camera="top")
    other = R.Renderer(W, H)
    b = other.render(v, mesh, camera="top")
    c = renderer.render(v, mesh, camera="top")
    other.release()
    d = renderer.render(v, mesh, camera="top")
    assert np.array_equal(a, b) and np.array_equal(a, c) and np.array_equal(a, d)
    with pytest.raises(RuntimeError, match="released"):
        other.render(v, mesh)


def _plain():
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    return np.asarray(mesh.rest), mesh


def test_any_mesh_size_and_the_module_level_render():
    mesh = jw.grid_mesh((6.0, 4.0), 0.25)
    img = R.render(np.asarray(mesh.rest), mesh, camera="top", width=96, height=64)
    assert img.shape == (64, 96, 3)
    # the pool fills the middle of the top view: water colour (blue above red)
    mid = img[28:36, 40:56].reshape(-1, 3).mean(0)
    assert mid[2] > mid[0] + 40


def test_ripples_are_deterministic():
    def run(seed):
        rip = R.Ripples(seed=seed)
        b = {
            "kind": np.array([0, 1], np.int32),
            "position": np.array([[0, 2.0, 0], [3, 0, 0]], np.float32),
            "quaternion": np.tile(np.array([1.0, 0, 0, 0], np.float32), (2, 1)),
            "size": np.array([[0.5, 0, 0], [0.4, 1.0, 0]], np.float32),
            "color": np.ones((2, 3), np.float32),
        }
        for k in range(30):
            b["position"][0, 1] = max(0.0, 2.0 - 0.2 * k)  # falls, lands at k = 10
            b["position"][1, 2] = 0.1 * k  # slides along z
            rip.update(0.05 * k, b)
        return rip.particles()

    a, b, c = run(1), run(1), run(2)
    assert len(a["radius"]) > 3
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["center"], c["center"])


def test_landing_spawns_rings():
    rip = R.Ripples(idle_rate=0.0, landing_rings=3)
    b = {
        "kind": np.array([0], np.int32),
        "position": np.array([[0, 3.0, 0]], np.float32),
        "quaternion": np.array([[1.0, 0, 0, 0]], np.float32),
        "size": np.array([[0.5, 0, 0]], np.float32),
        "color": np.ones((1, 3), np.float32),
    }
    rip.update(0.0, b)
    rip.update(0.1, b)
    assert len(rip) == 0  # in the air, still: nothing
    b["position"][0, 1] = 0.2
    rip.update(0.2, b)
    assert len(rip) == 3


# ---- writers --------------------------------------------------------------------------------
def test_png_gif_mp4_open_with_the_right_sizes(tmp_path, renderer):
    import imageio.v3 as iio
    from PIL import Image

    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    frames = [
        renderer.render(np.asarray(mesh.rest), mesh, t=0.1 * k, waves=jw.Waves.paper())
        for k in range(12)
    ]
    png = R.save_png(tmp_path / "f.png", frames[0])
    with Image.open(png) as im:
        assert im.size == (W, H) and im.format == "PNG"
    gif = R.save_gif(tmp_path / "a.gif", frames, fps=10, colors=32)
    with Image.open(gif) as im:
        assert im.size == (W, H) and im.n_frames == 12
        assert len(im.getpalette()) // 3 <= 32
    assert gif.stat().st_size < 400_000, gif.stat().st_size
    mp4 = R.save_mp4(tmp_path / "a.mp4", iter(frames), fps=12, total=12)
    video = iio.imread(mp4, plugin="pyav") if _has_pyav() else None
    if video is None:
        import imageio.v2 as imageio

        reader = imageio.get_reader(mp4, format="FFMPEG")
        n = reader.count_frames()
        first = reader.get_data(0)
        reader.close()
    else:
        n, first = len(video), video[0]
    assert n == 12 and first.shape == (H, W, 3), (n, first.shape)
    p = compare.psnr(first, frames[0])
    assert p > 28, p
    left = list(tmp_path.glob(".*"))
    assert not left, left  # no temporaries left behind


def _has_pyav():
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


def test_writers_are_atomic(tmp_path):
    target = tmp_path / "x.gif"
    target.write_bytes(b"old")
    with pytest.raises(ValueError, match="same size"):
        R.save_gif(target, [np.zeros((8, 8, 3), np.uint8), np.zeros((9, 8, 3), np.uint8)])
    assert target.read_bytes() == b"old"
    with pytest.raises(ValueError, match="same size"):
        R.save_mp4(
            tmp_path / "y.mp4", [np.zeros((8, 8, 3), np.uint8), np.zeros((10, 8, 3), np.uint8)]
        )
    assert not (tmp_path / "y.mp4").exists()
    assert not list(tmp_path.glob(".*"))


# ---- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("size", "exc", "match"),
    [
        ((0, 10), ValueError, "width must be in 1..8192"),
        ((10, -3), ValueError, "height must be in 1..8192"),
        ((100_000, 10), ValueError, "width must be in 1..8192"),
        ((10.5, 10), TypeError, "width must be an int"),
    ],
)
def test_bad_sizes(size, exc, match):
    with pytest.raises(exc, match=match):
        R.Renderer(*size)


def test_bad_frame_inputs(renderer):
    v, mesh = _plain()
    bad = v.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="vertices must be finite; 1 of 1271"):
        renderer.render(bad, mesh)
    with pytest.raises(ValueError, match=r"vertices must have shape \(V, 3\)"):
        renderer.render(v[:-1], mesh)
    with pytest.raises(ValueError, match="camera must be one of"):
        renderer.render(v, mesh, camera="side")
    with pytest.raises(TypeError, match="camera must be one of"):
        renderer.render(v, mesh, camera=3)
    with pytest.raises(ValueError, match="t must be finite"):
        renderer.render(v, mesh, t=float("inf"))
    body = _half_submerged_box()
    with pytest.raises(ValueError, match="kind"):
        renderer.render(v, mesh, bodies={**body, "kind": np.array([5])})
    with pytest.raises(ValueError, match=r"bodies\['position'\] must have shape"):
        renderer.render(v, mesh, bodies={**body, "position": np.zeros((2, 3))})
    with pytest.raises(ValueError, match="missing"):
        renderer.render(v, mesh, bodies={"kind": np.array([0])})
    with pytest.raises(ValueError, match="Camera.fov_y"):
        R.Camera(eye=(0, 5, 5), fov_y=0.0)
    with pytest.raises(ValueError, match="Floor.depth"):
        R.Floor(depth=-1.0)
    with pytest.raises(ValueError, match="Ripples.spacing"):
        R.Ripples(spacing=0.0)


_NO_GL = textwrap.dedent(
    """
    import numpy as np, jaxwater as jw
    from jaxwater import render as R
    try:
        R.Renderer(64, 48)
    except R.OpenGLUnavailableError as e:
        print("ERROR:", e)
    else:
        print("NO ERROR")
    """
)


@pytest.mark.parametrize(
    ("env", "why"),
    [
        ({"__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent/egl_vendor.json"}, "no EGL vendor"),
        ({"LIBGL_DRIVERS_PATH": "/nonexistent/dri"}, "no Mesa driver"),
    ],
)
def test_no_opengl_gives_a_clear_error(env, why):
    out = subprocess.run(
        [sys.executable, "-c", _NO_GL],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr  # no segfault
    assert "ERROR:" in out.stdout, (why, out.stdout)
    msg = out.stdout
    assert "libegl1" in msg and "libgl1-mesa-dri" in msg and "EGL" in msg


def _update_references():  # pragma: no cover - run by hand
    r = R.Renderer(W, H)
    IMAGES.mkdir(exist_ok=True)
    for cam in ("three_quarter", "top"):
        R.save_png(IMAGES / f"pool_spring20_{cam}.png", _frame(r, camera=cam))
    print("wrote", sorted(p.name for p in IMAGES.glob("*.png")))


if __name__ == "__main__" and "--update" in sys.argv:  # pragma: no cover
    _update_references()
