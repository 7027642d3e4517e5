"""One scene step as a short pipeline of named stages, each a pure JAX function.

Physics module (no rendering imports), below `scene` (which owns `Scene`, `Controls` and the
loops). `step` reads top to bottom as the step it is:

1. `collider`: the water's collider for this frame: rest + displacement + wave height per
   vertex, with the surface velocity (Unity hands the deformed mesh to its MeshCollider once
   per frame; the rigid bodies meet that mesh during the frame's physics);
2. `drive_player` and `click`: the player's velocity change (CharacterControl) and a click
   that presses a body or the water (MeshDeformerInput);
3. `rigid_bodies`: ``substeps`` rigid-body steps: gravity, drag, contacts with the water
   (`water_contacts`), the pool's walls and floor (`box_contacts`) and each other
   (`pair_contacts`), sequential impulses (`bodies.solve_velocities`), integration and a
   position-only correction of the penetration (`integrate`);
4. `body_pushes`: the Eq. 2 pushes: rays straight down from the pushing bodies (the paper's
   MeshDeformerBody and CharacterControl), exact against the collider (`raycast_down`), that
   push only where the first thing they hit is the water; or, in the other push modes, the
   contact forces; plus the click;
5. the water step (`jaxwater.step`'s rule, the same function) with those pushes;
6. `leave_pool`: a body that has left the grid and fallen below the floor is deactivated.

What is the paper's, Unity's and ours is said in `jaxwater.scene`'s docstring.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from . import bodies as _b
from ._collider import (
    box_contacts,
    ray_box_tops,
    raycast_down,
    sideways_reach,
    surface_contact,
)
from ._water import Pushes, _params_from, _step_rows
from ._waves import wave_height, wave_rate
from .bodies import BodyState

__all__ = [
    "CLICK_OFFSET",
    "MAX_VELOCITY_CHANGE",
    "PLAYER_SPEED",
    "body_pushes",
    "click",
    "collider",
    "drive_player",
    "leave_pool",
    "rigid_bodies",
    "step",
]

PLAYER_SPEED = 10.0  # CharacterControl.speed (world units per second)
MAX_VELOCITY_CHANGE = 10.0  # CharacterControl.maxVelocityChange, per step and component
CLICK_OFFSET = 0.1  # MeshDeformerInput.forceOffset
PLAYER_HOVER = 0.15  # with a climb cap: the player counts as on the water this close above it
_BETA, _SLOP = 0.4, 0.002  # penetration correction per substep, and the allowed overlap
_ABOVE = 1e6  # origin height of a ray cast "from above everything"


def step(scene, rest, carry, ctrl):
    """One scene step. carry = (water rows, `BodyState`, t); ctrl = (move (2,), click point
    (3,), click force ()). Returns (new carry, the step's `Pushes` on the water (of its first
    frame), the largest sideways vertex displacement of the colliders it searched)."""
    rows, bs, t = carry
    move, click_point, click_force = ctrl
    reach = sideways_reach(rows[0], rows[2])  # the collider this step searches
    feat = collider(scene, rest, rows, t)
    bs = drive_player(scene, bs, move)
    press, water_click = click(scene, bs, click_point, click_force)
    bs, wet = rigid_bodies(scene, feat, bs, press)
    pushes = body_pushes(scene, feat, bs, wet, click_point, water_click)
    rows = _step_rows(_frame_params(scene), rest, rows, pushes)
    # Unity's per-frame deformer (``frame_rate`` above the physics rate): the mesh and the
    # pushes' ray casts run once per rendered frame, with the frame's dt, while the bodies
    # stay where the last physics step put them; the impact push came with the collision.
    quiet = {**wet, "new_contact": jnp.zeros_like(wet["new_contact"])}
    quiet["first_contact"] = quiet["new_contact"]
    for f in range(1, scene.frames_per_step):
        tf = t + f * scene.params.dt / scene.frames_per_step
        reach = jnp.maximum(reach, sideways_reach(rows[0], rows[2]))
        feat_f = collider(scene, rest, rows, tf)
        more = body_pushes(scene, feat_f, bs, quiet, click_point, water_click)
        rows = _step_rows(_frame_params(scene), rest, rows, more)
    bs = leave_pool(scene, bs)
    return (rows, bs, t + scene.params.dt), pushes, reach


def _frame_params(scene):
    """The water's parameters for one rendered frame (dt / frames_per_step)."""
    p = scene.params
    if scene.frames_per_step == 1:
        return p
    return _params_from(
        p.spring,
        p.damping,
        p.force_offset,
        p.dt / scene.frames_per_step,
        p.wave_speed if p.waves else None,
        p.walls,
    )


