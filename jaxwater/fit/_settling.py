"""Settling tests: scripted full-mesh rollouts whose probe curve the fit matches.

Part of `jaxwater.fit` (owned by the fitting issue). Physics only, no rendering imports.

A test is a push of a body of ``mass`` at the pool centre (Eq. 2: F_w = m g) on the whole
mesh, and the probe is the depth (positive = down) of the vertex under it over time:

- ``landing``: the push is switched on at t = 0 on the mesh at rest.
- ``release``: the mesh starts at its resting sag under the push, which is removed at t = 0.
- ``impact``: one impulse m * speed delivered in the first step (the paper's project adds
  |m (n . v_rel)| once when a collision starts), then nothing.

The push point is either ``fixed`` at the rest surface (the offset point stays at height
force_offset, so a vertex that sinks moves away from it), or ``recast`` every step on the
deformed surface like the paper's project (ray cast straight down, push at hit point, along
the hit normal), which keeps the vertex at distance force_offset from the offset point.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._mesh import Mesh, float_dtype, grid_mesh, surface_at
from .._water import (
    _TINY_R2,
    Pushes,
    WaterParams,
    WaterState,
    _check_params_concrete,
    _checked,
    _from_rows,
    _params_from,
    _rest_rows,
    _step_rows,
    _to_rows,
)

__all__ = ["KINDS", "PUSH_MODES", "SettlingTest", "probe_curve"]

KINDS = ("landing", "release", "impact")
PUSH_MODES = ("fixed", "recast")
GRAVITY = 9.81
# Relaxation iterations for the resting state under a push (the release test's start).
_RELAX_ITERS = 200


class SettlingTest(eqx.Module):
    """A scripted settling test on the full mesh (all fields static).

    Attributes:
        kind: "landing", "release" or "impact".
        mass: body mass (kg); the push is m * gravity newtons (Eq. 2).
        duration: length of the recorded curve (seconds); must exceed the settling time.
        push: "fixed" (push point at the rest surface) or "recast" (re-cast every step).
        speed: impact speed (world units per second) for "impact": impulse = mass * speed.
        pool: (size_x, size_z) of the grid (world units), the paper's (15, 20) by default.
        spacing: grid spacing (world units), the paper's 0.5 by default.
    """

    kind: str = eqx.field(static=True, default="landing")
    mass: float = eqx.field(static=True, default=2.0)
    duration: float = eqx.field(static=True, default=6.0)
    push: str = eqx.field(static=True, default="fixed")
    speed: float = eqx.field(static=True, default=3.0)
    pool: tuple[float, float] = eqx.field(static=True, default=(15.0, 20.0))
    spacing: float = eqx.field(static=True, default=0.5)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"test kind must be one of {', '.join(KINDS)}; got {self.kind!r}")
        if self.push not in PUSH_MODES:
            raise ValueError(f"test push must be one of {', '.join(PUSH_MODES)}; got {self.push!r}")
        if self.kind == "release" and self.push == "recast":
            # At a vertex the re-cast hit normal jumps between the triangles around it, so
            # the resting state under a re-cast push is a 2-cycle, not a unique start.
            raise ValueError(
                "test push 'recast' is for landing and impact; a release starts from the "
                "resting state under a fixed push point (use push = 'fixed')"
            )
        for name in ("mass", "duration", "speed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"test {name} must be a finite number; got {v!r}")
            if v <= 0:
                raise ValueError(f"test {name} must be > 0; got {v!r}")

    @property
    def force(self) -> float:
        """The body's weight push m g (newtons, Eq. 2)."""
        return float(self.mass * GRAVITY)

    def mesh(self) -> Mesh:
        """The test's grid (the paper's pool by default)."""
        return grid_mesh(self.pool, self.spacing)

    def n_steps(self, dt: float) -> int:
        """Steps that cover ``duration`` at step ``dt`` (seconds)."""
        return max(2, int(math.ceil(self.duration / float(dt) - 1e-9)))


def _landing_pushes(force) -> Pushes:
    return Pushes.at([[0.0, 0.0, 0.0]], [force])


