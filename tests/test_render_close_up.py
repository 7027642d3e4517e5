"""The dent, close up: the `CloseUp` camera, relief shading and the grid's wireframe.

The stills are drawn from stored frames (``images/close_up_frames.npz``: the small body at
rest at the pool's centre at springs 10, 20 and 40, made by `figures.close_up_frame`; run
``python tests/test_render_close_up.py --update`` to remake them), so these tests check the
renderer alone, in a few seconds, whatever the physics that made the frames.
"""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxwater as jw
from jaxwater import compare
from jaxwater import render as R

pytestmark = pytest.mark.gl

W, H = 320, 180
FRAMES = Path(__file__).parent / "images" / "close_up_frames.npz"
MESH = jw.grid_mesh((15.0, 20.0), 0.5)
SPRINGS = (10, 20, 40)


def close_up_frame(spring: int) -> R.Frame:
    """The stored close-up frame at this spring (flat water, no ripples)."""
    with np.load(FRAMES) as d:
        k = f"spring{spring}"
        bodies = {n.rsplit("/", 1)[1]: d[n] for n in d.files if n.startswith(f"{k}/bodies/")}
        return R.Frame(d[f"{k}/vertices"], MESH, float(d[f"{k}/t"]), None, bodies)


def _lum(img):
    return img.astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])


def _body(k=1, position=(0.0, 0.4, 0.0), n=3, active=None):
    """n spheres of radius 0.5 in a row along x, body k at ``position``."""
    pos = np.array([[-4.0 + 2.0 * i, 0.4, 3.0] for i in range(n)], np.float32)
    pos[k] = position
    return {
        "kind": np.zeros(n, np.int32),
        "position": pos,
        "quaternion": np.tile(np.float32([1, 0, 0, 0]), (n, 1)),
        "size": np.tile(np.float32([0.5, 0, 0]), (n, 1)),
        "color": np.tile(np.float32(R.PINK), (n, 1)),
        "active": np.ones(n, bool) if active is None else np.asarray(active),
    }


# ---- the camera -----------------------------------------------------------------------------
def test_close_up_frames_the_body_low_and_from_the_side():
    spec = R.CloseUp(body=1)
    b = _body(position=(1.5, 0.4, -2.0))
    cam = spec.camera(b, W / H)
    eye, target = np.array(cam.eye), np.array(cam.target)
    # it looks at the rest water level under the body's centre
    np.testing.assert_allclose(target, [1.5, 0.0, -2.0], atol=1e-6)
    d = eye - target
    elevation = math.degrees(math.atan2(d[1], math.hypot(d[0], d[2])))
    azimuth = math.degrees(math.atan2(-d[0], -d[2]))  # from -z towards -x
    assert elevation == pytest.approx(spec.elevation, abs=1e-6) and elevation < 20
    assert azimuth == pytest.approx(spec.azimuth, abs=1e-6)
    with R.Renderer(W, H) as r:
        # the body's centre at the middle column, its radius + margin at the frame's sides
        right = np.cross(cam.forward, cam.up)
        right /= np.linalg.norm(right)
        half = 0.5 + spec.margin
        cols = r.project([target, target - half * right, target + half * right], cam)[:, 0]
    assert cols[0] == pytest.approx(W / 2 - 0.5, abs=0.5)
    assert cols[1] == pytest.approx(-0.5, abs=0.5) and cols[2] == pytest.approx(W - 0.5, abs=0.5)