# ----------------------------------------------------------------------------- 1. collider


def collider(scene, rest, rows, t):
    """(V, 7) per-vertex features of the collider at time t: position with the wave height
    in y (3), surface velocity (vertex velocity, plus the wave's dh/dt in y) (3), and the
    wave height itself (1: the Eq. 1 pushes act on the mesh without it)."""
    ux, uy, uz, vx, vy, vz = rows
    px, py, pz = rest[0] + ux, rest[1] + uy, rest[2] + uz
    hw = wave_height(scene.waves, px, pz, t)
    dh = wave_rate(scene.waves, px, pz, t)
    return jnp.stack([px, py + hw, pz, vx, vy + dh, vz, hw], -1)


def vertex_normals_grid(scene, surface):
    """(V, 3) unit vertex normals of the grid ``surface`` by central differences (one-sided
    at the border): the interpolated normals of ``push_normal="interpolated"``."""
    nx, nz = scene.mesh.shape
    p = surface.reshape(nx, nz, 3)
    pe = jnp.pad(p, ((1, 1), (1, 1), (0, 0)), mode="edge")
    tx = pe[2:, 1:-1] - pe[:-2, 1:-1]
    tz = pe[1:-1, 2:] - pe[1:-1, :-2]
    n = jnp.cross(tz, tx).reshape(-1, 3)
    return n / _b.safe_norm(n)


# ----------------------------------------------------------------------------- 2. inputs


def drive_player(scene, bs: BodyState, move) -> BodyState:
    """CharacterControl: every step, a velocity change of the player towards move * speed in
    x and z, clamped to MAX_VELOCITY_CHANGE per component; y is left alone."""
    if scene.player < 0:
        return bs
    pl = scene.player
    v = bs.velocity
    cur = v[pl]  # a static index: a slice, fused
    dv = jnp.clip(move * PLAYER_SPEED - cur[::2], -MAX_VELOCITY_CHANGE, MAX_VELOCITY_CHANGE)
    # CharacterControl runs in Update: each rendered frame adds its velocity change, computed
    # from the same physics velocity, before the next physics step (k frames: k times).
    dv = jnp.stack([dv[0], jnp.zeros_like(dv[0]), dv[1]]) * bs.active[pl] * _player_frames(scene)
    # added through a static mask (an .at[].add would be a scatter, its own kernel)
    v = v + jnp.asarray(np.arange(v.shape[0]) == pl, v.dtype)[:, None] * dv[None]
    return _replace(bs, velocity=v)


def _player_frames(scene) -> int:
    """How many of CharacterControl's per-frame forces reach one physics step."""
    return scene.frames_per_step if scene.player_per_frame else 1


def click(scene, bs: BodyState, point, force):
    """A click at (x, z): the topmost active body whose footprint holds it is pressed down by
    ``force`` (returned as an (N, 3) external force), else the water gets it (returned)."""
    bd = scene.bodies
    x, act = bs.position, bs.active
    horiz = _b.safe_norm(jnp.stack([x[:, 0] - point[0], x[:, 2] - point[2]], -1))[:, 0]
    under = act & (horiz <= bd.bounding_radius) & (force != 0)
    top = jnp.where(under, x[:, 1] + bd.bounding_radius, -jnp.inf)
    hit = jnp.argmax(top)
    any_hit = jnp.any(under)
    press = jnp.zeros_like(x).at[hit, 1].add(jnp.where(any_hit, -force, 0.0))
    return press, jnp.where(any_hit, 0.0, force)


def sinking(scene, bs: BodyState):
    """(N,) bool: under the sink rule, the bodies whose weight m g exceeds the spring."""
    bd = scene.bodies
    out = jnp.zeros((bd.n,), bool)
    if scene.sink:
        out = (bd.mass * scene.gravity > scene.params.spring) & bs.active
        if scene.player >= 0:
            out = out.at[scene.player].set(False)
    return out


# ----------------------------------------------------------------------------- 3. bodies


def _slot_arrays(bd):
    """Static (NumPy) body index and slot of every contact sphere, (M,) each."""
    sl = np.array(bd.sphere_slots, dtype=np.int32).reshape(-1, 2)
    return sl[:, 0], sl[:, 1]


