"""The paper's scene: water + rigid bodies + waves + player controls; `simulate` and `advance`.

Physics module (no rendering imports). `Scene` holds what is constant during a run,
`SceneState` what evolves; `step` is one pure step (the stages of `jaxwater._pipeline`:
collider, player and click, rigid bodies, Eq. 2 pushes, water, leaving the pool), and
`simulate` / `advance` run many steps in one compiled call.

What is whose. The paper gives the rule (Eq. 1 pushes, springs, damping; Eq. 2, F_w = m g;
bodies that ride the deformed surface; sinusoidal waves). Its public Unity project
(Julia-Melgare/Deformable-Water) fixes what the text leaves open, and `paper_pool` does what
Unity does:
- Unity: a downward ``Physics.Raycast`` from each pushing body's centre (and at
  +-(scale - 1) along x for scale >= 2) that hits the collider's real triangle, front faces
  only, and pushes at hit point + face normal * 1.0 with m g (`jaxwater._collider`); a ray
  whose first hit is a wall, the floor or another body pushes nothing; a body pushes from
  its first collision with anything on, every frame; |m (n . v_rel)| once at a new water
  contact; the player (m = 2, r = 0.5, rotation frozen) gets a velocity change towards
  move * 10 clamped to 10 per axis each frame and always pushes; the pool's walls and floor
  (`_collider.unity_pool`); rigid-body drag 0 and angular drag 0.05; a bounce threshold of
  2 (Unity's default; restitution 0, friction 0.6 are Unity's default material).
- jaxwater's own, as named options that the paper preset leaves off: ``wet_drag`` (extra
  linear drag per second while a body touches the water), ``player_climb`` (the player rises
  no faster than the surface under it plus this many units per second),
  ``push_normal="interpolated"`` (push along interpolated vertex normals instead of the face
  normal), ``push_mode="contact"`` (every contact pushes with the force it received), and
  the paper's future work both ways: ``sink=True`` (a body whose weight exceeds the spring
  falls through and sinks with ``water_drag``) and ``buoyancy=True`` (Archimedes instead of a
  solid surface).
- Also ours: the collider includes the shader's wave height (Unity's collider has no waves,
  so there they move nothing); the pushes act on the mesh without it; the bodies meet the
  water surface through contact spheres (`jaxwater.bodies`).

Leaving the pool: outside the grid's x/z bounds there is no water; a body that leaves (the
pool has no wall on the camera's side, -z) falls past the floor and, once its centre is below
the floor's top, is deactivated (``active`` False: frozen, no contacts, no pushes). Re-use its
slot with `drop`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float

from . import _checks, _pipeline
from . import bodies as _b
from ._collider import Boxes, box_contacts, contact_window, unity_pool
from ._mesh import Mesh, float_dtype, grid_mesh
from ._pipeline import CLICK_OFFSET, MAX_VELOCITY_CHANGE, PLAYER_SPEED
from ._water import (
    WaterParams,
    WaterState,
    _check_params_concrete,
    _checked,
    _from_rows,
    _is_concrete,
    _rest_rows,
    _to_rows,
    largest_stable_dt,
)
from ._waves import Waves, wave_height
from .bodies import Bodies, Body, BodyState

__all__ = [
    "CLICK_OFFSET",
    "MAX_VELOCITY_CHANGE",
    "MOVE_KEYS",
    "PLAYER_SPEED",
    "PUSH_MODES",
    "PUSH_NORMALS",
    "Controls",
    "Scene",
    "SceneState",
    "advance",
    "body_arrays",
    "drop",
    "paper_pool",
    "reset",
    "simulate",
    "step",
    "water_vertices",
]

PUSH_MODES = ("paper", "contact")
# Held keys that move the player: name -> (right, forward) on the screen (`key_move`);
# `Controls.from_keys` reads the same pairs as world (x, z).
MOVE_KEYS: dict[str, tuple[float, float]] = {
    "w": (0.0, 1.0),
    "up": (0.0, 1.0),
    "s": (0.0, -1.0),
    "down": (0.0, -1.0),
    "d": (1.0, 0.0),
    "right": (1.0, 0.0),
    "a": (-1.0, 0.0),
    "left": (-1.0, 0.0),
}
PUSH_NORMALS = ("face", "interpolated")
IMPACT_PUSHES = ("every", "first", "off")
_PARAM_NAMES = ("spring", "damping", "force_offset", "dt", "wave_speed")
UNITY_BOUNCE_THRESHOLD = 2.0  # Unity's default Physics.bounceThreshold (world units / s)
UNITY_ANGULAR_DRAG = 0.05  # the paper scene's rigid bodies (drag 0)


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
        if not isinstance(cf, jax.core.Tracer) and n:
            _check_click_force("Controls.click_forces", np.asarray(cf))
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
                step = MOVE_KEYS.get(name.lower())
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
        """A copy with a click of ``force`` at ``point`` (3,) held for n steps from ``step``.

        Raises:
            IndexError: ``step`` not in [0, n_steps). ValueError: ``n`` not an int >= 1 with
            step + n <= n_steps, or ``point`` not 3 numbers; the new controls refuse a
            ``point`` that is not finite and a ``force`` out of [0, MAX_CLICK_FORCE] newtons.
        """
        total = self.n_steps
        step = int(_checks.check_index("step", step, total))
        n = _check_steps("n", n, 1)
        if step + n > total:
            raise ValueError(
                f"n must be in [1, {total - step}] (the click must end by the last step, "
                f"{total} steps from step {step}); got {n}"
            )
        try:
            p = np.asarray(point, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"point must be 3 numbers (x, y, z); got {point!r}") from None
        if p.shape != (3,):
            raise ValueError(f"point must be 3 numbers (x, y, z); got shape {p.shape}")
        cp = np.array(self.click_points)
        cf = np.array(self.click_forces)
        cp[step : step + n] = p
        cf[step : step + n] = float(force)
        return Controls(self.move, cp, cf)


def key_move(held, forward_xz=(0.0, -1.0)) -> np.ndarray:
    """The (2,) world (x, z) move of the held `MOVE_KEYS` for a camera looking along
    ``forward_xz`` on the water: forward keys go along it, right keys to its right seen from
    above, so the keys follow the screen whatever the camera. Unit length, or zero."""
    right, fwd = 0.0, 0.0
    for k in held:
        if k in MOVE_KEYS:
            r, f = MOVE_KEYS[k]
            right, fwd = right + r, fwd + f
    try:
        f = np.asarray(forward_xz, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"forward_xz must be 2 numbers (x, z); got {forward_xz!r}") from None
    if f.shape != (2,) or not np.all(np.isfinite(f)):
        raise ValueError(f"forward_xz must be 2 finite numbers (x, z); got {forward_xz!r}")
    fx, fz = float(f[0]), float(f[1])
    norm = math.hypot(fx, fz)
    fx, fz = (0.0, -1.0) if norm < 1e-9 else (fx / norm, fz / norm)
    # right of forward (fx, fz) seen from above (y up) is (-fz, fx).
    v = np.array([fwd * fx - right * fz, fwd * fz + right * fx])
    n = float(np.hypot(*v))
    return v / n if n > 1e-9 else np.zeros(2)


def _check_steps(name, n, minimum: int = 0) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}; got {n!r}")
    if n > _checks.MAX_STEPS:
        raise ValueError(f"{name} must be at most {_checks.MAX_STEPS:.0e}; got {n!r}")
    return int(n)


def _check_click_force(name: str, force) -> None:
    """A click's force must lie in [0, MAX_CLICK_FORCE] newtons (the CLI's limit too): a
    click of 1e10 N turns the water into NaN within a step."""
    f = np.asarray(force, np.float64)
    bad = ~((f >= 0) & (f <= _checks.MAX_CLICK_FORCE))
    if bad.any():
        raise ValueError(
            f"{name} must be in [0, {_checks.MAX_CLICK_FORCE:g}] newtons; got "
            f"{_checks._first(f, bad)}"
        )


def _finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number; got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite; got {value!r}")
    return v


def _check_start(i: int, b: Body, bounds, pool: Boxes) -> None:
    """A body must start over the grid, clear of the pool's boxes and not beyond a wall."""
    x0, x1, z0, z1 = bounds
    x, _, z = b.position
    if not (x0 <= x <= x1 and z0 <= z <= z1):
        raise ValueError(
            f"bodies[{i}] starts outside the pool: position {b.position} is not within "
            f"x in [{x0}, {x1}], z in [{z0}, {z1}]"
        )
    lo, hi = np.asarray(pool.lo), np.asarray(pool.hi)
    for k, name in enumerate(pool.names):
        over = lo[k, 0] <= x <= hi[k, 0] and lo[k, 2] <= z <= hi[k, 2]
        if name != "floor" and over:
            raise ValueError(
                f"bodies[{i}] starts outside the walls: position {b.position} lies over the "
                f"{name} (x in [{lo[k, 0]:.4g}, {hi[k, 0]:.4g}], z in [{lo[k, 2]:.4g}, "
                f"{hi[k, 2]:.4g}])"
            )
    off, rad, _ = b.contact_spheres()
    c = np.asarray(b.position)[None] + off  # orientation ignored: a bound, not a contact
    pen, _, _ = box_contacts(pool, jnp.asarray(c), jnp.asarray(rad))
    pen = np.asarray(pen)
    if np.any(pen > 1e-9):
        k = int(np.argmax(pen.max(0)))
        raise ValueError(
            f"bodies[{i}] starts inside the pool's {pool.names[k]}: position {b.position} "
            f"overlaps it by {float(pen.max()):.4g}"
        )


