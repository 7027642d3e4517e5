"""Tests of jaxwater.render: a real Mesa EGL context (llvmpipe), pixels measured on frames.

Reference images live in tests/images (made by ``python tests/test_render.py --update``),
drawn from the stored frames of `_render_frames`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from _render_frames import IMAGES, pool_frame

import jaxwater as jw
from jaxwater import compare
from jaxwater import render as R

pytestmark = pytest.mark.gl

W, H = 320, 180


@pytest.fixture(scope="module")
def renderer():
    r = R.Renderer(W, H)
    yield r
    r.release()


def _frame(renderer, spring=20, camera="three_quarter", bodies_off=False):
    f = pool_frame(spring)
    return renderer.render(f, camera, bodies=None if bodies_off else f.bodies)


def _load(name):
    from PIL import Image

    return np.asarray(Image.open(IMAGES / name).convert("RGB"))


# ---- reference images -----------------------------------------------------------------------
# The golden images are drawn from stored arrays (the physics is not re-run), so what they
# compare is the renderer (Mesa's llvmpipe) alone: SSIM >= 0.995, on any processor.
@pytest.mark.stored
@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_matches_reference_image(renderer, camera):
    ref = _load(f"pool_spring20_{camera}.png")
    img = _frame(renderer, camera=camera)
    assert img.shape == ref.shape == (H, W, 3) and img.dtype == np.uint8
    s = compare.ssim(img, ref)
    print(f"SSIM fresh vs reference ({camera}): {s:.4f}")
    assert s >= 0.995


@pytest.mark.stored
def test_spring_change_lowers_ssim(renderer):
    ref = _load("pool_spring20_three_quarter.png")
    same = compare.ssim(_frame(renderer), ref)
    soft = _frame(renderer, spring=10)
    stiff = _frame(renderer, spring=40)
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
        img = r.render(np.asarray(mesh.rest), "top", mesh=mesh)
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
        with_body = r.render(np.asarray(mesh.rest), cam, mesh=mesh, bodies=_half_submerged_box())
        without = r.render(np.asarray(mesh.rest), cam, mesh=mesh)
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
        renderer.render(R.Frame(np.asarray(mesh.rest), mesh, 0.04 * k, None, body, rip))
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
        img = r.render((rest + u).astype(np.float32), "top", mesh=mesh)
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
    f = pool_frame()
    waves = jw.Waves([0.34, 0.1], [1.0, -0.7], [1.0, 0.4], [1.0, 2.3], [0.0, 0.5])
    # a fresh renderer (nothing drawn yet) and the shared one (frames drawn before)
    r = R.Renderer(32, 18) if fresh else renderer
    v = f.vertices
    for t in (0.0, 1.7, 12.3):
        got = r.water_positions(f, t=t, waves=waves)
        want_y = v[:, 1] + np.asarray(jw.wave_height(waves, v[:, 0], v[:, 2], t))
        np.testing.assert_allclose(got[:, [0, 2]], v[:, [0, 2]], atol=1e-6)
        err = np.abs(got[:, 1] - want_y).max()
        assert err < 2e-5, (t, err)
        # and the renderer's NumPy sum (ripples, viz) is the same sum
        mine = R.wave_height_np(waves.as_arrays(), v[:, 0], v[:, 2], t)
        np.testing.assert_allclose(mine, want_y - v[:, 1], atol=2e-6)
    # and no waves: the vertices pass through unchanged
    got = r.water_positions(f, t=3.0, waves=None)
    np.testing.assert_allclose(got, v, atol=1e-6)
    if fresh:
        r.release()


def _moving_pool(n=8):
    """Frames of the pool whose bodies move 0.3 units a frame (rings spawn and spread)."""
    f = pool_frame(ripples=R.Ripples(seed=0))
    for k in range(n):
        b = dict(f.bodies, position=f.bodies["position"] + np.float32([0.3 * k, 0, 0.1 * k]))
        yield R.Frame.of(f, t=f.t + 0.1 * k, bodies=b)


@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_render_frames_gives_the_frames_of_render(renderer, camera):
    # a sequence is render() of each frame, in order, each its own array; dicts of a
    # Frame's fields (and a camera) work too
    one = [renderer.render(f, camera).copy() for f in _moving_pool()]
    seq = list(renderer.render_frames(_moving_pool(), camera))
    dicts = [{**vars(f), "camera": camera} for f in _moving_pool()]
    assert len(seq) == len(one) == 8
    for a, b, c in zip(one, seq, renderer.render_frames(dicts), strict=True):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    assert len({f.ctypes.data for f in seq}) == len(seq)
    assert not np.array_equal(seq[0], seq[-1])  # (the bodies moved)
    with pytest.raises(TypeError, match="frame 0 must be a Frame or a dict"):
        list(renderer.render_frames([f.vertices for f in _moving_pool(1)]))


@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_shader_variants_leave_the_pixels_unchanged(renderer, camera, monkeypatch):
    # Large frames draw each water triangle with the foam / ripple terms left out where
    # _cull shows they are 0; the frames must be those of the full shader everywhere, bit
    # for bit (forced here at this small size, which draws the full shader).
    from jaxwater.render import _renderer

    assert renderer.width * renderer.height <= _renderer.VARIANTS_MIN_PIXELS
    seen = []
    classes = _renderer.water_variants

    def spy(*args):
        seen.append(np.bincount(classes(*args), minlength=4))
        return classes(*args)

    monkeypatch.setattr(_renderer, "water_variants", spy)
    full = [renderer.render(f, camera).copy() for f in _moving_pool()]
    assert not seen  # (small frames: no sort)
    monkeypatch.setattr(_renderer, "VARIANTS_MIN_PIXELS", 0)
    split = [renderer.render(f, camera).copy() for f in _moving_pool()]
    # and a frame without rings, after frames whose rings filled the ripple layer
    split.append(renderer.render(pool_frame(), camera).copy())
    monkeypatch.setattr(_renderer, "VARIANTS_MIN_PIXELS", 10**9)
    full.append(renderer.render(pool_frame(), camera))
    for a, b in zip(full, split, strict=True):
        assert np.array_equal(a, b)
    counts = np.sum(seen, axis=0)
    print(f"{camera}: triangles plain / foam / ripples / both over 9 frames: {counts}")
    assert counts[0] > 0.3 * counts.sum()  # the split does leave work out
    assert counts[2] + counts[3] > 0 and counts[1] + counts[3] > 0  # rings and foam were drawn


def test_frame_fields_as_keywords_are_the_frame(renderer):
    f = pool_frame()
    a = renderer.render(f).copy()
    b = renderer.render(f.vertices, mesh=f.mesh, t=f.t, waves=f.waves, bodies=f.bodies).copy()
    c = renderer.render({"vertices": f.vertices, "bodies": f.bodies}, t=f.t, waves=f.waves)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    # waves as the arrays of `Waves.as_arrays` draw the same
    assert np.array_equal(a, renderer.render(f, waves=f.waves.as_arrays()))
    assert not np.array_equal(a, renderer.render(f, bodies=None))


def test_bodies_that_leave_a_frame_leave_nothing_behind(renderer):
    # Each frame starts from the floor drawn once per camera (a copy of its targets): bodies
    # that jump about, vanish, leave the screen and pass behind the camera leave nothing in
    # the next frame, which is that of a fresh renderer.
    f = pool_frame()
    rng = np.random.default_rng(0)
    frames = []
    for k in range(8):
        b = {key: np.array(v) for key, v in f.bodies.items()}
        b["position"] = b["position"] + rng.uniform(-4, 4, (3, 3)) * [1.0, 0.2, 1.0]
        b["active"] = np.array([k % 4 != 1, k != 6, k % 3 != 2])
        if k == 5:
            b["position"][0] = [0.0, 80.0, 0.0]  # behind the three-quarter camera
        frames.append(R.Frame.of(f, bodies=b))
    for camera in ("three_quarter", "top"):
        got = [renderer.render(x, camera).copy() for x in frames]
        for x, img in zip(frames, got, strict=True):
            with R.Renderer(W, H) as fresh:
                assert np.array_equal(img, fresh.render(x, camera))


def test_render_returns_rgb_rows_top_first_without_a_copy(renderer):
    img = _frame(renderer)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    # a view of the RGBA readback: the alpha dropped, no per-pixel repacking
    assert img.base is not None and img.base.shape == (H, W, 4)
    assert np.all(img.base[..., 3] == 255)


def test_waves_move_the_rendered_surface(renderer):
    f = pool_frame()
    a = renderer.render(f, "top", t=0.0, bodies=None).copy()
    b = renderer.render(f, "top", t=0.0, bodies=None, waves=None)
    assert compare.ssim(a, b) < 0.97


def test_kept_camera_and_wave_uniforms_follow_every_change():
    # The renderer sets its camera and wave uniforms only when the camera (name, pool,
    # flip) or the Waves object changes: a renderer that switches cameras, waves, meshes and
    # render/draw between frames gives the frames a fresh renderer gives for each.
    f = pool_frame()
    other = jw.Waves([0.15], [0.5], [1.0], [2.0])  # another wave than the paper's
    small = jw.grid_mesh((10.0, 12.0), 0.5)
    flat = np.asarray(small.rest, np.float32)
    cases = [
        dict(camera="three_quarter", waves=f.waves),
        dict(camera="top", waves=f.waves),
        dict(camera="top", waves=other),
        dict(camera="top", waves=None),
        dict(camera="three_quarter", waves=other, vertices=flat, mesh=small),
        dict(camera="three_quarter", waves=f.waves),
    ]

    def frame(r, case):
        v, m = case.get("vertices", f.vertices), case.get("mesh", f.mesh)
        return r.render(R.Frame(v, m, f.t, case["waves"], f.bodies), case["camera"])

    with R.Renderer(W, H) as kept:
        got = []
        for case in cases:
            got.append(frame(kept, case).copy())
            fbo = kept.ctx.simple_framebuffer((W, H))
            fbo.use()  # a draw (not flipped) between renders
            kept.draw(R.Frame.of(f, waves=other, bodies=None), "top")
            fbo.release()
    for case, img in zip(cases, got, strict=True):
        with R.Renderer(W, H) as fresh:
            assert np.array_equal(img, frame(fresh, case)), case
    assert not np.array_equal(got[0], got[1]) and not np.array_equal(got[1], got[2])


@pytest.mark.parametrize("camera", ["three_quarter", "top"])
def test_draw_into_a_given_framebuffer_matches_render(renderer, camera):
    # draw() is not upside down (a window's framebuffer is bottom row first): the bodies'
    # winding and the refraction's screen direction are mirrored back
    f = pool_frame()
    img = renderer.render(f, camera).copy()
    fbo = renderer.ctx.simple_framebuffer((W, H))
    fbo.use()
    renderer.draw(f, camera)
    drawn = np.frombuffer(fbo.read(components=3, alignment=1), np.uint8).reshape(H, W, 3)
    fbo.release()
    # a window's framebuffer is bottom row first
    assert np.abs(drawn[::-1].astype(int) - img).max() <= 2


def test_draw_into_a_larger_framebuffer_stretches_the_frame(renderer):
    # Dynamic resolution (jaxwater.play): a framebuffer twice the renderer's size gets the
    # frame stretched over all of it by a linear-filtered full-screen pass.
    f = pool_frame()
    img = renderer.render(f).astype(int)
    fbo = renderer.ctx.simple_framebuffer((2 * W, 2 * H))
    fbo.use()
    fbo.clear(0.0, 0.0, 0.0, 1.0)
    renderer.draw(f, framebuffer=fbo)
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
    v, mesh = _plain()
    img = other.render(v, mesh=mesh)
    assert img.shape == (48, 64, 3) and img.std() > 5
    other.release()  # frees its own objects only: the shared context keeps working
    assert renderer.render(v, mesh=mesh).std() > 5


def test_two_headless_renderers_interleave(renderer):
    # each owns a standalone context; every call makes its own current
    v, mesh = _plain()
    a = renderer.render(v, "top", mesh=mesh).copy()
    other = R.Renderer(W, H)
    b = other.render(v, "top", mesh=mesh).copy()
    c = renderer.render(v, "top", mesh=mesh).copy()
    other.release()
    d = renderer.render(v, "top", mesh=mesh)
    assert np.array_equal(a, b) and np.array_equal(a, c) and np.array_equal(a, d)
    with pytest.raises(RuntimeError, match="released"):
        other.render(v, mesh=mesh)


def _plain():
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    return np.asarray(mesh.rest), mesh


def test_any_mesh_size_and_the_module_level_render():
    mesh = jw.grid_mesh((6.0, 4.0), 0.25)
    img = R.render(np.asarray(mesh.rest), "top", width=96, height=64, mesh=mesh)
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
        renderer.render(np.asarray(mesh.rest), mesh=mesh, t=0.1 * k, waves=jw.Waves.paper()).copy()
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
        renderer.render(bad, mesh=mesh)
    with pytest.raises(ValueError, match=r"vertices must have shape \(V, 3\)"):
        renderer.render(v[:-1], mesh=mesh)
    with pytest.raises(ValueError, match="camera must be one of"):
        renderer.render(v, "side", mesh=mesh)
    with pytest.raises(TypeError, match="camera must be one of"):
        renderer.render(v, 3, mesh=mesh)
    with pytest.raises(ValueError, match="t must be finite"):
        renderer.render(v, mesh=mesh, t=float("inf"))
    with pytest.raises(TypeError, match="mesh must be a jaxwater Mesh"):
        renderer.render(v, mesh="pool")
    with pytest.raises(ValueError, match="waves: at most 8 components"):
        renderer.render(v, mesh=mesh, waves={k: np.ones(9) for k in jw.Waves.paper().as_arrays()})
    body = _half_submerged_box()
    with pytest.raises(ValueError, match="kind"):
        renderer.render(v, mesh=mesh, bodies={**body, "kind": np.array([5])})
    with pytest.raises(ValueError, match=r"bodies\['position'\] must have shape"):
        renderer.render(v, mesh=mesh, bodies={**body, "position": np.zeros((2, 3))})
    with pytest.raises(ValueError, match="missing"):
        renderer.render(v, mesh=mesh, bodies={"kind": np.array([0])})
    with pytest.raises(TypeError, match="unexpected keyword"):
        renderer.render(v, mesh=mesh, speed=1.0)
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


def test_render_imports_only_the_layers_below_it():
    # jaxwater.render only draws arrays: among the package's modules it may import only
    # _mesh, _waves, _io, compare and _kinds, and its own modules import no circle.
    import ast
    from pathlib import Path

    root = Path(R.__file__).parent
    allowed = {"_mesh", "_waves", "_io", "compare", "_kinds"}
    graph = {}
    for path in sorted(root.glob("*.py")):
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 2:
                assert (node.module or "").split(".")[0] in allowed, (path.name, node.module)
            elif isinstance(node, ast.ImportFrom) and node.level == 1:
                deps |= {node.module} if node.module else {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom | ast.Import):
                names = [node.module] if isinstance(node, ast.ImportFrom) else []
                names += [] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                assert not any(n and n.startswith("jaxwater") for n in names), (path.name, names)
        graph[path.stem] = {d for d in deps if (root / f"{d}.py").exists()}

    def reaches(a, b, seen=()):
        return any(d == b or (d not in seen and reaches(d, b, (*seen, d))) for d in graph[a])

    assert "_renderer" in graph and "_passes" in graph
    assert not [m for m in graph if reaches(m, m)]


def _update_references():  # pragma: no cover - run by hand
    r = R.Renderer(W, H)
    IMAGES.mkdir(exist_ok=True)
    for cam in ("three_quarter", "top"):
        R.save_png(IMAGES / f"pool_spring20_{cam}.png", _frame(r, camera=cam))
    print("wrote", sorted(p.name for p in IMAGES.glob("*.png")))


if __name__ == "__main__" and "--update" in sys.argv:  # pragma: no cover
    _update_references()
