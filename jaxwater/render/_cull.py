"""Which water triangles need the foam and ripple terms of the water shader.

Part of `jaxwater.render`. llvmpipe (Mesa's CPU rasteriser) runs both sides of every
branch in a shader, so leaving a term out of a pixel only pays as a separately compiled
program. The renderer draws each water triangle with the cheapest variant whose pixels are
exactly those of the full shader; the tests here are conservative (a triangle that might
show the term gets it):

* foam is ``smoothstep(f, f + aa, noise)`` with ``f = saturate(thickness / foam_distance) *
  foam_amount``: 0 wherever the water's thickness (scene eye depth - water eye depth) is at
  least ``foam_distance * max_noise / foam_amount``. Along a camera ray the eye depth grows
  by ``|PQ| cos(ray, forward)``, so that thickness is guaranteed where the triangle is
  farther than ``reach = threshold / cos`` from every opaque surface (``cos``: the smallest
  over the triangle's corners, which bounds it over the whole triangle, the rays within a
  given angle of the view axis forming a convex cone). The opaque surfaces:
  - the floor, whose mesh is exactly the pool's planes (`Floor.height` is piecewise
    linear and `floor_mesh` has its edges at the breaks): a triangle's distance to each
    plane is bounded below by the smallest signed distance of its bounding box's corners,
    the rim is at least the box's distance to the pool's outline away, and the mesh cells
    where a shore ramp meets a wall (whose diagonal need not follow the crease) count as
    solid boxes;
  - the bodies, by their axis-aligned bounding boxes (a capsule's segment plus its radius,
    a box's rotated half extents).
* ripples come from the ripple layer, which is 0 outside the rings' quads (plus the
  layer's bilinear footprint).

`water_classes` is the rule; `water_variants` applies it to a frame.
"""

from __future__ import annotations

import math

import numpy as np

from .._kinds import BOX, CAPSULE
from ._bodies import rotation_matrices

__all__ = ["FOAM", "RIPPLES", "body_boxes", "water_classes", "water_variants"]

FOAM, RIPPLES = 1, 2


def _covered(lo, hi, rects, origin, cell, shape) -> np.ndarray:
    """(T,) bool: does box [lo, hi] (T, 2) overlap any rectangle (R, 4) [x0, z0, x1, z1]?

    Both are snapped outwards to a grid of ``cell``-sized cells from ``origin`` with
    ``shape`` cells (everything outside it clamps to the border cells), and answered from a
    summed-area table of the cells the rectangles touch: O(T + R + cells).
    """
    n = np.asarray(shape)

    def idx(xz):
        return np.clip(np.floor((xz - origin) / cell).astype(np.int64), 0, n - 1)

    a, b = idx(rects[:, 0:2]), idx(rects[:, 2:4])
    diff = np.zeros((n[0] + 1, n[1] + 1), np.int64)
    np.add.at(diff, (a[:, 0], a[:, 1]), 1)
    np.add.at(diff, (b[:, 0] + 1, a[:, 1]), -1)
    np.add.at(diff, (a[:, 0], b[:, 1] + 1), -1)
    np.add.at(diff, (b[:, 0] + 1, b[:, 1] + 1), 1)
    hit = (diff.cumsum(0).cumsum(1)[: n[0], : n[1]] > 0).astype(np.int64)
    sat = np.zeros((n[0] + 1, n[1] + 1), np.int64)
    sat[1:, 1:] = hit.cumsum(0).cumsum(1)
    i0, i1 = idx(lo), idx(hi) + 1
    total = sat[i1[:, 0], i1[:, 1]] - sat[i0[:, 0], i1[:, 1]] - sat[i1[:, 0], i0[:, 1]]
    return (total + sat[i0[:, 0], i0[:, 1]]) > 0


def body_boxes(bodies) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding boxes (lo, hi), each (N, 3), of the bodies of a checked body
    dict (world units), as the renderer draws them: a sphere's radius, a capsule's segment
    (half-length ``size[1]`` along its local x) plus its radius, a box's half extents."""
    c = np.asarray(bodies["position"], np.float64)
    size = np.abs(np.asarray(bodies["size"], np.float64))
    kind = np.asarray(bodies["kind"])
    q = np.asarray(bodies["quaternion"], np.float64)
    rot = np.abs(rotation_matrices(q / np.maximum(np.linalg.norm(q, axis=1), 1e-12)[:, None]))
    ext = np.repeat(size[:, :1], 3, axis=1)  # spheres
    cap = kind == CAPSULE
    ext[cap] += rot[cap, :, 0] * size[cap, 1:2]
    box = kind == BOX
    ext[box] = np.einsum("nij,nj->ni", rot[box], size[box])
    return c - ext, c + ext


