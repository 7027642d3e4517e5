"""The paper's scene: water + rigid bodies + waves + player controls; `simulate` and `advance`.

Physics module (no rendering imports), owned by the bodies/scene work (issue 3). One scene
step (50 Hz by default) does, in order:

1. the player's horizontal velocity is driven towards ``move * 10`` (the paper's
   CharacterControl: a velocity change clamped to 10 per step); a click either presses the
   body under it downward or pushes the water at the clicked surface point (offset 0.1, as
   the paper's MeshDeformerInput);
2. ``substeps`` rigid-body substeps against the deformed mesh collider of this step
   (rest + displacement + waves at the substep's time; `jaxwater.bodies`), each other, and the
   pool floor;
3. the bodies push the water (Eq. 2), by ``push_mode``:
   ``"paper"``: the paper's project: from the first contact on, every step, a ray straight
   down from the body centre (three rays at x and x +- (scale - 1) for scale >= 2); the push
   is at hit point + hit normal * force_offset with F_w = m g, plus |m (n . v_rel)| once on
   the step a new contact begins. The player always pushes (its CharacterControl does).
   ``"contact"``: every contact sphere pushes at its contact point along the contact normal
   with the contact force it actually received (normal impulse / dt): action = reaction.
   With ``buoyancy=True`` the pushes are the buoyant reactions instead (see below);
4. one water step (DESIGN.md's rule, `jaxwater.step`'s kernel) with those pushes.

The paper's future work, both ways: ``sink=True`` lets a body whose weight m g exceeds the
spring F_s fall through the surface (no collider, no push) and sink with drag to the floor;
``buoyancy=True`` replaces the solid water by Archimedes: each contact sphere feels
water_density * g * (its submerged volume under the deformed surface) upward, with drag, and
the water feels the same force back.

Leaving the pool: outside the pool's x/z bounds there is no water and no floor; a body that
leaves falls under gravity, and once its centre is below the floor level it is deactivated
(``active`` False: frozen, no contacts, no pushes). Re-use its slot with `drop`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float

from . import _native
from . import bodies as _b
from ._mesh import Mesh, float_dtype, grid_mesh
from ._water import (
    Pushes,
    WaterParams,
    WaterState,
    _checked,
    _from_rows,
    _rest_rows,
    _step_rows,
    _to_rows,
)
from ._waves import Waves, wave_height
from .bodies import Bodies, Body, BodyState

__all__ = [
    "PUSH_MODES",
    "Controls",
    "Scene",
    "SceneState",
    "advance",
    "body_arrays",
    "drop",
    "paper_pool",
    "reset",
    "simulate",
    "water_vertices",
]

PUSH_MODES = ("paper", "contact")
PLAYER_SPEED = 10.0  # the paper's CharacterControl.speed (world units per second)
MAX_VELOCITY_CHANGE = 10.0  # CharacterControl.maxVelocityChange, per step and component
CLICK_OFFSET = 0.1  # MeshDeformerInput.forceOffset
PLAYER_HOVER = 0.15  # the player counts as on the water this close above it (units)
PLAYER_CLIMB = 0.5  # fastest rise of the player over the surface under it (units / s)
BOUNCE_THRESHOLD = 1.0  # approach speeds below this do not bounce (world units per second)
_BETA, _SLOP = 0.4, 0.002  # penetration correction per substep, and the allowed overlap


class SceneState(eqx.Module):
    """What evolves: the water, the bodies and the time.

    Attributes:
        water: `WaterState` (displacement, velocity (V, 3)).
        bodies: `BodyState` (position (N, 3), orientation (N, 4) wxyz, velocity (N, 3),
            angular_velocity (N, 3), active (N,), touched (N,), in_contact (N,)).
        t: time in seconds (scalar).
    """

    water: WaterState
    bodies: BodyState
    t: Float[Array, ""]


class Controls(eqx.Module):
    """Per-step inputs: the player's direction and the click pushes.

    Attributes:
        move: (T, 2) direction in (x, z), length <= 1 (unit or zero from keys); the player's
            target speed is PLAYER_SPEED * move.
        click_points: (T, 3) world points clicked (only x and z are used: the point is
            re-cast straight down on the water or the body under it).
        click_forces: (T,) force of the click (newtons); 0 = no click.
    """

    move: Float[Array, "T 2"]
    click_points: Float[Array, "T 3"]
    click_forces: Float[Array, " T"]

    def __init__(self, move, click_points=None, click_forces=None):
        ft = float_dtype()
        move = jnp.asarray(move, dtype=ft)
        if move.ndim != 2 or move.shape[1] != 2:
            raise ValueError(f"Controls.move must be (T, 2) directions in (x, z); got {move.shape}")
        n = move.shape[0]
        cp = jnp.zeros((n, 3), ft) if click_points is None else jnp.asarray(click_points, ft)
        cf = jnp.zeros((n,), ft) if click_forces is None else jnp.asarray(click_forces, ft)
        if cp.shape != (n, 3):
            raise ValueError(f"Controls.click_points must be ({n}, 3) like move; got {cp.shape}")
        if cf.shape != (n,):
            raise ValueError(f"Controls.click_forces must be ({n},) like move; got {cf.shape}")
        for name, a in (("move", move), ("click_points", cp), ("click_forces", cf)):
            if not isinstance(a, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(a))):
                raise ValueError(f"Controls.{name} must be finite")
        if not isinstance(move, jax.core.Tracer) and n:
            longest = float(jnp.max(jnp.linalg.norm(move, axis=-1)))
            if longest > 1.0 + 1e-5:
                raise ValueError(f"Controls.move must have length <= 1 per step; got {longest:.4g}")
        self.move, self.click_points, self.click_forces = move, cp, cf

    @property
    def n_steps(self) -> int:
        return int(self.move.shape[0])

    @classmethod
    def idle(cls, n: int) -> Controls:
        """n steps of no input."""
        n = _check_steps("n", n)
        return cls(np.zeros((n, 2)))

    @classmethod
    def from_keys(cls, keys: Sequence[str]) -> Controls:
        """One step per string of held keys: w/s = +z/-z, d/a = +x/-x (diagonals normalised).

        Arrow names ("up", "down", "left", "right") may be given separated by '+'.
        """
        out = np.zeros((len(keys), 2))
        for i, k in enumerate(keys):
            if not isinstance(k, str):
                raise TypeError(f"keys[{i}] must be a string of held keys; got {k!r}")
            names = k.split("+") if "+" in k or k in ("up", "down", "left", "right") else list(k)
            d = np.zeros(2)
            for name in names:
                step = {
                    "w": (0, 1),
                    "up": (0, 1),
                    "s": (0, -1),
                    "down": (0, -1),
                    "d": (1, 0),
                    "right": (1, 0),
                    "a": (-1, 0),
                    "left": (-1, 0),
                }.get(name.lower())
                if step is None:
                    raise ValueError(f"keys[{i}]: unknown key {name!r}; use w a s d or arrows")
                d += step
            nd = np.linalg.norm(d)
            out[i] = d / nd if nd > 0 else d
        return cls(out)

    @classmethod
    def segments(cls, parts: Sequence[tuple[Sequence[float], float]], dt: float = 0.02):
        """Concatenated constant moves: [((dx, dz), seconds), ...] at step dt; a direction's
        length (<= 1) scales the player's speed (10 at length 1)."""
        rows = []
        for i, (d, secs) in enumerate(parts):
            d = np.asarray(d, dtype=float)
            if d.shape != (2,):
                raise ValueError(f"segments[{i}]: direction must be (dx, dz); got {d.shape}")
            n = int(round(float(secs) / dt))
            if n < 0 or not math.isfinite(float(secs)):
                raise ValueError(f"segments[{i}]: seconds must be finite and >= 0; got {secs}")
            if np.linalg.norm(d) > 1.0 + 1e-9:
                raise ValueError(
                    f"segments[{i}]: direction must have length <= 1; got {d.tolist()}"
                )
            rows.append(np.tile(d, (n, 1)))
        return cls(np.concatenate(rows, axis=0) if rows else np.zeros((0, 2)))

    def with_click(self, step: int, point, force: float, n: int = 1) -> Controls:
        """A copy with a click of ``force`` at ``point`` (3,) held for n steps from ``step``."""
        cp = np.array(self.click_points)
        cf = np.array(self.click_forces)
        cp[step : step + n] = np.asarray(point, dtype=float)
        cf[step : step + n] = float(force)
        return Controls(self.move, cp, cf)