def _recast_pushes(mesh: Mesh, state: WaterState, force) -> Pushes:
    """The paper's project: ray cast down at the body's (x, z) = (0, 0), push at hit point."""
    pos = mesh.rest.astype(state.displacement.dtype) + state.displacement
    h, n = surface_at(mesh, pos, jnp.zeros(1), jnp.zeros(1))
    pts = jnp.stack([jnp.zeros(1), h, jnp.zeros(1)], axis=-1)
    return Pushes(pts, n, jnp.full((1,), force))


def _resting_state(params: WaterParams, mesh: Mesh, push: str, force) -> WaterState:
    """The resting state under the push: spring u = (Eq. 1 acceleration at u), per vertex.

    Each vertex rests where the spring balances Eq. 1; this is found by damped fixed-point
    relaxation u <- (1 - h) u + h a(u) / spring (a(u): the push velocity of one step / dt),
    differentiable in the parameters. h = 0.5 converges for every stable box we allow (the
    Eq. 1 force falls as the vertex moves away, so the map has slope in (-1, 0]).
    """
    zero = WaterState.rest(mesh)
    # One spring-free, undamped step of unit dt from zero velocity gives v = a(u) exactly;
    # built without the constructor because dt = 1 is outside the stable range on purpose.
    unit = _params_from(
        jnp.zeros_like(params.spring),
        jnp.zeros_like(params.damping),
        params.force_offset,
        jnp.ones_like(params.dt),
    )
    rest = _rest_rows(mesh, zero.displacement.dtype)

    def accel(u):
        st = WaterState(displacement=u, velocity=jnp.zeros_like(u))
        pushes = _landing_pushes(force) if push == "fixed" else _recast_pushes(mesh, st, force)
        return _from_rows(_step_rows(unit, rest, _to_rows(st), pushes)).velocity

    def body(_, u):
        return 0.5 * u + 0.5 * accel(u) / params.spring

    u = lax.fori_loop(0, _RELAX_ITERS, body, zero.displacement)
    return WaterState(displacement=u, velocity=jnp.zeros_like(u))


def _recast_rollout(params, mesh, state, force_fn, n_steps, idx, checked):
    # The pushes are made here from the (finite) state, so only the parameters need checks.
    params = _checked(params) if checked else params
    rest = _rest_rows(mesh, state.displacement.dtype)

    def body(st, i):
        pushes = _recast_pushes(mesh, st, force_fn(i))
        st = _from_rows(_step_rows(params, rest, _to_rows(st), pushes))
        return st, st.displacement[idx, 1]

    _, ys = lax.scan(body, state, jnp.arange(n_steps))
    return ys


def _tangent_rows(p4, dp4, rest, rows, drows, f, df):
    """The tangent of one DESIGN.md step with one push at (0, 0, 0), normal up (hand-derived).

    p4 = (spring, damping, force_offset, dt) and their tangents dp4; rows / drows: the six
    (V,) state rows before the step and their tangents (any leading batch axes); f, df: the
    push force (newtons) and its tangent, or None for no push. Mirrors `_water._step_rows`
    and `_push_velocity` term by term (product rule). Returns the tangent rows after the step.
    """
    s, c, o, h = p4
    ds, dc, do, dh = dp4
    ux, uy, uz, vx, vy, vz = rows
    dux, duy, duz, dvx, dvy, dvz = drows
    if f is not None:
        # d = p - q with q = (0, force_offset, 0); Eq. 1 adds d * sc to the velocity, with
        # sc = F dt / ((1 + r^2) |d|), or -normal F dt where |d| is tiny. The primal term is
        # written out beside its tangent rather than taken from `_push_velocity`: that way
        # XLA shares one rsqrt between them (with the call, a fit took 0.23 s, not 0.17 s).
        dx, dy, dz = rest[0] + ux, rest[1] + uy - o, rest[2] + uz
        ddx, ddy, ddz = dux, duy - do, duz
        r2 = dx * dx + dy * dy + dz * dz
        dr2 = 2.0 * (dx * ddx + dy * ddy + dz * ddz)
        tiny = r2 < _TINY_R2
        r2s = jnp.where(tiny, 1.0, r2)
        w = 1.0 + r2
        g = lax.rsqrt(r2s * w * w)
        dg = g * (-0.5 * jnp.where(tiny, 0.0, dr2) / r2s - dr2 / w)
        f_dt, df_dt = f * h, df * h + f * dh
        sc, dsc = f_dt * g, df_dt * g + f_dt * dg
        vx = vx + jnp.where(tiny, 0.0, dx * sc)
        vy = vy + jnp.where(tiny, -f_dt, dy * sc)
        vz = vz + jnp.where(tiny, 0.0, dz * sc)
        dvx = dvx + jnp.where(tiny, 0.0, ddx * sc + dx * dsc)
        dvy = dvy + jnp.where(tiny, -df_dt, ddy * sc + dy * dsc)
        dvz = dvz + jnp.where(tiny, 0.0, ddz * sc + dz * dsc)
    ks, dks = s * h, ds * h + s * dh
    damp, ddamp = 1.0 - c * h, -(dc * h + c * dh)
    out_u, out_v = [], []
    for u, du, v, dv in ((ux, dux, vx, dvx), (uy, duy, vy, dvy), (uz, duz, vz, dvz)):
        a = v - u * ks
        vn = a * damp
        dvn = (dv - du * ks - u * dks) * damp + a * ddamp
        out_u.append(du + dvn * h + vn * dh)
        out_v.append(dvn)
    return (*out_u, *out_v)


