"""Which water triangles need the foam and ripple terms of the water shader (numpy only).

Part of `jaxwater.render`. llvmpipe (Mesa's CPU rasteriser) runs both sides of every
branch in a shader, so leaving a term out of a pixel only pays as a separately compiled
program. The renderer draws each water triangle with the cheapest variant whose pixels are
exactly those of the full shader; the tests here are conservative (a triangle that might
show the term gets it):

* foam is ``smoothstep(f, f + aa, noise)`` with ``f = saturate(thickness / foam_distance) *
  foam_amount``: 0 wherever the water's thickness (scene eye depth - water eye depth) is at
  least ``foam_distance * max_noise / foam_amount``. Along a camera ray the eye depth grows
  by ``|PQ| cos(ray, forward)``, so that thickness is guaranteed where the triangle is
  farther than ``reach = threshold / min cos`` from every opaque surface: the bodies
  (bounding spheres) and the floor (only its flat bottom lies within ``reach``).
* ripples come from the ripple layer, which is 0 outside the rings' quads (plus the
  layer's bilinear footprint).
"""

from __future__ import annotations

import numpy as np

from ._bodies import BOX, CAPSULE

__all__ = ["FOAM", "RIPPLES", "body_radii", "water_classes"]

FOAM, RIPPLES = 1, 2


def body_radii(bodies) -> np.ndarray:
    """Bounding-sphere radius (N,) of each body in a checked body dict (world units)."""
    size = np.asarray(bodies["size"], np.float64)
    kind = np.asarray(bodies["kind"])
    r = np.abs(size[:, 0])
    r = np.where(kind == CAPSULE, r + np.abs(size[:, 1]), r)
    return np.where(kind == BOX, np.linalg.norm(size, axis=1), r)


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


def water_classes(
    positions,
    triangles,
    *,
    reach: float,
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
            show foam; ``inf`` gives every triangle foam.
        floor, bounds: the `Floor` and the pool bounds (x0, x1, z0, z1) it was built for.
        bodies: a checked body dict (inactive bodies are ignored) or None.
        rings: (R, 4) [x0, z0, x1, z1] world rectangles outside which the ripple layer
            reads 0 (already grown by its filter footprint), or None.
        ring_grid: (origin (2,), cell size, shape (2,)) of the cell grid for ``rings``.
    """
    p = np.asarray(positions, np.float64)
    tri = np.asarray(triangles)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    # (T, 3) bounding boxes (elementwise over the corners: reductions over a length-3 axis
    # are several times slower in numpy)
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    cls = np.zeros(len(tri), np.uint8)
    if not np.isfinite(reach):
        cls |= FOAM
    else:
        x0, x1, z0, z1 = bounds
        wall = floor.wall
        # the flat bottom: inside the walls and past the shore's ramp
        zlo = z0 + max(wall, floor.shore)
        flat = (
            (lo[:, 0] >= x0 + wall + reach)
            & (hi[:, 0] <= x1 - wall - reach)
            & (lo[:, 2] >= zlo + reach)
            & (hi[:, 2] <= z1 - wall - reach)
            & (lo[:, 1] + floor.depth >= reach)
        )
        near = ~flat
        if bodies is not None and len(bodies["kind"]):
            act = np.asarray(bodies.get("active", np.ones(len(bodies["kind"]), bool)), bool)
            c = np.asarray(bodies["position"], np.float64)[act]
            r = body_radii(bodies)[act] + reach
            for ci, ri in zip(c, r, strict=True):  # a handful of bodies
                d = np.maximum(np.maximum(lo - ci, ci - hi), 0.0)
                near |= (d * d).sum(axis=1) < ri * ri
        cls[near] |= FOAM
    if rings is not None and len(rings):
        origin, cell, shape = ring_grid
        cls[_covered(lo[:, [0, 2]], hi[:, [0, 2]], rings, origin, cell, shape)] |= RIPPLES
    return cls
