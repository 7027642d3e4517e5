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
vertex, shared by the three components. Pushes run in a fori_loop; `rollout` scans the whole
mesh step by step and converts to rows once.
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

from . import _checks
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
    ``spacing`` (the mesh's, world units) is needed only when wave_speed > 0. With spring,
    damping and wave_speed all 0 nothing limits dt: the answer is inf.

    Raises:
        ValueError naming the parameter: spring, damping or wave_speed not a finite number
        >= 0, spacing not finite and > 0, or a value that overflows or underflows the dtype
        that runs (`float_dtype`, as `WaterParams` checks them). TypeError: not a number.
    """
    ft = float_dtype()
    s = _stable_dt_arg("spring", spring, "per second squared", ft)
    c = _stable_dt_arg("damping", damping, "per second", ft)
    w = _stable_dt_arg("wave_speed", wave_speed, "world units per second", ft)
    h = None if spacing is None else _stable_dt_arg("spacing", spacing, "world units", ft, 0.0)
    if w > 0 and h is None:
        raise ValueError("largest_stable_dt needs the mesh spacing when wave_speed > 0")
    # sqrt(spring + 8 (c / h)^2) without squaring: c / h may be large (1e30 / 1e-30)
    root = math.sqrt(s) if w == 0 else math.hypot(math.sqrt(s), math.sqrt(8.0) * (w / h))
    limits = [2.0 / root] if root > 0 else []
    if c > 0:
        limits.append(1.0 / c)
    out = min(limits) if limits else math.inf
    if not out > 0:
        raise ValueError(
            f"wave_speed / spacing = {w!r} / {h!r} is too large: the stability limit "
            "2 / sqrt(spring + 8 wave_speed^2 / spacing^2) underflows to 0"
        )
    return out


def _stable_dt_arg(name: str, value, unit: str, dtype, above: float | None = None) -> float:
    """One argument of `largest_stable_dt` as a float: a finite number >= 0 (> ``above``
    when given) that survives the cast to ``dtype``; else an error naming it."""
    allowed = "finite and >= 0" if above is None else f"finite and > {above:g}"
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim != 0:
        raise TypeError(f"{name} must be a number ({allowed}, {unit}); got {value!r}")
    v = float(a)
    ok = v >= 0 if above is None else v > above
    if not (math.isfinite(v) and ok):
        raise ValueError(f"{name} must be {allowed} ({unit}); got {value!r}")
    _checks.in_dtype(name, v, dtype, unit)
    return v


_RULES = (  # name, unit, the allowed range (for the message), test on float64 values
    ("spring", "per second squared", "finite and > 0", lambda x: np.isfinite(x) & (x > 0)),
    ("damping", "per second", "finite and >= 0", lambda x: np.isfinite(x) & (x >= 0)),
    ("force_offset", "world units", "finite", np.isfinite),
    ("dt", "seconds", "finite and > 0", lambda x: np.isfinite(x) & (x > 0)),
    (
        "wave_speed",
        "world units per second",
        "finite and >= 0",
        lambda x: np.isfinite(x) & (x >= 0),
    ),
)


def _check_params_concrete(spring, damping, force_offset, dt, wave_speed=0.0, spacing=None) -> None:
    """The parameter checks on concrete values (scalars or batches, elementwise), in the
    dtype that runs: each value is checked after its cast to `float_dtype` (_checks.in_dtype),
    so a value that overflows, underflows or turns subnormal there is refused by name."""
    ft = float_dtype()
    cast = []
    for (name, unit, allowed, ok), v in zip(
        _RULES, (spring, damping, force_offset, dt, wave_speed)
    ):
        try:
            w = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a number ({unit}); got {v!r}") from None
        good = ok(w)
        if not np.all(good):
            raise ValueError(f"{name} must be {allowed} ({unit}); got {_checks._first(w, ~good)}")
        cast.append(_checks.in_dtype(name, w, ft, unit).astype(np.float64))
    try:
        s, c, _, h, w = np.broadcast_arrays(*cast)
    except ValueError:
        shapes = ", ".join(f"{n} {np.shape(x)}" for (n, *_), x in zip(_RULES, cast))
        raise ValueError(f"WaterParams batches must broadcast together; got {shapes}") from None
    if np.any(h < _checks.MIN_DT):
        raise ValueError(
            f"dt must be >= {_checks.MIN_DT:g} seconds (below it a step moves nothing in "
            f"float32); got {_checks._first(h, h < _checks.MIN_DT)}"
        )
    bad = c * h >= 1.0
    if bad.any():
        i = _at(bad)
        raise ValueError(
            f"damping * dt must be < 1 for a stable update; got damping={c[i]:.6g} * dt={h[i]:.6g}"
            f" = {c[i] * h[i]:.4g}{_where(bad, i)}. The largest stable dt for spring={s[i]:.6g}, "
            f"damping={c[i]:.6g} is {largest_stable_dt(s[i], c[i]):.6g} s (exclusive)."
        )
    bad = h * np.sqrt(s) >= 2.0
    if bad.any():
        i = _at(bad)
        raise ValueError(
            f"dt * sqrt(spring) must be < 2 for a stable update; got dt={h[i]:.6g} * "
            f"sqrt({s[i]:.6g}) = {h[i] * math.sqrt(s[i]):.4g}{_where(bad, i)}. The largest stable "
            f"dt for spring={s[i]:.6g}, damping={c[i]:.6g} is {largest_stable_dt(s[i], c[i]):.6g} s"
            " (exclusive)."
        )
    if spacing is None or not np.any(w):
        return
    bad = h * np.sqrt(s + 8.0 * w * w / spacing**2) >= 2.0
    if bad.any():
        i = _at(bad)
        courant = w[i] * h[i] / spacing
        raise ValueError(
            f"dt * sqrt(spring + 8 wave_speed^2 / spacing^2) must be < 2 for a stable update "
            f"(with no spring: the CFL limit wave_speed * dt / spacing < 1/sqrt(2) = 0.7071); "
            f"got wave_speed={w[i]:.6g} * dt={h[i]:.6g} / spacing={spacing:.6g} = {courant:.4g}"
            f"{_where(bad, i)}. The largest stable dt for spring={s[i]:.6g}, damping={c[i]:.6g}, "
            f"wave_speed={w[i]:.6g} on this mesh is "
            f"{largest_stable_dt(s[i], c[i], w[i], spacing):.6g} s (exclusive)."
        )


def _at(bad: np.ndarray) -> tuple:
    return tuple(int(j) for j in np.argwhere(bad)[0]) if bad.ndim else ()


def _where(bad: np.ndarray, i: tuple) -> str:
    return f" (batch index {i if len(i) > 1 else i[0]})" if i else ""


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
        if _is_concrete(forces) and forces.size:
            big = np.abs(np.asarray(forces)) > _checks.MAX_PUSH_FORCE
            if big.any():
                raise ValueError(
                    f"Pushes.forces must be at most {_checks.MAX_PUSH_FORCE:g} newtons in size; "
                    f"got {_checks._first(np.asarray(forces), big)}"
                )
        if _is_concrete(normals) and normals.size:
            length = np.linalg.norm(np.asarray(normals, np.float64), axis=-1)
            off = np.abs(length - 1.0) > 1e-3
            if off.any():
                raise ValueError(
                    "Pushes.normals must be unit vectors (the surface normal n_k of Eq. 1; the "
                    f"offset point is c_k + offset * n_k); got length {_checks._first(length, off)}"
                )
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


def _check_state(mesh: Mesh | None, state: WaterState, finite: bool = True) -> None:
    """The state's shapes, (V, 3) for the mesh (without one: displacement (V, 3) and velocity
    like it; static, so also under jit), and with ``finite`` its values when concrete."""
    if mesh is None:
        shp = jnp.shape(state.displacement)
        if len(shp) != 2 or shp[1] != 3:
            raise ValueError(f"WaterState.displacement must be (V, 3); got {shp}")
        v, want = shp[0], "like displacement"
    else:
        v, want = mesh.n_vertices, "for this mesh"
    for name in ("displacement", "velocity"):
        a = getattr(state, name)
        shp = jnp.shape(a)
        if shp != (v, 3):
            raise ValueError(f"WaterState.{name} must be ({v}, 3) {want}; got {shp}")
        if finite and _is_concrete(a):
            bad = ~np.isfinite(np.asarray(a))
            if bad.any():
                i = int(np.argwhere(bad)[0, 0])
                raise ValueError(
                    f"WaterState.{name} must be finite; vertex {i} is {np.asarray(a)[i].tolist()}"
                )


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
        if _is_concrete(indices):  # checked against the mesh again where it meets one (rollout)
            indices = _checks.check_index("probe indices", indices, 2**31 - 1)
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
    if n_steps > _checks.MAX_STEPS:
        raise ValueError(f"n_steps must be at most {_checks.MAX_STEPS:.0e}; got {n_steps!r}")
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
    if isinstance(record, probe) and _is_concrete(record.indices):
        _checks.check_index("probe indices", np.asarray(record.indices), mesh.n_vertices)
    n_steps, every = int(n_steps), int(every)
    _check_record_memory(mesh, state, record, n_steps // every, n_steps)
    traced_checks = not (concrete and concrete_pushes)
    if traced_checks or not _is_concrete(state.displacement) or not _is_concrete(state.velocity):
        # inside the caller's jit, vmap or grad: one scan (no Python loop, no guard)
        return _rollout(params, mesh, state, pushes, n_steps, record, every, traced_checks)
    return _guarded_rollout(params, mesh, state, pushes, n_steps, record, every)


def _check_record_memory(mesh: Mesh, state: WaterState, record, n_out: int, n_steps: int):
    """Refuse up front a record that cannot fit in memory (it is returned whole)."""
    item = np.dtype(state.displacement.dtype).itemsize
    if isinstance(record, str):
        per, what, fix = 6 * mesh.n_vertices, "record='state'", "record a probe"
    elif isinstance(record, probe):
        per, what, fix = int(record.indices.shape[0]), "record=probe(...)", "record fewer"
    else:
        return
    _checks.check_memory(
        float(n_out) * per * item,
        f"rollout(..., {n_steps}, {what}, every={n_steps // max(n_out, 1)})",
        f"{fix}, record every k-th step (every=k), or run fewer steps",
    )


# A concrete rollout runs in chunks of about this many vertex-steps (a few tenths of a second
# on one CPU core), one compiled call each: between chunks Python sees Ctrl-C and the guard
# checks that the state is finite. Chunks give the same numbers bit for bit (the same
# compiled step; tests/test_guard.py) and cost a few per cent (benchmarks/bench_guard.py).
_CHUNK_WORK = 2**25


def _chunk_steps(n_vertices: int, every: int) -> int:
    """Steps per chunk: a whole number of records, about _CHUNK_WORK vertex-steps."""
    return max(every, _CHUNK_WORK // max(n_vertices, 1) // every * every)


@eqx.filter_jit
def _all_finite(state: WaterState):
    return jnp.all(jnp.isfinite(state.displacement)) & jnp.all(jnp.isfinite(state.velocity))


def _slice_pushes(pushes: Pushes, t0: int, t1: int) -> Pushes:
    if not pushes.timed:
        return pushes
    out = object.__new__(Pushes)
    for name in ("points", "normals", "forces"):
        object.__setattr__(out, name, getattr(pushes, name)[t0:t1])
    return out


def _guarded_rollout(params, mesh, state, pushes, n_steps, record, every):
    """`_rollout` in chunks of `_chunk_steps`, each checked finite; records concatenated."""
    chunk = _chunk_steps(mesh.n_vertices, every)
    done, recs = 0, []
    while True:
        n = min(chunk, n_steps - done)
        p = _slice_pushes(pushes, done, done + n)
        new, r = _rollout(params, mesh, state, p, n, record, every, False)
        if not bool(_all_finite(new)):
            k = done + _first_bad_step(params, mesh, state, p, n)
            raise _checks.NonFiniteError(
                f"rollout: the water became non-finite (NaN or inf) at step {k} of {n_steps} "
                f"(t = {k * float(params.dt):.6g} s); likely cause: "
                f"{_water_cause(params, pushes)}",
                step=k,
            )
        state, done = new, done + n
        recs.append(r)
        if done >= n_steps:
            break
    if record is None:
        return state, None
    if len(recs) == 1:
        return state, recs[0]
    return state, jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *recs)


@eqx.filter_jit
def _finite_steps(params, mesh, state, pushes, n):
    """(n,) bool: whether the state after each step is finite (the guard's locator)."""
    rest = _rest_rows(mesh, state.displacement.dtype)

    def body(rows, p):
        rows = _step_rows(params, rest, rows, pushes if p is None else p)
        return rows, jnp.all(jnp.stack([jnp.all(jnp.isfinite(r)) for r in rows]))

    xs = pushes if pushes.timed else None
    _, ok = lax.scan(body, _to_rows(state), xs, length=n)
    return ok


def _first_bad_step(params, mesh, state, pushes, n) -> int:
    """The 1-based step after which the state is first non-finite (run only on failure)."""
    k = _checks.first_nonfinite(_finite_steps(params, mesh, state, pushes, n))
    return n if k is None else k + 1


def _water_cause(params: WaterParams, pushes: Pushes) -> str:
    """A likely cause of a non-finite water state, for the guard's message."""
    s, c, h = float(params.spring), float(params.damping), float(params.dt)
    f = np.abs(np.asarray(pushes.forces, np.float64))
    fmax = float(f.max()) if f.size else 0.0
    ratio = h * math.sqrt(s) / 2.0
    if fmax * h * h > 1e3:
        return (
            f"pushes of up to {fmax:.4g} N move a vertex by about F dt^2 = {fmax * h * h:.3g} "
            "world units in one step; use smaller forces"
        )
    if ratio > 0.95 or c * h > 0.95:
        return (
            f"dt = {h:.6g} s is close to the stability limit {largest_stable_dt(s, c):.6g} s "
            "(float32 rounding can cross it); use a smaller dt"
        )
    return (
        "the starting state or the pushes drive values beyond the float range; check them "
        f"(largest push {fmax:.4g} N, spring {s:.6g}, damping {c:.6g}, dt {h:.6g})"
    )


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
    rows, recs = _scan_rows(
        params, rest, rows0, pushes, n_out, every, lambda r: _record_rows(record, r)
    )
    return _from_rows(rows), recs


def positions(mesh: Mesh, state: WaterState) -> Float[Array, "V 3"]:
    """Deformed vertex positions rest + displacement, (V, 3) (no waves)."""
    return mesh.rest.astype(state.displacement.dtype) + state.displacement


def energy(params: WaterParams, state: WaterState, mesh: Mesh | None = None) -> Float[Array, ""]:
    """Mechanical energy sum 0.5 |v|^2 + 0.5 spring |u|^2 over vertices (mass 1 each).

    With a ``mesh`` and the wave term on, plus the wave term's potential
    0.5 c^2 sum over grid edges (u_y difference / spacing)^2 (reflecting walls add nothing).

    Raises:
        ValueError: displacement and velocity are not both (V, 3), with V the mesh's vertex
        count when a mesh is given.
    """
    _check_state(mesh, state, finite=False)  # shapes only: a diverged state's energy is NaN
    u, v = state.displacement, state.velocity
    e = 0.5 * jnp.sum(v * v) + 0.5 * params.spring * jnp.sum(u * u)
    if mesh is not None and params.waves:
        h = u[:, 1].reshape(mesh.shape)
        grad2 = jnp.sum(jnp.diff(h, axis=0) ** 2) + jnp.sum(jnp.diff(h, axis=1) ** 2)
        e = e + 0.5 * params.wave_speed**2 * grad2 / mesh.spacing**2
    return e
