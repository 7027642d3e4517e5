"""The native scene-step kernel (`jaxwater._native`) against its JAX reference.

`scene._step_reference` (JAX) is the rule; the numba kernel called through XLA's FFI must
give the same water rows, body states and pushes on the water, state by state, over whole
runs, in float32 and float64, under vmap, and with the reference's derivatives.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwater import _native
from jaxwater import bodies as B
from jaxwater import scene as S
from jaxwater._water import _rest_rows, _to_rows

N_STEPS = 120


def _controls(n: int) -> S.Controls:
    """Push right, turn, stop; a click on the water and a click on a body (the player)."""
    move = np.zeros((n, 2))
    move[5:50, 0] = 1.0
    move[50:80, 1] = 0.7
    c = S.Controls(jnp.asarray(move, jnp.float32), jnp.zeros((n, 3)), jnp.zeros((n,)))
    c = c.with_click(30, (2.0, 0.0, 3.0), 40.0, n=4)
    return c.with_click(60, (0.0, 0.0, -6.0), 30.0, n=3)


def _scenes():
    heavy = B.sphere(30.0, 0.5, (4.0, 0.9, 4.0))  # m g = 294 > spring 20: sinks
    light = B.sphere(density=0.5, radius=0.6, position=(-4.0, 0.8, 5.0))
    return {
        "paper, both bodies": S.paper_pool(body="both"),
        "contact mode, no waves": S.paper_pool(body="both", push_mode="contact", waves=False),
        "sink rule": S.paper_pool(body="small", extra=[heavy], sink=True),
        "buoyancy": S.paper_pool(body="small", extra=[light], buoyancy=True),
        "box, capsule, 1 substep": S.paper_pool(
            body="large",
            extra=[B.box(1.0, (0.5, 0.4, 0.6), (-3.0, 1.0, 2.0)), B.sphere(1.0, 0.5, (1, 1, 1))],
            substeps=1,
        ),
    }


SCENES = _scenes()


def _reference_states(scene, n=N_STEPS):
    with _native.use_native(False):
        jax.clear_caches()
        _, states = S.simulate(scene, _controls(n), record="state")
    jax.clear_caches()
    return states


@eqx.filter_jit
def _both(scene, state, ctrl):
    scene = S._checked_scene(scene)
    rest = _rest_rows(scene.mesh, state.water.displacement.dtype)
    args = (scene, rest, _to_rows(state.water), state.bodies, state.t, ctrl)
    return S._step_reference(*args), _native._call(*args)


def _assert_close(ref, nat, atol, what):
    for path, a, b in zip(
        jax.tree_util.tree_leaves_with_path(ref), jax.tree.leaves(ref), jax.tree.leaves(nat)
    ):
        name = jax.tree_util.keystr(path[0]) + f" ({what})"
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        if a.dtype == bool:
            np.testing.assert_array_equal(a, b, err_msg=name)
        else:
            scale = max(1.0, float(np.max(np.abs(a), initial=0.0)))
            np.testing.assert_allclose(b, a, rtol=0, atol=atol * scale, err_msg=name)


@pytest.mark.parametrize("name", list(SCENES))
def test_one_step_matches_the_reference_state_by_state(name):
    scene = SCENES[name]
    # the states come from a native run (quick to compile); each one is then stepped by both
    with _native.use_native(True):
        _, states = S.simulate(scene, _controls(N_STEPS), record="state")
    ctrls = _controls(N_STEPS)
    checked = 0
    for k in range(0, N_STEPS, 7):
        state = jax.tree.map(lambda a, k=k: a[k], states)
        ctrl = (ctrls.move[k], ctrls.click_points[k], ctrls.click_forces[k])
        ref, nat = _both(scene, state, ctrl)
        # A push of zero force does nothing to the water (the step is linear in the forces),
        # so where it points is not part of the result; e.g. a sphere off the pool's edge
        # gets a zero push at a point on the clamped edge cells.
        used = (np.asarray(ref[4]) != 0) | (np.asarray(nat[4]) != 0)
        ref = (*ref[:2], ref[2][used], ref[3][used], ref[4])
        nat = (*nat[:2], nat[2][used], nat[3][used], nat[4])
        _assert_close(ref, nat, 2e-5, f"{name}, step {k}")
        checked += 1
    # the runs really exercise contacts: bodies touched the water and pushed it
    last = jax.tree.map(lambda a: a[-1], states)
    assert bool(np.any(np.asarray(last.bodies.touched))), name
    assert checked == len(range(0, N_STEPS, 7))


def test_whole_run_matches_the_reference():
    scene = SCENES["paper, both bodies"]
    n = 300
    ref = _reference_states(scene, n)
    with _native.use_native(True):
        _, nat = S.simulate(scene, _controls(n), record="state")
    jax.clear_caches()
    p_ref, p_nat = np.asarray(ref.bodies.position), np.asarray(nat.bodies.position)
    moved = np.abs(p_ref[-1] - p_ref[0]).max()
    assert moved > 1.0  # the player crossed the pool
    np.testing.assert_allclose(p_nat, p_ref, rtol=0, atol=1e-3)
    np.testing.assert_allclose(
        np.asarray(nat.water.displacement), np.asarray(ref.water.displacement), atol=1e-4
    )


def test_float64_matches_the_reference(x64):
    scene = S.paper_pool(body="both")
    assert scene.initial.position.dtype == jnp.float64
    ref = _reference_states(scene, 60)
    with _native.use_native(True):
        _, nat = S.simulate(scene, _controls(60), record="state")
    jax.clear_caches()
    np.testing.assert_allclose(
        np.asarray(nat.bodies.position), np.asarray(ref.bodies.position), rtol=0, atol=1e-9
    )


def _program_text(scene, native: bool) -> str:
    with _native.use_native(native):
        jax.clear_caches()
        low = S._simulate.lower(scene, S.Controls.idle(3), scene.initial_state(), 3, 1, None)
        text = low.as_text()
    jax.clear_caches()
    return text


def test_the_kernels_constants_are_the_scenes():
    from jaxwater import _water

    for name in (
        "PLAYER_SPEED",
        "MAX_VELOCITY_CHANGE",
        "CLICK_OFFSET",
        "PLAYER_HOVER",
        "PLAYER_CLIMB",
        "BOUNCE_THRESHOLD",
    ):
        assert getattr(_native, name) == getattr(S, name), name
    assert (_native.BETA, _native.SLOP) == (S._BETA, S._SLOP)
    assert _native.TINY_R2 == _water._TINY_R2


def test_the_kernel_is_one_custom_call_and_can_be_switched_off():
    scene = SCENES["paper, both bodies"]
    assert _native.supported(scene)
    assert "jaxwater_bodies_float32" in _program_text(scene, True)
    assert "jaxwater_bodies" not in _program_text(scene, False)


def test_derivatives_of_a_step_are_the_references():
    """custom_jvp: forward and reverse derivatives of a native step are the JAX step's.
    (Whole-run gradients against finite differences, with the native primal, are in
    tests/test_bodies.py.)"""
    scene = SCENES["paper, both bodies"]
    with _native.use_native(True):
        state, _ = S.simulate(scene, _controls(40), record=None)
    jax.clear_caches()
    rest = _rest_rows(scene.mesh, jnp.float32)
    ctrl = (jnp.asarray([1.0, 0.0]), jnp.zeros(3), jnp.zeros(()))

    def step(spring, native):
        with _native.use_native(native):
            sc = S._checked_scene(scene.replace(params=scene.params.replace(spring=spring)))
            carry = (_to_rows(state.water), state.bodies, state.t)
            (rows, bs, _), _ = S._step(sc, rest, carry, ctrl)
            return jnp.sum(rows[1] ** 2) + jnp.sum(bs.position[:, 1])

    def derivatives(spring, native, reverse):  # jitted: op by op, every op would compile
        f = functools.partial(step, native=native)
        primal, tangent = jax.jvp(f, (spring,), (jnp.ones(()),))
        return primal, tangent, (jax.grad(f)(spring) if reverse else tangent)

    spring = jnp.asarray(20.0)
    nat = jax.jit(functools.partial(derivatives, native=True, reverse=True))(spring)
    jax.clear_caches()
    ref = jax.jit(functools.partial(derivatives, native=False, reverse=False))(spring)
    jax.clear_caches()
    assert float(ref[1]) != 0.0
    # one input: the gradient equals the tangent
    np.testing.assert_allclose(np.array(nat), np.array(ref), rtol=1e-5)


def test_vmap_over_springs_matches_the_reference():
    scene = S.paper_pool(body="small")
    controls = S.Controls.idle(30)
    springs = jnp.asarray([10.0, 20.0, 40.0])

    def final_y(spring):
        sc = scene.replace(params=scene.params.replace(spring=spring))
        return S.simulate(sc, controls, record=None)[0].bodies.position[:, 1]

    with _native.use_native(True):
        nat = jax.vmap(final_y)(springs)
    jax.clear_caches()
    with _native.use_native(False):
        ref = jax.vmap(final_y)(springs)
    jax.clear_caches()
    np.testing.assert_allclose(np.asarray(nat), np.asarray(ref), atol=1e-4)
    assert float(nat[0, 1]) < float(nat[2, 1])  # the softer water sags more


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb)
    )


def test_records_and_chunks_change_nothing(monkeypatch):
    """One native call runs many steps and keeps the records; however the steps are cut
    into calls and whatever is recorded, the states are bit for bit the same."""
    scene = SCENES["paper, both bodies"]
    n = 48
    c = _controls(n)
    final, _ = S.simulate(scene, c, record=None)  # all 48 steps in one call
    _, states = S.simulate(scene, c, record="state")
    f8, every8 = S.simulate(scene, c, record="state", record_every=8)
    fb, bodies = S.simulate(scene, c, record="bodies")
    ff, ys = S.simulate(scene, c, record=lambda sc, st: st.bodies.position[:, 1].sum())
    monkeypatch.setattr(S, "_RECORD_BYTES", 1)  # one record a call
    jax.clear_caches()
    f1, states1 = S.simulate(scene, c, record="state")
    # 5 records a call: 9 calls in a loop and a last one of 3
    per_record = 6 * scene.mesh.n_vertices * 4 + 64 * scene.bodies.n
    monkeypatch.setattr(S, "_RECORD_BYTES", 5 * per_record)
    jax.clear_caches()
    assert _kernel_calls_and_loops(scene, n, 1, "state") == (2, 1)
    f5, states5 = S.simulate(scene, c, record="state")
    jax.clear_caches()
    for other in (f8, fb, ff, f1, f5):
        assert _leaves_equal(final, other)
    assert _leaves_equal(jax.tree.map(lambda a: a[-1], states), final)
    assert _leaves_equal(states, states1)
    assert _leaves_equal(states, states5)
    assert _leaves_equal(jax.tree.map(lambda a: a[7::8], states), every8)
    assert _leaves_equal(bodies, (states.bodies, states.t))
    np.testing.assert_array_equal(ys, np.asarray(states.bodies.position[:, :, 1]).sum(-1))
    # the JAX path's records have the same structure, shapes and dtypes
    with _native.use_native(False):
        jax.clear_caches()
        _, ref = S.simulate(scene, c, record="state", record_every=8)
    jax.clear_caches()
    assert jax.tree.structure(ref) == jax.tree.structure(every8)
    for x, y in zip(jax.tree.leaves(ref), jax.tree.leaves(every8)):
        assert (x.shape, x.dtype) == (y.shape, y.dtype)
    np.testing.assert_array_equal(np.asarray(ref.t), np.asarray(every8.t))  # the same clock


def _kernel_calls_and_loops(scene, n, every, record) -> tuple[int, int]:
    low = S._simulate.lower(scene, S.Controls.idle(n), scene.initial_state(), n, every, record)
    text = low.compile().compiled.as_text()
    return text.count('custom_call_target="jaxwater_bodies_float32"'), text.count(" while(")


def test_a_run_is_one_call_without_a_loop_around_it():
    scene = SCENES["paper, both bodies"]
    with _native.use_native(True):
        jax.clear_caches()
        no_records = _kernel_calls_and_loops(scene, 50, 50, None)  # as simulate(record=None)
        recorded = _kernel_calls_and_loops(scene, 50, 1, "state")
    jax.clear_caches()
    assert no_records == (1, 0)
    assert recorded == (1, 0)  # 50 records of 1 step: one call keeps them all


def test_derivatives_through_recorded_calls_are_the_references():
    """The custom JVP of a call of several steps and records is the JAX scan's."""
    scene = S.paper_pool(body="small")
    c = S.Controls.idle(6)

    def ys(spring):
        sc = scene.replace(params=scene.params.replace(spring=spring))
        bodies, _ = S.simulate(sc, c, record="bodies", record_every=2)[1]
        return jnp.sum(bodies.position[:, :, 1])

    spring = jnp.asarray(20.0)
    out = {}
    for native in (True, False):
        with _native.use_native(native):
            jax.clear_caches()
            out[native] = jax.jit(lambda s: jax.jvp(ys, (s,), (jnp.ones(()),)))(spring)
    jax.clear_caches()
    assert float(out[False][1]) != 0.0
    np.testing.assert_allclose(np.array(out[True]), np.array(out[False]), rtol=1e-5)