def _check_steps(name, n, minimum: int = 0) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}; got {n!r}")
    return int(n)


class Scene(eqx.Module):
    """Water + bodies + waves: everything constant during a run (a pytree; jit/grad work).

    Build with ``Scene(bodies, ...)`` or `paper_pool`. Differentiate with respect to the
    water by replacing ``params`` (``scene.replace(params=...)``).

    Attributes:
        mesh: the water grid. params: `WaterParams`. waves: `Waves` (collider and shader).
        bodies: `Bodies` constants. initial: the `BodyState` a reset returns to.
        gravity: g (world units / s^2). water_density: for buoyancy (kg / unit^3).
        linear_drag, angular_drag: per second, applied while a body touches the water.
        water_drag: per second, on submerged bodies (times the submerged fraction with
            buoyancy; on bodies sinking under the sink rule).
        push_mode: "paper" or "contact" (static). player: index of the player or -1 (static).
        bounds: (x_min, x_max, z_min, z_max) of the pool (static). floor_y: the pool floor.
        substeps, iterations: rigid-body substeps per water step and impulse iterations.
            The default 2 substeps is needed: with 1 (about 2x faster) a resting body drifts
            6 mm sideways, the player at speed 10 overlaps the body it pushes by 0.17 and
            the spring-40/spring-20 sag ratio moves from 0.50 to 0.57 (tests/test_bodies.py,
            tests/test_experiments.py).
        sink, buoyancy: the paper's future-work rules (static switches).
    """

    mesh: Mesh
    params: WaterParams
    waves: Waves
    bodies: Bodies
    initial: BodyState
    gravity: Float[Array, ""]
    water_density: Float[Array, ""]
    linear_drag: Float[Array, ""]
    angular_drag: Float[Array, ""]
    water_drag: Float[Array, ""]
    push_mode: str = eqx.field(static=True)
    player: int = eqx.field(static=True)
    bounds: tuple[float, float, float, float] = eqx.field(static=True)
    floor_y: float = eqx.field(static=True)
    substeps: int = eqx.field(static=True)
    iterations: int = eqx.field(static=True)
    sink: bool = eqx.field(static=True)
    buoyancy: bool = eqx.field(static=True)
    pairs: tuple[tuple[int, int], ...] = eqx.field(static=True)

    def __init__(
        self,
        bodies: Sequence[Body],
        mesh: Mesh | None = None,
        params: WaterParams | None = None,
        waves: Waves | None = None,
        *,
        push_mode: str = "paper",
        player: int | None = 0,
        gravity: float = 9.81,
        floor_y: float = -3.0,
        substeps: int = 2,
        iterations: int = 4,
        sink: bool = False,
        buoyancy: bool = False,
        water_density: float = 1.0,
        linear_drag: float = 1.0,
        angular_drag: float = 1.0,
        water_drag: float = 4.0,
    ):
        if push_mode not in PUSH_MODES:
            raise ValueError(f"push_mode must be one of {PUSH_MODES}; got {push_mode!r}")
        mesh = grid_mesh((15.0, 20.0), 0.5) if mesh is None else mesh
        if not isinstance(mesh, Mesh):
            raise TypeError(f"mesh must be a jaxwater Mesh; got {type(mesh).__name__}")
        params = WaterParams() if params is None else params
        if not isinstance(params, WaterParams):
            raise TypeError(f"params must be WaterParams; got {type(params).__name__}")
        waves = Waves.none() if waves is None else waves
        if not isinstance(waves, Waves):
            raise TypeError(f"waves must be jaxwater Waves; got {type(waves).__name__}")
        specs = list(bodies)
        for name, val in (("gravity", gravity), ("water_density", water_density)):
            v = float(val)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0; got {val!r}")
        for name, val in (
            ("linear_drag", linear_drag),
            ("angular_drag", angular_drag),
            ("water_drag", water_drag),
        ):
            v = float(val)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0 (per second); got {val!r}")
        floor_y = float(floor_y)
        if not (math.isfinite(floor_y) and floor_y < 0):
            raise ValueError(f"floor_y must be finite and < 0 (below the water); got {floor_y}")
        self.substeps = _check_steps("substeps", substeps, 1)
        self.iterations = _check_steps("iterations", iterations, 1)
        x0, x1, z0, z1 = mesh.bounds
        for i, b in enumerate(specs):
            if not isinstance(b, Body):
                raise TypeError(f"bodies[{i}] must be a jaxwater.bodies.Body; got {b!r}")
            if not b.active:
                continue
            x, y, z = b.position
            if not (x0 <= x <= x1 and z0 <= z <= z1):
                raise ValueError(
                    f"bodies[{i}] starts outside the pool: position {b.position} is not within "
                    f"x in [{x0}, {x1}], z in [{z0}, {z1}]"
                )
            if y - b.bounding_radius() < floor_y:
                raise ValueError(
                    f"bodies[{i}] starts below the floor: its lowest point y = "
                    f"{y - b.bounding_radius():.4g} is under floor_y = {floor_y}"
                )
        if player is None:
            player = -1
        player = int(player)
        if player != -1 and not (0 <= player < len(specs)):
            raise ValueError(
                f"player must be a body index in [0, {len(specs)}) or None; got {player}"
            )
        self.mesh, self.params, self.waves = mesh, params, waves
        self.bodies, self.initial = _b.make_bodies(specs)
        ft = float_dtype()
        self.gravity = jnp.asarray(gravity, ft)
        self.water_density = jnp.asarray(water_density, ft)
        self.linear_drag = jnp.asarray(linear_drag, ft)
        self.angular_drag = jnp.asarray(angular_drag, ft)
        self.water_drag = jnp.asarray(water_drag, ft)
        self.push_mode, self.player = push_mode, player
        self.bounds = (x0, x1, z0, z1)
        self.floor_y = floor_y
        self.sink, self.buoyancy = bool(sink), bool(buoyancy)
        slots = self.bodies.sphere_slots
        # Flat contact-sphere index pairs on different bodies (for sphere-sphere tests).
        self.pairs = tuple(
            (s, u)
            for s in range(len(slots))
            for u in range(len(slots))
            if slots[s][0] < slots[u][0]
        )

    @property
    def n_bodies(self) -> int:
        return self.bodies.n

    def replace(self, **changes) -> Scene:
        """A copy with array fields replaced (params, waves, gravity, drags, initial)."""
        out = self
        for name, value in changes.items():
            if name not in (
                "water_drag",
                "params",
                "waves",
                "gravity",
                "water_density",
                "linear_drag",
                "angular_drag",
                "initial",
            ):
                raise ValueError(f"Scene.replace cannot change {name!r}; build a new Scene")
            out = eqx.tree_at(lambda s, n=name: getattr(s, n), out, value)
        return out

    def initial_state(self) -> SceneState:
        """Water at rest, bodies where they were built, t = 0."""
        return SceneState(
            water=WaterState.rest(self.mesh), bodies=self.initial, t=jnp.zeros((), float_dtype())
        )


