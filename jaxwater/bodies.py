"""Rigid bodies that ride and press the water: shapes, constants, state and the contact solver.

Physics module (no rendering imports), below `jaxwater._pipeline` and `jaxwater.scene`, which
call these pieces every step; everything is vectorised over bodies (arrays of shape (N, ...)).

Every body is covered by P *contact spheres* (a sphere: itself; a capsule: 5 spheres along
its segment; a box: 8 spheres inset at its corners). The colliders they meet (the deformed
water mesh, the pool's walls and floor) are in `jaxwater._collider`; bodies meet each other
through the same contact spheres (sphere-sphere tests). Contacts are solved with sequential
impulses (restitution, Coulomb friction) in `solve_velocities`; the scene adds a
position-only correction of the penetration, which keeps a resting body still.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._checks import MAX_MASS, in_dtype
from ._kinds import BOX, CAPSULE, PINK, PURPLE, SPHERE
from ._mesh import check_positive_finite as _positive
from ._mesh import float_dtype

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
]

KINDS = {"sphere": SPHERE, "capsule": CAPSULE, "box": BOX}
# Contact spheres per shape (a capsule's 5 spheres along a segment of half-length L leave a
# dip of at most r - sqrt(r^2 - (L/4)^2) between them; a box's 8 sit in its corners).
_N_SPHERES = {SPHERE: 1, CAPSULE: 5, BOX: 8}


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
    in_dtype(name, a, float_dtype())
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
        m = _positive("mass", self.mass, f"in (0, {MAX_MASS:g}] kg")
        if m > MAX_MASS:
            raise ValueError(f"mass must be in (0, {MAX_MASS:g}] kg; got {self.mass!r}")
        in_dtype("mass", m, float_dtype(), "kg")
        object.__setattr__(self, "mass", m)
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


# ----------------------------------------------------------------------------- the solver


def matvec(m, v):
    """Batched 3x3 matrix times vector, (..., 3, 3) @ (..., 3) (elementwise: small dots
    compile slowly on XLA CPU)."""
    return jnp.sum(m * v[..., None, :], -1)


def _tangents(n):
    """Two unit tangents (C, 3) each, orthogonal to the unit normals n (C, 3) and each other."""
    # Cross with the axis least aligned with n (a fixed, smooth choice per region).
    ax = jnp.where(
        jnp.abs(n[:, 1:2]) < 0.9,
        jnp.asarray([0.0, 1.0, 0.0], n.dtype),
        jnp.asarray([1.0, 0.0, 0.0], n.dtype),
    )
    t1 = jnp.cross(ax, n)
    t1 = t1 / safe_norm(t1)
    return t1, jnp.cross(n, t1)


def solve_velocities(v, w, inv_m, inv_i, contacts: dict, iterations: int):
    """Impulses on a flat list of C contacts: restitution and Coulomb friction.

    Projected Jacobi with mass splitting, on the contacts' Jacobian rows: every contact has
    three rows (its normal and two tangents) against the six velocities (linear, angular) of
    each of its two bodies. A sweep gathers the bodies' velocities to the contacts, projects
    every contact's impulse change at once (normal impulses >= 0, tangential ones inside the
    friction cone mu * normal) and scatters the changes back onto the bodies: a few large
    operations whose work grows with the contacts, not contacts x bodies. Each change is
    scaled by 1 / (number of active contacts of the busier body), so several contacts on one
    body (a box's corners, the player touching two spheres of a capsule) do not over-correct.
    Equal and opposite impulses conserve momentum exactly. A body index of N (one past the
    last) is the static world (the water, a wall, the floor): it has no mass and moves with
    the given surface velocity. `jaxwater.reference.solve_contacts` is the plain rule.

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
    c = a.size
    body = jnp.asarray(b < n_b, ft)[:, None, None]  # the world side has no rows
    # padded with the world (index N): no mass, no velocity
    im = jnp.concatenate([inv_m, jnp.zeros((1,), ft)])
    ii = jnp.concatenate([inv_i, jnp.zeros((1, 3, 3), ft)])
    n = contacts["n"]
    t1, t2 = _tangents(n)
    dirs = jnp.stack([n, t1, t2], 1)  # (C, 3 rows, 3)
    ja = jnp.concatenate([dirs, jnp.cross(contacts["ra"][:, None, :], dirs)], -1)  # (C, 3, 6)
    jb = jnp.concatenate([dirs, jnp.cross(contacts["rb"][:, None, :], dirs)], -1) * body

    def inv_mass_rows(jr, idx):  # M^-1 J^T of one side, row by row: (C, 3, 6)
        lin = jr[..., :3] * im[idx][:, None, None]
        ang = jnp.sum(ii[idx][:, None, :, :] * jr[..., None, 3:], -1)
        return jnp.concatenate([lin, ang], -1)

    ma, mb = inv_mass_rows(ja, a), inv_mass_rows(jb, b)
    k = jnp.sum(ja * ma, -1) + jnp.sum(jb * mb, -1)  # (C, 3) effective inverse masses
    on = contacts["on"] & (k[:, 0] > 1e-12)
    onf = on.astype(ft)
    k = jnp.where(on[:, None], jnp.maximum(k, 1e-12), 1.0)
    both = np.concatenate([a, b])
    count = jnp.zeros((n_b + 1,), ft).at[both].add(jnp.concatenate([onf, onf]))
    busy = jnp.where(jnp.asarray(b == n_b), count[a], jnp.maximum(count[a], count[b]))
    split = onf / jnp.maximum(busy, 1.0)
    # the world point's velocity enters the relative velocity of world contacts
    bias = -jnp.sum(dirs * contacts["vs"][:, None, :], -1)  # (C, 3)
    target = jnp.stack([contacts["target"], jnp.zeros_like(k[:, 1]), jnp.zeros_like(k[:, 2])], -1)
    mu = contacts["mu"]
    vel = jnp.concatenate([jnp.concatenate([v, w], -1), jnp.zeros((1, 6), ft)])  # (N + 1, 6)
    lam = jnp.zeros((c, 3), ft)
    for _ in range(iterations):  # unrolled: a handful of sweeps, each a few fused ops
        u = jnp.sum(ja * vel[a][:, None, :], -1) - jnp.sum(jb * vel[b][:, None, :], -1) + bias
        new = lam + split[:, None] * (target - u) / k
        ln = jnp.maximum(new[:, 0], 0.0) * onf
        lt = new[:, 1:] * onf[:, None]
        lt_len = jnp.sqrt(jnp.maximum(jnp.sum(lt * lt, -1), 1e-30))
        lt = lt * jnp.minimum(1.0, mu * ln / lt_len)[:, None]
        new = jnp.concatenate([ln[:, None], lt], -1)
        d = (new - lam)[:, :, None]
        change = jnp.concatenate([jnp.sum(ma * d, 1), -jnp.sum(mb * d, 1)])  # (2C, 6)
        vel = vel + jnp.zeros_like(vel).at[both].add(change).at[n_b].set(0.0)
        lam = new
    return vel[:n_b, :3], vel[:n_b, 3:], lam[:, 0]