class Scene(eqx.Module):
    """Water + bodies + waves + pool: everything constant during a run (a pytree; jit, vmap
    and grad work).

    Build with ``Scene(bodies, ...)`` or `paper_pool`. Differentiate with respect to the
    water by replacing ``params`` (``scene.replace(params=...)``).

    Attributes:
        mesh: the water grid. params: `WaterParams`. waves: `Waves` (collider and shader).
        bodies: `Bodies` constants. initial: the `BodyState` a reset returns to.
        pool: the static walls and floor (`jaxwater._collider.Boxes`).
        gravity: g (world units / s^2). water_density: for buoyancy (kg / unit^3).
        linear_drag, angular_drag: Unity's rigid-body drag, per second, on every body
            (v /= 1 + drag dt); the paper's scene: 0 and 0.05.
        wet_drag: jaxwater's extra linear drag per second while a body touches the water
            (0 = off, the paper's).
        water_drag: per second, on submerged bodies (times the submerged fraction with
            buoyancy; on bodies sinking under the sink rule).
        push_mode: "paper" or "contact" (static). push_normal: "face" (Unity's hit.normal)
            or "interpolated" (static). player: index of the player or -1 (static).
        player_climb: None (the paper's) or the fastest rise of the player over the
            surface under it, units / s (static).
        bounce_threshold: approach speeds below this do not bounce (static, units / s).
        bounds: (x_min, x_max, z_min, z_max) of the grid (static).
        collider_window: half-width in cells of the blocks the ray casts search (static):
            exact while every vertex has moved sideways by less than collider_window *
            spacing; `simulate` and `advance` refuse a run that breaks it.
        contact_window: half-width in cells of the blocks the contact spheres search
            (static; from the largest contact sphere).
        frames_per_step: Unity's per-frame deformer (static): ``frame_rate`` / physics rate;
            the water and the pushes' ray casts run this many times per physics step, with
            dt / frames_per_step each (Unity's Update with the frame's deltaTime).
        player_per_frame: CharacterControl's per-frame velocity change and m g force add up
            over the frames of one physics step (Unity's, static; no effect at 50 Hz).
        impact_push: |m (n . v_rel)| at "every" new water contact (Unity's OnCollisionEnter),
            the "first" only, or "off" (static).
        push_airborne: a body pushes from its first collision on, airborne too (Unity's flag
            is never cleared), or, False, only while it touches the water (static).
        fall_through: a contact sphere whose centre is under the surface has fallen through
            it and gets no contact (a failure of discrete collision; off by default; static).
        substeps, iterations: rigid-body substeps per water step (1: Unity's, one physics
            step at 50 Hz per frame) and impulse iterations (sweeps of the solver).
        sink, buoyancy: the paper's future-work rules (static switches).
    """

    mesh: Mesh
    params: WaterParams
    waves: Waves
    bodies: Bodies
    initial: BodyState
    pool: Boxes
    gravity: Float[Array, ""]
    water_density: Float[Array, ""]
    linear_drag: Float[Array, ""]
    angular_drag: Float[Array, ""]
    wet_drag: Float[Array, ""]
    water_drag: Float[Array, ""]
    push_mode: str = eqx.field(static=True)
    push_normal: str = eqx.field(static=True)
    player: int = eqx.field(static=True)
    player_climb: float | None = eqx.field(static=True)
    bounce_threshold: float = eqx.field(static=True)
    bounds: tuple[float, float, float, float] = eqx.field(static=True)
    floor_y: float = eqx.field(static=True)
    collider_window: int = eqx.field(static=True)
    frames_per_step: int = eqx.field(static=True)
    player_per_frame: bool = eqx.field(static=True)
    impact_push: str = eqx.field(static=True)
    push_airborne: bool = eqx.field(static=True)
    fall_through: bool = eqx.field(static=True)
    contact_window: int = eqx.field(static=True)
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
        pool: Boxes | str | None = None,
        push_mode: str = "paper",
        push_normal: str = "face",
        player: int | None = 0,
        player_climb: float | None = None,
        gravity: float = 9.81,
        floor_y: float = -3.7,
        substeps: int = 1,
        iterations: int = 4,
        sink: bool = False,
        buoyancy: bool = False,
        water_density: float = 1.0,
        linear_drag: float = 0.0,
        angular_drag: float = UNITY_ANGULAR_DRAG,
        wet_drag: float = 0.0,
        water_drag: float = 4.0,
        bounce_threshold: float = UNITY_BOUNCE_THRESHOLD,
        collider_window: int = 3,
        frame_rate: float = 50.0,
        player_per_frame: bool = True,
        impact_push: str = "every",
        push_airborne: bool = True,
        fall_through: bool = False,
    ):
        if push_mode not in PUSH_MODES:
            raise ValueError(f"push_mode must be one of {PUSH_MODES}; got {push_mode!r}")
        if push_normal not in PUSH_NORMALS:
            raise ValueError(f"push_normal must be one of {PUSH_NORMALS}; got {push_normal!r}")
        mesh = grid_mesh((15.0, 20.0), 0.5) if mesh is None else mesh
        if not isinstance(mesh, Mesh):
            raise TypeError(f"mesh must be a jaxwater Mesh; got {type(mesh).__name__}")
        params = WaterParams() if params is None else params
        if not isinstance(params, WaterParams):
            raise TypeError(f"params must be WaterParams; got {type(params).__name__}")
        if params.waves and all(np.ndim(getattr(params, k)) == 0 for k in _PARAM_NAMES):
            # the wave term's stability limit needs the grid's spacing: checked here
            _check_params_concrete(
                *(getattr(params, k) for k in _PARAM_NAMES), spacing=mesh.spacing
            )
        waves = Waves.none() if waves is None else waves
        if not isinstance(waves, Waves):
            raise TypeError(f"waves must be jaxwater Waves; got {type(waves).__name__}")
        try:
            specs = list(bodies)
        except TypeError:
            raise TypeError(f"bodies must be a sequence of Body; got {bodies!r}") from None
        if not specs:
            raise ValueError(
                "bodies must hold at least one Body (for a pool without bodies, give a parked "
                "slot: bodies.sphere(active=False, position=...))"
            )
        for name, val in (("gravity", gravity), ("water_density", water_density)):
            v = _finite(name, val)
            if not v > 0:
                raise ValueError(f"{name} must be finite and > 0; got {val!r}")
            _checks.in_dtype(name, v, float_dtype())
        if float(gravity) > _checks.MAX_GRAVITY:
            raise ValueError(
                f"gravity must be at most {_checks.MAX_GRAVITY:g} world units / s^2; got {gravity!r}"
            )
        for name, val in (
            ("linear_drag", linear_drag),
            ("angular_drag", angular_drag),
            ("wet_drag", wet_drag),
            ("water_drag", water_drag),
        ):
            if not _finite(name, val) >= 0:
                raise ValueError(f"{name} must be finite and >= 0 (per second); got {val!r}")
        bt = _finite("bounce_threshold", bounce_threshold)
        if bt < 0:
            raise ValueError(f"bounce_threshold must be finite and >= 0 (units / s); got {bt}")
        if player_climb is not None:
            pc = _finite("player_climb", player_climb)
            if pc < 0:
                raise ValueError(f"player_climb must be None or >= 0 (units / s); got {pc}")
            player_climb = pc
        floor_y = _finite("floor_y", floor_y)
        if not -1e6 <= floor_y < 0:
            raise ValueError(
                f"floor_y must be in [-1e6, 0) world units (below the water); got {floor_y}"
            )
        self.substeps = _check_steps("substeps", substeps, 1)
        self.iterations = _check_steps("iterations", iterations, 1)
        self.collider_window = _check_steps("collider_window", collider_window, 1)
        fr = _finite("frame_rate", frame_rate)
        k = round(fr * float(params.dt)) if fr > 0 else 0
        if k < 1 or k > 16 or abs(k - fr * float(params.dt)) > 1e-6 * max(k, 1):
            raise ValueError(
                f"frame_rate must be a whole multiple of the physics rate 1/dt = "
                f"{1 / float(params.dt):.6g} Hz, at most 16 of it; got {frame_rate!r}"
            )
        if impact_push not in IMPACT_PUSHES:
            raise ValueError(f"impact_push must be one of {IMPACT_PUSHES}; got {impact_push!r}")
        self.frames_per_step, self.player_per_frame = k, bool(player_per_frame)
        self.impact_push, self.push_airborne = impact_push, bool(push_airborne)
        self.fall_through = bool(fall_through)
        x0, x1, z0, z1 = mesh.bounds
        if pool is None:  # a floor under the grid, no walls
            pool = Boxes([(x0, floor_y - 2.0, z0)], [(x1, floor_y, z1)], ("floor",))
        elif isinstance(pool, str):
            if pool != "unity":
                raise ValueError(f"pool must be a Boxes, 'unity' or None; got {pool!r}")
            pool = unity_pool(floor_y=floor_y, extent=(x1 - x0, z1 - z0))
        if not isinstance(pool, Boxes):
            raise TypeError(f"pool must be jaxwater Boxes, 'unity' or None; got {pool!r}")
        if "floor" in pool.names:
            floor_y = float(np.asarray(pool.hi)[pool.names.index("floor"), 1])
        for i, b in enumerate(specs):
            if not isinstance(b, Body):
                raise TypeError(f"bodies[{i}] must be a jaxwater.bodies.Body; got {b!r}")
            if b.active:
                _check_start(i, b, (x0, x1, z0, z1), pool)
        if player is None:
            player = -1
        player = int(player)
        if player != -1 and not (0 <= player < len(specs)):
            raise ValueError(
                f"player must be a body index in [0, {len(specs)}) or None; got {player}"
            )
        self.mesh, self.params, self.waves, self.pool = mesh, params, waves, pool
        self.bodies, self.initial = _b.make_bodies(specs)
        ft = float_dtype()
        self.gravity = jnp.asarray(gravity, ft)
        self.water_density = jnp.asarray(water_density, ft)
        self.linear_drag = jnp.asarray(linear_drag, ft)
        self.angular_drag = jnp.asarray(angular_drag, ft)
        self.wet_drag = jnp.asarray(wet_drag, ft)
        self.water_drag = jnp.asarray(water_drag, ft)
        self.push_mode, self.push_normal, self.player = push_mode, push_normal, player
        self.player_climb, self.bounce_threshold = player_climb, bt
        self.bounds = (x0, x1, z0, z1)
        self.floor_y = floor_y
        self.sink, self.buoyancy = bool(sink), bool(buoyancy)
        rmax = max((float(r) for r in np.asarray(self.bodies.sphere_radius).ravel()), default=0.5)
        self.contact_window = contact_window(rmax, mesh.spacing)
        slots = self.bodies.sphere_slots
        # Flat contact-sphere index pairs on different bodies (for sphere-sphere tests).
        self.pairs = tuple(
            (s, u)
            for s in range(len(slots))
            for u in range(len(slots))
            if slots[s][0] < slots[u][0]
        )

    @property
    def open_bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, z_min, z_max) of the water between the pool's walls: the grid's
        bounds cut by every wall box that stands at a side of the grid."""
        x0, x1, z0, z1 = self.bounds
        cx, cz = 0.5 * (x0 + x1), 0.5 * (z0 + z1)
        lo, hi = np.asarray(self.pool.lo), np.asarray(self.pool.hi)
        for k, name in enumerate(self.pool.names):
            if name == "floor":
                continue
            if hi[k, 0] <= cx and lo[k, 2] <= cz <= hi[k, 2]:
                x0 = max(x0, float(hi[k, 0]))
            elif lo[k, 0] >= cx and lo[k, 2] <= cz <= hi[k, 2]:
                x1 = min(x1, float(lo[k, 0]))
            elif hi[k, 2] <= cz:
                z0 = max(z0, float(hi[k, 2]))
            elif lo[k, 2] >= cz:
                z1 = min(z1, float(lo[k, 2]))
        return (x0, x1, z0, z1)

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
                "wet_drag",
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
    probe = _b.sphere(1.0, float(scene.bodies.bounding_radius[index]), tuple(pos.tolist()))
    try:
        _check_start(index, probe, scene.bounds, scene.pool)
    except ValueError as e:
        raise ValueError(
            f"drop: {e}".replace(f"bodies[{index}] starts", "the body would start")
        ) from None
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
            radius 1.5, half-length 1.5, along x), "both" (small at x = -3, large at x = +2)
            or None.
        waves: True for the paper's waves, False for none, or a `Waves`.
        push_mode: "paper" or "contact".
        extra: more `Body` specs appended after the paper's ones.
        player_position, body_position: (3,) starting centres (the body's y is lifted to rest
            on the wave crest at t = 0 when waves are on).
        **scene_kw: passed to `Scene` (substeps, sink, buoyancy, pool, ...); the pool
            defaults to the paper's walls and floor (``pool="unity"``).
    """
    scene_kw.setdefault("pool", "unity")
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

    px, py, pz = _b._vec("player_position", player_position, 3)
    if body_position is not None:
        body_position = _b._vec("body_position", body_position, 3)
    specs = [_b.sphere(2.0, 0.5, lift(px, py, pz, 0.5), color=_b.PURPLE)]
    smalls, larges = [], []
    if body in ("small", "both"):
        x, y, z = body_position or ((-3.0 if body == "both" else 0.0), 0.5, -3.0)
        smalls.append(_b.sphere(1.0, 0.5, lift(x, y, z, 0.5)))
    if body in ("large", "both"):
        x, y, z = body_position or ((2.0 if body == "both" else 0.0), 1.5, -2.0)
        larges.append(_b.capsule(2.0, 1.5, 1.5, lift(x, y, z, 1.5)))
    if body not in ("small", "large", "both", None):
        raise ValueError(f"body must be 'small', 'large', 'both' or None; got {body!r}")
    specs += smalls + larges + list(extra)
    return Scene(specs, mesh, params, wv, push_mode=push_mode, player=0, **scene_kw)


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
    parts = {
        "water.displacement": state.water.displacement,
        "water.velocity": state.water.velocity,
        "bodies.position": state.bodies.position,
        "bodies.orientation": state.bodies.orientation,
        "bodies.velocity": state.bodies.velocity,
        "bodies.angular_velocity": state.bodies.angular_velocity,
        "t": state.t,
    }
    for name, a in parts.items():
        if _is_concrete(a) and not np.isfinite(np.asarray(a)).all():
            raise ValueError(f"state.{name} must be finite; it holds NaN or inf")