def reset(scene: Scene) -> SceneState:
    """The scene's initial state (the same as ``scene.initial_state()``)."""
    return scene.initial_state()


def drop(scene: Scene, state: SceneState, index: int, position, velocity=(0.0, 0.0, 0.0)):
    """Put body slot ``index`` into the world at ``position`` (3,) (activates it, no recompile).

    The slot keeps the shape and mass it was built with; orientation is reset.
    """
    n = scene.n_bodies
    if isinstance(index, bool) or not isinstance(index, int | np.integer) or not 0 <= index < n:
        raise ValueError(f"index must be a body slot in [0, {n}); got {index!r}")
    pos = np.asarray(_b._vec("position", position, 3))
    vel = np.asarray(_b._vec("velocity", velocity, 3))
    x0, x1, z0, z1 = scene.bounds
    if not (x0 <= pos[0] <= x1 and z0 <= pos[2] <= z1):
        raise ValueError(
            f"position {pos.tolist()} is outside the pool x in [{x0}, {x1}], z in [{z0}, {z1}]"
        )
    if pos[1] - float(scene.bodies.bounding_radius[index]) < scene.floor_y:
        raise ValueError(f"position {pos.tolist()} puts the body below floor_y = {scene.floor_y}")
    b = state.bodies
    ft = b.position.dtype
    nb = BodyState(
        position=b.position.at[index].set(jnp.asarray(pos, ft)),
        orientation=b.orientation.at[index].set(jnp.asarray([1.0, 0, 0, 0], ft)),
        velocity=b.velocity.at[index].set(jnp.asarray(vel, ft)),
        angular_velocity=b.angular_velocity.at[index].set(0.0),
        active=b.active.at[index].set(True),
        touched=b.touched.at[index].set(False),
        in_contact=b.in_contact.at[index].set(False),
    )
    return SceneState(water=state.water, bodies=nb, t=state.t)


def paper_pool(
    spring: float = 20.0,
    damping: float = 5.0,
    *,
    body: str | None = "small",
    waves: bool | Waves = True,
    push_mode: str = "paper",
    extra: Sequence[Body] = (),
    player_position=(0.0, 0.5, -6.0),
    body_position=None,
    **scene_kw,
) -> Scene:
    """The paper's pool: a 15 x 20 grid at 0.5 (31 x 41 vertices), a purple player sphere
    (m = 2, radius 0.5) driven at speed 10, and a pink body; waves sin(x + z + t) * 0.34.

    Args:
        spring, damping: the water's F_s and damping (force_offset 1.0, dt 0.02).
        body: "small" (sphere m = 1, radius 0.5), "large" (capsule m = 2 at Unity scale 3:
            radius 1.5, half-length 1.5, along x), "both" (small at x = -3, large at x = +3)
            or None.
        waves: True for the paper's waves, False for none, or a `Waves`.
        push_mode: "paper" or "contact".
        extra: more `Body` specs appended after the paper's ones.
        player_position, body_position: (3,) starting centres (the body's y is lifted to rest
            on the wave crest at t = 0 when waves are on).
        **scene_kw: passed to `Scene` (substeps, sink, buoyancy, floor_y, ...).
    """
    mesh = grid_mesh((15.0, 20.0), 0.5)
    params = WaterParams(spring=spring, damping=damping, force_offset=1.0, dt=0.02)
    if waves is True:
        wv = Waves.paper()
    elif waves is False or waves is None:
        wv = Waves.none()
    elif isinstance(waves, Waves):
        wv = waves
    else:
        raise TypeError(f"waves must be True, False or a Waves; got {waves!r}")

    def lift(x, y, z, r):
        h = float(wave_height(wv, x, z, 0.0)) if wv.n_waves else 0.0
        return (x, max(y, h + r + 0.02), z)

    px, py, pz = player_position
    specs = [_b.sphere(2.0, 0.5, lift(px, py, pz, 0.5), color=_b.PURPLE)]
    smalls, larges = [], []
    if body in ("small", "both"):
        x, y, z = body_position or ((-3.0 if body == "both" else 0.0), 0.5, -3.0)
        smalls.append(_b.sphere(1.0, 0.5, lift(x, y, z, 0.5)))
    if body in ("large", "both"):
        x, y, z = body_position or ((3.0 if body == "both" else 0.0), 1.5, -2.0)
        larges.append(_b.capsule(2.0, 1.5, 1.5, lift(x, y, z, 1.5)))
    if body not in ("small", "large", "both", None):
        raise ValueError(f"body must be 'small', 'large', 'both' or None; got {body!r}")
    specs += smalls + larges + list(extra)
    return Scene(specs, mesh, params, wv, push_mode=push_mode, player=0, **scene_kw)