def _membership(idx, n: int) -> np.ndarray:
    """Static (n, len(idx)) bool: entry k belongs to body i (idx[k] == i)."""
    return np.asarray(idx)[None, :] == np.arange(n)[:, None]


def contact_spheres(scene, x, q):
    """World centres (M, 3) and radii (M,) of the bodies' contact spheres."""
    bd = scene.bodies
    bi, ki = _slot_arrays(bd)
    c = x[bi] + _b.quat_rotate(q[bi], bd.sphere_offset[bi, ki])
    return c, bd.sphere_radius[bi, ki]


def water_contacts(scene, feat, c, r):
    """The water as a solid surface under each contact sphere (see `surface_contact`)."""
    under = raycast_down(
        scene.mesh,
        feat[:, :3],
        c[:, 0],
        c[:, 2],
        jnp.full(c.shape[:1], _ABOVE, c.dtype),
        window=scene.collider_window,
    )
    wc = surface_contact(scene.mesh, feat, c, r, under, window=scene.contact_window)
    if scene.fall_through:
        # a sphere whose centre has passed under the surface is through it: no contact
        below = under.hit & (c[:, 1] < under.point[:, 1])
        wc = {**wc, "pen": jnp.where(below, -1.0, wc["pen"])}
    return wc


def pair_contacts(scene, x, v, w, act, c, r):
    """Sphere-sphere contacts between contact spheres of different bodies, as solver rows."""
    bd = scene.bodies
    if not scene.pairs:
        return None
    bi, _ = _slot_arrays(bd)
    pa = np.array(scene.pairs, dtype=np.int32)
    ia_s, ib_s = pa[:, 0], pa[:, 1]
    ia, ib = bi[ia_s], bi[ib_s]
    d = c[ia_s] - c[ib_s]
    dist = jnp.sqrt(jnp.maximum(jnp.sum(d * d, -1), 1e-18))
    pn = d / dist[:, None]
    pen = r[ia_s] + r[ib_s] - dist
    on = act[ia] & act[ib] & (pen > 0)
    pt = c[ib_s] + pn * (r[ib_s] - 0.5 * pen)[:, None]
    ra, rb = pt - x[ia], pt - x[ib]
    vr = (v[ia] + jnp.cross(w[ia], ra)) - (v[ib] + jnp.cross(w[ib], rb))
    vn = jnp.sum(vr * pn, -1)
    e = 0.5 * (bd.restitution[ia] + bd.restitution[ib])
    return {
        "a": ia,
        "b": ib,
        "ra": ra,
        "rb": rb,
        "n": pn,
        "vs": jnp.zeros_like(pn),
        "target": jnp.where(vn < -scene.bounce_threshold, -e * vn, 0.0),
        "on": on,
        "mu": 0.5 * (bd.friction[ia] + bd.friction[ib]),
        "pen": pen,
    }


def rigid_bodies(scene, feat, bs: BodyState, press):
    """``scene.substeps`` rigid-body substeps of dt / substeps against this frame's colliders.

    Returns the new `BodyState` and, per contact sphere, what the water step needs: a dict
    with the normal impulse the water gave (M,) summed over the substeps, the contact point
    and normal of the last substep (M, 3), the submerged volume (M,) (buoyancy), and per
    body whether it touched the water this step and its approach speed at a new contact."""
    bd = scene.bodies
    dt = scene.params.dt
    h = dt / scene.substeps
    sink = sinking(scene, bs)
    x, q, v, w = bs.position, bs.orientation, bs.velocity, bs.angular_velocity
    m_s = len(bd.sphere_slots)
    ft = x.dtype
    zm = jnp.zeros((m_s,), ft)
    acc = {
        "impulse": zm,
        "submerged": zm,
        "point": jnp.zeros((m_s, 3), ft),
        "normal": jnp.zeros((m_s, 3), ft),
        "wet": jnp.zeros((bd.n,), bool),
        "collided": jnp.zeros((bd.n,), bool),
        "approach": zm,
        "seen": jnp.zeros((m_s,), bool),
    }
    for _ in range(scene.substeps):  # unrolled: 1 or 2 substeps, a loop would cost more
        (x, q, v, w), out = _substep(scene, feat, (x, q, v, w, bs.active), h, press, sink)
        acc["approach"] = jnp.where(acc["seen"], acc["approach"], out["approach"])
        acc["seen"] = acc["seen"] | (out["approach"] != 0)
        acc["impulse"] = acc["impulse"] + out["impulse"]
        acc["submerged"] = acc["submerged"] + out["submerged"] / scene.substeps
        acc["point"], acc["normal"] = out["point"], out["normal"]
        acc["wet"] = acc["wet"] | out["wet"]
        acc["collided"] = acc["collided"] | out["collided"]
    act = bs.active
    nbs = BodyState(
        position=x,
        orientation=q,
        velocity=v,
        angular_velocity=w,
        active=act,
        # Unity's MeshDeformerBody: from the first collision with anything on, it pushes.
        touched=(bs.touched | acc["collided"]) & act,
        in_contact=acc["wet"] & act,
    )
    acc["new_contact"] = acc["wet"] & ~bs.in_contact
    acc["first_contact"] = acc["wet"] & ~bs.touched  # the body's first collision of all
    acc["sinking"] = sink
    return nbs, acc