def _to_scene_state(rows, bs, t) -> SceneState:
    return SceneState(water=_from_rows(rows), bodies=bs, t=t)


def _check_record_memory(scene, state, record, n_out, n_steps, every):
    """Refuse up front records that cannot fit in memory (they are returned whole): one
    record's size from `jax.eval_shape` of the record itself (no step is run), times
    ``n_out``."""
    if record is None or n_out == 0:
        return
    one = jax.eval_shape(lambda s: _record(record, scene, _to_rows(s.water), s.bodies, s.t), state)
    per = sum(
        math.prod(leaf.shape) * np.dtype(leaf.dtype).itemsize
        for leaf in jax.tree_util.tree_leaves(one)
    )
    name = f"record={record!r}" if isinstance(record, str) else "record=<function>"
    _checks.check_memory(
        float(n_out) * per,
        f"simulate(..., {n_steps}, {name}, record_every={every})",
        "record less (record='bodies', a function of the state, or None), record every "
        "k-th step (record_every=k), or run fewer steps",
    )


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

    The steps are a `lax.scan` of `step` (records every ``record_every`` steps). The
    collider's bound is checked over the whole run: a run in which some vertex moved
    sideways by ``scene.collider_window`` cells or more is refused (raise the window).

    Args:
        scene: the `Scene`.
        controls: `Controls` with T = n_steps rows (one per step).
        n_steps: number of steps (defaults to the controls' length, which must match).
        state: starting `SceneState` (default: ``scene.initial_state()``).
        record_every: keep a record after every this many steps (n_steps a multiple of it).
        record: "state" (the `SceneState` with a leading axis), "bodies" ((BodyState, t)),
            None, or a function (scene, SceneState) -> pytree of JAX ops (pass the same
            function object between calls to reuse the compiled code).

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
    _check_record_memory(scene, state, record, n_steps // every, n_steps, every)
    leaves = jax.tree_util.tree_leaves((scene, controls, state))
    if all(_is_concrete(a) for a in leaves) and all(
        np.ndim(getattr(scene.params, k)) == 0 for k in _PARAM_NAMES
    ):
        # concrete: the parameters checked here, in Python, so that the compiled run carries
        # no error callback and JAX's persistent compilation cache keeps it between processes;
        # in chunks that Ctrl-C can stop, each checked finite (the guard)
        _check_params_concrete(
            *(getattr(scene.params, k) for k in _PARAM_NAMES), spacing=scene.mesh.spacing
        )
        return _guarded_simulate(scene, controls, state, n_steps, every, record)
    if record is None and n_steps > 0:  # nothing to keep between steps: one chunk of all
        every = n_steps
    final, recs, reach, _ = _simulate(scene, controls, state, n_steps, every, record)
    _check_reach(scene, reach)
    return final, recs


# A concrete `simulate` longer than this many steps (a second or so of scene steps on one CPU
# core) runs in chunks of it, one compiled call each (a single executable for every chunk:
# the last, shorter one is padded and masked), so that Ctrl-C stops it between chunks.
_SCENE_CHUNK = 1024


def _guarded_simulate(scene, controls, state, n_steps, every, record):
    chunk = max(every, _SCENE_CHUNK // every * every)
    if n_steps <= chunk:
        e = n_steps if record is None and n_steps > 0 else every
        final, recs, reach, bad = _simulate(
            scene, controls, state, n_steps, e, record, traced_checks=False
        )
        _raise_nonfinite(scene, "simulate", int(bad), n_steps, controls.click_forces)
        _check_reach(scene, reach)
        return final, recs
    e = chunk if record is None else every
    done, out = 0, []
    while done < n_steps:
        n = min(chunk, n_steps - done)
        part = jax.tree_util.tree_map(
            lambda a, n=n, d=done: jnp.pad(
                a[d : d + n], [(0, chunk - n)] + [(0, 0)] * (a.ndim - 1)
            ),
            controls,
        )
        nv, base = jnp.asarray(n, jnp.int32), jnp.asarray(done, jnp.int32)
        state, recs, reach, bad = _simulate(
            scene, part, state, chunk, e, record, nv, base, traced_checks=False
        )
        _raise_nonfinite(scene, "simulate", int(bad), n_steps, controls.click_forces)
        _check_reach(scene, reach)
        if record is not None:
            out.append(jax.tree_util.tree_map(lambda a, k=n // e: a[:k], recs))
        done += n
    if record is None:
        return state, None
    return state, jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *out)


def _finite_carry(carry):
    """Whether every value of a step's carry (water rows, bodies, t) is finite."""
    rows, bs, t = carry
    parts = (*rows, bs.position, bs.orientation, bs.velocity, bs.angular_velocity, t)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in parts]))


def _guard(bad, i, carry):
    """The first non-finite step so far (1-based; -1 while all are finite)."""
    return jnp.where((bad < 0) & ~_finite_carry(carry), i + 1, bad)


@eqx.filter_jit
def _simulate(
    scene, controls, state, n_steps, every, record, n_valid=None, base=0, traced_checks=True
):
    # n_valid (traced): steps past it keep the state (the padded tail of the last chunk);
    # base: the chunk's first step, for the guard's step count; traced_checks (static):
    # False where `simulate` checked the parameters in Python.
    if traced_checks:
        scene = _checked_scene(scene)
    rest = _rest_rows(scene.mesh, state.water.displacement.dtype)
    n_out = n_steps // every
    ctrls = (controls.move, controls.click_points, controls.click_forces)
    xs = jax.tree_util.tree_map(lambda a: a.reshape((n_out, every) + a.shape[1:]), ctrls)

    def inner(c, ctrl):
        carry, reach, bad, i = c
        new, _, r = _pipeline.step(scene, rest, carry, ctrl)
        if n_valid is not None:
            live = i < n_valid
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), new, carry)
            r = jnp.where(live, r, reach)
        return (new, jnp.maximum(reach, r), _guard(bad, base + i, new), i + 1), None

    def outer(c, ctrl):
        c, _ = lax.scan(inner, c, ctrl)
        return c, _record(record, scene, *c[0])

    carry0 = (_to_rows(state.water), state.bodies, state.t)
    reach0 = jnp.zeros((), state.t.dtype)
    c0 = (carry0, reach0, jnp.asarray(-1, jnp.int32), jnp.asarray(0, jnp.int32))
    (carry, reach, bad, _), recs = lax.scan(outer, c0, xs, length=n_out)
    return _to_scene_state(*carry), recs, reach, bad


