"""Scene steps (bodies and water) as one native kernel, called from XLA through its FFI.

Why: on XLA CPU every unfused op of a compiled program costs about a third of a
microsecond, and a scene step of the paper pool in JAX is about 500 small ops (the mesh
collider, the contact solver and the pushes of `jaxwater.scene._bodies_phase`, then the
water step): the ops' overhead, not their arithmetic, set its speed
(benchmarks/bench_bodies.py). The same rule written as scalar loops, compiled with numba and
called as one XLA custom call, replaces all of them. One call runs many steps: XLA's loop
around a call a step cost ~14 us of a ~60 us step, so `simulate` hands each call the
controls of many steps and gets back the states it records (`scene_records`; without
records, all the steps are one call).

What stays the same:
- The rule. `scene_step` computes what `jaxwater.scene._step_reference` computes; the JAX
  code stays the reference (tests/test_native.py steps both from the same states and runs
  both over whole scenes). Arithmetic inside the kernel is float64, the water's velocity
  sums are kept in the scene's dtype as in the JAX step, and inputs and outputs keep the
  scene's dtype.
- Everything around it: the calls sit inside the same jit-compiled program; records are
  taken from the states the call returns, as from the JAX loop's.
- Differentiability: the call is a `jax.custom_jvp` whose derivative rule is the JAX
  reference's (`jax.jvp` of `scene._step_reference`, or of `scene._records_reference` for a
  call of many steps), so `jax.grad`, `jax.jvp` and
  `jax.linearize` of `simulate` give the same derivatives as before. Only the
  undifferentiated primal runs natively; under differentiation the primal comes from the
  JAX reference too.
- vmap works (one native call per batch element).

``JAXWATER_NATIVE=0`` in the environment (read when a scene step is traced) selects the JAX
reference everywhere; `use_native` does the same from Python. Without numba, on a non-CPU
backend, or if the kernel fails to compile (a warning says so), the JAX path runs.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os

import numpy as np

from ._water import _TINY_R2 as TINY_R2  # a push this close to a vertex: along its normal

try:  # numba is a dependency; a missing or broken install falls back to the JAX path
    import numba
    from llvmlite import ir as _ir
    from numba import carray, types
    from numba.extending import intrinsic

    HAVE_NUMBA = True
except Exception:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "enabled", "use_native"]

_FORCED: bool | None = None  # set by use_native(); None = read JAXWATER_NATIVE


def enabled() -> bool:
    """Whether scene steps traced now use the native kernel."""
    if not HAVE_NUMBA:
        return False
    if _FORCED is not None:
        return _FORCED
    return os.environ.get("JAXWATER_NATIVE", "1") != "0"


@contextlib.contextmanager
def use_native(on: bool):
    """Within the block, trace scene steps with (True) or without (False) the native kernel.

    Compiled code is cached by jit per trace: call a fresh ``jax.jit`` or clear caches
    (``jax.clear_caches()``) when switching for functions compiled before.
    """
    global _FORCED
    old = _FORCED
    _FORCED = bool(on)
    try:
        yield
    finally:
        _FORCED = old


# Layout of the integer configuration vector (a compile-time constant of each program).
(
    _NX,
    _NZ,
    _NB,
    _NP,
    _M,
    _SUB,
    _ITER,
    _PLAYER,
    _SINK,
    _BUOY,
    _CONTACT,
    _K,
    _NPAIR,
    _NW,
    _NV,
    _NSTEPS,
    _EVERY,
    _RECROWS,
) = range(18)
_NCFG = 18
# Float configuration: grid spacing, origin (x, z), pool bounds (x0, x1, z0, z1), floor.
_NCFGF = 8
# Scalar constants of the rule: copies of jaxwater.scene's (scene imports this module, so
# they cannot be imported from there; tests/test_native.py checks they are equal).
PLAYER_SPEED = 10.0
MAX_VELOCITY_CHANGE = 10.0
CLICK_OFFSET = 0.1
PLAYER_HOVER = 0.15
PLAYER_CLIMB = 0.5
BOUNCE_THRESHOLD = 1.0
BETA, SLOP = 0.4, 0.002
N_ARGS = 51  # inputs of the custom call, in `_call`'s order
N_RETS = 19  # outputs: x, q, v, w, active, touched, in_contact, points, normals, forces, work,
# the 6 new water rows, the new time, and the state scratch (`_state_words`)


def _state_words(n_b, n_v):
    """int32 words of the scratch holding two copies of the carry (6 water rows, 13 body
    floats, 3 body flags: 8 bytes an entry) for the steps between records, and the time."""
    return 2 * (2 * (6 * n_v + 16 * n_b) + 1)


def _work_size_py(n_b, m_s, n_pair, n_v, n_w):
    """float64 scratch entries `bodies_step` carves its working arrays from."""
    nc = m_s + n_pair
    return 49 * n_b + 30 * m_s + 27 * nc + max(n_pair, 1) + 472 + (1 + 2 * n_w) * n_v + 2 * n_w


if HAVE_NUMBA:
    # fastmath without nnan / ninf (the kernel uses -inf as a start value)
    _FAST = {"contract", "arcp", "reassoc", "nsz"}
    _jit = numba.njit(cache=True, fastmath=_FAST, error_model="numpy")
    # The hot functions without reference counting (_nrt=False): their arrays are views of
    # XLA's buffers that the caller holds, and the increments and decrements of each array
    # argument at every call measured ~4 % of a step. (Functions that create arrays with
    # carray need the runtime.)
    _jit_hot = numba.njit(cache=True, fastmath=_FAST, error_model="numpy", _nrt=False)
    # Small helpers are inlined in numba's IR. In the hot loops boolean tests are written
    # with & and | on comparisons (in isolation a chain of `and` measured 25 ns, & 3 ns).
    _jit_inline = numba.njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")

    @intrinsic
    def _ptr(typingctx, addr):
        """An int64 address as a void pointer (to view FFI buffers as arrays)."""

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], _ir.IntType(8).as_pointer())

        return types.voidptr(addr), codegen

    @_jit
    def _words(addr, n):
        return carray(_ptr(addr), (n,), dtype=np.int64)

    @_jit_inline
    def _sub2(ws, o, n, m):
        """ws[o : o + n * m] as an (n, m) array (a view; numba's reshape calls a C helper)."""
        return carray(_ptr(ws.ctypes.data + 8 * o), (n, m), dtype=np.float64)

    @_jit_inline
    def _sub_b(ws, o, n):
        """ws[o : o + n] as n booleans (one 8-byte entry each)."""
        return carray(_ptr(ws.ctypes.data + 8 * o), (n,), dtype=np.bool_)

    @_jit_inline
    def _sub_i(ws, o, n):
        return carray(_ptr(ws.ctypes.data + 8 * o), (n,), dtype=np.int64)

    @_jit_inline
    def _sub3(ws, o, n, m, k):
        return carray(_ptr(ws.ctypes.data + 8 * o), (n, m, k), dtype=np.float64)

    # ------------------------------------------------------------------- small vector math

    @_jit_inline
    def _safe_len(x, y, z):
        return math.sqrt(max(x * x + y * y + z * z, 1e-24))

    @_jit_inline
    def _cross(ax, ay, az, bx, by, bz):
        return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx

    @_jit_inline
    def _qrot(q0, q1, q2, q3, vx, vy, vz):
        tx, ty, tz = _cross(q1, q2, q3, vx, vy, vz)
        tx, ty, tz = 2.0 * tx, 2.0 * ty, 2.0 * tz
        cx, cy, cz = _cross(q1, q2, q3, tx, ty, tz)
        return vx + q0 * tx + cx, vy + q0 * ty + cy, vz + q0 * tz + cz

    @_jit_inline
    def _waves(wv, x, z, t):
        """Height, (dh/dx, dh/dz) and dh/dt of the waves at (x, z), time t."""
        wa, wkx, wkz, wom, wph = wv
        h = 0.0
        gx = 0.0
        gz = 0.0
        dh = 0.0
        for j in range(wa.shape[0]):
            arg = wkx[j] * x + wkz[j] * z + wom[j] * t + wph[j]
            s = math.sin(arg)
            c = wa[j] * math.cos(arg)
            h += wa[j] * s
            gx += c * wkx[j]
            gz += c * wkz[j]
            dh += c * wom[j]
        return h, gx, gz, dh

    # ------------------------------------------------------------------- the collider

    @_jit_inline
    def _locate(x, z, nx, nz, hs, ox, oz):
        """`jaxwater.bodies._locate` for one point: corners (3) and barycentrics (3)."""
        fx = min(max((x - ox) / hs, 0.0), nx - 1 - 1e-6)
        fz = min(max((z - oz) / hs, 0.0), nz - 1 - 1e-6)
        cx = min(max(math.floor(fx), 0.0), nx - 2.0)
        cz = min(max(math.floor(fz), 0.0), nz - 2.0)
        s = fx - cx
        t = fz - cz
        a = int(cx) * nz + int(cz)
        if s + t <= 1.0:
            return a, a + 1, a + nz, 1.0 - s - t, t, s
        return a + nz, a + 1, a + nz + 1, 1.0 - t, 1.0 - s, s + t - 1.0

    @_jit_inline
    def _vertex(g, k):
        rx, ry, rz, ux, uy, uz = g[0], g[1], g[2], g[3], g[4], g[5]
        return rx[k] + ux[k], ry[k] + uy[k], rz[k] + uz[k]

    @_jit_inline
    def _vertex_normal(g, nx, nz, k):
        ix = k // nz
        iz = k - ix * nz
        ax, ay, az = _vertex(g, min(ix + 1, nx - 1) * nz + iz)
        bx, by, bz = _vertex(g, max(ix - 1, 0) * nz + iz)
        cx, cy, cz = _vertex(g, ix * nz + min(iz + 1, nz - 1))
        dx, dy, dz = _vertex(g, ix * nz + max(iz - 1, 0))
        tx, ty, tz = ax - bx, ay - by, az - bz
        sx, sy, sz = cx - dx, cy - dy, cz - dz
        nx_, ny_, nz_ = _cross(sx, sy, sz, tx, ty, tz)
        ln = _safe_len(nx_, ny_, nz_)
        return nx_ / ln, ny_ / ln, nz_ / ln

    @_jit_hot
    def _surface(g, wv, cfg, cfgf, t, x, z, iterations, normals):
        """`jaxwater.bodies.surface_query` for one point. Returns (height, normal (3),
        velocity (3), mesh_height, mesh_normal (3), inside); without ``normals`` the mesh
        normal is left (0, 1, 0) (the vertex normals cost about a quarter of a query)."""
        nx, nz = np.int64(cfg[_NX]), np.int64(cfg[_NZ])
        hs, ox, oz = cfgf[0], cfgf[1], cfgf[2]
        inside = (x >= cfgf[3]) & (x <= cfgf[4]) & (z >= cfgf[5]) & (z <= cfgf[6])
        ux, uz = g[3], g[5]
        u = x
        v = z
        for _ in range(iterations):
            i0, i1, i2, w0, w1, w2 = _locate(u, v, nx, nz, hs, ox, oz)
            u = x - (w0 * ux[i0] + w1 * ux[i1] + w2 * ux[i2])
            v = z - (w0 * uz[i0] + w1 * uz[i1] + w2 * uz[i2])
        i0, i1, i2, w0, w1, w2 = _locate(u, v, nx, nz, hs, ox, oz)
        p0x, p0y, p0z = _vertex(g, i0)
        p1x, p1y, p1z = _vertex(g, i1)
        p2x, p2y, p2z = _vertex(g, i2)
        fx, fy, fz = _cross(p1x - p0x, p1y - p0y, p1z - p0z, p2x - p0x, p2y - p0y, p2z - p0z)
        if fy < 0:
            fx, fy, fz = -fx, -fy, -fz
        ln = _safe_len(fx, fy, fz)
        fx, fy, fz = fx / ln, fy / ln, fz / ln
        ny = max(fy, 1e-3)
        hm = p0y - (fx * (x - p0x) + fz * (z - p0z)) / ny
        gvx, gvy, gvz = g[6], g[7], g[8]
        velx = w0 * gvx[i0] + w1 * gvx[i1] + w2 * gvx[i2]
        vely = w0 * gvy[i0] + w1 * gvy[i1] + w2 * gvy[i2]
        velz = w0 * gvz[i0] + w1 * gvz[i1] + w2 * gvz[i2]
        hw, gx, gz, dh = _waves(wv, x, z, t)
        sx = -fx / ny + gx
        sz = -fz / ny + gz
        ln = _safe_len(sx, 1.0, sz)
        nwx, nwy, nwz = -sx / ln, 1.0 / ln, -sz / ln
        vely += dh
        if not normals:
            return (hm + hw, nwx, nwy, nwz, velx, vely, velz, hm, 0.0, 1.0, 0.0, inside)
        ax, ay, az = _vertex_normal(g, nx, nz, i0)
        bx, by, bz = _vertex_normal(g, nx, nz, i1)
        cx, cy, cz = _vertex_normal(g, nx, nz, i2)
        snx = w0 * ax + w1 * bx + w2 * cx
        sny = w0 * ay + w1 * by + w2 * cy
        snz = w0 * az + w1 * bz + w2 * cz
        if sny < 0:
            snx, sny, snz = -snx, -sny, -snz
        ln = _safe_len(snx, sny, snz)
        return (
            hm + hw,
            nwx,
            nwy,
            nwz,
            velx,
            vely,
            velz,
            hm,
            snx / ln,
            sny / ln,
            snz / ln,
            inside,
        )

    @_jit_inline
    def _quot(num, d):
        """num / d, with d = 1 where |d| <= 1e-20 (the reference's guard)."""
        return num / (d if abs(d) > 1e-20 else 1.0)

    @_jit_hot
    def _sphere_contact(g, wv, cfg, cfgf, t, c, r, feat, tri, out, normals, memo, wt):
        """`jaxwater.bodies.sphere_mesh_contact` for one sphere (centre c (3), radius r).

        feat (16, 7), tri (20, 18): scratch. out (16,): pen, normal (3), point (3),
        velocity (3), mesh_point (3), mesh_normal (3); returns inside. normals: whether the
        mesh normal is wanted. memo (1 + 2 W, V): per vertex a flag and sin, cos of each
        wave's phase kx x + kz z + phase at the vertex (the vertices stay put during a step;
        the substeps and the spheres share them). wt (2 W,): sin, cos of omega t this substep.
        """
        nx, nz = np.int64(cfg[_NX]), np.int64(cfg[_NZ])
        hs, ox, oz = cfgf[0], cfgf[1], cfgf[2]
        s1 = _surface(g, wv, cfg, cfgf, t, c[0], c[2], 1, normals)
        h1, n1x, n1y, n1z = s1[0], s1[1], s1[2], s1[3]
        d1 = (c[1] - h1) * n1y
        footx = c[0] - d1 * n1x
        footz = c[2] - d1 * n1z
        cx = int(min(max(math.floor((footx - ox) / hs), 0.0), nx - 2.0))
        cz = int(min(max(math.floor((footz - oz) / hs), 0.0), nz - 2.0))
        bx = min(max(cx - 1, 0), nx - 4)
        bz = min(max(cz - 1, 0), nz - 4)
        gvx, gvy, gvz = g[6], g[7], g[8]
        wa, wkx, wkz, wom, wph = wv
        n_w = wa.shape[0]
        for i in range(4):
            for j in range(4):
                k = (bx + i) * nz + (bz + j)
                px, py, pz = _vertex(g, k)
                if memo[0, k] == 0.0:
                    for e in range(n_w):
                        th = wkx[e] * px + wkz[e] * pz + wph[e]
                        memo[1 + e, k] = math.sin(th)
                        memo[1 + n_w + e, k] = math.cos(th)
                    memo[0, k] = 1.0
                # sin / cos of (theta + omega t) by the angle sum: one sin and cos per vertex
                # per step instead of per substep and sphere
                hw = 0.0
                dh = 0.0
                for e in range(n_w):
                    sa, ca = memo[1 + e, k], memo[1 + n_w + e, k]
                    sb, cb = wt[e], wt[n_w + e]
                    hw += wa[e] * (sa * cb + ca * sb)
                    dh += wa[e] * wom[e] * (ca * cb - sa * sb)
                f = feat[i * 4 + j]
                f[0] = px
                f[1] = py + hw
                f[2] = pz
                f[3] = gvx[k]
                f[4] = gvy[k] + dh
                f[5] = gvz[k]
                f[6] = hw
        # The 18 triangles of the 3 x 3 cells in `grid_mesh` order (cell (i, j), lower
        # (a, c, b), upper (b, c, d)), corners laid out component-major for the loop below.
        for k in range(18):
            cell = k // 2
            i, j = cell // 3, cell % 3
            if k % 2 == 0:
                ia, ib, ic = i * 4 + j, i * 4 + j + 1, (i + 1) * 4 + j
            else:
                ia, ib, ic = (i + 1) * 4 + j, i * 4 + j + 1, (i + 1) * 4 + j + 1
            for e in range(3):
                tri[e, k] = feat[ia, e]
                tri[3 + e, k] = feat[ib, e]
                tri[6 + e, k] = feat[ic, e]
        p0, p1, p2 = c[0], c[1], c[2]
        # Closest points, branch-free (the reference's region overrides as selects): faster
        # than early returns, whose branches mispredict (LLVM does not vectorise it).
        for k in range(18):
            ax, ay, az = tri[0, k], tri[1, k], tri[2, k]
            bx_, by_, bz_ = tri[3, k], tri[4, k], tri[5, k]
            cx_, cy_, cz_ = tri[6, k], tri[7, k], tri[8, k]
            abx, aby, abz = bx_ - ax, by_ - ay, bz_ - az
            acx, acy, acz = cx_ - ax, cy_ - ay, cz_ - az
            apx, apy, apz = p0 - ax, p1 - ay, p2 - az
            d1_ = abx * apx + aby * apy + abz * apz
            d2_ = acx * apx + acy * apy + acz * apz
            bpx, bpy, bpz = p0 - bx_, p1 - by_, p2 - bz_
            d3 = abx * bpx + aby * bpy + abz * bpz
            d4 = acx * bpx + acy * bpy + acz * bpz
            cpx, cpy, cpz = p0 - cx_, p1 - cy_, p2 - cz_
            d5 = abx * cpx + aby * cpy + abz * cpz
            d6 = acx * cpx + acy * cpy + acz * cpz
            va = d3 * d6 - d5 * d4
            vb = d5 * d2_ - d1_ * d6
            vc = d1_ * d4 - d3 * d2_
            den = va + vb + vc
            inv_den = 1.0 / (den if abs(den) > 1e-20 else 1.0)  # _quot's guard, one division
            v_in = vb * inv_den
            w_in = vc * inv_den
            t_bc = _quot(d4 - d3, (d4 - d3) + (d5 - d6))
            t_ac = _quot(d2_, d2_ - d6)
            t_ab = _quot(d1_, d1_ - d3)
            b0, b1, b2 = 1.0 - v_in - w_in, v_in, w_in
            m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
            b0, b1, b2 = (0.0 if m else b0), (1.0 - t_bc if m else b1), (t_bc if m else b2)
            m = (vb <= 0) & (d2_ >= 0) & (d6 <= 0)
            b0, b1, b2 = (1.0 - t_ac if m else b0), (0.0 if m else b1), (t_ac if m else b2)
            m = (vc <= 0) & (d1_ >= 0) & (d3 <= 0)
            b0, b1, b2 = (1.0 - t_ab if m else b0), (t_ab if m else b1), (0.0 if m else b2)
            m = (d6 >= 0) & (d5 <= d6)
            b0, b1, b2 = (0.0 if m else b0), (0.0 if m else b1), (1.0 if m else b2)
            m = (d3 >= 0) & (d4 <= d3)
            b0, b1, b2 = (0.0 if m else b0), (1.0 if m else b1), (0.0 if m else b2)
            m = (d1_ <= 0) & (d2_ <= 0)
            b0, b1, b2 = (1.0 if m else b0), (0.0 if m else b1), (0.0 if m else b2)
            qx = b0 * ax + b1 * bx_ + b2 * cx_
            qy = b0 * ay + b1 * by_ + b2 * cy_
            qz = b0 * az + b1 * bz_ + b2 * cz_
            dx, dy, dz = p0 - qx, p1 - qy, p2 - qz
            tri[9, k] = dx * dx + dy * dy + dz * dz
            tri[10, k], tri[11, k], tri[12, k] = qx, qy, qz
            tri[13, k], tri[14, k], tri[15, k] = b0, b1, b2
            tri[16, k], tri[17, k], tri[18, k] = dx, dy, dz
        # The bowl sum, sum of max(r - d, 0) / d * (p - q) over the triangles, in a loop of
        # its own: its square root and division wait on the whole test above, and apart
        # from it they overlap (and vectorise).
        avx = avy = avz = 0.0
        for k in range(18):
            dk = math.sqrt(max(tri[9, k], 1e-18))
            wk = max(r - dk, 0.0) / dk
            avx += wk * tri[16, k]
            avy += wk * tri[17, k]
            avz += wk * tri[18, k]
        best = 0
        for k in range(18):  # the first closest triangle
            if tri[9, k] < tri[9, best]:
                best = k
        k = best
        pcx, pcy, pcz = tri[10, k], tri[11, k], tri[12, k]
        w0, w1, w2 = tri[13, k], tri[14, k], tri[15, k]
        ex, ey, ez = _cross(
            tri[3, k] - tri[0, k],
            tri[4, k] - tri[1, k],
            tri[5, k] - tri[2, k],
            tri[6, k] - tri[0, k],
            tri[7, k] - tri[1, k],
            tri[8, k] - tri[2, k],
        )
        if ey < 0:
            ex, ey, ez = -ex, -ey, -ez
        ln = _safe_len(ex, ey, ez)
        fbx, fby, fbz = ex / ln, ey / ln, ez / ln
        cell = k // 2
        i, j = cell // 3, cell % 3
        if k % 2 == 0:
            ia, ib, ic = i * 4 + j, i * 4 + j + 1, (i + 1) * 4 + j
        else:
            ia, ib, ic = (i + 1) * 4 + j, i * 4 + j + 1, (i + 1) * 4 + j + 1
        velx = w0 * feat[ia, 3] + w1 * feat[ib, 3] + w2 * feat[ic, 3]
        vely = w0 * feat[ia, 4] + w1 * feat[ib, 4] + w2 * feat[ic, 4]
        velz = w0 * feat[ia, 5] + w1 * feat[ib, 5] + w2 * feat[ic, 5]
        w_at = w0 * feat[ia, 6] + w1 * feat[ib, 6] + w2 * feat[ic, 6]
        dx, dy, dz = c[0] - pcx, c[1] - pcy, c[2] - pcz
        dist = math.sqrt(max(dx * dx + dy * dy + dz * dz, 1e-18))
        below = c[1] < h1
        avl = _safe_len(avx, avy, avz)
        if below | (dist < 1e-6):
            nx_, ny_, nz_ = fbx, fby, fbz
        elif avl > 1e-9:
            m = max(avl, 1e-12)
            nx_, ny_, nz_ = avx / m, avy / m, avz / m
        else:
            nx_, ny_, nz_ = dx / dist, dy / dist, dz / dist
        out[0] = r + dist if below else r - dist
        out[1], out[2], out[3] = nx_, ny_, nz_
        out[4], out[5], out[6] = pcx, pcy, pcz
        out[7], out[8], out[9] = velx, vely, velz
        out[10], out[11], out[12] = pcx, pcy - w_at, pcz
        out[13], out[14], out[15] = s1[8], s1[9], s1[10]
        return s1[11]

    # ------------------------------------------------------------------- the contact solver

    @_jit_inline
    def _k_eff(im, ii, rx, ry, rz, dx, dy, dz):
        """1/m + (r x d) . I^-1 (r x d) for one body (im, ii (3, 3)); 0 for the world."""
        ax, ay, az = _cross(rx, ry, rz, dx, dy, dz)
        bx = ii[0, 0] * ax + ii[0, 1] * ay + ii[0, 2] * az
        by = ii[1, 0] * ax + ii[1, 1] * ay + ii[1, 2] * az
        bz = ii[2, 0] * ax + ii[2, 1] * ay + ii[2, 2] * az
        return im + ax * bx + ay * by + az * bz

    @_jit
    def _solve(v, w, inv_m, inv_i, ca, cb, ra, rb, cn, vs, target, on, mu, iterations, lam, ws):
        """`jaxwater.bodies.solve_velocities` (projected Jacobi with mass splitting), in
        place on v, w (N, 3); lam (C,) receives the normal impulses. ws: scratch."""
        n_b = v.shape[0]
        nc = ca.shape[0]
        kn = ws[0:nc]
        split = ws[nc : 2 * nc]
        lam_t = _sub2(ws, 2 * nc, nc, 3)
        jj = _sub2(ws, 5 * nc, nc, 3)
        count = ws[8 * nc : 8 * nc + n_b]
        dv = _sub2(ws, 8 * nc + n_b, n_b, 3)
        dl = _sub2(ws, 8 * nc + 4 * n_b, n_b, 3)
        onk = ws[8 * nc + 7 * n_b : 9 * nc + 7 * n_b]  # `on` and k_n > 0, as 0 / 1
        for i in range(n_b):
            count[i] = 0.0
        # A contact that is off keeps zero impulses in every sweep (its new impulse is
        # max(...) * 0 and its friction is capped at 0), so its work is skipped.
        for k in range(nc):
            a, b = ca[k], cb[k]
            kv = 0.0
            if on[k]:
                nx_, ny_, nz_ = cn[k, 0], cn[k, 1], cn[k, 2]
                kv = _k_eff(inv_m[a], inv_i[a], ra[k, 0], ra[k, 1], ra[k, 2], nx_, ny_, nz_)
                if b < n_b:
                    kv += _k_eff(inv_m[b], inv_i[b], rb[k, 0], rb[k, 1], rb[k, 2], nx_, ny_, nz_)
            ok = on[k] & (kv > 1e-12)
            onk[k] = 1.0 if ok else 0.0
            kn[k] = kv if ok else 1.0
            if ok:
                count[a] += 1.0
                if b < n_b:
                    count[b] += 1.0
            lam[k] = 0.0
            lam_t[k, 0] = lam_t[k, 1] = lam_t[k, 2] = 0.0
        for k in range(nc):
            a, b = ca[k], cb[k]
            busy = count[a] if b >= n_b else max(count[a], count[b])
            split[k] = onk[k] / max(busy, 1.0)
        for _ in range(iterations):
            for i in range(n_b):
                dv[i, 0] = dv[i, 1] = dv[i, 2] = 0.0
                dl[i, 0] = dl[i, 1] = dl[i, 2] = 0.0
            for k in range(nc):
                onf = onk[k]
                if onf == 0:
                    jj[k, 0] = jj[k, 1] = jj[k, 2] = 0.0
                    continue
                a, b = ca[k], cb[k]
                rax, ray, raz = ra[k, 0], ra[k, 1], ra[k, 2]
                rbx, rby, rbz = rb[k, 0], rb[k, 1], rb[k, 2]
                cx, cy, cz = _cross(w[a, 0], w[a, 1], w[a, 2], rax, ray, raz)
                vrx, vry, vrz = v[a, 0] + cx, v[a, 1] + cy, v[a, 2] + cz
                if b < n_b:
                    cx, cy, cz = _cross(w[b, 0], w[b, 1], w[b, 2], rbx, rby, rbz)
                    vrx -= v[b, 0] + cx
                    vry -= v[b, 1] + cy
                    vrz -= v[b, 2] + cz
                vrx -= vs[k, 0]
                vry -= vs[k, 1]
                vrz -= vs[k, 2]
                nx_, ny_, nz_ = cn[k, 0], cn[k, 1], cn[k, 2]
                vn = vrx * nx_ + vry * ny_ + vrz * nz_
                new = max(lam[k] + split[k] * (target[k] - vn) / kn[k], 0.0) * onf
                vtx, vty, vtz = vrx - vn * nx_, vry - vn * ny_, vrz - vn * nz_
                vt_len = _safe_len(vtx, vty, vtz)
                m = max(vt_len, 1e-9)
                tx, ty, tz = vtx / m, vty / m, vtz / m
                if onf != 0:
                    kt = _k_eff(inv_m[a], inv_i[a], rax, ray, raz, tx, ty, tz)
                    if b < n_b:
                        kt += _k_eff(inv_m[b], inv_i[b], rbx, rby, rbz, tx, ty, tz)
                    kt = max(kt, 1e-12)
                else:
                    kt = 1.0
                s = split[k] * vt_len / kt
                jtx = lam_t[k, 0] - s * tx
                jty = lam_t[k, 1] - s * ty
                jtz = lam_t[k, 2] - s * tz
                jt_len = _safe_len(jtx, jty, jtz)
                sc = min(1.0, mu[k] * new / max(jt_len, 1e-12)) * onf
                jtx, jty, jtz = jtx * sc, jty * sc, jtz * sc
                dn = new - lam[k]
                jx = dn * nx_ + (jtx - lam_t[k, 0])
                jy = dn * ny_ + (jty - lam_t[k, 1])
                jz = dn * nz_ + (jtz - lam_t[k, 2])
                jj[k, 0], jj[k, 1], jj[k, 2] = jx, jy, jz
                lam[k] = new
                lam_t[k, 0], lam_t[k, 1], lam_t[k, 2] = jtx, jty, jtz
            for k in range(nc):  # Jacobi: all impulses from the same velocities, then apply
                if onk[k] == 0:
                    continue
                a, b = ca[k], cb[k]
                jx, jy, jz = jj[k, 0], jj[k, 1], jj[k, 2]
                dv[a, 0] += jx
                dv[a, 1] += jy
                dv[a, 2] += jz
                cx, cy, cz = _cross(ra[k, 0], ra[k, 1], ra[k, 2], jx, jy, jz)
                dl[a, 0] += cx
                dl[a, 1] += cy
                dl[a, 2] += cz
                if b < n_b:
                    dv[b, 0] -= jx
                    dv[b, 1] -= jy
                    dv[b, 2] -= jz
                    cx, cy, cz = _cross(rb[k, 0], rb[k, 1], rb[k, 2], jx, jy, jz)
                    dl[b, 0] -= cx
                    dl[b, 1] -= cy
                    dl[b, 2] -= cz
            for i in range(n_b):
                ii = inv_i[i]
                for e in range(3):
                    v[i, e] += inv_m[i] * dv[i, e]
                for e in range(3):
                    w[i, e] += ii[e, 0] * dl[i, 0] + ii[e, 1] * dl[i, 1] + ii[e, 2] * dl[i, 2]

    # ------------------------------------------------------------------- the step

    @_jit
    def bodies_step(
        cfg,
        cfgf,
        sb,
        sk,
        pb,
        poff,
        pa_,
        pb_,
        g,
        wv,
        x0,
        q0,
        v0,
        w0,
        act,
        touched0,
        incontact0,
        move,
        cpoint,
        cforce,
        t,
        spring,
        force_offset,
        dt,
        gravity,
        rho,
        lin_drag,
        ang_drag,
        water_drag,
        mass,
        inertia,
        restitution,
        friction,
        brad,
        volume,
        s_off,
        s_rad,
        s_vol,
        xo,
        qo,
        vo,
        wo,
        acto,
        touchedo,
        incontacto,
        pts,
        nrm,
        frc,
        ws,
    ):
        """The bodies' part of one scene step (`jaxwater.scene._bodies_phase`), in place on
        the outputs (xo ... frc). ws: float64 scratch of `_work_size` entries."""
        n_b = np.int64(cfg[_NB])
        m_s = np.int64(cfg[_M])
        s_n = np.int64(cfg[_SUB])
        iters = np.int64(cfg[_ITER])
        player = np.int64(cfg[_PLAYER])
        sink = cfg[_SINK] != 0
        buoy = cfg[_BUOY] != 0
        contact_mode = cfg[_CONTACT] != 0
        k_p = np.int64(cfg[_K])
        n_pair = np.int64(cfg[_NPAIR])
        floor_y = cfgf[7]
        nc = m_s + n_pair
        # scratch views
        o = 0
        x = _sub2(ws, o, n_b, 3)
        o += 3 * n_b
        v = _sub2(ws, o, n_b, 3)
        o += 3 * n_b
        w = _sub2(ws, o, n_b, 3)
        o += 3 * n_b
        q = _sub2(ws, o, n_b, 4)
        o += 4 * n_b
        inv_i = _sub3(ws, o, n_b, 3, 3)
        o += 9 * n_b
        inv_m = ws[o : o + n_b]
        o += n_b
        ext = ws[o : o + n_b]  # vertical external force (the click on a body)
        o += n_b
        sinking = ws[o : o + n_b]
        o += n_b
        touched_now = ws[o : o + n_b]
        o += n_b
        wet = ws[o : o + n_b]
        o += n_b
        drag_under = ws[o : o + n_b]
        o += n_b
        dmax = ws[o : o + n_b]
        o += n_b
        wsum = ws[o : o + n_b]
        o += n_b
        nsum = _sub2(ws, o, n_b, 3)
        o += 3 * n_b
        cnt = ws[o : o + n_b]
        o += n_b
        fb_force = _sub2(ws, o, n_b, 3)
        o += 3 * n_b
        fb_torque = _sub2(ws, o, n_b, 3)
        o += 3 * n_b
        vsub_body = ws[o : o + n_b]
        o += n_b
        cmin = ws[o : o + n_b]  # most negative approach speed per body
        o += n_b
        mc = _sub2(ws, o, m_s, 16)
        o += 16 * m_s
        inside = ws[o : o + m_s]
        o += m_s
        cen = _sub2(ws, o, m_s, 3)
        o += 3 * m_s
        rad = ws[o : o + m_s]
        o += m_s
        lam_sum = ws[o : o + m_s]
        o += m_s
        vsub_sum = ws[o : o + m_s]
        o += m_s
        approach = ws[o : o + m_s]
        o += m_s
        seen = ws[o : o + m_s]
        o += m_s
        vsub = ws[o : o + m_s]
        o += m_s
        pen_c = ws[o : o + m_s]
        o += m_s
        vn0 = ws[o : o + m_s]
        o += m_s
        ra = _sub2(ws, o, nc, 3)
        o += 3 * nc
        rb = _sub2(ws, o, nc, 3)
        o += 3 * nc
        cn = _sub2(ws, o, nc, 3)
        o += 3 * nc
        vs = _sub2(ws, o, nc, 3)
        o += 3 * nc
        target = ws[o : o + nc]
        o += nc
        mu = ws[o : o + nc]
        o += nc
        lam = ws[o : o + nc]
        o += nc
        ppen = ws[o : o + max(n_pair, 1)]
        o += max(n_pair, 1)
        feat = _sub2(ws, o, 16, 7)
        o += 16 * 7
        tri = _sub2(ws, o, 20, 18)
        o += 20 * 18
        n_v = np.int64(cfg[_NV])
        n_w = np.int64(cfg[_NW])
        memo = _sub2(ws, o, 1 + 2 * n_w, n_v)
        o += (1 + 2 * n_w) * n_v
        wt = ws[o : o + 2 * n_w]
        o += 2 * n_w
        for k in range(n_v):
            memo[0, k] = 0.0
        # the contact spheres' mesh normals are pushed only at contacts
        want_n = contact_mode or buoy
        solve_ws = ws[o : o + 9 * nc + 7 * n_b]
        o += 9 * nc + 7 * n_b
        on = _sub_b(ws, o, nc)
        o += nc
        ca = _sub_i(ws, o, nc)
        o += nc
        cb = _sub_i(ws, o, nc)
        o += nc

        for i in range(n_b):
            for e in range(3):
                x[i, e] = x0[i, e]
                v[i, e] = v0[i, e]
                w[i, e] = w0[i, e]
            for e in range(4):
                q[i, e] = q0[i, e]
        # 1. the player's drive and the click
        if player >= 0:
            a = 1.0 if act[player] else 0.0
            for e, col in ((0, 0), (1, 2)):
                dvc = min(
                    max(move[e] * PLAYER_SPEED - v[player, col], -MAX_VELOCITY_CHANGE),
                    MAX_VELOCITY_CHANGE,
                )
                v[player, col] += dvc * a
        hit = 0
        top_best = -np.inf
        any_hit = False
        for i in range(n_b):
            ext[i] = 0.0
            hx, hz = x[i, 0] - cpoint[0], x[i, 2] - cpoint[2]
            horiz = math.sqrt(max(hx * hx + hz * hz, 1e-24))
            under = act[i] and horiz <= brad[i] and cforce[0] != 0
            top = x[i, 1] + brad[i] if under else -np.inf
            if top > top_best:
                top_best = top
                hit = i
            any_hit = any_hit or under
        if any_hit:
            ext[hit] = -cforce[0]
        water_click = 0.0 if any_hit else cforce[0]
        for i in range(n_b):
            sinking[i] = 1.0 if (sink and act[i] and mass[i] * gravity[0] > spring[0]) else 0.0
        if sink and player >= 0:
            sinking[player] = 0.0
        h = dt[0] / s_n
        for k in range(m_s):
            lam_sum[k] = 0.0
            vsub_sum[k] = 0.0
            approach[k] = 0.0
            seen[k] = 0.0
        for i in range(n_b):
            touched_now[i] = 0.0

        # 2. substeps
        for s in range(s_n):
            ts = t[0] + s * h
            for e in range(n_w):
                wt[e] = math.sin(wv[3][e] * ts)
                wt[n_w + e] = math.cos(wv[3][e] * ts)
            for i in range(n_b):
                a = 1.0 if act[i] else 0.0
                inv_m[i] = a / mass[i]
                q0_, q1_, q2_, q3_ = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
                r00, r10, r20 = _qrot(q0_, q1_, q2_, q3_, 1.0, 0.0, 0.0)
                r01, r11, r21 = _qrot(q0_, q1_, q2_, q3_, 0.0, 1.0, 0.0)
                r02, r12, r22 = _qrot(q0_, q1_, q2_, q3_, 0.0, 0.0, 1.0)
                i0, i1, i2 = 1.0 / inertia[i, 0], 1.0 / inertia[i, 1], 1.0 / inertia[i, 2]
                rr = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
                for aa in range(3):
                    for bb in range(3):
                        inv_i[i, aa, bb] = (
                            rr[aa][0] * i0 * rr[bb][0]
                            + rr[aa][1] * i1 * rr[bb][1]
                            + rr[aa][2] * i2 * rr[bb][2]
                        ) * a
                v[i, 1] += (-gravity[0] + ext[i] * inv_m[i]) * h * a
                wet[i] = 0.0
                drag_under[i] = 0.0
                vsub_body[i] = 0.0
                for e in range(3):
                    fb_force[i, e] = 0.0
                    fb_torque[i, e] = 0.0
            for k in range(m_s):
                bi, ki = sb[k], sk[k]
                ox_, oy_, oz_ = _qrot(
                    q[bi, 0],
                    q[bi, 1],
                    q[bi, 2],
                    q[bi, 3],
                    s_off[bi, ki, 0],
                    s_off[bi, ki, 1],
                    s_off[bi, ki, 2],
                )
                cen[k, 0] = x[bi, 0] + ox_
                cen[k, 1] = x[bi, 1] + oy_
                cen[k, 2] = x[bi, 2] + oz_
                rad[k] = s_rad[bi, ki]
                ins = _sphere_contact(
                    g, wv, cfg, cfgf, ts, cen[k], rad[k], feat, tri, mc[k], want_n, memo, wt
                )
                inside[k] = 1.0 if ins else 0.0
            for k in range(m_s):
                bi = sb[k]
                r = rad[k]
                pen = mc[k, 0]
                real = act[bi] & (inside[k] != 0)
                water_solid = real & (sinking[bi] == 0) & (not buoy)
                use_f = real & (not water_solid)
                if use_f:
                    pen_c[k] = floor_y + r - cen[k, 1]
                    cn[k, 0], cn[k, 1], cn[k, 2] = 0.0, 1.0, 0.0
                    px_, py_, pz_ = cen[k, 0], floor_y, cen[k, 2]
                    vs[k, 0] = vs[k, 1] = vs[k, 2] = 0.0
                else:
                    pen_c[k] = pen
                    cn[k, 0], cn[k, 1], cn[k, 2] = mc[k, 1], mc[k, 2], mc[k, 3]
                    px_, py_, pz_ = mc[k, 4], mc[k, 5], mc[k, 6]
                    vs[k, 0], vs[k, 1], vs[k, 2] = mc[k, 7], mc[k, 8], mc[k, 9]
                on[k] = (water_solid | use_f) & (pen_c[k] > 0)
                # flags kept in the contact arrays' spare slots: water_on, water_solid
                water_on = on[k] & water_solid
                target[k] = 1.0 if water_on else 0.0  # temporarily: water_on
                mu[k] = 1.0 if water_solid else 0.0  # temporarily: water_solid
                ra[k, 0], ra[k, 1], ra[k, 2] = px_ - x[bi, 0], py_ - x[bi, 1], pz_ - x[bi, 2]
                if water_on:
                    wet[bi] = 1.0
                vsub[k] = 0.0
                if buoy:
                    req = math.pow(3.0 * s_vol[bi, sk[k]] * volume[bi] / (4.0 * math.pi), 1.0 / 3.0)
                    dist = r - pen
                    hh = min(max(req - dist, 0.0), 2.0 * req)
                    vsub[k] = math.pi * hh * hh * (3.0 * req - hh) / 3.0 if real else 0.0
                    fb = rho[0] * gravity[0] * vsub[k]
                    fb_force[bi, 1] += fb
                    lx, ly, lz = cen[k, 0] - x[bi, 0], cen[k, 1] - x[bi, 1], cen[k, 2] - x[bi, 2]
                    tx, ty, tz = _cross(lx, ly, lz, 0.0, fb, 0.0)
                    fb_torque[bi, 0] += tx
                    fb_torque[bi, 1] += ty
                    fb_torque[bi, 2] += tz
                    vsub_body[bi] += vsub[k]
                if sink & (pen > r) & real:
                    drag_under[bi] = 1.0
            for i in range(n_b):
                if buoy:
                    for e in range(3):
                        v[i, e] += fb_force[i, e] * inv_m[i] * h
                    for e in range(3):
                        w[i, e] += (
                            inv_i[i, e, 0] * fb_torque[i, 0]
                            + inv_i[i, e, 1] * fb_torque[i, 1]
                            + inv_i[i, e, 2] * fb_torque[i, 2]
                        ) * h
                    wet[i] = min(max(vsub_body[i] / volume[i], 0.0), 1.0)
                    drag = water_drag[0] * wet[i]
                else:
                    drag = lin_drag[0] * wet[i]
                if sink:
                    wd = water_drag[0] if (sinking[i] != 0 and drag_under[i] != 0) else 0.0
                    drag = max(drag, wd)
                dv_ = 1.0 + drag * h
                dw_ = 1.0 + ang_drag[0] * h * wet[i]
                for e in range(3):
                    v[i, e] = v[i, e] / dv_
                    w[i, e] = w[i, e] / dw_
            for k in range(m_s):
                bi = sb[k]
                cx, cy, cz = _cross(w[bi, 0], w[bi, 1], w[bi, 2], ra[k, 0], ra[k, 1], ra[k, 2])
                vn0[k] = (
                    (v[bi, 0] + cx - vs[k, 0]) * cn[k, 0]
                    + (v[bi, 1] + cy - vs[k, 1]) * cn[k, 1]
                    + (v[bi, 2] + cz - vs[k, 2]) * cn[k, 2]
                )
            # the water-on / water-solid flags out of the spare slots, then the real values
            water_on_f = ws[o : o + m_s]
            solid_f = ws[o + m_s : o + 2 * m_s]
            for k in range(m_s):
                bi = sb[k]
                water_on_f[k] = target[k]
                solid_f[k] = mu[k]
                target[k] = -restitution[bi] * vn0[k] if vn0[k] < -BOUNCE_THRESHOLD else 0.0
                mu[k] = friction[bi]
                ca[k] = bi
                cb[k] = n_b
                rb[k, 0] = rb[k, 1] = rb[k, 2] = 0.0
            for p in range(n_pair):
                k = m_s + p
                sa, sb2 = pa_[p], pb_[p]
                ia, ib = sb[sa], sb[sb2]
                dx = cen[sa, 0] - cen[sb2, 0]
                dy = cen[sa, 1] - cen[sb2, 1]
                dz = cen[sa, 2] - cen[sb2, 2]
                dist = math.sqrt(max(dx * dx + dy * dy + dz * dz, 1e-18))
                nx_, ny_, nz_ = dx / dist, dy / dist, dz / dist
                pp = rad[sa] + rad[sb2] - dist
                ppen[p] = pp
                on[k] = act[ia] & act[ib] & (pp > 0)
                off = rad[sb2] - 0.5 * pp
                ptx = cen[sb2, 0] + nx_ * off
                pty = cen[sb2, 1] + ny_ * off
                ptz = cen[sb2, 2] + nz_ * off
                ra[k, 0], ra[k, 1], ra[k, 2] = ptx - x[ia, 0], pty - x[ia, 1], ptz - x[ia, 2]
                rb[k, 0], rb[k, 1], rb[k, 2] = ptx - x[ib, 0], pty - x[ib, 1], ptz - x[ib, 2]
                ax, ay, az = _cross(w[ia, 0], w[ia, 1], w[ia, 2], ra[k, 0], ra[k, 1], ra[k, 2])
                bx, by, bz = _cross(w[ib, 0], w[ib, 1], w[ib, 2], rb[k, 0], rb[k, 1], rb[k, 2])
                pvn = (
                    (v[ia, 0] + ax - v[ib, 0] - bx) * nx_
                    + (v[ia, 1] + ay - v[ib, 1] - by) * ny_
                    + (v[ia, 2] + az - v[ib, 2] - bz) * nz_
                )
                pe = 0.5 * (restitution[ia] + restitution[ib])
                target[k] = -pe * pvn if pvn < -BOUNCE_THRESHOLD else 0.0
                mu[k] = 0.5 * (friction[ia] + friction[ib])
                cn[k, 0], cn[k, 1], cn[k, 2] = nx_, ny_, nz_
                vs[k, 0] = vs[k, 1] = vs[k, 2] = 0.0
                ca[k] = ia
                cb[k] = ib
            _solve(v, w, inv_m, inv_i, ca, cb, ra, rb, cn, vs, target, on, mu, iters, lam, solve_ws)
            if player >= 0:
                any_mine = False
                rise = -np.inf
                for k in range(m_s):
                    if (sb[k] == player) & (solid_f[k] != 0) & (mc[k, 0] > -PLAYER_HOVER):
                        any_mine = True
                        rise = max(rise, vs[k, 1])
                if any_mine:
                    v[player, 1] = min(v[player, 1], max(rise, 0.0) + PLAYER_CLIMB)
            for i in range(n_b):
                a = 1.0 if act[i] else 0.0
                for e in range(3):
                    v[i, e] *= a
                    w[i, e] *= a
                for e in range(3):
                    x[i, e] += v[i, e] * h
                qw, qx, qy, qz = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
                ox_, oy_, oz_ = w[i, 0], w[i, 1], w[i, 2]
                nw_ = qw + h * (-0.5 * (ox_ * qx + oy_ * qy + oz_ * qz))
                nx_ = qx + h * (0.5 * (ox_ * qw + oy_ * qz - oz_ * qy))
                ny_ = qy + h * (0.5 * (oy_ * qw + oz_ * qx - ox_ * qz))
                nz_ = qz + h * (0.5 * (oz_ * qw + ox_ * qy - oy_ * qx))
                ln = math.sqrt(max(nw_ * nw_ + nx_ * nx_ + ny_ * ny_ + nz_ * nz_, 1e-24))
                q[i, 0], q[i, 1], q[i, 2], q[i, 3] = nw_ / ln, nx_ / ln, ny_ / ln, nz_ / ln
                dmax[i] = 0.0
                wsum[i] = 0.0
                nsum[i, 0] = nsum[i, 1] = nsum[i, 2] = 0.0
                cnt[i] = 0.0
            # position-only correction of the deepest contact of each body
            for k in range(m_s):
                depth = max(pen_c[k] - SLOP, 0.0) if on[k] else 0.0
                pen_c[k] = depth
                dmax[sb[k]] = max(dmax[sb[k]], depth)
            for k in range(m_s):
                bi = sb[k]
                if (pen_c[k] >= dmax[bi]) & (pen_c[k] > 0):
                    wsum[bi] += 1.0
                    nsum[bi, 0] += cn[k, 0]
                    nsum[bi, 1] += cn[k, 1]
                    nsum[bi, 2] += cn[k, 2]
            for i in range(n_b):
                sc = BETA * dmax[i] / max(wsum[i], 1.0)
                for e in range(3):
                    x[i, e] += sc * nsum[i, e]
            if n_pair > 0:
                for p in range(n_pair):
                    if on[m_s + p]:
                        cnt[sb[pa_[p]]] += 1.0
                        cnt[sb[pb_[p]]] += 1.0
                for p in range(n_pair):
                    k = m_s + p
                    ia, ib = sb[pa_[p]], sb[pb_[p]]
                    spl = 1.0 / max(max(cnt[ia], cnt[ib]), 1.0)
                    corr = max(ppen[p] - SLOP, 0.0) * spl * BETA if on[k] else 0.0
                    tot = max(inv_m[ia] + inv_m[ib], 1e-12)
                    fa = corr * inv_m[ia] / tot
                    fb2 = corr * inv_m[ib] / tot
                    for e in range(3):
                        x[ia, e] += fa * cn[k, e]
                        x[ib, e] -= fb2 * cn[k, e]
            # what this substep leaves for the pushes
            for k in range(m_s):
                bi = sb[k]
                wo_ = water_on_f[k] != 0
                if wo_ | (vsub[k] > 0):
                    touched_now[bi] = 1.0
                lam_sum[k] += lam[k] if wo_ else 0.0
                vsub_sum[k] += vsub[k]
                appr = vn0[k] if wo_ else 0.0
                if seen[k] == 0:
                    approach[k] = appr
                if appr != 0:
                    seen[k] = 1.0

        # 3. the pushes (Eq. 2) and the click
        for i in range(n_b):
            touchedo[i] = touched0[i] or touched_now[i] != 0
        if contact_mode or buoy:
            for k in range(m_s):
                bi = sb[k]
                for e in range(3):
                    pts[k, e] = mc[k, 10 + e]
                    nrm[k, e] = mc[k, 13 + e]
                if buoy:
                    f = rho[0] * gravity[0] * vsub_sum[k] / s_n
                else:
                    f = lam_sum[k] / dt[0]
                frc[k] = f if act[bi] else 0.0
            n_push = m_s
            cq = _surface(g, wv, cfg, cfgf, t[0], cpoint[0], cpoint[2], 2, True)
        else:
            for i in range(n_b):
                cmin[i] = 0.0
            for k in range(m_s):
                cmin[sb[k]] = min(cmin[sb[k]], approach[k])
            for j in range(k_p):
                bi = pb[j]
                px_ = x[bi, 0] + poff[j]
                pz_ = x[bi, 2]
                sq = _surface(g, wv, cfg, cfgf, t[0] + dt[0], px_, pz_, 2, True)
                pts[j, 0], pts[j, 1], pts[j, 2] = px_, sq[7], pz_
                nrm[j, 0], nrm[j, 1], nrm[j, 2] = sq[8], sq[9], sq[10]
                pusher = touchedo[bi] or bi == player
                above = x[bi, 1] > sq[0]
                ok = act[bi] and pusher and sq[11] and above and sinking[bi] == 0
                impact = 0.0
                new_contact = touched_now[bi] != 0 and not incontact0[bi]
                if poff[j] == 0.0 and new_contact:
                    impact = abs(mass[bi] * cmin[bi])
                frc[j] = mass[bi] * gravity[0] + impact if ok else 0.0
            n_push = k_p
            cq = _surface(g, wv, cfg, cfgf, t[0] + dt[0], cpoint[0], cpoint[2], 2, True)
        off = force_offset[0] - CLICK_OFFSET
        pts[n_push, 0] = cpoint[0] - off * cq[8]
        pts[n_push, 1] = cq[7] - off * cq[9]
        pts[n_push, 2] = cpoint[2] - off * cq[10]
        nrm[n_push, 0], nrm[n_push, 1], nrm[n_push, 2] = cq[8], cq[9], cq[10]
        frc[n_push] = water_click if cq[11] else 0.0

        # 4. leaving the pool
        for i in range(n_b):
            outside = (
                x[i, 0] < cfgf[3] or x[i, 0] > cfgf[4] or x[i, 2] < cfgf[5] or x[i, 2] > cfgf[6]
            )
            gone = act[i] and outside and x[i, 1] < floor_y
            a = act[i] and not gone
            keep = 1.0 if a else 0.0
            acto[i] = a
            touchedo[i] = touchedo[i] and a
            incontacto[i] = touched_now[i] != 0 and a
            for e in range(3):
                xo[i, e] = x[i, e]
                vo[i, e] = v[i, e] * keep
                wo[i, e] = w[i, e] * keep
            for e in range(4):
                qo[i, e] = q[i, e]

    @_jit_hot
    def _water_step(g, pts, nrm, frc, spring, damping, force_offset, dt, out, ft):
        """DESIGN.md's water step (`jaxwater._water._step_rows`) with the pushes just
        computed: Eq. 1 velocity changes, then springs and damping. out: the 6 new rows.

        In the scene's dtype ft, as the JAX step: each push is one loop over the vertices,
        without branches, which LLVM vectorises (float64 square roots and divisions there
        cost 4x float32's); a push of zero force adds exactly nothing, so it is skipped."""
        ux, uy, uz, vx, vy, vz = g[3], g[4], g[5], g[6], g[7], g[8]
        rx, ry, rz = g[0], g[1], g[2]
        oux, ouy, ouz, ovx, ovy, ovz = out
        n_v = ux.shape[0]
        for i in range(n_v):
            ovx[i] = vx[i]
            ovy[i] = vy[i]
            ovz[i] = vz[i]
        fo = force_offset[0]
        h = dt[0]
        one = ft(1.0)
        tiny_r2 = ft(TINY_R2)
        for kk in range(frc.shape[0]):
            f_dt = frc[kk] * h
            if f_dt == 0.0:
                continue
            n0, n1, n2 = nrm[kk, 0], nrm[kk, 1], nrm[kk, 2]
            q0, q1, q2 = pts[kk, 0] + fo * n0, pts[kk, 1] + fo * n1, pts[kk, 2] + fo * n2
            t0, t1, t2 = -n0 * f_dt, -n1 * f_dt, -n2 * f_dt
            for i in range(n_v):
                dx = (rx[i] + ux[i]) - q0
                dy = (ry[i] + uy[i]) - q1
                dz = (rz[i] + uz[i]) - q2
                r2 = dx * dx + dy * dy + dz * dz
                tiny = r2 < tiny_r2
                w = one + r2
                sc = f_dt / math.sqrt((one if tiny else r2) * w * w)
                ovx[i] += t0 if tiny else dx * sc
                ovy[i] += t1 if tiny else dy * sc
                ovz[i] += t2 if tiny else dz * sc
        ks = spring[0] * h
        damp = one - damping[0] * h
        for i in range(n_v):
            a = (ovx[i] - ux[i] * ks) * damp
            b = (ovy[i] - uy[i] * ks) * damp
            c = (ovz[i] - uz[i] * ks) * damp
            ovx[i], ovy[i], ovz[i] = a, b, c
            oux[i] = ux[i] + a * h
            ouy[i] = uy[i] + b * h
            ouz[i] = uz[i] + c * h

    work_size = _jit(_work_size_py)

    # ------------------------------------------------------------------- the FFI handler

    @_jit
    def _data(table, i):
        """Data pointer of the i-th XLA_FFI_Buffer of an argument or result table."""
        return _words(table[i], 4)[3]

    @_jit
    def _view(addr, shape, dtype):
        return carray(_ptr(addr), shape, dtype=dtype)

    _I32, _B, _F32, _F64 = np.int32, np.bool_, np.float32, np.float64

    @_jit_inline
    def _scratch_rows(addr, n_v, like):
        """6 water rows at addr, 8 bytes an entry (a copy of the carry's rows)."""
        return (
            _view(addr, (n_v,), like),
            _view(addr + 8 * n_v, (n_v,), like),
            _view(addr + 16 * n_v, (n_v,), like),
            _view(addr + 24 * n_v, (n_v,), like),
            _view(addr + 32 * n_v, (n_v,), like),
            _view(addr + 40 * n_v, (n_v,), like),
        )

    @_jit_inline
    def _scratch_body(addr, n_b, like):
        """A body state (x, q, v, w) and its 3 flags at addr, 8 bytes an entry."""
        body = (
            _view(addr, (n_b, 3), like),
            _view(addr + 24 * n_b, (n_b, 4), like),
            _view(addr + 56 * n_b, (n_b, 3), like),
            _view(addr + 80 * n_b, (n_b, 3), like),
        )
        flags = (
            _view(addr + 104 * n_b, (n_b,), _B),
            _view(addr + 112 * n_b, (n_b,), _B),
            _view(addr + 120 * n_b, (n_b,), _B),
        )
        return body, flags

    @_jit
    def _handle(frame, like):
        """Serve one XLA FFI call frame (C API, xla/ffi/api/c_api.h); 0 = success."""
        fr = carray(frame, (22,), dtype=np.int64)
        ext = fr[1]
        if ext != 0:
            # The metadata query: report the FFI API version this handler speaks (0.3).
            e = _words(ext, 4)
            if (e[1] & 0xFFFFFFFF) == 1:
                md = e[3]
                mw = _words(md, 6)
                mw[1] = 28  # XLA_FFI_Api_Version struct size
                mw[2] = 0
                mi = _view(md, (12,), _I32)
                mi[6] = 0  # major
                mi[7] = 3  # minor
                mi[8] = 0  # traits
                mw[5] = 0  # state type id: none
            return 0
        args = _words(fr[9], N_ARGS)
        rets = _words(fr[14], N_RETS)
        cfg = _view(_data(args, 0), (_NCFG,), _I32)
        cfgf = _view(_data(args, 1), (_NCFGF,), like)
        n_b, n_p, m_s, k_p = (
            np.int64(cfg[_NB]),
            np.int64(cfg[_NP]),
            np.int64(cfg[_M]),
            np.int64(cfg[_K]),
        )
        n_pair, n_w, n_v = np.int64(cfg[_NPAIR]), np.int64(cfg[_NW]), np.int64(cfg[_NV])
        k_out = (m_s if (cfg[_CONTACT] != 0 or cfg[_BUOY] != 0) else k_p) + 1
        g = (
            _view(_data(args, 8), (n_v,), like),
            _view(_data(args, 9), (n_v,), like),
            _view(_data(args, 10), (n_v,), like),
            _view(_data(args, 11), (n_v,), like),
            _view(_data(args, 12), (n_v,), like),
            _view(_data(args, 13), (n_v,), like),
            _view(_data(args, 14), (n_v,), like),
            _view(_data(args, 15), (n_v,), like),
            _view(_data(args, 16), (n_v,), like),
        )
        wv = (
            _view(_data(args, 17), (n_w,), like),
            _view(_data(args, 18), (n_w,), like),
            _view(_data(args, 19), (n_w,), like),
            _view(_data(args, 20), (n_w,), like),
            _view(_data(args, 21), (n_w,), like),
        )
        one = (1,)
        n_s = np.int64(cfg[_NSTEPS])
        every = np.int64(cfg[_EVERY])
        n_rec = n_s // every
        n_rr = n_rec if cfg[_RECROWS] != 0 else 1  # rows kept at every record, or at the end
        moves = _view(_data(args, 29), (n_s, 2), like)
        cpoints = _view(_data(args, 30), (n_s, 3), like)
        cforces = _view(_data(args, 31), (n_s,), like)
        dt = _view(_data(args, 35), one, like)
        t_rec = _view(_data(rets, 17), (n_rec,), like)
        t_now = _view(_data(args, 32), one, like)[0]
        pts = _view(_data(rets, 7), (k_out, 3), like)
        nrm = _view(_data(rets, 8), (k_out, 3), like)
        frc = _view(_data(rets, 9), (k_out,), like)
        ws = _view(_data(rets, 10), (work_size(n_b, m_s, n_pair, n_v, n_w),), _F64)
        # The carry lives in: the inputs (first step), the records (outputs with a leading
        # axis: the state after every `every` steps; the rows only where asked, else once
        # at the end) and two scratch copies (8 bytes an entry) for the steps in between.
        rows_in = (g[3], g[4], g[5], g[6], g[7], g[8])
        body_in = (
            _view(_data(args, 22), (n_b, 3), like),
            _view(_data(args, 23), (n_b, 4), like),
            _view(_data(args, 24), (n_b, 3), like),
            _view(_data(args, 25), (n_b, 3), like),
        )
        flags_in = (
            _view(_data(args, 26), (n_b,), _B),
            _view(_data(args, 27), (n_b,), _B),
            _view(_data(args, 28), (n_b,), _B),
        )
        rows_rec = (
            _view(_data(rets, 11), (n_rr, n_v), like),
            _view(_data(rets, 12), (n_rr, n_v), like),
            _view(_data(rets, 13), (n_rr, n_v), like),
            _view(_data(rets, 14), (n_rr, n_v), like),
            _view(_data(rets, 15), (n_rr, n_v), like),
            _view(_data(rets, 16), (n_rr, n_v), like),
        )
        body_rec = (
            _view(_data(rets, 0), (n_rec, n_b, 3), like),
            _view(_data(rets, 1), (n_rec, n_b, 4), like),
            _view(_data(rets, 2), (n_rec, n_b, 3), like),
            _view(_data(rets, 3), (n_rec, n_b, 3), like),
        )
        flags_rec = (
            _view(_data(rets, 4), (n_rec, n_b), _B),
            _view(_data(rets, 5), (n_rec, n_b), _B),
            _view(_data(rets, 6), (n_rec, n_b), _B),
        )
        st = _data(rets, 18)
        half = 8 * (6 * n_v + 16 * n_b)
        rows_a = _scratch_rows(st, n_v, like)
        rows_b = _scratch_rows(st + half, n_v, like)
        body_a, flags_a = _scratch_body(st + 48 * n_v, n_b, like)
        body_b, flags_b = _scratch_body(st + half + 48 * n_v, n_b, like)
        t_box = _view(st + 2 * half, one, like)  # the time of the step, as bodies_step takes it
        rows_src, body_src, flags_src = rows_in, body_in, flags_in
        rows_src_a = body_src_a = False  # whether the source is scratch copy a
        # the inputs that stay the same over the steps
        slot_body = _view(_data(args, 2), (m_s,), _I32)
        slot_sphere = _view(_data(args, 3), (m_s,), _I32)
        push_body = _view(_data(args, 4), (k_p,), _I32)
        push_off = _view(_data(args, 5), (k_p,), like)
        pair_a = _view(_data(args, 6), (n_pair,), _I32)
        pair_b = _view(_data(args, 7), (n_pair,), _I32)
        spring = _view(_data(args, 33), one, like)
        force_offset = _view(_data(args, 34), one, like)
        gravity = _view(_data(args, 36), one, like)
        rho = _view(_data(args, 37), one, like)
        lin_drag = _view(_data(args, 38), one, like)
        ang_drag = _view(_data(args, 39), one, like)
        water_drag = _view(_data(args, 40), one, like)
        mass = _view(_data(args, 41), (n_b,), like)
        inertia = _view(_data(args, 42), (n_b, 3), like)
        restitution = _view(_data(args, 43), (n_b,), like)
        friction = _view(_data(args, 44), (n_b,), like)
        brad = _view(_data(args, 45), (n_b,), like)
        volume = _view(_data(args, 46), (n_b,), like)
        s_off = _view(_data(args, 47), (n_b, n_p, 3), like)
        s_rad = _view(_data(args, 48), (n_b, n_p), like)
        s_vol = _view(_data(args, 49), (n_b, n_p), like)
        damping = _view(_data(args, 50), one, like)
        for step in range(n_s):
            rec = (step + 1) % every == 0
            r = (step + 1) // every - 1
            if rec:
                body_dst = (body_rec[0][r], body_rec[1][r], body_rec[2][r], body_rec[3][r])
                flags_dst = (flags_rec[0][r], flags_rec[1][r], flags_rec[2][r])
                body_dst_a = False
            elif body_src_a:
                body_dst, flags_dst, body_dst_a = body_b, flags_b, False
            else:
                body_dst, flags_dst, body_dst_a = body_a, flags_a, True
            if (rec and n_rr == n_rec) or step == n_s - 1:
                k = r if n_rr == n_rec else 0
                rows_dst = (
                    rows_rec[0][k],
                    rows_rec[1][k],
                    rows_rec[2][k],
                    rows_rec[3][k],
                    rows_rec[4][k],
                    rows_rec[5][k],
                )
                rows_dst_a = False
            elif rows_src_a:
                rows_dst, rows_dst_a = rows_b, False
            else:
                rows_dst, rows_dst_a = rows_a, True
            t_box[0] = t_now
            gk = (g[0], g[1], g[2]) + rows_src
            bodies_step(
                cfg,
                cfgf,
                slot_body,
                slot_sphere,
                push_body,
                push_off,
                pair_a,
                pair_b,
                gk,
                wv,
                body_src[0],
                body_src[1],
                body_src[2],
                body_src[3],
                flags_src[0],
                flags_src[1],
                flags_src[2],
                moves[step],
                cpoints[step],
                cforces[step : step + 1],
                t_box,
                spring,
                force_offset,
                dt,
                gravity,
                rho,
                lin_drag,
                ang_drag,
                water_drag,
                mass,
                inertia,
                restitution,
                friction,
                brad,
                volume,
                s_off,
                s_rad,
                s_vol,
                body_dst[0],
                body_dst[1],
                body_dst[2],
                body_dst[3],
                flags_dst[0],
                flags_dst[1],
                flags_dst[2],
                pts,
                nrm,
                frc,
                ws,
            )
            _water_step(
                gk,
                pts,
                nrm,
                frc,
                spring,
                damping,
                force_offset,
                dt,
                rows_dst,
                like,
            )
            t_now = like(t_now + dt[0])  # in the scene's dtype, as the JAX step
            if rec:
                t_rec[r] = t_now
            rows_src, body_src, flags_src = rows_dst, body_dst, flags_dst
            rows_src_a, body_src_a = rows_dst_a, body_dst_a
        return 0


def _handler(ft):
    """The C entry point for float dtype ft, compiled on first use (about 40 s once; numba
    caches it on disk, so later processes load it in about a second)."""
    ft = np.dtype(ft)
    if ft not in _HANDLERS:
        sig = types.voidptr(types.voidptr)
        if ft == np.float32:

            @numba.cfunc(sig, cache=True)
            def handler_f32(frame):
                return _ptr(_handle(frame, _F32))

            _HANDLERS[ft] = handler_f32
        else:

            @numba.cfunc(sig, cache=True)
            def handler_f64(frame):
                return _ptr(_handle(frame, _F64))

            _HANDLERS[ft] = handler_f64
    return _HANDLERS[ft]


_HANDLERS: dict = {}


# ----------------------------------------------------------------------------- JAX side

_REGISTERED: set[str] = set()


_FAILED: list[str] = []  # why compiling the kernel failed, if it did (then JAX runs)


def supported(scene) -> bool:
    """Whether the native kernel serves this scene now (else the JAX reference runs): numba
    is there and not switched off, JAX runs on the CPU (the call is an XLA CPU custom call;
    on other backends the JAX code runs there), the scene has bodies on a grid of at least
    4 x 4 vertices, and the kernel compiled."""
    import jax

    nx, nz = scene.mesh.shape
    ft = np.dtype(scene.initial.position.dtype)
    if not (
        enabled()
        and not _FAILED
        and jax.default_backend() == "cpu"
        and scene.bodies.n >= 1
        and nx >= 4
        and nz >= 4
        and ft in (np.float32, np.float64)
    ):
        return False
    try:
        _target(ft)
    except Exception as err:  # pragma: no cover - a broken numba / LLVM install
        import warnings

        _FAILED.append(f"{type(err).__name__}: {err}")
        warnings.warn(
            f"jaxwater: the native bodies kernel did not compile ({_FAILED[0]}); scenes "
            "run on the JAX path (same results, slower)",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    return True


def warm(dtypes=("float32",)) -> None:
    """Compile (or load from numba's disk cache) the kernel for these dtypes now."""
    for ft in dtypes:
        _target(np.dtype(ft))


def _target(ft) -> str:
    import jax

    name = f"jaxwater_bodies_{np.dtype(ft).name}"
    if name not in _REGISTERED:
        handler = _handler(ft)
        fn = ctypes.cast(handler.address, ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p))
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(fn), platform="cpu")
        _REGISTERED.add(name)
    return name