# ----------------------------------------------------------------------------- the step


def _pair_arrays(scene: Scene):
    """Flat contact-sphere index pairs (ia, ib) of spheres on different bodies, or None."""
    if not scene.pairs:
        return None
    a = np.array(scene.pairs, dtype=np.int32)
    return a[:, 0], a[:, 1]


def _slot_arrays(bd: Bodies):
    """Static (NumPy) body index and slot of every contact sphere, (M,) each."""
    sl = np.array(bd.sphere_slots, dtype=np.int32).reshape(-1, 2)
    return sl[:, 0], sl[:, 1]


def _membership(idx, n: int) -> np.ndarray:
    """Static (n, len(idx)) bool: entry k belongs to body i (idx[k] == i)."""
    return np.asarray(idx)[None, :] == np.arange(n)[:, None]


def _substep(scene: Scene, pos_rows, vel_rows, ts, h, bs, ext, sinking):
    """One rigid-body substep of h seconds against this step's collider.

    Works on the M real contact spheres (``bodies.sphere_slots``), flat. Returns the new
    (x, q, v, w) and, per sphere (M,): the normal impulse it received from the water, its
    contact point and normal on the mesh without waves (M, 3), whether it touches the water,
    its approach speed there, and its submerged volume; plus per body (N,) whether it touched.
    """
    bd = scene.bodies
    x, q, v, w, act = bs
    ft = x.dtype
    n_b = bd.n
    bi, ki = _slot_arrays(bd)
    actf = act.astype(ft)
    inv_m = actf / bd.mass
    inv_i = _b.world_inverse_inertia(bd, q) * actf[:, None, None]
    g = jnp.stack([jnp.zeros((), ft), -scene.gravity, jnp.zeros((), ft)])
    v = v + (g[None] + ext * inv_m[:, None]) * h * actf[:, None]

    c = x[bi] + _b.quat_rotate(q[bi], bd.sphere_offset[bi, ki])  # (M, 3)
    r = bd.sphere_radius[bi, ki]
    mc = _b.sphere_mesh_contact(scene.mesh, pos_rows, vel_rows, scene.waves, ts, c, r)
    pen, n, pt, vs = mc["pen"], mc["normal"], mc["point"], mc["velocity"]
    inside = mc["inside"]
    real = act[bi] & inside
    water_solid = real & ~sinking[bi]
    if scene.buoyancy:
        water_solid = jnp.zeros_like(water_solid)
    # The pool floor (a rigid plane) for bodies that do not rest on the water.
    use_f = real & ~water_solid
    pen_c = jnp.where(use_f, scene.floor_y + r - c[:, 1], pen)
    up = jnp.zeros_like(n).at[:, 1].set(1.0)
    n_c = jnp.where(use_f[:, None], up, n)
    pt_c = jnp.where(use_f[:, None], c.at[:, 1].set(scene.floor_y), pt)
    vs_c = jnp.where(use_f[:, None], 0.0, vs)
    on = (water_solid | use_f) & (pen_c > 0)
    water_on = on & water_solid

    # Static membership (N, M) of contact spheres in bodies: per-body reductions are
    # masked reductions (fused) instead of scatters (one kernel each on XLA CPU).
    own = _membership(bi, n_b)

    def per_body_any(mask):
        return jnp.any(own & mask[None], -1)

    vsub = jnp.zeros_like(r)
    wet = per_body_any(water_on).astype(ft)
    if scene.buoyancy:
        # Archimedes per contact sphere: its volume share as an equal-volume sphere, cut by
        # the local surface plane (the sphere cap under it).
        req = jnp.cbrt(3.0 * bd.sphere_volume[bi, ki] * bd.volume[bi] / (4.0 * math.pi))
        dist = r - pen  # signed distance centre -> water surface
        hs = jnp.clip(req - dist, 0.0, 2.0 * req)
        vsub = jnp.where(real, math.pi * hs * hs * (3.0 * req - hs) / 3.0, 0.0)
        fb = scene.water_density * scene.gravity * vsub
        fvec = jnp.zeros_like(c).at[:, 1].set(fb)
        force = jnp.zeros_like(x).at[bi].add(fvec)
        torque = jnp.zeros_like(x).at[bi].add(jnp.cross(c - x[bi], fvec))
        v = v + force * inv_m[:, None] * h
        w = w + _b.matvec(inv_i, torque) * h
        wet = jnp.clip(jnp.zeros((n_b,), ft).at[bi].add(vsub) / bd.volume, 0.0, 1.0)
    drag = scene.linear_drag * wet
    if scene.buoyancy:
        drag = scene.water_drag * wet  # wet = the submerged fraction
    if scene.sink:
        # A sinking body feels water drag while its centre is under the surface.
        under = per_body_any((pen > r) & real)
        drag = jnp.maximum(drag, jnp.where(sinking & under, scene.water_drag, 0.0))
    v = v / (1.0 + drag * h)[:, None]
    w = w / (1.0 + scene.angular_drag * h * wet)[:, None]

    lever = pt_c - x[bi]
    vn0 = jnp.sum((v[bi] + jnp.cross(w[bi], lever) - vs_c) * n_c, -1)
    target = jnp.where(vn0 < -BOUNCE_THRESHOLD, -bd.restitution[bi] * vn0, 0.0)
    m = bi.shape[0]
    con = {
        "a": bi,
        "b": np.full((m,), n_b, np.int32),
        "ra": lever,
        "rb": jnp.zeros((m, 3), ft),
        "n": n_c,
        "vs": vs_c,
        "target": target,
        "on": on,
        "mu": bd.friction[bi],
    }
    pa = _pair_arrays(scene)
    if pa is not None:
        # Body pairs: sphere-sphere tests between their contact spheres (flat indices).
        ia_s, ib_s = pa
        ia, ib = bi[ia_s], bi[ib_s]
        ca, cb = c[ia_s], c[ib_s]
        d = ca - cb
        dist = jnp.sqrt(jnp.maximum(jnp.sum(d * d, -1), 1e-18))
        pn = d / dist[:, None]
        ppen = r[ia_s] + r[ib_s] - dist
        pon = act[ia] & act[ib] & (ppen > 0)
        ppt = cb + pn * (r[ib_s] - 0.5 * ppen)[:, None]
        pra, prb = ppt - x[ia], ppt - x[ib]
        vr = (v[ia] + jnp.cross(w[ia], pra)) - (v[ib] + jnp.cross(w[ib], prb))
        pvn = jnp.sum(vr * pn, -1)
        pe = 0.5 * (bd.restitution[ia] + bd.restitution[ib])
        extra = {
            "a": ia,
            "b": ib,
            "ra": pra,
            "rb": prb,
            "n": pn,
            "vs": jnp.zeros_like(pn),
            "target": jnp.where(pvn < -BOUNCE_THRESHOLD, -pe * pvn, 0.0),
            "on": pon,
            "mu": 0.5 * (bd.friction[ia] + bd.friction[ib]),
        }
        cat = {"a": np.concatenate, "b": np.concatenate}  # static indices stay NumPy
        con = {k: cat.get(k, jnp.concatenate)([con[k], extra[k]], 0) for k in con}
    v, w, lam = _b.solve_velocities(v, w, inv_m, inv_i, con, scene.iterations)
    lam = lam[:m]
    if scene.player >= 0:
        # The driven player glides over the water instead of being launched off the rim of
        # its own bowl at speed 10 (or over a body it pushes): while it is on the water (within
        # PLAYER_HOVER of the surface) it may rise no faster than
        # the surface under it (+ PLAYER_CLIMB); the position correction lifts it instead.
        pl = scene.player
        mine = water_solid & (pen > -PLAYER_HOVER) & (bi == pl)
        rise = jnp.max(jnp.where(mine, vs_c[:, 1], -jnp.inf))
        cap = jnp.where(jnp.any(mine), jnp.maximum(rise, 0.0) + PLAYER_CLIMB, jnp.inf)
        v = v.at[pl, 1].set(jnp.minimum(v[pl, 1], cap))
    v = v * actf[:, None]
    w = w * actf[:, None]
    x = x + v * h
    q = _b.quat_integrate(q, w, h)
    # Position-only correction of the deepest contact of each body (no velocity is added,
    # so a resting body neither jitters nor sinks).
    depth = jnp.where(on, jnp.maximum(pen_c - _SLOP, 0.0), 0.0)
    dmax = jnp.max(jnp.where(own, depth[None], 0.0), -1)
    is_max = (depth >= dmax[bi]) & (depth > 0)
    wsum = jnp.sum(jnp.where(own & is_max[None], 1.0, 0.0), -1)
    nsel = jnp.where(is_max[:, None], n_c, 0.0)
    nsum = jnp.sum(jnp.where(own[None], nsel.T[:, None, :], 0.0), -1).T
    x = x + _BETA * dmax[:, None] * nsum / jnp.maximum(wsum, 1.0)[:, None]
    if pa is not None:
        pmask = _membership(ia, n_b) | _membership(ib, n_b)
        cnt = jnp.sum(jnp.where(pmask & pon[None], 1.0, 0.0), -1)
        split = 1.0 / jnp.maximum(jnp.maximum(cnt[ia], cnt[ib]), 1.0)
        corr = jnp.where(pon, jnp.maximum(ppen - _SLOP, 0.0), 0.0) * split * _BETA
        tot = jnp.maximum(inv_m[ia] + inv_m[ib], 1e-12)
        da = (corr * inv_m[ia] / tot)[:, None] * pn
        db = (corr * inv_m[ib] / tot)[:, None] * pn
        x = x.at[ia].add(da).at[ib].add(-db)
    touched = per_body_any(water_on | (vsub > 0))
    lam_w = jnp.where(water_on, lam, 0.0)
    approach = jnp.where(water_on, vn0, 0.0)
    return (x, q, v, w), lam_w, mc["mesh_point"], mc["mesh_normal"], touched, approach, vsub