def _box_gap(lo, hi, blo, bhi) -> np.ndarray:
    """(T,) distance between boxes [lo, hi] (T, 3) and one box [blo, bhi] (3,)."""
    d = np.maximum(np.maximum(blo - hi, lo - bhi), 0.0)
    return np.sqrt((d * d).sum(axis=1))


FLAT, WALLS, SHORE = 0, 1, 2  # how `_floor_clear` tests a floor (see _floor_planes)


def _floor_planes(floor, bounds) -> tuple:
    """How the floor's mesh is tested: (mode, w, k, s, kk, ss). mode FLAT: the mesh's breaks are not where Floor.height has them, only the flat
    bottom counts as clear; WALLS: the four wall planes (slope k, s = sqrt(1 + k^2)) of
    walls w wide; SHORE: those and the shore ramp's plane (slope kk, ss = sqrt(1 + kk^2))."""
    x0, x1, z0, z1 = (float(b) for b in bounds)
    w = min(floor.wall, 0.5 * (x1 - x0), 0.5 * (z1 - z0))
    ramp = floor.shore > 0 and z0 + floor.shore < z1 - w
    k = (floor.depth + floor.rim_height) / floor.wall
    kk = (floor.depth + floor.rim_height) / floor.shore if ramp else 0.0
    if w < floor.wall or (floor.shore > 0 and not ramp):
        mode = FLAT
    else:
        mode = SHORE if ramp else WALLS
    return mode, w, k, math.sqrt(1.0 + k * k), kk, math.sqrt(1.0 + kk * kk)


def _active_boxes(bodies) -> tuple[np.ndarray, np.ndarray]:
    """`body_boxes` of the active bodies of a checked body dict (or None): (B, 3) each."""
    if bodies is None or not len(bodies["kind"]):
        return np.zeros((0, 3)), np.zeros((0, 3))
    act = np.asarray(bodies.get("active", np.ones(len(bodies["kind"]), bool)), bool)
    return body_boxes(
        {k: np.asarray(bodies[k])[act] for k in ("kind", "position", "quaternion", "size")}
    )


def _floor_clear(lo, hi, reach, floor, bounds) -> np.ndarray:
    """(T,) bool: is every point of each box [lo, hi] at least ``reach`` (scalar or (T,))
    from the floor's mesh? (See the module docstring.)"""
    x0, x1, z0, z1 = (float(b) for b in bounds)
    mode, w, k, s, kk, ss = _floor_planes(floor, bounds)
    if mode == FLAT:
        # a pool narrower than its walls or a ramp past the far wall: the mesh's breaks are
        # not where Floor.height has them, so only the flat bottom is clear
        zlo = z0 + max(floor.wall, floor.shore)
        return (
            (lo[:, 0] >= x0 + floor.wall + reach)
            & (hi[:, 0] <= x1 - floor.wall - reach)
            & (lo[:, 2] >= zlo + reach)
            & (hi[:, 2] <= z1 - floor.wall - reach)
            & (lo[:, 1] + floor.depth >= reach)
        )
    inside = (lo[:, 0] - x0, x1 - hi[:, 0], lo[:, 2] - z0, z1 - hi[:, 2])
    ok = lo[:, 1] + floor.depth >= reach  # the bottom
    # the rim lies outside the pool's outline
    ok &= np.minimum(np.minimum(inside[0], inside[1]), np.minimum(inside[2], inside[3])) >= reach
    # each wall's plane, y = rim - k * (distance inside from that wall)
    for d in inside:
        ok &= (lo[:, 1] - floor.rim_height + k * d) / s >= reach
    if mode == SHORE:
        # the shore's plane, y = -depth + K * (z0 + shore - z), and the cells where it meets
        # the side walls, as solid boxes
        ok &= (lo[:, 1] + floor.depth - kk * (z0 + floor.shore - lo[:, 2])) / ss >= reach
        ys, zs = (-floor.depth, floor.rim_height), (z0, z0 + floor.shore)
        for xs in ((x0, x0 + w), (x1 - w, x1)):
            blo, bhi = np.array([xs[0], ys[0], zs[0]]), np.array([xs[1], ys[1], zs[1]])
            ok &= _box_gap(lo, hi, blo, bhi) >= reach
    return ok