def _call(scene, rest, rows, bs, t, ctrl):
    """One step by the custom call: returns what `jaxwater.scene._step_reference` returns."""
    import jax
    import jax.numpy as jnp

    ctrls = tuple(jnp.expand_dims(jnp.asarray(c), 0) for c in ctrl)
    rows, bs, pts, nrm, frc, _ = _call_records(scene, rest, rows, bs, t, ctrls, 1, False)
    return tuple(r[0] for r in rows), jax.tree.map(lambda a: a[0], bs), pts, nrm, frc


def _call_records(scene, rest, rows, bs, t, ctrls, every, rec_rows):
    """The custom call itself: n = len(ctrls[0]) steps (ctrls = per-step move (n, 2), click
    points (n, 3), click forces (n,)) in one call, keeping the state after every `every`
    steps (n a multiple of it). Returns the water rows after each of them if rec_rows, else
    after the last step only (leading axis n / every or 1), the `BodyState` and the time
    after each of them (leading axis n / every), and the last step's push points, normals
    and forces."""
    import jax
    import jax.numpy as jnp

    from .bodies import BodyState

    bd, mesh = scene.bodies, scene.mesh
    ft = bs.position.dtype
    nx, nz = mesh.shape
    n_b = bd.n
    m_s, k_p = len(bd.sphere_slots), len(bd.push_slots)
    pairs = np.array(scene.pairs, np.int32).reshape(-1, 2)
    at_contacts = scene.buoyancy or scene.push_mode == "contact"
    k_out = (m_s if at_contacts else k_p) + 1
    cfg = np.zeros(_NCFG, np.int32)
    cfg[[_NX, _NZ, _NB, _NP, _M, _SUB, _ITER, _PLAYER]] = (
        nx,
        nz,
        n_b,
        bd.p,
        m_s,
        scene.substeps,
        scene.iterations,
        scene.player,
    )
    move, cpoint, cforce = ctrls
    n_s = int(np.shape(move)[0])
    if n_s < 1 or every < 1 or n_s % every:
        raise ValueError(f"a native call needs n >= 1 steps in whole records; got {n_s}, {every}")
    n_rec = n_s // every
    n_rr = n_rec if rec_rows else 1
    cfg[[_SINK, _BUOY, _CONTACT, _K, _NPAIR, _NW, _NV, _NSTEPS]] = (
        scene.sink,
        scene.buoyancy,
        scene.push_mode == "contact",
        k_p,
        len(pairs),
        scene.waves.n_waves,
        mesh.n_vertices,
        n_s,
    )
    cfg[[_EVERY, _RECROWS]] = every, bool(rec_rows)
    x0, x1, z0, z1 = mesh.bounds
    cfgf = np.array([mesh.spacing, *mesh.origin, x0, x1, z0, z1, scene.floor_y], ft)
    slots = np.array(bd.sphere_slots, np.int32).reshape(-1, 2)
    push = bd.push_slots
    pb = np.array([s[0] for s in push], np.int32)
    poff = np.array([s[1] for s in push], ft)
    prm, wv = scene.params, scene.waves

    def a(v):
        return jnp.asarray(v, ft)

    args = [
        cfg,
        cfgf,
        slots[:, 0].copy(),
        slots[:, 1].copy(),
        pb,
        poff,
        pairs[:, 0].copy(),
        pairs[:, 1].copy(),
        *(a(r) for r in rest),
        *(a(r) for r in rows),
        *(a(v) for v in (wv.amplitude, wv.kx, wv.kz, wv.omega, wv.phase)),
        a(bs.position),
        a(bs.orientation),
        a(bs.velocity),
        a(bs.angular_velocity),
        jnp.asarray(bs.active, bool),
        jnp.asarray(bs.touched, bool),
        jnp.asarray(bs.in_contact, bool),
        a(move),
        a(cpoint),
        a(cforce),
        a(t),
        *(a(v) for v in (prm.spring, prm.force_offset, prm.dt)),
        *(
            a(v)
            for v in (
                scene.gravity,
                scene.water_density,
                scene.linear_drag,
                scene.angular_drag,
                scene.water_drag,
            )
        ),
        *(a(v) for v in (bd.mass, bd.inertia, bd.restitution, bd.friction)),
        *(a(v) for v in (bd.bounding_radius, bd.volume)),
        *(a(v) for v in (bd.sphere_offset, bd.sphere_radius, bd.sphere_volume)),
        a(prm.damping),
    ]
    assert len(args) == N_ARGS
    sd = jax.ShapeDtypeStruct
    shapes = [
        sd((n_rec, n_b, 3), ft),
        sd((n_rec, n_b, 4), ft),
        sd((n_rec, n_b, 3), ft),
        sd((n_rec, n_b, 3), ft),
        sd((n_rec, n_b), bool),
        sd((n_rec, n_b), bool),
        sd((n_rec, n_b), bool),
        sd((k_out, 3), ft),
        sd((k_out, 3), ft),
        sd((k_out,), ft),
        # float64 scratch, declared as int32 pairs (float64 needs jax_enable_x64)
        sd(
            (2 * _work_size_py(n_b, m_s, len(pairs), mesh.n_vertices, scene.waves.n_waves),),
            np.int32,
        ),
        *(sd((n_rr, mesh.n_vertices), ft) for _ in range(6)),  # the water's rows
        sd((n_rec,), ft),  # the time at each record
        sd((_state_words(n_b, mesh.n_vertices),), np.int32),  # the carry between records
    ]
    # (input_output_aliases for the rows and the body state took the scan's carry copies
    # from 15 to 2 kernels a step, but measured slower: 0.44x against 0.55-0.64x of the
    # water-only rollout's steps/s, two interleaved runs.)
    out = jax.ffi.ffi_call(_target(ft), shapes, vmap_method="sequential")(*args)
    x, q, v, w, act, touched, in_contact, pts, nrm, frc, _ = out[:11]
    t_rec = out[17].reshape((n_rec,) + jnp.shape(t))
    nbs = BodyState(
        position=x,
        orientation=q,
        velocity=v,
        angular_velocity=w,
        active=act,
        touched=touched,
        in_contact=in_contact,
    )
    return tuple(out[11:17]), nbs, pts, nrm, frc, t_rec