def _step(scene: Scene, rest, carry, ctrl):
    """One scene step (see the module docstring). carry = (water rows, BodyState, t).

    The whole step runs as one native call where `jaxwater._native` serves the scene (the
    same rule, with `_step_reference` as its derivative), else as `_step_reference`."""
    rows, bs, t = carry
    if _native.supported(scene):
        rows, nbs, _, _, frc = _native.scene_step(_step_reference, scene, rest, rows, bs, t, ctrl)
    else:
        rows, nbs, _, _, frc = _step_reference(scene, rest, rows, bs, t, ctrl)
    return (rows, nbs, t + scene.params.dt), frc


def _steps_reference(scene: Scene, rest, carry, ctrls):
    """len(ctrls[0]) scene steps in JAX: a scan of `_step_reference`."""

    def body(carry, ctrl):
        rows, bs, t = carry
        rows, nbs, _, _, _ = _step_reference(scene, rest, rows, bs, t, ctrl)
        return (rows, nbs, t + scene.params.dt), None

    return lax.scan(body, carry, ctrls)[0]


def _records_reference(scene: Scene, rest, carry, ctrls, every, rec_rows):
    """What `jaxwater._native.scene_records` computes, in JAX (its derivative): the carry
    after every `every` steps, stacked (the rows only if rec_rows, else once at the end)."""
    n_rec = ctrls[0].shape[0] // every
    xs = jax.tree_util.tree_map(lambda a: a.reshape((n_rec, every) + a.shape[1:]), ctrls)

    def body(carry, ctrl):
        carry = _steps_reference(scene, rest, carry, ctrl)
        return carry, (carry if rec_rows else carry[1:])

    final, stacked = lax.scan(body, carry, xs)
    if rec_rows:
        return stacked
    return tuple(r[None] for r in final[0]), stacked[0], stacked[1]


