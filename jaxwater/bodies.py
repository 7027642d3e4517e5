"""Rigid bodies that ride and press the water: shapes, state, the mesh collider, contacts.

Physics module (no rendering imports), owned by the bodies/scene work (issue 3). The scene
loop that calls these pieces every step is `jaxwater.scene`; this file holds what one body
is and the per-substep rigid-body physics, all vectorised over bodies (arrays of shape (N, ...)).

How a body meets the water (the mesh collider, rebuilt every step as in the paper):
every body is covered by P *contact spheres* (a sphere: itself; a capsule: 5 spheres along
its segment; a box: 8 spheres inset at its corners). Each contact sphere is tested against
the deformed triangle mesh (rest + displacement + wave height at the current time): the
triangle straight below the centre gives a tangent plane, the foot of the centre on that
plane is cast down again, and the plane of the triangle found there gives the signed
distance and the normal (exact on any planar patch; two casts follow the bowl under a
heavy body). Bodies meet each other through the same contact spheres (sphere-sphere tests).
Contacts are solved with sequential impulses (restitution, Coulomb friction) and a
position-only correction of the penetration, which keeps a resting body still (no jitter,
no sinking).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from ._mesh import Mesh, float_dtype
from ._mesh import _check_positive_finite as _positive
from ._waves import Waves, wave_gradient, wave_height

__all__ = [
    "BOX",
    "CAPSULE",
    "KINDS",
    "PINK",
    "PURPLE",
    "SPHERE",
    "Bodies",
    "Body",
    "BodyState",
    "box",
    "capsule",
    "make_bodies",
    "quat_rotate",
    "sphere",
    "surface_query",
]

SPHERE, CAPSULE, BOX = 0, 1, 2
KINDS = {"sphere": SPHERE, "capsule": CAPSULE, "box": BOX}
# Contact spheres per shape (a capsule's 5 spheres along a segment of half-length L leave a
# dip of at most r - sqrt(r^2 - (L/4)^2) between them; a box's 8 sit in its corners).
_N_SPHERES = {SPHERE: 1, CAPSULE: 5, BOX: 8}
_ONE_HOT_MAX = 512  # contacts x bodies up to which the solver uses one-hot sums
PURPLE = (0.45, 0.20, 0.75)  # the paper's player
PINK = (0.95, 0.45, 0.70)  # the paper's pushed bodies


# ----------------------------------------------------------------------------- specs


def _vec(name: str, value, n: int) -> tuple[float, ...]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be {n} numbers; got {value!r}") from None
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} components; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; got {a.tolist()}")
    return tuple(float(x) for x in a)


@dataclasses.dataclass(frozen=True)
class Body:
    """One rigid body, as plain Python numbers (build with `sphere`, `capsule` or `box`).

    Attributes:
        kind: "sphere", "capsule" or "box".
        mass: kilograms (> 0).
        size: (3,) sphere: (radius, 0, 0); capsule: (radius, half-length of the inner segment
            along the body's local x axis, 0); box: half extents (world units).
        position, velocity, angular_velocity: (3,) world units, per second, rad per second.
        orientation: (4,) unit quaternion (w, x, y, z).
        color: (3,) RGB in [0, 1].
        restitution: bounciness in [0, 1] (Unity's default 0).
        friction: Coulomb coefficient >= 0 (Unity's default 0.6).
        push_scale: the Unity localScale.x the paper's rule reads: scale >= 2 pushes at three
            points (centre and +-(scale - 1) along world x). Defaults to the diameter (2 r)
            for spheres and capsules and 2 * half extent x for boxes.
        active: False for a pre-allocated slot that is not in the world yet.
    """

    kind: str
    mass: float
    size: tuple[float, float, float]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: tuple[float, float, float] = PINK
    restitution: float = 0.0
    friction: float = 0.6
    push_scale: float | None = None
    active: bool = True

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {sorted(KINDS)}; got {self.kind!r}")
        object.__setattr__(self, "mass", _positive("mass", self.mass, "> 0 (kg)"))
        size = _vec("size", self.size, 3)
        if self.kind == "sphere":
            _positive("radius", size[0], "> 0 (world units)")
        elif self.kind == "capsule":
            _positive("radius", size[0], "> 0 (world units)")
            if not size[1] >= 0:
                raise ValueError(f"half_length must be >= 0 (world units); got {size[1]}")
        else:
            for i, ax in enumerate("xyz"):
                _positive(f"half_extents[{i}] ({ax})", size[i], "> 0 (world units)")
        object.__setattr__(self, "size", size)
        for name in ("position", "velocity", "angular_velocity", "color"):
            object.__setattr__(self, name, _vec(name, getattr(self, name), 3))
        if not all(0.0 <= c <= 1.0 for c in self.color):
            raise ValueError(f"color must be RGB in [0, 1]; got {self.color}")
        q = np.asarray(_vec("orientation", self.orientation, 4))
        nq = float(np.linalg.norm(q))
        if nq < 1e-6:
            raise ValueError("orientation must be a non-zero quaternion (w, x, y, z)")
        object.__setattr__(self, "orientation", tuple(float(x) for x in q / nq))
        e = float(self.restitution)
        if not (math.isfinite(e) and 0.0 <= e <= 1.0):
            raise ValueError(f"restitution must be in [0, 1]; got {self.restitution!r}")
        mu = float(self.friction)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise ValueError(f"friction must be finite and >= 0; got {self.friction!r}")
        if self.push_scale is None:
            s = 2.0 * size[0]
            object.__setattr__(self, "push_scale", s)
        else:
            object.__setattr__(self, "push_scale", _positive("push_scale", self.push_scale))

    @property
    def volume(self) -> float:
        """Volume in cubic world units."""
        r, b, c = self.size
        if self.kind == "sphere":
            return 4.0 / 3.0 * math.pi * r**3
        if self.kind == "capsule":
            return math.pi * r * r * 2.0 * b + 4.0 / 3.0 * math.pi * r**3
        return 8.0 * r * b * c

    @property
    def inertia(self) -> tuple[float, float, float]:
        """Principal moments of inertia in the body frame (kg world units^2), from the shape."""
        m = self.mass
        a, b, c = self.size
        if self.kind == "sphere":
            i = 0.4 * m * a * a
            return (i, i, i)
        if self.kind == "box":
            return (m * (b * b + c * c) / 3, m * (a * a + c * c) / 3, m * (a * a + b * b) / 3)
        # capsule along local x: a cylinder of height 2b plus two hemispheres (radius a).
        vc, vs = math.pi * a * a * 2 * b, 4.0 / 3.0 * math.pi * a**3
        mc, ms = m * vc / (vc + vs), m * vs / (vc + vs)
        ix = mc * a * a / 2 + ms * 0.4 * a * a
        iy = mc * (a * a / 4 + (2 * b) ** 2 / 12) + ms * (0.4 * a * a + b * b + 0.75 * b * a)
        return (ix, iy, iy)

    def bounding_radius(self) -> float:
        """Radius of a sphere around the body centre that holds the whole body."""
        a, b, c = self.size
        if self.kind == "sphere":
            return a
        if self.kind == "capsule":
            return a + b
        return math.sqrt(a * a + b * b + c * c)

    def contact_spheres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local centres (S, 3), radii (S,) and volume shares (S,) of the contact spheres."""
        a, b, c = self.size
        if self.kind == "sphere":
            return np.zeros((1, 3)), np.array([a]), np.ones(1)
        if self.kind == "capsule":
            xs = np.linspace(-b, b, _N_SPHERES[CAPSULE])
            off = np.stack([xs, np.zeros(5), np.zeros(5)], axis=-1)
            return off, np.full(5, a), np.full(5, 0.2)
        rc = 0.5 * min(a, b, c)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        off = corners * np.array([a - rc, b - rc, c - rc])
        return off, np.full(8, rc), np.full(8, 1.0 / 8.0)


def _body(kind, mass, size, density, position, **kw) -> Body:
    if density is not None:
        d = _positive("density", density, "> 0 (kg per cubic world unit)")
        if mass is not None:
            raise ValueError("give mass or density, not both")
        probe_body = Body(kind, 1.0, size, position, **kw)
        mass = d * probe_body.volume
    elif mass is None:
        mass = 1.0
    return Body(kind, mass, size, position, **kw)


def sphere(mass=None, radius=0.5, position=(0.0, 0.0, 0.0), *, density=None, **kw) -> Body:
    """A sphere of ``radius`` (world units) and ``mass`` (kg) or ``density`` (kg / unit^3)."""
    return _body("sphere", mass, (radius, 0.0, 0.0), density, position, **kw)


def capsule(
    mass=None, radius=0.5, half_length=0.5, position=(0.0, 0.0, 0.0), *, density=None, **kw
) -> Body:
    """A capsule: a segment of half-length ``half_length`` along local x, swept by ``radius``.

    The paper's large body is a Unity capsule at scale 3 lying along x: radius 1.5 and
    half-length 1.5 (total length 6).
    """
    return _body("capsule", mass, (radius, half_length, 0.0), density, position, **kw)


def box(
    mass=None, half_extents=(0.5, 0.5, 0.5), position=(0.0, 0.0, 0.0), *, density=None, **kw
) -> Body:
    """A box with ``half_extents`` (3,) along its local axes (world units)."""
    return _body("box", mass, tuple(_vec("half_extents", half_extents, 3)), density, position, **kw)


# ----------------------------------------------------------------------------- arrays


class Bodies(eqx.Module):
    """What the bodies are (constant during a run), as (N, ...) arrays.

    Attributes:
        kind: (N,) int32 (0 sphere, 1 capsule, 2 box).
        mass: (N,) kg.  size: (N, 3) as in `Body`.  color: (N, 3) RGB.
        restitution, friction, push_scale, volume: (N,).
        inertia: (N, 3) principal moments (body frame).
        sphere_offset: (N, P, 3) contact-sphere centres (body frame); sphere_radius (N, P);
        sphere_volume (N, P) share of the volume; sphere_mask (N, P) which slots are real.
        bounding_radius: (N,).
        push_slots: static, one entry per paper-mode push: (body index, x offset in world units).
    """

    kind: Int[Array, " N"]
    mass: Float[Array, " N"]
    size: Float[Array, "N 3"]
    color: Float[Array, "N 3"]
    restitution: Float[Array, " N"]
    friction: Float[Array, " N"]
    push_scale: Float[Array, " N"]
    volume: Float[Array, " N"]
    inertia: Float[Array, "N 3"]
    sphere_offset: Float[Array, "N P 3"]
    sphere_radius: Float[Array, "N P"]
    sphere_volume: Float[Array, "N P"]
    sphere_mask: Bool[Array, "N P"]
    bounding_radius: Float[Array, " N"]
    push_slots: tuple[tuple[int, float], ...] = eqx.field(static=True)
    sphere_slots: tuple[tuple[int, int], ...] = eqx.field(static=True)

    @property
    def n(self) -> int:
        return int(self.mass.shape[0])

    @property
    def p(self) -> int:
        return int(self.sphere_radius.shape[1])


class BodyState(eqx.Module):
    """What evolves for the bodies, (N, ...) arrays.

    Attributes:
        position: (N, 3) centre of mass, world units.
        orientation: (N, 4) unit quaternion (w, x, y, z), body to world.
        velocity: (N, 3) world units per second.
        angular_velocity: (N, 3) rad per second, world frame.
        active: (N,) bool; inactive bodies are frozen, collide with nothing and push nothing.
        touched: (N,) bool; has touched the water (the paper pushes from the first contact on).
        in_contact: (N,) bool; touched the water during the last step (new contacts add the
            paper's impact push |m (n . v_rel)| once).
    """

    position: Float[Array, "N 3"]
    orientation: Float[Array, "N 4"]
    velocity: Float[Array, "N 3"]
    angular_velocity: Float[Array, "N 3"]
    active: Bool[Array, " N"]
    touched: Bool[Array, " N"]
    in_contact: Bool[Array, " N"]


def make_bodies(specs: Sequence[Body]) -> tuple[Bodies, BodyState]:
    """Stack `Body` specs into `Bodies` (constants) and the initial `BodyState`."""
    specs = list(specs)
    for i, b in enumerate(specs):
        if not isinstance(b, Body):
            raise TypeError(f"bodies[{i}] must be a jaxwater.bodies.Body; got {type(b).__name__}")
    ft = float_dtype()
    n = len(specs)
    p = max([_N_SPHERES[KINDS[b.kind]] for b in specs], default=1)
    off = np.zeros((n, p, 3))
    rad = np.zeros((n, p))
    vol = np.zeros((n, p))
    mask = np.zeros((n, p), dtype=bool)
    push_slots: list[tuple[int, float]] = []
    sphere_slots: list[tuple[int, int]] = []
    for i, b in enumerate(specs):
        o, r, w = b.contact_spheres()
        s = len(r)
        off[i, :s], rad[i, :s], vol[i, :s], mask[i, :s] = o, r, w, True
        sphere_slots.extend((i, k) for k in range(s))
        push_slots.append((i, 0.0))
        if b.push_scale >= 2.0:  # the paper's project: three rays for localScale.x >= 2
            push_slots.append((i, b.push_scale - 1.0))
            push_slots.append((i, -(b.push_scale - 1.0)))

    def arr(values, dtype=ft):
        return jnp.asarray(np.asarray(values), dtype=dtype)

    bodies = Bodies(
        kind=arr([KINDS[b.kind] for b in specs], jnp.int32).reshape(n),
        mass=arr([b.mass for b in specs]).reshape(n),
        size=arr([b.size for b in specs]).reshape(n, 3),
        color=arr([b.color for b in specs]).reshape(n, 3),
        restitution=arr([b.restitution for b in specs]).reshape(n),
        friction=arr([b.friction for b in specs]).reshape(n),
        push_scale=arr([b.push_scale for b in specs]).reshape(n),
        volume=arr([b.volume for b in specs]).reshape(n),
        inertia=arr([b.inertia for b in specs]).reshape(n, 3),
        sphere_offset=arr(off),
        sphere_radius=arr(rad),
        sphere_volume=arr(vol),
        sphere_mask=arr(mask, bool),
        bounding_radius=arr([b.bounding_radius() for b in specs]).reshape(n),
        push_slots=tuple(push_slots),
        sphere_slots=tuple(sphere_slots),
    )
    state = BodyState(
        position=arr([b.position for b in specs]).reshape(n, 3),
        orientation=arr([b.orientation for b in specs]).reshape(n, 4),
        velocity=arr([b.velocity for b in specs]).reshape(n, 3),
        angular_velocity=arr([b.angular_velocity for b in specs]).reshape(n, 3),
        active=arr([b.active for b in specs], bool).reshape(n),
        touched=jnp.zeros((n,), bool),
        in_contact=jnp.zeros((n,), bool),
    )
    return bodies, state


# ----------------------------------------------------------------------------- rotations


def safe_norm(v, tiny: float = 1e-24):
    """|v| over the last axis, kept (..., 1); its gradient stays finite at v = 0."""
    return jnp.sqrt(jnp.maximum(jnp.sum(v * v, axis=-1, keepdims=True), tiny))


def quat_rotate(q: Float[Array, "... 4"], v: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """Rotate vectors v by unit quaternions q (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_integrate(q, omega, h):
    """q advanced by the world angular velocity omega (N, 3) over h seconds, renormalised."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    ox, oy, oz = omega[..., 0], omega[..., 1], omega[..., 2]
    # dq/dt = 0.5 (0, omega) * q
    dw = -0.5 * (ox * x + oy * y + oz * z)
    dx = 0.5 * (ox * w + oy * z - oz * y)
    dy = 0.5 * (oy * w + oz * x - ox * z)
    dz = 0.5 * (oz * w + ox * y - oy * x)
    qn = q + h * jnp.stack([dw, dx, dy, dz], axis=-1)
    return qn / safe_norm(qn)


def world_inverse_inertia(bodies: Bodies, q) -> Float[Array, "N 3 3"]:
    """R diag(1/I) R^T per body (N, 3, 3)."""
    eye = jnp.eye(3, dtype=q.dtype)
    cols = jax.vmap(lambda e: quat_rotate(q, jnp.broadcast_to(e, q.shape[:-1] + (3,))))(eye)
    r = jnp.moveaxis(cols, 0, -1)  # (N, 3, 3): columns are the rotated axes
    # sum_j r_ij (1/I_j) r_kj, written elementwise (tiny dots compile slowly on CPU).
    return jnp.sum(
        r[:, :, None, :] * (1.0 / bodies.inertia)[:, None, None, :] * r[:, None, :, :], -1
    )


# ----------------------------------------------------------------------------- the collider


def _locate(mesh: Mesh, x, z):
    """Rest-grid triangle under flat (M,) points: corner indices (M, 3), barycentrics (M, 3).

    The same split as `grid_mesh` (lower (a, c, b), upper (b, c, d)); outside points clamp
    to the edge cells. Written with plain array ops (no vmap) to keep compiled code small.
    """
    nx, nz = mesh.shape
    hs = mesh.spacing
    fx = jnp.clip((x - mesh.origin[0]) / hs, 0.0, nx - 1 - 1e-6)
    fz = jnp.clip((z - mesh.origin[1]) / hs, 0.0, nz - 1 - 1e-6)
    cx = jnp.clip(jnp.floor(fx), 0, nx - 2)
    cz = jnp.clip(jnp.floor(fz), 0, nz - 2)
    s, t = fx - cx, fz - cz
    a = cx.astype(jnp.int32) * nz + cz.astype(jnp.int32)
    lower = s + t <= 1.0
    one = jnp.ones_like(s)
    # lower (a, c, b): weights (1 - s - t, t, s); upper (b, c, d): (1 - t, 1 - s, s + t - 1)
    i0 = jnp.where(lower, a, a + nz)
    i2 = jnp.where(lower, a + nz, a + nz + 1)
    idx = jnp.stack([i0, a + 1, i2], axis=-1)
    w = jnp.where(
        lower[:, None],
        jnp.stack([one - s - t, t, s], axis=-1),
        jnp.stack([one - t, one - s, s + t - one], axis=-1),
    )
    return idx, w


def surface_query(mesh: Mesh, pos_rows, vel_rows, waves: Waves, t, x, z, iterations: int = 2):
    """The deformed water surface straight below (x, z): the paper's ray cast on the collider.

    Args:
        mesh: the grid.
        pos_rows: (px, py, pz) deformed vertex positions rest + displacement, each (V,).
        vel_rows: (vx, vy, vz) vertex velocities, each (V,).
        waves: `Waves` added to the height (the collider is mesh + waves).
        t: time in seconds.
        x, z: query coordinates, same shape (world units).
        iterations: fixed-point steps that follow sideways vertex displacement.

    Returns:
        dict with ``height`` (mesh + waves), ``normal`` (..., 3) of that surface,
        ``velocity`` (..., 3) of the surface point (vertex velocity + wave dh/dt),
        ``mesh_height`` and ``mesh_normal`` (without the waves: where the Eq. 1 pushes go),
        and ``inside`` (bool: the point lies over the pool).
    """
    px, py, pz = pos_rows
    x0, x1, z0, z1 = mesh.bounds
    inside = (x >= x0) & (x <= x1) & (z >= z0) & (z <= z1)
    xf, zf = x.ravel(), z.ravel()
    u, v = xf, zf
    if iterations:
        rx, rz = mesh.rest[:, 0].astype(px.dtype), mesh.rest[:, 2].astype(px.dtype)
        dxr, dzr = px - rx, pz - rz
    for _ in range(iterations):
        idx, w = _locate(mesh, u, v)
        u = xf - jnp.sum(w * dxr[idx], -1)
        v = zf - jnp.sum(w * dzr[idx], -1)
    idx, w = _locate(mesh, u, v)
    shp = x.shape
    p = jnp.stack([px[idx], py[idx], pz[idx]], axis=-1)  # (M, 3 corners, 3)
    n = jnp.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n = jnp.where(n[:, 1:2] < 0, -n, n)  # an inverted triangle still reports "up"
    n = n / safe_norm(n)
    # Height of the triangle's plane at (x, z) (exact where the triangle covers (x, z)).
    ny = jnp.maximum(n[:, 1], 1e-3)
    hm = p[:, 0, 1] - (n[:, 0] * (xf - p[:, 0, 0]) + n[:, 2] * (zf - p[:, 0, 2])) / ny
    vel = jnp.stack([jnp.sum(w * vr[idx], -1) for vr in vel_rows], axis=-1)
    # Waves: heights add; slopes add (normal of y = h_mesh + h_wave).
    hw = wave_height(waves, xf, zf, t)
    gx, gz = wave_gradient(waves, xf, zf, t)
    dhdt = jnp.sum(
        waves.amplitude
        * waves.omega
        * jnp.cos(waves.kx * xf[:, None] + waves.kz * zf[:, None] + waves.omega * t + waves.phase),
        axis=-1,
    )
    sx = -n[:, 0] / ny + gx
    sz = -n[:, 2] / ny + gz
    nw = jnp.stack([-sx, jnp.ones_like(sx), -sz], axis=-1)
    nw = nw / safe_norm(nw)
    vel = vel + jnp.stack([jnp.zeros_like(dhdt), dhdt, jnp.zeros_like(dhdt)], axis=-1)
    # The push normal: vertex normals (central differences) interpolated over the triangle.
    # A face normal would tilt at a vertex (the grid's diagonals are all one way) and make a
    # body resting on a vertex push itself sideways and drift.
    nxg, nzg = mesh.shape
    ix, iz = idx // nzg, idx % nzg

    def at(i, j):
        k = jnp.clip(i, 0, nxg - 1) * nzg + jnp.clip(j, 0, nzg - 1)
        return jnp.stack([px[k], py[k], pz[k]], axis=-1)

    tx = at(ix + 1, iz) - at(ix - 1, iz)
    tz = at(ix, iz + 1) - at(ix, iz - 1)
    vn = jnp.cross(tz, tx)
    vn = vn / safe_norm(vn)
    sn = jnp.sum(w[..., None] * vn, axis=1)
    sn = jnp.where(sn[:, 1:2] < 0, -sn, sn)
    sn = sn / safe_norm(sn)
    return {
        "height": (hm + hw).reshape(shp),
        "normal": nw.reshape(shp + (3,)),
        "velocity": vel.reshape(shp + (3,)),
        "mesh_height": hm.reshape(shp),
        "mesh_normal": sn.reshape(shp + (3,)),
        "inside": inside,
    }


def _closest_point_soa(p, a, b, c):
    """`closest_point_triangle` on component tuples: p, a, b, c are (x, y, z) tuples of
    broadcastable arrays. Returns (point, barycentrics) as 3-tuples. The divisions are done
    as one op (each separate division would be its own kernel on XLA CPU)."""

    def sub(x, y):
        return tuple(xi - yi for xi, yi in zip(x, y, strict=True))

    def dot(x, y):
        return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]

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
    """Closest point to p on triangles (a, b, c), all (..., 3) (Ericson, Real-Time Collision
    Detection 5.1.5, branch-free). Returns (point (..., 3), barycentrics (..., 3))."""

    def comps(x):
        return tuple(x[..., k] for k in range(3))

    point, bary = _closest_point_soa(comps(p), comps(a), comps(b), comps(c))
    shape = jnp.broadcast_shapes(p.shape, a.shape, b.shape, c.shape)
    point = jnp.stack([jnp.broadcast_to(x, shape[:-1]) for x in point], -1)
    bary = jnp.stack([jnp.broadcast_to(x, shape[:-1]) for x in bary], -1)
    return point, bary


def sphere_mesh_contact(mesh, pos_rows, vel_rows, waves, t, c, r):
    """Contact of spheres (centres c (M, 3), radii r (M,)) with the deformed triangle mesh.

    The collider is the mesh itself with the wave height added at every vertex (what the
    shader draws). The triangle straight below the centre gives a tangent plane; the 3 x 3
    cells around the centre's foot on that plane are searched for the closest point on any
    of their 18 triangles (exact closest-point tests). A centre under the surface counts as
    penetrating by r + its distance.

    Returns a dict: pen (M,) (> 0: overlap), normal (M, 3) (out of the water), point (M, 3)
    (closest surface point), velocity (M, 3) of that surface point, mesh_point and
    mesh_normal (the same point and the triangle normal without waves: where Eq. 1 pushes)
    and inside (M,) (the centre is over the pool).

    Component-major inside (each coordinate a (M, 18) array over the candidate triangles):
    the triangles' corners are static slices of the gathered 4 x 4 block, and the best
    triangle's values are picked with one one-hot sum over the minor axis, which XLA CPU
    fuses (a take_along_axis per value was a kernel launch each).
    """
    nx, nz = mesh.shape
    ft = c.dtype
    m = c.shape[0]
    s1 = surface_query(mesh, pos_rows, vel_rows, waves, t, c[:, 0], c[:, 2], iterations=1)
    d1 = (c[:, 1] - s1["height"]) * s1["normal"][:, 1]
    foot = c - d1[:, None] * s1["normal"]
    hs = mesh.spacing
    cx = jnp.clip(jnp.floor((foot[:, 0] - mesh.origin[0]) / hs), 0, nx - 2).astype(jnp.int32)
    cz = jnp.clip(jnp.floor((foot[:, 2] - mesh.origin[1]) / hs), 0, nz - 2).astype(jnp.int32)
    # The 4 x 4 vertex block around the foot's cell (shifted to stay on the grid).
    bx = jnp.clip(cx - 1, 0, nx - 4)
    bz = jnp.clip(cz - 1, 0, nz - 4)
    off = np.arange(4, dtype=np.int32)
    vid = (bx[:, None, None] + off[None, :, None]) * nz + (bz[:, None, None] + off[None, None, :])
    # Block vertex (i, j) sits at x offset i, z offset j: (M, 4, 4) per quantity.
    px, py, pz = (a[vid] for a in pos_rows)
    vx, vy, vz = (a[vid] for a in vel_rows)
    hw = wave_height(waves, px, pz, t)
    dhdt = jnp.sum(
        waves.amplitude
        * waves.omega
        * jnp.cos(
            waves.kx * px[..., None] + waves.kz * pz[..., None] + waves.omega * t + waves.phase
        ),
        axis=-1,
    )
    # Per vertex: position with waves (3), velocity with dh/dt (3), wave height (1).
    feat = jnp.stack([px, py + hw, pz, vx, vy + dhdt, vz, hw], -1)
    # The 18 triangles of the 3 x 3 cells, in `grid_mesh`'s order (cell (i, j), then lower
    # (a, c, b) and upper (b, c, d) with a = (i, j), b = (i + 1, j), c = (i, j + 1)).
    ca_, cb_ = feat[:, :3, :3], feat[:, 1:, :3]
    cc_, cd_ = feat[:, :3, 1:], feat[:, 1:, 1:]
    corners = jnp.stack(
        [jnp.stack([ca_, cb_], 3), jnp.stack([cc_, cc_], 3), jnp.stack([cb_, cd_], 3)]
    ).reshape(3, m, 18, 7)
    ta, tb, tc = (tuple(corners[k, ..., i] for i in range(7)) for k in range(3))
    cc = tuple(c[:, k : k + 1] for k in range(3))  # (M, 1) each
    cp, bary = _closest_point_soa(cc, ta[:3], tb[:3], tc[:3])  # (M, 18) each
    diff_all = tuple(cc[k] - cp[k] for k in range(3))
    d2 = diff_all[0] ** 2 + diff_all[1] ** 2 + diff_all[2] ** 2
    best = jnp.argmin(d2, axis=1)
    onehot = (jnp.arange(18, dtype=best.dtype)[None] == best[:, None]).astype(ft)
    # Face normal of every candidate (picked below), flipped up, unit.
    e1 = tuple(tb[k] - ta[k] for k in range(3))
    e2 = tuple(tc[k] - ta[k] for k in range(3))
    fn = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ]
    flip = fn[1] < 0
    fn = [jnp.where(flip, -x, x) for x in fn]
    fn_len = jnp.sqrt(jnp.maximum(fn[0] ** 2 + fn[1] ** 2 + fn[2] ** 2, 1e-24))
    # A sphere in a bowl touches a ring of triangles: average their directions, weighted by
    # their overlap, so the contact normal is the bowl's (not one side's: that would jitter).
    dk = jnp.sqrt(jnp.maximum(d2, 1e-18))
    wk = jnp.maximum(r[:, None] - dk, 0.0) / dk
    # Surface velocity and wave height at each candidate's closest point (barycentric).
    cvel = [bary[0] * ta[k] + bary[1] * tb[k] + bary[2] * tc[k] for k in range(3, 7)]
    picked = jnp.sum(
        jnp.stack(
            [onehot * x for x in (*cp, *(f / fn_len for f in fn), *cvel)]
            + [wk * x for x in diff_all]
        ),
        -1,
    )  # (13, M): point (3), face normal (3), velocity (3), wave height (1), bowl sum (3)
    cp_b = picked[0:3].T
    fnb = picked[3:6].T
    vel = picked[6:9].T
    w_at = picked[9]
    avg = picked[10:13].T
    diff = c - cp_b
    dist = jnp.sqrt(jnp.maximum(jnp.sum(diff * diff, -1), 1e-18))
    below = c[:, 1] < s1["height"]
    avg_len = safe_norm(avg)
    single = diff / dist[:, None]
    normal = jnp.where(avg_len > 1e-9, avg / jnp.maximum(avg_len, 1e-12), single)
    normal = jnp.where((below | (dist < 1e-6))[:, None], fnb, normal)
    pen = jnp.where(below, r + dist, r - dist)
    mesh_point = cp_b - jnp.stack([jnp.zeros_like(w_at), w_at, jnp.zeros_like(w_at)], -1)
    return {
        "pen": pen,
        "normal": normal,
        "point": cp_b,
        "velocity": vel,
        "mesh_point": mesh_point,
        "mesh_normal": s1["mesh_normal"],
        "inside": s1["inside"],
    }


# ----------------------------------------------------------------------------- the solver


def matvec(m, v):
    """Batched 3x3 matrix times vector, (..., 3, 3) @ (..., 3) (elementwise: small dots
    compile slowly on XLA CPU)."""
    return jnp.sum(m * v[..., None, :], -1)


def _k_eff(inv_m, inv_i, r, n):
    """Effective inverse mass along n at lever arm r: 1/m + (r x n) . I^-1 (r x n)."""
    rn = jnp.cross(r, n)
    return inv_m + jnp.sum(rn * matvec(inv_i, rn), -1)


def _dot3(x, y):
    """Dot product over the leading (component) axis of (3, ...) arrays, elementwise."""
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def _cross3(x, y):
    """Cross product over the leading (component) axis of (3, ...) arrays."""
    return jnp.stack(
        [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]]
    )


def _mat3(m, x):
    """(3, 3, C) matrices times (3, C) vectors, written out (no small dots, no reductions)."""
    return m[:, 0] * x[0] + m[:, 1] * x[1] + m[:, 2] * x[2]


def solve_velocities(v, w, inv_m, inv_i, contacts: dict, iterations: int):
    """Impulses on a flat list of C contacts: restitution and Coulomb friction.

    Projected Jacobi with mass splitting: every iteration computes all contacts' impulse
    changes at once and scales each by 1 / (number of active contacts of the busier body),
    so several contacts on one body (a box's corners, the player touching two spheres of a
    capsule) do not over-correct. Equal and opposite impulses conserve momentum exactly.
    A body index of N (one past the last) is the static world (the water or the floor):
    it has no mass and moves with the given surface velocity.

    Written for XLA CPU, where every unfused op costs about a third of a microsecond: the
    static body indices become constant one-hot matrices, so gathering body velocities to
    contacts and summing impulses back onto bodies are multiply-reduce ops that fuse with
    their neighbours (scatters never fuse); vectors are component-major (3, C) so those
    reductions run over the minor axis; the sweeps are unrolled (no loop). That work grows
    as contacts x bodies, so above _ONE_HOT_MAX the gather/scatter loop is used instead
    (measured: 18 contacts x 3 bodies ~2x faster one-hot, 200 x 16 ~3.6x slower).

    Args:
        v, w: (N, 3) linear and angular velocities; inv_m: (N,); inv_i: (N, 3, 3) world frame.
        contacts: a, b (C,) body indices, static (NumPy; b = N for the world); ra, rb (C, 3)
            lever arms; n (C, 3) unit normal pointing from b to a; vs (C, 3) velocity of the
            world point (zero for body pairs); target (C,) wanted separating normal
            velocity; on (C,) bool; mu (C,) friction coefficient.
        iterations: Jacobi sweeps (static).

    Returns:
        (v, w, lam): new velocities and the accumulated normal impulse per contact (C,).
    """
    n_b = v.shape[0]
    ft = v.dtype
    a, b = np.asarray(contacts["a"]), np.asarray(contacts["b"])
    if a.size * n_b > _ONE_HOT_MAX:
        return _solve_scatter(v, w, inv_m, inv_i, contacts, iterations)
    bodies_idx = np.arange(n_b)[:, None]
    # One-hot (N, C); the world (index N) has no row, so it gathers zero and receives nothing.
    oa_np = (a[None, :] == bodies_idx).astype(np.float32)
    ob_np = (b[None, :] == bodies_idx).astype(np.float32)
    oa, ob = jnp.asarray(oa_np, ft), jnp.asarray(ob_np, ft)
    oab = jnp.asarray(oa_np - ob_np, ft)
    ga, gb = jnp.asarray(oa_np.T, ft), jnp.asarray(ob_np.T, ft)  # (C, N) for gathers

    def gather(m, x):  # (C, N) one-hot, (k, N) -> (k, C)
        return jnp.sum(m[None] * x[:, None, :], -1)

    ra, rb, n = contacts["ra"].T, contacts["rb"].T, contacts["n"].T  # (3, C)
    vs = contacts["vs"].T
    on = contacts["on"]
    im_a = gather(ga, inv_m[None])[0]
    im_b = gather(gb, inv_m[None])[0]
    ii_flat = inv_i.reshape(n_b, 9).T  # (9, N)
    ii_a = gather(ga, ii_flat).reshape(3, 3, -1)
    ii_b = gather(gb, ii_flat).reshape(3, 3, -1)
    ii_t = inv_i.reshape(n_b, 9).T.reshape(3, 3, n_b)

    def k_eff(d):
        rna, rnb = _cross3(ra, d), _cross3(rb, d)
        return im_a + _dot3(rna, _mat3(ii_a, rna)) + im_b + _dot3(rnb, _mat3(ii_b, rnb))

    # Contacts that are off (or touch only frozen bodies) get a dummy 1 to avoid 0 / 0.
    kn = k_eff(n)
    on = on & (kn > 1e-12)
    onf = on.astype(ft)
    kn = jnp.where(on, kn, 1.0)
    count = jnp.sum((oa + ob) * onf[None], -1)  # (N,) active contacts per body
    ca, cb = gather(ga, count[None])[0], gather(gb, count[None])[0]
    busy = jnp.where(jnp.asarray(b == n_b), ca, jnp.maximum(ca, cb))
    split = onf / jnp.maximum(busy, 1.0)
    target, mu = contacts["target"], contacts["mu"]

    def sweep(_, carry):
        vv, ww, lam, lam_t = carry
        vb2 = jnp.concatenate([vv, ww])
        vba, vbb = gather(ga, vb2), gather(gb, vb2)
        vrel = (vba[:3] + _cross3(vba[3:], ra)) - (vbb[:3] + _cross3(vbb[3:], rb)) - vs
        vn = _dot3(vrel, n)
        new = jnp.maximum(lam + split * (target - vn) / kn, 0.0) * onf
        vt = vrel - vn[None] * n
        vt_len = jnp.sqrt(jnp.maximum(_dot3(vt, vt), 1e-24))
        tdir = vt / jnp.maximum(vt_len, 1e-9)[None]
        kt = jnp.where(on, jnp.maximum(k_eff(tdir), 1e-12), 1.0)
        jt = lam_t - (split * vt_len / kt)[None] * tdir
        jt_len = jnp.sqrt(jnp.maximum(_dot3(jt, jt), 1e-24))
        cap = mu * new
        jt = jt * (jnp.minimum(1.0, cap / jnp.maximum(jt_len, 1e-12)) * onf)[None]
        j = (new - lam)[None] * n + (jt - lam_t)
        # Impulses onto bodies: + j at a, - j at b (one-hot sums over the contacts).
        dv = jnp.sum(oab[None] * j[:, None, :], -1)
        dl = jnp.sum(
            oa[None] * _cross3(ra, j)[:, None, :] - ob[None] * _cross3(rb, j)[:, None, :], -1
        )
        return vv + inv_m[None] * dv, ww + _mat3(ii_t, dl), new, jt

    carry = (v.T, w.T, jnp.zeros(a.shape, ft), jnp.zeros((3,) + a.shape, ft))  # (3, N) ...
    for i in range(iterations):  # unrolled: measured ~2x faster than a fori_loop here
        carry = sweep(i, carry)
    vv, ww, lam, _ = carry
    return vv.T, ww.T, lam


def _solve_scatter(v, w, inv_m, inv_i, contacts: dict, iterations: int):
    """`solve_velocities` with gathers and scatters: faster than one-hot sums for many
    contacts and bodies (the one-hot work grows as contacts x bodies)."""
    n_b = v.shape[0]
    ft = v.dtype
    a, b = jnp.asarray(contacts["a"]), jnp.asarray(contacts["b"])
    ra, rb, n = contacts["ra"], contacts["rb"], contacts["n"]
    on = contacts["on"]
    # The world is an extra row with zero inverse mass and zero velocity.
    im = jnp.concatenate([inv_m, jnp.zeros((1,), ft)])
    ii = jnp.concatenate([inv_i, jnp.zeros((1, 3, 3), ft)])
    # Contacts that are off (or touch only frozen bodies) get a dummy 1 to avoid 0 / 0.
    kn = _k_eff(im[a], ii[a], ra, n) + _k_eff(im[b], ii[b], rb, n)
    on = on & (kn > 1e-12)
    onf = on.astype(ft)
    kn = jnp.where(on, kn, 1.0)
    count = jnp.zeros((n_b + 1,), ft).at[a].add(onf).at[b].add(onf)
    busy = jnp.where(b == n_b, count[a], jnp.maximum(count[a], count[b]))
    split = onf / jnp.maximum(busy, 1.0)
    zero = jnp.zeros((1, 3), ft)

    def vel(vv, ww):
        vv = jnp.concatenate([vv, zero])
        ww = jnp.concatenate([ww, zero])
        return (vv[a] + jnp.cross(ww[a], ra)) - (vv[b] + jnp.cross(ww[b], rb)) - contacts["vs"]

    def sweep(_, carry):
        vv, ww, lam, lam_t = carry
        vrel = vel(vv, ww)
        vn = jnp.sum(vrel * n, -1)
        new = jnp.maximum(lam + split * (contacts["target"] - vn) / kn, 0.0) * onf
        vt = vrel - vn[:, None] * n
        vt_len = safe_norm(vt)[..., 0]
        tdir = vt / jnp.maximum(vt_len, 1e-9)[:, None]
        kt = _k_eff(im[a], ii[a], ra, tdir) + _k_eff(im[b], ii[b], rb, tdir)
        kt = jnp.where(on, jnp.maximum(kt, 1e-12), 1.0)
        jt = lam_t - (split * vt_len / kt)[:, None] * tdir
        jt_len = safe_norm(jt)[..., 0]
        cap = contacts["mu"] * new
        jt = jt * (jnp.minimum(1.0, cap / jnp.maximum(jt_len, 1e-12)) * onf)[:, None]
        j = (new - lam)[:, None] * n + (jt - lam_t)
        dv = jnp.zeros((n_b + 1, 3), ft).at[a].add(j).at[b].add(-j)
        dl = jnp.zeros((n_b + 1, 3), ft).at[a].add(jnp.cross(ra, j)).at[b].add(-jnp.cross(rb, j))
        vv = vv + im[:n_b, None] * dv[:n_b]
        ww = ww + matvec(ii[:n_b], dl[:n_b])
        return vv, ww, new, jt

    lam0 = jnp.zeros(a.shape, ft)
    carry = (v, w, lam0, jnp.zeros(ra.shape, ft))
    carry = lax.fori_loop(0, iterations, sweep, carry)
    v, w, lam, _ = carry
    return v, w, lam