def water_classes(
    positions,
    triangles,
    *,
    reach,
    floor=None,
    bounds=None,
    bodies=None,
    rings=None,
    ring_grid=None,
) -> np.ndarray:
    """Shader variant per water triangle: FOAM | RIPPLES bits, (T,) uint8.

    Args:
        positions: (V, 3) water positions as drawn (waves included), world units.
        triangles: (T, 3) int vertex indices.
        reach: distance (world units) from an opaque surface within which a triangle may
            show foam, one for all triangles or (T,) one each; ``inf`` gives foam.
        floor, bounds: the `Floor` and the pool bounds (x0, x1, z0, z1) it was built for.
        bodies: a checked body dict (inactive bodies are ignored) or None.
        rings: (R, 4) [x0, z0, x1, z1] world rectangles outside which the ripple layer
            reads 0 (already grown by its filter footprint), or None.
        ring_grid: (origin (2,), cell size, shape (2,)) of the cell grid for ``rings``.
    """
    p = np.asarray(positions, np.float64)
    tri = np.asarray(triangles)
    # (take with contiguous index columns: ~4x faster than fancy indexing by tri[:, j])
    a, b, c = (p.take(np.ascontiguousarray(tri[:, j], np.intp), axis=0) for j in range(3))
    # (T, 3) bounding boxes (elementwise over the corners: reductions over a length-3 axis
    # are several times slower in numpy)
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    cls = np.zeros(len(tri), np.uint8)
    reach = np.asarray(reach, np.float64)
    if reach.ndim == 0 and not np.isfinite(reach):
        cls |= FOAM
    else:
        clear = _floor_clear(lo, hi, reach, floor, bounds)
        blo, bhi = _active_boxes(bodies)  # (B, 3): all bodies at once, squared gaps
        if len(blo):
            d = np.maximum(np.maximum(blo[None] - hi[:, None], lo[:, None] - bhi[None]), 0.0)
            # (the sum in this order, as the compiled form adds them)
            gap2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]
            clear &= gap2.min(axis=1) >= reach * reach
        cls[~clear] |= FOAM
    if rings is not None and len(rings):
        origin, cell, shape = ring_grid
        cls[_covered(lo[:, [0, 2]], hi[:, [0, 2]], rings, origin, cell, shape)] |= RIPPLES
    return cls


def water_variants(
    positions, triangles, cam, style, foam_max, floor, bounds, bodies, rings, ripple_rect
) -> np.ndarray:
    """`water_classes` of one frame: each water triangle's variant, (T,) uint8.

    Args:
        positions: (V, 3) float64 water positions as drawn (waves included).
        triangles: (T, 3) int vertex indices.
        cam: the frame's `Camera`; style: its `Style`; foam_max: the foam noise's largest
            value (plus a filter step); floor, bounds: the `Floor` and the pool.
        bodies: the checked body dict or None.
        rings: (R, 4) [x0, z0, x1, z1] world rectangles outside which the ripple layer reads
            0, or None; ripple_rect: the layer's (x0, z0, size_x, size_z), which a grid of
            64 cells along its longer side covers for the rings' test.
    """
    # the thickness below which foam can show, plus a margin for depth precision
    thin = style.foam_distance * foam_max / style.foam_amount
    if foam_max >= style.foam_amount:
        reach = math.inf
    elif cam.ortho:  # every ray is the view axis
        reach = thin * 1.05 + 0.05
    else:  # each triangle's most oblique corner ray (see the module docstring)
        d = positions - np.asarray(cam.eye, np.float64)
        cos_v = (d @ np.asarray(cam.forward, np.float64)) / np.maximum(
            np.linalg.norm(d, axis=1), 1e-12
        )
        cos_t = cos_v[triangles].min(axis=1)
        reach = np.where(cos_t > 1e-3, thin / np.maximum(cos_t, 1e-3) * 1.05 + 0.05, np.inf)
    x0, z0, sx, sz = ripple_rect
    cell = max(sx, sz) / 64.0
    grid = (np.array([x0, z0]), cell, (int(sx / cell) + 1, int(sz / cell) + 1))
    return water_classes(
        positions,
        triangles,
        reach=reach,
        floor=floor,
        bounds=bounds,
        bodies=bodies,
        rings=rings,
        ring_grid=grid,
    )