def _raise_nonfinite(scene: Scene, where: str, bad: int, n_steps: int, click_forces) -> None:
    """The guard's error: the first non-finite step and the likely cause."""
    if bad < 0:
        return
    dt = float(scene.params.dt)
    raise _checks.NonFiniteError(
        f"{where}: the scene became non-finite (NaN or inf) at step {bad} of {n_steps} "
        f"(t = {bad * dt:.6g} s after the start); likely cause: "
        f"{_scene_cause(scene, click_forces)}",
        step=bad,
    )


def _scene_cause(scene: Scene, click_forces) -> str:
    """A likely cause of a non-finite scene state, for the guard's message."""
    p = scene.params
    s, c, h = float(p.spring), float(p.damping), float(p.dt)
    cf = np.asarray(click_forces, np.float64)
    click = float(cf.max()) if cf.size else 0.0
    mass = np.asarray(scene.bodies.mass, np.float64)
    heavy = float(mass.max()) if mass.size else 0.0
    if max(h * math.sqrt(s) / 2.0, c * h) > 0.95:
        return (
            f"dt = {h:.6g} s is close to the water's stability limit "
            f"{largest_stable_dt(s, c):.6g} s; use a smaller dt"
        )
    if click * h * h > 0.1:
        return f"a click of {click:.4g} N (it moves a vertex by about F dt^2 per step)"
    if heavy * float(scene.gravity) * h * h / max(s * h * h, 1e-30) > 100.0:
        return (
            f"a body of {heavy:.4g} kg presses the water down by about m g / spring = "
            f"{heavy * float(scene.gravity) / s:.3g} world units (too heavy for spring {s:.4g})"
        )
    return (
        f"a body driven through the water or an extreme spring/damping (spring {s:.6g}, "
        f"damping {c:.6g}, dt {h:.6g}, largest click {click:.4g} N, heaviest body {heavy:.4g} kg)"
    )


