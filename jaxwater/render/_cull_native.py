"""`_cull.water_classes` as one compiled loop over the triangles (numba).

Part of `jaxwater.render`. The variant sort runs on the main thread between the opaque pass
and the water pass, while the rasteriser's threads have little to do: at 1280x720 its numpy
form took ~1.3 ms a frame (dozens of array operations of a few thousand elements, each
mostly overhead), the same loop compiled takes a few hundredths of that. It computes what
`_cull.water_classes_reference` computes, with the same floating-point operations in the same
order (no fastmath), so the classes are the same bit for bit (tests/test_render_cull.py
compares them). ``JAXWATER_NATIVE=0`` in the environment, or numba missing or failing to
compile (a warning says so), keeps the numpy form.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from ._cull import _floor_planes

__all__ = ["available", "water_classes_native"]

_KERNEL = None  # the compiled loop, once built; False when it cannot be


def _build():
    import numba

    jit = numba.njit(cache=True, error_model="numpy")

    @jit
    def kernel(p, tri, reach, fl, blo, bhi, rings, origin, cell, shape, foam_all, out):
        # fl: mode (_cull.FLAT 0, WALLS 1, SHORE 2), x0, x1, z0, z1, wall, depth, rim
        #     height, shore, then _floor_planes' w, k, s, kk, ss
        mode = int(fl[0])
        x0, x1, z0, z1, wall, depth, rim, shore = (
            fl[1],
            fl[2],
            fl[3],
            fl[4],
            fl[5],
            fl[6],
            fl[7],
            fl[8],
        )
        w, k, s, kk, ss = fl[9], fl[10], fl[11], fl[12], fl[13]
        zlo = z0 + max(wall, shore)
        nb = blo.shape[0]
        # the ring cells (as _cull._covered: rectangles snapped outwards to the cell grid,
        # everything outside it clamped to the border cells) as a summed-area table
        n0, n1 = shape[0], shape[1]
        nr = rings.shape[0]
        sat = np.zeros((n0 + 1, n1 + 1), np.int64)
        if nr:
            hit = np.zeros((n0, n1), np.int64)
            for r in range(nr):
                a0 = min(max(int(math.floor((rings[r, 0] - origin[0]) / cell)), 0), n0 - 1)
                a1 = min(max(int(math.floor((rings[r, 1] - origin[1]) / cell)), 0), n1 - 1)
                b0 = min(max(int(math.floor((rings[r, 2] - origin[0]) / cell)), 0), n0 - 1)
                b1 = min(max(int(math.floor((rings[r, 3] - origin[1]) / cell)), 0), n1 - 1)
                for i in range(a0, b0 + 1):
                    for j in range(a1, b1 + 1):
                        hit[i, j] = 1
            for i in range(n0):
                row = 0
                for j in range(n1):
                    row += hit[i, j]
                    sat[i + 1, j + 1] = sat[i, j + 1] + row
        for t in range(tri.shape[0]):
            ia, ib, ic = tri[t, 0], tri[t, 1], tri[t, 2]
            lo0 = min(min(p[ia, 0], p[ib, 0]), p[ic, 0])
            lo1 = min(min(p[ia, 1], p[ib, 1]), p[ic, 1])
            lo2 = min(min(p[ia, 2], p[ib, 2]), p[ic, 2])
            hi0 = max(max(p[ia, 0], p[ib, 0]), p[ic, 0])
            hi1 = max(max(p[ia, 1], p[ib, 1]), p[ic, 1])
            hi2 = max(max(p[ia, 2], p[ib, 2]), p[ic, 2])
            c = 0
            if foam_all:
                c = 1
            else:
                rt = reach[t]
                if mode == 0:
                    ok = (
                        (lo0 >= x0 + wall + rt)
                        and (hi0 <= x1 - wall - rt)
                        and (lo2 >= zlo + rt)
                        and (hi2 <= z1 - wall - rt)
                        and (lo1 + depth >= rt)
                    )
                else:
                    d0, d1, d2, d3 = lo0 - x0, x1 - hi0, lo2 - z0, z1 - hi2
                    ok = (lo1 + depth >= rt) and (min(min(d0, d1), min(d2, d3)) >= rt)
                    ok = ok and ((lo1 - rim + k * d0) / s >= rt)
                    ok = ok and ((lo1 - rim + k * d1) / s >= rt)
                    ok = ok and ((lo1 - rim + k * d2) / s >= rt)
                    ok = ok and ((lo1 - rim + k * d3) / s >= rt)
                    if mode == 2 and ok:
                        ok = (lo1 + depth - kk * (z0 + shore - lo2)) / ss >= rt
                        for side in range(2):
                            bx0 = x0 if side == 0 else x1 - w
                            bx1 = x0 + w if side == 0 else x1
                            g0 = max(max(bx0 - hi0, lo0 - bx1), 0.0)
                            g1 = max(max(-depth - hi1, lo1 - rim), 0.0)
                            g2 = max(max(z0 - hi2, lo2 - (z0 + shore)), 0.0)
                            ok = ok and (math.sqrt(g0 * g0 + g1 * g1 + g2 * g2) >= rt)
                if ok and nb:
                    best = np.inf
                    for b in range(nb):
                        g0 = max(max(blo[b, 0] - hi0, lo0 - bhi[b, 0]), 0.0)
                        g1 = max(max(blo[b, 1] - hi1, lo1 - bhi[b, 1]), 0.0)
                        g2 = max(max(blo[b, 2] - hi2, lo2 - bhi[b, 2]), 0.0)
                        best = min(best, g0 * g0 + g1 * g1 + g2 * g2)
                    ok = best >= rt * rt
                if not ok:
                    c = 1
            if nr:
                i0 = min(max(int(math.floor((lo0 - origin[0]) / cell)), 0), n0 - 1)
                j0 = min(max(int(math.floor((lo2 - origin[1]) / cell)), 0), n1 - 1)
                i1 = min(max(int(math.floor((hi0 - origin[0]) / cell)), 0), n0 - 1) + 1
                j1 = min(max(int(math.floor((hi2 - origin[1]) / cell)), 0), n1 - 1) + 1
                if sat[i1, j1] - sat[i0, j1] - sat[i1, j0] + sat[i0, j0] > 0:
                    c |= 2
            out[t] = c

    return kernel


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        if os.environ.get("JAXWATER_NATIVE", "1") == "0":
            _KERNEL = False
            return _KERNEL
        try:
            k = _build()
            # compile (or load from numba's disk cache) now, on a tiny case of every type
            f8 = np.zeros((1, 3))
            k(
                f8,
                np.zeros((1, 3), np.intp),
                np.zeros(1),
                np.zeros(14),
                np.zeros((0, 3)),
                np.zeros((0, 3)),
                np.zeros((0, 4)),
                np.zeros(2),
                1.0,
                np.ones(2, np.int64),
                False,
                np.zeros(1, np.uint8),
            )
            _KERNEL = k
        except Exception as e:  # numba missing or broken: the numpy form
            warnings.warn(
                f"jaxwater.render: the compiled variant sort is unavailable ({e}); "
                "using numpy (slower, same frames)",
                RuntimeWarning,
                stacklevel=3,
            )
            _KERNEL = False
    return _KERNEL


def available() -> bool:
    """Whether `water_classes_native` runs compiled (else `water_classes` uses numpy)."""
    return bool(_kernel())


def water_classes_native(p, tri, reach, floor, bounds, blo, bhi, rings, ring_grid, foam_all):
    """The compiled loop (see `_cull.water_classes` for the arguments; ``blo``, ``bhi``: the
    active bodies' boxes; ``foam_all``: every triangle gets foam)."""
    fl = np.zeros(14)
    if floor is not None and not foam_all:
        x0, x1, z0, z1 = (float(b) for b in bounds)
        mode, w, k, s, kk, ss = _floor_planes(floor, bounds)
        fl[:] = (
            mode,
            x0,
            x1,
            z0,
            z1,
            floor.wall,
            floor.depth,
            floor.rim_height,
            floor.shore,
            w,
            k,
            s,
            kk,
            ss,
        )
    n = len(tri)
    r = np.asarray(reach, np.float64)
    r = np.full(n, float(r)) if r.ndim == 0 else np.array(r.reshape(n), order="C")
    if rings is None or not len(rings):
        rings, origin, cell, shape = np.zeros((0, 4)), np.zeros(2), 1.0, np.ones(2, np.int64)
    else:
        origin, cell, shape = ring_grid
        rings = np.ascontiguousarray(rings, np.float64)
        origin = np.asarray(origin, np.float64)
        shape = np.asarray(shape, np.int64)
    out = np.empty(n, np.uint8)
    _kernel()(
        np.ascontiguousarray(p, np.float64),
        np.ascontiguousarray(tri, np.intp),
        r,
        fl,
        np.ascontiguousarray(blo, np.float64).reshape(-1, 3),
        np.ascontiguousarray(bhi, np.float64).reshape(-1, 3),
        rings,
        origin,
        float(cell),
        shape,
        bool(foam_all),
        out,
    )
    return out


if __name__ == "__main__":  # `python -m jaxwater.render._cull_native`: warm the cache (make)
    import time

    t0 = time.perf_counter()
    ok = available()
    print(
        f"jaxwater: compiled variant sort {'ready' if ok else 'unavailable'}"
        f" in {time.perf_counter() - t0:.1f} s"
    )
