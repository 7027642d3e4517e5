"""Tests of jaxwater.render._cull: which water triangles get the foam / ripple shader terms.

No OpenGL: the classes against brute-force geometry. That the split leaves the rendered
pixels unchanged is tested on real frames in test_render.py.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import jaxwater as jw
from jaxwater.render import Floor
from jaxwater.render._cull import FOAM, RIPPLES, body_boxes, water_classes
from jaxwater.render._geometry import floor_mesh

MESH = jw.grid_mesh((15.0, 20.0), 0.5)
P = np.asarray(MESH.rest, np.float64)
TRIS = np.asarray(MESH.triangles)
BOUNDS = tuple(float(b) for b in MESH.bounds)


def _boxes():
    p = P[TRIS]
    return p.min(1), p.max(1)


def _bodies():
    """A sphere, a long capsule turned 30 degrees about y, and a flat box, at the water line."""
    c, sn = np.cos(np.pi / 12), np.sin(np.pi / 12)  # half of 30 degrees
    return {
        "kind": np.array([0, 1, 2]),
        "position": np.array([[2.0, 0.1, 3.0], [-2.0, -0.2, -4.0], [3.0, 0.0, -6.0]]),
        "quaternion": np.array([[1.0, 0, 0, 0], [c, 0, sn, 0], [1.0, 0, 0, 0]]),
        "size": np.array([[1.0, 0, 0], [0.5, 2.5, 0], [1.5, 0.4, 0.6]]),
        "active": np.array([True, True, True]),
    }


def _mesh_height(floor, x, z):
    """Height of the floor's drawn mesh (not `Floor.height`: the two differ where a shore
    ramp meets a wall) at world (x, z), by barycentric interpolation in its triangles."""
    verts, tris = floor_mesh(floor, BOUNDS)
    t = verts[:, :3].astype(np.float64)[tris]  # (T, 3 corners, xyz)
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    det = (b[:, 2] - c[:, 2]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 2] - c[:, 2])
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    out = np.empty(len(x))
    for s in range(0, len(x), 8192):  # in chunks: (points, triangles) arrays
        px, pz = x[s : s + 8192, None], z[s : s + 8192, None]
        wa = ((b[:, 2] - c[:, 2]) * (px - c[:, 0]) + (c[:, 0] - b[:, 0]) * (pz - c[:, 2])) / det
        wb = ((c[:, 2] - a[:, 2]) * (px - c[:, 0]) + (a[:, 0] - c[:, 0]) * (pz - c[:, 2])) / det
        wc = 1.0 - wa - wb
        inside = ok & (wa >= -1e-9) & (wb >= -1e-9) & (wc >= -1e-9)
        assert inside.any(axis=1).all()
        k = inside.argmax(axis=1)
        i = np.arange(len(k))
        out[s : s + 8192] = wa[i, k] * a[k, 1] + wb[i, k] * b[k, 1] + wc[i, k] * c[k, 1]
    return out


def _surface_points(floor, bodies):
    """Dense samples of the opaque surfaces near the pool, to measure distances by brute
    force: the floor's drawn mesh (on a 0.1 grid, and 0.005 apart across each steep wall and
    0.02 over a shore ramp) and the bodies' surfaces (sphere, capsule, box). Returns
    (floor (N, 3), bodies)."""
    from jaxwater.render._bodies import rotation_matrices

    x0, x1, z0, z1 = BOUNDS
    X, Z = np.meshgrid(np.arange(x0 - 1, x1 + 1, 0.1), np.arange(z0 - 1, z1 + 1, 0.1))
    xz = [np.c_[X.ravel(), Z.ravel()]]
    across = np.arange(-0.05, floor.wall + 0.05, 0.005)
    for lo_, hi_, fixed, sign, axis in (
        (z0, z1, x0, 1, 0),
        (z0, z1, x1, -1, 0),
        (x0, x1, z0, 1, 1),
        (x0, x1, z1, -1, 1),
    ):
        A, T = np.meshgrid(fixed + sign * across, np.arange(lo_, hi_, 0.03))
        xz.append(np.c_[A.ravel(), T.ravel()] if axis == 0 else np.c_[T.ravel(), A.ravel()])
    if floor.shore:
        X, Z = np.meshgrid(np.arange(x0, x1, 0.02), np.arange(z0, z0 + floor.shore + 0.05, 0.02))
        xz.append(np.c_[X.ravel(), Z.ravel()])
    xz = np.concatenate(xz)
    floor_pts = np.c_[xz[:, 0], _mesh_height(floor, xz[:, 0], xz[:, 1]), xz[:, 1]]
    rng = np.random.default_rng(1)
    n = 20000
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    q = bodies["quaternion"] / np.linalg.norm(bodies["quaternion"], axis=1)[:, None]
    pts = []
    for k, pos, size, r in zip(
        bodies["kind"], bodies["position"], bodies["size"], rotation_matrices(q), strict=True
    ):
        if k == 0:
            local = size[0] * u
        elif k == 1:  # two half spheres and the band between them
            caps = size[0] * u + np.c_[np.sign(u[:, 0]) * size[1], np.zeros((n, 2))]
            t, ang = rng.uniform(-size[1], size[1], n), rng.uniform(0, 2 * np.pi, n)
            local = np.concatenate([caps, np.c_[t, size[0] * np.cos(ang), size[0] * np.sin(ang)]])
        else:  # points on the six faces
            local = rng.uniform(-1, 1, (3 * n, 3))
            face = rng.integers(0, 3, 3 * n)
            local[np.arange(3 * n), face] = np.sign(local[np.arange(3 * n), face])
            local *= size
        pts.append(pos + local @ r.T)
    return floor_pts, np.concatenate(pts)


@functools.cache
def _surface_tree(floor):
    """A k-d tree of `_surface_points(floor, _bodies())` (built once per floor)."""
    from scipy.spatial import cKDTree

    # (unbalanced and not compacted: ~10x faster to build and 2x to query for this cloud)
    pts = np.concatenate(_surface_points(floor, _bodies()))
    return cKDTree(pts, balanced_tree=False, compact_nodes=False)


@pytest.mark.parametrize(
    "floor", [Floor(), Floor(shore=5.0), Floor(depth=2.5, wall=1.5)], ids=["pool", "shore", "slope"]
)
@pytest.mark.parametrize("per_triangle", [False, True], ids=["one reach", "per triangle"])
def test_plain_triangles_are_out_of_reach_of_every_surface(floor, per_triangle):
    # the water as drawn: waves up to 0.3 high, so triangles tilt and crests rise
    p = P.copy()
    p[:, 1] += 0.3 * np.sin(0.9 * p[:, 0] + 0.4 * p[:, 2])
    if per_triangle:  # as for a perspective camera: each triangle's own reach
        reach = np.random.default_rng(3).uniform(0.4, 0.8, len(TRIS))
    else:
        reach = np.full(len(TRIS), 0.6)
    bodies = _bodies()
    cls = water_classes(
        p, TRIS, reach=reach if per_triangle else 0.6, floor=floor, bounds=BOUNDS, bodies=bodies
    )
    tree = _surface_tree(floor)
    # 28 points on each triangle (a barycentric grid 1/6 apart, ~0.04 world units)
    i, j = np.meshgrid(np.arange(7), np.arange(7))
    keep = i + j <= 6
    w = np.stack([i[keep], j[keep], 6 - i[keep] - j[keep]], -1) / 6.0
    samples = np.einsum("sk,tkd->tsd", w, p[TRIS])
    # (distances past 2.5 come back as inf: far beyond every reach here)
    dist = tree.query(samples.reshape(-1, 3), distance_upper_bound=2.5, workers=2)[0]
    dist = dist.reshape(len(TRIS), -1).min(1)
    plain = (cls & FOAM) == 0
    print(
        f"plain {plain.mean():.2f}; closest plain triangle {(dist - reach)[plain].min():+.3f}; "
        f"plain beyond reach + 1: {plain[dist > reach + 1.0].mean():.3f}"
    )
    assert (dist[plain] >= reach[plain] - 0.02).all()  # conservative (0.02: the sampling)
    # and tight: nearly every triangle clear of the surfaces by a few grid cells is plain
    assert plain[dist > reach + 1.0].mean() > 0.9
    assert 0.3 < plain.mean() < 0.9 and not (cls & RIPPLES).any()


def test_inactive_bodies_shallow_floor_shore_and_no_reach():
    body = _bodies() | {"active": np.array([False, False, False])}
    base = water_classes(P, TRIS, reach=0.6, floor=Floor(), bounds=BOUNDS)
    off = water_classes(P, TRIS, reach=0.6, floor=Floor(), bounds=BOUNDS, bodies=body)
    np.testing.assert_array_equal(base, off)  # an inactive body is not drawn
    shallow = water_classes(P, TRIS, reach=0.6, floor=Floor(depth=0.5), bounds=BOUNDS)
    assert (shallow & FOAM).all()  # the bottom itself is within reach
    shore = water_classes(P, TRIS, reach=0.6, floor=Floor(shore=5.0), bounds=BOUNDS)
    lo, _ = _boxes()
    assert (shore[lo[:, 2] < BOUNDS[2] + 1.0] & FOAM).all()  # where the ramp meets the water
    assert (shore & FOAM).sum() > (base & FOAM).sum()
    # pools whose mesh has its breaks elsewhere fall back to the flat bottom's rectangle
    narrow = water_classes(P, TRIS, reach=0.6, floor=Floor(wall=9.0), bounds=BOUNDS)
    far = water_classes(P, TRIS, reach=0.6, floor=Floor(shore=30.0), bounds=BOUNDS)
    assert (narrow & FOAM).all() and (far & FOAM).all()
    assert (water_classes(P, TRIS, reach=np.inf, floor=Floor(), bounds=BOUNDS) == FOAM).all()
    lots = np.full(len(TRIS), np.inf)
    assert (water_classes(P, TRIS, reach=lots, floor=Floor(), bounds=BOUNDS) == FOAM).all()


def test_body_boxes_hold_the_drawn_bodies():
    b = _bodies()
    _, pts = _surface_points(Floor(), b)
    lo, hi = body_boxes(b)
    n = len(pts) // 6  # sphere n, capsule 2n, box 3n points (see _surface_points)
    assert len(lo) == 3
    for part, k in ((pts[:n], 0), (pts[n : 3 * n], 1), (pts[3 * n :], 2)):
        assert (part >= lo[k] - 1e-9).all() and (part <= hi[k] + 1e-9).all()
        # and tight: the samples reach each face of the box
        np.testing.assert_allclose(part.min(0), lo[k], atol=0.05)
        np.testing.assert_allclose(part.max(0), hi[k], atol=0.05)


def test_ripple_cells_cover_every_overlapping_triangle():
    rng = np.random.default_rng(0)
    c = rng.uniform([-7, -9], [7, 9], (30, 2))
    e = rng.uniform(0.2, 1.5, 30)
    rings = np.c_[c - e[:, None], c + e[:, None]]
    cell = 22.0 / 64
    grid = (np.array([-8.5, -11.0]), cell, (50, 65))
    cls = water_classes(
        P, TRIS, reach=np.inf, floor=Floor(), bounds=BOUNDS, rings=rings, ring_grid=grid
    )
    lo, hi = _boxes()
    lo, hi = lo[:, [0, 2]], hi[:, [0, 2]]

    def overlap(pad):
        a = (lo[:, None] <= rings[None, :, 2:] + pad) & (hi[:, None] >= rings[None, :, :2] - pad)
        return a.all(-1).any(-1)

    got = (cls & RIPPLES) > 0
    assert got[overlap(0.0)].all()  # conservative: every overlapping triangle reads the layer
    assert not got[~overlap(cell)].any()  # and none more than a cell away
    assert 0.05 < got.mean() < 0.9