@functools.lru_cache(maxsize=64)
def _fixed_probe_fn(n_steps: int, idx: int, pushed: bool):
    """The fixed-push full-mesh probe rollout, with a forward-sensitivity JVP.

    Returns f(p4, rest, rows0, forces) -> (n_steps,) y displacement of vertex ``idx`` after
    each step. p4 = (spring, damping, force_offset, dt); rest: the mesh's three (V,) rest
    rows (data: their tangent is ignored); rows0: the six (V,) starting rows;
    forces: (n_steps,) push force per step (one push at the centre, normal up; unused when
    ``pushed`` is False). The primal is `_step_rows`, the water kernel itself. Its JVP runs
    the state and its tangents through the steps together in one scan (`_tangent_rows`):
    the generic rule of the scan costs ~2x more per Jacobian on the paper pool (its
    tangent loops re-derive the primal step several times over; benchmarks/bench_fit.py).
    """

    def pushes_of(p4, f):
        if not pushed:
            return Pushes.none()
        pt = jnp.zeros((1, 3), p4.dtype)
        return Pushes(pt, pt.at[0, 1].set(1.0), f[None])

    def params_of(p4):
        return _params_from(p4[0], p4[1], p4[2], p4[3])

    @jax.custom_jvp
    def run(p4, rs, rows0, forces):
        prm = params_of(p4)

        def body(rows, f):
            rows = _step_rows(prm, rs, rows, pushes_of(p4, f))
            return rows, rows[1][idx]

        return lax.scan(body, rows0, forces, length=n_steps)[1]

    @run.defjvp
    def _jvp(primals, tangents):
        p4, rs, rows0, forces = primals
        dp4, _, drows0, dforces = tangents
        prm = params_of(p4)
        pp, dpp = tuple(p4[i] for i in range(4)), tuple(dp4[i] for i in range(4))

        def body(carry, fs):
            rows, drows = carry
            f, df = fs if pushed else (None, None)
            drows = _tangent_rows(pp, dpp, rs, rows, drows, f, df)
            rows = _step_rows(prm, rs, rows, pushes_of(p4, fs[0]))
            return (rows, drows), (rows[1][idx], drows[1][idx])

        _, (ys, dys) = lax.scan(body, (rows0, drows0), (forces, dforces), length=n_steps)
        return ys, dys

    return run


def _probe_rollout(params, mesh, state0, forces, n_steps, idx, checked):
    """The y displacement of vertex idx after each step under one fixed push at the centre
    (normal up) of ``forces`` (n_steps,) newtons, or none (forces None); full mesh."""
    if checked:
        params = _checked(params)
    ft = state0.displacement.dtype
    leaves = (params.spring, params.damping, params.force_offset, params.dt)
    p4 = jnp.stack([jnp.asarray(v, ft) for v in leaves])
    pushed = forces is not None
    forces = jnp.zeros((n_steps,), ft) if forces is None else jnp.asarray(forces, ft)
    fn = _fixed_probe_fn(int(n_steps), int(idx), pushed)
    rows0 = _to_rows(state0)
    return fn(p4, _rest_rows(mesh, ft), rows0, jnp.broadcast_to(forces, (n_steps,)))


