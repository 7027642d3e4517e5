"""Plain NumPy implementations of the rules, for tests and benchmarks (no JAX).

These are the independent references the JAX solver is checked against: the obvious,
vectorised-over-vertices code a user would write from the step rule in docs/architecture.md,
in the (V, 3) layout.
Nothing in the package runs them as its physics.
"""

from __future__ import annotations

import numpy as np

__all__ = ["raycast_down", "solve_contacts", "water_rollout", "water_step", "wave_term"]


def wave_term(uy, vy, shape, spacing, wave_speed, dt, walls="reflecting"):
    """The velocity change of the wave term, c^2 L(u_y) dt, vertex by vertex: (V,).

    uy, vy: (V,) height displacement and velocity, vertex (ix, iz) at ix * nz + iz; shape
    (nx, nz); spacing h. A neighbour off the grid is a ghost: reflecting walls u_ghost = u_i,
    absorbing walls u_ghost = u_i - (h / c) v_i (the radiation condition du/dt + c du/dn = 0).
    """
    nx, nz = shape
    u = np.asarray(uy, dtype=float).reshape(nx, nz)
    v = np.asarray(vy, dtype=float).reshape(nx, nz)
    out = np.zeros((nx, nz))
    for ix in range(nx):
        for iz in range(nz):
            total = 0.0
            for jx, jz in ((ix - 1, iz), (ix + 1, iz), (ix, iz - 1), (ix, iz + 1)):
                if 0 <= jx < nx and 0 <= jz < nz:
                    neighbour = u[jx, jz]
                elif walls == "reflecting":
                    neighbour = u[ix, iz]
                else:
                    neighbour = u[ix, iz] - spacing / wave_speed * v[ix, iz]
                total += neighbour - u[ix, iz]
            out[ix, iz] = wave_speed**2 * total / spacing**2 * dt
    return out.reshape(-1)


def water_step(
    rest,
    u,
    v,
    points,
    normals,
    forces,
    spring,
    damping,
    force_offset,
    dt,
    wave_speed=0.0,
    shape=None,
    spacing=None,
    walls="reflecting",
):
    """One water step (docs/architecture.md). rest, u, v: (V, 3); points, normals: (K, 3); forces: (K,).

    With wave_speed > 0 the wave term (`wave_term`, on the grid of ``shape`` and ``spacing``)
    comes after the pushes and before the spring. Returns the new (u, v); the inputs are not
    modified.
    """
    u = np.array(u, copy=True)
    v = np.array(v, copy=True)
    pos = rest + u
    for c, n, f in zip(points, normals, forces, strict=True):
        q = c + force_offset * n
        d = pos - q
        dist = np.sqrt(np.sum(d * d, axis=1))
        fv = f / (1.0 + dist * dist)
        safe = np.where(dist > 1e-6, dist, 1.0)
        direction = np.where((dist > 1e-6)[:, None], d / safe[:, None], -n)
        v += direction * (fv * dt)[:, None]
    if wave_speed:
        v[:, 1] += wave_term(u[:, 1], v[:, 1], shape, spacing, wave_speed, dt, walls)
    v -= u * spring * dt
    v *= 1.0 - damping * dt
    u += v * dt
    return u, v


def water_rollout(rest, u, v, points, normals, forces, spring, damping, force_offset, dt, n_steps):
    """n_steps of `water_step` with fixed pushes; returns the final (u, v)."""
    for _ in range(n_steps):
        u, v = water_step(rest, u, v, points, normals, forces, spring, damping, force_offset, dt)
    return u, v