# A native call keeps at most this many bytes of records; longer runs take several calls.
_RECORD_BYTES = 16 << 20


def _step_reference(scene: Scene, rest, rows, bs: BodyState, t, ctrl):
    """One scene step in JAX: the bodies (`_bodies_phase`), then the water step with their
    pushes (jaxwater.step's rule, the same kernel, on (V,) rows). Returns (new rows, new
    `BodyState`, push points, push normals, push forces)."""
    nbs, pts, nrm, frc = _bodies_phase(scene, rest, rows, bs, t, ctrl)
    rows = _step_rows(scene.params, rest, rows, Pushes(pts, nrm, frc))
    return rows, nbs, pts, nrm, frc


def _bodies_phase(scene: Scene, rest, rows, bs: BodyState, t, ctrl):
    """Steps 1-3 of the module docstring and leaving the pool: everything of a scene step but
    the water step. Returns the new `BodyState` and the pushes on the water (points (K, 3),
    normals (K, 3), forces (K,); the click is the last one)."""
    move, cpoint, cforce = ctrl
    prm = scene.params
    bd = scene.bodies
    dt = prm.dt
    ft = rest[0].dtype
    ux, uy, uz, wvx, wvy, wvz = rows
    pos_rows = (rest[0] + ux, rest[1] + uy, rest[2] + uz)
    vel_rows = (wvx, wvy, wvz)
    x, q, v, w, act = bs.position, bs.orientation, bs.velocity, bs.angular_velocity, bs.active

    if scene.player >= 0:
        pl = scene.player
        target = move * PLAYER_SPEED
        cur = v[pl, jnp.array([0, 2])]
        dv = jnp.clip(target - cur, -MAX_VELOCITY_CHANGE, MAX_VELOCITY_CHANGE) * act[pl]
        v = v.at[pl, 0].add(dv[0]).at[pl, 2].add(dv[1])

    # A click goes to the topmost active body whose footprint holds the click, else to water.
    horiz = _b.safe_norm(jnp.stack([x[:, 0] - cpoint[0], x[:, 2] - cpoint[2]], -1))[:, 0]
    under = act & (horiz <= bd.bounding_radius) & (cforce != 0)
    top = jnp.where(under, x[:, 1] + bd.bounding_radius, -jnp.inf)
    hit = jnp.argmax(top)
    any_hit = jnp.any(under)
    ext = jnp.zeros_like(x).at[hit, 1].add(jnp.where(any_hit, -cforce, 0.0))
    water_click = jnp.where(any_hit, 0.0, cforce)

    sinking = jnp.zeros((bd.n,), bool)
    if scene.sink:
        sinking = (bd.mass * scene.gravity > prm.spring) & act
        if scene.player >= 0:
            sinking = sinking.at[scene.player].set(False)

    s_n = scene.substeps
    h = dt / s_n
    m_s = len(bd.sphere_slots)

    def one_substep(carry, s):
        (x, q, v, w), lam_sum, vsub_sum, touched_now, approach, seen, _, _ = carry
        (x, q, v, w), lam, mpt, mn, tch, appr, vsub = _substep(
            scene, pos_rows, vel_rows, t + s * h, h, (x, q, v, w, act), ext, sinking
        )
        # The approach speed of a new contact is the one of its first substep.
        approach = jnp.where(seen, approach, appr)
        seen = seen | (appr != 0)
        return (
            (x, q, v, w),
            lam_sum + lam,
            vsub_sum + vsub,
            touched_now | tch,
            approach,
            seen,
            mpt,
            mn,
        ), None

    zm = jnp.zeros((m_s,), ft)
    init = (
        (x, q, v, w),
        zm,
        zm,
        jnp.zeros((bd.n,), bool),
        zm,
        jnp.zeros((m_s,), bool),
        jnp.zeros((m_s, 3), ft),
        jnp.zeros((m_s, 3), ft),
    )
    if s_n == 1:  # no loop for one substep (a loop's overhead per step is measurable)
        carry, _ = one_substep(init, jnp.zeros((), ft))
    else:
        carry, _ = lax.scan(one_substep, init, jnp.arange(s_n, dtype=ft))
    (x, q, v, w), lam_sum, vsub_sum, touched_now, approach, _, mpt, mn = carry

    new_contact = touched_now & ~bs.in_contact
    touched = bs.touched | touched_now

    # ---- the bodies push the water (Eq. 2)
    # At their contacts (buoyancy, contact mode), or the paper's down-cast rays, whose
    # surface query also serves the click below.
    at_contacts = scene.buoyancy or scene.push_mode == "contact"
    if at_contacts:
        bi, _ = _slot_arrays(bd)
        pts, nrm = mpt, mn
        if scene.buoyancy:
            force = scene.water_density * scene.gravity * vsub_sum / s_n
        else:
            force = lam_sum / dt  # action = reaction: the impulse received, per second
        ok = act[bi]
    else:
        slots = bd.push_slots
        bi = jnp.asarray(np.array([s[0] for s in slots], dtype=np.int32))
        off = jnp.asarray(np.array([s[1] for s in slots]), ft)
        centre = jnp.asarray(np.array([s[1] == 0.0 for s in slots]))
        px = x[bi, 0] + off
        pz = x[bi, 2]
        # One query for the push rays and the click (the click uses only the mesh part,
        # which does not depend on the time).
        qa = _b.surface_query(
            scene.mesh,
            pos_rows,
            vel_rows,
            scene.waves,
            t + dt,
            jnp.concatenate([px, cpoint[None, 0]]),
            jnp.concatenate([pz, cpoint[None, 2]]),
        )
        sq = {k: a[:-1] for k, a in qa.items()}
        cq = {k: a[-1:] for k, a in qa.items()}
        pts = jnp.stack([px, sq["mesh_height"], pz], axis=-1)
        nrm = sq["mesh_normal"]
        pusher = touched[bi]
        if scene.player >= 0:
            pusher = pusher | (bi == scene.player)
        above = x[bi, 1] > sq["height"]
        ok = act[bi] & pusher & sq["inside"] & above & ~sinking[bi]
        # |m (n . v_rel)| of the new contact (its most negative approach speed), once.
        sb, _ = _slot_arrays(bd)
        appr_b = jnp.min(jnp.where(_membership(sb, bd.n), approach[None], 0.0), -1)
        impact = jnp.where(centre & new_contact[bi], jnp.abs(bd.mass[bi] * appr_b[bi]), 0.0)
        force = bd.mass[bi] * scene.gravity + impact
    force = jnp.where(ok, force, 0.0)
    # The click (MeshDeformerInput): the point re-cast on the water, pushed at offset 0.1.
    if at_contacts:
        cq = _b.surface_query(
            scene.mesh, pos_rows, vel_rows, scene.waves, t, cpoint[None, 0], cpoint[None, 2]
        )
    cpt = jnp.stack([cpoint[None, 0], cq["mesh_height"], cpoint[None, 2]], axis=-1)
    cpt = cpt - (prm.force_offset - CLICK_OFFSET) * cq["mesh_normal"]
    cf = jnp.where(cq["inside"], water_click, 0.0)
    all_pts = jnp.concatenate([pts, cpt], 0)
    all_n = jnp.concatenate([nrm, cq["mesh_normal"]], 0)
    all_f = jnp.concatenate([force, cf], 0)

    # ---- leaving the pool: off the grid and under the floor level -> deactivated.
    x0, x1, z0, z1 = scene.bounds
    outside = (x[:, 0] < x0) | (x[:, 0] > x1) | (x[:, 2] < z0) | (x[:, 2] > z1)
    gone = act & outside & (x[:, 1] < scene.floor_y)
    act = act & ~gone
    keep = act[:, None].astype(ft)
    nbs = BodyState(
        position=x,
        orientation=q,
        velocity=v * keep,
        angular_velocity=w * keep,
        active=act,
        touched=touched & act,
        in_contact=touched_now & act,
    )
    return nbs, all_pts, all_n, all_f