def probe_curve(
    test: SettlingTest,
    params: WaterParams,
    mesh: Mesh | None = None,
    n_steps=None,
    *,
    checked: bool = True,
):
    """The test's probe curve: depth of the vertex under the push over time, full mesh.

    Args:
        test: the `SettlingTest`.
        params: `WaterParams` (may be traced: jit, vmap and grad work).
        mesh: the grid (default ``test.mesh()``).
        n_steps: steps to run (static int; default ``test.n_steps(params.dt)``, which needs a
            concrete dt).
        checked: False skips the traced range checks of ``params`` (for callers that have
            checked the range in Python, like the fit, whose box is checked stable when the
            target is read and whose bounded transform stays strictly inside it). A compiled
            program without those checks has no error callbacks, so JAX's persistent cache
            can keep it for the next process.

    Returns:
        (t, depth), each (n_steps + 1,): t = dt * [0, 1, ..., n_steps] seconds, depth in world
        units (positive = pushed down), the first sample being the starting state.
    """
    mesh = test.mesh() if mesh is None else mesh
    if n_steps is None:
        n_steps = test.n_steps(float(np.asarray(params.dt)))
    idx = mesh.nearest_vertex(0.0, 0.0)
    force = test.force
    rest_state = WaterState.rest(mesh)
    if test.kind == "landing":
        state0 = rest_state
        if test.push == "fixed":
            ys = _probe_rollout(params, mesh, state0, force, n_steps, idx, checked)
        else:
            ys = _recast_rollout(params, mesh, state0, lambda i: force, n_steps, idx, checked)
    elif test.kind == "release":
        state0 = _resting_state(params, mesh, test.push, force)
        ys = _probe_rollout(params, mesh, state0, None, n_steps, idx, checked)
    else:  # impact: impulse J = m * speed in the first step, F = J / dt for one step
        state0 = rest_state
        f0 = test.mass * test.speed / params.dt
        if test.push == "fixed":
            forces = jnp.zeros((n_steps,), dtype=params.dt.dtype).at[0].set(f0)
            ys = _probe_rollout(params, mesh, state0, forces, n_steps, idx, checked)
        else:
            ys = _recast_rollout(
                params, mesh, state0, lambda i: jnp.where(i == 0, f0, 0.0), n_steps, idx, checked
            )
    y0 = state0.displacement[idx, 1]
    depth = -jnp.concatenate([y0[None], ys])
    t = params.dt * jnp.arange(n_steps + 1, dtype=depth.dtype)
    return t, depth


def probe_curve_np(test: SettlingTest, params: WaterParams) -> tuple[np.ndarray, np.ndarray]:
    """`probe_curve` as float64 NumPy arrays cut to ``test.duration`` (for exact metrics).

    ``params`` must be concrete: they are checked here, in Python, and the compiled rollout
    carries no checks (so it can be kept in the persistent compile cache).
    """
    leaves = (params.spring, params.damping, params.force_offset, params.dt)
    p4 = [float(np.asarray(v)) for v in leaves]
    _check_params_concrete(*p4)
    n_steps = test.n_steps(p4[3])
    t, y = _probe_fn(test, n_steps)(jnp.asarray(p4, float_dtype()))
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = t <= test.duration + 0.5 * p4[3]
    return t[keep], y[keep]


@functools.lru_cache(maxsize=64)
def _probe_fn(test: SettlingTest, n_steps: int):
    """Jitted (and, with the start-up cache on, exported) unchecked probe curve of p4."""
    from ._cache import cached_jit

    def run(p4):
        params = _params_from(p4[0], p4[1], p4[2], p4[3])
        return probe_curve(test, params, None, n_steps, checked=False)

    return cached_jit("fit.probe_curve", (test, n_steps), run)
