"""Settling tests: scripted full-mesh rollouts whose probe curve the fit matches.

Part of `jaxwater.fit`. Physics only, no rendering imports.

A test is a push of a body of ``mass`` at the pool centre (Eq. 2: F_w = m g) on the whole
mesh, and the probe is the depth (positive = down) of the vertex under it over time:

- ``landing``: the push is switched on at t = 0 on the mesh at rest.
- ``release``: the mesh starts at its resting sag under the push, which is removed at t = 0.
- ``impact``: one impulse m * speed delivered in the first step (the paper's project adds
  |m (n . v_rel)| once when a collision starts), then nothing.
- ``pool``: a body of ``mass`` and ``shape`` dropped at the pool centre into the paper's pool
  scene itself (`jaxwater.scene.paper_pool` with the waves off: the exact collider, the rigid
  body, its ray-cast pushes, the player at its start, the walls); the probe is the depth of
  the surface straight under the body's centre. What a user sees when the fitted parameters
  run in the pool.

The push point of the first three is ``recast`` every step on the deformed surface like the
paper's pool (ray cast straight down, push at the hit point, along the hit normal, so the
vertex stays at distance force_offset from the offset point): the default. ``fixed`` keeps it
at the rest surface (the offset point stays at height force_offset, so a vertex that sinks
moves away from it); a ``release`` always uses it (see `SettlingTest`).
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._mesh import Mesh, floats_on_device, grid_mesh, surface_at
from .._water import (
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

__all__ = [
    "SHAPES",
    "TEST_KINDS",
    "TEST_PUSHES",
    "SettlingTest",
    "depth_under_body",
    "probe_curve",
    "probe_curve_np",
]

TEST_KINDS = ("landing", "release", "impact", "pool")
TEST_PUSHES = ("recast", "fixed")  # how a settling test places its push (the first: default)
SHAPES = ("sphere", "capsule")  # a pool test's body
# The paper's bodies: the small sphere (radius 0.5) and the large capsule (Unity scale 3).
SHAPE_SIZES = {"sphere": (0.5, 0.0), "capsule": (1.5, 1.5)}
GRAVITY = 9.81
# Relaxation iterations for the resting state under a push (the release test's start).
_RELAX_ITERS = 200


class SettlingTest(eqx.Module):
    """A scripted settling test on the full mesh (all fields static).

    Attributes:
        kind: "landing", "release", "impact" or "pool".
        mass: body mass (kg); the push is m * gravity newtons (Eq. 2).
        duration: length of the recorded curve (seconds); must exceed the settling time.
        push: "recast" (re-cast on the deformed surface every step, the paper's pool: the
            default) or "fixed" (push point at the rest surface; always for "release", whose
            resting start under a re-cast push is not unique). None picks that default.
            A "pool" test re-casts, as the pool does.
        speed: impact speed (world units per second) for "impact": impulse = mass * speed.
        pool: (size_x, size_z) of the grid (world units), the paper's (15, 20) by default.
        spacing: grid spacing (world units), the paper's 0.5 by default.
        shape: "pool" only: "sphere" or "capsule" (lying along x, like the paper's).
        radius, half_length: "pool" only: the body's size (world units); default the paper's
            small sphere (radius 0.5) or large capsule (radius 1.5, half-length 1.5).
        height: "pool" only: the body's lowest point starts this far above the water at rest
            (world units), at rest, and falls.
    """

    kind: str = eqx.field(static=True, default="landing")
    mass: float = eqx.field(static=True, default=2.0)
    duration: float = eqx.field(static=True, default=6.0)
    push: str | None = eqx.field(static=True, default=None)
    speed: float = eqx.field(static=True, default=3.0)
    pool: tuple[float, float] = eqx.field(static=True, default=(15.0, 20.0))
    spacing: float = eqx.field(static=True, default=0.5)
    shape: str = eqx.field(static=True, default="sphere")
    radius: float | None = eqx.field(static=True, default=None)
    half_length: float | None = eqx.field(static=True, default=None)
    height: float = eqx.field(static=True, default=0.5)

    def __post_init__(self):
        for name, allowed in (
            ("kind", TEST_KINDS),
            ("push", TEST_PUSHES + (None,)),
            ("shape", SHAPES),
        ):
            if getattr(self, name) not in allowed:
                names = ", ".join(a for a in allowed if a)
                raise ValueError(f"test {name} must be one of {names}; got {getattr(self, name)!r}")
        if self.push is None:
            object.__setattr__(self, "push", "fixed" if self.kind == "release" else "recast")
        if self.kind == "pool":
            if self.push != "recast":
                raise ValueError("a pool test re-casts its pushes as the pool does (push 'recast')")
            if tuple(self.pool) != (15.0, 20.0) or self.spacing != 0.5:
                raise ValueError("a pool test runs on the paper's pool (15 x 20 at 0.5)")
            r0, h0 = SHAPE_SIZES[self.shape]
            object.__setattr__(self, "radius", r0 if self.radius is None else self.radius)
            if self.half_length is None:
                object.__setattr__(self, "half_length", h0)
        if self.kind == "release" and self.push == "recast":
            # At a vertex the re-cast hit normal jumps between the triangles around it, so
            # the resting state under a re-cast push is a 2-cycle, not a unique start.
            raise ValueError(
                "test push 'recast' is for landing and impact; a release starts from the "
                "resting state under a fixed push point (use push = 'fixed')"
            )
        sizes = ("radius", "half_length", "height") if self.kind == "pool" else ()
        for name in ("mass", "duration", "speed", "spacing", *sizes):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"test {name} must be a number (finite); got {v!r}")
            if v < 0 or (v == 0 and name not in ("half_length", "height")):
                raise ValueError(f"test {name} must be > 0; got {v!r}")
        if len(self.pool) != 2 or not all(isinstance(v, int | float) and v > 0 for v in self.pool):
            raise ValueError(
                f"test pool must be [size_x, size_z] > 0 in world units; got {self.pool}"
            )

    @property
    def force(self) -> float:
        """The body's weight push m g (newtons, Eq. 2)."""
        return float(self.mass * GRAVITY)

    def mesh(self) -> Mesh:
        """The test's grid (the paper's pool by default)."""
        return grid_mesh(self.pool, self.spacing)

    def body(self):
        """The pool test's body (`jaxwater.bodies.Body`) at its start: the pool centre."""
        from .. import bodies

        y = float(self.radius) + float(self.height)
        if self.shape == "sphere":
            return bodies.sphere(self.mass, self.radius, (0.0, y, 0.0))
        return bodies.capsule(self.mass, self.radius, self.half_length, (0.0, y, 0.0))

    def scene(self, spring: float = 20.0, damping: float = 5.0):
        """The pool test's scene: `jaxwater.scene.paper_pool` (waves off, no paper body) with
        the test's body; the fitted parameters run here give the fitted curve."""
        from .. import scene

        return scene.paper_pool(spring, damping, body=None, waves=False, extra=[self.body()])

    def n_steps(self, dt: float) -> int:
        """Steps that cover ``duration`` at step ``dt`` (seconds)."""
        return max(2, int(math.ceil(self.duration / float(dt) - 1e-9)))


def _centre_push(force) -> Pushes:
    """The "fixed" push: ``force`` newtons (may be traced) at the rest surface's centre, up."""
    return Pushes(jnp.zeros((1, 3)), jnp.array([[0.0, 1.0, 0.0]]), jnp.reshape(force, (1,)))


def _push(mesh: Mesh, state: WaterState, push: str, force) -> Pushes:
    """The test's push of ``force`` newtons: "fixed" (`_centre_push`) or "recast" (the paper's
    project: ray cast down at the body's (x, z) = (0, 0), push at the hit point)."""
    if push == "fixed":
        return _centre_push(force)
    pos = mesh.rest.astype(state.displacement.dtype) + state.displacement
    h, n = surface_at(mesh, pos, jnp.zeros(1), jnp.zeros(1))
    pts = jnp.stack([jnp.zeros(1), h, jnp.zeros(1)], axis=-1)
    return Pushes(pts, n, jnp.full((1,), force))


@functools.partial(jax.jit, static_argnames="push")
def _probe_step(params, mesh, rest, rows, f, push):
    """One step of the probe's rollout: the test's push of ``f`` newtons (``push`` "fixed" or
    "recast"; None: no push), then the water step.

    Jitted on its own so that JAX traces it once: a fit traces the rollout and the resting
    state (`_resting_state` steps it too) several times (optimistix's shape check, the LM
    step's Jacobian, NelderMead, the check), and each later trace reuses this step's traced
    program instead of tracing the step again. Measured on bench_fit.py's metric target with
    the cache warm: a second process's first fit took 3.48 s with the step inlined and
    3.24 s with it jitted (medians of 3 and 4 processes, one session).
    """
    pushes = Pushes.none() if push is None else _push(mesh, _from_rows(rows), push, f)
    return _step_rows(params, rest, rows, pushes)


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
        return _from_rows(_probe_step(unit, mesh, rest, _to_rows(st), force, push)).velocity

    def body(_, u):
        return 0.5 * u + 0.5 * accel(u) / params.spring

    u = lax.fori_loop(0, _RELAX_ITERS, body, zero.displacement)
    return WaterState(displacement=u, velocity=jnp.zeros_like(u))


def _probe_rollout(
    params, mesh, state0, forces, n_steps, idx, push, checked, record=None, record_every=1
):
    """The y displacement of vertex ``idx`` after each step, full mesh, the water step itself.

    forces: (n_steps,) newtons per step of one push at the pool centre, made as ``push``
    says ("fixed": at the rest surface, normal up; "recast": ray cast on the deformed
    surface every step), or None for no push. JAX differentiates the scan (forward mode for
    the fit's Jacobian, reverse mode too). With ``record`` (a function of the (V, 3)
    displacement), returns (ys, records): records after every ``record_every``-th step,
    stacked (n_steps // record_every of them).
    """
    # The pushes are made here from finite values, so only the parameters need checks.
    params = _checked(params) if checked else params
    ft = state0.displacement.dtype
    rest = _rest_rows(mesh, ft)

    kind = None if forces is None else push

    def body(rows, f):
        rows = _probe_step(params, mesh, rest, rows, f, kind)
        return rows, rows[1][idx]

    if forces is None:
        xs = jnp.zeros((n_steps,), ft)
    else:
        xs = jnp.broadcast_to(jnp.asarray(forces, ft), (n_steps,))
    # The start depends on the parameters (plus 0 times their sum, exactly the same values):
    # under jacfwd and vmap the scan's carry then has its tangents and batch axis from the
    # first step, and JAX's fixed point over the carry ends in one pass instead of
    # transforming the step a second time. The fit's solver traced in 1.14 s, not 1.29 s.
    tie = 0.0 * sum(jax.tree_util.tree_leaves(params))
    rows0 = tuple(r + tie.astype(ft) for r in _to_rows(state0))
    if record is None:
        _, ys = lax.scan(body, rows0, xs, length=n_steps)
        return ys

    def block(rows, fs):  # record_every steps, then one record
        rows, ys = lax.scan(body, rows, fs)
        return rows, (ys, record(_from_rows(rows).displacement))

    nb = n_steps // record_every
    head = xs[: nb * record_every].reshape(nb, record_every)
    rows, (ys, recs) = lax.scan(block, rows0, head)
    ys = ys.reshape(-1)
    if nb * record_every < n_steps:
        _, tail = lax.scan(body, rows, xs[nb * record_every :])
        ys = jnp.concatenate([ys, tail])
    return ys, recs


def probe_curve(
    test: SettlingTest,
    params: WaterParams,
    mesh: Mesh | None = None,
    n_steps=None,
    *,
    checked: bool = True,
    mass=None,
    record=None,
    record_every: int = 1,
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
        mass: the body's mass (kg) in place of ``test.mass``; may be traced (a sweep over
            mass vmaps it). None: ``test.mass``.
        record: optional function of the mesh's (V, 3) displacement after each step, whose
            values are returned stacked over the steps (the sweep's surface measures).
        record_every: call ``record`` after every this many steps (static int >= 1).

    Returns:
        (t, depth), each (n_steps + 1,): t = dt * [0, 1, ..., n_steps] seconds, depth in world
        units (positive = pushed down), the first sample being the starting state. With
        ``record``: (t, depth, records), records with a leading axis
        n_steps // record_every.
    """
    mesh = test.mesh() if mesh is None else mesh
    if n_steps is None:
        n_steps = test.n_steps(float(np.asarray(params.dt)))
    if test.kind == "pool":
        return _pool_curve(test, params, n_steps, checked, mass, record, record_every)
    idx = mesh.nearest_vertex(0.0, 0.0)
    m = test.mass if mass is None else mass
    force = m * GRAVITY
    if test.kind == "landing":
        state0, forces = WaterState.rest(mesh), jnp.full((n_steps,), force)
    elif test.kind == "release":
        state0, forces = _resting_state(params, mesh, test.push, force), None
    else:  # impact: impulse J = m * speed in the first step, F = J / dt for one step
        f0 = m * test.speed / params.dt
        state0 = WaterState.rest(mesh)
        forces = jnp.zeros((n_steps,), dtype=jnp.result_type(f0)).at[0].set(f0)
    ys = _probe_rollout(
        params, mesh, state0, forces, n_steps, idx, test.push, checked, record, record_every
    )
    ys, recs = ys if record is not None else (ys, None)
    y0 = state0.displacement[idx, 1]
    depth = -jnp.concatenate([y0[None], ys])
    t = params.dt * jnp.arange(n_steps + 1, dtype=depth.dtype)
    return (t, depth) if record is None else (t, depth, recs)


def depth_under_body(scene, state, index: int = 1):
    """Depth (positive = down, world units) of the water surface straight under body
    ``index``'s centre (index 1: the first body after the player in `paper_pool`)."""
    p = state.bodies.position[index]
    pos = scene.mesh.rest.astype(state.water.displacement.dtype) + state.water.displacement
    h, _ = surface_at(scene.mesh, pos, p[0], p[2])
    return -h


@functools.lru_cache(maxsize=16)
def _pool_scene(test: SettlingTest):
    # Built from concrete values even when first asked for under a trace (jit, jacfwd):
    # the cached scene must hold arrays, never a trace's values.
    with jax.ensure_compile_time_eval():
        return test.scene()


def _pool_curve(test, params, n_steps: int, checked: bool, mass, record, record_every):
    """A pool test's probe curve: `jaxwater.scene.simulate` of ``test.scene()`` with ``params``
    (traced: jacfwd, vmap and grad go through the scene), depth under the body. ``mass``
    (may be traced) replaces the body's mass, its moments of inertia scaled with it (a body
    of one shape); ``record`` as in `probe_curve` (a pool test records after every step:
    ``record_every`` must be 1)."""
    from .. import scene as _scene

    params = _checked(params) if checked else params
    sc = _pool_scene(test).replace(params=params)
    if mass is not None:
        bd, k = sc.bodies, 1  # the test's body follows the player
        ratio = jnp.asarray(mass, bd.mass.dtype) / bd.mass[k]
        sc = eqx.tree_at(
            lambda s: (s.bodies.mass, s.bodies.inertia),
            sc,
            (bd.mass.at[k].multiply(ratio), bd.inertia.at[k].multiply(ratio)),
        )
    if record_every != 1:
        raise ValueError("a pool test records its surface after every step (record_every 1)")
    if record is None:
        rec = depth_under_body
    else:

        def rec(scene, state):
            return depth_under_body(scene, state), record(state.water.displacement)

    _, d = _scene.simulate(sc, _scene.Controls.idle(n_steps), record=rec)
    d, recs = d if record is not None else (d, None)
    depth = jnp.concatenate([jnp.zeros((1,), d.dtype), d])
    t = params.dt * jnp.arange(n_steps + 1, dtype=depth.dtype)
    return (t, depth) if record is None else (t, depth, recs)


def probe_curve_np(test: SettlingTest, params: WaterParams) -> tuple[np.ndarray, np.ndarray]:
    """`probe_curve` as float64 NumPy arrays cut to ``test.duration`` (for exact metrics).

    ``params`` must be concrete: they are checked here, in Python, and the compiled rollout
    carries no checks (so it can be kept in the persistent compile cache).
    """
    leaves = (params.spring, params.damping, params.force_offset, params.dt)
    p4 = [float(np.asarray(v)) for v in leaves]
    _check_params_concrete(*p4)
    n_steps = test.n_steps(p4[3])
    t, y, keep = map(np.asarray, _probe_fn(test, n_steps)(floats_on_device(p4)))
    return t[keep].astype(float), y[keep].astype(float)


def unchecked_curve(test: SettlingTest, p4, n_steps: int):
    """`probe_curve` of p4 = (spring, damping, force_offset, dt) without traced checks, and
    the mask of its samples within ``test.duration``: (t, depth, mask).

    For callers that checked the parameters in Python (the fit's box is checked stable when
    the target is read; the landscape's grid is built stable); without error callbacks the
    compiled program can be kept in JAX's persistent cache.
    """
    params = _params_from(p4[0], p4[1], p4[2], p4[3])
    t, y = probe_curve(test, params, None, n_steps, checked=False)
    return t, y, t <= test.duration + 0.5 * params.dt  # samples are whole steps apart


@functools.lru_cache(maxsize=64)
def _probe_fn(test: SettlingTest, n_steps: int):
    """Jitted `unchecked_curve` of one test and horizon."""
    return jax.jit(lambda p4: unchecked_curve(test, p4, n_steps))