def _check_state(scene: Scene, state: SceneState) -> None:
    if not isinstance(state, SceneState):
        raise TypeError(f"state must be a SceneState; got {type(state).__name__}")
    n = scene.n_bodies
    v = scene.mesh.n_vertices
    for name, shp in (
        ("position", (n, 3)),
        ("orientation", (n, 4)),
        ("velocity", (n, 3)),
        ("angular_velocity", (n, 3)),
        ("active", (n,)),
    ):
        got = getattr(state.bodies, name).shape
        if got != shp:
            raise ValueError(f"state.bodies.{name} must be {shp} for this scene; got {got}")
    if state.water.displacement.shape != (v, 3):
        raise ValueError(
            f"state.water.displacement must be ({v}, 3) for this mesh; got "
            f"{state.water.displacement.shape}"
        )


def _to_scene_state(rows, bs, t) -> SceneState:
    return SceneState(water=_from_rows(rows), bodies=bs, t=t)


def _record(record, scene, rows, bs, t):
    if record is None:
        return None
    if record == "state":
        return _to_scene_state(rows, bs, t)
    if record == "bodies":
        return (bs, t)
    return record(scene, _to_scene_state(rows, bs, t))


def simulate(
    scene: Scene,
    controls: Controls,
    n_steps: int | None = None,
    state: SceneState | None = None,
    record_every: int = 1,
    *,
    record: str | Callable[[Scene, SceneState], Any] | None = "state",
) -> tuple[SceneState, Any]:
    """Run the scene for n_steps fixed steps, jit-compiled (grad w.r.t. the scene's
    WaterParams works).

    On the CPU the steps run natively, many to a call (`jaxwater._native`; without records
    all of them in one call), else as a `lax.scan` of the JAX step; both give the same
    states and derivatives.

    Args:
        scene: the `Scene`.
        controls: `Controls` with T = n_steps rows (one per step).
        n_steps: number of steps (defaults to the controls' length, which must match).
        state: starting `SceneState` (default: ``scene.initial_state()``).
        record_every: keep a record after every this many steps (n_steps a multiple of it).
        record: "state" (the `SceneState` with a leading axis), "bodies" ((BodyState, t)),
            None, or a function (scene, SceneState) -> pytree of JAX ops (pass the same
            function object between calls to reuse the compiled code; on the native path it
            is vmapped over the states one call returns).

    Returns:
        (final `SceneState`, records with a leading axis n_steps // record_every).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene; got {type(scene).__name__}")
    if not isinstance(controls, Controls):
        raise TypeError(f"controls must be Controls; got {type(controls).__name__}")
    if n_steps is None:
        n_steps = controls.n_steps
    n_steps = _check_steps("n_steps", n_steps)
    if controls.n_steps != n_steps:
        raise ValueError(
            f"controls have {controls.n_steps} steps but n_steps is {n_steps}; give one control "
            "row per step (Controls.idle(n), Controls.segments(...))"
        )
    every = _check_steps("record_every", record_every, 1)
    if n_steps % every:
        raise ValueError(f"n_steps ({n_steps}) must be a multiple of record_every ({every})")
    if isinstance(record, str) and record not in ("state", "bodies"):
        raise ValueError(f"record must be 'state', 'bodies', None or a function; got {record!r}")
    state = scene.initial_state() if state is None else state
    _check_state(scene, state)
    if record is None and n_steps > 0:  # nothing to keep between steps: one chunk of all
        every = n_steps
    return _simulate(scene, controls, state, n_steps, every, record)


@eqx.filter_jit
def _simulate(scene, controls, state, n_steps, every, record):
    scene = _checked_scene(scene)
    rest = _rest_rows(scene.mesh, state.water.displacement.dtype)
    n_out = n_steps // every
    ctrls = (controls.move, controls.click_points, controls.click_forces)
    carry0 = (_to_rows(state.water), state.bodies, state.t)
    if _native.supported(scene):
        carry, recs = _simulate_native(scene, rest, carry0, ctrls, n_out, every, record)
        return _to_scene_state(*carry), recs
    xs = jax.tree_util.tree_map(lambda a: a.reshape((n_out, every) + a.shape[1:]), ctrls)

    def outer(carry, ctrl):
        carry = _steps_reference(scene, rest, carry, ctrl)
        return carry, _record(record, scene, *carry)

    carry, recs = lax.scan(outer, carry0, xs, length=n_out)
    return _to_scene_state(*carry), recs


def _simulate_native(scene, rest, carry0, ctrls, n_out, every, record):
    """`_simulate`'s loop with native calls: each call runs the steps of many records and
    returns them stacked (XLA's loop around a call a step would cost ~14 us of a ~45 us
    step), and the records are taken from them. Calls keep up to _RECORD_BYTES of records;
    a last, shorter call takes what is left."""
    rec_rows = record is not None and record != "bodies"
    n_b = scene.bodies.n
    per = (6 * scene.mesh.n_vertices if rec_rows else 0) * rest[0].dtype.itemsize + 64 * n_b
    n_rec = 1 if record is None else max(1, min(n_out, _RECORD_BYTES // per))
    n_calls, tail = divmod(n_out, n_rec)
    reference = functools.partial(_records_reference, every=every, rec_rows=rec_rows)

    def call(carry, ctrl):
        rows_st, bs_st, t_st = _native.scene_records(
            reference, scene, rest, carry, ctrl, every, rec_rows
        )
        carry = (
            tuple(r[-1] for r in rows_st),
            jax.tree_util.tree_map(lambda a: a[-1], bs_st),
            t_st[-1],
        )
        if record is None:
            recs = None
        elif record == "bodies":
            recs = (bs_st, t_st)
        else:
            recs = jax.vmap(lambda rows, bs, t: _record(record, scene, rows, bs, t))(
                rows_st, bs_st, t_st
            )
        return carry, recs

    head = n_calls * n_rec * every
    xs = jax.tree_util.tree_map(
        lambda a: a[:head].reshape((n_calls, n_rec * every) + a.shape[1:]), ctrls
    )
    carry, recs = lax.scan(call, carry0, xs, length=n_calls)
    recs = jax.tree_util.tree_map(lambda a: a.reshape((n_calls * n_rec,) + a.shape[2:]), recs)
    if tail:
        carry, last = call(carry, jax.tree_util.tree_map(lambda a: a[head:], ctrls))
        recs = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), recs, last)
    return carry, recs


def _checked_scene(scene: Scene) -> Scene:
    return eqx.tree_at(lambda s: s.params, scene, _checked(scene.params))


def advance(
    scene: Scene,
    state: SceneState,
    move,
    n_steps: int = 1,
    click_point=None,
    click_force: float = 0.0,
) -> SceneState:
    """n_steps fixed steps with one constant control, in one compiled call.

    For interactive loops: call every frame; n_steps is a traced trip count, so one
    compilation serves every n_steps (not differentiable in reverse mode: use `simulate`).

    Args:
        scene, state: the `Scene` and its current `SceneState`.
        move: (2,) player direction in (x, z), length <= 1.
        n_steps: steps to run (int in [1, 64]).
        click_point: (3,) clicked world point or None.
        click_force: force of the click (newtons), 0 = none.
    """
    n_steps = _check_steps("n_steps", n_steps, 1)
    if n_steps > 64:
        raise ValueError(f"n_steps must be an int in [1, 64] for advance; got {n_steps}")
    ft = float_dtype()
    mv = np.asarray(move, dtype=float)
    if mv.shape != (2,) or not np.all(np.isfinite(mv)):
        raise ValueError(f"move must be 2 finite numbers (dx, dz); got {move!r}")
    if np.linalg.norm(mv) > 1.0 + 1e-5:
        raise ValueError(f"move must have length <= 1; got {np.linalg.norm(mv):.4g}")
    cp = np.zeros(3) if click_point is None else np.asarray(click_point, dtype=float)
    if cp.shape != (3,) or not np.all(np.isfinite(cp)):
        raise ValueError(f"click_point must be 3 finite numbers; got {click_point!r}")
    cf = float(click_force)
    if not math.isfinite(cf):
        raise ValueError(f"click_force must be finite; got {click_force!r}")
    _check_state(scene, state)
    return _advance(
        scene,
        state,
        jnp.asarray(mv, ft),
        jnp.asarray(cp, ft),
        jnp.asarray(cf, ft),
        jnp.asarray(n_steps, jnp.int32),
    )


_ADVANCE_TRACES = 0  # how many times `_advance` was traced (compiled); for tests


@eqx.filter_jit
def _advance(scene, state, move, cp, cf, n_steps):
    # n_steps is a traced int32: one executable serves every n (a dynamic trip count).
    global _ADVANCE_TRACES
    _ADVANCE_TRACES += 1
    scene = _checked_scene(scene)
    rest = _rest_rows(scene.mesh, state.water.displacement.dtype)

    def body(_, carry):
        carry, _ = _step(scene, rest, carry, (move, cp, cf))
        return carry

    carry0 = (_to_rows(state.water), state.bodies, state.t)
    carry = lax.fori_loop(0, n_steps, body, carry0)
    return _to_scene_state(*carry)


# ----------------------------------------------------------------------------- for renderers


def body_arrays(scene: Scene, state: SceneState) -> dict[str, np.ndarray]:
    """NumPy arrays of the bodies for a renderer.

    Returns:
        kind (N,) int32 (0 sphere, 1 capsule, 2 box); position (N, 3); quaternion (N, 4)
        (w, x, y, z); size (N, 3) (sphere: size[0] = radius; capsule: radius, half-length of
        the inner segment along local x; box: half extents); color (N, 3) in [0, 1];
        active (N,) bool; velocity (N, 3).
    """
    bd, b = scene.bodies, state.bodies
    return {
        "kind": np.asarray(bd.kind, dtype=np.int32),
        "position": np.asarray(b.position, dtype=np.float32),
        "quaternion": np.asarray(b.orientation, dtype=np.float32),
        "size": np.asarray(bd.size, dtype=np.float32),
        "color": np.asarray(bd.color, dtype=np.float32),
        "active": np.asarray(b.active, dtype=bool),
        "velocity": np.asarray(b.velocity, dtype=np.float32),
    }


def water_vertices(scene: Scene, state: SceneState) -> np.ndarray:
    """(V, 3) deformed vertex positions rest + displacement, WITHOUT the wave height (the
    shader adds ``scene.waves`` at time ``state.t`` itself)."""
    return np.asarray(scene.mesh.rest + state.water.displacement, dtype=np.float32)


def wave_heights(scene: Scene, state: SceneState) -> np.ndarray:
    """(V,) wave height at each deformed vertex at time state.t (what the shader adds)."""
    p = scene.mesh.rest + state.water.displacement
    return np.asarray(wave_height(scene.waves, p[:, 0], p[:, 2], state.t), dtype=np.float32)