def test_close_up_follows_its_body_but_not_its_height():
    a = R.CloseUp(body=1).camera(_body(position=(0.0, 0.4, 0.0)), W / H)
    moved = R.CloseUp(body=1).camera(_body(position=(2.0, -0.3, 1.0)), W / H)
    np.testing.assert_allclose(np.subtract(moved.eye, a.eye), [2.0, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(np.subtract(moved.target, a.target), [2.0, 0.0, 1.0], atol=1e-6)
    # the other bodies do not move it; "close_up" is the last active body
    b = _body(k=2, position=(2.0, -0.3, 1.0))
    assert R.Camera.resolve("close_up", MESH.bounds, W / H, b) == moved
    b["active"] = np.array([True, True, False])
    assert R.Camera.resolve("close_up", MESH.bounds, W / H, b) == R.CloseUp(1).camera(b, W / H)
    # a larger body is framed from further away
    big = _body(position=(0.0, 0.4, 0.0))
    big["size"][1, 0] = 1.5
    far = R.CloseUp(body=1).camera(big, W / H)
    dist = lambda c: np.linalg.norm(np.subtract(c.eye, c.target))
    m = R.CloseUp().margin
    assert dist(far) / dist(a) == pytest.approx((1.5 + m) / (0.5 + m), rel=1e-6)


def test_close_up_renders_a_frame_following_its_body():
    f = close_up_frame(20)
    with R.Renderer(W, H) as r:
        img = r.render(f, "close_up")
        (col, row), *_ = r.project(f.bodies["position"][-1:], "close_up", bodies=f.bodies)
        black = r.render(f, "close_up", bodies={**f.bodies, "color": 0 * f.bodies["color"]})
    # the body at the projected centre: painted black, it is black there
    assert np.abs(img[int(row), int(col)].astype(int) - black[int(row), int(col)]).sum() > 100
    assert black[int(row), int(col)].max() < 60


def test_close_up_bad_input():
    b = _body()
    with R.Renderer(64, 36) as r:
        v = np.asarray(MESH.rest)
        with pytest.raises(ValueError, match="follows a body, and this frame has none"):
            r.render(v, "close_up", mesh=MESH)
        with pytest.raises(ValueError, match="CloseUp.body is 5, but the frame has 3 bodies"):
            r.render(v, R.CloseUp(body=5), mesh=MESH, bodies=b)
        with pytest.raises(ValueError, match="CloseUp.body 0 is not active"):
            r.render(v, R.CloseUp(body=0), mesh=MESH, bodies={**b, "active": [0, 1, 1]})
        with pytest.raises(ValueError, match="no body of this frame is active"):
            r.render(v, "close_up", mesh=MESH, bodies={**b, "active": [0, 0, 0]})
        with pytest.raises(ValueError, match="follows a body"):
            r.project([[0, 0, 0]], "close_up", mesh=MESH)
        with pytest.raises(ValueError, match="camera must be one of .*close_up"):
            r.render(v, "closeup", mesh=MESH, bodies=b)
    with pytest.raises(TypeError, match="CloseUp.body must be an int"):
        R.CloseUp(body=1.0)
    with pytest.raises(ValueError, match="CloseUp.elevation"):
        R.CloseUp(elevation=95.0)
    with pytest.raises(ValueError, match="0 < elevation < 90"):
        R.CloseUp(elevation=0.0)
    with pytest.raises(ValueError, match="CloseUp.margin"):
        R.CloseUp(margin=-1.0)
    with pytest.raises(ValueError, match="Style.wireframe must be an opacity"):
        R.Style(wireframe=1.5)
    with pytest.raises(ValueError, match="Style.relief must be >= 0"):
        R.Style(relief=-1.0)
    with pytest.raises(ValueError, match="Style.wireframe_width must be > 0"):
        R.Style(wireframe_width=0.0)


# ---- the shading ----------------------------------------------------------------------------
_PLAIN = dict(specular=0.0, normal_strength=0.0, refraction=0.0)


def _top(style, vertices, mesh=MESH):
    with R.Renderer(W, H, style=R.Style(**_PLAIN, **style)) as r:
        img = r.render(vertices, "top", mesh=mesh)
        proj = lambda pts: r.project(pts, "top", mesh=mesh)
        return _lum(img), proj


def test_wireframe_draws_the_grid_lines_on_the_surface():
    # a small pool, so that a cell is ~20 pixels wide in the top view
    small = jw.grid_mesh((4.0, 4.0), 0.5)
    rest = np.asarray(small.rest, np.float32)
    xs = np.array([-1.5, -0.5, 0.5, 1.5])  # grid lines off the floor's tile lines (integers)
    on = np.c_[xs, 0 * xs, 0 * xs + 0.25]  # on the x = const lines, mid-cell in z
    off = on + [0.25, 0.0, 0.0]  # cell centres (the diagonal passes there: half opacity)
    mid = on + [0.125, 0.0, 0.0]  # between a line and a diagonal: no line
    got = {}
    for wire in (0.0, 0.8):
        lum, proj = _top(dict(wireframe=wire), rest, small)
        rows_cols = [tuple(np.round(proj(q)[:, ::-1]).astype(int).T) for q in (on, off, mid)]
        got[wire] = np.array([lum[rc].mean() for rc in rows_cols])
    darker = got[0.0] - got[0.8]
    print(
        f"wireframe 0.8 darkens: lines {darker[0]:.1f}, diagonals {darker[1]:.1f}, between {darker[2]:.1f}"
    )
    assert darker[0] > 40 and darker[1] > 15 and darker[1] < darker[0] - 15  # (half opacity)
    assert abs(darker[2]) < 2  # and leaves the water between the lines as it was


def _dent():
    from jaxwater.reference import water_rollout

    rest = np.asarray(MESH.rest, np.float64)
    u, _ = water_rollout(
        rest, 0 * rest, 0 * rest, np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 1, 0]]),
        np.array([19.62]), 10.0, 5.0, 1.0, 0.02, 100,
    )  # fmt: skip
    return (rest + u).astype(np.float32)