def _check_reach(scene: Scene, reach) -> None:
    """Refuse a run whose vertices moved beyond the collider's exact range (concrete values;
    under an outer transformation the check is skipped)."""
    if isinstance(reach, jax.core.Tracer):
        return
    limit = scene.collider_window * scene.mesh.spacing
    r = float(reach)
    if not r < limit:
        raise ValueError(
            f"a vertex moved {r:.4g} world units sideways, beyond what the collider searches "
            f"exactly (collider_window={scene.collider_window} cells of {scene.mesh.spacing} "
            f"= {limit:.4g}); build the Scene with a larger collider_window"
        )


def step(scene: Scene, state: SceneState, move=(0.0, 0.0), click_point=None, click_force=0.0):
    """One scene step, pure (jit, vmap and grad work): the stages of `jaxwater._pipeline`.

    Args:
        scene, state: the `Scene` and its `SceneState`.
        move: (2,) player direction in (x, z), length <= 1.
        click_point: (3,) clicked world point (x and z are used) or None.
        click_force: force of the click (newtons), 0 = none.

    Returns:
        The next `SceneState`. (The collider bound is not checked here: see `simulate`.)
    """
    ft = state.t.dtype
    if _is_concrete(click_force):
        _check_click_force("click_force", click_force)
    ctrl = (
        jnp.asarray(move, ft),
        jnp.zeros(3, ft) if click_point is None else jnp.asarray(click_point, ft),
        jnp.asarray(click_force, ft),
    )
    scene = _checked_scene(scene)
    rest = _rest_rows(scene.mesh, state.water.displacement.dtype)
    carry, _, _ = _pipeline.step(scene, rest, (_to_rows(state.water), state.bodies, state.t), ctrl)
    return _to_scene_state(*carry)