def _substep(scene, feat, bs, h, press, sink):
    """One rigid-body substep of h seconds (see `rigid_bodies`)."""
    bd = scene.bodies
    x, q, v, w, act = bs
    ft = x.dtype
    n_b = bd.n
    bi, ki = _slot_arrays(bd)
    actf = act.astype(ft)
    inv_m = actf / bd.mass
    inv_i = _b.world_inverse_inertia(bd, q) * actf[:, None, None]
    if scene.player >= 0:  # CharacterControl freezes the player's rotation
        inv_i = inv_i.at[scene.player].set(0.0)
        w = w.at[scene.player].set(0.0)
    g = jnp.stack([jnp.zeros((), ft), -scene.gravity, jnp.zeros((), ft)])
    grav = jnp.ones((n_b, 1), ft)
    if scene.player >= 0 and _player_frames(scene) > 1:
        # the player's gravity is off; CharacterControl adds m g as a force every frame
        grav = grav.at[scene.player].set(float(_player_frames(scene)))
    v = v + (g[None] * grav + press * inv_m[:, None]) * h * actf[:, None]

    c, r = contact_spheres(scene, x, q)
    wc = water_contacts(scene, feat, c, r)
    pen_w, n_w, pt_w, vs_w = wc["pen"], wc["normal"], wc["point"], wc["velocity"]
    real = act[bi] & wc["hit"]
    solid = real & ~sink[bi]
    if scene.buoyancy:
        solid = jnp.zeros_like(solid)
    water_on = solid & (pen_w > 0)
    own = _membership(bi, n_b)
    wet = jnp.any(own & water_on[None], -1).astype(ft)

    submerged = jnp.zeros_like(r)
    if scene.buoyancy:
        # Archimedes per contact sphere: its volume share as an equal-volume sphere, cut by
        # the local surface plane (the sphere cap under it).
        req = jnp.cbrt(3.0 * bd.sphere_volume[bi, ki] * bd.volume[bi] / (4 * math.pi))
        hs = jnp.clip(req - (r - pen_w), 0.0, 2.0 * req)
        submerged = jnp.where(real, math.pi * hs * hs * (3.0 * req - hs) / 3.0, 0.0)
        fvec = jnp.zeros_like(c).at[:, 1].set(scene.water_density * scene.gravity * submerged)
        force = jnp.zeros_like(x).at[bi].add(fvec)
        torque = jnp.zeros_like(x).at[bi].add(jnp.cross(c - x[bi], fvec))
        v = v + force * inv_m[:, None] * h
        w = w + _b.matvec(inv_i, torque) * h
        wet = jnp.clip(jnp.zeros((n_b,), ft).at[bi].add(submerged) / bd.volume, 0.0, 1.0)

    # Drag: Unity's (every body, always: drag 0 and angular drag 0.05 in the paper's scene),
    # then jaxwater's optional extra drag while wet, and the water drag of sinking bodies.
    lin = scene.linear_drag + scene.wet_drag * wet
    if scene.buoyancy:
        lin = scene.linear_drag + scene.water_drag * wet
    if scene.sink:
        under = jnp.any(own & ((pen_w > r) & real)[None], -1)
        lin = jnp.maximum(lin, jnp.where(sink & under, scene.water_drag, 0.0))
    v = v / (1.0 + lin * h)[:, None]
    w = w / (1.0 + scene.angular_drag * h)

    # The world's contacts: water (M) and the pool's boxes (M x B), one solver row each.
    pen_b, n_b3, pt_b = box_contacts(scene.pool, c, r)  # (M, B), (M, B, 3), (M, B, 3)
    nbox = scene.pool.n
    pen_wc = jnp.where(solid, pen_w, -1.0)
    pens = jnp.concatenate([pen_wc, pen_b.reshape(-1)])
    nrm = jnp.concatenate([n_w, n_b3.reshape(-1, 3)])
    pts = jnp.concatenate([pt_w, pt_b.reshape(-1, 3)])
    vss = jnp.concatenate([vs_w, jnp.zeros((r.shape[0] * nbox, 3), ft)])
    wb = np.concatenate([bi, np.repeat(bi, nbox)])
    on = (pens > 0) & act[wb]
    lever = pts - x[wb]
    vn0 = jnp.sum((v[wb] + jnp.cross(w[wb], lever) - vss) * nrm, -1)
    target = jnp.where(vn0 < -scene.bounce_threshold, -bd.restitution[wb] * vn0, 0.0)
    nw = pens.shape[0]
    con = {
        "a": wb,
        "b": np.full((nw,), n_b, np.int32),
        "ra": lever,
        "rb": jnp.zeros((nw, 3), ft),
        "n": nrm,
        "vs": vss,
        "target": target,
        "on": on,
        "mu": bd.friction[wb],
    }
    pc = pair_contacts(scene, x, v, w, act, c, r)
    if pc is not None:
        static = {"a": np.concatenate, "b": np.concatenate}
        con = {k: static.get(k, jnp.concatenate)([con[k], pc[k]], 0) for k in con}
    v, w, lam = _b.solve_velocities(v, w, inv_m, inv_i, con, scene.iterations)
    if scene.player >= 0 and scene.player_climb is not None:
        v = _climb_cap(scene, v, water_on, pen_w, vs_w, bi)
    x, q = integrate(scene, x, q, v * actf[:, None], w * actf[:, None], h)
    x = _correct(scene, x, on, pens, nrm, wb, pc, inv_m)
    m = r.shape[0]
    collided = jnp.any(_membership(wb, n_b) & on[None], -1)
    if pc is not None:
        pm = _membership(pc["a"], n_b) | _membership(pc["b"], n_b)
        collided = collided | jnp.any(pm & pc["on"][None], -1)
    out = {
        "impulse": jnp.where(water_on, lam[:m], 0.0),
        "point": pt_w - jnp.stack([jnp.zeros_like(r), wc["values"][:, 0], jnp.zeros_like(r)], -1),
        "normal": n_w,
        "submerged": submerged,
        "wet": jnp.any(own & (water_on | (submerged > 0))[None], -1),
        "collided": collided | jnp.any(own & (submerged > 0)[None], -1),
        "approach": jnp.where(water_on, vn0[:m], 0.0),
    }
    return (x, q, v * actf[:, None], w * actf[:, None]), out


