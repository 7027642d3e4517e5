"""The water solver: WaterParams, WaterState, Pushes, step, rollout (Eq. 1, springs, damping).

Physics module (no rendering imports). `step` is exactly the rule of docs/architecture.md, in order:
Eq. 1 pushes add velocity along (vertex - offset point), then the wave term (below), then
the spring pulls back, then damping scales the velocity, then the displacement moves
(semi-implicit Euler).

The wave term (jaxwater's, not in the paper) couples neighbouring vertices so that a
disturbance travels: with c = ``WaterParams.wave_speed`` (world units per second) and h the
grid spacing, after the pushes

    v_y += c^2 L(u_y) dt,   L(u)_i = (sum of the 4 neighbours' u - 4 u_i) / h^2

(the discrete wave equation on the grid). At the pool's edge a missing neighbour is a ghost:
- ``walls="reflecting"``: u_ghost = u_i (zero normal slope, du/dn = 0): waves bounce back
  and the sum of u_y is kept by the term;
- ``walls="absorbing"``: the first-order radiation condition du/dt + c du/dn = 0, so
  u_ghost = u_i - (h / c) v_i, which adds -(c / h) v_y dt per missing neighbour: a wave
  arriving head-on leaves without reflecting (obliquely, part of it reflects).
Only u_y and v_y take part. With c = 0 (the default) the term is skipped at trace time, so
the step is the paper's rule bit for bit. Stability, for each grid mode: dt^2 (spring +
c^2 lambda) < 4 with lambda up to 8 / h^2, so dt sqrt(spring + 8 c^2 / h^2) < 2; with no
spring this is the CFL limit c dt / h < 1/sqrt(2) (see `largest_stable_dt`).

Speed (see benchmarks/bench_water.py): inside the solver the state is kept as six (V,) rows
(ux, uy, uz, vx, vy, vz) rather than (V, 3): with one (V, 3) or (3, V) array per output, XLA
fused the velocity update per component and re-derived |d|^2, the rsqrt and the divide for
x, y and z (3x the work); with rows each push's scale F dt / ((1 + r^2) |d|) is one rsqrt per
vertex, shared by the three components. Pushes run in a fori_loop, and water-only rollouts
scan cache-sized blocks of vertices through all steps. `rollout` converts to rows once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Int

from ._mesh import Mesh, float_dtype

__all__ = [
    "Pushes",
    "WaterParams",
    "WaterState",
    "energy",
    "largest_stable_dt",
    "positions",
    "probe",
    "rollout",
    "step",
]

# |d|^2 below this (|d| < 1e-6 world units) counts as "on the point": push along -normal.
_TINY_R2 = 1e-12


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


WALLS = ("reflecting", "absorbing")


def largest_stable_dt(
    spring: float, damping: float, wave_speed: float = 0.0, spacing: float | None = None
) -> float:
    """The largest dt (exclusive) for which the update is stable (seconds).

    min(1/damping, 2/sqrt(spring + 8 wave_speed^2 / spacing^2)); with wave_speed = 0 this is
    min(1/damping, 2/sqrt(spring)), and with spring = 0 the CFL limit spacing / (sqrt(2) c).
    ``spacing`` (the mesh's, world units) is needed only when wave_speed > 0.
    """
    stiff = spring
    if wave_speed:
        if spacing is None:
            raise ValueError("largest_stable_dt needs the mesh spacing when wave_speed > 0")
        stiff = spring + 8.0 * wave_speed**2 / spacing**2
    limits = [2.0 / math.sqrt(stiff)] if stiff > 0 else []
    if damping > 0:
        limits.append(1.0 / damping)
    return min(limits) if limits else math.inf


def _check_params_concrete(spring, damping, force_offset, dt, wave_speed=0.0, spacing=None) -> None:
    s, c, o, h, w = (
        float(np.asarray(v)) if np.ndim(v) == 0 else None
        for v in (spring, damping, force_offset, dt, wave_speed)
    )
    if w is not None and not (math.isfinite(w) and w >= 0):
        raise ValueError(f"wave_speed must be finite and >= 0 (world units per second); got {w}")
    if s is not None and not (math.isfinite(s) and s > 0):
        raise ValueError(f"spring must be finite and > 0 (per second squared); got {s}")
    if c is not None and not (math.isfinite(c) and c >= 0):
        raise ValueError(f"damping must be finite and >= 0 (per second); got {c}")
    if o is not None and not math.isfinite(o):
        raise ValueError(f"force_offset must be finite (world units); got {o}")
    if h is not None and not (math.isfinite(h) and h > 0):
        raise ValueError(f"dt must be finite and > 0 (seconds); got {h}")
    if None in (s, c, h):
        return
    if c * h >= 1.0:
        raise ValueError(
            f"damping * dt must be < 1 for a stable update; got damping={c:.6g} * dt={h:.6g} = {c * h:.4g}. "
            f"The largest stable dt for spring={s:.6g}, damping={c:.6g} is {largest_stable_dt(s, c):.6g} s "
            f"(exclusive)."
        )
    if h * math.sqrt(s) >= 2.0:
        raise ValueError(
            f"dt * sqrt(spring) must be < 2 for a stable update; got dt={h:.6g} * sqrt({s:.6g}) = "
            f"{h * math.sqrt(s):.4g}. The largest stable dt for spring={s:.6g}, damping={c:.6g} is "
            f"{largest_stable_dt(s, c):.6g} s (exclusive)."
        )
    if not w or spacing is None:
        return
    courant = w * h / spacing
    if h * math.sqrt(s + 8.0 * w * w / spacing**2) >= 2.0:
        raise ValueError(
            f"dt * sqrt(spring + 8 wave_speed^2 / spacing^2) must be < 2 for a stable update "
            f"(with no spring: the CFL limit wave_speed * dt / spacing < 1/sqrt(2) = 0.7071); "
            f"got wave_speed={w:.6g} * dt={h:.6g} / spacing={spacing:.6g} = {courant:.4g}. The "
            f"largest stable dt for spring={s:.6g}, damping={c:.6g}, wave_speed={w:.6g} on this "
            f"mesh is {largest_stable_dt(s, c, w, spacing):.6g} s (exclusive)."
        )


class WaterParams(eqx.Module):
    """Differentiable water parameters (a pytree of float scalars, or batches of them).

    Attributes:
        spring: F_s, pull back to rest per unit displacement (1/s^2), > 0.
        damping: velocity damping per second, >= 0, with damping * dt < 1.
        force_offset: distance (world units) the push point is moved along its normal
            before Eq. 1 (the paper's project uses 1.0).
        dt: time step in seconds, > 0, with dt * sqrt(spring) < 2 (and, with waves,
            dt * sqrt(spring + 8 wave_speed^2 / spacing^2) < 2, checked where the params
            meet a mesh: `step`, `rollout`).
        wave_speed: c of the wave term (world units per second), >= 0; 0 (the default) is
            the paper's rule, where no disturbance travels.
        walls: static, "reflecting" or "absorbing": the wave term's pool edge (module doc).
        waves: static, whether the step computes the wave term. By default True when
            wave_speed is given as anything but a concrete 0; ``waves=True`` keeps it on at
            c = 0 too, so that c can later change by swapping a leaf without a recompile (the
            step with the term at c = 0 gives the paper's rule bit for bit). `replace` keeps
            the switch unless wave_speed or waves change. Change wave_speed with `replace`,
            not `eqx.tree_at` on a switched-off params (`step` and `rollout` refuse a
            concrete non-zero wave_speed with the switch off).
    """

    spring: Float[Array, ...]
    damping: Float[Array, ...]
    force_offset: Float[Array, ...]
    dt: Float[Array, ...]
    wave_speed: Float[Array, ...]
    walls: str = eqx.field(static=True)
    waves: bool = eqx.field(static=True)

    def __init__(
        self,
        spring=20.0,
        damping=5.0,
        force_offset=1.0,
        dt=0.02,
        wave_speed=0.0,
        walls: str = "reflecting",
        waves: bool | None = None,
    ):
        vals = (spring, damping, force_offset, dt, wave_speed)
        if all(_is_concrete(v) for v in vals):
            _check_params_concrete(*vals)
        if walls not in WALLS:
            raise ValueError(f"walls must be one of {WALLS}; got {walls!r}")
        ft = float_dtype()
        self.spring, self.damping, self.force_offset, self.dt, self.wave_speed = (
            jnp.asarray(v, dtype=ft) for v in vals
        )
        if np.ndim(wave_speed) == 0:  # a batch of the others (for vmap) batches c too
            batch = jnp.broadcast_shapes(*(np.shape(v) for v in vals[:4]))
            self.wave_speed = jnp.broadcast_to(self.wave_speed, batch)
        self.walls = walls
        auto = not (_is_concrete(wave_speed) and not np.any(np.asarray(wave_speed)))
        if waves is False and auto:
            raise ValueError("waves=False needs wave_speed = 0 (a concrete zero)")
        self.waves = auto if waves is None else bool(waves)

    def replace(self, **changes) -> WaterParams:
        """A copy with some fields changed (checked like the constructor)."""
        names = ("spring", "damping", "force_offset", "dt", "wave_speed", "walls")
        d = {k: getattr(self, k) for k in names}
        if "wave_speed" not in changes:
            d["waves"] = self.waves
        d.update(changes)
        return WaterParams(**d)

    @property
    def omega(self):
        """Natural angular frequency of one vertex, sqrt(spring) (rad/s)."""
        return jnp.sqrt(self.spring)

    @property
    def zeta(self):
        """Damping ratio of one vertex, damping / (2 sqrt(spring))."""
        return self.damping / (2 * jnp.sqrt(self.spring))


def _params_from(s, c, o, h, w=None, walls: str = "reflecting") -> WaterParams:
    # Build without the constructor (values may be traced and already checked). w=None:
    # no wave term (wave_speed 0, switch off); any w: the wave term on, with c = w.
    p = object.__new__(WaterParams)
    object.__setattr__(p, "spring", s)
    object.__setattr__(p, "damping", c)
    object.__setattr__(p, "force_offset", o)
    object.__setattr__(p, "dt", h)
    object.__setattr__(p, "wave_speed", jnp.zeros_like(h) if w is None else w)
    object.__setattr__(p, "walls", walls)
    object.__setattr__(p, "waves", w is not None)
    return p


_PARAM_ERRORS = (
    "spring must be finite and > 0",
    "damping must be finite and >= 0",
    "force_offset must be finite",
    "dt must be finite and > 0",
    "damping * dt must be < 1 for a stable update; largest stable dt is "
    "min(1/damping, 2/sqrt(spring))",
    "dt * sqrt(spring) must be < 2 for a stable update; largest stable dt is "
    "min(1/damping, 2/sqrt(spring))",
    "wave_speed must be finite and >= 0",
    "dt * sqrt(spring + 8 wave_speed^2 / spacing^2) must be < 2 for a stable update (with no "
    "spring: the CFL limit wave_speed * dt / spacing < 1/sqrt(2)); largest stable dt is "
    "min(1/damping, 2/sqrt(spring + 8 wave_speed^2 / spacing^2))",
)


def _checked(p: WaterParams, mesh: Mesh | None = None) -> WaterParams:
    """The constructor's checks, for values only known inside jit (`eqx.branched_error_if`).

    With a ``mesh`` and the wave term on, also the wave term's stability limit (it needs the
    spacing). All checks hang on dt, which every step uses, so none is removed as dead code.
    """
    s, c, o, h, w = p.spring, p.damping, p.force_offset, p.dt, p.wave_speed
    if p.waves and mesh is not None:
        waves_unstable = h * jnp.sqrt(jnp.abs(s) + 8.0 * w * w / mesh.spacing**2) >= 2
    else:
        waves_unstable = jnp.zeros((), bool)
    bad = jnp.stack(
        jnp.broadcast_arrays(
            ~(jnp.isfinite(s) & (s > 0)),
            ~(jnp.isfinite(c) & (c >= 0)),
            ~jnp.isfinite(o),
            ~(jnp.isfinite(h) & (h > 0)),
            c * h >= 1,
            h * jnp.sqrt(jnp.abs(s)) >= 2,
            ~(jnp.isfinite(w) & (w >= 0)),
            waves_unstable,
        ),
        axis=-1,
    )
    index = jnp.argmax(bad, axis=-1)
    h = eqx.branched_error_if(h, jnp.any(bad, axis=-1), index, _PARAM_ERRORS)
    return _params_from(s, c, o, h, w if p.waves else None, p.walls)


def _check_waves_switch(p: WaterParams) -> None:
    """Refuse a concrete non-zero wave_speed whose wave term is switched off (tree_at)."""
    w = p.wave_speed
    if not p.waves and _is_concrete(w) and np.any(np.asarray(w)):
        raise ValueError(
            "wave_speed is non-zero but the wave term is off (WaterParams.waves is False): "
            "set wave_speed with WaterParams(...) or params.replace(wave_speed=...)"
        )


class WaterState(eqx.Module):
    """What evolves: per-vertex displacement from rest and velocity, both (V, 3)."""

    displacement: Float[Array, "V 3"]
    velocity: Float[Array, "V 3"]

    @classmethod
    def rest(cls, mesh: Mesh) -> WaterState:
        """The mesh at rest: zero displacement and velocity."""
        z = jnp.zeros_like(mesh.rest)
        return cls(displacement=z, velocity=z)


class Pushes(eqx.Module):
    """The Eq. 1 force sources of one step (or, with a leading axis, of every step).

    Attributes:
        points: (K, 3) or (T, K, 3) points of impact c_k (world units).
        normals: (K, 3) or (T, K, 3) unit surface normals n_k there.
        forces: (K,) or (T, K) force magnitudes F_k (newtons; mass 1 per vertex).
    """

    points: Float[Array, "*T K 3"]
    normals: Float[Array, "*T K 3"]
    forces: Float[Array, "*T K"]

    def __init__(self, points, normals, forces):
        ft = float_dtype()
        points = jnp.asarray(points, dtype=ft)
        normals = jnp.asarray(normals, dtype=ft)
        forces = jnp.asarray(forces, dtype=ft)
        if points.ndim not in (2, 3) or points.shape[-1] != 3:
            raise ValueError(f"Pushes.points must be (K, 3) or (T, K, 3); got {points.shape}")
        if normals.shape != points.shape:
            raise ValueError(
                f"Pushes.normals must have the shape of points {points.shape}; got {normals.shape}"
            )
        if forces.shape != points.shape[:-1]:
            raise ValueError(
                f"Pushes.forces must be {points.shape[:-1]} (one per point); got {forces.shape}"
            )
        for name, a in (("points", points), ("normals", normals), ("forces", forces)):
            if _is_concrete(a) and not np.isfinite(np.asarray(a)).all():
                raise ValueError(f"Pushes.{name} must be finite; got non-finite values")
        self.points, self.normals, self.forces = points, normals, forces

    @classmethod
    def none(cls) -> Pushes:
        """No pushes (K = 0)."""
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0,)))

    @classmethod
    def at(cls, points, forces, normals=None) -> Pushes:
        """Pushes at (K, 3) points with (K,) forces; normals default to +y."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        f = np.atleast_1d(np.asarray(forces, dtype=float))
        n = np.tile([0.0, 1.0, 0.0], (pts.shape[0], 1)) if normals is None else normals
        return cls(pts, n, f)

    @property
    def n_pushes(self) -> int:
        return int(self.points.shape[-2])

    @property
    def timed(self) -> bool:
        """True when the pushes have a leading time axis (T, K, ...)."""
        return self.points.ndim == 3


def _checked_pushes(p: Pushes) -> Pushes:
    ok = jnp.all(jnp.isfinite(p.points)) & jnp.all(jnp.isfinite(p.normals))
    ok = ok & jnp.all(jnp.isfinite(p.forces))
    pts = eqx.error_if(p.points, ~ok, "Pushes points, normals and forces must be finite")
    out = object.__new__(Pushes)
    object.__setattr__(out, "points", pts)
    object.__setattr__(out, "normals", p.normals)
    object.__setattr__(out, "forces", p.forces)
    return out


# ----------------------------------------------------------------------------- the kernel

Rows = tuple[Array, Array, Array, Array, Array, Array]


def _to_rows(state: WaterState) -> Rows:
    u, v = state.displacement, state.velocity
    return (u[:, 0], u[:, 1], u[:, 2], v[:, 0], v[:, 1], v[:, 2])


def _from_rows(rows: Rows) -> WaterState:
    ux, uy, uz, vx, vy, vz = rows
    return WaterState(
        displacement=jnp.stack([ux, uy, uz], axis=-1), velocity=jnp.stack([vx, vy, vz], axis=-1)
    )


def _push_velocity(px, py, pz, qk, nk, fk_dt):
    """Eq. 1 velocity change of one push at offset point qk (3,), normal nk (3,)."""
    dx, dy, dz = px - qk[0], py - qk[1], pz - qk[2]
    r2 = dx * dx + dy * dy + dz * dz
    tiny = r2 < _TINY_R2
    # F_v dt / |d| = F dt / ((1 + r2) sqrt(r2)) as one rsqrt, shared by x, y and z.
    w = 1.0 + r2
    s = fk_dt * lax.rsqrt(jnp.where(tiny, 1.0, r2) * w * w)
    ax = jnp.where(tiny, -nk[0] * fk_dt, dx * s)
    ay = jnp.where(tiny, -nk[1] * fk_dt, dy * s)
    az = jnp.where(tiny, -nk[2] * fk_dt, dz * s)
    return ax, ay, az


class _Rest(eqx.Module):
    """The three (V,) rest rows (x, y, z), and the grid the wave term needs (static).

    Indexes and unpacks like the tuple (x, y, z) it replaces."""

    x: Array
    y: Array
    z: Array
    shape: tuple[int, int] = eqx.field(static=True)
    spacing: float = eqx.field(static=True)

    def __getitem__(self, i):
        return (self.x, self.y, self.z)[i]

    def __iter__(self):
        return iter((self.x, self.y, self.z))

    def __len__(self) -> int:
        return 3


def _open_sides(shape: tuple[int, int], dtype) -> Array:
    """(nx, nz) count of each vertex's missing grid neighbours (0 inside, 1 on an edge, 2 at a
    corner), from iotas so that XLA computes it inside the loop that uses it."""
    ix = lax.broadcasted_iota(jnp.int32, shape, 0)
    iz = lax.broadcasted_iota(jnp.int32, shape, 1)
    n = (ix == 0).astype(dtype) + (ix == shape[0] - 1) + (iz == 0) + (iz == shape[1] - 1)
    return n


def _wave_velocity(params: WaterParams, rest: _Rest, uy: Array, vy: Array) -> Array:
    """v_y after the wave term, v_y + c^2 L(u_y) dt, with the walls of the module docstring.

    The grid is padded with zeros once, the 4 neighbours are slices of it, and each
    reflecting ghost (u_ghost = u_i) adds u_i back: in XLA's CPU program that is one small
    pad fusion plus the slices inside the update's loops (jnp.pad's edge mode was built
    from several concatenates, each its own loop; compare the programs with
    ``jax.jit(...).lower(...).compile().as_text()``).
    """
    nx, nz = rest.shape
    u = uy.reshape(nx, nz)
    g = lax.pad(u, jnp.zeros((), u.dtype), [(1, 1, 0), (1, 1, 0)])
    sides = _open_sides(rest.shape, u.dtype)
    lap = (g[2:, 1:-1] + g[:-2, 1:-1]) + (g[1:-1, 2:] + g[1:-1, :-2]) - (4.0 - sides) * u
    c = params.wave_speed
    dv = (c * c * params.dt / rest.spacing**2) * lap
    if params.walls == "absorbing":  # u_ghost = u - (h/c) v: -(c/h) v per missing neighbour
        dv = dv - (c * params.dt / rest.spacing) * sides * vy.reshape(nx, nz)
    return vy + dv.reshape(-1)


def _step_rows(
    params: WaterParams, rest: tuple[Array, Array, Array], rows: Rows, pushes: Pushes
) -> Rows:
    ux, uy, uz, vx, vy, vz = rows
    dt = params.dt
    k = pushes.points.shape[0]
    if k > 0:
        px, py, pz = rest[0] + ux, rest[1] + uy, rest[2] + uz
        q = pushes.points + params.force_offset * pushes.normals  # (K, 3)
        f_dt = pushes.forces * dt
        # One push per loop iteration (not unrolled): XLA then keeps each push's work in a
        # few small fused loops; unrolled, it split the step into many fusions that it also
        # spread over threads, which cost 2-8x on meshes of this size (benchmarks/).

        def body(i, v):
            ax, ay, az = _push_velocity(px, py, pz, q[i], pushes.normals[i], f_dt[i])
            return (v[0] + ax, v[1] + ay, v[2] + az)

        vx, vy, vz = lax.fori_loop(0, k, body, (vx, vy, vz))
    if params.waves:  # static: with c = 0 the paper's rule runs unchanged
        if not isinstance(rest, _Rest):
            raise ValueError(
                "the wave term needs the grid: pass rest as built by _rest_rows(mesh, dtype)"
            )
        vy = _wave_velocity(params, rest, uy, vy)
    ks = params.spring * dt
    damp = 1.0 - params.damping * dt
    vx = (vx - ux * ks) * damp
    vy = (vy - uy * ks) * damp
    vz = (vz - uz * ks) * damp
    return (ux + vx * dt, uy + vy * dt, uz + vz * dt, vx, vy, vz)


def _rest_rows(mesh: Mesh, dtype) -> _Rest:
    r = mesh.rest.astype(dtype)
    return _Rest(r[:, 0], r[:, 1], r[:, 2], tuple(mesh.shape), float(mesh.spacing))


def _check_state(mesh: Mesh, state: WaterState) -> None:
    v = mesh.n_vertices
    for name in ("displacement", "velocity"):
        shp = getattr(state, name).shape
        if shp != (v, 3):
            raise ValueError(f"WaterState.{name} must be ({v}, 3) for this mesh; got {shp}")


def step(params: WaterParams, mesh: Mesh, state: WaterState, pushes: Pushes) -> WaterState:
    """One step of the water, exactly the rule of docs/architecture.md (pure; jit, vmap and grad work).

    With ``params.wave_speed`` > 0, plus the wave term after the pushes (module docstring).

    Args:
        params: `WaterParams` (spring, damping, force_offset, dt, wave_speed, walls).
        mesh: the grid (`grid_mesh`).
        state: `WaterState` with (V, 3) displacement and velocity.
        pushes: `Pushes` with (K, 3) points and normals and (K,) forces; K may be 0.

    Returns:
        The next `WaterState`.
    """
    _check_state(mesh, state)
    if pushes.timed:
        raise ValueError(
            f"step takes the pushes of one step, (K, 3); got points {pushes.points.shape}. "
            "Use rollout for pushes with a time axis."
        )
    _check_waves_switch(params)
    leaves = (params.spring, params.damping, params.force_offset, params.dt, params.wave_speed)
    if params.waves and all(_is_concrete(v) and np.ndim(v) == 0 for v in leaves):
        # concrete: refuse here, naming the stable dt (the traced check cannot format it)
        _check_params_concrete(*leaves, spacing=mesh.spacing)
    params = _checked(params, mesh)
    pushes = _checked_pushes(pushes)
    dtype = state.displacement.dtype
    rows = _step_rows(params, _rest_rows(mesh, dtype), _to_rows(state), pushes)
    return _from_rows(rows)


class probe(eqx.Module):
    """A recorder for `rollout`: the displacement of chosen vertices along one axis.

    ``rollout(..., record=probe(indices))`` returns (n_out, len(indices)) values. Depth under a
    push is ``-probe(i)``: the y displacement of a pushed-down vertex is negative.

    Args:
        indices: vertex indices (int array or list).
        axis: 0 = x, 1 = y (default, height), 2 = z.
    """

    indices: Int[Array, " P"]
    axis: int = eqx.field(static=True, default=1)

    def __init__(self, indices, axis: int = 1):
        self.indices = jnp.atleast_1d(jnp.asarray(indices, dtype=jnp.int32))
        if axis not in (0, 1, 2):
            raise ValueError(f"probe axis must be 0, 1 or 2; got {axis}")
        self.axis = axis

    def rows(self, rows: Rows) -> Array:
        return rows[self.axis][self.indices]

    def __call__(self, state: WaterState) -> Array:
        return state.displacement[self.indices, self.axis]


def _record_rows(record, rows: Rows):
    if record is None:
        return None
    if isinstance(record, probe):
        return record.rows(rows)
    if isinstance(record, str):  # "state"
        return _from_rows(rows)
    return record(_from_rows(rows))


def rollout(
    params: WaterParams,
    mesh: Mesh,
    state: WaterState,
    pushes: Pushes,
    n_steps: int | None = None,
    *,
    record: str | probe | Callable[[WaterState], Any] | None = None,
    every: int = 1,
) -> tuple[WaterState, Any]:
    """Run `step` n_steps times under `lax.scan` (jit-compiled; vmap and grad work).

    Args:
        params, mesh, state: as for `step`.
        pushes: fixed `Pushes` (K, 3) applied every step, or timed pushes (T, K, 3) with
            one entry per step (then n_steps defaults to T and must equal it).
        n_steps: number of steps (static int >= 0).
        record: what to keep after every ``every`` steps: None (nothing), "state" (the whole
            trajectory as a `WaterState` with a leading axis), a `probe` (chosen vertices,
            cheap), or a function of the `WaterState` returning a pytree. Pass the same
            function object between calls to reuse the compiled code.
        every: record after every this many steps; n_steps must be a multiple of it.

    Returns:
        (final state, records), records with a leading axis of n_steps // every (None when
        record is None).
    """
    _check_state(mesh, state)
    if pushes.timed:
        t = pushes.points.shape[0]
        if n_steps is None:
            n_steps = t
        elif n_steps != t:
            raise ValueError(
                f"n_steps ({n_steps}) must equal the time axis of the timed pushes ({t})"
            )
    if n_steps is None:
        raise ValueError("n_steps is required for fixed pushes (an int >= 0)")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 0:
        raise ValueError(f"n_steps must be an int >= 0; got {n_steps!r}")
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise ValueError(f"every must be an int >= 1; got {every!r}")
    if n_steps % every:
        raise ValueError(f"n_steps ({n_steps}) must be a multiple of every ({every})")
    if isinstance(record, str) and record != "state":
        raise ValueError(f"record must be None, 'state', a probe or a function; got {record!r}")
    # Concrete parameters are checked here, in Python, so the compiled rollout carries no
    # error callbacks (programs with callbacks stay out of JAX's persistent compile cache).
    # Traced ones (inside the caller's jit, vmap or grad) are checked inside, by error_if.
    _check_waves_switch(params)
    leaves = (params.spring, params.damping, params.force_offset, params.dt, params.wave_speed)
    concrete = all(_is_concrete(v) and np.ndim(v) == 0 for v in leaves)
    if concrete:
        _check_params_concrete(*leaves, spacing=mesh.spacing if params.waves else None)
    push_arrays = (pushes.points, pushes.normals, pushes.forces)
    concrete_pushes = all(_is_concrete(a) for a in push_arrays)
    if concrete_pushes and not all(np.isfinite(np.asarray(a)).all() for a in push_arrays):
        raise ValueError("Pushes points, normals and forces must be finite")
    traced_checks = not (concrete and concrete_pushes)
    return _rollout(params, mesh, state, pushes, int(n_steps), record, int(every), traced_checks)


# Vertices of the water-only rule never interact (each sees the same push points), so for
# records that split by vertex the rollout runs block by block: every block of this many
# vertices is scanned through all steps while its state stays in the CPU cache. It gives
# the same numbers as scanning the whole mesh step by step, a few times faster on large grids.
# The wave term couples neighbours, so with it on the whole mesh is scanned step by step.
_BLOCK = 4096


def _scan_rows(params, rest, rows0, pushes, n_out, every, record):
    """Scan the row-layout step over time; record(rows) after every ``every`` steps."""
    if pushes.timed:
        xs = jax.tree_util.tree_map(lambda a: a.reshape((n_out, every) + a.shape[1:]), pushes)

        def inner(rows, p):
            return _step_rows(params, rest, rows, p), None
    else:
        xs = None

        def inner(rows, _):
            return _step_rows(params, rest, rows, pushes), None

    def outer(rows, p):
        rows, _ = lax.scan(inner, rows, p, length=every)
        return rows, record(rows)

    return lax.scan(outer, rows0, xs, length=n_out)


@eqx.filter_jit
def _rollout(params, mesh, state, pushes, n_steps, record, every, traced_checks=True):
    if traced_checks:
        params = _checked(params, mesh)
        pushes = _checked_pushes(pushes)
    dtype = state.displacement.dtype
    rest = _rest_rows(mesh, dtype)
    rows0 = _to_rows(state)
    n_out = n_steps // every
    v = rows0[0].shape[0]
    by_vertex = (
        record is None
        or isinstance(record, probe)
        or (isinstance(record, str) and record == "state")
    )
    if not by_vertex or v <= _BLOCK or params.waves:
        rows, recs = _scan_rows(
            params, rest, rows0, pushes, n_out, every, lambda r: _record_rows(record, r)
        )
        return _from_rows(rows), recs

    nb = -(-v // _BLOCK)
    pad = nb * _BLOCK - v

    def split(a):
        return jnp.pad(a, (0, pad)).reshape(nb, _BLOCK)

    def merge(a):  # (nb, ..., _BLOCK) -> (..., V)
        a = jnp.moveaxis(a, 0, -2)
        return a.reshape(a.shape[:-2] + (nb * _BLOCK,))[..., :v]

    if isinstance(record, probe):  # every block records the probes' slots; merged below
        owner = record.indices // _BLOCK
        local = record.indices % _BLOCK
        block_record = lambda r: r[record.axis][local]
    elif record is None:
        block_record = lambda r: None
    else:
        block_record = lambda r: jnp.stack(r)

    def one_block(args):
        rest_b, rows_b = args
        return _scan_rows(params, rest_b, rows_b, pushes, n_out, every, block_record)

    blocks = (tuple(map(split, rest)), tuple(map(split, rows0)))
    rows_b, recs_b = lax.map(one_block, blocks)
    rows = tuple(merge(r) for r in rows_b)
    if isinstance(record, probe):  # recs_b (nb, n_out, P): each probe from its own block
        recs = recs_b[owner, :, jnp.arange(owner.shape[0])].T
    elif record is None:
        recs = None
    else:  # (nb, n_out, 6, _BLOCK) -> the (n_out, V, 3) trajectory
        full = merge(jnp.moveaxis(recs_b, -2, 1))  # (6, n_out, V)
        recs = _from_rows(tuple(full[i] for i in range(6)))
    return _from_rows(rows), recs


def positions(mesh: Mesh, state: WaterState) -> Float[Array, "V 3"]:
    """Deformed vertex positions rest + displacement, (V, 3) (no waves)."""
    return mesh.rest.astype(state.displacement.dtype) + state.displacement


def energy(params: WaterParams, state: WaterState, mesh: Mesh | None = None) -> Float[Array, ""]:
    """Mechanical energy sum 0.5 |v|^2 + 0.5 spring |u|^2 over vertices (mass 1 each).

    With a ``mesh`` and the wave term on, plus the wave term's potential
    0.5 c^2 sum over grid edges (u_y difference / spacing)^2 (reflecting walls add nothing).
    """
    u, v = state.displacement, state.velocity
    e = 0.5 * jnp.sum(v * v) + 0.5 * params.spring * jnp.sum(u * u)
    if mesh is not None and params.waves:
        h = u[:, 1].reshape(mesh.shape)
        grad2 = jnp.sum(jnp.diff(h, axis=0) ** 2) + jnp.sum(jnp.diff(h, axis=1) ** 2)
        e = e + 0.5 * params.wave_speed**2 * grad2 / mesh.spacing**2
    return e
