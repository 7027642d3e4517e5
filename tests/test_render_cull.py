"""Tests of jaxwater.render._cull: which water triangles get the foam / ripple shader terms.

Numpy only (no OpenGL): the classes against brute-force geometry. That the split leaves the
rendered pixels unchanged is tested on real frames in test_render.py.
"""

from __future__ import annotations

import numpy as np

import jaxwater as jw
from jaxwater.render import Floor
from jaxwater.render._cull import FOAM, RIPPLES, body_radii, water_classes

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


def _surface_points(floor, bodies):
    """Dense samples of the opaque surfaces near the pool, to measure distances by brute
    force: the floor (its height field on a 0.1 grid, and 0.005 apart across each steep
    wall) and the bodies' surfaces (sphere, capsule, box). Returns (floor (N, 3), bodies)."""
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
    xz = np.concatenate(xz)
    floor_pts = np.c_[xz[:, 0], floor.height(BOUNDS, xz[:, 0], xz[:, 1]), xz[:, 1]]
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


def test_plain_triangles_are_out_of_reach_of_every_surface():
    from scipy.spatial import cKDTree

    reach = 0.6
    floor, bodies = Floor(), _bodies()
    cls = water_classes(P, TRIS, reach=reach, floor=floor, bounds=BOUNDS, bodies=bodies)
    tree = cKDTree(np.concatenate(_surface_points(floor, bodies)))
    # 28 points on each triangle (a barycentric grid 1/6 apart, ~0.04 world units)
    i, j = np.meshgrid(np.arange(7), np.arange(7))
    keep = i + j <= 6
    w = np.stack([i[keep], j[keep], 6 - i[keep] - j[keep]], -1) / 6.0
    samples = np.einsum("sk,tkd->tsd", w, P[TRIS])
    dist = tree.query(samples.reshape(-1, 3))[0].reshape(len(TRIS), -1).min(1)
    plain = (cls & FOAM) == 0
    print(
        f"plain {plain.mean():.2f}; closest plain triangle {dist[plain].min():.3f}, reach {reach}"
    )
    assert dist[plain].min() >= reach - 0.02  # conservative (0.02: the sampling's spacing)
    # and not far more than needed: most triangles well beyond the reach are plain (the
    # bodies' bounding spheres and the wall band are loose on purpose: a tighter cover,
    # spheres along a capsule and the walls' planes, measured no faster per frame)
    assert plain[dist > 2 * reach + 0.75].mean() > 0.8
    assert 0.3 < plain.mean() < 0.8 and not (cls & RIPPLES).any()


def test_inactive_bodies_shallow_floor_shore_and_no_reach():
    body = _bodies() | {"active": np.array([False, False, False])}
    base = water_classes(P, TRIS, reach=0.6, floor=Floor(), bounds=BOUNDS)
    off = water_classes(P, TRIS, reach=0.6, floor=Floor(), bounds=BOUNDS, bodies=body)
    np.testing.assert_array_equal(base, off)  # an inactive body is not drawn
    shallow = water_classes(P, TRIS, reach=0.6, floor=Floor(depth=0.5), bounds=BOUNDS)
    assert (shallow & FOAM).all()  # the bottom itself is within reach
    shore = water_classes(P, TRIS, reach=0.6, floor=Floor(shore=5.0), bounds=BOUNDS)
    lo, _ = _boxes()
    assert (shore[lo[:, 2] < BOUNDS[2] + 5.0 + 0.6] & FOAM).all()
    assert (shore & FOAM).sum() > (base & FOAM).sum()
    assert (water_classes(P, TRIS, reach=np.inf, floor=Floor(), bounds=BOUNDS) == FOAM).all()


def test_bounding_radii():
    b = {
        "kind": np.array([0, 1, 2]),
        "size": np.array([[0.5, 0, 0], [0.4, 1.5, 0], [1.0, 2.0, 2.0]]),
    }
    np.testing.assert_allclose(body_radii(b), [0.5, 1.9, 3.0])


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