def _custom(reference, native_fn, args):
    """native_fn(*args) with reference(*args)'s derivatives (a custom JVP; under
    differentiation the primal comes from the reference too)."""
    import equinox as eqx
    import jax

    dyn, static = eqx.partition(args, eqx.is_array)
    leaves, tdef = jax.tree_util.tree_flatten(dyn)

    def whole(ls):
        return eqx.combine(jax.tree_util.tree_unflatten(tdef, list(ls)), static)

    @jax.custom_jvp
    def native(*ls):
        return native_fn(*whole(ls))

    @native.defjvp
    def _jvp(primals, tangents):
        return jax.jvp(lambda *ls: reference(*whole(ls)), primals, tangents)

    return native(*leaves)


def scene_step(reference, scene, rest, rows, bs, t, ctrl):
    """`reference(scene, rest, rows, bs, t, ctrl)` (jaxwater.scene._step_reference: new rows,
    BodyState, push points, normals, forces) computed by the native kernel, with the
    reference's derivatives (a custom JVP)."""
    return _custom(reference, _call, (scene, rest, rows, bs, t, ctrl))


def scene_records(reference, scene, rest, carry, ctrls, every, rec_rows):
    """`reference(scene, rest, carry, ctrls)`: the carry (rows, BodyState, t) after every
    `every` of the len(ctrls[0]) steps, stacked (the rows only if rec_rows, else once at
    the end), computed by one native call, with the reference's derivatives (a custom
    JVP)."""

    def native_fn(scene, rest, carry, ctrls):
        rows, bs, t = carry
        rows, nbs, _, _, _, t_rec = _call_records(scene, rest, rows, bs, t, ctrls, every, rec_rows)
        return rows, nbs, t_rec

    return _custom(reference, native_fn, (scene, rest, carry, ctrls))


if __name__ == "__main__":  # `python -m jaxwater._native`: warm the cache (make does this)
    import sys
    import time

    t0 = time.perf_counter()
    warm(sys.argv[1:] or ("float32",))
    print(f"jaxwater: native bodies kernel ready in {time.perf_counter() - t0:.1f} s")