def _checked_scene(scene: Scene) -> Scene:
    return eqx.tree_at(lambda s: s.params, scene, _checked(scene.params, scene.mesh))


def advance(
    scene: Scene,
    state: SceneState,
    move,
    n_steps: int = 1,
    click_point=None,
    click_force: float = 0.0,
) -> SceneState:
    """n_steps fixed steps with one constant control, in one compiled call.

    For interactive loops (`jaxwater play`, the notebook pool): call every frame. One
    compilation serves a scene's structure: n_steps is a traced trip count and the
    parameters are traced leaves, so another n_steps, spring, damping or wave speed runs the
    same executable. The parameters are checked here, in Python, so the executable carries
    no error callback and JAX's persistent compilation cache can keep it between processes.
    Not differentiable in reverse mode: use `simulate`.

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
    try:
        cf = float(click_force)
    except (TypeError, ValueError):
        raise TypeError(f"click_force must be a number (newtons); got {click_force!r}") from None
    _check_click_force("click_force", cf)
    _check_state(scene, state)
    _check_params_concrete(
        *(getattr(scene.params, k) for k in _PARAM_NAMES), spacing=scene.mesh.spacing
    )
    # NumPy arguments: jit takes them as they are (a jnp.asarray is a dispatch each).
    args = (mv.astype(ft), cp.astype(ft), np.asarray(cf, ft), np.asarray(n_steps, np.int32))
    out, reach, bad = _advance(scene, state, *args)
    # An interactive loop keeps ``state`` (unchanged: the step is pure) when this raises.
    _raise_nonfinite(scene, "advance", int(bad), n_steps, np.asarray([cf]))
    _check_reach(scene, reach)
    return out


_ADVANCE_TRACES = 0  # how many times `_advance` was traced (compiled); for tests


@eqx.filter_jit
def _advance(scene, state, move, cp, cf, n_steps):
    # n_steps is a traced int32: one executable serves every n (a dynamic trip count). The
    # parameters were checked by `advance` (no traced checks: no host callback).
    global _ADVANCE_TRACES
    _ADVANCE_TRACES += 1
    rest = _rest_rows(scene.mesh, state.water.displacement.dtype)

    def body(i, c):
        carry, reach, bad = c
        carry, _, r = _pipeline.step(scene, rest, carry, (move, cp, cf))
        return carry, jnp.maximum(reach, r), _guard(bad, i, carry)

    carry0 = (_to_rows(state.water), state.bodies, state.t)
    c0 = (carry0, jnp.zeros((), state.t.dtype), jnp.asarray(-1, jnp.int32))
    carry, reach, bad = lax.fori_loop(0, n_steps, body, c0)
    return _to_scene_state(*carry), reach, bad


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