def _climb_cap(scene, v, water_on, pen, vs, bi):
    """jaxwater's option ``player_climb``: while on the water (within PLAYER_HOVER), the player
    rises no faster than the surface under it plus ``player_climb`` (units / s)."""
    pl = scene.player
    mine = water_on | (pen > -PLAYER_HOVER)
    mine = mine & (bi == pl)
    rise = jnp.max(jnp.where(mine, vs[:, 1], -jnp.inf))
    cap = jnp.where(jnp.any(mine), jnp.maximum(rise, 0.0) + scene.player_climb, jnp.inf)
    return v.at[pl, 1].set(jnp.minimum(v[pl, 1], cap))


def integrate(scene, x, q, v, w, h):
    """Semi-implicit Euler of the bodies: positions by v h, orientations by w h."""
    return x + v * h, _b.quat_integrate(q, w, h)


def _correct(scene, x, on, pen, nrm, wb, pc, inv_m):
    """Position-only correction of penetrations (no velocity is added, so a resting body
    neither jitters nor sinks): each body by the deepest of its world contacts, body pairs
    split by inverse mass."""
    n_b = x.shape[0]
    own = _membership(wb, n_b)
    depth = jnp.where(on, jnp.maximum(pen - _SLOP, 0.0), 0.0)
    dmax = jnp.max(jnp.where(own, depth[None], 0.0), -1)
    is_max = (depth >= dmax[wb]) & (depth > 0)
    wsum = jnp.sum(jnp.where(own & is_max[None], 1.0, 0.0), -1)
    nsel = jnp.where(is_max[:, None], nrm, 0.0)
    nsum = jnp.sum(jnp.where(own[None], nsel.T[:, None, :], 0.0), -1).T
    x = x + _BETA * dmax[:, None] * nsum / jnp.maximum(wsum, 1.0)[:, None]
    if pc is not None:
        ia, ib = pc["a"], pc["b"]
        pmask = _membership(ia, n_b) | _membership(ib, n_b)
        cnt = jnp.sum(jnp.where(pmask & pc["on"][None], 1.0, 0.0), -1)
        split = 1.0 / jnp.maximum(jnp.maximum(cnt[ia], cnt[ib]), 1.0)
        corr = jnp.where(pc["on"], jnp.maximum(pc["pen"] - _SLOP, 0.0), 0.0) * split * _BETA
        tot = jnp.maximum(inv_m[ia] + inv_m[ib], 1e-12)
        da = (corr * inv_m[ia] / tot)[:, None] * pc["n"]
        db = (corr * inv_m[ib] / tot)[:, None] * pc["n"]
        x = x.at[ia].add(da).at[ib].add(-db)
    return x


