"""The colliders of the paper's pool: the deformed water mesh, its walls and floor.

Physics module (no rendering imports), below `bodies` and `scene`. Everything a body meets
is here, written once in JAX and vectorised over queries x candidate triangles:

- `raycast_down`: Unity's ``Physics.Raycast`` straight down against the water's mesh
  collider as it is now (rest + displacement + wave height, the triangles as drawn). It
  returns the first triangle hit, its face normal (Unity's ``hit.normal`` on a mesh
  collider) and whether anything was hit at all. Like Unity with its default
  ``Physics.queriesHitBackfaces = false``, a ray hits front faces only: an inverted
  triangle (its face normal points down) lets the ray through to what lies below.
- `surface_contact`: the closest point of the deformed surface to contact spheres, searched
  over the cells around the triangle under each sphere (the water as a solid surface, the
  way a rigid body meets Unity's non-convex mesh collider).
- `Boxes` and `unity_pool`: the static walls and floor of the paper's ``PoolScene`` as
  axis-aligned boxes; `box_contacts` (spheres against them) and `ray_box_tops` (what a
  downward ray hits of them).

Candidate windows. Under jit every query looks at a block of cells of static size around its
rest cell. A vertex that has moved sideways by D can reach a query point only from a cell
at most 1 + D / spacing cells away, so `raycast_down` with ``window=W`` is exact while every
vertex has moved sideways by less than W * spacing (`sideways_reach`); the scene checks that
bound every step and refuses a run that breaks it (see ``Scene(collider_window=...)``).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._checks import in_dtype
from ._mesh import Mesh, check_positive_finite, float_dtype

__all__ = [
    "Boxes",
    "RayHit",
    "box_contacts",
    "ray_box_tops",
    "raycast_down",
    "sideways_reach",
    "surface_contact",
    "unity_pool",
]

# Barycentric slack of the point-in-triangle test: edges and vertices count as inside, so a
# ray through an edge shared by two triangles hits one of them (both at the same height).
_EDGE_SLACK = 1e-6
_MISS = -1e30  # height of "no hit" (a finite number keeps gradients finite)


# ----------------------------------------------------------------------------- blocks


def _rest_cell(mesh: Mesh, x, z):
    """Rest-grid cell (ix, iz) holding world (x, z), clamped to the grid, int32 each."""
    nx, nz = mesh.shape
    h = mesh.spacing
    cx = jnp.clip(jnp.floor((x - mesh.origin[0]) / h), 0, nx - 2).astype(jnp.int32)
    cz = jnp.clip(jnp.floor((z - mesh.origin[1]) / h), 0, nz - 2).astype(jnp.int32)
    return cx, cz


def _block(mesh: Mesh, cx, cz, w: int):
    """The triangles of the cells within ``w`` of cell (cx, cz) (the block shifted to stay on
    the grid).

    Args:
        cx, cz: (M,) int32 cell indices.
        w: static half-width in cells.

    Returns:
        corners (M, K, 3) vertex indices of the block's K = 2 bx bz triangles and tri (M, K)
        their indices in ``mesh.triangles`` (`grid_mesh`'s order and winding: cell by cell,
        the lower (a, c, b) then the upper (b, c, d) triangle).
    """
    nx, nz = mesh.shape
    bx, bz = min(2 * w + 1, nx - 1), min(2 * w + 1, nz - 1)
    x0 = jnp.clip(cx - w, 0, nx - 1 - bx)
    z0 = jnp.clip(cz - w, 0, nz - 1 - bz)
    # static offsets of each candidate's corners from the block's first vertex
    ox, oz = np.meshgrid(np.arange(bx), np.arange(bz), indexing="ij")
    a = (ox * nz + oz).ravel()
    lower = np.stack([a, a + 1, a + nz], -1)  # (a, c, b)
    upper = np.stack([a + nz, a + 1, a + nz + 1], -1)  # (b, c, d)
    off = np.stack([lower, upper], 1).reshape(-1, 3).astype(np.int32)  # (K, 3)
    cell = (ox * (nz - 1) + oz).ravel()
    toff = (2 * cell[:, None] + np.arange(2)).reshape(-1).astype(np.int32)  # (K,)
    base = x0 * nz + z0
    tbase = x0 * (nz - 1) + z0
    return base[:, None, None] + off[None], 2 * tbase[:, None] + toff[None]


def sideways_reach(displacement_x, displacement_z) -> Float[Array, ""]:
    """The largest sideways (x, z) distance any vertex has moved from rest (world units)."""
    return jnp.sqrt(jnp.max(displacement_x * displacement_x + displacement_z * displacement_z))


# ----------------------------------------------------------------------------- ray cast


class RayHit(eqx.Module):
    """What `raycast_down` returns for R rays.

    Attributes:
        hit: (R,) bool, the ray hit a front face of the mesh below its origin.
        point: (R, 3) the hit point (the ray's x and z, the triangle's height there).
        normal: (R, 3) unit face normal of the hit triangle (y > 0); +y on a miss.
        triangle: (R,) int32 index into ``mesh.triangles``; -1 on a miss.
        bary: (R, 3) weights of the hit triangle's corners (``point = bary @ corners``).
        values: (R, E) the ``carry`` features interpolated at the hit (E = 0 without).
    """

    hit: Bool[Array, " R"]
    point: Float[Array, "R 3"]
    normal: Float[Array, "R 3"]
    triangle: Int[Array, " R"]
    bary: Float[Array, "R 3"]
    values: Float[Array, "R E"]


def raycast_down(
    mesh: Mesh,
    surface: Float[Array, "V 3"],
    x: Float[Array, " R"],
    z: Float[Array, " R"],
    y0: Float[Array, " R"],
    *,
    window: int,
    carry: Float[Array, "V E"] | None = None,
) -> RayHit:
    """Rays from (x, y0, z) straight down against the triangles of ``surface``: the first hit.

    The 2D form of a downward ray cast: a point-in-triangle test in (x, z) and the
    barycentric height, keeping the highest hit not above the ray's origin, over the
    triangles of the cells within ``window`` of each ray's rest cell. Only front faces count
    (face normal y > 0), as in Unity. Exact while every vertex of ``surface`` has moved
    sideways from rest by less than ``window * mesh.spacing``.

    Args:
        mesh: the grid (topology and rest positions).
        surface: (V, 3) collider vertex positions (rest + displacement, wave height in y).
        x, z, y0: (R,) ray origins (world units).
        window: static half-width of the candidate block, in cells (>= 1).
        carry: optional (V, E) vertex features to interpolate at the hit (velocities...).

    Returns:
        A `RayHit`.
    """
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
        raise ValueError(f"window must be an int >= 1 (cells); got {window!r}")
    surface = jnp.asarray(surface)
    if surface.shape != (mesh.n_vertices, 3):
        raise ValueError(
            f"surface must be (V, 3) = ({mesh.n_vertices}, 3) for this mesh; got {surface.shape}"
        )
    ft = surface.dtype if jnp.issubdtype(surface.dtype, jnp.floating) else float_dtype()
    surface = surface.astype(ft)
    x, z, y0 = (jnp.asarray(a, ft) for a in (x, z, y0))
    if not (x.ndim == 1 and x.shape == z.shape == y0.shape):
        raise ValueError(
            f"x, z and y0 must be (R,) arrays of one length; got {x.shape}, {z.shape}, {y0.shape}"
        )
    for name, a in (("x", x), ("z", z), ("surface", surface)):
        if not isinstance(a, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(a))):
            raise ValueError(f"raycast_down: {name} must be finite")
    if not isinstance(y0, jax.core.Tracer) and bool(jnp.any(jnp.isnan(y0))):
        raise ValueError("raycast_down: y0 must not be NaN (use a large number for 'from above')")
    cx, cz = _rest_cell(mesh, x, z)
    corners, tri = _block(mesh, cx, cz, int(window))
    e = 0 if carry is None else carry.shape[-1]
    feat = surface if carry is None else jnp.concatenate([surface, carry.astype(ft)], -1)
    g = feat[corners]  # (R, K, 3 corners, 3 + E): one gather
    p0, p1, p2 = g[:, :, 0], g[:, :, 1], g[:, :, 2]
    px, pz = x[:, None], z[:, None]

    def orient(a, b, cx_, cz_):  # the y component of (b - a) x (c - a), in (x, z)
        return (b[..., 2] - a[..., 2]) * (cx_ - a[..., 0]) - (b[..., 0] - a[..., 0]) * (
            cz_ - a[..., 2]
        )

    ny = orient(p0, p1, p2[..., 0], p2[..., 2])  # 2 x the signed area seen from above
    front = ny > 0.0
    den = jnp.where(front, ny, 1.0)
    w0 = orient(p1, p2, px, pz) / den
    w1 = orient(p2, p0, px, pz) / den
    w2 = 1.0 - w0 - w1
    inside = front & (w0 >= -_EDGE_SLACK) & (w1 >= -_EDGE_SLACK) & (w2 >= -_EDGE_SLACK)
    hy = w0 * p0[..., 1] + w1 * p1[..., 1] + w2 * p2[..., 1]
    ok = inside & (hy <= y0[:, None])
    score = jnp.where(ok, hy, _MISS)
    best = jnp.argmax(score, axis=1)
    hit = jnp.any(ok, axis=1)
    pick = (jnp.arange(score.shape[1], dtype=best.dtype)[None] == best[:, None]).astype(ft)
    # One one-hot sum over the candidates picks every value of the best triangle at once.
    e1 = p1[..., :3] - p0[..., :3]
    e2 = p2[..., :3] - p0[..., :3]
    fn = jnp.cross(e1, e2)
    wts = jnp.stack([w0, w1, w2], -1)
    vals = [fn, wts, hy[..., None]]
    if e:
        vals.append(
            w0[..., None] * p0[..., 3:] + w1[..., None] * p1[..., 3:] + w2[..., None] * p2[..., 3:]
        )
    picked = jnp.sum(pick[..., None] * jnp.concatenate(vals, -1), axis=1)
    n = picked[:, 0:3]
    n = n / jnp.sqrt(jnp.maximum(jnp.sum(n * n, -1, keepdims=True), 1e-30))
    up = jnp.zeros_like(n).at[:, 1].set(1.0)
    n = jnp.where(hit[:, None], n, up)
    bary = jnp.where(hit[:, None], picked[:, 3:6], 0.0)
    height = jnp.where(hit, picked[:, 6], 0.0)
    point = jnp.stack([x, height, z], -1)
    triangle = jnp.where(hit, jnp.sum(jnp.where(pick > 0, tri, 0), axis=1), -1).astype(jnp.int32)
    values = jnp.where(hit[:, None], picked[:, 7:], 0.0)
    return RayHit(hit=hit, point=point, normal=n, triangle=triangle, bary=bary, values=values)


# ----------------------------------------------------------------------------- spheres


def _closest_point(p, a, b, c):
    """Closest point to p on triangles (a, b, c) (Ericson, Real-Time Collision Detection
    5.1.5, branch-free), on component tuples of broadcastable arrays. Returns (point,
    barycentrics) as 3-tuples."""

    def sub(u, v):
        return tuple(ui - vi for ui, vi in zip(u, v, strict=True))

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    ab, ac, ap = sub(b, a), sub(c, a), sub(p, a)
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp = sub(p, b)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    cp = sub(p, c)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    den = va + vb + vc
    num = jnp.stack([vb, vc, d4 - d3, d2, d1])
    dd = jnp.stack([den, den, (d4 - d3) + (d5 - d6), d2 - d6, d1 - d3])
    qt = num / jnp.where(jnp.abs(dd) > 1e-20, dd, 1.0)
    v_in, w_in, t_bc, t_ac, t_ab = qt[0], qt[1], qt[2], qt[3], qt[4]
    one, zero = jnp.ones_like(d1), jnp.zeros_like(d1)
    # Interior (the default), then edges, then vertices override where they apply.
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), (zero, one - t_bc, t_bc)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), (one - t_ac, zero, t_ac)),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), (one - t_ab, t_ab, zero)),
        ((d6 >= 0) & (d5 <= d6), (zero, zero, one)),
        ((d3 >= 0) & (d4 <= d3), (zero, one, zero)),
        ((d1 <= 0) & (d2 <= 0), (one, zero, zero)),
    ]
    bary = [one - v_in - w_in, v_in, w_in]
    for cond, vals in regions:
        bary = [jnp.where(cond, vk, bk) for vk, bk in zip(vals, bary, strict=True)]
    point = tuple(bary[0] * a[k] + bary[1] * b[k] + bary[2] * c[k] for k in range(3))
    return point, tuple(bary)


def closest_point_triangle(p, a, b, c):
    """Closest point to p on triangles (a, b, c), all (..., 3). Returns (point (..., 3),
    barycentrics (..., 3))."""

    def comps(v):
        return tuple(v[..., k] for k in range(3))

    point, bary = _closest_point(comps(p), comps(a), comps(b), comps(c))
    shape = jnp.broadcast_shapes(p.shape, a.shape, b.shape, c.shape)
    point = jnp.stack([jnp.broadcast_to(v, shape[:-1]) for v in point], -1)
    bary = jnp.stack([jnp.broadcast_to(v, shape[:-1]) for v in bary], -1)
    return point, bary


def contact_window(radius: float, spacing: float) -> int:
    """Half-width in cells of the block a sphere of ``radius`` is tested against: every
    point within ``radius`` of the point under it lies within radius / spacing rest cells
    where the water is not compressed; one more cell leaves room for compression."""
    return max(1, math.ceil(radius / spacing - 1e-9) + 1)


def surface_contact(
    mesh: Mesh,
    feat: Float[Array, "V F"],
    centres: Float[Array, "M 3"],
    radii: Float[Array, " M"],
    under: RayHit,
    *,
    window: int,
):
    """Contact of spheres with the deformed surface, as a solid.

    The surface's triangles in the cells within ``window`` of the triangle straight under
    each centre (``under``, a `raycast_down` from high above) are searched for the closest
    point. A sphere in a bowl touches a ring of triangles: the contact normal is their
    directions averaged by overlap, so it is the bowl's (one side's would jitter). A centre
    under the surface (below the hit of ``under``) penetrates by r + its distance.

    Args:
        mesh: the grid.
        feat: (V, F) per-vertex features, F >= 6: collider position (3), surface velocity
            (3), then anything to interpolate at the closest point.
        centres, radii: (M, 3) and (M,) the spheres.
        under: the `RayHit` of rays cast down through the centres from above the water.
        window: static half-width of the searched block, in cells.

    Returns:
        dict: pen (M,) (> 0: overlap), normal (M, 3) (out of the water), point (M, 3),
        velocity (M, 3) of the surface point, values (M, F - 6) interpolated there, and
        hit (M,) (there is water under the centre).
    """
    nzc = mesh.shape[1] - 1
    ft = centres.dtype
    cell = jnp.maximum(under.triangle, 0) // 2
    corners, _ = _block(mesh, cell // nzc, cell % nzc, int(window))
    g = jnp.moveaxis(feat[corners], -1, 0)  # (F, M, K, 3 corners): one gather
    ta, tb, tc = g[..., 0], g[..., 1], g[..., 2]
    cc = tuple(centres[:, k : k + 1] for k in range(3))
    cp, bary = _closest_point(cc, ta[:3], tb[:3], tc[:3])  # (M, K) each
    diff = tuple(cc[k] - cp[k] for k in range(3))
    d2 = diff[0] ** 2 + diff[1] ** 2 + diff[2] ** 2
    best = jnp.argmin(d2, axis=1)
    onehot = (jnp.arange(d2.shape[1], dtype=best.dtype)[None] == best[:, None]).astype(ft)
    e1 = tuple(tb[k] - ta[k] for k in range(3))
    e2 = tuple(tc[k] - ta[k] for k in range(3))
    fn = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ]
    flip = fn[1] < 0
    fn = [jnp.where(flip, -v, v) for v in fn]
    fn_len = jnp.sqrt(jnp.maximum(fn[0] ** 2 + fn[1] ** 2 + fn[2] ** 2, 1e-24))
    dk = jnp.sqrt(jnp.maximum(d2, 1e-18))
    wk = jnp.maximum(radii[:, None] - dk, 0.0) / dk
    interp = [bary[0] * ta[k] + bary[1] * tb[k] + bary[2] * tc[k] for k in range(3, ta.shape[0])]
    picked = jnp.sum(
        jnp.stack(
            [onehot * v for v in (*cp, *(f / fn_len for f in fn), *interp)] + [wk * v for v in diff]
        ),
        -1,
    )
    n_i = len(interp)
    cp_b = picked[0:3].T
    fnb = picked[3:6].T
    vel = picked[6:9].T
    vals = picked[9 : 6 + n_i].T
    avg = picked[6 + n_i : 9 + n_i].T
    dvec = centres - cp_b
    dist = jnp.sqrt(jnp.maximum(jnp.sum(dvec * dvec, -1), 1e-18))
    below = under.hit & (centres[:, 1] < under.point[:, 1])
    avg_len = jnp.sqrt(jnp.maximum(jnp.sum(avg * avg, -1, keepdims=True), 1e-24))
    single = dvec / dist[:, None]
    normal = jnp.where(avg_len > 1e-9, avg / jnp.maximum(avg_len, 1e-12), single)
    normal = jnp.where((below | (dist < 1e-6))[:, None], fnb, normal)
    pen = jnp.where(below, radii + dist, radii - dist)
    return {
        "pen": pen,
        "normal": normal,
        "point": cp_b,
        "velocity": vel,
        "values": vals,
        "hit": under.hit,
    }


# ----------------------------------------------------------------------------- boxes


class Boxes(eqx.Module):
    """Static axis-aligned boxes (walls, floor): lo (B, 3) and hi (B, 3) corners, world units.

    Attributes:
        lo, hi: (B, 3) float, lo < hi componentwise.
        names: static, one label per box (for messages and the renderer).
    """

    lo: Float[Array, "B 3"]
    hi: Float[Array, "B 3"]
    names: tuple[str, ...] = eqx.field(static=True)

    def __init__(self, lo, hi, names=None):
        lo_a = np.asarray(lo, dtype=float).reshape(-1, 3)
        hi_a = np.asarray(hi, dtype=float).reshape(-1, 3)
        if lo_a.shape != hi_a.shape:
            raise ValueError(f"Boxes: lo {lo_a.shape} and hi {hi_a.shape} must match")
        if not (np.all(np.isfinite(lo_a)) and np.all(np.isfinite(hi_a))):
            raise ValueError("Boxes: lo and hi must be finite")
        if np.any(hi_a <= lo_a):
            raise ValueError("Boxes: every box needs hi > lo along x, y and z")
        names = tuple(names) if names is not None else tuple(f"box{i}" for i in range(len(lo_a)))
        if len(names) != len(lo_a):
            raise ValueError(f"Boxes: {len(names)} names for {len(lo_a)} boxes")
        self.lo = jnp.asarray(lo_a, float_dtype())
        self.hi = jnp.asarray(hi_a, float_dtype())
        self.names = names

    @classmethod
    def none(cls) -> Boxes:
        return cls(np.zeros((0, 3)), np.ones((0, 3)), ())

    @property
    def n(self) -> int:
        return int(self.lo.shape[0])


# The paper's PoolScene (coordinates relative to the grid's centre, y = 0 the rest water).
UNITY_WALL_X = (-6.73, 5.44)  # inner faces of the left and right walls
UNITY_WALL_Z = 9.72  # inner face of the far wall; none on the camera's side (-z)
UNITY_WALL_TOP = 1.2  # wall tops above the water
UNITY_FLOOR_Y = -3.7  # top of the floor


def unity_pool(
    walls_x=UNITY_WALL_X,
    wall_z=UNITY_WALL_Z,
    wall_top=UNITY_WALL_TOP,
    floor_y=UNITY_FLOOR_Y,
    extent=(15.0, 20.0),
    thickness: float = 10.0,
) -> Boxes:
    """The paper's pool: three walls (left, right, far; inner faces at x = walls_x and
    z = wall_z, tops at wall_top) and a floor whose top is floor_y, around a grid of
    ``extent`` centred on the origin. ``thickness`` (world units) is how deep each box
    reaches outwards (thick enough that a fast body cannot pass through in one step).

    Raises:
        ValueError naming the argument: extent not a pair of finite sizes > 0, thickness not
        finite and > 0, a wall or floor coordinate not finite, walls_x not left < right, or
        floor_y not below wall_top. TypeError: not numbers.
    """
    th = check_positive_finite("thickness", thickness, "> 0 (world units)")
    try:
        ex, ez = extent
    except (TypeError, ValueError):
        raise TypeError(f"extent must be a pair (size_x, size_z); got {extent!r}") from None
    ex = 0.5 * check_positive_finite("extent[0]", ex, "> 0 (world units)") + th
    ez = 0.5 * check_positive_finite("extent[1]", ez, "> 0 (world units)") + th
    try:
        xl, xr = walls_x
    except (TypeError, ValueError):
        raise TypeError(f"walls_x must be a pair (left, right); got {walls_x!r}") from None
    for name, v in (
        ("walls_x[0]", xl),
        ("walls_x[1]", xr),
        ("wall_z", wall_z),
        ("wall_top", wall_top),
        ("floor_y", floor_y),
    ):
        in_dtype(name, v, float_dtype(), "world units")
    xl, xr = float(xl), float(xr)
    zf, top, fy = float(wall_z), float(wall_top), float(floor_y)
    if not xl < xr:
        raise ValueError(f"walls_x must be (left, right) with left < right; got {walls_x}")
    if not fy < top:
        raise ValueError(f"floor_y ({fy}) must be below wall_top ({top})")
    lo = [
        (xl - th, fy - th, -ez),  # left wall
        (xr, fy - th, -ez),  # right wall
        (xl - th, fy - th, zf),  # far wall
        (-ex, fy - th, -ez),  # floor
    ]
    hi = [
        (xl, top, zf + th),
        (xr + th, top, zf + th),
        (xr + th, top, zf + th),
        (ex, fy, zf + th),
    ]
    return Boxes(lo, hi, ("left wall", "right wall", "far wall", "floor"))


def box_contacts(boxes: Boxes, centres: Float[Array, "M 3"], radii: Float[Array, " M"]):
    """Spheres against boxes, every pair: (M, B) penetration (> 0: overlap), normal
    (M, B, 3) pointing out of the box, contact point (M, B, 3) on the box surface.

    A centre outside a box meets its closest point; a centre inside leaves through the
    nearest face."""
    c = centres[:, None, :]
    lo, hi = boxes.lo[None], boxes.hi[None]
    q = jnp.clip(c, lo, hi)
    d = c - q
    dist2 = jnp.sum(d * d, -1)
    outside = dist2 > 1e-18
    dist = jnp.sqrt(jnp.maximum(dist2, 1e-18))
    n_out = d / dist[..., None]
    # Inside: the face with the least depth (6 candidates: -x, +x, -y, +y, -z, +z).
    depth = jnp.concatenate([c - lo, hi - c], -1)  # (M, B, 6)
    face = jnp.argmin(depth, -1)
    dirs = jnp.asarray(
        np.array([[-1, 0, 0], [0, -1, 0], [0, 0, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
        centres.dtype,
    )
    n_in = dirs[face]
    dmin = jnp.min(depth, -1)
    normal = jnp.where(outside[..., None], n_out, n_in)
    pen = jnp.where(outside, radii[:, None] - dist, radii[:, None] + dmin)
    point = jnp.where(outside[..., None], q, c + n_in * dmin[..., None])
    return pen, normal, point


def ray_box_tops(boxes: Boxes, x, z, y0):
    """Height of the first box top a downward ray from (x, y0, z) meets, (R,); -1e30 where
    none (a ray that starts inside a box does not see it, as in Unity)."""
    lo, hi = boxes.lo[None], boxes.hi[None]
    over = (lo[..., 0] <= x[:, None]) & (x[:, None] <= hi[..., 0])
    over = over & (lo[..., 2] <= z[:, None]) & (z[:, None] <= hi[..., 2])
    ok = over & (hi[..., 1] <= y0[:, None])
    return jnp.max(jnp.where(ok, hi[..., 1], _MISS), axis=1, initial=_MISS)