def raycast_down(corners, origins, tol=1e-9):
    """Brute-force ray cast straight down, direction (0, -1, 0), against every triangle.

    The tests' oracle for the collider's ray cast: Unity's ``Physics.Raycast`` against a
    non-convex ``MeshCollider``, written as 3D Möller–Trumbore in float64 over all
    rays x triangles at once. Obvious, not fast: it costs O(R T) memory and time.

    Unity's semantics:
    - Only front faces are hit (``Physics.queriesHitBackfaces`` is false by default). A
      triangle's face normal is cross(p1 - p0, p2 - p0); a downward ray sees the front of a
      triangle with normal.y > 0, so a triangle with normal.y <= 0 (inverted) is never hit.
    - The first hit is the one with the smallest distance t >= 0 along the ray: the highest
      hit point not above the origin. An origin below every triangle misses.
    - Edges and vertices count as inside (barycentric coordinates may be ``tol`` outside
      [0, 1]), so a ray through an edge or a vertex shared by two triangles hits. Where
      triangles meet the ray at one point (a shared edge or vertex) rounding picks one of
      them; the lower index when their t are equal.

    Args:
        corners: (T, 3, 3) triangle corner positions, corners in the mesh's ``triangles``
            order (world units).
        origins: (R, 3) ray origins (world units).
        tol: how far outside a triangle (in its barycentric coordinates) still counts.

    Returns:
        ``(hit, point, normal, triangle)``: hit (R,) bool; point (R, 3) float64 hit point
        (0 on a miss); normal (R, 3) float64 unit face normal of the hit triangle ((0, 1, 0)
        on a miss); triangle (R,) int index into ``corners`` (-1 on a miss).
    """
    p = np.asarray(corners, dtype=np.float64)
    o = np.asarray(origins, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (3, 3):
        raise ValueError(f"corners must have shape (T, 3, 3); got {p.shape}")
    if o.ndim != 2 or o.shape[1] != 3:
        raise ValueError(f"origins must have shape (R, 3); got {o.shape}")
    n_rays, n_tris = o.shape[0], p.shape[0]
    d = np.array([0.0, -1.0, 0.0])

    p0 = p[:, 0]
    e1 = p[:, 1] - p0  # (T, 3)
    e2 = p[:, 2] - p0
    face = np.cross(e1, e2)  # (T, 3), the face normal before normalising
    front = face[:, 1] > 0.0

    # Möller–Trumbore: o + t d = p0 + u e1 + v e2, solved by Cramer's rule.
    pvec = np.cross(d, e2)  # (T, 3)
    det = np.sum(e1 * pvec, axis=-1)  # (T,); equals face.y for d = -y
    inv_det = np.where(front, 1.0, 0.0) / np.where(front, det, 1.0)
    s = o[:, None, :] - p0[None, :, :]  # (R, T, 3)
    u = np.sum(s * pvec[None], axis=-1) * inv_det  # (R, T)
    q = np.cross(s, e1[None])  # (R, T, 3)
    v = np.sum(q * d, axis=-1) * inv_det
    t = np.sum(q * e2[None], axis=-1) * inv_det
    inside = front[None] & (u >= -tol) & (v >= -tol) & (u + v <= 1.0 + tol) & (t >= 0.0)

    hit = np.zeros(n_rays, dtype=bool)
    point = np.zeros((n_rays, 3))
    normal = np.tile([0.0, 1.0, 0.0], (n_rays, 1))
    triangle = np.full(n_rays, -1, dtype=np.int64)
    if n_tris == 0:
        return hit, point, normal, triangle
    t_hit = np.where(inside, t, np.inf)
    first = np.argmin(t_hit, axis=1)  # the lowest index among ties
    t_first = t_hit[np.arange(n_rays), first]
    hit = np.isfinite(t_first)
    triangle[hit] = first[hit]
    point[hit] = o[hit] + t_first[hit, None] * d
    hit_face = face[first[hit]]  # front faces: nonzero
    normal[hit] = hit_face / np.linalg.norm(hit_face, axis=-1, keepdims=True)
    return hit, point, normal, triangle


def solve_contacts(v, w, inv_m, inv_i, contacts, iterations):
    """The contact solver's rule, written plainly (the oracle of `bodies.solve_velocities`).

    Projected Jacobi with mass splitting: every sweep computes, for every active contact, the
    relative velocity along its normal and two tangents (tangents from the axis least
    aligned with the normal), the impulse change that would zero it (the normal towards its
    target separating speed), scaled by 1 / (active contacts of the busier body); normal
    impulses stay >= 0, tangential ones inside mu * normal; then applies all changes at once.
    Body index N is the static world. Returns (v, w, normal impulse per contact).
    """
    v = np.array(v, dtype=float)
    w = np.array(w, dtype=float)
    inv_m = np.asarray(inv_m, dtype=float)
    inv_i = np.asarray(inv_i, dtype=float)
    n_b = v.shape[0]
    a, b = np.asarray(contacts["a"]), np.asarray(contacts["b"])
    ra, rb = np.asarray(contacts["ra"], float), np.asarray(contacts["rb"], float)
    nrm, vs = np.asarray(contacts["n"], float), np.asarray(contacts["vs"], float)
    target, mu = np.asarray(contacts["target"], float), np.asarray(contacts["mu"], float)
    on = np.asarray(contacts["on"], bool).copy()
    c = a.size
    dirs = np.zeros((c, 3, 3))
    for k in range(c):
        n = nrm[k]
        ax = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        t1 = np.cross(ax, n)
        t1 /= np.linalg.norm(t1)
        dirs[k] = [n, t1, np.cross(n, t1)]

    def row_k(k, r):  # the row's effective inverse mass
        d = dirs[k, r]
        out = 0.0
        for body, arm in ((a[k], ra[k]), (b[k], rb[k])):
            if body < n_b:
                rn = np.cross(arm, d)
                out += inv_m[body] + rn @ inv_i[body] @ rn
        return out

    keff = np.array([[row_k(k, r) for r in range(3)] for k in range(c)])
    on &= keff[:, 0] > 1e-12
    count = np.zeros(n_b + 1)
    for k in range(c):
        if on[k]:
            count[a[k]] += 1
            count[b[k]] += 1
    split = np.array(
        [
            (1.0 / max(count[a[k]] if b[k] == n_b else max(count[a[k]], count[b[k]]), 1.0))
            if on[k]
            else 0.0
            for k in range(c)
        ]
    )
    lam = np.zeros((c, 3))
    for _ in range(iterations):
        new = lam.copy()
        for k in range(c):
            if not on[k]:
                new[k] = 0.0
                continue
            va = v[a[k]] + np.cross(w[a[k]], ra[k])
            vb = vs[k] if b[k] == n_b else v[b[k]] + np.cross(w[b[k]], rb[k])
            u = dirs[k] @ (va - vb)
            want = np.array([target[k], 0.0, 0.0])
            new[k] = lam[k] + split[k] * (want - u) / np.maximum(keff[k], 1e-12)
            new[k, 0] = max(new[k, 0], 0.0)
            lt = np.linalg.norm(new[k, 1:])
            if lt > mu[k] * new[k, 0]:
                new[k, 1:] *= mu[k] * new[k, 0] / max(lt, 1e-30)
        for k in range(c):
            j = dirs[k].T @ (new[k] - lam[k])  # the impulse change, world frame
            for body, arm, sign in ((a[k], ra[k], 1.0), (b[k], rb[k], -1.0)):
                if body < n_b:
                    v[body] += sign * inv_m[body] * j
                    w[body] += sign * inv_i[body] @ np.cross(arm, j)
        lam = new
    return v, w, lam[:, 0]