# ----------------------------------------------------------------------------- 4. pushes


def _ray_body_tops(scene, bs: BodyState, owner, x, z, y0):
    """Height where a downward ray from (x, y0, z) of body ``owner`` (static (R,)) first meets
    another body's contact sphere, (R,); -1e30 where none. A ray that starts inside a sphere
    does not see it (Unity: a ray cast ignores the colliders it starts in)."""
    bd = scene.bodies
    bi, _ = _slot_arrays(bd)
    c, r = contact_spheres(scene, bs.position, bs.orientation)
    dx = x[:, None] - c[None, :, 0]
    dz = z[:, None] - c[None, :, 2]
    h2 = r[None] ** 2 - dx * dx - dz * dz
    top = c[None, :, 1] + jnp.sqrt(jnp.maximum(h2, 0.0))
    other = np.asarray(owner)[:, None] != bi[None, :]
    ok = other & bs.active[bi][None] & (h2 >= 0) & (top <= y0[:, None])
    return jnp.max(jnp.where(ok, top, -1e30), axis=1)


def body_pushes(scene, feat, bs: BodyState, wet, click_point, water_click) -> Pushes:
    """The step's Eq. 1 pushes on the water: the bodies' (by ``scene.push_mode``), then the
    click (re-cast straight down on the water, pushed at offset CLICK_OFFSET).

    ``"paper"`` (MeshDeformerBody / CharacterControl): every pushing body casts a ray down
    from its centre (and from +-(scale - 1) along x for scale >= 2); where the first thing
    the ray hits is the water (not a wall, the floor or another body), it pushes at hit
    point + hit normal * force_offset with F_w = m g (Eq. 2), plus |m (n . v_rel)| once on
    the step a new contact begins. ``"contact"``: every contact sphere pushes at its contact
    point along the contact normal with the impulse it received / dt (action = reaction);
    with ``buoyancy`` the pushes are the buoyant forces."""
    bd = scene.bodies
    prm = scene.params
    ft = feat.dtype
    surface = feat[:, :3]
    carry = feat[:, 6:7]
    if scene.push_normal == "interpolated":
        carry = jnp.concatenate([carry, vertex_normals_grid(scene, surface)], -1)
    act = bs.active
    if scene.buoyancy or scene.push_mode == "contact":
        bi, _ = _slot_arrays(bd)
        pts, nrm = wet["point"], wet["normal"]
        if scene.buoyancy:
            force = scene.water_density * scene.gravity * wet["submerged"]
        else:
            force = wet["impulse"] / prm.dt
        force = jnp.where(act[bi], force, 0.0)
        cx, cz = click_point[None, 0], click_point[None, 2]
        rays = raycast_down(
            scene.mesh,
            surface,
            cx,
            cz,
            jnp.full((1,), _ABOVE, ft),
            window=scene.collider_window,
            carry=carry,
        )
        cpt, cn, chit = _push_point(scene, rays)
    else:
        slots = bd.push_slots
        bi = np.array([s[0] for s in slots], dtype=np.int32)
        off = jnp.asarray(np.array([s[1] for s in slots]), ft)
        centre = np.array([s[1] == 0.0 for s in slots])
        x = bs.position
        rx = jnp.concatenate([x[bi, 0] + off, click_point[None, 0]])
        rz = jnp.concatenate([x[bi, 2], click_point[None, 2]])
        ry = jnp.concatenate([x[bi, 1], jnp.full((1,), _ABOVE, ft)])
        rays = raycast_down(
            scene.mesh, surface, rx, rz, ry, window=scene.collider_window, carry=carry
        )
        p_all, n_all, hit_all = _push_point(scene, rays)
        k = bi.shape[0]
        first = ray_box_tops(scene.pool, rx[:k], rz[:k], ry[:k])
        first = jnp.maximum(first, _ray_body_tops(scene, bs, bi, rx[:k], rz[:k], ry[:k]))
        water_first = hit_all[:k] & (rays.point[:k, 1] >= first)
        # Unity's MeshDeformerBody never clears its flag: from the first collision on a body
        # pushes, airborne too; without push_airborne only while it touches the water.
        pusher = bs.touched[bi] if scene.push_airborne else bs.in_contact[bi]
        if scene.player >= 0:
            pusher = pusher | (bi == scene.player)
        ok = act[bi] & pusher & water_first & ~wet["sinking"][bi]
        # |m (n . v_rel)| of a new contact (its most negative approach speed), once.
        sb, _ = _slot_arrays(bd)
        appr = jnp.min(jnp.where(_membership(sb, bd.n), wet["approach"][None], 0.0), -1)
        new = wet["new_contact"][bi]
        if scene.impact_push == "first":
            new = new & wet["first_contact"][bi]
        impact = jnp.where(centre & new, jnp.abs(bd.mass[bi] * appr[bi]), 0.0)
        if scene.impact_push == "off":
            impact = jnp.zeros_like(impact)
        force = jnp.where(ok, bd.mass[bi] * scene.gravity + impact, 0.0)
        pts, nrm = p_all[:k], n_all[:k]
        cpt, cn, chit = p_all[k:], n_all[k:], hit_all[k:]
    # The click pushes at offset CLICK_OFFSET, not force_offset (the water step adds the
    # latter along the normal).
    cpt = cpt - (prm.force_offset - CLICK_OFFSET) * cn
    cf = jnp.where(chit, water_click, 0.0)
    return _pushes(
        jnp.concatenate([pts, cpt], 0),
        jnp.concatenate([nrm, cn], 0),
        jnp.concatenate([force, cf], 0),
    )