def test_relief_shades_the_dents_slopes_by_the_sun():
    # the sun is towards +x: the dent's wall on the -x side faces it, the +x wall faces away
    pts = [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-6.0, 0.0, 7.0]]
    got = {}
    for relief in (0.0, 2.5):
        lum, proj = _top(dict(relief=relief), _dent())
        flat, _ = _top(dict(relief=relief), np.asarray(MESH.rest, np.float32))
        (cl, rl), (cr, rr), (cf, rf) = np.round(proj(pts)).astype(int)
        win = lambda a, c, r_: a[r_ - 2 : r_ + 3, c - 2 : c + 3].mean()
        got[relief] = (win(lum, cl, rl), win(lum, cr, rr), win(lum, cf, rf), win(flat, cf, rf))
        print(f"relief {relief}: -x wall, +x wall, far water, far flat water: {got[relief]}")
    lit, shaded, far, far_flat = got[2.5]
    assert lit - shaded > 25
    assert abs(got[0.0][0] - got[0.0][1]) < 3  # no relief: the two walls alike
    # flat water keeps the paper's shading, relief or not
    assert abs(far_flat - got[0.0][3]) < 0.5 and abs(far - far_flat) < 2


# ---- the close-up comparison ----------------------------------------------------------------
def _stills(style):
    frames = {s: close_up_frame(s) for s in SPRINGS}
    cam = R.Camera.resolve("close_up", MESH.bounds, W / H, frames[20].bodies)
    with R.Renderer(W, H, style=style) as r:
        return {s: r.render(f, cam).copy() for s, f in frames.items()}


def test_close_up_ssim_tells_the_springs_apart():
    # the stills of the renders' close-up (Style.close_up, one camera): spring 10 against 40
    stills = _stills(R.Style.close_up())
    s = {(a, b): compare.ssim(stills[a], stills[b]) for a, b in ((10, 40), (20, 40), (10, 20))}
    plain = _stills(R.Style())
    p = compare.ssim(plain[10], plain[40])
    print("close-up SSIM " + ", ".join(f"{a} vs {b}: {v:.3f}" for (a, b), v in s.items()))
    print(f"and with the paper's shading (no relief, no wireframe), 10 vs 40: {p:.3f}")
    assert s[(10, 40)] < 0.9
    assert s[(10, 40)] < min(s[(20, 40)], s[(10, 20)])
    assert s[(10, 40)] < p  # the close-up style shows the difference more


