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


def _sphere(x, z, r):
    return {
        "kind": np.array([0]),
        "position": np.array([[x, 0.0, z]]),
        "size": np.array([[r, 0.0, 0.0]]),
    }


def test_foam_only_near_walls_and_bodies():
    reach = 0.6
    floor = Floor()
    cls = water_classes(P, TRIS, reach=reach, floor=floor, bounds=BOUNDS, bodies=_sphere(2, 3, 1))
    lo, hi = _boxes()
    x0, x1, z0, z1 = BOUNDS
    edge = floor.wall + reach
    from_wall = np.minimum.reduce([lo[:, 0] - x0, x1 - hi[:, 0], lo[:, 2] - z0, z1 - hi[:, 2]])
    d_body = np.linalg.norm(np.maximum(np.maximum(lo - [2, 0, 3], [2, 0, 3] - hi), 0), axis=1)
    want = (from_wall < edge) | (d_body < 1 + reach)
    np.testing.assert_array_equal((cls & FOAM) > 0, want)
    assert 0.2 < want.mean() < 0.6 and not (cls & RIPPLES).any()


def test_inactive_bodies_shallow_floor_shore_and_no_reach():
    body = _sphere(0, 0, 1) | {"active": np.array([False])}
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