def _push_point(scene, rays):
    """Where a ray's push goes: the hit point on the mesh without the wave height (Eq. 1 acts
    on the mesh's vertices), with the push normal of ``scene.push_normal``."""
    hw = rays.values[:, 0]
    p = rays.point - jnp.stack([jnp.zeros_like(hw), hw, jnp.zeros_like(hw)], -1)
    n = rays.normal
    if scene.push_normal == "interpolated":
        n = rays.values[:, 1:4]
        n = jnp.where(rays.hit[:, None], n / _b.safe_norm(n), rays.normal)
    return p, n, rays.hit


def _pushes(points, normals, forces) -> Pushes:
    # Built without the constructor's checks (the values are traced).
    out = object.__new__(Pushes)
    object.__setattr__(out, "points", points)
    object.__setattr__(out, "normals", normals)
    object.__setattr__(out, "forces", forces)
    return out


# ----------------------------------------------------------------------------- 6. leaving


def leave_pool(scene, bs: BodyState) -> BodyState:
    """A body outside the grid's x/z bounds and below the floor's top is deactivated (frozen,
    no contacts, no pushes); `scene.drop` re-uses its slot."""
    x0, x1, z0, z1 = scene.bounds
    x = bs.position
    outside = (x[:, 0] < x0) | (x[:, 0] > x1) | (x[:, 2] < z0) | (x[:, 2] > z1)
    act = bs.active & ~(bs.active & outside & (x[:, 1] < scene.floor_y))
    keep = act[:, None].astype(x.dtype)
    return BodyState(
        position=x,
        orientation=bs.orientation,
        velocity=bs.velocity * keep,
        angular_velocity=bs.angular_velocity * keep,
        active=act,
        touched=bs.touched & act,
        in_contact=bs.in_contact & act,
    )


def _replace(bs: BodyState, **kw) -> BodyState:
    d = {k: getattr(bs, k) for k in BodyState.__dataclass_fields__}
    d.update(kw)
    return BodyState(**d)