def _rim_row(frame, cam, r):
    """The image row where the view ray grazes the dent's near rim, in the column through
    the body: the grid column x = 0 (the body's) is a polyline of vertices (z, y); the
    point of it in front of the body whose segment the ray from the eye meets at the
    smallest angle is where the wall turns out of sight (a luminance edge)."""
    ix = MESH.shape[0] // 2
    p = frame.vertices[ix * MESH.shape[1] : (ix + 1) * MESH.shape[1]].astype(np.float64)
    zb = frame.bodies["position"][-1, 2]
    front = p[(p[:, 2] < zb - 0.5) & (p[:, 2] > zb - 3.0)]  # in front of the body, in the dent
    eye = np.asarray(cam.eye)
    angles = []
    for a, b in itertools.pairwise(front):
        seg = (b - a) / np.linalg.norm(b - a)  # towards the body
        ray = (a - eye) / np.linalg.norm(a - eye)
        # the angle of the surface below the ray, in the vertical plane x = 0
        angles.append(math.atan2(ray[1], ray[2]) - math.atan2(seg[1], seg[2]))
    k = int(np.argmax(angles))  # the wall falls away from the ray most steeply here
    return float(r.project(front[k : k + 1], cam)[0, 1]), math.degrees(angles[k])


def test_the_dents_rim_is_a_luminance_edge_where_the_grid_puts_it():
    # relief shading alone (no wireframe lines to make edges), the camera straight from the
    # open side so that the column through the body is the grid's column x = 0
    spec = R.CloseUp(azimuth=0.0)
    found = {}
    with R.Renderer(W, H, style=R.Style.close_up(wireframe=0.0)) as r:
        for s in (10, 40, None):
            f = close_up_frame(10 if s is None else s)
            if s is None:  # flat water under the same body
                f = R.Frame.of(f, vertices=np.asarray(MESH.rest, np.float32))
            cam = spec.camera(f.bodies, W / H)
            lum = _lum(r.render(f, cam))
            (col, _), *_ = np.round(r.project(f.bodies["position"][-1:], cam)).astype(int)
            body_bottom = r.project(f.bodies["position"][-1:] - [[0, 0.5, 0]], cam)[0, 1]
            prof = lum[:, col - 1 : col + 2].mean(1)
            lo = int(body_bottom) + 3  # the water just below the body's silhouette
            peak = lo + int(np.argmax(prof[lo : lo + 40]))
            step = prof[peak] - prof[peak : peak + 20].min()  # the band's fall outwards
            rim = _rim_row(f, cam, r) if s is not None else (float("nan"), 0.0)
            found[s] = (peak, step, *rim)
            print(
                f"spring {s}: luminance peak at row {peak}, step {step:.0f}; "
                f"rim at row {rim[0]:.1f} (view angle {rim[1]:.1f} deg)"
            )
    # spring 10: the wall falls away more steeply than the view ray (an angle >= 0, within
    # the polyline's resolution): the rim hides it, and the band's edge is where it is
    peak, step, rim_row, angle = found[10]
    assert angle > -3.0
    assert step > 30 and abs(peak - rim_row) <= 4, found[10]
    # spring 40: a shallower dent whose wall stays in view, a weaker band
    assert found[40][3] < -8.0 and found[40][1] < step - 8
    assert found[None][1] < 10  # flat water under the same body: no edge at all


def _update_frames():  # pragma: no cover - run by hand
    from jaxwater import figures
    from jaxwater._io import atomic_path

    arrays = {}
    for s in SPRINGS:
        f = figures.close_up_frame(float(s))
        arrays[f"spring{s}/vertices"] = f.vertices
        arrays[f"spring{s}/t"] = np.float64(f.t)
        for k, a in f.bodies.items():
            arrays[f"spring{s}/bodies/{k}"] = a
    with atomic_path(FRAMES) as tmp:
        np.savez_compressed(tmp, **arrays)
    print("wrote", FRAMES)


if __name__ == "__main__" and "--update" in sys.argv:  # pragma: no cover
    _update_frames()
